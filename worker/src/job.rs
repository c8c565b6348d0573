//! The registry: every job kind, listed once, with its typed parameters and result, and the
//! one entry point that runs a job.
//!
//! The server parses a request into a [`JobSpec`] (serde, with unknown fields refused), checks
//! it with [`JobSpec::validate`] and [`JobSpec::check_inputs`] before queueing, and a worker
//! later calls [`run`] on the rayon pool with the datasets loaded. Each kind is a
//! [`Method`](crate::method::Method) of its module; the one `kinds!` table below generates
//! [`JobKind`], [`JobParams`], [`JobResult`] and the dispatch from it, so adding a kind is adding
//! its module and one line here (and its doors in the server and the dashboard). The methods
//! never import this module: what they share is in [`crate::method`].

use std::borrow::Borrow;

use schemars::{Schema, SchemaGenerator};
use serde::{Deserialize, Deserializer, Serialize};

use crate::ivs::{Ivs, IvsParams, IvsResult};
use crate::meta::DatasetKind;
use crate::method::{Method, Output};
use crate::optimize::{Optimize, OptimizeParams, OptimizeResult};
use crate::progress::Ctx;
use crate::qss::{Qss, QssParams, QssResult};
use crate::simulate::{Simulate, SimulateParams, SimulateResult};
use crate::spec::SpecError;
#[cfg(feature = "test-jobs")]
use crate::spin::Spin;
use crate::sr::{Sr, SrParams, SrResult};
use crate::testbench::{Testbench, TestbenchParams, TestbenchResult};
use crate::vsensor::{Vsensor, VsensorParams, VsensorResult};

pub use crate::method::{DatasetInfo, DatasetInput, JobError, NewDataset};
#[cfg(feature = "test-jobs")]
pub use crate::spin::{SpinParams, SpinResult};

/// A finished job: its result in the registry's enum and the datasets it produced.
pub type JobOutput = Output<JobResult>;

/// Generates the registry from one line per kind: `Variant(params) -> result = Method;` (the
/// params and result types as the enums hold them, boxed where large).
macro_rules! kinds {
    ($(
        $(#[doc = $doc:literal])*
        $(#[cfg($cfg:meta)])?
        $kind:ident($params:ty) -> $result:ty = $method:ty;
    )*) => {
        /// Every job kind the service knows (docs/api.md, "Job kinds").
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
        #[serde(rename_all = "snake_case")]
        pub enum JobKind {
            $($(#[doc = $doc])* $(#[cfg($cfg)])? $kind,)*
        }

        impl JobKind {
            pub const ALL: &'static [JobKind] = &[$($(#[cfg($cfg)])? JobKind::$kind,)*];

            pub fn as_str(self) -> &'static str {
                match self {
                    $($(#[cfg($cfg)])? JobKind::$kind => <$method as Method>::KIND,)*
                }
            }

            /// How many input datasets the kind takes: (at least, at most).
            pub fn dataset_count(self) -> (usize, usize) {
                match self {
                    $($(#[cfg($cfg)])? JobKind::$kind => <$method as Method>::DATASETS,)*
                }
            }

            /// The dataset kinds the kind takes ([`Method::INPUT_KINDS`]; empty for a kind
            /// that takes no datasets, `None`: any kind with the needed columns).
            pub fn input_kinds(self) -> Option<&'static [DatasetKind]> {
                let (inputs, datasets) = match self {
                    $($(#[cfg($cfg)])? JobKind::$kind => {
                        (<$method as Method>::INPUT_KINDS, <$method as Method>::DATASETS)
                    })*
                };
                if datasets.1 == 0 { Some(&[]) } else { inputs }
            }

            /// The kind's params schema in `g` (a `$ref` into `g`'s definitions).
            pub fn params_schema(self, g: &mut SchemaGenerator) -> Schema {
                match self {
                    $($(#[cfg($cfg)])? JobKind::$kind => {
                        g.subschema_for::<<$method as Method>::Params>()
                    })*
                }
            }

            /// The kind's result schema in `g` (a `$ref` into `g`'s definitions).
            pub fn result_schema(self, g: &mut SchemaGenerator) -> Schema {
                match self {
                    $($(#[cfg($cfg)])? JobKind::$kind => {
                        g.subschema_for::<<$method as Method>::Result>()
                    })*
                }
            }
        }

        /// Typed parameters, one variant per kind.
        #[derive(Debug, Clone, PartialEq, Serialize)]
        #[serde(untagged)]
        pub enum JobParams {
            $($(#[cfg($cfg)])? $kind($params),)*
        }

        impl JobParams {
            /// Deserializes the `params` object of a job of `kind`. Unknown fields are refused by
            /// each params type (`deny_unknown_fields`); the caller adds the `params.` path prefix.
            pub fn deserialize_for<'de, D: Deserializer<'de>>(
                kind: JobKind,
                d: D,
            ) -> Result<Self, D::Error> {
                Ok(match kind {
                    $($(#[cfg($cfg)])? JobKind::$kind => JobParams::$kind(
                        <<$method as Method>::Params as Deserialize>::deserialize(d)?.into(),
                    ),)*
                })
            }

            pub fn kind(&self) -> JobKind {
                match self {
                    $($(#[cfg($cfg)])? JobParams::$kind(_) => JobKind::$kind,)*
                }
            }

            fn validate(&self) -> Result<(), SpecError> {
                match self {
                    $($(#[cfg($cfg)])? JobParams::$kind(p) => <$method as Method>::validate(p.borrow()),)*
                }
            }

            fn check_inputs(&self, datasets: &[DatasetInfo]) -> Result<(), SpecError> {
                match self {
                    $($(#[cfg($cfg)])? JobParams::$kind(p) => {
                        <$method as Method>::check_inputs(p.borrow(), datasets)
                    })*
                }
            }

            fn run(&self, inputs: &[DatasetInput], seed: u64, ctx: &Ctx) -> Result<JobOutput, JobError> {
                match self {
                    $($(#[cfg($cfg)])? JobParams::$kind(p) => {
                        Ok(<$method as Method>::run(p.borrow(), inputs, seed, ctx)?
                            .map(|r| JobResult::$kind(r.into())))
                    })*
                }
            }
        }

        $(
            $(#[cfg($cfg)])?
            impl From<<$method as Method>::Params> for JobParams {
                fn from(p: <$method as Method>::Params) -> Self {
                    JobParams::$kind(p.into())
                }
            }
        )*

        /// The typed result of a job, one variant per kind.
        #[derive(Debug, Clone, PartialEq, Serialize)]
        #[serde(untagged)]
        pub enum JobResult {
            $($(#[cfg($cfg)])? $kind($result),)*
        }

        impl JobResult {
            pub fn kind(&self) -> JobKind {
                match self {
                    $($(#[cfg($cfg)])? JobResult::$kind(_) => JobKind::$kind,)*
                }
            }
        }
    };
}

kinds! {
    Qss(QssParams) -> QssResult = Qss;
    Ivs(IvsParams) -> Box<IvsResult> = Ivs;
    /// Symbolic regression with calibrated parameters (thesis 4.2, 5.5).
    Sr(Box<SrParams>) -> Box<SrResult> = Sr;
    Simulate(Box<SimulateParams>) -> SimulateResult = Simulate;
    Testbench(TestbenchParams) -> TestbenchResult = Testbench;
    /// The raw emission model as a virtual sensor on a transient (thesis chapter 6).
    Vsensor(Box<VsensorParams>) -> Box<VsensorResult> = Vsensor;
    /// Optimal actuator trajectories in load transients (thesis 7.3-7.4).
    Optimize(Box<OptimizeParams>) -> Box<OptimizeResult> = Optimize;
    /// Test-only: spins for a given time reporting progress (crash-recovery tests).
    #[cfg(feature = "test-jobs")]
    Spin(SpinParams) -> SpinResult = Spin;
}

impl JobKind {
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|k| k.as_str() == s)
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
        self.params.validate()
    }

    /// Checks the parameters against the input datasets (kinds, required columns, metadata).
    /// `datasets` is in the order of `self.datasets`.
    pub fn check_inputs(&self, datasets: &[DatasetInfo]) -> Result<(), SpecError> {
        self.params.check_inputs(datasets)
    }
}

/// Runs a job to the end on the calling thread (which should be on the rayon pool: the
/// methods parallelise with rayon and inherit the pool they are called from).
pub fn run(spec: &JobSpec, inputs: &[DatasetInput], ctx: &Ctx) -> Result<JobOutput, JobError> {
    ctx.check()?;
    spec.params.run(inputs, spec.seed, ctx)
}

#[cfg(test)]
mod tests;
