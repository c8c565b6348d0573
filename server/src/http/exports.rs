//! Downloads for an ECU workflow: `GET /api/v1/jobs/{id}/base_maps` (a qss job's base maps as
//! CSV or ASAM DCM over a chosen grid) and `GET /api/v1/models/{id}/code` (the model as C).

use axum::extract::{Path, Query, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde::Deserialize;

use super::error::ApiError;
use crate::exports::{BaseMapRequest, ExportFile, number_list};
use crate::service::Service;

/// The query of `GET /jobs/{id}/base_maps`; axis values comma-separated.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct BaseMapQuery {
    /// `csv` (default) or `dcm` (ASAM DCM 2.0, one KENNFELD per map).
    format: Option<String>,
    /// `engine` (default: n_e [rpm] x q_inj [mg/stroke]) or `scaled` (c_m [m/s] x p_mf [Pa]).
    axes: Option<String>,
    /// Engine speeds [rpm], ascending, comma-separated (default: round values over the base-map points' range).
    n_e: Option<String>,
    /// Injected fuel [mg per cylinder and stroke], ascending, comma-separated.
    q_inj: Option<String>,
    /// Mean piston speeds [m/s] (axes=scaled; default the qss result's grid).
    c_m: Option<String>,
    /// Fuel mean effective pressures [Pa] (axes=scaled).
    p_mf: Option<String>,
}

/// A file download with its name.
pub fn download(f: ExportFile) -> Response {
    (
        [
            (header::CONTENT_TYPE, f.content_type.to_string()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"{}\"", f.filename),
            ),
        ],
        f.body,
    )
        .into_response()
}

/// A qss job's base maps resampled onto a grid, as CSV (one row per grid point) or ASAM DCM
/// 2.0; outside the base-map points' hull each map takes the value of the nearest hull point.
#[utoipa::path(get, operation_id = "jobs_base_maps", path = "/api/v1/jobs/{id}/base_maps", tag = "jobs",
    params(("id" = String, Path), BaseMapQuery),
    responses((status = 200, description = "text/csv or application/x-dcm"),
              (status = 404, description = "unknown job"),
              (status = 409, description = "the job has not succeeded"),
              (status = 422, description = "not a qss job, or a bad format, axes or axis value; with the parameter as field")))]
pub async fn base_maps(
    State(svc): State<Service>,
    Path(id): Path<String>,
    Query(q): Query<BaseMapQuery>,
) -> Result<Response, ApiError> {
    let list = |field: &str, v: Option<String>| v.map(|s| number_list(field, &s)).transpose();
    let req = BaseMapRequest {
        format: q.format,
        axes: q.axes,
        n_e: list("n_e", q.n_e)?,
        q_inj: list("q_inj", q.q_inj)?,
        c_m: list("c_m", q.c_m)?,
        p_mf: list("p_mf", q.p_mf)?,
    };
    Ok(download(svc.export_base_maps(&id, req).await?))
}

/// The model as one standalone C99 source: `int calib_model(const double in[], double out[])`
/// for one operating point, with the engine constants of its qss job's dataset.
#[utoipa::path(get, operation_id = "models_code", path = "/api/v1/models/{id}/code", tag = "models",
    params(("id" = String, Path)),
    responses((status = 200, description = "text/x-csrc"), (status = 404, description = "unknown model")))]
pub async fn model_code(
    State(svc): State<Service>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    Ok(download(svc.export_model_code(&id).await?))
}
