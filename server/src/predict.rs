//! Prediction with any fitted `sr` formula (`POST /api/v1/jobs/{id}/predict`, gRPC
//! `PredictFormula`): the sr job's reported formula with one of its datasets' parameters,
//! evaluated on every row of any dataset that has the columns the formula reads (no qss job
//! or model needed), as JSON or CSV, with the rows outside the formula's validity box flagged.
//!
//! The validity box is the one the sr result reports per dataset (`datasets[i].validity_box`);
//! for results written before it existed, each variable's range over the sr job's dataset `i`
//! (all its rows: training and validation), said so in `validity_box_source`.

use std::collections::BTreeMap;

use calib_worker::spec::SpecError;
use calib_worker::sr::eval::predict_table;
use calib_worker::table::{Table, column_stats};
use serde::Deserialize;
use serde_json::{Value, json};

use crate::http::error::ApiError;
use crate::service::Service;

/// The body of `POST /api/v1/jobs/{id}/predict`.
#[derive(Debug, Clone, Default, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FormulaPredictRequest {
    /// The dataset to predict for.
    pub dataset: String,
    /// Index of the sr job's dataset whose parameters (and validity box) to use; default 0.
    #[serde(default)]
    pub parameters_from: usize,
    /// `json` (default) or `csv`.
    #[serde(default)]
    pub format: Option<String>,
}

/// A prediction: always the JSON, and the CSV bytes when `format` is `csv`.
pub struct FormulaPrediction {
    pub json: Value,
    pub csv: Option<Vec<u8>>,
}

fn invalid(field: &str, message: impl Into<String>) -> ApiError {
    ApiError::spec(SpecError::new(field, message))
}

/// Each variable's [min, max] over the finite values of `table` (variables it lacks: none).
fn ranges(table: &Table, names: &[String]) -> BTreeMap<String, [f64; 2]> {
    names
        .iter()
        .filter_map(|n| {
            let finite: Vec<f64> = table
                .column(n)?
                .iter()
                .copied()
                .filter(|v| v.is_finite())
                .collect();
            let s = column_stats(&finite)?;
            Some((n.clone(), [s.min, s.max]))
        })
        .collect()
}

impl Service {
    /// Predicts with the reported formula of sr job `job_id` on dataset `req.dataset`.
    pub async fn predict_formula(
        &self,
        job_id: &str,
        req: FormulaPredictRequest,
    ) -> Result<FormulaPrediction, ApiError> {
        let csv = match req.format.as_deref() {
            None | Some("json") => false,
            Some("csv") => true,
            Some(other) => {
                return Err(invalid(
                    "format",
                    format!("format must be json or csv, got `{other}`"),
                ));
            }
        };
        let (job, result) = self.result(job_id).await?;
        if job.kind != "sr" {
            return Err(invalid(
                "job",
                format!(
                    "job {job_id} is a {} job; predict needs an sr job",
                    job.kind
                ),
            ));
        }
        let r: Value = serde_json::from_str(&result).map_err(ApiError::internal)?;
        if r.pointer("/settings/lags")
            .and_then(Value::as_object)
            .is_some_and(|l| !l.is_empty())
        {
            return Err(invalid(
                "job",
                format!("sr job {job_id} used lagged inputs; predict reads each row's own columns"),
            ));
        }
        let fits = r["datasets"].as_array().map_or(&[][..], Vec::as_slice);
        let fit = fits.get(req.parameters_from).ok_or_else(|| {
            invalid(
                "parameters_from",
                format!(
                    "sr job {job_id} has {} dataset(s); index {} is out of range",
                    fits.len(),
                    req.parameters_from
                ),
            )
        })?;
        let formula = r
            .pointer("/formula/text")
            .and_then(Value::as_str)
            .ok_or_else(|| ApiError::internal("sr result without formula text"))?
            .to_string();
        let names: Vec<String> =
            serde_json::from_value(r["settings"]["inputs"].clone()).map_err(ApiError::internal)?;
        let parameters: BTreeMap<String, f64> =
            serde_json::from_value(fit["parameters"].clone()).map_err(ApiError::internal)?;
        let fit_dataset = fit["dataset_id"].as_str().unwrap_or_default().to_string();

        let rec = self.store.dataset(&req.dataset).await?.ok_or_else(|| {
            let mut e = SpecError::new("dataset", format!("no dataset with id `{}`", req.dataset));
            e.unknown_id = Some(req.dataset.clone());
            ApiError::spec(e)
        })?;
        let table = self.store.load_table(&rec).await?;
        // The box the result reports, else the ranges of the sr job's own dataset.
        let (validity_box, source): (BTreeMap<String, [f64; 2]>, &str) =
            match fit.get("validity_box").filter(|b| b.is_object()) {
                Some(b) => (
                    serde_json::from_value(b.clone()).map_err(ApiError::internal)?,
                    "sr_result",
                ),
                None => match self.store.dataset(&fit_dataset).await? {
                    Some(src) if src.id == rec.id => (ranges(&table, &names), "sr_dataset"),
                    Some(src) => {
                        let t = self.store.load_table(&src).await?;
                        (ranges(&t, &names), "sr_dataset")
                    }
                    None => (BTreeMap::new(), "none: the sr job's dataset was deleted"),
                },
            };
        let dataset_id = rec.id.clone();
        let job_dataset = fit_dataset.clone();
        let fit_name = fit["name"].clone();
        let (f, box_, params, table, p) = tokio::task::spawn_blocking(move || {
            let p = predict_table(
                &formula,
                &names,
                &parameters,
                &validity_box,
                &table,
                &dataset_id,
            );
            (formula, validity_box, parameters, table, p)
        })
        .await
        .map_err(ApiError::internal)?;
        let p = p.map_err(ApiError::spec)?;
        let rows_outside = p.outside_validity_box.iter().filter(|o| **o).count();
        let used_box: BTreeMap<&String, &[f64; 2]> = p
            .variables
            .iter()
            .filter_map(|v| Some((v, box_.get(v)?)))
            .collect();
        let csv = csv.then(|| {
            let mut cols: Vec<(String, Vec<f64>)> = p
                .variables
                .iter()
                .map(|v| (v.clone(), table.column(v).expect("read").to_vec()))
                .collect();
            let free = |base: &str| {
                let mut n = base.to_string();
                while p.variables.contains(&n) || n == calib_worker::table::POINT_ID {
                    n.push_str("_sr");
                }
                n
            };
            cols.push((free("predicted"), p.predicted.clone()));
            cols.push((
                free("outside_validity_box"),
                p.outside_validity_box
                    .iter()
                    .map(|&o| if o { 1.0 } else { 0.0 })
                    .collect(),
            ));
            let mut out = Table::from_columns(cols);
            if let Some(ids) = (0..table.rows())
                .map(|r| table.point_id(r))
                .collect::<Option<Vec<String>>>()
                .filter(|_| table.rows() > 0)
            {
                out.set_labels(ids);
            }
            calib_worker::csv::write(&out)
        });
        let json = json!({
            "sr_job": job_id,
            "dataset": rec.id,
            "rows": p.predicted.len(),
            "formula": f,
            "variables": p.variables,
            "parameters": params,
            "parameters_from": {"index": req.parameters_from, "dataset_id": job_dataset, "name": fit_name},
            "validity_box": used_box,
            "validity_box_source": source,
            "rows_outside": rows_outside,
            "outside_by_variable": p.outside_by_variable,
            "predicted": p.predicted,
            "outside_validity_box": p.outside_validity_box,
        });
        Ok(FormulaPrediction { json, csv })
    }
}
