//! `qss` on a 300-row x 45-column static table (100 base-map points, 40 candidates), timed
//! against parsing the same table's CSV in the same process (the baseline: the server parses
//! every upload once, so "qss costs k parses" is the figure that matters).
//!
//! Run: `cargo bench -p calib-worker --bench qss`.

use std::hint::black_box;
use std::sync::Arc;
use std::time::{Duration, Instant};

use calib_worker::csv;
use calib_worker::meta::{DatasetKind, EngineMeta};
use calib_worker::method::{DatasetInput, Method};
use calib_worker::progress::{CancelFlag, Ctx, Silent};
use calib_worker::qss::{Qss, QssParams};
use calib_worker::rng::Rng;
use calib_worker::table::Table;

const ROWS: usize = 300;
const CANDIDATES: usize = 40;

fn table() -> Table {
    let mut rng = Rng::new(1);
    let (mut n_e, mut m_f, mut base) = (Vec::new(), Vec::new(), Vec::new());
    for r in 0..ROWS {
        // The first 100 rows: a jittered 10 x 10 base map; the rest: variations anywhere.
        let (i, j) = ((r % 100) / 10, r % 10);
        let is_base = r < 100;
        let speed = if is_base {
            1000.0 + 300.0 * i as f64 + rng.range(-20.0, 20.0)
        } else {
            rng.range(900.0, 4000.0)
        };
        let load = if is_base {
            (j as f64 + rng.range(0.0, 0.5)) / 10.0
        } else {
            rng.range(0.0, 1.0)
        };
        n_e.push(speed);
        m_f.push(1e-4 + 6e-3 * load * speed / 4000.0);
        base.push(if is_base { 1.0 } else { 0.0 });
    }
    let mut t = Table::from_columns(vec![
        ("n_e".into(), n_e),
        ("m_f".into(), m_f),
        ("base_map".into(), base),
    ]);
    for k in 0..CANDIDATES {
        t.push(
            format!("u{k}"),
            (0..ROWS).map(|_| rng.range(1.0, 2.0)).collect(),
        );
    }
    t.push("nox", (0..ROWS).map(|_| rng.range(1e-6, 1e-4)).collect());
    t.push("pm", (0..ROWS).map(|_| rng.range(0.0, 3.0)).collect());
    t
}

/// Median wall time of `reps` runs.
fn median(reps: usize, mut f: impl FnMut()) -> Duration {
    let mut times: Vec<Duration> = (0..reps)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed()
        })
        .collect();
    times.sort();
    times[reps / 2]
}

fn main() {
    let t = table();
    let bytes = csv::write(&t);
    let input = DatasetInput {
        id: "bench".into(),
        name: "bench".into(),
        kind: DatasetKind::Static,
        meta: Some(EngineMeta::light_duty()),
        table: Arc::new(t),
    };
    let params = QssParams::default();
    let parse = median(30, || {
        black_box(csv::parse(black_box(&bytes), DatasetKind::Static).unwrap());
    });
    let run = median(30, || {
        black_box(
            Qss::run(
                &params,
                std::slice::from_ref(&input),
                0,
                &Ctx::new(&Silent, CancelFlag::new()),
            )
            .unwrap(),
        );
    });
    println!(
        "qss {ROWS} rows x {} columns, 100 base points, {CANDIDATES} candidates: {:.2} x the CSV parse of the same table \
         (parse {:.2} ms, qss {:.2} ms)",
        3 + CANDIDATES + 2,
        run.as_secs_f64() / parse.as_secs_f64(),
        parse.as_secs_f64() * 1e3,
        run.as_secs_f64() * 1e3
    );
}
