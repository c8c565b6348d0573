//! Service benchmarks, printed as ratios against a baseline measured in the same run:
//! 1. parsing and storing a 300-row x 45-column CSV (baseline: parsing alone);
//! 2. submit-to-succeeded latency of a small `qss` job (baseline: the qss computation alone);
//! 3. SSE fan-out of one job's events to 100 watchers (baseline: one watcher).
//!
//! Run: `cargo bench -p calib-server --features test-jobs --bench service`.

#[path = "common/mod.rs"]
mod common;
use common::{qss_csv, stats};
use std::sync::Arc;
use std::time::{Duration, Instant};

use calib_worker::csv;
use calib_worker::meta::{DatasetKind, EngineMeta};
use calib_worker::method::{DatasetInput, Method};
use calib_worker::progress::{CancelFlag, Ctx, Silent};
use futures_util::StreamExt;
use serde_json::{Value, json};

fn wide_csv(rows: usize, cols: usize, salt: u64) -> Vec<u8> {
    let mut s = String::from("n_e,m_f");
    for c in 2..cols {
        s.push_str(&format!(",x{c}"));
    }
    s.push('\n');
    for r in 0..rows {
        s.push_str(&format!("{},{}", 1000 + r, 1e-3 + r as f64 * 1e-6));
        for c in 2..cols {
            s.push_str(&format!(
                ",{}",
                ((r * 31 + c * 17) as f64).sin() * 1e5 + salt as f64
            ));
        }
        s.push('\n');
    }
    s.into_bytes()
}

async fn upload(c: &reqwest::Client, base: &str, q: &str, body: Vec<u8>) -> Value {
    c.post(format!("{base}/api/v1/datasets?{q}"))
        .header("content-type", "text/csv")
        .body(body)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

async fn run_job(c: &reqwest::Client, base: &str, spec: &Value) -> (String, Duration) {
    let t = Instant::now();
    let job: Value = c
        .post(format!("{base}/api/v1/jobs"))
        .json(spec)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let id = job["id"].as_str().unwrap().to_string();
    let resp = c
        .get(format!("{base}/api/v1/jobs/{id}/events"))
        .send()
        .await
        .unwrap();
    let mut s = resp.bytes_stream();
    while let Some(chunk) = s.next().await {
        if std::str::from_utf8(&chunk.unwrap())
            .unwrap()
            .contains("event: state")
        {
            break;
        }
    }
    (id, t.elapsed())
}

async fn watcher(
    c: reqwest::Client,
    url: String,
    ready: Arc<tokio::sync::Barrier>,
) -> Vec<(u64, Instant)> {
    let resp = c.get(url).send().await.unwrap();
    ready.wait().await;
    let mut s = resp.bytes_stream();
    let mut got = Vec::new();
    let mut buf = String::new();
    while let Some(chunk) = s.next().await {
        buf.push_str(std::str::from_utf8(&chunk.unwrap()).unwrap());
        while let Some(end) = buf.find("\n\n") {
            let block: String = buf.drain(..end + 2).collect();
            if let Some(id) = block.lines().find_map(|l| l.strip_prefix("id: ")) {
                got.push((id.parse().unwrap(), Instant::now()));
            }
            if block.contains("event: state") {
                return got;
            }
        }
    }
    got
}

#[tokio::main]
async fn main() {
    let dir = std::env::temp_dir().join(format!("calib-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let db = dir.join("calib.db");
    let running = common::serve_in_process(db.to_str().unwrap(), &["--no-demo"]).await;
    let shutdown = running.shutdown.clone();
    let base = format!("http://{}", running.addr);
    let c = reqwest::Client::new();

    // 1. Parse and store 300 x 45.
    let n = 30;
    let csvs: Vec<Vec<u8>> = (0..n).map(|i| wide_csv(300, 45, i)).collect();
    let t = Instant::now();
    for b in &csvs {
        std::hint::black_box(csv::parse(b, DatasetKind::Static).unwrap());
    }
    let parse = t.elapsed().as_secs_f64() / n as f64;
    let mut store = Vec::new();
    for b in &csvs {
        let t = Instant::now();
        let v = upload(&c, &base, "name=w&kind=static", b.clone()).await;
        assert!(v["id"].is_string());
        store.push(t.elapsed().as_secs_f64());
    }
    let store = stats(store).0;
    println!(
        "upload 300x45 CSV ({} KiB): parse {:.2} ms, parse+validate+hash+store over HTTP {:.2} ms (median), ratio {:.1}x",
        csvs[0].len() / 1024,
        parse * 1e3,
        store * 1e3,
        store / parse
    );

    // 2. Submit -> succeeded for a small qss job.
    let bytes = qss_csv();
    let ds = upload(
        &c,
        &base,
        "name=q&kind=static&engine=light_duty",
        bytes.clone(),
    )
    .await;
    let id = ds["id"].as_str().unwrap();
    let input = DatasetInput {
        id: id.into(),
        name: "q".into(),
        kind: DatasetKind::Static,
        meta: Some(EngineMeta::light_duty()),
        table: Arc::new(csv::parse(&bytes, DatasetKind::Static).unwrap()),
    };
    let params = calib_worker::qss::QssParams::default();
    let t = Instant::now();
    let reps = 20;
    for _ in 0..reps {
        std::hint::black_box(
            calib_worker::qss::Qss::run(
                &params,
                std::slice::from_ref(&input),
                0,
                &Ctx::new(&Silent, CancelFlag::new()),
            )
            .unwrap(),
        );
    }
    let compute = t.elapsed().as_secs_f64() / reps as f64;
    let mut lat = Vec::new();
    for _ in 0..reps {
        let (_, d) = run_job(&c, &base, &json!({"kind": "qss", "datasets": [id]})).await;
        lat.push(d.as_secs_f64());
    }
    let lat = stats(lat).0;
    println!(
        "qss job (64 rows): compute {:.2} ms, submit->succeeded {:.2} ms (median of {reps}), ratio {:.1}x",
        compute * 1e3,
        lat * 1e3,
        lat / compute
    );

    // 3. SSE fan-out.
    for watchers in [1usize, 100] {
        let job: Value = c
            .post(format!("{base}/api/v1/jobs"))
            .json(&json!({"kind": "spin", "params": {"seconds": 2.0}}))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let url = format!("{base}/api/v1/jobs/{}/events", job["id"].as_str().unwrap());
        let ready = Arc::new(tokio::sync::Barrier::new(watchers + 1));
        let tasks: Vec<_> = (0..watchers)
            .map(|_| tokio::spawn(watcher(reqwest::Client::new(), url.clone(), ready.clone())))
            .collect();
        ready.wait().await;
        let mut all = Vec::new();
        for t in tasks {
            all.push(t.await.unwrap());
        }
        let events = all[0].len();
        let complete = all.iter().filter(|g| g.len() == events).count();
        // Spread: per event, time between the first and the last watcher receiving it.
        let mut spread = Vec::new();
        for k in 0..events {
            let times: Vec<Instant> = all.iter().filter_map(|g| g.get(k).map(|x| x.1)).collect();
            let (lo, hi) = (times.iter().min().unwrap(), times.iter().max().unwrap());
            spread.push(hi.duration_since(*lo).as_secs_f64());
        }
        println!(
            "SSE fan-out to {watchers} watchers: {events} events each, {complete}/{watchers} complete, delivery spread median {:.2} ms, max {:.2} ms",
            stats(spread.clone()).0 * 1e3,
            spread.iter().cloned().fold(0.0, f64::max) * 1e3
        );
    }
    shutdown.cancel();
    let _ = running.done.await;
    let _ = std::fs::remove_dir_all(&dir);
}
