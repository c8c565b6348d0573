//! `/api/v1/datasets`: upload (raw CSV or multipart), list, get with statistics, CSV, delete.

use axum::Json;
use axum::body::Body;
use axum::extract::{FromRequest, Multipart, Path, Query, Request, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use futures_util::StreamExt;
use serde::Deserialize;
use serde_json::{Value, json};

use super::error::ApiError;
use super::views;
use crate::error::Error;
use crate::service::{Service, UploadMeta};
use crate::store::datasets::DatasetRecord;
use crate::upload::Chunks;

/// The list/summary view of a dataset.
pub fn view(rec: &DatasetRecord) -> Value {
    views::to_value(&views::Dataset::summary(rec))
}

/// The full view with per-column statistics.
fn view_with_stats(rec: &DatasetRecord) -> Value {
    views::to_value(&views::Dataset::with_stats(rec))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UploadQuery {
    name: Option<String>,
    kind: Option<String>,
    engine: Option<String>,
    /// URL-encoded JSON engine metadata.
    meta: Option<String>,
}

/// A multipart body carries some framing around the file: this much is allowed for it.
const MULTIPART_FRAMING: usize = 64 * 1024;

/// The request body as a stream of chunks, with a read failure (a timeout, a broken
/// connection) as the error it is.
fn body_chunks(body: Body) -> Chunks<'static> {
    Box::pin(body.into_data_stream().map(|r| r.map_err(body_error)))
}

/// A body that failed while being read: 408 when it was too slow, 400 otherwise.
pub fn body_error(e: axum::Error) -> Error {
    let inner = e.into_inner();
    if let Some(t) = crate::net::BodyTimedOut::find(inner.as_ref()) {
        return t.error();
    }
    Error::malformed(format!("reading the body failed: {inner}"))
}

fn multipart_error(e: axum::extract::multipart::MultipartError, body_limit: usize) -> Error {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        multipart_too_large(body_limit)
    } else {
        let source = std::error::Error::source(&e);
        if let Some(t) = source.and_then(crate::net::BodyTimedOut::find) {
            return t.error();
        }
        Error::malformed(format!("bad multipart body: {}", e.body_text()))
    }
}

/// The content types a raw upload takes (not ones a cross-site form can send).
const CSV_TYPES: [&str; 3] = ["text/csv", "application/csv", "application/octet-stream"];

/// Upload a dataset: `text/csv` with `?name=&kind=&engine=|meta=`, or multipart with parts
/// `meta` (JSON, first) and `csv`. 201 with the new dataset, 200 with the existing one when
/// the same bytes were uploaded with the same name, kind and metadata (`existing: true`).
#[utoipa::path(post, operation_id = "datasets_upload", path = "/api/v1/datasets", tag = "datasets",
    params(("name" = Option<String>, Query), ("kind" = Option<String>, Query, description = "static | transient | table"),
           ("engine" = Option<String>, Query, description = "a built-in engine"), ("meta" = Option<String>, Query, description = "URL-encoded engine metadata JSON")),
    responses((status = 201, description = "stored"), (status = 200, description = "the same bytes and metadata were uploaded before"),
              (status = 413, description = "larger than the upload limit"), (status = 415, description = "not CSV or multipart"),
              (status = 422, description = "refused, with line and column"), (status = 503, description = "too many uploads at once; retry")))]
pub async fn upload(State(svc): State<Service>, req: Request) -> Result<Response, ApiError> {
    let limit = svc.uploads.max_bytes;
    let content_type = req
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_ascii_lowercase();
    let multipart = content_type.starts_with("multipart/form-data");
    let declared = req
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok()?.parse::<usize>().ok());
    if multipart {
        let body_limit = limit + MULTIPART_FRAMING;
        if declared.is_some_and(|len| len > body_limit) {
            return Err(multipart_too_large(body_limit).into());
        }
        return upload_multipart(svc, req, body_limit).await;
    }
    let essence = content_type.split(';').next().unwrap_or("").trim();
    if !CSV_TYPES.contains(&essence) {
        return Err(ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported_media_type",
            format!(
                "an upload is `Content-Type: text/csv` (or application/octet-stream) with the metadata in the query, or multipart/form-data; got `{}`",
                calib_worker::names::excerpt(essence)
            ),
        ));
    }
    if declared.is_some_and(|len| len > limit) {
        return Err(Error::too_large(limit).into());
    }
    let query = req.uri().query().unwrap_or("");
    let q: UploadQuery = serde_urlencoded_query(query)?;
    let meta = match q.meta {
        Some(m) => Some(
            serde_json::from_str::<Value>(&m)
                .map_err(|e| ApiError::bad_request(format!("`meta` is not JSON: {e}")))?,
        ),
        None => None,
    };
    let meta = UploadMeta {
        name: q.name.unwrap_or_default(),
        kind: q.kind.unwrap_or_default(),
        engine: q.engine,
        meta,
    };
    let stored = svc.upload(meta, body_chunks(req.into_body())).await?;
    Ok(stored_response(stored))
}

fn multipart_too_large(body_limit: usize) -> Error {
    Error::too_large_for(
        "the multipart body",
        body_limit,
        "upload_limit plus 64 KiB of form framing",
    )
}

fn stored_response((rec, existed): (DatasetRecord, bool)) -> Response {
    let status = if existed {
        StatusCode::OK
    } else {
        StatusCode::CREATED
    };
    let view = views::Dataset {
        existing: Some(existed),
        ..views::Dataset::with_stats(&rec)
    };
    (status, Json(views::to_value(&view))).into_response()
}

/// A multipart upload: the `meta` part first (so it is checked before any data is read),
/// then the `csv` part, streamed into the parse like a raw body.
async fn upload_multipart(
    svc: Service,
    req: Request,
    body_limit: usize,
) -> Result<Response, ApiError> {
    let req = req.map(|b| Body::new(http_body_util::Limited::new(b, body_limit)));
    let mut mp = Multipart::from_request(req, &())
        .await
        .map_err(|e| ApiError::bad_request(e.body_text()))?;
    let mut meta: Option<UploadMeta> = None;
    while let Some(field) = mp
        .next_field()
        .await
        .map_err(|e| multipart_error(e, body_limit))?
    {
        match field.name().unwrap_or("") {
            "meta" => {
                let b = field
                    .bytes()
                    .await
                    .map_err(|e| multipart_error(e, body_limit))?;
                let m: UploadMeta = serde_json::from_slice(&b).map_err(|e| {
                    ApiError::bad_request(format!(
                        "the `meta` part is not valid metadata JSON: {e}"
                    ))
                })?;
                meta = Some(m);
            }
            "csv" | "file" => {
                let Some(meta) = meta.take() else {
                    return Err(ApiError::bad_request(
                        "the `meta` part must come before the `csv` part",
                    ));
                };
                let chunks: Chunks<'_> = Box::pin(futures_util::stream::unfold(
                    field,
                    move |mut field| async move {
                        match field.chunk().await {
                            Ok(Some(c)) => Some((Ok(c), field)),
                            Ok(None) => None,
                            Err(e) => Some((Err(multipart_error(e, body_limit)), field)),
                        }
                    },
                ));
                let stored = svc.upload(meta, chunks).await?;
                return Ok(stored_response(stored));
            }
            other => {
                return Err(ApiError::bad_request(format!(
                    "unknown multipart part `{}` (expected `meta` and `csv`)",
                    calib_worker::names::excerpt(other)
                )));
            }
        }
    }
    Err(ApiError::bad_request(
        "the multipart body has no `csv` part",
    ))
}

fn serde_urlencoded_query(q: &str) -> Result<UploadQuery, ApiError> {
    Query::<UploadQuery>::try_from_uri(
        &format!("/?{q}")
            .parse()
            .map_err(|_| ApiError::bad_request("bad query string"))?,
    )
    .map(|Query(q)| q)
    .map_err(|e| ApiError::bad_request(e.body_text()))
}

/// List datasets.
#[utoipa::path(get, operation_id = "datasets_list", path = "/api/v1/datasets", tag = "datasets", responses((status = 200, description = "all datasets")))]
pub async fn list(State(svc): State<Service>) -> Result<Json<Value>, ApiError> {
    let all = svc.datasets().await?;
    Ok(Json(
        json!({"datasets": all.iter().map(view).collect::<Vec<_>>()}),
    ))
}

/// One dataset with per-column statistics (min, max, mean).
#[utoipa::path(get, operation_id = "datasets_get", path = "/api/v1/datasets/{id}", tag = "datasets", params(("id" = String, Path)),
    responses((status = 200, description = "the dataset"), (status = 404, description = "unknown id")))]
pub async fn get(
    State(svc): State<Service>,
    Path(id): Path<String>,
) -> Result<Json<Value>, ApiError> {
    Ok(Json(view_with_stats(&svc.dataset(&id).await?)))
}

/// Delete a dataset; 409 while a queued or running job uses it.
#[utoipa::path(delete, operation_id = "datasets_delete", path = "/api/v1/datasets/{id}", tag = "datasets", params(("id" = String, Path)),
    responses((status = 204, description = "deleted"), (status = 404, description = "unknown id"), (status = 409, description = "in use")))]
pub async fn delete(
    State(svc): State<Service>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    svc.delete_dataset(&id).await?;
    Ok(StatusCode::NO_CONTENT)
}

/// The data back as CSV (every value round-trips exactly).
#[utoipa::path(get, operation_id = "datasets_csv", path = "/api/v1/datasets/{id}/csv", tag = "datasets", params(("id" = String, Path)),
    responses((status = 200, description = "text/csv"), (status = 404, description = "unknown id")))]
pub async fn csv(State(svc): State<Service>, Path(id): Path<String>) -> Result<Response, ApiError> {
    let body = svc.dataset_csv(&id).await?;
    Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], body).into_response())
}

/// The built-in engines and their metadata.
#[utoipa::path(get, operation_id = "datasets_engines", path = "/api/v1/engines", tag = "datasets", responses((status = 200, description = "built-in engines")))]
pub async fn engines() -> Json<Value> {
    let list: Vec<Value> = calib_worker::meta::EngineMeta::BUILTIN
        .iter()
        .map(|n| json!({"name": n, "meta": calib_worker::meta::EngineMeta::builtin(n)}))
        .collect();
    Json(json!({"engines": list}))
}
