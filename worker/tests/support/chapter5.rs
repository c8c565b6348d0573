//! The thesis's chapter-5 pipeline on the virtual test bench, through `job::run` with the
//! `JobSpec`s the service would build (shared by `tests/pipeline.rs` and
//! `examples/thesis_ch5.rs`): testbench static sets -> qss on each -> ivs and sr on the derived
//! tables of both engines at once (5.10, 5.5).

#![allow(dead_code)]

use std::sync::Arc;

use calib_worker::ivs::{IvsParams, IvsResult};
use calib_worker::job::{
    DatasetInfo, DatasetInput, JobOutput, JobParams, JobResult, JobSpec, NewDataset, run,
};
use calib_worker::progress::{CancelFlag, Ctx, Silent};
use calib_worker::qss::QssParams;
use calib_worker::sr::{SrParams, SrResult};
use calib_worker::testbench::TestbenchParams;

/// Validates, checks against the inputs and runs a job as the service does.
pub fn run_job(params: JobParams, inputs: &[DatasetInput], seed: u64) -> JobOutput {
    let spec = JobSpec {
        kind: params.kind(),
        datasets: inputs.iter().map(|d| d.id.clone()).collect(),
        params,
        seed,
    };
    spec.validate().expect("valid spec");
    let infos: Vec<DatasetInfo> = inputs
        .iter()
        .map(|d| DatasetInfo {
            id: d.id.clone(),
            kind: d.kind,
            columns: d.table.names().iter().map(|s| s.to_string()).collect(),
            meta: d.meta.clone(),
        })
        .collect();
    spec.check_inputs(&infos).expect("inputs fit the spec");
    assert_eq!(spec.kind, spec.params.kind());
    run(&spec, inputs, &Ctx::new(&Silent, CancelFlag::new())).expect("job succeeds")
}

fn stored(d: NewDataset, id: String) -> DatasetInput {
    DatasetInput {
        id,
        name: d.name,
        kind: d.kind,
        meta: d.meta,
        table: Arc::new(d.table),
    }
}

/// The static sets of both built-in engines (light duty first), as the testbench job makes them.
pub fn static_sets(seed: u64) -> Vec<DatasetInput> {
    let p = TestbenchParams {
        transients: false,
        ..TestbenchParams::default()
    };
    let out = run_job(JobParams::Testbench(p), &[], seed);
    assert!(matches!(out.result, JobResult::Testbench(_)));
    out.datasets
        .into_iter()
        .enumerate()
        .map(|(i, d)| stored(d, format!("static{i}")))
        .collect()
}

/// The qss derived dataset of a static set (default candidates, both outputs).
pub fn derived(input: &DatasetInput) -> DatasetInput {
    let out = run_job(
        JobParams::Qss(QssParams::default()),
        std::slice::from_ref(input),
        0,
    );
    let d = out
        .datasets
        .into_iter()
        .next()
        .expect("qss writes a derived dataset");
    stored(d, format!("{} qss", input.id))
}

/// Both engines' derived datasets (light duty first).
pub fn derived_sets(seed: u64) -> Vec<DatasetInput> {
    static_sets(seed).iter().map(derived).collect()
}

/// The correction factors gamma_u of the process variables (not of the outputs) present in
/// every dataset: the thesis's 40 potential inputs (5.3).
pub fn gamma_candidates(datasets: &[DatasetInput]) -> Vec<String> {
    datasets[0]
        .table
        .names()
        .iter()
        .filter(|n| n.starts_with("gamma_") && **n != "gamma_nox" && **n != "gamma_pm")
        .filter(|n| datasets.iter().all(|d| d.table.has(n)))
        .map(|n| n.to_string())
        .collect()
}

/// An ivs job on the correction factors of both engines' derived datasets (5.10).
pub fn ivs(target: &str, datasets: &[DatasetInput], p: IvsParams, seed: u64) -> IvsResult {
    let p = IvsParams {
        target: target.into(),
        candidates: Some(gamma_candidates(datasets)),
        ..p
    };
    match run_job(JobParams::Ivs(p), datasets, seed).result {
        JobResult::Ivs(r) => *r,
        _ => unreachable!("an ivs job returns an ivs result"),
    }
}

/// An sr job: one structure over all datasets, parameters per dataset (5.5).
pub fn sr(p: SrParams, datasets: &[DatasetInput], seed: u64) -> SrResult {
    match run_job(JobParams::Sr(Box::new(p)), datasets, seed).result {
        JobResult::Sr(r) => *r,
        _ => unreachable!("an sr job returns an sr result"),
    }
}

/// The best subset of `size` selected inputs on the front, sorted.
pub fn best_of_size(r: &IvsResult, size: usize) -> Vec<String> {
    let mut v = r.front[size].entries[0].inputs.clone();
    v.sort();
    v
}
