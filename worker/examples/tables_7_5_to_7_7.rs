//! A whole Table 7.5, 7.6 or 7.7 in one go: the `optimize` job (default budget) for every input
//! combination the thesis lists for a case, on the light-duty virtual engine, printing m_f,
//! m_NOx, m_PM (and E_mech) over the optimisation window with percentages of the reference,
//! beside the thesis's figures.
//!
//! `cargo run --release -p calib-worker --example tables_7_5_to_7_7 -- [load_step|load_drop|driveability] [horizon]`
//! (default load_step; `horizon`: the cost integrates over the whole simulated horizon instead of
//! the window, the totals stay the window's). In the driveability case the load torque t_l is
//! optimised with every combination (7.63).

use std::time::Instant;

use calib_worker::optimize::params::{Case, CostInterval, OptimizeParams};
use calib_worker::optimize::run::optimize;
use calib_worker::optimize::solver::SolverOptions;
use calib_worker::progress::{CancelFlag, Ctx, Silent};

/// The rows of a thesis table: the inputs and the thesis's (m_f or E_mech, NOx, PM) percentages.
fn rows(case: Case) -> Vec<(Vec<&'static str>, [f64; 3])> {
    match case {
        Case::LoadDrop => vec![
            (vec!["u_soi"], [101.0, 94.0, 98.0]),
            (vec!["p_f"], [99.0, 67.0, 114.0]),
            (vec!["u_soi", "p_f"], [99.0, 76.0, 103.0]),
            (vec!["u_vtg", "u_egr"], [101.0, 78.0, 109.0]),
            (vec!["u_thr"], [99.0, 83.0, 104.0]),
            (vec!["u_vtg", "u_egr", "u_thr"], [101.0, 78.0, 109.0]),
            (
                vec!["u_soi", "u_vtg", "u_egr", "u_thr"],
                [102.0, 66.0, 116.0],
            ),
        ],
        Case::Driveability => vec![
            (vec!["u_soi"], [101.0, 107.0, 80.0]),
            (vec!["p_f"], [120.0, 147.0, 87.0]),
            (vec!["u_soi", "p_f"], [126.0, 173.0, 79.0]),
            (vec!["u_vtg", "u_egr"], [123.0, 241.0, 56.0]),
            (vec!["u_soi", "u_vtg", "u_egr"], [130.0, 252.0, 57.0]),
            (vec!["p_f", "u_vtg", "u_egr"], [133.0, 263.0, 39.0]),
            (vec!["u_soi", "p_f", "u_vtg", "u_egr"], [134.0, 222.0, 35.0]),
        ],
        _ => vec![
            (vec!["u_soi"], [99.0, 101.0, 91.0]),
            (vec!["p_f"], [100.0, 127.0, 34.0]),
            (vec!["u_soi", "p_f"], [100.0, 127.0, 33.0]),
            (vec!["u_vtg", "u_egr"], [96.0, 121.0, 39.0]),
            (vec!["u_vtg", "u_egr", "u_soi"], [96.0, 120.0, 39.0]),
            (vec!["u_soi", "p_f", "u_vtg", "u_egr"], [100.0, 113.0, 36.0]),
        ],
    }
}

fn main() {
    let case = match std::env::args().nth(1).as_deref() {
        None | Some("load_step") => Case::LoadStep,
        Some("load_drop") => Case::LoadDrop,
        Some("driveability") => Case::Driveability,
        Some(other) => {
            eprintln!("unknown case `{other}`: load_step, load_drop or driveability");
            std::process::exit(2);
        }
    };
    let cost_interval = match std::env::args().nth(2).as_deref() {
        Some("horizon") => CostInterval::Horizon,
        _ => CostInterval::Window,
    };
    let (table, first) = match case {
        Case::LoadDrop => ("7.6", "m_f [g]"),
        Case::Driveability => ("7.7", "E_mech [kJ]"),
        _ => ("7.5", "m_f [g]"),
    };
    println!(
        "Table {table} on the light-duty virtual engine (window totals, cost over the {cost_interval:?}; \
         percentages of the reference: ours / the thesis's)"
    );
    println!(
        "{:<28} {:>22} {:>22} {:>22} {:>8}",
        "optimized inputs", first, "m_NOx [g]", "m_PM [mg]", "wall"
    );
    let ctx = Ctx::new(&Silent, CancelFlag::new());
    for (i, (inputs, thesis)) in rows(case).into_iter().enumerate() {
        let mut names: Vec<String> = inputs.iter().map(|s| s.to_string()).collect();
        if case == Case::Driveability {
            names.push("t_l".into());
        }
        let params = OptimizeParams {
            case,
            inputs: Some(names),
            cost_interval,
            ..OptimizeParams::default()
        };
        let spec = params.resolve().expect("valid built-in case");
        let t = Instant::now();
        let r = optimize(&spec, &SolverOptions::default(), &ctx).expect("optimize");
        let wall = t.elapsed().as_secs_f64();
        let first_of = |row: &calib_worker::optimize::cost::TotalsRow| match case {
            Case::Driveability => (row.totals.e_mech, row.percent.e_mech),
            _ => (row.totals.m_f, row.percent.m_f),
        };
        if i == 0 {
            let reference = &r.totals[0];
            let (a, _) = first_of(reference);
            println!(
                "{:<28} {:>22.3} {:>22.4} {:>22.3}",
                "reference", a, reference.totals.m_nox, reference.totals.m_pm
            );
        }
        let row = &r.totals[1];
        let (a, pa) = first_of(row);
        let cell =
            |v: f64, p: f64, th: f64, digits: usize| format!("{v:.digits$} ({p:.0} % / {th:.0} %)");
        println!(
            "{:<28} {:>22} {:>22} {:>22} {:>7.1}s",
            row.label,
            cell(a, pa, thesis[0], 3),
            cell(row.totals.m_nox, row.percent.m_nox, thesis[1], 4),
            cell(row.totals.m_pm, row.percent.m_pm, thesis[2], 3),
            wall
        );
    }
}
