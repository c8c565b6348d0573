//! What the `sr` and `sr_operon` benches share: the interpreter's tree set, CPU time, and running
//! an `sr` job (included by both with `#[path]`; not a bench of its own).

use std::sync::Arc;

use calib_worker::job::{DatasetInput, JobKind, JobParams, JobResult, JobSpec, run};
use calib_worker::meta::DatasetKind;
use calib_worker::progress::{CancelFlag, Ctx, Silent};
use calib_worker::rng::Rng;
use calib_worker::sr::expr::{Expr, Func};
use calib_worker::sr::tree::Grammar;
use calib_worker::sr::{SrParams, SrResult};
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

/// Runs an `sr` job through the registry, as the service does.
pub fn sr(p: SrParams, inputs: &[DatasetInput], seed: u64) -> SrResult {
    let spec = JobSpec {
        kind: JobKind::Sr,
        datasets: inputs.iter().map(|d| d.id.clone()).collect(),
        params: JobParams::Sr(Box::new(p)),
        seed,
    };
    spec.validate().expect("valid spec");
    match run(&spec, inputs, &Ctx::new(&Silent, CancelFlag::new()))
        .expect("sr runs")
        .result
    {
        JobResult::Sr(r) => *r,
        #[allow(unreachable_patterns)]
        _ => unreachable!(),
    }
}
