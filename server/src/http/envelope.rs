//! Every error answer in the envelope of docs/api.md. Handlers build [`ApiError`]s already; this
//! layer catches the rest: axum's extractor rejections (text/plain), 404 and 405 of the
//! router and the static files (empty bodies), and the 413 of a body limit. gRPC answers get
//! the status codes docs/api.md names instead of tonic's (see [`crate::grpc::normalize`]).

use axum::extract::Request;
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::error::ApiError;

/// An error body longer than this is not quoted.
const QUOTED_BODY_LIMIT: usize = 4096;

fn is_grpc(content_type: Option<&HeaderValue>) -> bool {
    content_type
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/grpc"))
}

fn code_for(status: StatusCode) -> &'static str {
    match status {
        StatusCode::BAD_REQUEST => "malformed",
        StatusCode::UNAUTHORIZED => "unauthorized",
        StatusCode::FORBIDDEN => "forbidden",
        StatusCode::NOT_FOUND => "not_found",
        StatusCode::METHOD_NOT_ALLOWED => "method_not_allowed",
        StatusCode::REQUEST_TIMEOUT => "timeout",
        StatusCode::CONFLICT => "conflict",
        StatusCode::PAYLOAD_TOO_LARGE => "too_large",
        StatusCode::URI_TOO_LONG => "uri_too_long",
        StatusCode::UNSUPPORTED_MEDIA_TYPE => "unsupported_media_type",
        StatusCode::UNPROCESSABLE_ENTITY => "invalid",
        StatusCode::SERVICE_UNAVAILABLE => "busy",
        s if s.is_server_error() => "internal",
        _ => "error",
    }
}

/// Rewrites error answers that are not in the envelope yet.
pub async fn normalize_errors(req: Request, next: Next) -> Response {
    let method = req.method().clone();
    let path = req.uri().path().to_string();
    let response = next.run(req).await;
    let content_type = response.headers().get(header::CONTENT_TYPE);
    if is_grpc(content_type) {
        return normalize_grpc(response);
    }
    let status = response.status();
    let json = content_type
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if status.as_u16() < 400 || json {
        return response;
    }
    let (parts, body) = response.into_parts();
    let text = axum::body::to_bytes(body, QUOTED_BODY_LIMIT)
        .await
        .map(|b| String::from_utf8_lossy(&b).trim().to_string())
        .unwrap_or_default();
    let message = match (status, text.is_empty()) {
        (_, false) => text,
        (StatusCode::NOT_FOUND, true) => format!(
            "no route or file for {method} {}",
            calib_worker::names::excerpt(&path)
        ),
        (StatusCode::METHOD_NOT_ALLOWED, true) => {
            let allow = parts
                .headers
                .get(header::ALLOW)
                .and_then(|v| v.to_str().ok())
                .unwrap_or("");
            format!(
                "{method} is not allowed on {}; allowed: {allow}",
                calib_worker::names::excerpt(&path)
            )
        }
        (s, true) => s
            .canonical_reason()
            .unwrap_or("the request was refused")
            .to_string(),
    };
    let mut fixed = ApiError::new(status, code_for(status), message).into_response();
    for name in [header::ALLOW, header::RETRY_AFTER, header::WWW_AUTHENTICATE] {
        if let Some(v) = parts.headers.get(&name) {
            fixed.headers_mut().insert(name, v.clone());
        }
    }
    fixed
}

/// A trailers-only gRPC answer (status in the headers, as tonic sends refusals before the
/// handler runs) with docs/api.md's code.
fn normalize_grpc(mut response: Response) -> Response {
    let Some(status) = tonic::Status::from_header_map(response.headers()) else {
        return response;
    };
    if status.code() == tonic::Code::Ok {
        return response;
    }
    let fixed = crate::grpc::normalize(status.clone());
    if fixed.code() != status.code() {
        let headers = response.headers_mut();
        headers.remove("grpc-status");
        headers.remove("grpc-message");
        headers.remove("grpc-status-details-bin");
        let _ = fixed.add_header(headers);
    }
    response
}
