//! The process under a broken environment: a stderr that
//! fails or stalls, a read-only database, two servers starting at once, and SSE resumed at
//! or past the end of a finished job.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::json;

use crate::util::*;

crate::on_both_backends!(
    two_servers_started_at_once_on_a_fresh_database_both_start,
    sse_resumed_at_or_past_the_end_of_a_finished_job_ends_with_its_state,
);

/// A loopback port that was free a moment ago.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A child process killed when dropped (a failed assertion must not leave it running).
struct KillOnDrop(std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Polls `/healthz` until it answers.
async fn wait_healthy(base: &str, child: &mut std::process::Child) {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Ok(r) = client().get(format!("{base}/healthz")).send().await
            && r.status().as_u16() == 200
        {
            return;
        }
        assert!(child.try_wait().unwrap().is_none(), "calib exited");
        assert!(Instant::now() < deadline, "calib did not become healthy");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Runs three jobs and stops with SIGTERM, with stderr either closed or never read.
async fn serve_with_broken_stderr(keep_reader: bool) {
    let dir = TempDir::new(if keep_reader {
        "stderr-full"
    } else {
        "stderr-closed"
    });
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let mut child = KillOnDrop(
        Command::new(BIN)
            .args(["serve", "--no-demo", "--addr", &addr, "--db"])
            .arg(dir.db())
            // Trace level fills a stalled 64 KiB pipe within the first requests.
            .env("RUST_LOG", "trace")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let child = &mut child.0;
    // Closed now, or held open and never read.
    let reader = child.stderr.take();
    let _held = if keep_reader {
        reader
    } else {
        drop(reader);
        None
    };
    let base = format!("http://{addr}");
    wait_healthy(&base, child).await;
    // Enough requests to log far more than a pipe holds (each logs at debug level).
    let quick = reqwest::Client::builder()
        .timeout(Duration::from_secs(5))
        .build()
        .unwrap();
    for i in 0..1500 {
        let r = quick
            .get(format!("{base}/api/v1/jobs?state=queued"))
            .send()
            .await;
        assert!(
            r.is_ok_and(|r| r.status().as_u16() == 200),
            "request {i} failed or hung while logging"
        );
    }
    let mut ids = Vec::new();
    for _ in 0..3 {
        let r = client()
            .post(format!("{base}/api/v1/jobs"))
            .json(&json!({"kind": "spin", "params": {"seconds": 0.3}}))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 202);
        let j: serde_json::Value = r.json().await.unwrap();
        ids.push(j["id"].as_str().unwrap().to_string());
    }
    let deadline = Instant::now() + Duration::from_secs(30);
    for id in &ids {
        loop {
            let j: serde_json::Value = client()
                .get(format!("{base}/api/v1/jobs/{id}"))
                .send()
                .await
                .unwrap()
                .json()
                .await
                .unwrap();
            if j["state"] == "succeeded" {
                break;
            }
            assert!(j["state"] != "failed" && Instant::now() < deadline, "{j}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
    let t = Instant::now();
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    while child.try_wait().unwrap().is_none() {
        assert!(t.elapsed() < Duration::from_secs(15), "SIGTERM was ignored");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[tokio::test]
async fn a_closed_stderr_neither_kills_jobs_nor_blocks_shutdown() {
    serve_with_broken_stderr(false).await;
}

#[tokio::test]
async fn a_stderr_nobody_reads_does_not_block_the_service() {
    serve_with_broken_stderr(true).await;
}

/// Marks a file immutable (even root cannot write it) until dropped.
struct Immutable(std::path::PathBuf);

impl Immutable {
    fn new(path: std::path::PathBuf) -> Immutable {
        let ok = Command::new("chattr")
            .arg("+i")
            .arg(&path)
            .status()
            .is_ok_and(|s| s.success());
        assert!(
            ok,
            "chattr +i {} failed: this test needs a filesystem with attributes",
            path.display()
        );
        Immutable(path)
    }
}

impl Drop for Immutable {
    fn drop(&mut self) {
        let _ = Command::new("chattr").arg("-i").arg(&self.0).status();
    }
}

#[tokio::test]
async fn health_says_unavailable_when_the_database_cannot_write() {
    let dir = TempDir::new("ro");
    let mut p = Proc::serve(&dir.db(), &[]);
    let (st, _) = upload(&p, "name=a&kind=table", b"a\n1\n").await;
    assert_eq!(st, 201);
    p.interrupt();
    let _ro = Immutable::new(dir.db());
    let p = Proc::serve(&dir.db(), &[]);
    let (st, body) = get_json(&p, "/healthz").await;
    assert_eq!(st, 503, "{body}");
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .contains("cannot be written"),
        "{body}"
    );
    let (st, _) = get_json(&p, "/api/v1/datasets").await;
    assert_eq!(st, 200, "reads still work");
    let mut h = tonic_health::pb::health_client::HealthClient::new(
        tonic::transport::Channel::from_shared(p.url(""))
            .unwrap()
            .connect()
            .await
            .unwrap(),
    );
    for service in ["", "calib.v1.Calibration"] {
        let r = h
            .check(tonic_health::pb::HealthCheckRequest {
                service: service.into(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(
            r.status,
            tonic_health::pb::health_check_response::ServingStatus::NotServing as i32,
            "{service:?}"
        );
    }
}

async fn two_servers_started_at_once_on_a_fresh_database_both_start(backend: Backend) {
    for round in 0..5 {
        let dir = TempDir::new(&format!("race{round}"));
        let Some(db) = dir.db_on(backend).await else {
            return;
        };
        let both: Vec<_> = (0..2)
            .map(|_| {
                let db = db.clone();
                std::thread::spawn(move || Proc::serve(&db, &[]))
            })
            .collect();
        let procs: Vec<Proc> = both
            .into_iter()
            .map(|t| t.join().expect("a server failed to start"))
            .collect();
        for p in &procs {
            let (st, _) = get_json(p, "/healthz").await;
            assert_eq!(st, 200, "round {round}");
        }
    }
}

async fn sse_resumed_at_or_past_the_end_of_a_finished_job_ends_with_its_state(backend: Backend) {
    let dir = TempDir::new("sse-end");
    let Some(db) = dir.db_on(backend).await else {
        return;
    };
    let p = Proc::serve(&db, &[]);
    let (_, job) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "spin", "params": {"seconds": 0.2}}),
    )
    .await;
    let id = job["id"].as_str().unwrap().to_string();
    let url = p.url(&format!("/api/v1/jobs/{id}/events"));
    let all = crate::jobs::read_sse(&url, None).await;
    let last = all.last().unwrap().0;
    for resume in [last, last + 1, 1000] {
        let events = tokio::time::timeout(
            Duration::from_secs(10),
            crate::jobs::read_sse(&url, Some(resume)),
        )
        .await
        .unwrap_or_else(|_| panic!("Last-Event-ID {resume}: the stream never ended"));
        assert_eq!(events.len(), 1, "{events:?}");
        assert_eq!(
            (events[0].1.as_str(), events[0].2["state"].as_str()),
            ("state", Some("succeeded"))
        );
    }
}
