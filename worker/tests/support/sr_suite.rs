//! Planted formulas with distractor columns for the `sr` selection suite (shared by
//! `tests/sr_selection.rs` and `benches/sr_operon.rs`): x1..x5 uniform in [0.5, 2], the target a
//! formula of some of them times (1 + noise N(0, 1)), the other columns distractors. A reported
//! formula is *exact* if, with its constants and parameters rounded to 3 significant digits,
//! its predictions on fresh points match the truth's (relative RMS within [`tolerance`]) and
//! it reads exactly the truth's columns.

// Each user needs a part of this file.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::sync::Arc;

use calib_worker::meta::DatasetKind;
use calib_worker::method::{DatasetInput, Method as _};
use calib_worker::progress::{CancelFlag, Ctx, Silent};
use calib_worker::sr::{Sr, SrParams, SrResult};
use calib_worker::table::Table;

use calib_worker::rng::Rng;
use calib_worker::sr::eval::{Data, Evaluator};
use calib_worker::sr::expr::Node;
use calib_worker::sr::format;

/// Input columns of every case.
pub const NAMES: [&str; 5] = ["x1", "x2", "x3", "x4", "x5"];

/// One planted formula.
pub struct Case {
    pub name: &'static str,
    /// Columns the truth reads (indices into [`NAMES`]).
    pub vars: &'static [usize],
    pub f: fn(&[f64]) -> f64,
}

/// The suite: each reachable with + * / exp pow in at most 11 nodes.
pub const CASES: [Case; 8] = [
    Case {
        name: "x1 x2 / x3",
        vars: &[0, 1, 2],
        f: |x| x[0] * x[1] / x[2],
    },
    Case {
        name: "2.5 x1 x2",
        vars: &[0, 1],
        f: |x| 2.5 * x[0] * x[1],
    },
    Case {
        name: "x1^2 x2",
        vars: &[0, 1],
        f: |x| x[0] * x[0] * x[1],
    },
    Case {
        name: "x1 / (x2 + 1)",
        vars: &[0, 1],
        f: |x| x[0] / (x[1] + 1.0),
    },
    Case {
        name: "x1 sqrt(x3)",
        vars: &[0, 2],
        f: |x| x[0] * x[2].sqrt(),
    },
    Case {
        name: "3 x1 + x2 x3",
        vars: &[0, 1, 2],
        f: |x| 3.0 * x[0] + x[1] * x[2],
    },
    Case {
        name: "x2 exp(-x1)",
        vars: &[0, 1],
        f: |x| x[1] * (-x[0]).exp(),
    },
    Case {
        name: "x1 / x2^2",
        vars: &[0, 1],
        f: |x| x[0] / (x[1] * x[1]),
    },
];

/// Relative RMS difference to the truth below which a rounded formula is exact: 3-digit
/// rounding (1e-3) plus a fifth of the noise level (about three standard errors of a
/// fitted constant at 210 rows).
pub fn tolerance(noise: f64) -> f64 {
    1e-3 + 0.2 * noise
}

/// `rows` rows of the case: columns x1..x5 and the noisy target.
pub fn rows(case: &Case, rows: usize, noise: f64, rng: &mut Rng) -> (Vec<Vec<f64>>, Vec<f64>) {
    let xs: Vec<Vec<f64>> = (0..NAMES.len())
        .map(|_| (0..rows).map(|_| rng.range(0.5, 2.0)).collect())
        .collect();
    let y = (0..rows)
        .map(|r| {
            let x: Vec<f64> = xs.iter().map(|c| c[r]).collect();
            (case.f)(&x) * (1.0 + noise * rng.normal())
        })
        .collect();
    (xs, y)
}

/// Training (210), validation (90) and fresh noise-free (500) rows of a case for a seed.
pub struct Split {
    pub train: (Vec<Vec<f64>>, Vec<f64>),
    pub val: (Vec<Vec<f64>>, Vec<f64>),
    pub fresh: (Vec<Vec<f64>>, Vec<f64>),
}

pub fn split(case: &Case, noise: f64, seed: u64) -> Split {
    let mut rng = Rng::derive(seed, &[0x5E1, (noise * 1e4) as u64]);
    Split {
        train: rows(case, 210, noise, &mut rng),
        val: rows(case, 90, noise, &mut rng),
        fresh: rows(case, 500, 0.0, &mut rng),
    }
}

/// `x` rounded to 3 significant digits.
pub fn round3(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    format!("{x:.2e}").parse().expect("a number")
}

/// Relative RMS difference between `f` and `truth`.
pub fn relative_rms(f: &[f64], truth: &[f64]) -> f64 {
    let d: f64 = f.iter().zip(truth).map(|(a, b)| (a - b) * (a - b)).sum();
    let t: f64 = truth.iter().map(|b| b * b).sum();
    (d / t).sqrt()
}

/// How a reported formula compares with the truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    pub exact: bool,
    /// The formula reads a column the truth does not.
    pub distractor: bool,
    /// Relative RMS difference of the rounded formula to the truth on the fresh rows.
    pub error: f64,
}

/// The verdict for a formula that reads `vars` and predicts `f` (constants rounded) on the
/// fresh rows.
pub fn verdict(case: &Case, noise: f64, vars: &[usize], f: &[f64], fresh: &[f64]) -> Verdict {
    let error = relative_rms(f, fresh);
    let distractor = vars.iter().any(|v| !case.vars.contains(v));
    let same_vars = !distractor && case.vars.iter().all(|v| vars.contains(v));
    Verdict {
        exact: same_vars && error.is_finite() && error <= tolerance(noise),
        distractor,
        error,
    }
}

/// calib's reported formula (text and parameters), constants and parameters rounded to 3
/// significant digits, judged on the fresh rows.
pub fn calib_verdict(
    case: &Case,
    noise: f64,
    text: &str,
    parameters: &BTreeMap<String, f64>,
    fresh: &(Vec<Vec<f64>>, Vec<f64>),
) -> Verdict {
    let names: Vec<String> = NAMES.iter().map(|s| s.to_string()).collect();
    let mut e = format::parse(text, &names, 16).expect("reported formulas parse back");
    for n in e.nodes.iter_mut() {
        if let Node::Const(c) = n {
            *c = round3(*c);
        }
    }
    let mut params = vec![0.0; 18];
    for (k, v) in parameters {
        let i: usize = k[1..].parse().expect("k<i>");
        params[i - 1] = round3(*v);
    }
    let refs: Vec<&[f64]> = fresh.0.iter().map(Vec::as_slice).collect();
    let data = Data::new(&refs, &fresh.1);
    let mut f = Vec::new();
    Evaluator::new().predict(&e, &data, &params, &mut f);
    let vars: Vec<usize> = e.vars_used().iter().map(|&v| v as usize).collect();
    verdict(case, noise, &vars, &f, &fresh.1)
}

/// calib's `sr` on a case's training and validation rows (`split` by a flag column, so that
/// the training rows are exactly Operon's), default settings but the population and
/// generations given.
pub fn run_calib(s: &Split, population: usize, generations: usize, seed: u64) -> SrResult {
    let mut cols: Vec<(String, Vec<f64>)> = NAMES
        .iter()
        .enumerate()
        .map(|(i, n)| (n.to_string(), [&s.train.0[i][..], &s.val.0[i][..]].concat()))
        .collect();
    cols.push(("y".into(), [&s.train.1[..], &s.val.1[..]].concat()));
    let n_train = s.train.1.len();
    let flag = (0..n_train + s.val.1.len())
        .map(|r| (r >= n_train) as u8 as f64)
        .collect();
    cols.push(("is_validation".into(), flag));
    let input = DatasetInput {
        id: "suite".into(),
        name: "suite".into(),
        kind: DatasetKind::Table,
        meta: None,
        table: Arc::new(Table::from_columns(cols)),
    };
    let mut p = SrParams::new("y", &NAMES);
    p.split = calib_worker::sr::Split::Column("is_validation".into());
    p.population = population;
    p.generations = generations;
    p.validate().expect("valid params");
    Sr::run(&p, &[input], seed, &Ctx::new(&Silent, CancelFlag::new()))
        .expect("sr runs")
        .result
}
