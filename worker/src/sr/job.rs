//! The `sr` job kind: its parameters' checks, and the run, one search (`run`) or one per fold
//! and one on all rows (`folds`).

use super::params::{MAX_DATASETS, SrParams};
use super::run::{SrResult, run_bounded};
use crate::method::{self, DatasetInfo, DatasetInput, JobError, Output};
use crate::progress::Ctx;
use crate::spec::SpecError;

/// The `sr` kind.
pub struct Sr;

impl method::Method for Sr {
    const KIND: &'static str = "sr";
    const DATASETS: (usize, usize) = (1, MAX_DATASETS);
    type Params = SrParams;
    type Result = SrResult;

    fn validate(p: &SrParams) -> Result<(), SpecError> {
        p.validate()
    }

    fn check_inputs(p: &SrParams, datasets: &[DatasetInfo]) -> Result<(), SpecError> {
        p.check_inputs(datasets)
    }

    /// Runs an `sr` job on 1..=8 datasets.
    fn run(
        p: &SrParams,
        inputs: &[DatasetInput],
        seed: u64,
        ctx: &Ctx,
    ) -> Result<Output<SrResult>, JobError> {
        match p.folds {
            Some(k) => super::folds::run(p, k, inputs, seed, ctx),
            None => run_bounded(p, inputs, seed, ctx, None),
        }
    }
}
