//! Job kinds, their typed parameters, and the one entry point that runs a job.
//!
//! The server parses a request into a [`JobSpec`] (serde, with unknown fields refused), checks
//! it with [`JobSpec::validate`] and [`JobSpec::check_inputs`] before queueing, and a worker
//! later calls [`run`] on the rayon pool with the datasets loaded.

use std::sync::Arc;

use serde::{Deserialize, Deserializer, Serialize};

use crate::ivs::{IvsParams, IvsResult};
use crate::meta::{DatasetKind, EngineMeta};
use crate::optimize::params::OptimizeParams;
use crate::optimize::run::OptimizeResult;
use crate::progress::{Cancelled, Ctx};
use crate::qss::{QssParams, QssResult};
use crate::simulate::{SimulateParams, SimulateResult};
use crate::spec::SpecError;
use crate::sr::{SrParams, SrResult};
use crate::table::Table;
use crate::testbench::{TestbenchParams, TestbenchResult};
use crate::vsensor::{VsensorParams, VsensorResult};

/// Every job kind the service knows (api.md, "Job kinds").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobKind {
    Qss,
    Ivs,
    /// Symbolic regression with calibrated parameters (thesis 4.2, 5.5).
    Sr,
    Simulate,
    Testbench,
    /// The raw emission model as a virtual sensor on a transient (thesis chapter 6).
    Vsensor,
    /// Optimal actuator trajectories in load transients (thesis 7.3-7.4).
    Optimize,
    #[cfg(feature = "test-jobs")]
    /// Test-only: spins for a given time reporting progress (crash-recovery tests).
    Spin,
}

impl JobKind {
    pub const ALL: &'static [JobKind] = &[
        JobKind::Qss,
        JobKind::Ivs,
        JobKind::Sr,
        JobKind::Simulate,
        JobKind::Testbench,
        JobKind::Vsensor,
        JobKind::Optimize,
        #[cfg(feature = "test-jobs")]
        JobKind::Spin,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            JobKind::Qss => "qss",
            JobKind::Ivs => "ivs",
            JobKind::Sr => "sr",
            JobKind::Simulate => "simulate",
            JobKind::Testbench => "testbench",
            JobKind::Vsensor => "vsensor",
            JobKind::Optimize => "optimize",
            #[cfg(feature = "test-jobs")]
            JobKind::Spin => "spin",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|k| k.as_str() == s)
    }

    /// How many input datasets the kind takes: (at least, at most).
    pub fn dataset_count(self) -> (usize, usize) {
        match self {
            JobKind::Qss => (1, 1),
            // One dataset per engine (5.10).
            JobKind::Ivs => (1, 8),
            JobKind::Sr => (1, crate::sr::params::MAX_DATASETS),
            JobKind::Simulate => (0, 0),
            JobKind::Testbench => (0, 0),
            JobKind::Vsensor => (1, 1),
            JobKind::Optimize => (0, 0),
            #[cfg(feature = "test-jobs")]
            JobKind::Spin => (0, 8),
        }
    }
}

/// Typed parameters, one variant per kind.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum JobParams {
    Qss(QssParams),
    Ivs(IvsParams),
    Sr(Box<SrParams>),
    Simulate(Box<SimulateParams>),
    Testbench(TestbenchParams),
    Vsensor(Box<VsensorParams>),
    Optimize(Box<OptimizeParams>),
    #[cfg(feature = "test-jobs")]
    Spin(SpinParams),
}

impl JobParams {
    /// Deserializes the `params` object of a job of `kind`. Unknown fields are refused by
    /// each params type (`deny_unknown_fields`); the caller adds the `params.` path prefix.
    pub fn deserialize_for<'de, D: Deserializer<'de>>(
        kind: JobKind,
        d: D,
    ) -> Result<Self, D::Error> {
        Ok(match kind {
            JobKind::Qss => JobParams::Qss(QssParams::deserialize(d)?),
            JobKind::Ivs => JobParams::Ivs(IvsParams::deserialize(d)?),
            JobKind::Sr => JobParams::Sr(Box::new(SrParams::deserialize(d)?)),
            JobKind::Simulate => JobParams::Simulate(Box::new(SimulateParams::deserialize(d)?)),
            JobKind::Testbench => JobParams::Testbench(TestbenchParams::deserialize(d)?),
            JobKind::Vsensor => JobParams::Vsensor(Box::new(VsensorParams::deserialize(d)?)),
            JobKind::Optimize => JobParams::Optimize(Box::new(OptimizeParams::deserialize(d)?)),
            #[cfg(feature = "test-jobs")]
            JobKind::Spin => JobParams::Spin(SpinParams::deserialize(d)?),
        })
    }

    pub fn kind(&self) -> JobKind {
        match self {
            JobParams::Qss(_) => JobKind::Qss,
            JobParams::Ivs(_) => JobKind::Ivs,
            JobParams::Sr(_) => JobKind::Sr,
            JobParams::Simulate(_) => JobKind::Simulate,
            JobParams::Testbench(_) => JobKind::Testbench,
            JobParams::Vsensor(_) => JobKind::Vsensor,
            JobParams::Optimize(_) => JobKind::Optimize,
            #[cfg(feature = "test-jobs")]
            JobParams::Spin(_) => JobKind::Spin,
        }
    }
}

/// A complete, typed job request.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JobSpec {
    pub kind: JobKind,
    pub datasets: Vec<String>,
    pub params: JobParams,
    pub seed: u64,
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

/// The typed result of a job, one variant per kind.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum JobResult {
    Qss(QssResult),
    Ivs(Box<IvsResult>),
    Sr(Box<SrResult>),
    Simulate(SimulateResult),
    Testbench(TestbenchResult),
    Vsensor(Box<VsensorResult>),
    Optimize(Box<OptimizeResult>),
    #[cfg(feature = "test-jobs")]
    Spin(SpinResult),
}

/// A finished job: its result and the datasets it produced.
#[derive(Debug, Clone)]
pub struct JobOutput {
    pub result: JobResult,
    pub datasets: Vec<NewDataset>,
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

impl JobSpec {
    /// Range checks of the parameters, independent of the data.
    pub fn validate(&self) -> Result<(), SpecError> {
        let (lo, hi) = self.kind.dataset_count();
        let n = self.datasets.len();
        if n < lo || n > hi {
            let want = if lo == hi {
                format!("exactly {lo}")
            } else {
                format!("{lo} to {hi}")
            };
            return Err(SpecError::new(
                "datasets",
                format!(
                    "a {} job takes {want} datasets, got {n}",
                    self.kind.as_str()
                ),
            ));
        }
        match &self.params {
            JobParams::Qss(p) => p.validate(),
            JobParams::Ivs(p) => p.validate(),
            JobParams::Sr(p) => p.validate(),
            JobParams::Simulate(p) => p.validate(),
            JobParams::Testbench(p) => p.validate(),
            JobParams::Vsensor(p) => p.validate(),
            JobParams::Optimize(p) => p.validate(),
            #[cfg(feature = "test-jobs")]
            JobParams::Spin(p) => p.validate(),
        }
    }

    /// Checks the parameters against the input datasets (kinds, required columns, metadata).
    /// `datasets` is in the order of `self.datasets`.
    pub fn check_inputs(&self, datasets: &[DatasetInfo]) -> Result<(), SpecError> {
        match &self.params {
            JobParams::Qss(p) => p.check_inputs(datasets),
            JobParams::Ivs(p) => p.check_inputs(datasets),
            JobParams::Sr(p) => p.check_inputs(datasets),
            JobParams::Vsensor(p) => p.check_inputs(datasets),
            JobParams::Simulate(_) | JobParams::Testbench(_) | JobParams::Optimize(_) => Ok(()),
            #[cfg(feature = "test-jobs")]
            JobParams::Spin(_) => Ok(()),
        }
    }
}

/// Runs a job to the end on the calling thread (which should be on the rayon pool: the
/// methods parallelise with rayon and inherit the pool they are called from).
pub fn run(spec: &JobSpec, inputs: &[DatasetInput], ctx: &Ctx) -> Result<JobOutput, JobError> {
    ctx.check()?;
    match &spec.params {
        JobParams::Qss(p) => crate::qss::run(p, &inputs[0], ctx),
        JobParams::Ivs(p) => crate::ivs::run(p, spec.seed, inputs, ctx),
        JobParams::Sr(p) => crate::sr::run(p, inputs, spec.seed, ctx),
        JobParams::Simulate(p) => crate::simulate::run(p, ctx),
        JobParams::Testbench(p) => crate::testbench::run(p, spec.seed, ctx),
        JobParams::Vsensor(p) => crate::vsensor::run(p, &inputs[0], ctx),
        JobParams::Optimize(p) => crate::optimize::run::run(p, ctx),
        #[cfg(feature = "test-jobs")]
        JobParams::Spin(p) => spin(p, ctx),
    }
}

/// Parameters of the test-only `spin` kind.
#[cfg(feature = "test-jobs")]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SpinParams {
    /// How long to run [s].
    #[schemars(range(min = 0.0, max = 600.0))]
    #[schemars(example = 3.0)]
    pub seconds: f64,
    /// Fail with this message at the end instead of succeeding.
    #[serde(default)]
    pub fail: Option<String>,
    /// Panic with this message at the end (a bug in a method).
    #[serde(default)]
    pub panic: Option<String>,
    /// Abort the whole process at the end (a crash no unwinding can catch, such as a stack
    /// overflow).
    #[serde(default)]
    pub abort: bool,
}

#[cfg(feature = "test-jobs")]
impl SpinParams {
    fn validate(&self) -> Result<(), SpecError> {
        crate::spec::in_range(self.seconds, 0.0, 600.0, "params.seconds")
    }
}

#[cfg(feature = "test-jobs")]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SpinResult {
    pub spun_seconds: f64,
}

#[cfg(feature = "test-jobs")]
fn spin(p: &SpinParams, ctx: &Ctx) -> Result<JobOutput, JobError> {
    let start = std::time::Instant::now();
    loop {
        ctx.check()?;
        let el = start.elapsed().as_secs_f64();
        if el >= p.seconds {
            break;
        }
        ctx.report(
            el / p.seconds.max(1e-9),
            "spinning",
            || format!("{el:.1} s of {} s", p.seconds),
            &[("elapsed", el)],
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    if let Some(msg) = &p.fail {
        return Err(JobError::Failed(msg.clone()));
    }
    if let Some(msg) = &p.panic {
        panic!("{msg}");
    }
    if p.abort {
        std::process::abort();
    }
    Ok(JobOutput {
        result: JobResult::Spin(SpinResult {
            spun_seconds: p.seconds,
        }),
        datasets: vec![],
    })
}
