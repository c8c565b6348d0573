//! The REST error body: `{"error": {"code", "message", "details"}}` (api.md, "Errors (REST)").

use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use calib_worker::csv::CsvError;
use calib_worker::spec::SpecError;
use serde_json::{Value, json};

#[derive(Debug)]
pub struct ApiError {
    pub status: StatusCode,
    pub code: &'static str,
    pub message: String,
    pub details: Value,
    /// Seconds for a `Retry-After` header (503 when the service is busy).
    pub retry_after: Option<u64>,
}

impl ApiError {
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        ApiError {
            status,
            code,
            message: message.into(),
            details: json!({}),
            retry_after: None,
        }
    }
    pub fn with_details(mut self, details: Value) -> Self {
        self.details = details;
        self
    }
    pub fn bad_request(message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, "malformed", message)
    }
    pub fn not_found(what: &str, id: &str) -> Self {
        Self::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("no {what} with id `{id}`"),
        )
        .with_details(json!({"id": id}))
    }
    pub fn conflict(message: impl Into<String>) -> Self {
        Self::new(StatusCode::CONFLICT, "conflict", message)
    }
    /// 413 naming the limit applied: `what` exceeds `limit` bytes (`setting` is the flag).
    pub fn too_large_for(what: &str, limit: usize, setting: &str) -> Self {
        Self::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "too_large",
            format!("{what} exceeds the limit of {limit} bytes ({setting})"),
        )
        .with_details(json!({"limit": limit, "setting": setting}))
    }
    /// 413 for a dataset upload over `--upload-limit`.
    pub fn too_large(limit: usize) -> Self {
        Self::too_large_for("the upload", limit, "upload_limit")
    }
    /// 503 with `Retry-After: 1`: a bounded resource is in use; the request may be retried.
    pub fn busy(message: impl Into<String>) -> Self {
        let mut e = Self::new(StatusCode::SERVICE_UNAVAILABLE, "busy", message);
        e.retry_after = Some(1);
        e
    }
    pub fn internal(e: impl std::fmt::Display) -> Self {
        tracing::error!(error = %e, "internal error");
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "internal error; see the server log",
        )
    }
    /// 507: the disk (or the database) is full; nothing was stored.
    pub fn storage_full(e: impl std::fmt::Display) -> Self {
        tracing::error!(error = %e, "the disk is full");
        Self::new(
            StatusCode::INSUFFICIENT_STORAGE,
            "storage_full",
            "the server's disk is full: nothing was stored; free space and retry",
        )
    }
    /// A spec refusal: 404 for an unknown dataset id, 422 otherwise; `details.field` is the path.
    pub fn spec(e: SpecError) -> Self {
        let status = if e.unknown_id.is_some() {
            StatusCode::NOT_FOUND
        } else {
            StatusCode::UNPROCESSABLE_ENTITY
        };
        let code = if e.unknown_id.is_some() {
            "not_found"
        } else {
            "invalid_spec"
        };
        let mut details = json!({"field": e.field});
        if let Some(id) = &e.unknown_id {
            details["id"] = json!(id);
        }
        if let Some(c) = &e.column {
            details["column"] = json!(c);
        }
        Self::new(status, code, e.to_string()).with_details(details)
    }
    pub fn csv(e: CsvError) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, "bad_csv", e.to_string()).with_details(json!({
            "line": e.line,
            "column": e.column,
            "column_name": e.column_name,
            "rule": e.rule.code(),
        }))
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body =
            json!({"error": {"code": self.code, "message": self.message, "details": self.details}});
        let mut response = (self.status, Json(body)).into_response();
        if let Some(s) = self.retry_after {
            response
                .headers_mut()
                .insert(axum::http::header::RETRY_AFTER, s.into());
        }
        response
    }
}

/// Whether an error (anywhere in its chain) says the disk or the database is full:
/// `ENOSPC` from a payload file, or SQLite's `SQLITE_FULL` (13).
pub fn is_storage_full(e: &anyhow::Error) -> bool {
    e.chain().any(|cause| {
        if let Some(io) = cause.downcast_ref::<std::io::Error>() {
            return io.kind() == std::io::ErrorKind::StorageFull;
        }
        if let Some(sqlx::Error::Database(db)) = cause.downcast_ref::<sqlx::Error>() {
            return db.code().as_deref() == Some("13");
        }
        if let Some(sqlx::Error::Io(io)) = cause.downcast_ref::<sqlx::Error>() {
            return io.kind() == std::io::ErrorKind::StorageFull;
        }
        false
    })
}

impl From<anyhow::Error> for ApiError {
    fn from(e: anyhow::Error) -> Self {
        if is_storage_full(&e) {
            ApiError::storage_full(format!("{e:#}"))
        } else {
            ApiError::internal(format!("{e:#}"))
        }
    }
}
