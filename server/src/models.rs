//! Models as a resource: built from a `qss` job's base maps and the correction formulas of `sr`
//! jobs, stored frozen, and used to predict for any dataset with the needed columns (and by the
//! `vsensor` job). One resource type carries any of the outputs NOx, PM (the raw emission model,
//! thesis 5.8, 5.13) and phi_b50, phi_b90 (the combustion model, 6.5-6.10).

use calib_worker::emission_model::{CorrectionFormula, RawEmissionModel, RawEmissionModelSpec};
use calib_worker::job::JobResult;
use calib_worker::qss::Output;
use serde::Deserialize;
use serde_json::{Value, json};

use crate::error::Error;
use crate::results;
use crate::service::Service;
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
    /// The typed result of job `id`, which must be a succeeded job of `kind`; refusals name
    /// `field` (the request field that gave the id).
    async fn succeeded_result(
        &self,
        id: &str,
        kind: &str,
        field: &str,
    ) -> Result<JobResult, Error> {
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
        Ok(results::load(kind, r).await?.result)
    }

    /// The sr job's best formula with one dataset's parameters (the worker's
    /// [`CorrectionFormula::from_sr`], its refusals at `<field>.dataset` and `<field>.sr_job`).
    async fn formula(&self, src: &FormulaSource, field: &str) -> Result<CorrectionFormula, Error> {
        let sr_field = format!("{field}.sr_job");
        let JobResult::Sr(r) = self.succeeded_result(&src.sr_job, "sr", &sr_field).await? else {
            return Err(Error::internal("an sr job without an sr result"));
        };
        CorrectionFormula::from_sr(&r, src.dataset).map_err(|mut e| {
            e.field = match e.field.as_str() {
                "dataset" => format!("{field}.dataset"),
                _ => sr_field.clone(),
            };
            Error::Invalid(e)
        })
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
        let JobResult::Qss(qss) = self
            .succeeded_result(&new.qss_job, "qss", "qss_job")
            .await?
        else {
            return Err(Error::internal("a qss job without a qss result"));
        };
        let mut outputs = Vec::new();
        for o in Output::ALL {
            let Some(src) = new.source(o) else { continue };
            outputs.push((o, self.formula(src, o.column()).await?));
        }
        // The worker's rules: the base maps of the outputs and of the variables the formulas
        // use, refused (at the output's field) when the qss job has none.
        let spec = RawEmissionModelSpec::from_qss_outputs(&qss, outputs)?;
        let model = RawEmissionModel::new(spec)?;
        let source = |s: Option<&FormulaSource>| {
            s.map(|s| json!({"sr_job": s.sr_job, "dataset": s.dataset}))
        };
        let mut sources = json!({
            "qss_job": new.qss_job,
            "nox": source(new.nox.as_ref()),
            "pm": source(new.pm.as_ref()),
            "outputs": model.outputs().iter().map(|o| o.column()).collect::<Vec<_>>(),
            "required_columns": model.required_columns(),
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

pub fn view(m: &ModelRecord, with_spec: bool) -> Value {
    let mut v =
        json!({"id": m.id, "name": m.name, "created_at": m.created_at, "sources": m.sources});
    if with_spec {
        v["spec"] = serde_json::from_str(&m.spec_json).unwrap_or_default();
    }
    v
}
