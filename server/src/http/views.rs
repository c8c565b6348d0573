//! The JSON views of the stored records that the REST routes answer with. The OpenAPI
//! components `Job`, `Dataset` and `Model` are derived from these types (`schemars`), so the
//! document cannot say other than what the routes send; a test validates real answers against
//! them with unknown properties refused.

use calib_worker::meta::{DatasetKind, EngineMeta};
use calib_worker::progress::Progress;
use schemars::JsonSchema;
use serde::Serialize;
use serde_json::Value;

use crate::store::datasets::DatasetRecord;
use crate::store::jobs::{JobRecord, JobState};
use crate::store::models::ModelRecord;

/// A job as the routes show it.
#[derive(Debug, Serialize, JsonSchema)]
#[schemars(rename = "Job", deny_unknown_fields)]
pub struct Job<'a> {
    pub id: &'a str,
    /// The job kind (`qss`, `ivs`, ...).
    pub kind: &'a str,
    pub state: JobState,
    /// The latest progress report (`null` before the job reported any).
    #[schemars(with = "Option<Progress>")]
    pub progress: &'a Value,
    /// Attempts so far (a crashed or requeued run counts).
    pub attempts: u32,
    /// Input dataset ids, in order.
    pub datasets: &'a [String],
    pub created_at: &'a str,
    pub started_at: Option<&'a str>,
    pub finished_at: Option<&'a str>,
    /// Why the job failed.
    pub error: Option<&'a str>,
    pub cancel_requested: bool,
    /// The worker that claimed the latest attempt: its id, host, process id and threads
    /// (`w-... host=... pid=... threads=...`); `null` before any claim.
    pub claimed_by: Option<&'a str>,
    /// The sweep this job is a child of (`null` for a job submitted on its own).
    pub parent: Option<&'a str>,
}

impl<'a> From<&'a JobRecord> for Job<'a> {
    fn from(j: &'a JobRecord) -> Self {
        Job {
            id: &j.id,
            kind: &j.kind,
            state: j.state,
            progress: &j.progress,
            attempts: j.attempts,
            datasets: &j.datasets,
            created_at: &j.created_at,
            started_at: j.started_at.as_deref(),
            finished_at: j.finished_at.as_deref(),
            error: j.error.as_deref(),
            cancel_requested: j.cancel_requested,
            claimed_by: j.claimed_by.as_deref(),
            parent: j.parent.as_deref(),
        }
    }
}

/// One column's statistics (`null`s for a column without finite values).
#[derive(Debug, Serialize, JsonSchema)]
pub struct ColumnSummary<'a> {
    pub name: &'a str,
    pub min: Option<f64>,
    pub max: Option<f64>,
    pub mean: Option<f64>,
    /// The column's unit per docs/data-format.md (`-`: dimensionless); null for a column it
    /// does not name.
    pub unit: Option<&'static str>,
}

/// A dataset as the routes show it: the list view, and with `stats` the full one.
#[derive(Debug, Serialize, JsonSchema)]
#[schemars(rename = "Dataset", deny_unknown_fields)]
pub struct Dataset<'a> {
    pub id: &'a str,
    pub name: &'a str,
    pub kind: DatasetKind,
    pub rows: u64,
    pub columns: &'a [String],
    /// SHA-256 of the bytes the table came from (hex).
    pub sha256: &'a str,
    pub created_at: &'a str,
    /// Engine metadata (docs/data-format.md), when the dataset carries it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub meta: Option<&'a EngineMeta>,
    /// Size of the stored payload [bytes].
    pub bytes: u64,
    /// Where the payload is kept: `blob` (in the database) or `file` (beside a SQLite file).
    pub storage: &'a str,
    /// The job that produced the dataset, for a derived one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source_job: Option<&'a str>,
    /// Per-column statistics (the single-dataset and upload answers).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stats: Option<Vec<ColumnSummary<'a>>>,
    /// On an upload: whether the same dataset was stored before (200) or is new (201).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub existing: Option<bool>,
}

impl<'a> Dataset<'a> {
    /// The list view.
    pub fn summary(d: &'a DatasetRecord) -> Self {
        Dataset {
            id: &d.id,
            name: &d.name,
            kind: d.kind,
            rows: d.rows,
            columns: &d.columns,
            sha256: &d.sha256,
            created_at: &d.created_at,
            meta: d.meta.as_ref(),
            bytes: d.bytes,
            storage: &d.storage,
            source_job: d.source_job.as_deref(),
            stats: None,
            existing: None,
        }
    }

    /// The full view, with per-column statistics.
    pub fn with_stats(d: &'a DatasetRecord) -> Self {
        let stats = d
            .stats
            .iter()
            .map(|(name, s)| ColumnSummary {
                name,
                min: s.map(|s| s.min),
                max: s.map(|s| s.max),
                mean: s.map(|s| s.mean),
                unit: calib_worker::csv::unit_of(name),
            })
            .collect();
        Dataset {
            stats: Some(stats),
            ..Self::summary(d)
        }
    }
}

/// A raw emission model as the routes show it.
#[derive(Debug, Serialize, JsonSchema)]
#[schemars(rename = "Model", deny_unknown_fields)]
pub struct Model<'a> {
    pub id: &'a str,
    pub name: &'a str,
    pub created_at: &'a str,
    /// What the model was made of: the qss job, the sr job and dataset per output, the outputs,
    /// the columns a prediction needs and the engines of the qss job's data.
    pub sources: &'a Value,
    /// The frozen model spec (base maps and correction formulas), in the single-model view.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spec: Option<Value>,
    /// Where the model was fitted and how well (docs/api.md, "Validity ranges of models");
    /// absent for a spec that no longer compiles.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub validity: Option<calib_worker::emission_model::validity::ModelValidity>,
}

impl<'a> Model<'a> {
    pub fn new(m: &'a ModelRecord, with_spec: bool) -> Self {
        Model {
            id: &m.id,
            name: &m.name,
            created_at: &m.created_at,
            sources: &m.sources,
            spec: with_spec.then(|| serde_json::from_str(&m.spec_json).unwrap_or_default()),
            validity: crate::models::validity_of(m),
        }
    }
}

/// `T` as a JSON value (the views serialize infallibly: plain fields and JSON values).
pub fn to_value<T: Serialize>(v: &T) -> Value {
    serde_json::to_value(v).expect("a view serializes")
}
