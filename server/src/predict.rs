//! Prediction with any fitted `sr` formula (`POST /api/v1/jobs/{id}/predict`, gRPC
//! `PredictFormula`): the sr job's reported formula with one of its datasets' parameters,
//! evaluated on every row of any dataset that has the columns the formula reads (no qss job
//! or model needed), as JSON or CSV, with the rows outside the formula's validity box flagged.
//!
//! The validity box is the one the sr result reports per dataset (`datasets[i].validity_box`);
//! for results written before it existed (they read back with an empty box), each variable's
//! range over the sr job's dataset `i` (all its rows: training and validation), said so in
//! `validity_box_source`.

use std::collections::BTreeMap;

use calib_worker::job::JobResult;
use calib_worker::sr::eval::predict_table;
use calib_worker::table::{Table, column_stats};
use serde::Deserialize;
use serde_json::{Value, json};

use crate::error::Error;
use crate::results;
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

fn invalid(field: &str, message: impl Into<String>) -> Error {
    Error::invalid(field, message)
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
    ) -> Result<FormulaPrediction, Error> {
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
        let JobResult::Sr(r) = results::load(&job.kind, result).await?.result else {
            return Err(Error::internal("an sr job without an sr result"));
        };
        if !r.settings.lags.is_empty() {
            return Err(invalid(
                "job",
                format!("sr job {job_id} used lagged inputs; predict reads each row's own columns"),
            ));
        }
        let fit = r.datasets.get(req.parameters_from).ok_or_else(|| {
            invalid(
                "parameters_from",
                format!(
                    "sr job {job_id} has {} dataset(s); index {} is out of range",
                    r.datasets.len(),
                    req.parameters_from
                ),
            )
        })?;
        let formula = r.formula.text.clone();
        let names: Vec<String> = r.settings.inputs.clone();
        let parameters: BTreeMap<String, f64> = fit.parameters.clone();
        let fit_dataset = fit.dataset_id.clone();

        let rec = self
            .store
            .dataset(&req.dataset)
            .await?
            .ok_or_else(|| Error::unknown("dataset", "dataset", &req.dataset))?;
        let table = self.store.load_table(&rec).await?;
        // The box the result reports, else the ranges of the sr job's own dataset.
        let (validity_box, source): (BTreeMap<String, [f64; 2]>, &str) =
            if !fit.validity_box.is_empty() || names.is_empty() {
                (fit.validity_box.clone(), "sr_result")
            } else {
                match self.store.dataset(&fit_dataset).await? {
                    Some(src) if src.id == rec.id => (ranges(&table, &names), "sr_dataset"),
                    Some(src) => {
                        let t = self.store.load_table(&src).await?;
                        (ranges(&t, &names), "sr_dataset")
                    }
                    None => (BTreeMap::new(), "none: the sr job's dataset was deleted"),
                }
            };
        let dataset_id = rec.id.clone();
        let job_dataset = fit_dataset.clone();
        let fit_name = fit.name.clone();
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
        .map_err(Error::internal)?;
        let p = p?;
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
