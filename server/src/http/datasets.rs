//! `/api/v1/datasets`: upload (raw CSV or multipart), list, get with statistics, CSV, delete.

use axum::Json;
use axum::body::Body;
use axum::extract::{FromRequest, Multipart, Path, Query, Request, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use http_body_util::BodyExt;
use serde::Deserialize;
use serde_json::{Value, json};

use super::error::ApiError;
use crate::service::{Service, UploadMeta};
use crate::store::datasets::DatasetRecord;

/// The list/summary view of a dataset.
pub fn view(rec: &DatasetRecord) -> Value {
    serde_json::to_value(rec).unwrap_or_default()
}

/// The full view with per-column statistics.
fn view_with_stats(rec: &DatasetRecord) -> Value {
    let mut v = view(rec);
    let stats: Vec<Value> = rec
        .stats
        .iter()
        .map(|(n, s)| match s {
            Some(s) => json!({"name": n, "min": s.min, "max": s.max, "mean": s.mean}),
            None => json!({"name": n, "min": null, "max": null, "mean": null}),
        })
        .collect();
    v["stats"] = Value::Array(stats);
    v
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

async fn read_limited(body: Body, limit: usize) -> Result<Vec<u8>, ApiError> {
    match http_body_util::Limited::new(body, limit).collect().await {
        Ok(b) => Ok(b.to_bytes().to_vec()),
        Err(e)
            if e.downcast_ref::<http_body_util::LengthLimitError>()
                .is_some() =>
        {
            Err(ApiError::too_large(limit))
        }
        Err(e) => Err(ApiError::bad_request(format!(
            "reading the body failed: {e}"
        ))),
    }
}

fn multipart_error(e: axum::extract::multipart::MultipartError, limit: usize) -> ApiError {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::too_large(limit)
    } else {
        ApiError::bad_request(format!("bad multipart body: {}", e.body_text()))
    }
}

/// Upload a dataset: `text/csv` with `?name=&kind=&engine=|meta=`, or multipart with parts
/// `meta` (JSON) and `csv`. 201 with the new dataset, 200 with the existing one for the same bytes.
#[utoipa::path(post, path = "/api/v1/datasets", tag = "datasets",
    params(("name" = Option<String>, Query), ("kind" = Option<String>, Query, description = "static | transient | table"),
           ("engine" = Option<String>, Query, description = "a built-in engine"), ("meta" = Option<String>, Query, description = "URL-encoded engine metadata JSON")),
    responses((status = 201, description = "stored"), (status = 200, description = "the same bytes were uploaded before"),
              (status = 413, description = "larger than the upload limit"), (status = 422, description = "refused, with line and column")))]
pub async fn upload(State(svc): State<Service>, req: Request) -> Result<Response, ApiError> {
    let limit = svc.upload_limit;
    let content_type = req
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string();
    if let Some(len) = req
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok()?.parse::<usize>().ok())
    {
        // A multipart body carries some framing around the file: allow a little for it.
        if len > limit + 64 * 1024 {
            return Err(ApiError::too_large(limit));
        }
    }
    let (meta, bytes) = if content_type.starts_with("multipart/form-data") {
        let req = req.map(|b| Body::new(http_body_util::Limited::new(b, limit + 64 * 1024)));
        let mut mp = Multipart::from_request(req, &())
            .await
            .map_err(|e| ApiError::bad_request(e.body_text()))?;
        let (mut meta, mut csv) = (None, None);
        while let Some(field) = mp
            .next_field()
            .await
            .map_err(|e| multipart_error(e, limit))?
        {
            match field.name().unwrap_or("") {
                "meta" => {
                    let b = field.bytes().await.map_err(|e| multipart_error(e, limit))?;
                    let m: UploadMeta = serde_json::from_slice(&b).map_err(|e| {
                        ApiError::bad_request(format!(
                            "the `meta` part is not valid metadata JSON: {e}"
                        ))
                    })?;
                    meta = Some(m);
                }
                "csv" | "file" => {
                    csv = Some(
                        field
                            .bytes()
                            .await
                            .map_err(|e| multipart_error(e, limit))?
                            .to_vec(),
                    )
                }
                other => {
                    return Err(ApiError::bad_request(format!(
                        "unknown multipart part `{other}` (expected `meta` and `csv`)"
                    )));
                }
            }
        }
        let csv =
            csv.ok_or_else(|| ApiError::bad_request("the multipart body has no `csv` part"))?;
        (meta.unwrap_or_default(), csv)
    } else {
        let query = req.uri().query().unwrap_or("");
        let q: UploadQuery = serde_urlencoded_query(query)?;
        let meta = match q.meta {
            Some(m) => Some(
                serde_json::from_str::<Value>(&m)
                    .map_err(|e| ApiError::bad_request(format!("`meta` is not JSON: {e}")))?,
            ),
            None => None,
        };
        let bytes = read_limited(req.into_body(), limit).await?;
        (
            UploadMeta {
                name: q.name.unwrap_or_default(),
                kind: q.kind.unwrap_or_default(),
                engine: q.engine,
                meta,
            },
            bytes,
        )
    };
    let (rec, existed) = svc.upload(meta, bytes).await?;
    let status = if existed {
        StatusCode::OK
    } else {
        StatusCode::CREATED
    };
    Ok((status, Json(view_with_stats(&rec))).into_response())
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
#[utoipa::path(get, path = "/api/v1/datasets", tag = "datasets", responses((status = 200, description = "all datasets")))]
pub async fn list(State(svc): State<Service>) -> Result<Json<Value>, ApiError> {
    let all = svc.store.datasets().await?;
    Ok(Json(
        json!({"datasets": all.iter().map(view).collect::<Vec<_>>()}),
    ))
}

/// One dataset with per-column statistics (min, max, mean).
#[utoipa::path(get, path = "/api/v1/datasets/{id}", tag = "datasets", params(("id" = String, Path)),
    responses((status = 200, description = "the dataset"), (status = 404, description = "unknown id")))]
pub async fn get(
    State(svc): State<Service>,
    Path(id): Path<String>,
) -> Result<Json<Value>, ApiError> {
    Ok(Json(view_with_stats(&svc.dataset(&id).await?)))
}

/// Delete a dataset; 409 while a queued or running job uses it.
#[utoipa::path(delete, path = "/api/v1/datasets/{id}", tag = "datasets", params(("id" = String, Path)),
    responses((status = 204, description = "deleted"), (status = 404, description = "unknown id"), (status = 409, description = "in use")))]
pub async fn delete(
    State(svc): State<Service>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    svc.delete_dataset(&id).await?;
    Ok(StatusCode::NO_CONTENT)
}

/// The data back as CSV (every value round-trips exactly).
#[utoipa::path(get, path = "/api/v1/datasets/{id}/csv", tag = "datasets", params(("id" = String, Path)),
    responses((status = 200, description = "text/csv"), (status = 404, description = "unknown id")))]
pub async fn csv(State(svc): State<Service>, Path(id): Path<String>) -> Result<Response, ApiError> {
    let body = svc.dataset_csv(&id).await?;
    Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], body).into_response())
}

/// The built-in engines and their metadata.
#[utoipa::path(get, path = "/api/v1/engines", tag = "datasets", responses((status = 200, description = "built-in engines")))]
pub async fn engines() -> Json<Value> {
    let list: Vec<Value> = calib_worker::meta::EngineMeta::BUILTIN
        .iter()
        .map(|n| json!({"name": n, "meta": calib_worker::meta::EngineMeta::builtin(n)}))
        .collect();
    Json(json!({"engines": list}))
}
