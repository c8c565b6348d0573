//! Bearer tokens when the service listens beyond loopback, decided by route.
//!
//! The decision looks only at the method and the path, the two things the router dispatches on,
//! never at headers such as `content-type` that a client can vary: a request reaches a handler
//! only if its route is public or it carries a valid token. Public are the liveness checks
//! (`GET /healthz` and the gRPC health service, for probes that carry no credentials) and the
//! dashboard's static files (the page asks for the token itself); every other route needs a
//! token, known or not, REST or gRPC, HTTP/1.1 or h2, including SSE, the OpenAPI document and
//! gRPC reflection. Tokens are compared in constant time.

use std::sync::Arc;

use axum::extract::{Request, State};
use axum::http::{Method, StatusCode, header};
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

/// Who may call a route.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    Public,
    Token,
}

/// The dashboard's files at the top level (the rest live under [`DASHBOARD_DIRS`]).
const DASHBOARD_FILES: [&str; 4] = ["/", "/index.html", "/style.css", "/favicon.ico"];
const DASHBOARD_DIRS: [&str; 2] = ["/js/", "/vendor/"];
/// The gRPC health service (grpc.health.v1), public like `/healthz`.
const GRPC_HEALTH: [&str; 2] = [
    "/grpc.health.v1.Health/Check",
    "/grpc.health.v1.Health/Watch",
];

/// The access rule of a route: public only where listed, a token everywhere else.
pub fn access(method: &Method, path: &str) -> Access {
    let read = method == Method::GET || method == Method::HEAD;
    let plain = !path.contains("..") && !path.contains("//") && !path.contains('%');
    let public = GRPC_HEALTH.contains(&path)
        || (read && path == "/healthz")
        || (read
            && plain
            && (DASHBOARD_FILES.contains(&path)
                || DASHBOARD_DIRS.iter().any(|d| path.starts_with(d))));
    if public {
        Access::Public
    } else {
        Access::Token
    }
}

/// A gRPC path (`/package.Service/Method`) or a gRPC content type: refusals answer in gRPC's
/// form (`grpc-status` 16) rather than JSON. This only chooses the form of the refusal.
fn speaks_grpc(req: &Request) -> bool {
    let grpc_path = req
        .uri()
        .path()
        .trim_start_matches('/')
        .split_once('/')
        .is_some_and(|(service, _)| service.contains('.'));
    let grpc_type = req
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|c| c.to_ascii_lowercase().starts_with("application/grpc"));
    grpc_path || grpc_type
}

/// The token of an `Authorization: Bearer <token>` header; the scheme is case-insensitive
/// (RFC 9110, 11.1).
fn bearer(req: &Request) -> Option<&str> {
    let value = req.headers().get(header::AUTHORIZATION)?.to_str().ok()?;
    let (scheme, token) = value.trim_start().split_once(' ')?;
    scheme
        .eq_ignore_ascii_case("bearer")
        .then(|| token.trim())
        .filter(|t| !t.is_empty())
}

pub async fn require_token(State(tokens): State<Tokens>, req: Request, next: Next) -> Response {
    if access(req.method(), req.uri().path()) == Access::Public {
        return next.run(req).await;
    }
    if bearer(&req).is_some_and(|t| tokens.accepts(t)) {
        return next.run(req).await;
    }
    if speaks_grpc(&req) {
        tonic::Status::unauthenticated("a bearer token is required (authorization: Bearer <token>)")
            .into_http::<axum::body::Body>()
            .into_response()
    } else {
        ApiError::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "a bearer token is required: Authorization: Bearer <token>",
        )
        .into_response()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_listed_routes_are_public() {
        let get = Method::GET;
        let post = Method::POST;
        for p in [
            "/healthz",
            "/",
            "/index.html",
            "/js/app.js",
            "/vendor/uPlot.min.css",
        ] {
            assert_eq!(access(&get, p), Access::Public, "{p}");
        }
        assert_eq!(
            access(&post, "/grpc.health.v1.Health/Check"),
            Access::Public
        );
        for (m, p) in [
            (&get, "/api/v1/datasets"),
            (&get, "/api/v1/openapi.json"),
            (&post, "/api/v1/jobs"),
            (&post, "/calib.v1.Calibration/ListDatasets"),
            (&get, "/calib.v1.Calibration/ListDatasets"),
            (
                &post,
                "/grpc.reflection.v1.ServerReflection/ServerReflectionInfo",
            ),
            (&post, "/healthz"),
            (&post, "/"),
            (&post, "/js/app.js"),
            (&get, "/js/../calib.v1.Calibration/ListDatasets"),
            (&get, "/js/%2e%2e/api/v1/datasets"),
            (&get, "//api/v1/datasets"),
            (&get, "/unknown"),
            (&get, "/healthz/"),
        ] {
            assert_eq!(access(m, p), Access::Token, "{m} {p}");
        }
    }
}
