//! A sweep of `sr` over 4 seeds x 3 input subsets on the demo data (the light-duty static set's
//! qss-derived table), run by 2 workers, against the same 12 jobs queued one by one and run one
//! after another by 1 worker; both in the same run, as a wall-time ratio. Each worker is a
//! runner of its own with a 1-thread compute pool and one job at a time (as `calib worker
//! --threads 1 --max-jobs 1`), beside an API process that runs no jobs (`--no-worker`).
//!
//! Run: `cargo bench -p calib-server --bench sweep` (a few minutes on 2 cores).

#[path = "common/mod.rs"]
mod common;
use common::ms_of;
use std::time::{Duration, Instant};

use calib_server::config::{Cli, Command};
use clap::Parser;
use serde_json::{Value, json};
use tokio_util::sync::CancellationToken;

const SEEDS: [u64; 4] = [1, 2, 3, 4];

fn subsets() -> Vec<Vec<&'static str>> {
    vec![
        vec!["gamma_x_o2"],
        vec!["gamma_x_o2", "gamma_phi_b50"],
        vec!["gamma_x_o2", "gamma_phi_b50", "gamma_p_f"],
    ]
}

/// Starts `n` workers on `db` (1 thread, 1 job each); cancel the token to stop them.
fn workers(
    db: &str,
    n: usize,
    threads: &str,
) -> (CancellationToken, Vec<tokio::task::JoinHandle<()>>) {
    let stop = CancellationToken::new();
    let handles = (0..n)
        .map(|_| {
            let Command::Worker(cfg) = Cli::parse_from([
                "calib",
                "worker",
                "--db",
                db,
                "--threads",
                threads,
                "--max-jobs",
                "1",
            ])
            .command
            else {
                unreachable!()
            };
            let stop = stop.clone();
            tokio::spawn(async move { calib_server::work(cfg, stop).await.unwrap() })
        })
        .collect();
    (stop, handles)
}

async fn get(c: &reqwest::Client, url: String) -> Value {
    c.get(url).send().await.unwrap().json().await.unwrap()
}

async fn submit(c: &reqwest::Client, base: &str, spec: &Value) -> String {
    let r = c
        .post(format!("{base}/api/v1/jobs"))
        .json(spec)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 202);
    let j: Value = r.json().await.unwrap();
    j["id"].as_str().unwrap().to_string()
}

/// Waits until job `id` ended; fails unless it succeeded.
async fn wait(c: &reqwest::Client, base: &str, id: &str) {
    loop {
        let j = get(c, format!("{base}/api/v1/jobs/{id}")).await;
        match j["state"].as_str().unwrap() {
            "succeeded" => return,
            "failed" | "cancelled" => panic!("{j}"),
            _ => tokio::time::sleep(Duration::from_millis(20)).await,
        }
    }
}

/// Milliseconds of an RFC 3339 UTC time `YYYY-MM-DDTHH:MM:SS.mmmZ` since that day's midnight.

#[tokio::main]
async fn main() {
    let dir = std::env::temp_dir().join(format!("calib-bench-sweep-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let db = dir.join("calib.db");
    let db_s = db.to_str().unwrap().to_string();
    let running = common::serve_in_process(&db_s, &["--no-worker"]).await;
    let shutdown = running.shutdown.clone();
    let base = format!("http://{}", running.addr);
    let c = reqwest::Client::new();

    // The demo data (queued by `serve` on the empty database) and its qss-derived table.
    let t = Instant::now();
    let (stop, hs) = workers(&db_s, 1, "2");
    let jobs = get(&c, format!("{base}/api/v1/jobs?kind=testbench")).await;
    wait(&c, &base, jobs["jobs"][0]["id"].as_str().unwrap()).await;
    let list = get(&c, format!("{base}/api/v1/datasets")).await;
    let light = list["datasets"]
        .as_array()
        .unwrap()
        .iter()
        .find(|d| d["name"] == "light_duty static")
        .unwrap()["id"]
        .clone();
    let qss = submit(&c, &base, &json!({"kind": "qss", "datasets": [light]})).await;
    wait(&c, &base, &qss).await;
    let q = get(&c, format!("{base}/api/v1/jobs/{qss}/result")).await;
    let derived = q["produced_datasets"][0]["id"].clone();
    stop.cancel();
    for h in hs {
        h.await.unwrap();
    }
    eprintln!("demo data and qss: {:.1} s", t.elapsed().as_secs_f64());

    let params = json!({"target": "gamma_nox", "population": 150, "generations": 12});
    // 1 worker, the 12 jobs queued one by one.
    let (stop, hs) = workers(&db_s, 1, "1");
    let t = Instant::now();
    let mut ids = vec![];
    for inputs in subsets() {
        for seed in SEEDS {
            let mut p = params.clone();
            p["inputs"] = json!(inputs);
            ids.push(
                submit(
                    &c,
                    &base,
                    &json!({"kind": "sr", "datasets": [derived], "seed": seed, "params": p}),
                )
                .await,
            );
        }
    }
    for id in &ids {
        wait(&c, &base, id).await;
    }
    let sequential = t.elapsed().as_secs_f64();
    stop.cancel();
    for h in hs {
        h.await.unwrap();
    }

    // 2 workers, one sweep.
    let (stop, hs) = workers(&db_s, 2, "1");
    let t = Instant::now();
    let sweep = submit(
        &c,
        &base,
        &json!({"kind": "sr", "datasets": [derived], "params": params,
                "sweep": {"seeds": SEEDS, "inputs": subsets()}}),
    )
    .await;
    wait(&c, &base, &sweep).await;
    let swept = t.elapsed().as_secs_f64();
    stop.cancel();
    for h in hs {
        h.await.unwrap();
    }
    // Where the time went: each child's run (started to finished) and which worker ran it.
    let kids = get(&c, format!("{base}/api/v1/jobs?parent={sweep}")).await;
    let mut busy = 0.0;
    let mut by: std::collections::BTreeMap<String, usize> = Default::default();
    for k in kids["jobs"].as_array().unwrap() {
        let t = |f: &str| ms_of(k[f].as_str().unwrap()) as f64;
        busy += (t("finished_at") - t("started_at")) / 1000.0;
        let w = k["claimed_by"]
            .as_str()
            .unwrap()
            .split(' ')
            .next()
            .unwrap()
            .to_string();
        *by.entry(w).or_default() += 1;
    }
    // busy / wall near 2: the two workers ran at once; the ratio below is then what the
    // machine's free cores allow (on a loaded machine each run takes longer).
    println!(
        "sweep children: {busy:.1} s of runs in {swept:.1} s (overlap {:.2}); children per worker {:?}",
        busy / swept,
        by.values().collect::<Vec<_>>()
    );
    let r = get(&c, format!("{base}/api/v1/jobs/{sweep}/result")).await;
    assert_eq!(r["succeeded"], 12, "{r}");
    let best = r["children"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["best"] == true)
        .unwrap();
    // The same seeds and inputs give the same formulas whichever worker ran them.
    let mut same = 0;
    for (child, id) in r["children"].as_array().unwrap().iter().zip(&ids) {
        let own = get(&c, format!("{base}/api/v1/jobs/{id}/result")).await;
        same += usize::from(own["formula"]["text"] == child["formula"]);
    }
    println!(
        "sweep of sr over 4 seeds x 3 input subsets (population 150, 12 generations) on the demo data:\n\
         12 jobs one after another on 1 worker: {sequential:.1} s\n\
         one sweep on 2 workers:                {swept:.1} s\n\
         ratio (sequential / sweep):            {:.2}\n\
         best child: seed {} inputs {} validation error {:.4e}; {same} of 12 formulas equal to the sequential runs'",
        sequential / swept,
        best["seed"],
        best["inputs"],
        best["validation_error"].as_f64().unwrap_or(f64::NAN)
    );
    shutdown.cancel();
    let _ = running.done.await;
    let _ = std::fs::remove_dir_all(&dir);
}
