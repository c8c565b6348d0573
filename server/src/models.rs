//! Models as a resource: built from a `qss` job's base maps and the correction formulas of `sr`
//! jobs, stored frozen, and used to predict for any dataset with the needed columns (and by the
//! `vsensor` job). One resource type carries any of the outputs NOx, PM (the raw emission model,
//! thesis 5.8, 5.13) and phi_b50, phi_b90 (the combustion model, 6.5-6.10).

use calib_worker::emission_model::{
    CorrectionFormula, OutputSpec, RawEmissionModel, RawEmissionModelSpec, StoredMap,
};
use calib_worker::qss::Output;
use calib_worker::spec::SpecError;
use serde::Deserialize;
use serde_json::{Value, json};

use crate::http::error::ApiError;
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

fn invalid(field: &str, message: impl Into<String>) -> ApiError {
    ApiError::spec(SpecError::new(field, message))
}

impl Service {
    async fn succeeded_result(&self, id: &str, kind: &str, field: &str) -> Result<Value, ApiError> {
        let job = self.store.job(id).await?.ok_or_else(|| {
            let mut e = SpecError::new(field, format!("no job with id `{id}`"));
            e.unknown_id = Some(id.to_string());
            ApiError::spec(e)
        })?;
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
        serde_json::from_str(&r).map_err(ApiError::internal)
    }

    /// The sr job's best formula with one dataset's parameters.
    async fn formula(
        &self,
        src: &FormulaSource,
        field: &str,
    ) -> Result<CorrectionFormula, ApiError> {
        let r = self
            .succeeded_result(&src.sr_job, "sr", &format!("{field}.sr_job"))
            .await?;
        let fit = r
            .pointer(&format!("/datasets/{}", src.dataset))
            .ok_or_else(|| {
                let n = r["datasets"].as_array().map_or(0, Vec::len);
                invalid(
                    &format!("{field}.dataset"),
                    format!(
                        "the sr job has {n} dataset(s); index {} is out of range",
                        src.dataset
                    ),
                )
            })?;
        if r.pointer("/settings/lags")
            .and_then(Value::as_object)
            .is_some_and(|l| !l.is_empty())
        {
            return Err(invalid(
                &format!("{field}.sr_job"),
                "a raw emission model uses static formulas; this sr job used lagged inputs",
            ));
        }
        serde_json::from_value(json!({
            "formula": r.pointer("/formula/text").cloned().unwrap_or_default(),
            "inputs": r.pointer("/settings/inputs").cloned().unwrap_or_default(),
            "parameters": fit.get("parameters").cloned().unwrap_or_default(),
        }))
        .map_err(ApiError::internal)
    }

    pub async fn create_model(&self, body: Value) -> Result<ModelRecord, ApiError> {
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
        let qss = self
            .succeeded_result(&new.qss_job, "qss", "qss_job")
            .await?;
        let map = |column: &str| -> Option<Vec<f64>> {
            qss["maps"]
                .as_array()?
                .iter()
                .find(|m| m["column"] == column)?["values"]
                .as_array()?
                .iter()
                .map(Value::as_f64)
                .collect()
        };
        let points = serde_json::from_value(qss["points"].clone()).map_err(ApiError::internal)?;
        let triangles =
            serde_json::from_value(qss["triangles"].clone()).map_err(ApiError::internal)?;
        let mut spec = RawEmissionModelSpec {
            points,
            triangles,
            ..Default::default()
        };
        for o in Output::ALL {
            let Some(src) = new.source(o) else { continue };
            let field = o.column();
            let correction = self.formula(src, field).await?;
            let column = o.map_name();
            let base_values = map(column).ok_or_else(|| {
                invalid(field, format!("the qss job has no base map of `{column}`"))
            })?;
            *spec.output_mut(o) = Some(OutputSpec {
                base_values,
                correction,
            });
        }
        // The base maps of the variables the formulas use (gamma_<u> needs u's map).
        let mut maps = Vec::new();
        for o in spec.outputs() {
            let o = spec.output(o).expect("listed");
            for input in &o.correction.inputs {
                if let Some(u) = input.strip_prefix("gamma_")
                    && !maps.iter().any(|m: &StoredMap| m.column == u)
                    && let Some(values) = map(u)
                {
                    maps.push(StoredMap {
                        column: u.to_string(),
                        values,
                    });
                }
            }
        }
        spec.maps = maps;
        let model = RawEmissionModel::new(spec).map_err(ApiError::spec)?;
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
        let spec_json = serde_json::to_string(model.spec()).map_err(ApiError::internal)?;
        Ok(self
            .store
            .insert_model(new.name.trim(), &spec_json, &sources)
            .await?)
    }

    pub async fn model(&self, id: &str) -> Result<ModelRecord, ApiError> {
        self.store
            .model(id)
            .await?
            .ok_or_else(|| ApiError::not_found("model", id))
    }

    /// Predicts the model's outputs (NOx, PM, phi_b50, phi_b90) for every row of a dataset, next to
    /// the quasi-static (base-map) estimate.
    pub async fn predict(&self, model_id: &str, dataset_id: &str) -> Result<Value, ApiError> {
        let model = self.model(model_id).await?;
        let rec = self.store.dataset(dataset_id).await?.ok_or_else(|| {
            let mut e = SpecError::new("dataset", format!("no dataset with id `{dataset_id}`"));
            e.unknown_id = Some(dataset_id.to_string());
            ApiError::spec(e)
        })?;
        let meta = rec.meta.clone().ok_or_else(|| {
            invalid(
                "dataset",
                format!("dataset {dataset_id} has no engine metadata"),
            )
        })?;
        let table = self.store.load_table(&rec).await?;
        let spec: RawEmissionModelSpec =
            serde_json::from_str(&model.spec_json).map_err(ApiError::internal)?;
        let prediction = tokio::task::spawn_blocking(move || {
            let m = RawEmissionModel::new(spec)?;
            m.predict(&table, &meta)
        })
        .await
        .map_err(ApiError::internal)?
        .map_err(|mut e| {
            if e.field.is_empty() || !e.field.starts_with("dataset") {
                e.field = format!("dataset.{}", e.field);
            }
            ApiError::spec(e)
        })?;
        serde_json::to_value(prediction).map_err(ApiError::internal)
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
