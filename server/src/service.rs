//! The operations both front doors offer, so REST and gRPC behave alike: upload, submit,
//! cancel and the reads. Errors are the service's [`Error`]s, which each door maps once.

use std::sync::Arc;

use calib_worker::csv;
use calib_worker::job::{DatasetInfo, JobKind};
use calib_worker::meta::{DatasetKind, EngineMeta};
use calib_worker::names;
use serde::Deserialize;
use serde_json::json;

use crate::error::Error;
use crate::events::EventHub;
use crate::runner::Runner;
use crate::spec::{self, SpecRefusal};
use crate::store::Store;
use crate::store::datasets::{DatasetRecord, DeleteError, NewDataset};
use crate::store::jobs::{CancelError, JobRecord};
use crate::store::sweeps::{NewChild, SWEEP_KIND};
use crate::sweep;
use crate::upload::{self, Chunks, UploadLimits};

/// Metadata of an upload (query string of a raw CSV upload, the `meta` part of a multipart one).
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct UploadMeta {
    #[serde(default)]
    pub name: String,
    #[serde(default)]
    pub kind: String,
    /// A built-in engine name.
    #[serde(default)]
    pub engine: Option<String>,
    /// Explicit engine metadata (docs/data-format.md).
    #[serde(default)]
    pub meta: Option<serde_json::Value>,
}

#[derive(Clone)]
pub struct Service {
    pub store: Store,
    pub hub: EventHub,
    pub runner: Option<Arc<Runner>>,
    pub uploads: UploadLimits,
    pub max_attempts: u32,
    pub limits: JobLimits,
    /// How often open event streams send a keep-alive (inside the idle timeout).
    pub keep_alive: std::time::Duration,
    /// Whether the store can write (`/healthz`, gRPC health).
    pub health: crate::health::StoreHealth,
}

/// An upload's metadata after [`Service::check_upload_meta`].
struct CheckedMeta {
    name: String,
    kind: DatasetKind,
    engine: Option<EngineMeta>,
}

/// What one job may cost; submissions whose estimate exceeds a limit are refused.
#[derive(Debug, Clone, Copy)]
pub struct JobLimits {
    /// Wall-clock limit [s] (`--max-job-seconds`), if any.
    pub seconds: Option<f64>,
    /// Estimated peak memory [bytes] (`--max-job-memory`).
    pub memory: usize,
    /// Compute threads a job gets.
    pub threads: usize,
}

impl JobLimits {
    /// Refuses a job whose estimate exceeds a limit, naming the parameter that drives it.
    fn admit(&self, spec: &calib_worker::job::JobSpec, rows: &[usize]) -> Result<(), Error> {
        let e = calib_worker::budget::estimate(spec, rows);
        if e.peak_bytes > self.memory as f64 {
            return Err(invalid(
                e.memory_driver,
                format!(
                    "the job would need about {:.1} GiB of memory, more than this server's limit of {:.1} GiB (--max-job-memory)",
                    e.peak_bytes / f64::from(1u32 << 30),
                    self.memory as f64 / f64::from(1u32 << 30)
                ),
            ));
        }
        let wall = e.core_seconds / self.threads.max(1) as f64;
        if let Some(limit) = self.seconds
            && wall > limit
        {
            return Err(invalid(
                e.time_driver,
                format!(
                    "the job would run for at least {wall:.0} s on {} threads, more than this server's limit of {limit:.0} s (--max-job-seconds)",
                    self.threads
                ),
            ));
        }
        Ok(())
    }
}

fn invalid(field: &str, message: impl Into<String>) -> Error {
    Error::invalid(field, message)
}

/// A job spec in JSON as the worker's typed spec, refused as the service refuses.
fn parse_spec(value: serde_json::Value) -> Result<calib_worker::job::JobSpec, Error> {
    spec::from_value(value).map_err(|r| match r {
        SpecRefusal::Malformed(m) => Error::Malformed(m),
        SpecRefusal::Invalid(e) => Error::Invalid(e),
    })
}

impl Service {
    /// Validates the upload's metadata, then parses the CSV while it arrives and stores it;
    /// `true` when a dataset with the same bytes, name, kind and metadata existed.
    pub async fn upload(
        &self,
        meta: UploadMeta,
        chunks: Chunks<'_>,
    ) -> Result<(DatasetRecord, bool), Error> {
        let meta = self.check_upload_meta(meta)?;
        let _slot = self.uploads.slot().await?;
        let (table, sha256) = upload::parse(meta.kind, &self.uploads, chunks).await?;
        let rec = self
            .store
            .insert_dataset(NewDataset {
                name: &meta.name,
                kind: meta.kind,
                meta: meta.engine.as_ref(),
                sha256,
                table: &table,
                source_job: None,
            })
            .await?;
        Ok(rec)
    }

    /// The name, kind and engine metadata of an upload, checked before any byte is read.
    fn check_upload_meta(&self, meta: UploadMeta) -> Result<CheckedMeta, Error> {
        let name = meta.name.trim().to_string();
        if name.is_empty() {
            return Err(invalid("name", "a dataset needs a non-empty name"));
        }
        names::check(&name, self.uploads.csv.max_name_chars).map_err(|p| {
            invalid(
                "name",
                format!(
                    "dataset name `{}`: {p} (max_name_length)",
                    names::excerpt(&name)
                ),
            )
        })?;
        let kind = match DatasetKind::parse(&meta.kind) {
            Some(k @ (DatasetKind::Static | DatasetKind::Transient | DatasetKind::Table)) => k,
            _ => {
                return Err(invalid(
                    "kind",
                    format!(
                        "kind must be static, transient or table, got `{}`",
                        names::excerpt(&meta.kind)
                    ),
                ));
            }
        };
        let engine = match (meta.engine.as_deref().filter(|e| !e.is_empty()), meta.meta) {
            (Some(_), Some(_)) => {
                return Err(invalid(
                    "engine",
                    "give either `engine` or `meta`, not both",
                ));
            }
            (Some(e), None) => Some(EngineMeta::builtin(e).ok_or_else(|| {
                invalid(
                    "engine",
                    format!(
                        "unknown engine `{}`; built in: {}",
                        names::excerpt(e),
                        EngineMeta::BUILTIN.join(", ")
                    ),
                )
            })?),
            (None, Some(m)) => {
                let m: EngineMeta = serde_path_to_error::deserialize(m).map_err(|e| {
                    let p = e.path().to_string();
                    invalid(
                        &if p == "." {
                            "meta".into()
                        } else {
                            format!("meta.{p}")
                        },
                        e.into_inner().to_string(),
                    )
                })?;
                m.validate("meta")?;
                Some(m)
            }
            (None, None) => None,
        };
        Ok(CheckedMeta { name, kind, engine })
    }

    pub async fn datasets(&self) -> Result<Vec<DatasetRecord>, Error> {
        Ok(self.store.datasets().await?)
    }

    pub async fn dataset(&self, id: &str) -> Result<DatasetRecord, Error> {
        self.store
            .dataset(id)
            .await?
            .ok_or_else(|| Error::not_found("dataset", id))
    }

    pub async fn dataset_csv(&self, id: &str) -> Result<Vec<u8>, Error> {
        let rec = self.dataset(id).await?;
        let table = self.store.load_table(&rec).await?;
        tokio::task::spawn_blocking(move || csv::write(&table))
            .await
            .map_err(Error::internal)
    }

    pub async fn delete_dataset(&self, id: &str) -> Result<(), Error> {
        self.store.delete_dataset(id).await.map_err(|e| match e {
            DeleteError::NotFound(id) => Error::not_found("dataset", &id),
            DeleteError::InUse { id, jobs } => Error::conflict(
                format!("dataset {id} is used by queued or running jobs"),
                json!({"jobs": jobs}),
            ),
            DeleteError::Db(e) => Error::internal(e),
        })
    }

    /// Replaces model ids (`params.model` and `params.combustion_model` of a `vsensor` job,
    /// `params.emission_model` of an `optimize` job) by the models' frozen specs, so the queued
    /// job is self-contained and later model deletions cannot change it. An unknown id is
    /// refused with the field path.
    async fn resolve_model(&self, value: &mut serde_json::Value) -> Result<(), Error> {
        // The fields that take a model id are those the kind's params schema marks
        // (`calib_worker::schema::MODEL_REFERENCE`); a name such as the optimizer's
        // "ground_truth" (the virtual engine's own emissions) stays.
        let Some(kind) = value
            .get("kind")
            .and_then(|k| k.as_str())
            .and_then(JobKind::parse)
        else {
            return Ok(());
        };
        for field in crate::schema::model_fields(kind) {
            let Some(id) = value
                .get("params")
                .and_then(|p| p.get(&field.name))
                .and_then(|m| m.as_str())
                .map(String::from)
            else {
                continue;
            };
            if field.names.contains(&id) {
                continue;
            }
            let path = format!("params.{}", field.name);
            let Some(m) = self.store.model(&id).await? else {
                return Err(Error::unknown(path, "model", &id));
            };
            self.check_model_engine(value, &field.name, &m).await?;
            value["params"][&field.name] =
                serde_json::from_str(&m.spec_json).map_err(Error::internal)?;
        }
        Ok(())
    }

    /// Refuses (at `params.<field>`) a job (today `vsensor`) whose dataset's engine (`meta.name`) is
    /// none of the engines model `m` was made for, naming both, unless the job sets
    /// `params.allow_engine_mismatch: true`. A dataset without engine metadata, or a model
    /// whose engines are not known, is left to the job's own checks.
    async fn check_model_engine(
        &self,
        value: &serde_json::Value,
        field: &str,
        m: &crate::store::models::ModelRecord,
    ) -> Result<(), Error> {
        let allowed = value
            .get("params")
            .and_then(|p| p.get("allow_engine_mismatch"))
            .and_then(|a| a.as_bool())
            .unwrap_or(false);
        let Some(ds) = value
            .get("datasets")
            .and_then(|d| d.get(0))
            .and_then(|d| d.as_str())
        else {
            return Ok(());
        };
        if allowed {
            return Ok(());
        }
        let Some(engine) = self.store.dataset(ds).await?.and_then(|d| d.meta) else {
            return Ok(());
        };
        let engines = self.model_engines(m).await?;
        if engines.is_empty() || engines.contains(&engine.name) {
            return Ok(());
        }
        // Engine names are free text: quoted whole when short and printable, else an excerpt.
        let quote = |n: &str| {
            if n.chars().count() <= 80 && !n.chars().any(names::is_unprintable) {
                format!("`{n}`")
            } else {
                format!("`{}`", names::excerpt(n))
            }
        };
        let made_for: Vec<String> = engines.iter().map(|n| quote(n)).collect();
        Err(invalid(
            &format!("params.{field}"),
            format!(
                "model {} is of engine {}, dataset {ds} of engine {} (set `params.allow_engine_mismatch: true` to run it anyway)",
                m.id,
                made_for.join(", "),
                quote(&engine.name),
            ),
        ))
    }

    /// Parses, validates against the input datasets, and queues a job; a spec with a `sweep`
    /// field queues a sweep and its children instead ([`Service::submit_sweep`]).
    pub async fn submit(&self, mut value: serde_json::Value) -> Result<JobRecord, Error> {
        if let Some(sweep) = value.as_object_mut().and_then(|o| o.remove("sweep")) {
            return self.submit_sweep(value, sweep).await;
        }
        self.resolve_model(&mut value).await?;
        let spec = parse_spec(value)?;
        let (infos, rows) = self.dataset_infos(&spec.datasets).await?;
        spec.check_inputs(&infos)?;
        self.limits.admit(&spec, &rows)?;
        let json = spec::to_json(&spec);
        let rec = self
            .store
            .insert_job(spec.kind.as_str(), &json, &spec.datasets, self.max_attempts)
            .await?;
        let rec = rec.map_err(|missing| Error::unknown("datasets", "dataset", &missing))?;
        if let Some(r) = &self.runner {
            r.wake();
        }
        Ok(rec)
    }

    /// The stored datasets `ids` names, as the job checks see them, with their row counts;
    /// an unknown id is refused at `datasets[i]`.
    async fn dataset_infos(&self, ids: &[String]) -> Result<(Vec<DatasetInfo>, Vec<usize>), Error> {
        let mut infos = Vec::with_capacity(ids.len());
        let mut rows = Vec::with_capacity(ids.len());
        for (i, id) in ids.iter().enumerate() {
            let Some(rec) = self.store.dataset(id).await? else {
                return Err(Error::unknown(format!("datasets[{i}]"), "dataset", id));
            };
            rows.push(rec.rows as usize);
            infos.push(DatasetInfo {
                id: rec.id,
                kind: rec.kind,
                columns: rec.columns,
                meta: rec.meta,
            });
        }
        Ok((infos, rows))
    }

    /// Queues a sweep (docs/api.md, "Sweeps"): `value` is the children's spec, `sweep` what
    /// they vary. Every child is validated, checked against the datasets and admitted as a
    /// job of its own before any is queued; a refusal of a child's inputs names the sweep
    /// field they came from.
    async fn submit_sweep(
        &self,
        value: serde_json::Value,
        sweep: serde_json::Value,
    ) -> Result<JobRecord, Error> {
        let sweep: sweep::SweepSpec = serde_path_to_error::deserialize(sweep).map_err(|e| {
            let p = e.path().to_string();
            let field = if p == "." {
                "sweep".into()
            } else {
                format!("sweep.{p}")
            };
            invalid(&field, e.into_inner().to_string())
        })?;
        let kind = value
            .get("kind")
            .and_then(|k| k.as_str())
            .unwrap_or_default()
            .to_string();
        let mut subsets = sweep::given_subsets(&sweep)?;
        if let Some(front) = &sweep.ivs_front {
            let job = self
                .store
                .job(&front.job)
                .await?
                .ok_or_else(|| Error::unknown("sweep.ivs_front.job", "job", &front.job))?;
            if job.kind != "ivs" || job.state != crate::store::jobs::JobState::Succeeded {
                return Err(invalid(
                    "sweep.ivs_front.job",
                    format!(
                        "job {} is a {} job that is {}, not a succeeded ivs job",
                        job.id,
                        job.kind,
                        job.state.as_str()
                    ),
                ));
            }
            let (_, json) = self.result(&job.id).await?;
            let stored = crate::results::load("ivs", json).await?;
            let calib_worker::job::JobResult::Ivs(ivs) = stored.result else {
                return Err(Error::internal(anyhow::anyhow!(
                    "an ivs result of another kind"
                )));
            };
            subsets = sweep::front_subsets(front, &ivs)?;
        }
        let seed = value.get("seed").and_then(|s| s.as_u64()).unwrap_or(0);
        let plan = sweep::plan(&kind, seed, &sweep, subsets)?;
        let mut children = Vec::with_capacity(plan.len());
        let mut infos = None;
        for child in &plan {
            let mut v = value.clone();
            v["seed"] = json!(child.seed);
            if let Some((inputs, _)) = &child.inputs {
                if !v.get("params").is_some_and(|p| p.is_object()) {
                    v["params"] = json!({});
                }
                v["params"]["inputs"] = json!(inputs);
            }
            let spec = parse_spec(v).map_err(|e| sweep::child_refusal(e, child))?;
            if infos.is_none() {
                infos = Some(self.dataset_infos(&spec.datasets).await?);
            }
            let (infos, rows) = infos.as_ref().expect("loaded above");
            spec.check_inputs(infos)
                .map_err(|e| sweep::child_refusal(Error::from(e), child))?;
            self.limits
                .admit(&spec, rows)
                .map_err(|e| sweep::child_refusal(e, child))?;
            children.push(NewChild {
                kind: spec.kind.as_str().to_string(),
                spec_json: spec::to_json(&spec),
                datasets: spec.datasets.clone(),
            });
        }
        // The parent's spec: the children's (first child's, normalised) with the sweep.
        let mut parent: serde_json::Value =
            serde_json::from_str(&children[0].spec_json).map_err(Error::internal)?;
        parent["sweep"] = serde_json::to_value(&sweep).map_err(Error::internal)?;
        let datasets = children[0].datasets.clone();
        let rec = self
            .store
            .insert_sweep(&parent.to_string(), &datasets, &children, self.max_attempts)
            .await?
            .map_err(|missing| Error::unknown("datasets", "dataset", &missing))?;
        if let Some(r) = &self.runner {
            r.wake();
        }
        Ok(rec)
    }

    /// Jobs, optionally of one state and one kind.
    pub async fn jobs(
        &self,
        state: Option<&str>,
        kind: Option<&str>,
    ) -> Result<Vec<JobRecord>, Error> {
        Ok(self.store.jobs(state, kind).await?)
    }

    /// Jobs, optionally of one state, one kind and one sweep (`parent`, which must exist).
    pub async fn jobs_where(
        &self,
        state: Option<&str>,
        kind: Option<&str>,
        parent: Option<&str>,
    ) -> Result<Vec<JobRecord>, Error> {
        if let Some(p) = parent {
            self.job(p).await?;
        }
        Ok(self.store.jobs_where(state, kind, parent).await?)
    }

    pub async fn job(&self, id: &str) -> Result<JobRecord, Error> {
        self.store
            .job(id)
            .await?
            .ok_or_else(|| Error::not_found("job", id))
    }

    pub async fn cancel(&self, id: &str) -> Result<JobRecord, Error> {
        self.store.request_cancel(id).await.map_err(|e| match e {
            CancelError::NotFound(id) => Error::not_found("job", &id),
            CancelError::Ended(id, state) => Error::conflict(
                format!("job {id} already ended ({state})"),
                json!({"state": state}),
            ),
            CancelError::Db(e) => Error::internal(e),
        })?;
        if let Some(r) = &self.runner {
            r.cancel_local(id);
        }
        self.hub.poke(id);
        self.job(id).await
    }

    /// Whether the store can write (`/healthz`, gRPC health): the reason when it cannot.
    pub async fn check_health(&self) -> Result<(), String> {
        self.health.check(&self.store).await
    }

    /// The result JSON of a succeeded job; 409 before that. A sweep's is gathered from its
    /// children once it ended, whatever its final state.
    pub async fn result(&self, id: &str) -> Result<(JobRecord, String), Error> {
        let job = self.job(id).await?;
        if job.kind == SWEEP_KIND && job.state.is_terminal() {
            let r = sweep::gather(&self.store, &job).await?;
            let json = serde_json::to_string(&r).map_err(Error::internal)?;
            return Ok((job, json));
        }
        match self.store.result(id).await? {
            Some(r) => Ok((job, r)),
            None => Err(Error::conflict(
                format!("job {id} has no result: it is {}", job.state.as_str()),
                json!({"state": job.state.as_str()}),
            )),
        }
    }
}
