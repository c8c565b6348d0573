//! `/api/v1/jobs`: submit, list, get, events (SSE), result, cancel.

use std::convert::Infallible;

use axum::Json;
use axum::body::Body;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use futures_util::{Stream, StreamExt};
use serde::Deserialize;
use serde_json::{Value, json};

use super::error::ApiError;
use crate::events;
use crate::service::Service;
use crate::store::jobs::JobRecord;

/// Job specs are small; anything bigger is refused before parsing.
const SPEC_LIMIT: usize = 1 << 20;

pub fn view(j: &JobRecord) -> Value {
    super::views::to_value(&super::views::Job::from(j))
}

/// Submit a job `{"kind", "datasets", "params", "seed"}`, or with `"sweep"` a sweep of such jobs;
/// 202 with the queued job (a sweep: the parent, kind `sweep`).
#[utoipa::path(post, operation_id = "jobs_submit", path = "/api/v1/jobs", tag = "jobs",
    responses((status = 202, description = "queued"), (status = 400, description = "not JSON"), (status = 415, description = "not `Content-Type: application/json`"),
              (status = 404, description = "unknown dataset id"), (status = 422, description = "invalid, with the field path")))]
pub async fn submit(
    State(svc): State<Service>,
    headers: HeaderMap,
    body: Body,
) -> Result<Response, ApiError> {
    let value = super::json_body(&headers, body, SPEC_LIMIT, "a job spec").await?;
    let job = svc.submit(value).await?;
    Ok((StatusCode::ACCEPTED, Json(view(&job))).into_response())
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ListQuery {
    state: Option<String>,
    kind: Option<String>,
    parent: Option<String>,
}

/// List jobs, optionally filtered by `?state=`, `?kind=` and `?parent=` (a sweep's children).
#[utoipa::path(get, operation_id = "jobs_list", path = "/api/v1/jobs", tag = "jobs",
    params(("state" = Option<String>, Query), ("kind" = Option<String>, Query), ("parent" = Option<String>, Query)),
    responses((status = 200, description = "jobs"), (status = 404, description = "unknown parent")))]
pub async fn list(
    State(svc): State<Service>,
    Query(q): Query<ListQuery>,
) -> Result<Json<Value>, ApiError> {
    let jobs = svc
        .jobs_where(q.state.as_deref(), q.kind.as_deref(), q.parent.as_deref())
        .await?;
    Ok(Json(
        json!({"jobs": jobs.iter().map(view).collect::<Vec<_>>()}),
    ))
}

/// One job with its state and latest progress.
#[utoipa::path(get, operation_id = "jobs_get", path = "/api/v1/jobs/{id}", tag = "jobs", params(("id" = String, Path)),
    responses((status = 200, description = "the job"), (status = 404, description = "unknown id")))]
pub async fn get(
    State(svc): State<Service>,
    Path(id): Path<String>,
) -> Result<Json<Value>, ApiError> {
    Ok(Json(view(&svc.job(&id).await?)))
}

/// Server-Sent Events: `progress` events (with `id:`; `Last-Event-ID` resumes), then one
/// `state` event with the terminal state, then the stream ends.
#[utoipa::path(get, operation_id = "jobs_events", path = "/api/v1/jobs/{id}/events", tag = "jobs", params(("id" = String, Path)),
    responses((status = 200, description = "text/event-stream"), (status = 404, description = "unknown id")))]
pub async fn events(
    State(svc): State<Service>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    svc.job(&id).await?;
    let after = headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok()?.trim().parse::<u64>().ok())
        .unwrap_or(0);
    let stream = events::watch(&svc.hub, &id, after).map(|ev| {
        Ok(Event::default()
            .id(ev.seq.to_string())
            .event(ev.event.clone())
            .data(ev.data.clone()))
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(svc.keep_alive)))
}

/// The result JSON of a succeeded job; 409 until then.
#[utoipa::path(get, operation_id = "jobs_result", path = "/api/v1/jobs/{id}/result", tag = "jobs", params(("id" = String, Path)),
    responses((status = 200, description = "the result"), (status = 404, description = "unknown id"), (status = 409, description = "not succeeded (yet)")))]
pub async fn result(
    State(svc): State<Service>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let (_, result) = svc.result(&id).await?;
    Ok(([(header::CONTENT_TYPE, "application/json")], result).into_response())
}

/// Cancel: a running job stops within a second, a queued one never starts. 202.
#[utoipa::path(post, operation_id = "jobs_cancel", path = "/api/v1/jobs/{id}/cancel", tag = "jobs", params(("id" = String, Path)),
    responses((status = 202, description = "cancel requested"), (status = 404, description = "unknown id"), (status = 409, description = "already ended")))]
pub async fn cancel(
    State(svc): State<Service>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let job = svc.cancel(&id).await?;
    Ok((StatusCode::ACCEPTED, Json(view(&job))).into_response())
}
