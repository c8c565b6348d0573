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
}

impl ApiError {
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        ApiError {
            status,
            code,
            message: message.into(),
            details: json!({}),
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
    pub fn too_large(limit: usize) -> Self {
        Self::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "too_large",
            format!("the upload exceeds the limit of {limit} bytes"),
        )
        .with_details(json!({"limit": limit}))
    }
    pub fn internal(e: impl std::fmt::Display) -> Self {
        tracing::error!(error = %e, "internal error");
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "internal error; see the server log",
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
        (self.status, Json(body)).into_response()
    }
}

impl From<anyhow::Error> for ApiError {
    fn from(e: anyhow::Error) -> Self {
        ApiError::internal(e)
    }
}
