//! Bearer tokens on every `/api` route and every gRPC call when the service listens beyond
//! loopback. Tokens are compared in constant time.

use std::sync::Arc;

use axum::extract::{Request, State};
use axum::http::{StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use subtle::ConstantTimeEq;

use crate::http::error::ApiError;

#[derive(Clone, Default)]
pub struct Tokens(pub Arc<Vec<String>>);

impl Tokens {
    fn accepts(&self, presented: &str) -> bool {
        // Check every token so the time does not reveal which one matched.
        self.0.iter().fold(false, |ok, t| {
            ok | bool::from(t.as_bytes().ct_eq(presented.as_bytes()))
        })
    }
}

fn is_grpc(req: &Request) -> bool {
    req.headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|c| c.starts_with("application/grpc"))
}

pub async fn require_token(State(tokens): State<Tokens>, req: Request, next: Next) -> Response {
    let grpc = is_grpc(&req);
    if !(grpc || req.uri().path().starts_with("/api/")) {
        return next.run(req).await;
    }
    let presented = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .map(str::trim);
    match presented {
        Some(t) if tokens.accepts(t) => next.run(req).await,
        _ if grpc => tonic::Status::unauthenticated(
            "a bearer token is required (authorization: Bearer <token>)",
        )
        .into_http::<axum::body::Body>()
        .into_response(),
        _ => ApiError::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "a bearer token is required: Authorization: Bearer <token>",
        )
        .into_response(),
    }
}
