//! Models as a resource: built from a `qss` job's base maps and the correction formulas of `sr`
//! jobs, stored frozen, and used to predict for any dataset with the needed columns (and by the
//! `vsensor` job). One resource type carries any of the outputs NOx, PM (the raw emission model,
//! thesis 5.8, 5.13) and phi_b50, phi_b90 (the combustion model, 6.5-6.10).

use calib_worker::emission_model::validity::ModelValidity;
use calib_worker::emission_model::{CorrectionFormula, RawEmissionModel, RawEmissionModelSpec};
use calib_worker::job::JobResult;
use calib_worker::names;
use calib_worker::qss::Output;
use serde::Deserialize;
use serde_json::{Value, json};

use crate::error::Error;
use crate::results;
use crate::service::Service;
use crate::store::jobs::JobRecord;
use crate::store::models::ModelRecord;

/// `POST /api/v1/models` body.
#[derive(Debug, Clone, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NewModel {
    pub name: String,
    /// The `qss` job whose base maps the model uses.
    pub qss_job: String,
    #[serde(default)]
    pub nox: Option<FormulaSource>,
    #[serde(default)]
    pub pm: Option<FormulaSource>,
    /// Combustion model outputs: sr jobs on `gamma_dphi_soi_b50` / `gamma_dphi_soi_b90` of a
    /// qss job run with these outputs.
    #[serde(default)]
    pub phi_b50: Option<FormulaSource>,
    #[serde(default)]
    pub phi_b90: Option<FormulaSource>,
}

impl NewModel {
    fn source(&self, o: Output) -> Option<&FormulaSource> {
        match o {
            Output::Nox => self.nox.as_ref(),
            Output::Pm => self.pm.as_ref(),
            Output::PhiB50 => self.phi_b50.as_ref(),
            Output::PhiB90 => self.phi_b90.as_ref(),
        }
    }
}

/// A correction formula: the best formula of an `sr` job with one dataset's (engine's) parameters.
#[derive(Debug, Clone, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FormulaSource {
    pub sr_job: String,
    /// Index of the dataset (engine) in the sr job whose parameters to take; default 0.
    #[serde(default)]
    pub dataset: usize,
}

fn invalid(field: &str, message: impl Into<String>) -> Error {
    Error::invalid(field, message)
}

impl Service {
    /// Job `id` and its typed result; it must be a succeeded job of `kind`; refusals name
    /// `field` (the request field that gave the id).
    async fn succeeded_result(
        &self,
        id: &str,
        kind: &str,
        field: &str,
    ) -> Result<(JobRecord, JobResult), Error> {
        let job = self
            .store
            .job(id)
            .await?
            .ok_or_else(|| Error::unknown(field, "job", id))?;
        if job.kind != kind {
            return Err(invalid(
                field,
                format!("job {id} is a {} job, not {kind}", job.kind),
            ));
        }
        let r = self.store.result(id).await?.ok_or_else(|| {
            invalid(
                field,
                format!("job {id} has not succeeded ({})", job.state.as_str()),
            )
        })?;
        Ok((job, results::load(kind, r).await?.result))
    }

    /// The sr job's best formula for `output` with one dataset's parameters (the worker's
    /// [`CorrectionFormula::from_sr`], its refusals at `<field>.dataset` and `<field>.sr_job`).
    /// Refused at `<field>.sr_job`: an sr job whose target is not the output's correction
    /// factor in the qss job's derived table ([`Output::gamma_name`]: `gamma_nox` for `nox`,
    /// `gamma_dphi_soi_b50` for `phi_b50`). Also the sr job's datasets, for
    /// [`Self::check_fitted_on`].
    async fn formula(
        &self,
        src: &FormulaSource,
        output: Output,
    ) -> Result<(CorrectionFormula, Vec<String>), Error> {
        let field = output.column();
        let sr_field = format!("{field}.sr_job");
        let (job, JobResult::Sr(r)) = self.succeeded_result(&src.sr_job, "sr", &sr_field).await?
        else {
            return Err(Error::internal("an sr job without an sr result"));
        };
        let expected = output.gamma_name();
        if r.settings.target != expected {
            return Err(invalid(
                &sr_field,
                format!(
                    "sr job {} models `{}`; the {field} output needs an sr job on `{expected}` (the correction factor of {field} in the qss job's derived table)",
                    src.sr_job,
                    names::excerpt(&r.settings.target)
                ),
            ));
        }
        let f = CorrectionFormula::from_sr(&r, src.dataset).map_err(|mut e| {
            e.field = match e.field.as_str() {
                "dataset" => format!("{field}.dataset"),
                _ => sr_field.clone(),
            };
            Error::Invalid(e)
        })?;
        Ok((f, job.datasets))
    }

    /// Refuses (at `<output>.sr_job`) an sr job whose dataset `src.dataset` (the one whose
    /// parameters the model takes) the qss job `qss_job` did not produce: its correction
    /// factors are relative to other base maps than the ones the model uses. The job's other
    /// datasets may come from other engines' qss jobs (one structure, parameters per engine,
    /// thesis Sec. 5.5).
    async fn check_fitted_on(
        &self,
        output: Output,
        src: &FormulaSource,
        datasets: &[String],
        qss_job: &str,
    ) -> Result<(), Error> {
        let sr_field = format!("{}.sr_job", output.column());
        let chosen = datasets.iter().enumerate().skip(src.dataset).take(1);
        for (i, id) in chosen {
            let source = self.store.dataset(id).await?.and_then(|d| d.source_job);
            if source.as_deref() != Some(qss_job) {
                let origin = match &source {
                    Some(j) => format!("was produced by job {j}"),
                    None => "was not produced by a job".to_string(),
                };
                return Err(invalid(
                    &sr_field,
                    format!(
                        "sr job {}'s dataset {id} (datasets[{i}]) {origin}, not by the qss job {qss_job}: the formula must be fitted on the correction factors of the qss job whose base maps the model uses",
                        src.sr_job
                    ),
                ));
            }
        }
        Ok(())
    }

    pub async fn create_model(&self, body: Value) -> Result<ModelRecord, Error> {
        let new: NewModel = serde_path_to_error::deserialize(body).map_err(|e| {
            let p = e.path().to_string();
            invalid(if p == "." { "." } else { &p }, e.into_inner().to_string())
        })?;
        if new.name.trim().is_empty() {
            return Err(invalid("name", "a model needs a non-empty name"));
        }
        if Output::ALL.iter().all(|&o| new.source(o).is_none()) {
            return Err(invalid(
                "nox",
                "give a correction formula for at least one output: nox, pm (emissions), phi_b50, phi_b90 (combustion)",
            ));
        }
        let (qss_rec, JobResult::Qss(qss)) = self
            .succeeded_result(&new.qss_job, "qss", "qss_job")
            .await?
        else {
            return Err(Error::internal("a qss job without a qss result"));
        };
        let mut outputs = Vec::new();
        let mut fitted_on = Vec::new();
        for o in Output::ALL {
            let Some(src) = new.source(o) else { continue };
            let (mut f, datasets) = self.formula(src, o).await?;
            if let Some(q) = f.quality.as_mut() {
                q.engine = self
                    .engines_of(std::slice::from_ref(&q.dataset_id))
                    .await?
                    .pop();
            }
            outputs.push((o, f));
            fitted_on.push((o, src, datasets));
        }
        // The worker's rules: the base maps of the outputs and of the variables the formulas
        // use, refused (at the output's field) when the qss job has none.
        let spec = RawEmissionModelSpec::from_qss_outputs(&qss, outputs)?;
        let model = RawEmissionModel::new(spec)?;
        for (o, src, datasets) in fitted_on {
            self.check_fitted_on(o, src, &datasets, &new.qss_job)
                .await?;
        }
        let source = |s: Option<&FormulaSource>| {
            s.map(|s| json!({"sr_job": s.sr_job, "dataset": s.dataset}))
        };
        let mut sources = json!({
            "qss_job": new.qss_job,
            "nox": source(new.nox.as_ref()),
            "pm": source(new.pm.as_ref()),
            "outputs": model.outputs().iter().map(|o| o.column()).collect::<Vec<_>>(),
            "required_columns": model.required_columns(),
            "engines": self.engines_of(&qss_rec.datasets).await?,
        });
        for o in [Output::PhiB50, Output::PhiB90] {
            if let Some(s) = new.source(o) {
                sources[o.column()] = source(Some(s)).expect("given");
            }
        }
        let spec_json = serde_json::to_string(model.spec()).map_err(Error::internal)?;
        Ok(self
            .store
            .insert_model(new.name.trim(), &spec_json, &sources)
            .await?)
    }

    /// The distinct engine names (`meta.name`) of these datasets, in order; datasets without
    /// engine metadata (or no longer stored) add none.
    pub(crate) async fn engines_of(&self, datasets: &[String]) -> Result<Vec<String>, Error> {
        let mut engines: Vec<String> = Vec::new();
        for id in datasets {
            if let Some(name) = self
                .store
                .dataset(id)
                .await?
                .and_then(|d| d.meta)
                .map(|m| m.name)
                && !engines.contains(&name)
            {
                engines.push(name);
            }
        }
        Ok(engines)
    }

    /// The engines a stored model was made for: `sources.engines`, or for a model stored
    /// before that was recorded, the engines of its qss job's datasets.
    pub(crate) async fn model_engines(&self, m: &ModelRecord) -> Result<Vec<String>, Error> {
        if let Some(list) = m.sources.get("engines").and_then(Value::as_array) {
            return Ok(list
                .iter()
                .filter_map(|v| v.as_str().map(String::from))
                .collect());
        }
        let Some(qss) = m.sources.get("qss_job").and_then(Value::as_str) else {
            return Ok(vec![]);
        };
        match self.store.job(qss).await? {
            Some(job) => self.engines_of(&job.datasets).await,
            None => Ok(vec![]),
        }
    }

    pub async fn model(&self, id: &str) -> Result<ModelRecord, Error> {
        self.store
            .model(id)
            .await?
            .ok_or_else(|| Error::not_found("model", id))
    }

    pub async fn models(&self) -> Result<Vec<ModelRecord>, Error> {
        Ok(self.store.models().await?)
    }

    pub async fn delete_model(&self, id: &str) -> Result<(), Error> {
        if self.store.delete_model(id).await? {
            Ok(())
        } else {
            Err(Error::not_found("model", id))
        }
    }

    /// Predicts the model's outputs (NOx, PM, phi_b50, phi_b90) for every row of a dataset, next to
    /// the quasi-static (base-map) estimate.
    pub async fn predict(&self, model_id: &str, dataset_id: &str) -> Result<Value, Error> {
        let model = self.model(model_id).await?;
        let rec = self
            .store
            .dataset(dataset_id)
            .await?
            .ok_or_else(|| Error::unknown("dataset", "dataset", dataset_id))?;
        let meta = rec.meta.clone().ok_or_else(|| {
            invalid(
                "dataset",
                format!("dataset {dataset_id} has no engine metadata"),
            )
        })?;
        let table = self.store.load_table(&rec).await?;
        let spec: RawEmissionModelSpec =
            serde_json::from_str(&model.spec_json).map_err(Error::internal)?;
        let prediction = tokio::task::spawn_blocking(move || {
            let m = RawEmissionModel::new(spec)?;
            m.predict(&table, &meta)
        })
        .await
        .map_err(Error::internal)?
        .map_err(|mut e| {
            if e.field.is_empty() || !e.field.starts_with("dataset") {
                e.field = format!("dataset.{}", e.field);
            }
            Error::Invalid(e)
        })?;
        serde_json::to_value(prediction).map_err(Error::internal)
    }
}

/// Where a stored model was fitted and how well ([`RawEmissionModel::validity`]: the base-map
/// region, each formula input's training range and the formulas' quality figures) as JSON;
/// `None` for a spec that no longer compiles. Models stored before ranges and quality were
/// recorded have the region and empty `inputs`, `quality` null.
pub fn validity_of(m: &ModelRecord) -> Option<ModelValidity> {
    let spec: RawEmissionModelSpec = serde_json::from_str(&m.spec_json).ok()?;
    Some(RawEmissionModel::new(spec).ok()?.validity())
}
