//! `qss`: the extended quasi-static preprocessing (thesis 5.1-5.2).
//! (Skeleton; the method lands in its own commit.)

use serde::{Deserialize, Serialize};

use crate::job::{DatasetInfo, DatasetInput, JobError, JobOutput};
use crate::progress::Ctx;
use crate::spec::SpecError;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QssParams {
    #[serde(default = "default_outputs")]
    pub outputs: Vec<String>,
    #[serde(default)]
    pub candidates: Option<Vec<String>>,
}

fn default_outputs() -> Vec<String> {
    vec!["nox".into(), "pm".into()]
}

impl QssParams {
    pub fn validate(&self) -> Result<(), SpecError> {
        Ok(())
    }
    pub fn check_inputs(&self, _datasets: &[DatasetInfo]) -> Result<(), SpecError> {
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct QssResult {}

pub fn run(_p: &QssParams, _input: &DatasetInput, _ctx: &Ctx) -> Result<JobOutput, JobError> {
    Err(JobError::Failed("qss is not implemented yet".into()))
}
