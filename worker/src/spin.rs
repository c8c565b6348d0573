//! The test-only `spin` kind (cargo feature `test-jobs`, never in release builds): spins for a
//! given time reporting progress, then succeeds, fails, panics or aborts, so the end-to-end
//! tests have a job that runs as long as they need and crashes as they need.

use serde::{Deserialize, Serialize};

use crate::method::{DatasetInput, JobError, Method, Output};
use crate::progress::Ctx;
use crate::spec::SpecError;

/// The `spin` kind.
pub struct Spin;

/// Parameters of the test-only `spin` kind.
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

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SpinResult {
    pub spun_seconds: f64,
}

impl Method for Spin {
    const KIND: &'static str = "spin";
    const DATASETS: (usize, usize) = (0, 8);
    type Params = SpinParams;
    type Result = SpinResult;

    fn validate(p: &SpinParams) -> Result<(), SpecError> {
        crate::spec::in_range(p.seconds, 0.0, 600.0, "params.seconds")
    }

    fn run(
        p: &SpinParams,
        _inputs: &[DatasetInput],
        _seed: u64,
        ctx: &Ctx,
    ) -> Result<Output<SpinResult>, JobError> {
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
        Ok(Output::new(SpinResult {
            spun_seconds: p.seconds,
        }))
    }
}
