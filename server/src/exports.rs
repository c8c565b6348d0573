//! Results as files for an ECU workflow (both doors): a `qss` job's base maps as CSV or ASAM
//! DCM over a chosen grid, a model as standalone C, and a model's predictions as CSV. The
//! formats are the worker's (`calib_worker::export`); this module finds the inputs, checks
//! the request and runs the work on the blocking pool.

use calib_worker::emission_model::{Prediction, RawEmissionModel, RawEmissionModelSpec};
use calib_worker::export::{self, Axes};
use calib_worker::job::JobResult;
use calib_worker::meta::EngineMeta;
use calib_worker::qss::Output;
use calib_worker::table::{POINT_ID, Table};
use serde_json::Value;

use crate::error::Error;
use crate::service::Service;

/// A file to download: its suggested name, content type and bytes.
#[derive(Debug, Clone)]
pub struct ExportFile {
    pub filename: String,
    pub content_type: &'static str,
    pub body: Vec<u8>,
}

pub const CSV: &str = "text/csv; charset=utf-8";
pub const DCM: &str = "application/x-dcm; charset=utf-8";
pub const C_SOURCE: &str = "text/x-csrc; charset=utf-8";

/// What to export of a qss job's base maps: `format` `csv` (default) or `dcm`, `axes`
/// `engine` (default; n_e [rpm] x q_inj [mg/stroke]) or `scaled` (c_m [m/s] x p_mf [Pa]),
/// and optionally the axis values (comma-separated in REST's query).
#[derive(Debug, Clone, Default)]
pub struct BaseMapRequest {
    pub format: Option<String>,
    pub axes: Option<String>,
    pub n_e: Option<Vec<f64>>,
    pub q_inj: Option<Vec<f64>>,
    pub c_m: Option<Vec<f64>>,
    pub p_mf: Option<Vec<f64>>,
}

/// A comma-separated list of numbers (a query parameter); refused at `field`.
pub fn number_list(field: &str, s: &str) -> Result<Vec<f64>, Error> {
    s.split(',')
        .enumerate()
        .map(|(k, w)| {
            w.trim().parse::<f64>().map_err(|_| {
                Error::invalid(
                    field,
                    format!(
                        "value {} `{}` is not a number",
                        k + 1,
                        calib_worker::names::excerpt(w.trim())
                    ),
                )
            })
        })
        .collect()
}

/// A file name from an id (ids are ASCII, but a stored one is not trusted).
fn file_stem(id: &str) -> String {
    id.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

impl Service {
    /// The engine metadata of a job's first dataset (the qss job's static set).
    async fn engine_of_job(&self, job_id: &str, field: &str) -> Result<EngineMeta, Error> {
        let job = self.job(job_id).await?;
        let Some(first) = job.datasets.first() else {
            return Err(Error::invalid(
                field,
                format!("job {job_id} has no dataset"),
            ));
        };
        self.dataset(first).await?.meta.ok_or_else(|| {
            Error::invalid(
                field,
                format!("dataset {first} of job {job_id} has no engine metadata"),
            )
        })
    }

    /// A succeeded qss job's base maps on a grid, as CSV or DCM. Refused: not a qss job (422
    /// at `job`), a job without a result (409), a bad `format` / `axes` or axis (422 at the
    /// parameter), axis values given for the other grid (422 at that parameter).
    pub async fn export_base_maps(
        &self,
        job_id: &str,
        req: BaseMapRequest,
    ) -> Result<ExportFile, Error> {
        let dcm = match req.format.as_deref() {
            None | Some("csv") => false,
            Some("dcm") => true,
            Some(other) => {
                return Err(Error::invalid(
                    "format",
                    format!(
                        "format must be csv or dcm, got `{}`",
                        calib_worker::names::excerpt(other)
                    ),
                ));
            }
        };
        let axes = match req.axes.as_deref() {
            None => Axes::Engine,
            Some(a) => Axes::parse(a).ok_or_else(|| {
                Error::invalid(
                    "axes",
                    format!(
                        "axes must be engine or scaled, got `{}`",
                        calib_worker::names::excerpt(a)
                    ),
                )
            })?,
        };
        let (x, y, others) = match axes {
            Axes::Engine => (req.n_e, req.q_inj, [("c_m", req.c_m), ("p_mf", req.p_mf)]),
            Axes::Scaled => (req.c_m, req.p_mf, [("n_e", req.n_e), ("q_inj", req.q_inj)]),
        };
        if let Some((name, _)) = others.iter().find(|(_, v)| v.is_some()) {
            let wanted = if axes == Axes::Engine {
                "scaled"
            } else {
                "engine"
            };
            return Err(Error::invalid(
                name,
                format!("`{name}` is an axis of the {wanted} grid; give axes={wanted}"),
            ));
        }
        let job = self.job(job_id).await?;
        if job.kind != "qss" {
            return Err(Error::invalid(
                "job",
                format!(
                    "job {job_id} is a {} job; base maps come from a qss job",
                    job.kind
                ),
            ));
        }
        let (_, json) = self.result(job_id).await?;
        let JobResult::Qss(qss) = crate::results::load("qss", json).await?.result else {
            return Err(Error::internal("a qss job without a qss result"));
        };
        let meta = self.engine_of_job(job_id, "job").await?;
        let title = format!("calib qss job {job_id}, engine {}", meta.name);
        let body = tokio::task::spawn_blocking(move || {
            let grid = export::resample(&qss, &meta, axes, x, y)?;
            Ok::<_, calib_worker::spec::SpecError>(if dcm {
                export::dcm::write(&grid, &title).into_bytes()
            } else {
                calib_worker::csv::write(&grid.table())
            })
        })
        .await
        .map_err(Error::internal)?
        .map_err(Error::Invalid)?;
        let stem = format!("{}_base_maps", file_stem(job_id));
        Ok(if dcm {
            ExportFile {
                filename: format!("{stem}.dcm"),
                content_type: DCM,
                body,
            }
        } else {
            ExportFile {
                filename: format!("{stem}.csv"),
                content_type: CSV,
                body,
            }
        })
    }

    /// A model as one standalone C99 source (`calib_worker::export::model_c`), for the engine
    /// of its qss job's dataset.
    pub async fn export_model_code(&self, model_id: &str) -> Result<ExportFile, Error> {
        let model = self.model(model_id).await?;
        let Some(qss) = model.sources.get("qss_job").and_then(Value::as_str) else {
            return Err(Error::invalid(
                "model",
                format!("model {model_id} does not name its qss job"),
            ));
        };
        let meta = self.engine_of_job(qss, "model").await?;
        let spec: RawEmissionModelSpec =
            serde_json::from_str(&model.spec_json).map_err(Error::internal)?;
        let title = format!("calib model {model_id} ({})", model.name);
        let body = tokio::task::spawn_blocking(move || {
            RawEmissionModel::new(spec).map(|m| export::model_c(&m, &meta, &title))
        })
        .await
        .map_err(Error::internal)?
        .map_err(Error::Invalid)?;
        Ok(ExportFile {
            filename: format!("{}.c", file_stem(model_id)),
            content_type: C_SOURCE,
            body: body.into_bytes(),
        })
    }

    /// A model's predictions on a dataset as CSV: the dataset's `point_id` labels and `t`
    /// where it has them, `c_m` [m/s], `p_mf` [Pa], then per output `<output>_est` (the
    /// estimate in the output's unit), `<output>_qs` (the base maps alone) and
    /// `gamma_<output>` (the formula's correction factor).
    pub async fn predict_csv(&self, model_id: &str, dataset_id: &str) -> Result<Vec<u8>, Error> {
        let json = self.predict(model_id, dataset_id).await?;
        let p: Prediction = serde_json::from_value(json).map_err(Error::internal)?;
        let rec = self.dataset(dataset_id).await?;
        let table = self.store.load_table(&rec).await?;
        tokio::task::spawn_blocking(move || prediction_csv(&p, &table))
            .await
            .map_err(Error::internal)
    }
}

/// See [`Service::predict_csv`].
fn prediction_csv(p: &Prediction, table: &Table) -> Vec<u8> {
    let mut cols: Vec<(String, Vec<f64>)> = Vec::new();
    if let Some(t) = table.column("t") {
        cols.push(("t".into(), t.to_vec()));
    }
    cols.push(("c_m".into(), p.c_m.clone()));
    cols.push(("p_mf".into(), p.p_mf.clone()));
    for o in Output::ALL {
        if let Some(x) = p.output(o) {
            let c = o.column();
            cols.push((format!("{c}_est"), x.estimate.clone()));
            cols.push((format!("{c}_qs"), x.quasi_static.clone()));
            cols.push((format!("gamma_{c}"), x.gamma.clone()));
        }
    }
    if let Some(n) = table.column(POINT_ID) {
        cols.insert(0, (POINT_ID.into(), n.to_vec()));
    }
    let mut out = Table::from_columns(cols);
    if let Some(labels) = table.labels() {
        out.set_labels(labels.to_vec());
    }
    calib_worker::csv::write(&out)
}
