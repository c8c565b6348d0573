//! What the `sr`, `sr_operon` and `sr_real` benches share: the interpreter's tree set, CPU time,
//! running an `sr` job and our Python scripts (included with `#[path]`; not a bench of its own).

// Each bench uses a part of this file.
#![allow(dead_code)]

use std::sync::Arc;

use calib_worker::job::{JobKind, JobParams, JobSpec};
use calib_worker::meta::DatasetKind;
use calib_worker::method::{DatasetInput, Method};
use calib_worker::progress::{CancelFlag, Ctx, Silent};
use calib_worker::rng::Rng;
use calib_worker::sr::expr::{Expr, Func};
use calib_worker::sr::tree::Grammar;
use calib_worker::sr::{Sr, SrParams, SrResult};
use calib_worker::table::Table;

/// Process CPU time [s] (user + system) from /proc/self/stat, at the usual 100 ticks/s.
pub fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<f64> = after
        .split_whitespace()
        .map(|x| x.parse().unwrap_or(0.0))
        .collect();
    if f.len() > 12 {
        (f[11] + f[12]) / 100.0
    } else {
        f64::NAN
    }
}

/// `n` columns of `rows` values uniform in [0.5, 2).
pub fn columns(rows: usize, n: usize, rng: &mut Rng) -> Vec<Vec<f64>> {
    (0..n)
        .map(|_| (0..rows).map(|_| rng.range(0.5, 2.0)).collect())
        .collect()
}

/// The interpreter benchmark's data and trees (seed 1): 5 columns of 300 rows, and 2,000 random
/// trees over + - * / exp pow with sizes spread over 1..=35 nodes (mean about 18) rather than
/// grow's many tiny trees.
pub fn interpreter_set() -> (Vec<Vec<f64>>, Vec<Expr>) {
    let mut rng = Rng::new(1);
    let x = columns(300, 5, &mut rng);
    let g = Grammar::new(
        &[
            Func::Add,
            Func::Sub,
            Func::Mul,
            Func::Div,
            Func::Exp,
            Func::Pow,
        ],
        5,
        0,
    );
    let mut trees: Vec<Expr> = Vec::new();
    while trees.len() < 2000 {
        let want = 1 + rng.below(35);
        let e = g.random_tree(&mut rng, 10, 35);
        if e.len() + 2 >= want {
            trees.push(e);
        }
    }
    (x, trees)
}

pub fn dataset(id: &str, cols: Vec<(String, Vec<f64>)>) -> DatasetInput {
    DatasetInput {
        id: id.into(),
        name: id.into(),
        kind: DatasetKind::Table,
        meta: None,
        table: Arc::new(Table::from_columns(cols)),
    }
}

/// Runs an `sr` job with the registry's checks, as the service does.
pub fn sr(p: SrParams, inputs: &[DatasetInput], seed: u64) -> SrResult {
    let spec = JobSpec {
        kind: JobKind::Sr,
        datasets: inputs.iter().map(|d| d.id.clone()).collect(),
        params: JobParams::Sr(Box::new(p.clone())),
        seed,
    };
    spec.validate().expect("valid spec");
    Sr::run(&p, inputs, seed, &Ctx::new(&Silent, CancelFlag::new()))
        .expect("sr runs")
        .result
}

/// Whether `python3 -c "import <module>"` works (the peers' sides skip otherwise).
pub fn python_has(module: &str) -> bool {
    std::process::Command::new("python3")
        .args(["-c", &format!("import {module}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Runs one of our Python scripts and parses the JSON object it prints; `None` (with the
/// reason printed) if it fails.
pub fn python_json(script: &str, args: &[&str]) -> Option<serde_json::Value> {
    let out = std::process::Command::new("python3")
        .arg(script)
        .args(args)
        .output()
        .ok()?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let tail: Vec<&str> = err.lines().rev().take(5).collect();
        println!("   {script} failed ({}): {}", out.status, tail.join(" | "));
        return None;
    }
    let parsed = serde_json::from_slice(&out.stdout);
    if let Err(e) = &parsed {
        println!("   {script}: output is not JSON: {e}");
    }
    parsed.ok()
}
