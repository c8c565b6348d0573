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
            std::thread::sleep(std::time::Duration::from_millis(200));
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
