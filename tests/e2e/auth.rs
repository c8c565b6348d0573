use std::time::Duration;

use serde_json::json;

use crate::util::*;

#[tokio::test]
async fn beyond_loopback_every_api_route_and_grpc_call_needs_a_token() {
    let dir = TempDir::new("auth");
    // No tokens configured: refuses to start on a non-loopback address.
    let mut bare = Proc::spawn(
        &[
            "serve",
            "--addr",
            "0.0.0.0:0",
            "--db",
            dir.db().to_str().unwrap(),
            "--no-demo",
        ],
        &[],
    );
    let st = bare.child.wait().unwrap();
    assert!(!st.success());
    assert!(
        bare.log.lock().unwrap().contains("needs bearer tokens") || {
            std::thread::sleep(Duration::from_millis(200));
            bare.log.lock().unwrap().contains("needs bearer tokens")
        }
    );

    let tokens = dir.0.join("tokens");
    std::fs::write(&tokens, "# team tokens\nsecret-one\n\nsecret-two\n").unwrap();
    let p = Proc::serve_at(
        "0.0.0.0:0",
        &dir.db(),
        &["--tokens-file", tokens.to_str().unwrap()],
    );
    let r = client()
        .get(p.url("/api/v1/datasets"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 401);
    let e: serde_json::Value = r.json().await.unwrap();
    assert_eq!(e["error"]["code"], "unauthorized");
    let r = client()
        .get(p.url("/api/v1/datasets"))
        .bearer_auth("wrong")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 401);
    for t in ["secret-one", "secret-two"] {
        let r = client()
            .get(p.url("/api/v1/datasets"))
            .bearer_auth(t)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 200);
    }
    let r = client()
        .post(p.url("/api/v1/jobs"))
        .json(&json!({"kind": "spin"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 401);
    let r = client().get(p.url("/healthz")).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 200, "health needs no token");

    let channel = tonic::transport::Channel::from_shared(p.url(""))
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut c = calib_proto::calibration_client::CalibrationClient::new(channel.clone());
    let e = c
        .list_datasets(calib_proto::ListDatasetsRequest {})
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::Unauthenticated);
    let mut req = tonic::Request::new(calib_proto::ListDatasetsRequest {});
    req.metadata_mut()
        .insert("authorization", "Bearer secret-two".parse().unwrap());
    assert!(c.list_datasets(req).await.is_ok());
}

/// Whether the server refused a request for want of a token: 401 over REST, or a gRPC
/// trailers-only answer with `grpc-status` 16 (UNAUTHENTICATED).
fn refused(status: u16, grpc_status: Option<&str>) -> bool {
    status == 401 || grpc_status == Some("16")
}

/// One request over h2 with prior knowledge (tonic's channel sends any request as given).
async fn h2_send(
    channel: &tonic::transport::Channel,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: &[u8],
) -> (u16, Option<String>) {
    use tower::ServiceExt;
    let mut req = axum::http::Request::builder().method(method).uri(path);
    for (k, v) in headers {
        req = req.header(*k, *v);
    }
    let body = http_body_util::Full::new(axum::body::Bytes::copy_from_slice(body));
    let req = req.body(tonic::body::Body::new(body)).unwrap();
    let r = tokio::time::timeout(Duration::from_secs(10), channel.clone().oneshot(req))
        .await
        .unwrap_or_else(|_| panic!("h2 {method} {path}: timed out"))
        .unwrap_or_else(|e| panic!("h2 {method} {path}: {e}"));
    let grpc = r
        .headers()
        .get("grpc-status")
        .map(|s| s.to_str().unwrap().to_string());
    (r.status().as_u16(), grpc)
}

/// Auth is decided by route: every content-type (none, gRPC's in any case, text, JSON), both
/// HTTP/1.1 and h2 with prior knowledge, every kind of route (REST, SSE, OpenAPI, gRPC,
/// reflection, unknown paths) needs a token; only health and the dashboard's files are public.
/// A token in any case of the `bearer` scheme passes.
#[tokio::test]
async fn auth_is_decided_by_route_whatever_the_headers() {
    let dir = TempDir::new("auth-matrix");
    let p = Proc::serve_at("0.0.0.0:0", &dir.db(), &["--tokens", "s3cret"]);
    let h1 = reqwest::Client::builder().http1_only().build().unwrap();
    let h2 = tonic::transport::Channel::from_shared(p.url(""))
        .unwrap()
        .connect()
        .await
        .unwrap();
    let frame: &[u8] = b"\0\0\0\0\0"; // one empty protobuf message
    let protected: &[(&str, &str)] = &[
        ("GET", "/api/v1/datasets"),
        ("POST", "/api/v1/jobs"),
        ("GET", "/api/v1/openapi.json"),
        ("GET", "/api/v1/jobs/job_x/events"),
        ("DELETE", "/api/v1/datasets/ds_x"),
        ("POST", "/calib.v1.Calibration/ListDatasets"),
        ("POST", "/calib.v1.Calibration/SubmitJob"),
        ("POST", "/calib.v1.Calibration/DeleteDataset"),
        ("GET", "/calib.v1.Calibration/ListDatasets"),
        (
            "POST",
            "/grpc.reflection.v1.ServerReflection/ServerReflectionInfo",
        ),
        (
            "POST",
            "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo",
        ),
        ("GET", "/no/such/route"),
        ("GET", "/js/../api/v1/datasets"),
    ];
    let public: &[(&str, &str)] = &[
        ("GET", "/healthz"),
        ("GET", "/"),
        ("GET", "/js/api.js"),
        ("POST", "/grpc.health.v1.Health/Check"),
    ];
    let content_types: &[Option<&str>] = &[
        None,
        Some("application/grpc"),
        Some("application/grpc+proto"),
        Some("APPLICATION/GRPC"),
        Some("application/grpc-web"),
        Some("text/plain"),
        Some("application/json"),
    ];
    let tokens: &[(Option<&str>, bool)] = &[
        (None, false),
        (Some("Bearer wrong"), false),
        (Some("Bearer "), false),
        (Some("Basic czNjcmV0"), false),
        (Some("s3cret"), false),
        (Some("Bearer s3cret"), true),
        (Some("bearer s3cret"), true),
        (Some("BEARER s3cret"), true),
    ];
    let mut checked = 0;
    for &(method, path) in protected.iter().chain(public) {
        let is_public = public.contains(&(method, path));
        for ct in content_types {
            for &(auth, valid) in tokens {
                let mut headers = vec![];
                if let Some(ct) = ct {
                    headers.push(("content-type", *ct));
                }
                if let Some(a) = auth {
                    headers.push(("authorization", a));
                }
                let body = if method == "POST" { frame } else { &[][..] };
                let want = !is_public && !valid;
                let what = format!("{method} {path} content-type {ct:?} authorization {auth:?}");

                let mut rb = h1.request(method.parse().unwrap(), p.url(path));
                for (k, v) in &headers {
                    rb = rb.header(*k, *v);
                }
                let r = rb
                    .body(body.to_vec())
                    .timeout(Duration::from_secs(10))
                    .send()
                    .await
                    .unwrap_or_else(|e| panic!("http/1.1 {what}: {e}"));
                let grpc = r
                    .headers()
                    .get("grpc-status")
                    .map(|s| s.to_str().unwrap().to_string());
                let status = r.status().as_u16();
                assert_eq!(
                    refused(status, grpc.as_deref()),
                    want,
                    "http/1.1 {what}: status {status} grpc-status {grpc:?}"
                );

                let (status, grpc) = h2_send(&h2, method, path, &headers, body).await;
                assert_eq!(
                    refused(status, grpc.as_deref()),
                    want,
                    "h2 {what}: status {status} grpc-status {grpc:?}"
                );
                checked += 2;
            }
        }
    }
    assert_eq!(checked, 2 * (protected.len() + public.len()) * 7 * 8);
    // Nothing that the refused requests asked for happened.
    let r = h1
        .get(p.url("/api/v1/jobs"))
        .bearer_auth("s3cret")
        .send()
        .await
        .unwrap();
    let jobs: serde_json::Value = r.json().await.unwrap();
    assert_eq!(jobs["jobs"], json!([]), "{jobs}");
}
