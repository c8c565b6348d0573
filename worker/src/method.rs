//! The method interface: what every job kind is, and the inputs, outputs and errors all kinds
//! share.
//!
//! A method module (`qss`, `ivs`, `sr`, ...) implements [`Method`] on a unit type: its params,
//! its typed result, the checks before queueing and `run`, with one signature for all. The
//! registry ([`crate::job`]) lists each implementation once and is the only module that knows
//! them all; methods import this module, never the registry, so no import cycle runs through
//! the two (`tests/module_graph.rs` checks).

use std::sync::Arc;

use crate::meta::{DatasetKind, EngineMeta};
use crate::progress::{Cancelled, Ctx};
use crate::spec::SpecError;
use crate::table::Table;

/// One job kind: its parameters, its typed result, and how it runs.
pub trait Method {
    /// The kind's name on the wire (`JobKind::as_str`).
    const KIND: &'static str;
    /// How many input datasets the kind takes: (at least, at most).
    const DATASETS: (usize, usize);
    /// The dataset kinds the method takes as input (`None`: any kind with the needed columns;
    /// [`Self::check_inputs`] refuses the others with the field path). A kind that takes no
    /// datasets takes no kind whatever this says.
    const INPUT_KINDS: Option<&'static [DatasetKind]> = None;
    /// The parameters, with their JSON Schema (doc strings, defaults, ranges) for the doors.
    type Params: schemars::JsonSchema;
    /// The typed result, with its JSON Schema.
    type Result: schemars::JsonSchema;

    /// Range checks of the parameters, independent of the data.
    fn validate(params: &Self::Params) -> Result<(), SpecError>;

    /// Checks the parameters against the input datasets (kinds, required columns, metadata);
    /// `datasets` in the order of the job's. Nothing to check by default.
    fn check_inputs(params: &Self::Params, datasets: &[DatasetInfo]) -> Result<(), SpecError> {
        let _ = (params, datasets);
        Ok(())
    }

    /// Runs the method to the end on the calling thread (which should be on the rayon pool:
    /// the methods parallelise with rayon and inherit the pool they are called from). `inputs`
    /// are the loaded datasets in the job's order; `seed` seeds every random choice.
    fn run(
        params: &Self::Params,
        inputs: &[DatasetInput],
        seed: u64,
        ctx: &Ctx,
    ) -> Result<Output<Self::Result>, JobError>;
}

/// What the server knows about an input dataset before loading its rows.
#[derive(Debug, Clone)]
pub struct DatasetInfo {
    pub id: String,
    pub kind: DatasetKind,
    pub columns: Vec<String>,
    pub meta: Option<EngineMeta>,
}

/// An input dataset, loaded.
#[derive(Debug, Clone)]
pub struct DatasetInput {
    pub id: String,
    pub name: String,
    pub kind: DatasetKind,
    pub meta: Option<EngineMeta>,
    pub table: Arc<Table>,
}

/// A dataset a job produces (qss's derived table, the test bench's measurements).
#[derive(Debug, Clone)]
pub struct NewDataset {
    pub name: String,
    pub kind: DatasetKind,
    pub meta: Option<EngineMeta>,
    pub table: Table,
}

/// A finished job: its result and the datasets it produced.
#[derive(Debug, Clone)]
pub struct Output<R> {
    pub result: R,
    pub datasets: Vec<NewDataset>,
}

impl<R> Output<R> {
    /// A result with no datasets.
    pub fn new(result: R) -> Self {
        Output {
            result,
            datasets: vec![],
        }
    }

    /// The same output with the result converted (the registry wraps it in its enum).
    pub fn map<S>(self, f: impl FnOnce(R) -> S) -> Output<S> {
        Output {
            result: f(self.result),
            datasets: self.datasets,
        }
    }
}

/// Why a job did not succeed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JobError {
    #[error("cancelled")]
    Cancelled,
    /// The inputs turned out unusable in a way only the method can see (e.g. no base-map rows).
    #[error("{0}")]
    Invalid(SpecError),
    #[error("{0}")]
    Failed(String),
}

impl From<Cancelled> for JobError {
    fn from(_: Cancelled) -> Self {
        JobError::Cancelled
    }
}

impl From<SpecError> for JobError {
    fn from(e: SpecError) -> Self {
        JobError::Invalid(e)
    }
}

/// The one input of a kind that takes exactly one dataset (refused otherwise, as the
/// registry's count check would).
pub fn single<M: Method>(inputs: &[DatasetInput]) -> Result<&DatasetInput, JobError> {
    match inputs {
        [one] => Ok(one),
        _ => Err(JobError::Invalid(SpecError::new(
            "datasets",
            format!(
                "a {} job takes exactly 1 datasets, got {}",
                M::KIND,
                inputs.len()
            ),
        ))),
    }
}
