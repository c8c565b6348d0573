//! Crash recovery, attempt caps, the separate worker process, and graceful shutdown.

use std::time::Duration;

use serde_json::json;

use crate::jobs::read_sse;
use crate::util::*;

crate::on_both_backends!(
    sigkill_mid_job_then_restart_runs_it_to_the_end,
    attempts_are_capped,
    a_separate_worker_process_runs_jobs_and_the_api_streams_them,
    sigint_with_open_streams_exits_promptly_and_requeues_running_jobs,
    a_job_that_crashes_the_worker_fails_alone,
    an_idle_worker_that_polls_once_a_minute_starts_a_new_job_at_once,
);

async fn sigkill_mid_job_then_restart_runs_it_to_the_end(backend: Backend) {
    let dir = TempDir::new("crash");
    let Some(db) = dir.db_on(backend).await else {
        return;
    };
    let mut p = Proc::serve(&db, &["--lease-secs", "1"]);
    let (_, job) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "spin", "params": {"seconds": 2.0}}),
    )
    .await;
    let id = job["id"].as_str().unwrap().to_string();
    let running = wait_state(&p, &id, &["running"], Duration::from_secs(10)).await;
    assert_eq!(running["attempts"], 1);
    tokio::time::sleep(Duration::from_millis(300)).await;
    p.kill(); // SIGKILL: no chance to clean up
    let p = Proc::serve(&db, &["--lease-secs", "1"]);
    let done = wait_state(&p, &id, &["succeeded", "failed"], Duration::from_secs(30)).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    assert_eq!(done["attempts"], 2);
    let (st, r) = get_json(&p, &format!("/api/v1/jobs/{id}/result")).await;
    assert_eq!((st, r["spun_seconds"].as_f64()), (200, Some(2.0)));
}

async fn attempts_are_capped(backend: Backend) {
    let dir = TempDir::new("cap");
    let Some(db) = dir.db_on(backend).await else {
        return;
    };
    let args = ["--lease-secs", "0.6", "--max-attempts", "1"];
    let mut p = Proc::serve(&db, &args);
    let (_, job) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "spin", "params": {"seconds": 30}}),
    )
    .await;
    let id = job["id"].as_str().unwrap().to_string();
    wait_state(&p, &id, &["running"], Duration::from_secs(10)).await;
    p.kill();
    let p = Proc::serve(&db, &args);
    let j = wait_state(&p, &id, &["failed"], Duration::from_secs(20)).await;
    assert!(
        j["error"]
            .as_str()
            .unwrap()
            .contains("gave up after 1 attempts"),
        "{j}"
    );
}

async fn a_separate_worker_process_runs_jobs_and_the_api_streams_them(backend: Backend) {
    let dir = TempDir::new("worker");
    let Some(db) = dir.db_on(backend).await else {
        return;
    };
    let api = Proc::serve(&db, &["--no-worker"]);
    let (_, job) = post_json(
        &api,
        "/api/v1/jobs",
        &json!({"kind": "spin", "params": {"seconds": 0.8}}),
    )
    .await;
    let id = job["id"].as_str().unwrap().to_string();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (_, j) = get_json(&api, &format!("/api/v1/jobs/{id}")).await;
    assert_eq!(j["state"], "queued", "the API process runs no jobs");
    let _worker = Proc::spawn(&["worker", "--db", db.to_str().unwrap()], &[]);
    let events = read_sse(&api.url(&format!("/api/v1/jobs/{id}/events")), None).await;
    assert_eq!(events.last().unwrap().2["state"], "succeeded");
    assert!(
        events.iter().filter(|e| e.1 == "progress").count() >= 2,
        "{events:?}"
    );
}

/// The change watch: a `calib worker` that looks for jobs only once a minute (`--poll-ms`)
/// still claims a job submitted to the API process at once, each time it is idle.
async fn an_idle_worker_that_polls_once_a_minute_starts_a_new_job_at_once(backend: Backend) {
    let dir = TempDir::new("wake");
    let Some(db) = dir.db_on(backend).await else {
        return;
    };
    let api = Proc::serve(&db, &["--no-worker"]);
    let worker = Proc::spawn(
        &["worker", "--db", db.to_str().unwrap(), "--poll-ms", "60000"],
        &[],
    );
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while !worker.log.lock().unwrap().contains("runner started") {
        assert!(
            std::time::Instant::now() < deadline,
            "the worker did not start"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // Past its first look at the queue: idle until the next poll, a minute away.
    tokio::time::sleep(Duration::from_millis(500)).await;
    for _ in 0..3 {
        let submitted = std::time::Instant::now();
        let (st, job) = post_json(
            &api,
            "/api/v1/jobs",
            &json!({"kind": "spin", "params": {"seconds": 0.05}}),
        )
        .await;
        assert_eq!(st, 202, "{job}");
        let id = job["id"].as_str().unwrap();
        let done = wait_state(&api, id, &["succeeded", "failed"], Duration::from_secs(20)).await;
        assert_eq!(done["state"], "succeeded", "{done}");
        let took = submitted.elapsed();
        assert!(
            took < Duration::from_secs(10),
            "a job waited {took:?} for a worker polling once a minute"
        );
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
}

async fn sigint_with_open_streams_exits_promptly_and_requeues_running_jobs(backend: Backend) {
    let dir = TempDir::new("shutdown");
    let Some(db) = dir.db_on(backend).await else {
        return;
    };
    let mut p = Proc::serve(&db, &[]);
    let (_, job) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "spin", "params": {"seconds": 60}}),
    )
    .await;
    let id = job["id"].as_str().unwrap().to_string();
    wait_state(&p, &id, &["running"], Duration::from_secs(10)).await;
    let url = p.url(&format!("/api/v1/jobs/{id}/events"));
    let stream = tokio::spawn(async move { read_sse(&url, None).await });
    tokio::time::sleep(Duration::from_millis(300)).await;
    let took = p.interrupt();
    assert!(took < Duration::from_secs(3), "shutdown took {took:?}");
    let events = tokio::time::timeout(Duration::from_secs(5), stream)
        .await
        .expect("the SSE stream ended")
        .unwrap();
    assert!(
        events.iter().all(|e| e.1 == "progress"),
        "no terminal event: the job was not finished"
    );
    let p = Proc::serve(&db, &["--no-worker"]);
    let (_, j) = get_json(&p, &format!("/api/v1/jobs/{id}")).await;
    assert_eq!(
        (j["state"].as_str(), j["attempts"].as_u64()),
        (Some("queued"), Some(0)),
        "{j}"
    );
}

/// A job that aborts its process (no unwinding can catch that) is failed once it took the
/// process down `--max-attempts` times while running alone; a job that was running beside it
/// when it first crashed is not blamed: it runs alone next and succeeds.
async fn a_job_that_crashes_the_worker_fails_alone(backend: Backend) {
    let dir = TempDir::new("crashloop");
    let Some(db) = dir.db_on(backend).await else {
        return;
    };
    let args = [
        "--lease-secs",
        "0.6",
        "--max-jobs",
        "2",
        "--max-attempts",
        "2",
    ];
    let mut p = Proc::serve(&db, &args);
    let (_, good) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "spin", "params": {"seconds": 1.5}}),
    )
    .await;
    let good = good["id"].as_str().unwrap().to_string();
    wait_state(&p, &good, &["running"], Duration::from_secs(10)).await;
    let (_, bad) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "spin", "params": {"seconds": 0.3, "abort": true}}),
    )
    .await;
    let bad = bad["id"].as_str().unwrap().to_string();
    // Each start runs until the process aborts or both jobs ended; a supervisor restarts it.
    let mut starts = 1;
    loop {
        let ended = tokio::time::timeout(Duration::from_secs(30), async {
            loop {
                if p.child.try_wait().unwrap().is_some() {
                    return false;
                }
                // The process may die between two requests: a refused request is no answer.
                let state = |id: String| {
                    let url = p.url(&format!("/api/v1/jobs/{id}"));
                    async move {
                        let r = client().get(url).send().await.ok()?;
                        let j: serde_json::Value = r.json().await.ok()?;
                        Some(j["state"].as_str()?.to_string())
                    }
                };
                let terminal = |s: Option<String>| {
                    s.is_some_and(|s| ["succeeded", "failed", "cancelled"].contains(&s.as_str()))
                };
                if terminal(state(bad.clone()).await) && terminal(state(good.clone()).await) {
                    return true;
                }
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        })
        .await
        .expect("the jobs end or the process aborts");
        if ended {
            break;
        }
        assert!(starts < 6, "still crash-looping after {starts} starts");
        p = Proc::serve(&db, &args);
        starts += 1;
    }
    let (_, b) = get_json(&p, &format!("/api/v1/jobs/{bad}")).await;
    let (_, g) = get_json(&p, &format!("/api/v1/jobs/{good}")).await;
    assert_eq!(g["state"], "succeeded", "{g}");
    assert_eq!(b["state"], "failed", "{b}");
    assert!(
        b["error"]
            .as_str()
            .unwrap()
            .contains("crashed the worker 2 times"),
        "{b}"
    );
    // First crash with both jobs, then two crashes alone.
    assert_eq!(starts, 4, "{b}");
}
