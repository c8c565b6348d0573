//! Slow and idle clients: header, body and idle timeouts, the connection
//! cap, and streams that outlive the idle timeout on their keep-alives.

use std::time::{Duration, Instant};

use calib_proto as pb;
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_stream::StreamExt;

use crate::util::*;

async fn connect(p: &Proc) -> TcpStream {
    TcpStream::connect(p.addr.as_deref().unwrap())
        .await
        .unwrap()
}

/// Reads until the server closes the connection (or `within` passes); returns what came and
/// whether it closed.
async fn read_until_closed(s: &mut TcpStream, within: Duration) -> (String, bool) {
    let deadline = Instant::now() + within;
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match tokio::time::timeout(left, s.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return (String::from_utf8_lossy(&got).into(), true),
            Ok(Ok(n)) => got.extend_from_slice(&buf[..n]),
            Err(_) => return (String::from_utf8_lossy(&got).into(), false),
        }
    }
}

#[tokio::test]
async fn slow_headers_slow_bodies_and_idle_connections_are_cut() {
    let dir = TempDir::new("slow");
    let p = Proc::serve(
        &dir.db(),
        &[
            "--header-timeout",
            "1",
            "--body-timeout",
            "1",
            "--idle-timeout",
            "2",
        ],
    );
    // Headers that never end, a byte every 300 ms: closed after the header timeout.
    let mut s = connect(&p).await;
    let t = Instant::now();
    s.write_all(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        .await
        .unwrap();
    let trickle = async {
        for _ in 0..30 {
            tokio::time::sleep(Duration::from_millis(300)).await;
            if s.write_all(b"X").await.is_err() {
                break;
            }
        }
    };
    trickle.await;
    let (_, closed) = read_until_closed(&mut s, Duration::from_secs(1)).await;
    assert!(closed, "partial headers were held for {:?}", t.elapsed());

    // A connection that never sends a byte.
    let mut s = connect(&p).await;
    let t = Instant::now();
    let (_, closed) = read_until_closed(&mut s, Duration::from_secs(5)).await;
    assert!(
        closed && t.elapsed() < Duration::from_secs(4),
        "{:?}",
        t.elapsed()
    );

    // A keep-alive connection idle after its request.
    let mut s = connect(&p).await;
    s.write_all(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        .await
        .unwrap();
    let t = Instant::now();
    let (answer, closed) = read_until_closed(&mut s, Duration::from_secs(6)).await;
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
    assert!(
        closed && t.elapsed() < Duration::from_secs(5),
        "{:?}",
        t.elapsed()
    );

    // A body at 2 bytes/s: 408 naming the body timeout.
    let mut s = connect(&p).await;
    s.write_all(
        b"POST /api/v1/datasets?name=slow&kind=table HTTP/1.1\r\nHost: 127.0.0.1\r\ncontent-type: text/csv\r\ncontent-length: 1000\r\n\r\na\n",
    )
    .await
    .unwrap();
    let t = Instant::now();
    let mut answer = String::new();
    let mut buf = [0u8; 4096];
    while t.elapsed() < Duration::from_secs(8) && !answer.contains("\r\n\r\n{") {
        let _ = s.write_all(b"1").await;
        if let Ok(Ok(n)) = tokio::time::timeout(Duration::from_millis(500), s.read(&mut buf)).await
        {
            if n == 0 {
                break;
            }
            answer.push_str(&String::from_utf8_lossy(&buf[..n]));
        }
    }
    assert!(
        answer.starts_with("HTTP/1.1 408"),
        "after {:?}: {answer}",
        t.elapsed()
    );
    assert!(answer.contains("body_timeout"), "{answer}");
    assert!(t.elapsed() < Duration::from_secs(5), "{:?}", t.elapsed());
    let (st, _) = get_json(&p, "/healthz").await;
    assert_eq!(st, 200);
}

#[tokio::test]
async fn connections_beyond_the_cap_get_503_and_health_answers_once_they_go() {
    let dir = TempDir::new("cap");
    let p = Proc::serve(
        &dir.db(),
        &["--max-connections", "4", "--header-timeout", "2"],
    );
    let mut idle = Vec::new();
    for _ in 0..4 {
        idle.push(connect(&p).await);
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut s = connect(&p).await;
    s.write_all(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        .await
        .unwrap();
    let (answer, _) = read_until_closed(&mut s, Duration::from_secs(2)).await;
    assert!(answer.starts_with("HTTP/1.1 503"), "{answer}");
    assert!(
        answer.contains("max_connections")
            && answer.to_ascii_lowercase().contains("retry-after: 1"),
        "{answer}"
    );
    // The idle ones are cut after the header timeout; then the service answers again.
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let (st, body) = get_json(&p, "/healthz").await;
    assert_eq!((st, body["status"].as_str()), (200, Some("ok")));
    drop(idle);
}

#[tokio::test]
async fn sse_and_watch_streams_outlive_the_idle_timeout_on_keep_alives() {
    let dir = TempDir::new("keepalive");
    // No worker: the job stays queued and its streams are silent but for keep-alives.
    let p = Proc::serve(&dir.db(), &["--idle-timeout", "1", "--no-worker"]);
    let (st, job) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "spin", "params": {"seconds": 1}}),
    )
    .await;
    assert_eq!(st, 202, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    let sse = {
        let url = p.url(&format!("/api/v1/jobs/{id}/events"));
        tokio::spawn(async move {
            let r = client().get(url).send().await.unwrap();
            let mut body = r.bytes_stream();
            let mut text = String::new();
            while let Some(chunk) = body.next().await {
                text.push_str(&String::from_utf8_lossy(&chunk.unwrap()));
            }
            text
        })
    };
    let watch = {
        let mut c = grpc_client(&p).await;
        let id = id.clone();
        tokio::spawn(async move {
            let mut s = c.watch_job(pb::JobRef { id }).await.unwrap().into_inner();
            let mut last = None;
            while let Some(ev) = s.next().await {
                last = Some(ev.unwrap());
            }
            last
        })
    };
    tokio::time::sleep(Duration::from_secs(4)).await;
    assert!(
        !sse.is_finished() && !watch.is_finished(),
        "a stream was cut while idle"
    );
    let (st, _) = post_json(&p, &format!("/api/v1/jobs/{id}/cancel"), &json!({})).await;
    assert_eq!(st, 202);
    let text = tokio::time::timeout(Duration::from_secs(5), sse)
        .await
        .unwrap()
        .unwrap();
    assert!(
        text.matches("\n:").count() + usize::from(text.starts_with(':')) >= 3,
        "keep-alive comments: {text}"
    );
    assert!(text.contains("event: state"), "{text}");
    let last = tokio::time::timeout(Duration::from_secs(5), watch)
        .await
        .unwrap()
        .unwrap();
    assert!(
        matches!(&last, Some(pb::JobEvent { event: Some(pb::job_event::Event::State(s)), .. }) if s == "cancelled"),
        "{last:?}"
    );
    let _: Value = get_json(&p, &format!("/api/v1/jobs/{id}")).await.1;
}

#[tokio::test]
async fn idle_sockets_beyond_the_descriptor_limit_do_not_starve_health() {
    let dir = TempDir::new("fds");
    let p = Proc::serve(&dir.db(), &["--header-timeout", "2"]);
    let limited = std::process::Command::new("prlimit")
        .args(["--pid", &p.child.id().to_string(), "--nofile=256:256"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        limited,
        "prlimit failed: this test needs util-linux prlimit"
    );
    let mut idle = Vec::new();
    for _ in 0..300 {
        idle.push(connect(&p).await);
    }
    // The server runs out of descriptors, backs off, and cuts the silent sockets after the
    // header timeout; then it answers again.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let t = Instant::now();
    let r = reqwest::Client::builder()
        .timeout(Duration::from_secs(8))
        .build()
        .unwrap()
        .get(p.url("/healthz"))
        .send()
        .await;
    assert!(
        r.as_ref().is_ok_and(|r| r.status().as_u16() == 200),
        "healthz after {:?}: {r:?}",
        t.elapsed()
    );
    drop(idle);
}
