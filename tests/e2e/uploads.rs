//! Uploads under load and abuse (issue 12, items 4, 5, 7 and 8): wide headers, memory per
//! byte, concurrent parses, multipart limits, and dataset identity.

use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::big::{one_digit_csv, peak_rss, transient_csv, wide_csv};
use crate::util::*;

#[tokio::test]
async fn a_100k_column_header_parses_in_linear_time_and_the_column_cap_names_itself() {
    let dir = TempDir::new("wide");
    let p = Proc::serve(&dir.db(), &["--max-columns", "100000"]);
    let timed = |columns: usize| {
        let p = &p;
        async move {
            let t = Instant::now();
            let (st, ds) = upload(
                p,
                &format!("name=wide{columns}&kind=table"),
                &wide_csv(columns),
            )
            .await;
            let took = t.elapsed();
            assert_eq!(
                (st, ds["columns"].as_array().map(Vec::len)),
                (201, Some(columns))
            );
            took
        }
    };
    // Linear: ten times the columns take about ten times as long (quadratic before: 88 s for
    // 100k, a hundred times 10k's). The ratio in one run, since the machine may be shared.
    let small = timed(10_000).await;
    let large = timed(100_000).await;
    assert!(
        large < small * 30 + Duration::from_millis(500),
        "100k columns took {large:?}, 10k took {small:?}"
    );

    let q = TempDir::new("wide-cap");
    let p = Proc::serve(&q.db(), &["--max-columns", "500"]);
    let (st, e) = upload(&p, "name=wide&kind=table", &wide_csv(501)).await;
    assert_eq!(st, 422, "{e}");
    assert_eq!(e["error"]["details"]["rule"], "too_many_columns");
    let m = e["error"]["message"].as_str().unwrap();
    assert!(
        m.contains("501") && m.contains("500") && m.contains("max_columns"),
        "{m}"
    );
    let (st, _) = upload(&p, "name=ok&kind=table", &wide_csv(500)).await;
    assert_eq!(st, 201);
}

#[tokio::test]
async fn a_large_upload_peaks_at_a_small_multiple_of_its_values() {
    let dir = TempDir::new("rss");
    let p = Proc::serve(&dir.db(), &[]);
    let csv = one_digit_csv(48 << 20);
    let before = peak_rss(p.child.id());
    let (st, ds) = upload(&p, "name=big&kind=table", &csv).await;
    assert_eq!(st, 201, "{ds}");
    let grown = peak_rss(p.child.id()).saturating_sub(before);
    let per_byte = grown as f64 / csv.len() as f64;
    // The values are 4 bytes per uploaded byte; 12 before (text, copies, doubled vectors).
    assert!(
        per_byte < 6.0,
        "peak RSS grew {per_byte:.2} bytes per uploaded byte"
    );
    let (st, _) = get_json(
        &p,
        &format!("/api/v1/datasets/{}", ds["id"].as_str().unwrap()),
    )
    .await;
    assert_eq!(st, 200);
}

#[tokio::test]
async fn uploads_beyond_the_parallel_parse_limit_wait_then_get_503_with_retry_after() {
    let dir = TempDir::new("par");
    let p = Proc::serve(
        &dir.db(),
        &["--max-parallel-uploads", "1", "--upload-queue-wait", "0.5"],
    );
    // The first upload holds its parse slot while its body trickles in.
    let (tx, rx) = tokio::sync::mpsc::channel::<Result<Vec<u8>, std::io::Error>>(4);
    let first = {
        let url = p.url("/api/v1/datasets?name=slow&kind=table");
        tokio::spawn(async move {
            let body = reqwest::Body::wrap_stream(tokio_stream::wrappers::ReceiverStream::new(rx));
            client()
                .post(url)
                .header("content-type", "text/csv")
                .body(body)
                .send()
                .await
                .unwrap()
                .status()
                .as_u16()
        })
    };
    tx.send(Ok(b"a,b\n1,2\n".to_vec())).await.unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let r = client()
        .post(p.url("/api/v1/datasets?name=second&kind=table"))
        .header("content-type", "text/csv")
        .body("a,b\n3,4\n")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 503);
    assert_eq!(r.headers()["retry-after"], "1");
    let e: Value = r.json().await.unwrap();
    assert_eq!(e["error"]["details"]["limit"], "max_parallel_uploads");
    tx.send(Ok(b"5,6\n".to_vec())).await.unwrap();
    drop(tx);
    assert_eq!(first.await.unwrap(), 201);
    let (st, _) = upload(&p, "name=second&kind=table", b"a,b\n3,4\n").await;
    assert_eq!(st, 201, "the slot is free again");
}

#[tokio::test]
async fn multipart_takes_the_upload_limit_and_every_413_names_its_limit() {
    let dir = TempDir::new("mp");
    let p = Proc::serve(&dir.db(), &["--upload-limit", "8MiB"]);
    // 3 MiB: over axum's 2 MiB default, under the 8 MiB upload limit.
    let csv = transient_csv(3 << 20);
    let (st, ds) = upload_multipart(&p, &json!({"name": "mp", "kind": "transient"}), csv).await;
    assert_eq!(st, 201, "{ds}");
    // Over the limit, multipart and raw: 413 naming the limit applied.
    let csv = transient_csv(9 << 20);
    let form = reqwest::multipart::Form::new()
        .text(
            "meta",
            json!({"name": "mp2", "kind": "transient"}).to_string(),
        )
        .part(
            "csv",
            reqwest::multipart::Part::bytes(csv.clone()).file_name("d.csv"),
        );
    let boundary = form.boundary().to_string();
    let body = form_bytes(form).await;
    let (st, e) = post_raw(
        &p,
        "/api/v1/datasets",
        &format!("multipart/form-data; boundary={boundary}"),
        body,
    )
    .await;
    assert_eq!(st, 413, "{e}");
    let limit = e["error"]["details"]["limit"].as_u64().unwrap();
    assert!(limit >= 8 << 20, "{e}");
    assert!(
        e["error"]["message"]
            .as_str()
            .unwrap()
            .contains(&limit.to_string()),
        "{e}"
    );
    let (st, e) = post_raw(
        &p,
        "/api/v1/datasets?name=raw&kind=transient",
        "text/csv",
        csv,
    )
    .await;
    assert_eq!(st, 413);
    assert!(
        e["error"]["message"]
            .as_str()
            .unwrap()
            .contains(&(8usize << 20).to_string()),
        "{e}"
    );
    assert_eq!(e["error"]["details"]["limit"], 8 << 20);
    // A job spec over its own limit names that one.
    let r = client()
        .post(p.url("/api/v1/jobs"))
        .header("content-type", "application/json")
        .body(vec![b' '; (1 << 20) + 10])
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 413);
    let e: Value = r.json().await.unwrap();
    assert_eq!(e["error"]["details"]["limit"], 1 << 20, "{e}");
}

/// The bytes of a multipart form.
async fn form_bytes(form: reqwest::multipart::Form) -> Vec<u8> {
    use tokio_stream::StreamExt;
    let mut out = Vec::new();
    let mut s = form.into_stream();
    while let Some(chunk) = s.next().await {
        out.extend_from_slice(&chunk.unwrap());
    }
    out
}

/// POSTs over a raw connection and reads the answer even when the server answers before it
/// has read the whole body (as it does for a body over the limit).
async fn post_raw(p: &Proc, path: &str, content_type: &str, body: Vec<u8>) -> (u16, Value) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let s = tokio::net::TcpStream::connect(p.addr.as_deref().unwrap())
        .await
        .unwrap();
    let (mut rd, mut wr) = s.into_split();
    let head = format!(
        "POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\ncontent-type: {content_type}\r\ncontent-length: {}\r\nconnection: close\r\n\r\n",
        body.len()
    );
    let writer = tokio::spawn(async move {
        let _ = wr.write_all(head.as_bytes()).await;
        let _ = wr.write_all(&body).await;
    });
    let mut answer = Vec::new();
    let _ = rd.read_to_end(&mut answer).await;
    writer.abort();
    let text = String::from_utf8_lossy(&answer);
    let status = text.get(9..12).and_then(|s| s.parse().ok()).unwrap_or(0);
    let json = text
        .split_once("\r\n\r\n")
        .and_then(|(_, b)| serde_json::from_str(b).ok())
        .unwrap_or(Value::Null);
    (status, json)
}

#[tokio::test]
async fn the_same_bytes_with_other_metadata_are_a_new_dataset_sharing_the_payload() {
    let dir = TempDir::new("ident");
    let p = Proc::serve(&dir.db(), &[]);
    let csv = qss_static_csv();
    let (st, table) = upload(&p, "name=bench&kind=table", &csv).await;
    assert_eq!((st, table["existing"].as_bool()), (201, Some(false)));
    let (st, stat) = upload(&p, "name=bench&kind=static&engine=heavy_duty", &csv).await;
    assert_eq!(
        (st, stat["existing"].as_bool()),
        (201, Some(false)),
        "{stat}"
    );
    assert_ne!(stat["id"], table["id"]);
    assert_eq!(stat["sha256"], table["sha256"]);
    assert_eq!(stat["kind"], "static");
    assert!(
        stat["meta"]["name"].as_str().unwrap().contains("heavy"),
        "{stat}"
    );
    // The static one has its metadata, so qss accepts it.
    let (st, job) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "qss", "datasets": [stat["id"]], "params": {"outputs": ["nox"]}}),
    )
    .await;
    assert_eq!(st, 202, "{job}");
    // Exactly the same again: the existing one.
    let (st, again) = upload(&p, "name=bench&kind=static&engine=heavy_duty", &csv).await;
    assert_eq!((st, again["existing"].as_bool()), (200, Some(true)));
    assert_eq!(again["id"], stat["id"]);

    // Large payloads live in one shared file; deleting one dataset keeps it for the other.
    let big = transient_csv(3 << 20);
    let (_, a) = upload(&p, "name=a&kind=transient", &big).await;
    let (_, b) = upload(&p, "name=b&kind=transient&engine=light_duty", &big).await;
    assert_eq!(
        (a["storage"].as_str(), b["storage"].as_str()),
        (Some("file"), Some("file"))
    );
    let files = walk(&dir.0.join("blobs"));
    assert_eq!(files.len(), 1, "{files:?}");
    let r = client()
        .delete(p.url(&format!("/api/v1/datasets/{}", a["id"].as_str().unwrap())))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 204);
    let r = client()
        .get(p.url(&format!(
            "/api/v1/datasets/{}/csv",
            b["id"].as_str().unwrap()
        )))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    assert!(r.bytes().await.unwrap().len() > 1 << 20);
    let r = client()
        .delete(p.url(&format!("/api/v1/datasets/{}", b["id"].as_str().unwrap())))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 204);
    assert!(
        walk(&dir.0.join("blobs")).is_empty(),
        "the last user removes the file"
    );
}

/// Every file under `dir`.
fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in entries.flatten() {
        let path = e.path();
        if path.is_dir() {
            out.extend(walk(&path));
        } else {
            out.push(path);
        }
    }
    out
}
