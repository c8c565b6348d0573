//! Guards against browser-side attacks on a service without tokens (loopback): a request
//! must name an allowed host (`Host` or the HTTP/2 authority), so a DNS-rebound page cannot
//! reach it; a write (any method but GET, HEAD, OPTIONS) from another origin is refused
//! (`Sec-Fetch-Site`, else `Origin`), so a page the user visits cannot queue jobs or upload.
//! Requests without these headers (curl, gRPC clients, the terminal client) pass. Overlong
//! URIs are refused here with the envelope.

use std::net::SocketAddr;
use std::sync::Arc;

use axum::extract::{Request, State};
use axum::http::{Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use serde_json::json;

use super::error::ApiError;

/// The longest request target taken, in bytes.
pub const MAX_URI_BYTES: usize = 8 * 1024;

/// The hosts a request may name.
#[derive(Debug, Clone)]
pub struct Guard {
    hosts: Vec<String>,
    any_host: bool,
}

/// The host of `host[:port]` (IPv6 in brackets), lower-cased.
fn host_part(authority: &str) -> String {
    let a = authority.trim();
    let host = if let Some(rest) = a.strip_prefix('[') {
        rest.split(']').next().unwrap_or("")
    } else {
        a.rsplit_once(':')
            .filter(|(_, port)| port.chars().all(|c| c.is_ascii_digit()))
            .map_or(a, |(h, _)| h)
    };
    host.trim_end_matches('.').to_ascii_lowercase()
}

impl Guard {
    /// Loopback names, the bound address and `extra` (`--allowed-hosts`; `*` = any). Bound
    /// to all interfaces without a list, any host is taken (tokens guard that service).
    pub fn new(addr: SocketAddr, extra: &[String]) -> Guard {
        let extra: Vec<String> = extra
            .iter()
            .map(|h| h.trim())
            .filter(|h| !h.is_empty())
            .map(host_part)
            .collect();
        let any_host =
            extra.iter().any(|h| h == "*") || (addr.ip().is_unspecified() && extra.is_empty());
        let mut hosts: Vec<String> = ["localhost", "127.0.0.1", "::1"]
            .into_iter()
            .map(String::from)
            .collect();
        hosts.push(addr.ip().to_string());
        hosts.extend(extra);
        Guard { hosts, any_host }
    }

    fn host_allowed(&self, authority: &str) -> bool {
        self.any_host || self.hosts.contains(&host_part(authority))
    }
}

fn forbidden(code: &'static str, message: String) -> Response {
    ApiError::new(StatusCode::FORBIDDEN, code, message).into_response()
}

/// The request's authority: the HTTP/2 `:authority`, else `Host`.
fn authority(req: &Request) -> Option<String> {
    if let Some(a) = req.uri().authority() {
        return Some(a.as_str().to_string());
    }
    req.headers()
        .get(header::HOST)
        .map(|h| String::from_utf8_lossy(h.as_bytes()).into_owned())
}

/// Why a write is cross-origin, if it is.
fn cross_origin(req: &Request, authority: Option<&str>) -> Option<String> {
    if matches!(*req.method(), Method::GET | Method::HEAD | Method::OPTIONS) {
        return None;
    }
    let h = req.headers();
    if let Some(site) = h.get("sec-fetch-site") {
        let site = String::from_utf8_lossy(site.as_bytes()).to_ascii_lowercase();
        return (!matches!(site.trim(), "same-origin" | "none"))
            .then(|| format!("the browser says the request is {}", site.trim()));
    }
    let origin = h.get(header::ORIGIN)?;
    let origin = String::from_utf8_lossy(origin.as_bytes()).into_owned();
    let origin_authority = origin
        .split_once("://")
        .map(|(_, rest)| rest.trim_end_matches('/'));
    let same = match (origin_authority, authority) {
        (Some(o), Some(a)) => o.eq_ignore_ascii_case(a.trim()),
        _ => false,
    };
    (!same).then(|| {
        format!(
            "Origin `{}` is not this service",
            calib_worker::names::excerpt(&origin)
        )
    })
}

async fn check(State(guard): State<Arc<Guard>>, req: Request, next: Next) -> Response {
    let target = req.uri().path_and_query().map_or(0, |p| p.as_str().len());
    if target > MAX_URI_BYTES {
        return ApiError::new(
            StatusCode::URI_TOO_LONG,
            "uri_too_long",
            format!("the request target has {target} bytes, the limit is {MAX_URI_BYTES}"),
        )
        .with_details(json!({"limit": MAX_URI_BYTES}))
        .into_response();
    }
    let authority = authority(&req);
    if let Some(a) = authority.as_deref().filter(|a| !guard.host_allowed(a)) {
        return forbidden(
            "host_not_allowed",
            format!(
                "the host `{}` is not one this service answers to (allowed: {}; see --allowed-hosts)",
                calib_worker::names::excerpt(a),
                guard.hosts.join(", ")
            ),
        );
    }
    if let Some(why) = cross_origin(&req, authority.as_deref()) {
        return forbidden(
            "cross_origin",
            format!(
                "a write from another site is refused: {why}; use the dashboard served here, or a client that is not a browser"
            ),
        );
    }
    next.run(req).await
}

/// The layers every request passes outside the routes: the error envelope outermost, then
/// this guard.
pub fn wrap(router: axum::Router, guard: Guard) -> axum::Router {
    router
        .layer(axum::middleware::from_fn_with_state(Arc::new(guard), check))
        .layer(axum::middleware::from_fn(super::envelope::normalize_errors))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hosts_by_name_without_port() {
        let g = Guard::new("127.0.0.1:8080".parse().unwrap(), &["calib.lab".into()]);
        for ok in [
            "127.0.0.1:8080",
            "localhost",
            "LOCALHOST:1",
            "[::1]:8080",
            "calib.lab:80",
        ] {
            assert!(g.host_allowed(ok), "{ok}");
        }
        for bad in [
            "evil.example",
            "evil.example:8080",
            "127.0.0.1.evil.example",
            "localhost.evil",
        ] {
            assert!(!g.host_allowed(bad), "{bad}");
        }
        assert!(Guard::new("0.0.0.0:80".parse().unwrap(), &[]).host_allowed("anything"));
        assert!(!Guard::new("0.0.0.0:80".parse().unwrap(), &["a".into()]).host_allowed("b"));
    }
}
