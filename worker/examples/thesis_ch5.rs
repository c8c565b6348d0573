//! Thesis chapter 5 on the virtual test bench, end to end through `job::run` with the job specs
//! the service builds: the testbench's static sets of both engines -> `qss` on each -> `ivs` for
//! gamma_nox and gamma_pm with both engines as datasets (5.10), printed like Tables 5.2 and 5.3
//! -> `sr` on the operating point and the best three-input subset of each, one structure with
//! parameters per engine (5.5), printed like Table 5.4 with training and validation R^2.
//!
//! Run: `cargo run --release -p calib-worker --example thesis_ch5` (about 95 s of CPU; 2.5 to
//! 3.5 minutes of wall time on 2 cores shared with other builds: testbench + qss 5 s, ivs
//! 15-40 s per target, sr 30-75 s per target).
//!
//! It printed (seed 1; ivs at the thesis's 500 x 100 with 3 starts, 8,148 and 7,134 networks;
//! sr at 1000 x 100, 25 nodes; validation MSE of gamma [-] light / heavy duty, then R^2):
//!
//! ```text
//! gamma_nox  1  phi_b90                    0.02978 0.03289  0.673 0.604
//!            1  phi_b95                    0.03315 0.03661  0.636 0.559
//!            2  phi_b95, x_co2             0.00471 0.00280  0.948 0.966
//!            2  x_bg, phi_b95              0.00438 0.00334  0.952 0.960
//!            2  phi_b90, x_co2             0.00476 0.00450  0.948 0.946
//!            3  dphi_b10_b50, p_max, m_co2 0.00221 0.00242  0.976 0.971
//!            3  dphi_b10_b50, p_max, m_bg  0.00257 0.00218  0.972 0.974
//!            3  phi_b95, p_max, m_bg       0.00307 0.00253  0.966 0.969
//! gamma_pm   1  dphi_co                    0.01293 0.00924  0.981 0.893
//!            1  q_max                      0.01322 0.01039  0.981 0.880
//!            2  lambda, t_inj              0.00268 0.00164  0.996 0.981
//!            2  t_inj, m_o2                0.00300 0.00236  0.996 0.973
//!            2  p_f, m_o2                  0.00723 0.00139  0.989 0.984
//!            3  lambda_co, t_inj, m_o2     0.00239 0.00043  0.996 0.995
//!            3  l_lo, t_inj, m_o2          0.00236 0.00087  0.997 0.990
//!
//! gamma_nox = (k1 / (gamma_m_co2 + k2))^gamma_p_max * (gamma_p_max * k3)^gamma_dphi_b10_b50 + k4
//!             (15 nodes)    k1      k2      k3      k4    R2 train  R2 val
//!   light duty          4.1819  0.6694 -0.3592  0.0941    0.932    0.970
//!   heavy duty          4.9522  1.2181  0.4625 -0.0285    0.944    0.944
//! gamma_pm = (gamma_t_inj / gamma_m_o2)^(((k1 / p_mf)^(k2 / p_mf) + gamma_lambda_co)
//!            * (k3 + gamma_m_o2^k4))   (19 nodes; p_mf in Pa; the search's tree also had
//!            + exp(-0.5006 p_mf), 0 on the data, which simplification now folds away)
//!                         k1          k2      k3      k4   R2 train  R2 val
//!   light duty       -864902.96  -7029915.3  -0.9010  0.0033   0.988    0.986
//!   heavy duty       -967303.24  -9464942.9  -0.9451 -0.1064   0.978    0.954
//! ```
//!
//! As the thesis's Tables 5.2, 5.3: every good NOx pair is one charge-composition variable
//! (x_bg, x_co2 = const x_bg) with one combustion position; every good PM pair is the oxygen per
//! fuel (lambda, m_o2 ~ lambda_O2) with the rail pressure (t_inj ~ p_f^-1/2 at fixed fuel).
//! As in Table 5.3 the best single PM input is a combustion duration (dphi_co); unlike
//! Table 5.2 (x_air) the best single NOx input here is a combustion position.

#[path = "../tests/support/chapter5.rs"]
mod chapter5;

use std::time::Instant;

use calib_worker::ivs::{IvsParams, IvsResult};
use calib_worker::method::DatasetInput;
use calib_worker::sr::{SrParams, SrResult};

const SEED: u64 = 1;
/// Inputs chosen for sr besides the operating point (thesis 5.4 recommends three).
const CHOSEN: usize = 3;
/// Sizes of the front printed (Tables 5.2, 5.3 show one to three inputs).
const PRINTED_SIZES: usize = 3;

fn main() {
    let start = Instant::now();
    let sets = chapter5::derived_sets(SEED);
    println!(
        "testbench + qss: {} derived sets ({} rows), {} candidate correction factors, {:.1} s",
        sets.len(),
        sets.iter()
            .map(|d| d.table.rows().to_string())
            .collect::<Vec<_>>()
            .join(" + "),
        chapter5::gamma_candidates(&sets).len(),
        start.elapsed().as_secs_f64()
    );
    for target in ["gamma_nox", "gamma_pm"] {
        let t = Instant::now();
        // Thesis scale (5.4): population 500, 100 generations, 3 starts per network.
        let front = chapter5::ivs(target, &sets, IvsParams::new(target), SEED);
        println!(
            "\nivs {target}: {} networks, {} subsets, {:.1} s",
            front.networks_trained,
            front.unique_subsets,
            t.elapsed().as_secs_f64()
        );
        print_front(&front, &sets);

        let mut inputs = front.always_in.clone();
        inputs.extend(front.of_size(CHOSEN).expect("evaluated")[0].inputs.clone());
        let names: Vec<&str> = inputs.iter().map(String::as_str).collect();
        let t = Instant::now();
        let fit = chapter5::sr(SrParams::new(target, &names), &sets, SEED);
        println!(
            "\nsr {target} on {names:?}: {:.1} s",
            t.elapsed().as_secs_f64()
        );
        print_formula(&fit);
    }
    println!("\ntotal {:.1} s", start.elapsed().as_secs_f64());
}

/// The front like Tables 5.2, 5.3: per size, the best subsets with each engine's validation MSE.
fn print_front(r: &IvsResult, sets: &[DatasetInput]) {
    let engines: Vec<&str> = sets
        .iter()
        .map(|d| d.name.split(' ').next().unwrap_or(""))
        .collect();
    println!(
        "  {:<6} {:<58} {:>9} {:>9}  {:>5} {:>5}",
        "size", "inputs", engines[0], engines[1], "R2", "R2"
    );
    for size in r.front.iter().skip(1).take(PRINTED_SIZES) {
        for e in &size.entries {
            let inputs: Vec<&str> = e
                .inputs
                .iter()
                .map(|c| c.trim_start_matches("gamma_"))
                .collect();
            let s: Vec<_> = e.datasets.iter().map(|d| d.score).collect();
            println!(
                "  {:<6} {:<58} {:>9.5} {:>9.5}  {:>5.3} {:>5.3}",
                size.size,
                inputs.join(", "),
                s[0].validation_mse_units,
                s[1].validation_mse_units,
                s[0].r2,
                s[1].r2
            );
        }
    }
}

/// The formula and its parameters per engine like Table 5.4, with R^2.
fn print_formula(s: &SrResult) {
    println!("  {}  ({} nodes)", s.formula.text, s.formula.nodes);
    let mut head = format!("  {:<26}", "engine");
    for k in &s.formula.parameters {
        head += &format!(" {k:>10}");
    }
    println!("{head}  {:>8} {:>8}", "R2 train", "R2 val");
    for d in &s.datasets {
        let mut row = format!("  {:<26}", d.name);
        for k in &s.formula.parameters {
            row += &format!(" {:>10.4}", d.parameters[k]);
        }
        let val = d.validation.as_ref().map_or(f64::NAN, |v| v.r2);
        println!("{row}  {:>8.3} {:>8.3}", d.train.r2, val);
    }
}
