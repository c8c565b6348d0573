//! Browser-side attacks on a loopback service without tokens: cross-site
//! writes and DNS rebinding are refused, the dashboard's own requests and non-browser clients
//! pass.

use serde_json::json;

use crate::util::*;

#[tokio::test]
async fn cross_site_writes_and_rebound_hosts_are_refused() {
    let dir = TempDir::new("csrf");
    let p = Proc::serve(&dir.db(), &["--allowed-hosts", "calib.lab"]);
    let spec = json!({"kind": "spin", "params": {"seconds": 0.1}}).to_string();
    let c = client();

    // A page elsewhere posting a "simple" request: text/plain JSON.
    let (st, e) = send(
        c.post(p.url("/api/v1/jobs"))
            .header("content-type", "text/plain")
            .header("origin", "https://evil.example")
            .body(spec.clone()),
    )
    .await;
    assert_eq!(
        (st, e["error"]["code"].as_str()),
        (403, Some("cross_origin")),
        "{e}"
    );
    // Without Origin (an old browser), text/plain is still not JSON.
    let (st, e) = send(
        c.post(p.url("/api/v1/jobs"))
            .header("content-type", "text/plain")
            .body(spec.clone()),
    )
    .await;
    assert_eq!(
        (st, e["error"]["code"].as_str()),
        (415, Some("unsupported_media_type")),
        "{e}"
    );
    // A cross-site multipart upload, by Sec-Fetch-Site.
    let form = reqwest::multipart::Form::new()
        .text("meta", json!({"name": "x", "kind": "table"}).to_string())
        .text("csv", "a\n1\n");
    let (st, e) = send(
        c.post(p.url("/api/v1/datasets"))
            .header("sec-fetch-site", "cross-site")
            .multipart(form),
    )
    .await;
    assert_eq!(
        (st, e["error"]["code"].as_str()),
        (403, Some("cross_origin")),
        "{e}"
    );
    // A raw upload as text/plain (a form can send that): not a CSV upload.
    let (st, _) = send(
        c.post(p.url("/api/v1/datasets?name=x&kind=table"))
            .header("content-type", "text/plain")
            .body("a\n1\n"),
    )
    .await;
    assert_eq!(st, 415);
    // DNS rebinding: the page's host name reaches 127.0.0.1.
    let (st, e) = send(
        c.get(p.url("/api/v1/datasets"))
            .header("host", "evil.example"),
    )
    .await;
    assert_eq!(
        (st, e["error"]["code"].as_str()),
        (403, Some("host_not_allowed")),
        "{e}"
    );
    let (st, _) = send(c.get(p.url("/")).header("host", "evil.example:8080")).await;
    assert_eq!(st, 403);
    let (_, list) = get_json(&p, "/api/v1/datasets").await;
    assert_eq!(
        list["datasets"].as_array().unwrap().len(),
        0,
        "nothing was stored"
    );
    let (_, jobs) = get_json(&p, "/api/v1/jobs").await;
    assert_eq!(
        jobs["jobs"].as_array().unwrap().len(),
        0,
        "nothing was queued"
    );

    // The dashboard itself (same origin), an allowed name, and curl-like clients pass.
    let origin = p.url("");
    let (st, e) = send(
        c.post(p.url("/api/v1/jobs"))
            .header("origin", origin.trim_end_matches('/'))
            .header("sec-fetch-site", "same-origin")
            .json(&json!({"kind": "spin", "params": {"seconds": 0.1}})),
    )
    .await;
    assert_eq!(st, 202, "{e}");
    let port = p
        .addr
        .as_ref()
        .unwrap()
        .rsplit(':')
        .next()
        .unwrap()
        .to_string();
    let (st, _) = send(
        c.get(p.url("/api/v1/jobs"))
            .header("host", format!("calib.lab:{port}")),
    )
    .await;
    assert_eq!(st, 200);
    let (st, _) = send(
        c.get(p.url("/api/v1/jobs"))
            .header("host", format!("localhost:{port}")),
    )
    .await;
    assert_eq!(st, 200);
    let (st, _) = upload(&p, "name=ok&kind=table", b"a\n1\n").await;
    assert_eq!(st, 201);
}
