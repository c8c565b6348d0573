//! The thesis's chapter-5 pipeline on the virtual test bench, through `job::run` with the
//! `JobSpec`s the service would build (shared by `tests/pipeline.rs` and
//! `examples/thesis_ch5.rs`): testbench static sets -> qss on each -> ivs and sr on the derived
//! tables of both engines at once (5.10, 5.5).

#![allow(dead_code)]

use std::sync::Arc;

use calib_worker::ivs::Ivs;
use calib_worker::ivs::{IvsParams, IvsResult};
use calib_worker::job::{JobParams, JobSpec};
use calib_worker::method::{DatasetInfo, DatasetInput, Method, NewDataset, Output};
use calib_worker::progress::{CancelFlag, Ctx, Silent};
use calib_worker::qss::Qss;
use calib_worker::qss::QssParams;
use calib_worker::sr::Sr;
use calib_worker::sr::{SrParams, SrResult};
use calib_worker::testbench::Testbench;
use calib_worker::testbench::TestbenchParams;

/// Validates, checks against the inputs and runs a job of kind `M` as the service does; the
/// method's typed output.
pub fn run_job<M: Method>(
    params: M::Params,
    inputs: &[DatasetInput],
    seed: u64,
) -> Output<M::Result>
where
    M::Params: Clone + Into<JobParams>,
{
    let spec = JobSpec {
        kind: params.clone().into().kind(),
        datasets: inputs.iter().map(|d| d.id.clone()).collect(),
        params: params.clone().into(),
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
    assert_eq!(spec.kind.as_str(), M::KIND);
    M::run(&params, inputs, seed, &Ctx::new(&Silent, CancelFlag::new())).expect("job succeeds")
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
    let out = run_job::<Testbench>(p, &[], seed);
    out.datasets
        .into_iter()
        .enumerate()
        .map(|(i, d)| stored(d, format!("static{i}")))
        .collect()
}

/// The qss derived dataset of a static set (default candidates, both outputs).
pub fn derived(input: &DatasetInput) -> DatasetInput {
    let out = run_job::<Qss>(QssParams::default(), std::slice::from_ref(input), 0);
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
    run_job::<Ivs>(p, datasets, seed).result
}

/// An sr job: one structure over all datasets, parameters per dataset (5.5).
pub fn sr(p: SrParams, datasets: &[DatasetInput], seed: u64) -> SrResult {
    run_job::<Sr>(p, datasets, seed).result
}

/// The best subset of `size` selected inputs on the front, sorted.
pub fn best_of_size(r: &IvsResult, size: usize) -> Vec<String> {
    let mut v = r.of_size(size).expect("evaluated")[0].inputs.clone();
    v.sort();
    v
}
