//! `POST /api/v1/jobs/{id}/predict`: predictions of an sr job's formula on any dataset.

use axum::Json;
use axum::body::Body;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, header};
use axum::response::{IntoResponse, Response};

use super::error::ApiError;
use crate::error::Error;
use crate::predict::FormulaPredictRequest;
use crate::service::Service;

/// Predict with an sr job's reported formula on every row of a dataset that has the columns
/// it reads: `{"dataset": "ds_…", "parameters_from": 0, "format": "json" | "csv"}`. Rows where
/// an input leaves the formula's validity box are flagged (`outside_validity_box`).
#[utoipa::path(post, operation_id = "jobs_predict", path = "/api/v1/jobs/{id}/predict", tag = "jobs", params(("id" = String, Path)),
    responses((status = 200, description = "per-row predictions (JSON, or CSV with format csv)"),
              (status = 404, description = "unknown job or dataset"),
              (status = 409, description = "the job has not succeeded"),
              (status = 422, description = "not an sr job, a column the formula reads is missing, or a bad field; with the field path")))]
pub async fn predict(
    State(svc): State<Service>,
    Path(id): Path<String>,
    headers: HeaderMap,
    body: Body,
) -> Result<Response, ApiError> {
    let value = super::json_body(&headers, body, 1 << 20, "a prediction request").await?;
    let req: FormulaPredictRequest = serde_path_to_error::deserialize(value).map_err(|e| {
        let p = e.path().to_string();
        Error::invalid(if p == "." { "." } else { &p }, e.into_inner().to_string())
    })?;
    let p = svc.predict_formula(&id, req).await?;
    Ok(match p.csv {
        Some(csv) => ([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], csv).into_response(),
        None => Json(p.json).into_response(),
    })
}
