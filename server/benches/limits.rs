//! What the service's job limits rest on, measured in one run:
//!
//! 1. cancel latency of the largest `sr` job the default limits admit (`--max-job-memory`
//!    4 GiB: the population whose estimated peak is just under it, `max_nodes` 255,
//!    `initial_max_depth` 16), cancelled during population initialisation, in the first
//!    generation and later: the time from raising the flag to the job's return;
//! 2. resident memory (VmRSS) before the job, at its peak, after it returned, and after the
//!    runner's `release_free_memory`, so that the memory a job takes is seen to come back.
//!
//! `cargo bench -p calib-server --bench limits`

use std::time::{Duration, Instant};

use std::sync::Arc;

use calib_server::memory::{release_free_memory, resident_bytes};
use calib_worker::budget::estimate;
use calib_worker::job::{DatasetInput, JobKind, JobParams, JobSpec, run};
use calib_worker::meta::DatasetKind;
use calib_worker::progress::{CancelFlag, Ctx, Silent};
use calib_worker::rng::Rng;
use calib_worker::sr::SrParams;
use calib_worker::table::Table;

fn rss_mib() -> f64 {
    resident_bytes().map_or(f64::NAN, |b| b as f64 / f64::from(1u32 << 20))
}

fn spec(population: usize) -> JobSpec {
    let mut p = SrParams::new("y", &["x1", "x2", "x3"]);
    p.population = population;
    p.max_nodes = 255;
    p.initial_max_depth = 16;
    p.generations = 1_000;
    JobSpec {
        kind: JobKind::Sr,
        datasets: vec!["d".into()],
        params: JobParams::Sr(Box::new(p)),
        seed: 1,
    }
}

fn main() {
    let mut rng = Rng::new(3);
    let x: Vec<Vec<f64>> = (0..3)
        .map(|_| (0..300).map(|_| rng.range(0.5, 2.0)).collect())
        .collect();
    let y: Vec<f64> = (0..300).map(|r| x[0][r] * x[1][r] + x[2][r]).collect();
    let d = DatasetInput {
        id: "d".into(),
        name: "d".into(),
        kind: DatasetKind::Table,
        meta: None,
        table: Arc::new(Table::from_columns(vec![
            ("x1".into(), x[0].clone()),
            ("x2".into(), x[1].clone()),
            ("x3".into(), x[2].clone()),
            ("y".into(), y),
        ])),
    };
    // The largest population the default memory limit admits.
    let limit = 4.0 * f64::from(1u32 << 30);
    let mut population = 1_000;
    while estimate(&spec(population * 2), &[300]).peak_bytes < limit {
        population *= 2;
    }
    let est = estimate(&spec(population), &[300]);
    println!(
        "largest admissible sr job: population {population}, max_nodes 255, depth 16 (estimated peak {:.2} GiB)",
        est.peak_bytes / f64::from(1u32 << 30)
    );
    let rss0 = rss_mib();
    println!("RSS before: {rss0:.0} MiB");
    for after in [0.05, 0.5, 2.0, 6.0] {
        let flag = CancelFlag::new();
        let raised = std::sync::Arc::new(std::sync::Mutex::new(None::<Instant>));
        let peak = std::sync::Arc::new(std::sync::Mutex::new(0.0_f64));
        let watcher = {
            let (flag, raised, peak) = (flag.clone(), raised.clone(), peak.clone());
            std::thread::spawn(move || {
                let start = Instant::now();
                while start.elapsed() < Duration::from_secs_f64(after) {
                    let r = rss_mib();
                    let mut p = peak.lock().unwrap();
                    *p = p.max(r);
                    drop(p);
                    std::thread::sleep(Duration::from_millis(10));
                }
                *raised.lock().unwrap() = Some(Instant::now());
                flag.cancel();
            })
        };
        let s = spec(population);
        let out = run(&s, std::slice::from_ref(&d), &Ctx::new(&Silent, flag));
        let returned = Instant::now();
        let cancelled = out.is_err();
        drop(out);
        let kept = rss_mib();
        release_free_memory();
        watcher.join().unwrap();
        let latency = raised.lock().unwrap().map_or(f64::NAN, |t| {
            returned.saturating_duration_since(t).as_secs_f64()
        });
        let rss = rss_mib();
        println!(
            "cancel after {after:>4} s: returned {} in {:.3} s; RSS peak {:.0} MiB, after the job {kept:.0} MiB, after release_free_memory {rss:.0} MiB ({:+.0} MiB vs before)",
            if cancelled { "cancelled" } else { "a result" },
            latency,
            peak.lock().unwrap(),
            rss - rss0
        );
    }
}
