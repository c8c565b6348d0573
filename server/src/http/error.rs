//! The REST error body: `{"error": {"code", "message", "details"}}` (docs/api.md, "Errors (REST)"),
//! and the one mapping of the service's [`Error`]s to HTTP statuses and that body.

use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde_json::{Value, json};

use crate::error::Error;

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
        Error::malformed(message).into()
    }
    /// 413 naming the limit applied: `what` exceeds `limit` bytes (`setting` is the flag).
    pub fn too_large_for(what: &str, limit: usize, setting: &str) -> Self {
        Error::too_large_for(what, limit, setting).into()
    }
}

impl From<Error> for ApiError {
    fn from(e: Error) -> Self {
        let message = e.to_string();
        let (status, code, details, retry_after) = match e {
            Error::Malformed(_) => (StatusCode::BAD_REQUEST, "malformed", json!({}), None),
            Error::NotFound { id, .. } => {
                (StatusCode::NOT_FOUND, "not_found", json!({"id": id}), None)
            }
            Error::Invalid(e) => {
                let mut details = json!({"field": e.field});
                if let Some(id) = &e.unknown_id {
                    details["id"] = json!(id);
                }
                if let Some(c) = &e.column {
                    details["column"] = json!(c);
                }
                if e.unknown_id.is_some() {
                    (StatusCode::NOT_FOUND, "not_found", details, None)
                } else {
                    (
                        StatusCode::UNPROCESSABLE_ENTITY,
                        "invalid_spec",
                        details,
                        None,
                    )
                }
            }
            Error::Csv(e) => (
                StatusCode::UNPROCESSABLE_ENTITY,
                "bad_csv",
                json!({
                    "line": e.line,
                    "column": e.column,
                    "column_name": e.column_name,
                    "rule": e.rule.code(),
                }),
                None,
            ),
            Error::Conflict { details, .. } => (StatusCode::CONFLICT, "conflict", details, None),
            Error::TooLarge { details, .. } => {
                (StatusCode::PAYLOAD_TOO_LARGE, "too_large", details, None)
            }
            Error::TimedOut { details, .. } => {
                (StatusCode::REQUEST_TIMEOUT, "timeout", details, None)
            }
            Error::Busy { details, .. } => {
                (StatusCode::SERVICE_UNAVAILABLE, "busy", details, Some(1))
            }
            Error::StorageFull => (
                StatusCode::INSUFFICIENT_STORAGE,
                "storage_full",
                json!({}),
                None,
            ),
            Error::Internal => (
                StatusCode::INTERNAL_SERVER_ERROR,
                "internal",
                json!({}),
                None,
            ),
        };
        ApiError {
            status,
            code,
            message,
            details,
            retry_after,
        }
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
