//! A planted input-selection problem (shared by `tests/ivs.rs` and `benches/ivs.rs`): the
//! target depends on the operating point (`c_m`, `p_mf`) and three of 40 candidates; the
//! others are noisy near-copies of the drivers, functions of the operating point, and pure noise.

use std::sync::Arc;

use calib_worker::meta::DatasetKind;
use calib_worker::method::DatasetInput;
use calib_worker::rng::Rng;
use calib_worker::table::Table;

/// The three planted drivers.
pub const DRIVERS: [&str; 3] = ["drv_a", "drv_b", "drv_c"];

/// `rows` rows; the noise, copies and distractors are drawn from `seed`.
pub fn planted_table(rows: usize, seed: u64) -> Table {
    let mut rng = Rng::new(seed);
    let uniform = |rng: &mut Rng| (0..rows).map(|_| rng.uniform()).collect::<Vec<f64>>();
    let cm = uniform(&mut rng);
    let pm = uniform(&mut rng);
    let drivers: Vec<Vec<f64>> = (0..3).map(|_| uniform(&mut rng)).collect();
    let (a, b, c) = (&drivers[0], &drivers[1], &drivers[2]);
    let y: Vec<f64> = (0..rows)
        .map(|k| {
            1.0 + 0.5 * cm[k]
                + 0.5 * pm[k]
                + (2.0 * (a[k] - 0.5)).tanh()
                + 0.8 * b[k] * pm[k]
                + 2.4 * (c[k] - 0.5).powi(2)
                + 0.02 * rng.normal()
        })
        .collect();
    let mut cols: Vec<(String, Vec<f64>)> = vec![
        ("c_m".into(), cm.iter().map(|v| 6.0 + 8.0 * v).collect()),
        ("p_mf".into(), pm.iter().map(|v| 2e5 + 1e6 * v).collect()),
        ("y".into(), y),
    ];
    for (name, d) in DRIVERS.iter().zip(&drivers) {
        cols.push((name.to_string(), d.clone()));
    }
    // Near-copies: each driver with noise of 0.1 and 0.2 (the drivers' own std is 0.29).
    for (name, d) in DRIVERS.iter().zip(&drivers) {
        for (j, s) in [0.1, 0.2].iter().enumerate() {
            cols.push((
                format!("{name}_copy{j}"),
                d.iter().map(|v| v + s * rng.normal()).collect(),
            ));
        }
    }
    // Functions of the operating point (redundant with the always-in inputs).
    for j in 0..5 {
        let w = rng.range(-1.0, 1.0);
        cols.push((
            format!("op_{j}"),
            (0..rows)
                .map(|k| cm[k] + w * pm[k] + 0.05 * rng.normal())
                .collect(),
        ));
    }
    // Pure distractors.
    for j in 0..26 {
        cols.push((format!("noise_{j:02}"), uniform(&mut rng)));
    }
    Table::from_columns(cols)
}

/// The table as a job input.
pub fn planted_input(id: &str, rows: usize, seed: u64) -> DatasetInput {
    DatasetInput {
        id: id.into(),
        name: id.into(),
        kind: DatasetKind::Table,
        meta: None,
        table: Arc::new(planted_table(rows, seed)),
    }
}
