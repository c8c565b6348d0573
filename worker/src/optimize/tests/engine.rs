//! Proof tests of the `optimize` job on the light-duty virtual engine. Budgets are
//! small (coarse grids, few iterations) so each test runs in seconds; the full-budget figures
//! are printed by `benches/optimize.rs`.

use crate::method::{JobError, Method};
use crate::mvem::EngineParams;
use crate::optimize::engine::{EngineCase, EngineProblem};
use crate::optimize::params::{Input, OptimizeParams, OptimizeSpec};
use crate::optimize::problem::{Parametrisation, TransientProblem};
use crate::optimize::run::{Optimize, OptimizeResult, optimize};
use crate::optimize::solver::{Differences, SolverOptions, gradient};
use crate::progress::{CancelFlag, Ctx, Silent};

fn spec(inputs: &[&str], grid: f64, iterations: usize) -> OptimizeSpec {
    OptimizeParams {
        inputs: Some(inputs.iter().map(|s| s.to_string()).collect()),
        grid,
        grids: Some(vec![grid]),
        max_iterations: iterations,
        ..OptimizeParams::default()
    }
    .resolve()
    .unwrap()
}

fn silent() -> Ctx<'static> {
    Ctx::new(&Silent, CancelFlag::new())
}

fn solve(inputs: &[&str], grid: f64, iterations: usize) -> OptimizeResult {
    optimize(
        &spec(inputs, grid, iterations),
        &SolverOptions::default(),
        &silent(),
    )
    .unwrap()
}

/// Optimised totals as percentages of the reference: (m_f, m_NOx, m_PM, E_mech).
fn percent(r: &OptimizeResult) -> [f64; 4] {
    let p = r.totals[1].percent;
    [p.m_f, p.m_nox, p.m_pm, p.e_mech]
}

#[test]
fn the_replay_of_the_ecu_commands_is_the_ecu_run() {
    let s = spec(&["u_vtg"], 0.5, 1);
    let case = EngineCase::new(&s, EngineParams::light_duty(), &silent()).unwrap();
    let run = case.simulate(&[Input::UVtg], None, None).unwrap();
    let se = &run.series;
    // The replay asks the torque controller for the torque the ECU run delivered and gets it:
    // the same fuel, the same trajectory.
    for i in 0..se.t.len() {
        let want = se.t_l[i];
        assert!(
            (se.torque[i] - want).abs() <= 1e-6 * want.abs().max(1.0),
            "t {}: {} vs {want}",
            se.t[i],
            se.torque[i]
        );
    }
    // The load step: 20 % of 440 N m before, 80 % reached later under the ECU's smoke limiter.
    assert!((se.torque[0] - 88.0).abs() < 0.5);
    assert!((se.torque.last().unwrap() - 352.0).abs() < 0.5);
    let i_step = se.t.iter().position(|&t| t >= 0.6).unwrap();
    assert!(
        se.torque[i_step] < 300.0,
        "the ECU limits the torque rise: {}",
        se.torque[i_step]
    );
    // Window totals close to the thesis's Table 7.5 reference (8.13 g fuel, 0.063 g NOx over its
    // 2 s window; PM 7.63 mg, ours about twice); the 4 s horizon burns twice the fuel.
    let tot = run.totals();
    assert!(tot.m_f > 7.5 && tot.m_f < 9.0, "{tot:?}");
    assert!(tot.m_nox > 0.05 && tot.m_nox < 0.08, "{tot:?}");
    assert!(tot.m_pm > 5.0 && tot.m_pm < 25.0, "{tot:?}");
    assert!(run.totals_horizon().m_f > 1.8 * tot.m_f);
}

#[test]
fn forward_differences_agree_with_a_central_reference_on_the_reference_trajectory() {
    let s = spec(&["u_vtg", "u_egr"], 0.5, 1);
    let case = EngineCase::new(&s, EngineParams::light_duty(), &silent()).unwrap();
    let par = Parametrisation::new(s.grids[0], 2);
    let names = [Input::UVtg, Input::UEgr];
    let q = par.sample(&|c, t| case.reference(names[c], t));
    let problem = EngineProblem {
        case: &case,
        inputs: s.inputs.clone(),
        par,
        cancel: CancelFlag::new(),
    };
    let ctx = silent();
    let forward = gradient(&problem, &q, &SolverOptions::default(), &ctx).unwrap();
    let central = SolverOptions {
        differences: Differences::Central,
        fd_step: Some(1e-4),
        ..SolverOptions::default()
    };
    let reference = gradient(&problem, &q, &central, &ctx).unwrap();
    let norm = reference.iter().map(|g| g * g).sum::<f64>().sqrt();
    assert!(norm > 1e-3, "the cost depends on the inputs: {reference:?}");
    for (i, (f, c)) in forward.iter().zip(&reference).enumerate() {
        assert!(
            (f - c).abs() <= 2e-3 * norm,
            "component {i}: forward {f} vs central {c}"
        );
    }
}

#[test]
fn case_1_vtg_and_egr_cut_soot_never_worsen_stay_in_bounds_and_repeat() {
    let r = solve(&["u_vtg", "u_egr"], 0.5, 12);
    let stage = &r.stages[0].result;
    assert!(
        r.optimized_cost <= stage.start_cost,
        "{} > {}",
        r.optimized_cost,
        stage.start_cost
    );
    assert!(r.optimized_cost < 0.95 * r.reference_cost);
    assert!(r.q.iter().all(|&v| (0.0..=1.0).contains(&v)), "{:?}", r.q);
    assert!(
        r.optimized
            .u_vtg
            .iter()
            .chain(&r.optimized.u_egr)
            .all(|&v| (0.0..=1.0).contains(&v))
    );
    // The cost history never rises.
    assert!(stage.history.windows(2).all(|w| w[1].cost <= w[0].cost));
    let [m_f, nox, pm, e_mech] = percent(&r);
    // Honest floor at this budget (8 parameters, 12 iterations): PM -20 % at most +30 % NOx;
    // the floor on the 100 ms grid is the next test. Same torque, same work.
    assert!(pm < 80.0 && nox < 130.0, "PM {pm:.1} %, NOx {nox:.1} %");
    assert!(
        (e_mech - 100.0).abs() < 0.1 && (m_f - 100.0).abs() < 2.0,
        "E {e_mech} %, fuel {m_f} %"
    );
    // Deterministic, whatever the thread count.
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let again = one.install(|| solve(&["u_vtg", "u_egr"], 0.5, 12));
    assert_eq!(again.q, r.q);
    assert_eq!(again.optimized_cost.to_bits(), r.optimized_cost.to_bits());
}

#[test]
fn case_1_vtg_and_egr_meet_the_issue_floor_on_the_100_ms_grid() {
    // Grids 0.4 / 0.2 / 0.1 s (40 parameters at the end), the window cost (7.59) with w = 10.
    let spec = OptimizeParams {
        inputs: Some(vec!["u_vtg".into(), "u_egr".into()]),
        max_iterations: 40,
        ..OptimizeParams::default()
    }
    .resolve()
    .unwrap();
    let r = optimize(&spec, &SolverOptions::default(), &silent()).unwrap();
    assert_eq!(r.q.len(), 40);
    let [m_f, nox, pm, e_mech] = percent(&r);
    // The issue: PM <= 60 %, NOx <= 130 % of the reference (the thesis: 39 % / 121 %).
    assert!(pm <= 60.0 && nox <= 130.0, "PM {pm:.1} %, NOx {nox:.1} %");
    assert!((e_mech - 100.0).abs() < 0.1 && (m_f - 100.0).abs() < 3.0);
    // The horizon rows exist and start from the same reference run.
    assert_eq!(r.totals_horizon.len(), 2);
    assert!(r.totals_horizon[0].totals.m_f > r.totals[0].totals.m_f);
}

#[test]
fn restarts_from_segment_checkpoints_give_the_same_bits_as_whole_runs() {
    for interval in ["window", "horizon"] {
        let spec: OptimizeSpec = serde_json::from_str::<OptimizeParams>(&format!(
            r#"{{"inputs": ["u_vtg", "p_f"], "cost_interval": "{interval}"}}"#
        ))
        .unwrap()
        .resolve()
        .unwrap();
        let case = EngineCase::new(&spec, EngineParams::light_duty(), &silent()).unwrap();
        let par = Parametrisation::new(*spec.grids.last().unwrap(), 2);
        let names = [Input::UVtg, Input::PF];
        let q = par.sample(&|c, t| case.reference(names[c], t));
        let problem = EngineProblem {
            case: &case,
            inputs: spec.inputs.clone(),
            par,
            cancel: CancelFlag::new(),
        };
        let moves = [
            (0, 0.3),
            (7, 0.9),
            (19, 0.1),
            (20, 1.5e8),
            (33, 9e7),
            (39, 1.6e8),
        ];
        let batch = problem.costs_along_axes(&q, &moves, &CancelFlag::new());
        for (&(i, v), got) in moves.iter().zip(&batch) {
            let mut qi = q.clone();
            qi[i] = v;
            let whole = problem.cost(&qi);
            assert_eq!(got.to_bits(), whole.to_bits(), "{interval}: q[{i}] = {v}");
        }
        // Each move changes the cost (the restart does use the changed input).
        assert!(batch.iter().all(|c| *c != problem.cost(&q)), "{batch:?}");
    }
}

#[test]
fn rail_pressure_alone_cuts_soot() {
    let r = solve(&["p_f"], 0.5, 10);
    let [_, nox, pm, e_mech] = percent(&r);
    assert!(r.optimized_cost < r.stages[0].result.start_cost);
    assert!(
        r.q.iter().all(|&v| (200e5..=1600e5).contains(&v)),
        "{:?}",
        r.q
    );
    assert!(pm < 80.0, "PM {pm:.1} %, NOx {nox:.1} %");
    assert!((e_mech - 100.0).abs() < 0.1);
}

#[test]
fn injection_timing_alone_gains_little() {
    let r = solve(&["u_soi"], 0.5, 10);
    let [_, nox, pm, _] = percent(&r);
    let gain = 1.0 - r.optimized_cost / r.reference_cost;
    assert!(r.optimized_cost <= r.stages[0].result.start_cost);
    assert!(
        r.q.iter().all(|&v| (-10.0..=10.0).contains(&v)),
        "{:?}",
        r.q
    );
    assert!(
        gain > 0.0 && gain < 0.3,
        "gain {gain}, PM {pm:.1} %, NOx {nox:.1} %"
    );
}

fn solve_case(json: &str) -> OptimizeResult {
    let params: OptimizeParams = serde_json::from_str(json).unwrap();
    optimize(
        &params.resolve().unwrap(),
        &SolverOptions::default(),
        &silent(),
    )
    .unwrap()
}

#[test]
fn load_drop_with_throttle_and_driveability_with_load_torque_run_and_never_worsen() {
    // Case 2: the load drop at 2750 rpm with u_vtg, u_egr, u_thr.
    let r =
        solve_case(r#"{"case": "load_drop", "grid": 0.6, "grids": [0.6], "max_iterations": 3}"#);
    assert_eq!(r.inputs, ["u_vtg", "u_egr", "u_thr"]);
    assert!(r.optimized_cost <= r.stages[0].result.start_cost);
    assert!(r.q.iter().all(|&v| (0.0..=1.0).contains(&v)));
    assert!((r.reference.torque[0] - 0.8 * 440.0).abs() < 1.0);
    // Case 3: (7.62) with the load torque free: the power term raises the torque, and so the
    // work, within the engine's maximum torque (Table 7.7: E_mech 101-134 % of the reference).
    // (8 iterations: with the tail, whose cost the load torque's last segment shares, 3 left
    // E_mech at 99.99 %.)
    let r =
        solve_case(r#"{"case": "driveability", "grid": 0.5, "grids": [0.5], "max_iterations": 8}"#);
    assert!(r.optimized_cost < r.stages[0].result.start_cost);
    assert_eq!(r.inputs, ["u_vtg", "u_egr", "t_l"]);
    let (gas_path, load) = r.q.split_at(6);
    assert!(
        gas_path.iter().all(|&v| (0.0..=1.0).contains(&v)),
        "{gas_path:?}"
    );
    assert!(load.iter().all(|&v| (0.0..=440.0).contains(&v)), "{load:?}");
    let e = r.totals[1].percent.e_mech;
    assert!(e > 100.1, "E_mech {e} %");
    assert_eq!(
        r.optimized.t_l[r.optimized.t.iter().position(|&t| t >= 0.5).unwrap()],
        load[0]
    );
}

/// Raises the cancel flag at the first report of the solver.
struct CancelOnFirstIteration(CancelFlag);

impl crate::progress::Observer for CancelOnFirstIteration {
    fn observe(&self, p: &crate::progress::Progress) {
        if p.phase == "optimize" {
            self.0.cancel();
        }
    }
}

#[test]
fn a_cancel_during_the_solve_stops_the_job() {
    let flag = CancelFlag::new();
    let observer = CancelOnFirstIteration(flag.clone());
    let ctx = Ctx::new(&observer, flag);
    let params = OptimizeParams {
        inputs: Some(vec!["u_vtg".into(), "u_egr".into()]),
        grid: 0.5,
        grids: Some(vec![0.5]),
        max_iterations: 50,
        ..OptimizeParams::default()
    };
    let out = Optimize::run(&params, &[], 1, &ctx);
    assert!(matches!(out, Err(JobError::Cancelled)), "{out:?}");
}

#[test]
fn the_optimized_and_reference_runs_are_transient_datasets_in_data_format_units() {
    let params = OptimizeParams {
        inputs: Some(vec!["u_vtg".into()]),
        grid: 0.5,
        grids: Some(vec![0.5]),
        max_iterations: 2,
        ..OptimizeParams::default()
    };
    let out = Optimize::run(&params, &[], 1, &silent()).unwrap();
    let r = &out.result;
    let [opt, reference] = &out.datasets[..] else {
        panic!("two datasets, got {}", out.datasets.len())
    };
    assert!(
        opt.name.ends_with("optimize optimized") && reference.name.ends_with("optimize reference")
    );
    for (d, s) in [(opt, &r.optimized), (reference, &r.reference)] {
        let col = |c: &str| d.table.column(c).unwrap();
        assert_eq!(col("t"), &s.t[..]);
        assert_eq!(col("u_vtg"), &s.u_vtg[..]);
        // g/s and mg/s of the series to the kg/s of docs/data-format.md; FSN as `pm`
        for (k, &v) in col("m_f").iter().enumerate() {
            assert!((v * 1e3 - s.m_f[k]).abs() <= 1e-12 * s.m_f[k].abs().max(1.0));
            assert!((col("m_pm")[k] * 1e6 - s.pm[k]).abs() <= 1e-12 * s.pm[k].abs().max(1.0));
        }
        assert_eq!(col("pm"), &s.fsn[..]);
        assert!(
            col("n_e")
                .iter()
                .all(|&n| n == params.resolve().unwrap().transient.speed_rpm)
        );
        let bytes = crate::csv::write(&d.table);
        let back = crate::csv::parse(&bytes, crate::meta::DatasetKind::Transient).unwrap();
        assert_eq!(back, d.table);
    }
}

/// A raw emission model on the virtual bench's base maps (a `qss` run on the static set) with
/// hand-made corrections: NOx rises and PM falls with the air/fuel ratio (gamma_lambda^0.5 and
/// gamma_lambda^-2).
fn bench_model() -> crate::emission_model::RawEmissionModelSpec {
    use crate::emission_model::{CorrectionFormula, RawEmissionModelSpec};
    let (qss, _, _) = crate::optimize::validity::tests::qss();
    let power = |k: f64| CorrectionFormula {
        formula: "gamma_lambda ^ k1".into(),
        inputs: vec!["gamma_lambda".into()],
        parameters: [("k1".to_string(), k)].into(),
        ..Default::default()
    };
    RawEmissionModelSpec::from_qss(&qss, Some(power(0.5)), Some(power(-2.0))).unwrap()
}

#[test]
fn a_fitted_emission_model_is_optimised_and_reported_beside_the_ground_truth() {
    use crate::optimize::emissions::EmissionModelChoice;
    let model = bench_model();
    let params = OptimizeParams {
        inputs: Some(vec!["u_vtg".into(), "u_egr".into()]),
        grid: 0.5,
        grids: Some(vec![0.5]),
        max_iterations: 10,
        emission_model: EmissionModelChoice::Fitted(Box::new(model.clone())),
        ..OptimizeParams::default()
    };
    // The spec round-trips through JSON as an object (the server's resolved form).
    let json = serde_json::to_value(&params).unwrap();
    assert!(json["emission_model"]["points"].is_array());
    let back: OptimizeParams = serde_json::from_value(json).unwrap();
    assert_eq!(back, params);
    let r = optimize(
        &params.resolve().unwrap(),
        &SolverOptions::default(),
        &silent(),
    )
    .unwrap();
    assert!(
        r.optimized_cost < 0.95 * r.reference_cost,
        "{} vs {}",
        r.optimized_cost,
        r.reference_cost
    );
    let truth = r
        .totals_ground_truth
        .as_ref()
        .expect("ground-truth rows with a fitted model");
    // The model's figures are not the ground truth's (a different emission model) ...
    assert!((r.totals[0].totals.m_pm - truth[0].totals.m_pm).abs() > 1e-3 * truth[0].totals.m_pm);
    assert_eq!(r.totals[0].totals.m_f, truth[0].totals.m_f);
    // ... the optimum cuts the model's PM and, the model pointing the right way, the true PM.
    let (model_pm, true_pm) = (r.totals[1].percent.m_pm, truth[1].percent.m_pm);
    assert!(
        model_pm < 90.0 && true_pm < 95.0,
        "PM by the model {model_pm:.1} %, true {true_pm:.1} %"
    );
    // Over the whole horizon too, by the model: the tail keeps the optimum from buying the
    // window's savings with emissions after it.
    let hz = &r.totals_horizon;
    let (j, j_ref) = (emission_total(&hz[1].totals), emission_total(&hz[0].totals));
    assert!(
        j < j_ref,
        "horizon (7.59) by the model {j} vs the reference's {j_ref}: {:?}",
        hz[1].percent
    );
    assert_eq!(r.optimized.nox_model.len(), r.optimized.t.len());
    assert_eq!(r.optimized.pm_model.len(), r.optimized.t.len());
    // With the ground truth there are no model rows or series.
    let plain = solve(&["u_vtg"], 1.0, 1);
    assert!(plain.totals_ground_truth.is_none() && plain.optimized.pm_model.is_empty());
}

#[test]
fn emission_models_the_optimizer_cannot_use_are_refused_with_the_field() {
    use crate::emission_model::StoredMap;
    use crate::optimize::emissions::EmissionModelChoice;
    let refused = |choice: EmissionModelChoice| {
        OptimizeParams {
            emission_model: choice,
            ..OptimizeParams::default()
        }
        .validate()
        .unwrap_err()
    };
    let model = bench_model();
    let mut no_nox = model.clone();
    no_nox.nox = None;
    assert_eq!(
        refused(EmissionModelChoice::Fitted(Box::new(no_nox))).field,
        "params.emission_model.nox"
    );
    // A formula on a column the simulation does not give.
    let mut foreign = model.clone();
    let values = foreign.maps[0].values.clone();
    foreign.maps.push(StoredMap {
        column: "hc_ppm".into(),
        values,
    });
    let pm = foreign.pm.as_mut().unwrap();
    pm.correction.formula = "gamma_hc_ppm ^ k1".into();
    pm.correction.inputs = vec!["gamma_hc_ppm".into()];
    let e = refused(EmissionModelChoice::Fitted(Box::new(foreign)));
    assert_eq!(e.field, "params.emission_model", "{e}");
    assert!(e.message.contains("hc_ppm"), "{e}");
    // An invalid spec is refused below the field.
    let mut broken = model;
    broken.pm.as_mut().unwrap().correction.parameters.clear();
    let e = refused(EmissionModelChoice::Fitted(Box::new(broken)));
    assert!(e.field.starts_with("params.emission_model.pm"), "{e}");
    let e = refused(EmissionModelChoice::Named("m-123".into()));
    assert_eq!(e.field, "params.emission_model");
}

/// The finite-difference oracle for component i at q: fourth-order central differences
/// (Richardson) inside the bounds, third-order one-sided differences at a bound (so an active
/// bound is checked to the same accuracy), each perturbed cost a whole run from the window's
/// opening, at the relative step `h` of the range.
fn difference(problem: &EngineProblem, q: &[f64], f0: f64, i: usize, h: f64) -> f64 {
    let (lb, ub) = problem.bounds();
    let h = h * (ub[i] - lb[i]);
    let at = |k: f64| {
        let mut x = q.to_vec();
        x[i] += k * h;
        problem.cost(&x)
    };
    if q[i] - 2.0 * h >= lb[i] && q[i] + 2.0 * h <= ub[i] {
        (8.0 * (at(1.0) - at(-1.0)) - (at(2.0) - at(-2.0))) / (12.0 * h)
    } else {
        let s = if q[i] + 3.0 * h <= ub[i] { 1.0 } else { -1.0 };
        s * (-11.0 * f0 + 18.0 * at(s) - 9.0 * at(2.0 * s) + 2.0 * at(3.0 * s)) / (6.0 * h)
    }
}

/// The oracle's gradient: per component the differences at relative steps 4e-4 .. 2.5e-5, and
/// the first pair of neighbouring steps that agree to `tol / 4` of the gradient's norm gives
/// the value (`None`: no two agree). Why not one step: the cost carries noise of about 1e-12
/// relative (the torque controller's root is converged to that), which spoils differences at
/// steps below 1e-5 (3e-6 relative at 1e-5 with central differences), and the discrete scheme
/// is not smooth everywhere at larger scales: its C1 clamps and the rail controller's
/// anti-windup switch make kinks, and jumps of 1e-4 relative occur (seen at a fully open VTG
/// 1.5e-4 off the bound), which differences straddle.
fn oracle(problem: &EngineProblem, q: &[f64], tol: f64) -> Vec<Option<f64>> {
    use rayon::prelude::*;
    let f0 = problem.cost(q);
    let steps = [4e-4, 2e-4, 1e-4, 5e-5, 2.5e-5];
    let table: Vec<Vec<f64>> = (0..q.len())
        .into_par_iter()
        .map(|i| {
            steps
                .iter()
                .map(|&h| difference(problem, q, f0, i, h))
                .collect()
        })
        .collect();
    let norm = table.iter().map(|d| d[2] * d[2]).sum::<f64>().sqrt();
    table
        .iter()
        .map(|d| {
            d.windows(2)
                .find(|w| (w[0] - w[1]).abs() <= 0.25 * tol * norm)
                .map(|w| w[1])
        })
        .collect()
}

/// The exact gradient of `spec` at the reference with some parameters moved onto their bounds
/// against the oracle: the same cost bits, every component the oracle resolves within `tol` of
/// the oracle's norm.
fn check_exact_gradient(spec: &OptimizeSpec, tol: f64) {
    check_exact_gradient_resolving(spec, tol, 0.75);
}

/// [`check_exact_gradient`] with the share of the components the oracle must resolve.
fn check_exact_gradient_resolving(spec: &OptimizeSpec, tol: f64, share: f64) {
    let case = EngineCase::new(spec, EngineParams::light_duty(), &silent()).unwrap();
    let par = Parametrisation::new(spec.grids[0], spec.inputs.len());
    let names: Vec<Input> = spec.inputs.iter().map(|i| i.0).collect();
    let problem = EngineProblem {
        case: &case,
        inputs: spec.inputs.clone(),
        par,
        cancel: CancelFlag::new(),
    };
    let (lb, ub) = problem.bounds();
    // The reference's midpoint values, moved by 1e-3 of the range into the interior: at the
    // reference's own values the cost is not generic (on the load step's first u_vtg segment
    // its one-sided slopes differ by about 6e-6, 1e-5 of the gradient's norm, beyond what the
    // curvature explains, and central differences average them), while 1e-3 of the range away
    // the exact gradient and the oracle agree to 1e-7.
    let mut q = par.sample(&|c, t| case.reference(names[c], t));
    for (i, qi) in q.iter_mut().enumerate() {
        let nudged = *qi + 1e-3 * (ub[i] - lb[i]);
        *qi = if *qi > lb[i] && nudged < ub[i] {
            nudged
        } else {
            qi.clamp(lb[i], ub[i])
        };
    }
    // Active bounds: one segment of each input on the bound an optimum goes to (VTG, throttle
    // open, EGR closed, rail pressure up, injection early; the load torque is left free).
    let segments = par.grid.segments;
    for (c, input) in names.iter().enumerate() {
        let i = par.index(c, (c + 1) % segments);
        match input {
            Input::UEgr | Input::USoi => q[i] = lb[i],
            Input::TL => {}
            _ => q[i] = ub[i],
        }
    }
    let (cost, exact) = problem
        .cost_gradient(&q, &CancelFlag::new())
        .expect("an exact gradient");
    assert_eq!(cost, problem.cost(&q), "the recorded run is the f64 run");
    let reference = oracle(&problem, &q, tol);
    let resolved: Vec<(usize, f64)> = reference
        .iter()
        .enumerate()
        .filter_map(|(i, r)| r.map(|r| (i, r)))
        .collect();
    // Every component but a few where the cost is not smooth at any step the oracle tries.
    assert!(
        resolved.len() as f64 >= share * q.len() as f64,
        "{:?} {names:?}: only {} of {} components resolved: {reference:?}",
        spec.case,
        resolved.len(),
        q.len()
    );
    let norm = resolved.iter().map(|(_, g)| g * g).sum::<f64>().sqrt();
    assert!(norm > 0.0 && norm.is_finite(), "{reference:?}");
    for &(i, c) in &resolved {
        let e = exact[i];
        assert!(
            (e - c).abs() <= tol * norm,
            "{:?} {names:?} component {i}: exact {e} vs oracle {c} (norm {norm:.3e}, error {:.2e})",
            spec.case,
            (e - c).abs() / norm
        );
    }
}

fn case_spec(json: &str) -> OptimizeSpec {
    serde_json::from_str::<OptimizeParams>(json)
        .unwrap()
        .resolve()
        .unwrap()
}

#[test]
fn exact_gradients_match_the_difference_oracle_on_table_7_5() {
    // Case 1, the load step: each row of Table 7.5 (the inputs optimised alone and together).
    for inputs in [
        r#"["u_vtg", "u_egr"]"#,
        r#"["p_f"]"#,
        r#"["u_soi"]"#,
        r#"["u_vtg", "u_egr", "p_f", "u_soi"]"#,
    ] {
        let json = format!(r#"{{"inputs": {inputs}, "grid": 0.5, "grids": [0.5]}}"#);
        check_exact_gradient(&case_spec(&json), 1e-6);
    }
}

#[test]
fn exact_gradients_match_the_difference_oracle_on_tables_7_6_and_7_7() {
    // Case 2, the load drop with u_vtg, u_egr, u_thr; case 3, driveability with the load torque.
    check_exact_gradient(
        &case_spec(r#"{"case": "load_drop", "grid": 0.4, "grids": [0.4]}"#),
        1e-6,
    );
    check_exact_gradient(
        &case_spec(r#"{"case": "driveability", "grid": 0.5, "grids": [0.5]}"#),
        1e-6,
    );
}

#[test]
fn exact_gradients_match_the_difference_oracle_with_a_fitted_model() {
    use crate::optimize::emissions::EmissionModelChoice;
    let params = OptimizeParams {
        inputs: Some(vec!["u_vtg".into(), "u_egr".into()]),
        grid: 0.5,
        grids: Some(vec![0.5]),
        emission_model: EmissionModelChoice::Fitted(Box::new(bench_model())),
        ..OptimizeParams::default()
    };
    check_exact_gradient(&params.resolve().unwrap(), 1e-6);
}

#[test]
fn exact_gradients_match_the_difference_oracle_with_the_validity_penalty() {
    // A fitted model with training ranges, which the reference leaves: the cost includes the
    // saturated formulas and the exterior penalty (optimize::validity). The saturation makes
    // the cost C0 where a sample crosses a range bound, which differences straddle at more
    // components: half must resolve (5 of 8 do), and those match to 1e-6.
    use crate::optimize::emissions::EmissionModelChoice;
    let (model, _, _) = crate::optimize::validity::tests::ranged_model();
    let params = OptimizeParams {
        inputs: Some(vec!["u_vtg".into(), "u_egr".into()]),
        grid: 0.5,
        grids: Some(vec![0.5]),
        emission_model: EmissionModelChoice::Fitted(Box::new(model)),
        ..OptimizeParams::default()
    };
    check_exact_gradient_resolving(&params.resolve().unwrap(), 1e-6, 0.5);
}

#[test]
fn the_two_thread_gradient_is_the_one_tape_gradient_on_any_pool() {
    // The exact gradient records the run in two halves on two threads, the second from the
    // f64 state where the first stops, and carries the adjoint of that state back: the same
    // cost bits and the same derivative as the whole run on one tape up to the rounding of
    // the adjoint sums (1e-9 of the norm: the recorded difference Jacobian of the integrator
    // has partials of about 1e7 times the values it differences, which amplifies the rounding
    // of sums taken in another order), on a ground truth and a fitted model, and the same bits
    // on a pool of one thread as on two.
    use crate::optimize::emissions::EmissionModelChoice;
    for emission_model in [
        EmissionModelChoice::default(),
        EmissionModelChoice::Fitted(Box::new(bench_model())),
    ] {
        let spec = OptimizeParams {
            inputs: Some(vec!["u_vtg".into(), "u_egr".into(), "u_soi".into()]),
            grid: 0.5,
            grids: Some(vec![0.5]),
            emission_model,
            ..OptimizeParams::default()
        }
        .resolve()
        .unwrap();
        let case = EngineCase::new(&spec, EngineParams::light_duty(), &silent()).unwrap();
        let par = Parametrisation::new(spec.grids[0], spec.inputs.len());
        let names: Vec<Input> = spec.inputs.iter().map(|i| i.0).collect();
        let mut q = par.sample(&|c, t| case.reference(names[c], t));
        q[1] *= 0.9;
        let cancel = CancelFlag::new();
        let (c1, g1) = case
            .cost_gradient_one_tape(&names, &par, &q, &cancel)
            .unwrap();
        let on = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| case.cost_gradient(&names, &par, &q, &cancel).unwrap())
        };
        let (c2, g2) = on(2);
        assert_eq!(c2.to_bits(), c1.to_bits(), "the same cost bits");
        let norm = g1.iter().map(|g| g * g).sum::<f64>().sqrt();
        assert!(norm > 0.0);
        for (i, (a, b)) in g2.iter().zip(&g1).enumerate() {
            assert!(
                (a - b).abs() <= 1e-9 * norm,
                "component {i}: split {a} vs one tape {b} (norm {norm:.3e})"
            );
        }
        let (c_one, g_one) = on(1);
        assert_eq!(
            (
                c_one.to_bits(),
                g_one.iter().map(|g| g.to_bits()).collect::<Vec<_>>()
            ),
            (
                c2.to_bits(),
                g2.iter().map(|g| g.to_bits()).collect::<Vec<_>>()
            ),
            "the same bits on one thread"
        );
        // a raised flag stops both halves
        let raised = CancelFlag::new();
        raised.cancel();
        assert!(case.cost_gradient(&names, &par, &q, &raised).is_none());
    }
}

#[test]
fn the_tail_returns_the_inputs_continuously_to_the_reference() {
    // The load step's window 0.3-2.3 s on a 0.5 s grid, u_egr at 0.9 on every segment: after
    // t1 the command falls linearly to the reference over the 0.5 s tail (half way at 2.55 s,
    // to within one 2 ms step of the blend), the reference's from 2.8 s on; the cost counts
    // the tail (tail 0 gives a cost over the window alone, which is smaller).
    let spec = spec(&["u_egr"], 0.5, 1);
    assert_eq!(spec.tail, 0.5);
    let case = EngineCase::new(&spec, EngineParams::light_duty(), &silent()).unwrap();
    let par = Parametrisation::new(spec.grids[0], 1);
    let problem = EngineProblem {
        case: &case,
        inputs: spec.inputs.clone(),
        par,
        cancel: CancelFlag::new(),
    };
    let q = vec![0.9; par.n()];
    let run = problem.run(&q).unwrap();
    let reference = case.simulate(&[Input::UEgr], None, None).unwrap();
    let (t, u, u_ref) = (&run.series.t, &run.series.u_egr, &reference.series.u_egr);
    let at = |time: f64| t.iter().position(|&x| (x - time).abs() < 1e-6).unwrap();
    assert_eq!(u[at(2.3) - 1], 0.9);
    let half = at(2.55);
    let mid = 0.5 * (0.9 + u_ref[half]);
    assert!(
        (u[half] - mid).abs() <= (0.9 - u_ref[half]).abs() * 2e-3 / 0.5 * 1.01,
        "u_egr {} at 2.55 s, half way {mid}",
        u[half]
    );
    // Continuous: no step between samples larger than the blend's slope allows (10 ms of 0.5 s).
    let window_end = at(2.3);
    for i in window_end..at(2.8) {
        let slope_bound = (0.9 - u_ref[i]).abs().max((0.9 - u_ref[i + 1]).abs()) * 0.01 / 0.5;
        let moved = (u[i + 1] - u[i]).abs() - (u_ref[i + 1] - u_ref[i]).abs();
        assert!(
            moved <= slope_bound * 1.01 + 1e-12,
            "jump at {} s: {} -> {}",
            t[i],
            u[i],
            u[i + 1]
        );
    }
    for i in at(2.81)..t.len() {
        assert_eq!(u[i], u_ref[i], "at {} s", t[i]);
    }
    let short = EngineCase::new(
        &OptimizeSpec {
            tail: 0.0,
            ..spec.clone()
        },
        EngineParams::light_duty(),
        &silent(),
    )
    .unwrap();
    let window_only = short.cost(&[Input::UEgr], &par, &q, &CancelFlag::new());
    assert!(
        window_only < problem.cost(&q),
        "{window_only} vs {}",
        problem.cost(&q)
    );
}

/// (7.59) with w = 10 from the totals of a row [g]: NOx + w PM.
fn emission_total(t: &crate::mvem::Totals) -> f64 {
    t.m_nox + 10.0 * t.m_pm * 1e-3
}

#[test]
fn horizon_totals_improve_on_the_reference_on_the_load_step_and_the_load_drop() {
    // The default formulation (window cost plus the 0.5 s tail) against the window cost alone
    // (tail 0), 20 iterations per grid of the default refinement. Measured (ours): load step
    // horizon NOx 92 %, PM 66 % (tail 0: 94 %, 83 %), (7.59) over the horizon 80 % of the
    // reference's (tail 0: 89 %); load drop horizon NOx 75 %, PM 119 %, (7.59) 79 % (tail 0:
    // 83 %): the load drop's optimum trades PM for NOx (0.64 -> 0.99 mg in the window, while
    // NOx falls from 0.074 to 0.023 g), which w = 10 prices as a gain.
    let run = |json: &str| solve_case(json);
    let ((step, step0), (drop, drop0)) = rayon::join(
        || {
            rayon::join(
                || run(r#"{"max_iterations": 20}"#),
                || run(r#"{"max_iterations": 20, "tail": 0}"#),
            )
        },
        || {
            rayon::join(
                || run(r#"{"case": "load_drop", "max_iterations": 20}"#),
                || run(r#"{"case": "load_drop", "max_iterations": 20, "tail": 0}"#),
            )
        },
    );
    for (name, r, window_only) in [("load step", &step, &step0), ("load drop", &drop, &drop0)] {
        let h = &r.totals_horizon;
        let (j, j_ref) = (emission_total(&h[1].totals), emission_total(&h[0].totals));
        let j0 = emission_total(&window_only.totals_horizon[1].totals);
        assert!(
            j < 0.9 * j_ref,
            "{name}: horizon (7.59) {j} vs the reference's {j_ref}"
        );
        assert!(
            j < j0,
            "{name}: horizon (7.59) {j} with the tail, {j0} without"
        );
        assert!(h[1].percent.m_nox < 100.0, "{name}: {:?}", h[1].percent);
        assert!(
            (h[1].percent.e_mech - 100.0).abs() < 0.1,
            "{name}: same work"
        );
        // The window's figures still improve on the reference.
        assert!(r.optimized_cost < 0.8 * r.reference_cost, "{name}");
    }
    // The load step's window-end soot: the horizon PM with the tail well below the reference,
    // and below the window-only optimum's.
    let pm = |r: &OptimizeResult| r.totals_horizon[1].percent.m_pm;
    assert!(
        pm(&step) < 75.0 && pm(&step) < pm(&step0) - 5.0,
        "{} vs {}",
        pm(&step),
        pm(&step0)
    );
}

#[test]
fn the_first_grid_starts_from_the_cheaper_of_segment_means_and_midpoints() {
    use crate::optimize::problem::refine;
    // The load step's coarsest grid (5 segments of 0.4 s): both candidates, costed, and the
    // job's first stage starts at the cheaper.
    let spec = spec(&["u_vtg", "u_egr"], 0.4, 1);
    let case = EngineCase::new(&spec, EngineParams::light_duty(), &silent()).unwrap();
    let par = Parametrisation::new(spec.grids[0], 2);
    let names = [Input::UVtg, Input::UEgr];
    let reference = |c: usize, t: f64| case.reference(names[c], t);
    let problem = |par: &Parametrisation| EngineProblem {
        case: &case,
        inputs: spec.inputs.clone(),
        par: *par,
        cancel: CancelFlag::new(),
    };
    let means = problem(&par).cost(&par.segment_means(&reference, 200));
    let midpoints = problem(&par).cost(&par.sample(&reference));
    assert_ne!(means, midpoints);
    let r = refine(
        &spec.grids,
        2,
        &reference,
        problem,
        &SolverOptions {
            max_iterations: 1,
            ..SolverOptions::default()
        },
        &silent(),
    )
    .unwrap();
    assert_eq!(r.stages[0].result.start_cost, means.min(midpoints));
}
