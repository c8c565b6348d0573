//! A team's deployment on PostgreSQL: one API process and three `calib worker` processes, each
//! in its own working directory (no shared folder: the URL is all they share).

use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};

use serde_json::json;

use crate::util::*;

const JOBS: usize = 200;

/// ~200 small jobs and a sweep of 4 sr children over three workers (a quarter of them read a 1.3 MB dataset uploaded to
/// the API process); one worker is killed with SIGKILL mid-job. Every job
/// succeeds exactly once (one terminal event, one result, one "job succeeded" line in all the
/// workers' logs together), and the killed worker's jobs finish on the other workers.
#[tokio::test]
async fn three_workers_on_postgres_survive_a_sigkill_and_run_every_job_once() {
    let dir = TempDir::new("team");
    let Some(db) = dir.db_on(Backend::Postgres).await else {
        return;
    };
    let url = db.to_str().unwrap().to_string();
    let pg = sqlx::PgPool::connect(&url).await.unwrap();
    let api_dir = TempDir::new("team-api");
    let api = Proc::serve_in_with(&api_dir.0, &db, &["--no-worker"]);
    let worker_dirs: Vec<TempDir> = (0..3)
        .map(|k| TempDir::new(&format!("team-w{k}")))
        .collect();
    let args = [
        "worker",
        "--db",
        &url,
        "--max-jobs",
        "2",
        "--threads",
        "1",
        "--lease-secs",
        "1",
    ];
    let mut workers: Vec<Proc> = worker_dirs
        .iter()
        .map(|d| Proc::spawn_in(&args, &[], Some(&d.0)))
        .collect();
    let pids: Vec<u32> = workers.iter().map(|w| w.child.id()).collect();

    // A dataset above SQLite's file threshold (1.3 MB of values) that every fourth job takes
    // as input: the workers read it from the database, not from any folder.
    let mut csv = String::from("t,n_e,m_f,p_2\n");
    for i in 0..40_000 {
        let t = i as f64 * 0.01;
        csv.push_str(&format!(
            "{t},{},{},{}\n",
            2000.0 + t.sin(),
            0.001,
            1.1e5 + t
        ));
    }
    let (st, ds) = upload(
        &api,
        "name=tr&kind=transient&engine=light_duty",
        csv.as_bytes(),
    )
    .await;
    assert_eq!((st, ds["storage"].as_str()), (201, Some("blob")), "{ds}");
    let ds = ds["id"].as_str().unwrap().to_string();

    let started = Instant::now();
    let mut ids = Vec::with_capacity(JOBS);
    for k in 0..JOBS {
        let datasets = if k % 4 == 0 { vec![ds.clone()] } else { vec![] };
        let (st, job) = post_json(
            &api,
            "/api/v1/jobs",
            &json!({"kind": "spin", "datasets": datasets, "params": {"seconds": 0.25}}),
        )
        .await;
        assert_eq!(st, 202, "{job}");
        ids.push(job["id"].as_str().unwrap().to_string());
    }
    // And a sweep: sr over 4 seeds on a small table, its children claimed by any worker.
    let (st, xy) = upload(&api, "name=xy&kind=table", &crate::sweeps::xy_csv()).await;
    assert_eq!(st, 201, "{xy}");
    let (st, sweep) = post_json(
        &api,
        "/api/v1/jobs",
        &json!({"kind": "sr", "datasets": [xy["id"]], "sweep": {"seeds": [1, 2, 3, 4]},
                "params": {"target": "y", "inputs": ["x1", "x2"], "population": 30, "generations": 3}}),
    )
    .await;
    assert_eq!(st, 202, "{sweep}");
    let sweep = sweep["id"].as_str().unwrap().to_string();
    let (_, kids) = get_json(&api, &format!("/api/v1/jobs?parent={sweep}")).await;
    let kids: Vec<String> = kids["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|k| k["id"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(kids.len(), 4);

    // Wait until the first worker runs a job, then kill it.
    let mark = format!("% pid={} %", pids[0]);
    let running_on_first = || {
        sqlx::query_scalar::<_, String>(
            "SELECT id FROM jobs WHERE state = 'running' AND claimed_by LIKE $1 ORDER BY id",
        )
        .bind(&mark)
        .fetch_all(&pg)
    };
    let deadline = Instant::now() + Duration::from_secs(60);
    while running_on_first().await.unwrap().is_empty() {
        assert!(Instant::now() < deadline, "worker 0 never ran a job");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    workers[0].kill(); // SIGKILL: its leases lapse, the others take its jobs over
    // What it held when it died (it can finish nothing now).
    let victims = running_on_first().await.unwrap();
    assert!(!victims.is_empty(), "the killed worker held no job");

    // The API process (which runs nothing) streams a job that the workers run.
    let watched = ids.last().unwrap().clone();
    let events_url = api.url(&format!("/api/v1/jobs/{watched}/events"));
    let events = crate::jobs::read_sse(&events_url, None);
    let events = tokio::time::timeout(Duration::from_secs(180), events)
        .await
        .expect("the watched job ended");
    assert_eq!(events.last().unwrap().2["state"], "succeeded", "{events:?}");

    let deadline = Instant::now() + Duration::from_secs(180);
    loop {
        let open: i64 = sqlx::query_scalar(
            "SELECT COUNT(*) FROM jobs WHERE state NOT IN ('succeeded', 'failed', 'cancelled')",
        )
        .fetch_one(&pg)
        .await
        .unwrap();
        if open == 0 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "{open} jobs still open; worker logs:\n{}\n{}",
            workers[1].log.lock().unwrap(),
            workers[2].log.lock().unwrap()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let took = started.elapsed();

    // Every job succeeded, with exactly one terminal event and one result.
    let rows: Vec<(String, String, i64, Option<String>)> =
        sqlx::query_as("SELECT id, state, attempts, claimed_by FROM jobs ORDER BY num")
            .fetch_all(&pg)
            .await
            .unwrap();
    // The spin jobs, the sweep and its 4 children.
    assert_eq!(rows.len(), JOBS + 5);
    for (id, state, _, _) in &rows {
        assert_eq!(state, "succeeded", "{id}");
    }
    let terminal: Vec<(String, i64)> = sqlx::query_as(
        "SELECT job_id, COUNT(*) FROM job_events WHERE event = 'state' GROUP BY job_id",
    )
    .fetch_all(&pg)
    .await
    .unwrap();
    assert_eq!(terminal.len(), JOBS + 5);
    assert!(terminal.iter().all(|(_, n)| *n == 1), "{terminal:?}");
    let results: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM job_results")
        .fetch_one(&pg)
        .await
        .unwrap();
    assert_eq!(
        results,
        JOBS as i64 + 4,
        "a sweep's result is gathered when read"
    );

    // No job completed twice: across all workers' logs, one "job succeeded" line per job.
    let mut done_by: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for (k, w) in workers.iter().enumerate() {
        let log = w.log.lock().unwrap().clone();
        for line in log.lines().filter(|l| l.contains("job succeeded")) {
            let id = line
                .split("job=")
                .nth(1)
                .and_then(|r| r.split(|c: char| c.is_whitespace() || c == '}').next())
                .unwrap_or_else(|| panic!("no job id in {line}"));
            done_by.entry(id.to_string()).or_default().push(k);
        }
    }
    let ids_set: BTreeSet<&String> = ids.iter().chain(&kids).collect();
    assert_eq!(done_by.keys().collect::<BTreeSet<_>>(), ids_set);
    for (id, by) in &done_by {
        assert_eq!(by.len(), 1, "{id} succeeded {} times ({by:?})", by.len());
    }

    // The killed worker's jobs ran again and finished on another worker.
    for v in &victims {
        let (_, _, attempts, claimed_by) = rows.iter().find(|r| &r.0 == v).unwrap();
        let claimed_by = claimed_by.as_deref().unwrap();
        assert!(*attempts >= 2, "{v}: {attempts} attempts");
        assert!(
            !claimed_by.contains(&format!(" pid={} ", pids[0])),
            "{v} by {claimed_by}"
        );
        let k = done_by[v][0];
        assert_ne!(k, 0, "{v} finished on the killed worker");
        assert!(
            claimed_by.contains(&format!(" pid={} ", pids[k])),
            "{claimed_by}"
        );
        assert!(claimed_by.contains(" host=") && claimed_by.contains(" threads=1"));
    }
    // Both survivors took part.
    for k in [1, 2] {
        assert!(
            done_by.values().any(|by| by[0] == k),
            "worker {k} ran nothing"
        );
    }
    // The sweep reports its 4 children and the best by validation error.
    let (_, r) = get_json(&api, &format!("/api/v1/jobs/{sweep}/result")).await;
    assert_eq!(
        (
            r["succeeded"].as_u64(),
            r["failed"].as_array().map(Vec::len)
        ),
        (Some(4), Some(0)),
        "{r}"
    );
    let least = r["children"]
        .as_array()
        .unwrap()
        .iter()
        .min_by(|a, b| {
            a["validation_error"]
                .as_f64()
                .unwrap()
                .total_cmp(&b["validation_error"].as_f64().unwrap())
        })
        .unwrap()["id"]
        .clone();
    assert_eq!(r["best"], least, "{r}");
    // Nothing was written beside any process: no blobs/ folder, no database file.
    for d in std::iter::once(&api_dir).chain(&worker_dirs) {
        let entries: Vec<_> = std::fs::read_dir(&d.0).unwrap().collect();
        assert!(entries.is_empty(), "{:?} has {entries:?}", d.0);
    }
    let per_worker: Vec<usize> = (0..3)
        .map(|k| done_by.values().filter(|by| by[0] == k).count())
        .collect();
    eprintln!(
        "team: {JOBS} jobs of 0.25 s on 3 workers x 2 slots (one killed) in {:.1} s; per worker {per_worker:?}; victims {victims:?}",
        took.as_secs_f64()
    );
}
