//! `/api/v1/models`: raw emission models (base maps + correction formulas) and predictions.

use axum::Json;
use axum::body::Body;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::{Value, json};

use super::error::ApiError;
use crate::service::Service;

/// The view of model `m` (with its frozen spec if `with_spec`).
fn view(m: &crate::store::models::ModelRecord, with_spec: bool) -> Value {
    super::views::to_value(&super::views::Model::new(m, with_spec))
}

/// Model definitions and prediction requests are small.
const BODY_LIMIT: usize = 1 << 20;

/// Create a model `{"name", "qss_job", "nox": {"sr_job", "dataset"}, "pm": {...}}`; 201.
#[utoipa::path(post, operation_id = "models_create", path = "/api/v1/models", tag = "models",
    responses((status = 201, description = "created"), (status = 404, description = "unknown job id"),
              (status = 422, description = "invalid, with the field path")))]
pub async fn create(
    State(svc): State<Service>,
    headers: HeaderMap,
    body: Body,
) -> Result<Response, ApiError> {
    let value = super::json_body(&headers, body, BODY_LIMIT, "a model definition").await?;
    let m = svc.create_model(value).await?;
    Ok((StatusCode::CREATED, Json(view(&m, true))).into_response())
}

/// List models.
#[utoipa::path(get, operation_id = "models_list", path = "/api/v1/models", tag = "models", responses((status = 200, description = "all models")))]
pub async fn list(State(svc): State<Service>) -> Result<Json<Value>, ApiError> {
    let all = svc.models().await?;
    Ok(Json(
        json!({"models": all.iter().map(|m| view(m, false)).collect::<Vec<_>>()}),
    ))
}

/// One model with its frozen spec.
#[utoipa::path(get, operation_id = "models_get", path = "/api/v1/models/{id}", tag = "models", params(("id" = String, Path)),
    responses((status = 200, description = "the model"), (status = 404, description = "unknown id")))]
pub async fn get(
    State(svc): State<Service>,
    Path(id): Path<String>,
) -> Result<Json<Value>, ApiError> {
    Ok(Json(view(&svc.model(&id).await?, true)))
}

/// Delete a model.
#[utoipa::path(delete, operation_id = "models_delete", path = "/api/v1/models/{id}", tag = "models", params(("id" = String, Path)),
    responses((status = 204, description = "deleted"), (status = 404, description = "unknown id")))]
pub async fn delete(
    State(svc): State<Service>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    svc.delete_model(&id).await?;
    Ok(StatusCode::NO_CONTENT)
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PredictBody {
    dataset: String,
}

/// Predict NOx and PM for every row of a dataset (with the quasi-static estimate beside).
#[utoipa::path(post, operation_id = "models_predict", path = "/api/v1/models/{id}/predict", tag = "models", params(("id" = String, Path)),
    responses((status = 200, description = "per-row predictions"), (status = 404, description = "unknown model or dataset"),
              (status = 422, description = "the dataset lacks a column the model needs")))]
pub async fn predict(
    State(svc): State<Service>,
    Path(id): Path<String>,
    headers: HeaderMap,
    body: Body,
) -> Result<Json<Value>, ApiError> {
    let value = super::json_body(&headers, body, BODY_LIMIT, "a prediction request").await?;
    let body: PredictBody = serde_json::from_value(value)
        .map_err(|e| crate::error::Error::invalid("dataset", e.to_string()))?;
    Ok(Json(svc.predict(&id, &body.dataset).await?))
}
