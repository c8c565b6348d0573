//! Queue latency and throughput of tiny jobs (a `qss` job on 64 rows), with the real `calib`
//! binary: `calib serve` with its in-process runner, and `calib serve --no-worker` with 1, 2
//! and 4 `calib worker` processes on the same database; on SQLite and on PostgreSQL
//! (`CALIB_TEST_PG`, e.g. after `. .ci/postgres`; skipped with a SKIP line without it).
//!
//! Per configuration:
//! - latency: jobs submitted one at a time to idle workers, each watched over SSE until its
//!   terminal event: claim latency (queued -> claimed, from the job row's timestamps) and
//!   submit -> succeeded as the watcher sees it (median, p90), with where the time goes
//!   (submit: the POST until the row exists; wake + claim; run: load, compute, progress,
//!   result; seen: the finish until the watcher has the event). The same with `--poll-only`
//!   (the wake-up path before the change watch) gives the before/after ratio, and so does an
//!   older binary named by `QUEUE_BENCH_BASELINE` (run as it comes, in the same run).
//! - throughput: 1,000 jobs submitted at once; jobs/s from the first submission to the last
//!   finish, and the claim and submit -> succeeded latencies under that load.
//!
//! Timestamps of the job rows have millisecond resolution; the bench reads them on the same
//! host (one clock). Run: `cargo bench -p calib-server --bench queue` (`QUEUE_BENCH_JOBS` and
//! `QUEUE_BENCH_SEQ` override the 1,000 and the 100 sequential jobs).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures_util::StreamExt;
use serde_json::{Value, json};

#[path = "common/mod.rs"]
mod common;
use common::{ms_of, qss_csv, stats};

const BIN: &str = env!("CARGO_BIN_EXE_calib");

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The fields of a runner's "job succeeded" line: where the run phase went [ms].
const RUN_FIELDS: [&str; 6] = [
    "load_ms",
    "compute_ms",
    "progress_writes",
    "progress_ms",
    "store_ms",
    "finish_ms",
];

type Runs = Arc<Mutex<Vec<[f64; 6]>>>;

fn run_fields(line: &str) -> Option<[f64; 6]> {
    let mut out = [0.0; 6];
    for (k, name) in RUN_FIELDS.iter().enumerate() {
        let v = line.split(&format!(" {name}=")).nth(1)?;
        let v: String = v
            .chars()
            .take_while(|c| c.is_ascii_digit() || *c == '.')
            .collect();
        out[k] = v.parse().ok()?;
    }
    Some(out)
}

/// A `calib` child process; killed on drop.
struct Proc {
    child: Child,
    addr: Arc<Mutex<Option<String>>>,
}

impl Proc {
    fn spawn(bin: &str, args: &[&str], cwd: &Path, runs: &Runs) -> Proc {
        let mut child = Command::new(bin)
            .args(args)
            .current_dir(cwd)
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start calib");
        let addr = Arc::new(Mutex::new(None));
        let seen = addr.clone();
        let runs = runs.clone();
        let stderr = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if line.contains("WARN") || line.contains("ERROR") {
                    eprintln!("  calib: {line}");
                }
                if line.contains("job succeeded")
                    && let Some(r) = run_fields(&line)
                {
                    runs.lock().unwrap().push(r);
                }
                if let Some(a) = line.split("addr=").nth(1) {
                    let a: String = a.chars().take_while(|c| !c.is_whitespace()).collect();
                    *seen.lock().unwrap() = Some(a);
                }
            }
        });
        Proc { child, addr }
    }

    fn serve(bin: &str, db: &str, cwd: &Path, extra: &[&str], runs: &Runs) -> (Proc, String) {
        let mut args = vec![
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--db",
            db,
            "--no-demo",
            "--threads",
            "1",
        ];
        args.extend_from_slice(extra);
        let p = Proc::spawn(bin, &args, cwd, runs);
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let addr = p.addr.lock().unwrap().clone();
            if let Some(a) = addr {
                return (p, format!("http://{a}"));
            }
            assert!(Instant::now() < deadline, "calib serve did not start");
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn wall_ms() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
        * 1e3
}

struct Api {
    base: String,
    c: reqwest::Client,
    dataset: String,
}

impl Api {
    async fn new(base: String) -> Api {
        let c = reqwest::Client::new();
        let ds: Value = c
            .post(format!(
                "{base}/api/v1/datasets?name=q&kind=static&engine=light_duty"
            ))
            .header("content-type", "text/csv")
            .body(qss_csv())
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let dataset = ds["id"].as_str().expect("dataset uploaded").to_string();
        Api { base, c, dataset }
    }

    async fn submit(&self) -> String {
        let job: Value = self
            .c
            .post(format!("{}/api/v1/jobs", self.base))
            .json(&json!({"kind": "qss", "datasets": [self.dataset]}))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        job["id"].as_str().expect("job queued").to_string()
    }

    /// Follows a job's SSE stream until its terminal event; returns the state it ended in.
    async fn watch(&self, id: &str) -> String {
        let resp = self
            .c
            .get(format!("{}/api/v1/jobs/{id}/events", self.base))
            .send()
            .await
            .unwrap();
        let mut s = resp.bytes_stream();
        let mut buf = String::new();
        while let Some(chunk) = s.next().await {
            buf.push_str(std::str::from_utf8(&chunk.unwrap()).unwrap());
            if let Some(at) = buf.find("event: state") {
                let rest = &buf[at..];
                if let Some(end) = rest.find("\n\n") {
                    let data = rest[..end].split("data: ").nth(1).unwrap_or("{}");
                    let v: Value = serde_json::from_str(data).unwrap_or(Value::Null);
                    return v["state"].as_str().unwrap_or("?").to_string();
                }
            }
        }
        "stream ended".into()
    }

    async fn job(&self, id: &str) -> Value {
        self.c
            .get(format!("{}/api/v1/jobs/{id}", self.base))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap()
    }

    async fn jobs(&self) -> Vec<Value> {
        let v: Value = self
            .c
            .get(format!("{}/api/v1/jobs?kind=qss", self.base))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        v.as_array()
            .cloned()
            .or_else(|| v["jobs"].as_array().cloned())
            .unwrap_or_default()
    }
}

/// One sequential job's phases [ms].
struct Phases {
    total: f64,
    submit: f64,
    claim: f64,
    run: f64,
    seen: f64,
}

async fn latency(api: &Api, n: usize) -> Vec<Phases> {
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let t0 = wall_ms();
        let started = Instant::now();
        let id = api.submit().await;
        let state = api.watch(&id).await;
        let total = started.elapsed().as_secs_f64() * 1e3;
        let t1 = t0 + total;
        assert_eq!(state, "succeeded", "job {id}");
        let j = api.job(&id).await;
        let at = |k: &str| ms_of(j[k].as_str().unwrap()) as f64;
        let (c, s, f) = (at("created_at"), at("started_at"), at("finished_at"));
        out.push(Phases {
            total,
            submit: c - t0,
            claim: s - c,
            run: f - s,
            seen: t1 - f,
        });
    }
    out
}

fn print_latency(label: &str, p: &[Phases], runs: &Runs) -> f64 {
    let col = |f: fn(&Phases) -> f64| stats(p.iter().map(f).collect());
    let (tm, tp) = col(|p| p.total);
    let (cm, cp) = col(|p| p.claim);
    println!(
        "  {label:<28} submit->succeeded median {tm:6.1} ms p90 {tp:6.1} | claim median {cm:5.1} ms p90 {cp:5.1} | median phases: submit {:.1}, wake+claim {:.1}, run {:.1}, seen {:.1} ms (n={})",
        col(|p| p.submit).0,
        cm,
        col(|p| p.run).0,
        col(|p| p.seen).0,
        p.len()
    );
    let runs = std::mem::take(&mut *runs.lock().unwrap());
    if !runs.is_empty() {
        let med = |k: usize| stats(runs.iter().map(|r| r[k]).collect()).0;
        println!(
            "  {:<28} run phase (runner's own clock, medians): load {:.2}, compute {:.2} (with {} progress writes of {:.2} in all, beside it), store result {:.2}, finish {:.2} ms",
            "",
            med(0),
            med(1),
            med(2),
            med(3),
            med(4),
            med(5)
        );
    }
    tm
}

async fn throughput(api: &Api, n: usize) {
    let started = Instant::now();
    let t0 = wall_ms();
    let ids: std::collections::HashSet<String> = futures_util::stream::iter(0..n)
        .map(|_| api.submit())
        .buffer_unordered(16)
        .collect()
        .await;
    let submitted = started.elapsed().as_secs_f64();
    let deadline = Instant::now() + Duration::from_secs(600);
    let jobs = loop {
        let mut jobs = api.jobs().await;
        jobs.retain(|j| j["id"].as_str().is_some_and(|id| ids.contains(id)));
        let done = jobs
            .iter()
            .filter(|j| {
                matches!(
                    j["state"].as_str(),
                    Some("succeeded" | "failed" | "cancelled")
                )
            })
            .count();
        if done >= n {
            break jobs;
        }
        assert!(Instant::now() < deadline, "{done}/{n} jobs ended in 600 s");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let ok = jobs
        .iter()
        .filter(|j| j["state"] == "succeeded")
        .collect::<Vec<_>>();
    assert_eq!(ok.len(), n, "every job succeeds");
    let at = |j: &Value, k: &str| ms_of(j[k].as_str().unwrap()) as f64;
    let last = ok
        .iter()
        .map(|j| at(j, "finished_at"))
        .fold(f64::MIN, f64::max);
    let wall = (last - t0) / 1e3;
    let (cm, cp) = stats(
        ok.iter()
            .map(|j| at(j, "started_at") - at(j, "created_at"))
            .collect(),
    );
    let (sm, sp) = stats(
        ok.iter()
            .map(|j| at(j, "finished_at") - at(j, "created_at"))
            .collect(),
    );
    println!(
        "  {:<28} {n} jobs in {wall:.2} s = {:6.1} jobs/s (submitted in {submitted:.2} s) | claim median {cm:.0} ms p90 {cp:.0} | submit->succeeded median {sm:.0} ms p90 {sp:.0}",
        "throughput",
        n as f64 / wall
    );
}

struct Backend {
    name: &'static str,
}

impl Backend {
    /// A fresh database of this backend, as `--db` takes it.
    async fn fresh(&self, dir: &Path, tag: &str) -> String {
        match self.name {
            "sqlite" => dir.join(format!("{tag}.db")).to_str().unwrap().to_string(),
            _ => calib_server::store::testing::fresh_postgres(tag)
                .await
                .expect("CALIB_TEST_PG is set"),
        }
    }
}

#[tokio::main]
async fn main() {
    let n = env_usize("QUEUE_BENCH_JOBS", 1000);
    let seq = env_usize("QUEUE_BENCH_SEQ", 100);
    let dir: PathBuf =
        std::env::temp_dir().join(format!("calib-queue-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let pg = std::env::var("CALIB_TEST_PG").is_ok_and(|s| !s.is_empty());
    println!(
        "queue bench: tiny qss jobs (64 rows), {seq} sequential, {n} for throughput; calib = {BIN}"
    );
    // An older binary (e.g. a build of the commit before the change watch) runs the latency
    // phase too, as it comes (its own wake-up path), for a before/after in the same run.
    let baseline = std::env::var("QUEUE_BENCH_BASELINE")
        .ok()
        .filter(|s| !s.is_empty());
    if let Some(b) = &baseline {
        println!("baseline: {b}");
    }
    // (backend, configuration, mode, median submit->succeeded [ms]).
    let mut summary: Vec<(&str, String, &str, f64)> = Vec::new();
    let mut modes = vec![("", BIN), ("--poll-only", BIN)];
    if let Some(b) = &baseline {
        modes.push(("baseline", b.as_str()));
    }
    for backend in [Backend { name: "sqlite" }, Backend { name: "postgres" }] {
        if backend.name == "postgres" && !pg {
            println!("SKIP postgres: CALIB_TEST_PG is not set (`. .ci/postgres` starts one)");
            continue;
        }
        println!("{}:", backend.name);
        // 0 workers: the single-machine default, the runner in the API process.
        for workers in [0usize, 1, 2, 4] {
            for (k, &(mode, bin)) in modes.iter().enumerate() {
                let db = backend.fresh(&dir, &format!("w{workers}m{k}")).await;
                let poll_only: &[&str] = if mode == "--poll-only" {
                    &["--poll-only"]
                } else {
                    &[]
                };
                let mut serve_args: Vec<&str> = poll_only.to_vec();
                if workers > 0 {
                    serve_args.push("--no-worker");
                }
                let runs = Runs::default();
                let (_api, base) = Proc::serve(bin, &db, &dir, &serve_args, &runs);
                let api = Api::new(base).await;
                let mut args = vec!["worker", "--db", &db, "--threads", "1"];
                args.extend_from_slice(poll_only);
                let _procs: Vec<Proc> = (0..workers)
                    .map(|_| Proc::spawn(bin, &args, &dir, &runs))
                    .collect();
                let config = match workers {
                    0 => "serve (in-process runner)".to_string(),
                    1 => "1 worker".to_string(),
                    w => format!("{w} workers"),
                };
                let label = format!("{config} {mode}");
                let lat = latency(&api, if mode.is_empty() { seq } else { seq.min(40) }).await;
                let m = print_latency(&label, &lat, &runs);
                summary.push((backend.name, config, mode, m));
                if mode.is_empty() && workers > 0 {
                    throughput(&api, n).await;
                }
            }
        }
    }
    println!("before/after (median submit->succeeded, other mode / default):");
    for (b, config, mode, m) in &summary {
        if let Some((_, _, _, now)) = summary
            .iter()
            .find(|(b2, c2, m2, _)| b2 == b && c2 == config && m2.is_empty())
            .filter(|_| !mode.is_empty())
        {
            println!(
                "  {b:<8} {config:<26} {mode:<12} {:5.1}x ({m:.1} -> {now:.1} ms)",
                m / now
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
