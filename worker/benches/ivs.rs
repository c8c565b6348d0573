//! Benchmarks of the `ivs` job. Run: `cargo bench -p calib-worker --bench ivs [-- network recovery thesis real]`
//! (no section names = all). Prints figures; never asserts on time. `thesis` also compares the
//! network fit with the previous one (kept here as `baseline`) on the same networks in the same
//! run.

#[path = "../tests/support/planted.rs"]
mod planted;

use std::time::Instant;

use rayon::prelude::*;

use calib_worker::ivs::fitness::{Fitness, Prepared};
use calib_worker::ivs::network::{LmOptions, Mlp, Samples, train_lm};
use calib_worker::ivs::{Ivs, IvsParams, IvsResult, Mutation};
use calib_worker::method::{DatasetInput, Method};
use calib_worker::progress::{CancelFlag, Ctx, Silent};
use calib_worker::rng::Rng;

fn ivs(p: &IvsParams, seed: u64, inputs: &[DatasetInput]) -> IvsResult {
    Ivs::run(p, inputs, seed, &Ctx::new(&Silent, CancelFlag::new()))
        .unwrap()
        .result
}

fn mean_sd(v: &[f64]) -> (f64, f64) {
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    (
        mean,
        (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1).max(1) as f64).sqrt(),
    )
}

/// Row-major training and validation samples of `names` (scaled as the fitness scales them).
fn samples(
    t: &calib_worker::table::Table,
    names: &[&str],
    is_val: &[bool],
) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let scaled = |c: &[f64]| {
        let lo = c.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = c.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        c.iter()
            .map(|v| 2.0 * (v - lo) / (hi - lo) - 1.0)
            .collect::<Vec<_>>()
    };
    let cols: Vec<Vec<f64>> = names.iter().map(|n| scaled(t.column(n).unwrap())).collect();
    let y = scaled(t.column("y").unwrap());
    let (mut xt, mut yt, mut xv, mut yv) = (vec![], vec![], vec![], vec![]);
    for k in 0..y.len() {
        let (x, yy) = if is_val[k] {
            (&mut xv, &mut yv)
        } else {
            (&mut xt, &mut yt)
        };
        x.extend(cols.iter().map(|c| c[k]));
        yy.push(y[k]);
    }
    (xt, yt, xv, yv)
}

/// Network speed, and the fitness noise with the first start only vs the best of three.
fn network() {
    println!("== network: 5 tanh neurons on 300 rows (210 train / 90 validation), planted data");
    let t = planted::planted_table(300, 1);
    let names = ["c_m", "p_mf", "drv_a", "drv_b", "drv_c", "drv_b_copy0"];
    let cols: Vec<&[f64]> = names.iter().map(|n| t.column(n).unwrap()).collect();
    let is_val: Vec<bool> = (0..300).map(|k| k % 10 >= 7).collect();
    let data = Prepared::new(&cols, t.column("y").unwrap(), &is_val);
    let fit = |restarts, seed| Fitness {
        datasets: vec![vec![data.clone()]],
        always_in: 2,
        n_desired: 3,
        hidden: 5,
        restarts,
        lm: LmOptions::default(),
        seed,
    };
    let cancel = CancelFlag::new();
    let truth = [true, true, true, false];
    let copy = [true, false, true, true];
    let seeds = 40;
    let (xt, yt, xv, yv) = samples(&t, &names[..5], &is_val);
    let (train, val) = (
        Samples {
            x: &xt,
            y: &yt,
            inputs: 5,
        },
        Samples {
            x: &xv,
            y: &yv,
            inputs: 5,
        },
    );
    for max_epochs in [200, 1000] {
        let opts = LmOptions {
            max_epochs,
            ..LmOptions::default()
        };
        let start = Instant::now();
        let fits: Vec<_> = (0..seeds)
            .map(|s| {
                train_lm(
                    Mlp::random(5, 5, &mut Rng::new(s)),
                    train,
                    val,
                    &opts,
                    &cancel,
                )
            })
            .collect();
        let dt = start.elapsed().as_secs_f64() / seeds as f64;
        let epochs = fits.iter().map(|f| f.epochs as f64).sum::<f64>() / seeds as f64;
        let capped = fits.iter().filter(|f| f.epochs == max_epochs).count();
        let mse = fits.iter().map(|f| f.validation_mse).sum::<f64>() / seeds as f64;
        println!(
            "  train_lm, max_epochs {max_epochs}: {:.2} ms per network, {epochs:.0} epochs on average, \
             {capped}/{seeds} at the cap, mean validation MSE {mse:.5}",
            1e3 * dt
        );
    }
    let mut per_start = 0.0;
    for restarts in [1, 3] {
        let start = Instant::now();
        let t: Vec<f64> = (0..seeds)
            .map(|s| fit(restarts, s).evaluate(&truth, &cancel).mse_sum)
            .collect();
        let c: Vec<f64> = (0..seeds)
            .map(|s| fit(restarts, s).evaluate(&copy, &cancel).mse_sum)
            .collect();
        let dt = start.elapsed().as_secs_f64() / (2 * seeds) as f64;
        let ((tm, ts), (cm, cs)) = (mean_sd(&t), mean_sd(&c));
        let wrong = t.iter().zip(&c).filter(|(a, b)| a >= b).count();
        if restarts == 1 {
            per_start = dt;
            println!(
                "  first start only: {:.0} networks/s ({:.2} ms per network, 5 inputs)",
                1.0 / dt,
                1e3 * dt
            );
        } else {
            println!(
                "  best of 3 starts: {:.2} ms per subset = {:.2}x the first-start-only time",
                1e3 * dt,
                dt / per_start
            );
        }
        println!(
            "    fitness over {seeds} seeds: planted {tm:.5} (sd {ts:.5}), near-copy drv_b_copy0 {cm:.5} (sd {cs:.5}); \
             near-copy judged better in {wrong} of {seeds}"
        );
    }
}

/// Planted-subset recovery, `point` vs `per_bit`, at a reduced budget.
fn recovery() {
    let seeds = 10;
    println!(
        "== recovery: planted subset best of size 3, restarts 2, {seeds} seeds (data and search seeded alike)"
    );
    for (population, generations) in [(80, 20), (150, 25)] {
        for mutation in [Mutation::Point, Mutation::PerBit] {
            let p = IvsParams {
                population,
                generations,
                restarts: 2,
                mutation,
                ..IvsParams::new("y")
            };
            let start = Instant::now();
            let (mut found, mut subsets) = (0, 0);
            for seed in 1..=seeds {
                let r = ivs(&p, seed, &[planted::planted_input("d", 300, seed)]);
                let mut best = r.of_size(3).expect("evaluated")[0].inputs.clone();
                best.sort();
                found += (best == planted::DRIVERS) as usize;
                subsets += r.unique_subsets;
            }
            let dt = start.elapsed().as_secs_f64();
            println!(
                "  {population} x {generations}, {mutation:?}: recovered {found}/{seeds}, {:.0} unique subsets per run, {:.1} s per run",
                subsets as f64 / seeds as f64,
                dt / seeds as f64
            );
        }
    }
}

/// The network fit as it was before the speed work, kept as the baseline of the speed
/// comparison: the same `trainlm` loop, with libm's `exp` in the activation, a full forward
/// pass for the Jacobian each epoch (the accepted trial's is recomputed), the normal
/// equations accumulated one row at a time, and nalgebra's Cholesky.
mod baseline {
    use calib_worker::ivs::network::{LmOptions, Mlp, Samples, Trained};
    use calib_worker::progress::CancelFlag;
    use nalgebra::{DMatrix, DVector};

    /// `tansig` by libm's `exp`, as the fit had it.
    fn tansig(z: f64) -> f64 {
        2.0 / (1.0 + (-2.0 * z).exp()) - 1.0
    }

    fn predict(net: &Mlp, x: &[f64]) -> f64 {
        let n = net.inputs;
        let out = &net.weights[net.hidden * (n + 1)..];
        let mut y = out[net.hidden];
        for (w, v) in net.weights.chunks_exact(n + 1).zip(&out[..net.hidden]) {
            let z = w[n] + w[..n].iter().zip(x).map(|(a, b)| a * b).sum::<f64>();
            y += v * tansig(z);
        }
        y
    }

    fn row<'a>(d: &Samples<'a>, k: usize) -> &'a [f64] {
        &d.x[k * d.inputs..(k + 1) * d.inputs]
    }

    fn mse(net: &Mlp, data: Samples) -> f64 {
        let sse: f64 = (0..data.rows())
            .map(|k| (data.y[k] - predict(net, row(&data, k))).powi(2))
            .sum();
        sse / data.rows().max(1) as f64
    }

    fn residuals_and_jacobian(
        net: &Mlp,
        data: Samples,
        e: &mut DVector<f64>,
        jt: &mut DMatrix<f64>,
    ) {
        let n = net.inputs;
        let h = net.hidden;
        let out = &net.weights[h * (n + 1)..];
        let mut act = vec![0.0; h];
        for k in 0..data.rows() {
            let x = row(&data, k);
            let mut y = out[h];
            for ((a, w), v) in act.iter_mut().zip(net.weights.chunks_exact(n + 1)).zip(out) {
                *a = tansig(w[n] + w[..n].iter().zip(x).map(|(p, q)| p * q).sum::<f64>());
                y += v * *a;
            }
            e[k] = data.y[k] - y;
            let mut col = jt.column_mut(k);
            for (j, &a) in act.iter().enumerate() {
                let d = out[j] * (1.0 - a * a);
                let base = j * (n + 1);
                for (i, &xi) in x.iter().enumerate() {
                    col[base + i] = d * xi;
                }
                col[base + n] = d;
                col[h * (n + 1) + j] = a;
            }
            col[h * (n + 2)] = 1.0;
        }
    }

    fn normal_equations(jt: &DMatrix<f64>, e: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>) {
        let p = jt.nrows();
        let mut upper = vec![0.0; p * p];
        let mut jte = DVector::zeros(p);
        for (k, r) in jt.column_iter().enumerate() {
            let r = r.as_slice();
            for (a, &ra) in r.iter().enumerate() {
                for (acc, &rb) in upper[a * p + a..(a + 1) * p].iter_mut().zip(&r[a..]) {
                    *acc += ra * rb;
                }
                jte[a] += ra * e[k];
            }
        }
        let jtj = DMatrix::from_fn(p, p, |i, j| {
            if i <= j {
                upper[i * p + j]
            } else {
                upper[j * p + i]
            }
        });
        (jtj, jte)
    }

    pub fn train_lm(
        mut net: Mlp,
        train: Samples,
        validation: Samples,
        opts: &LmOptions,
        cancel: &CancelFlag,
    ) -> Trained {
        let p = net.weights.len();
        let m = train.rows();
        let mut e = DVector::zeros(m);
        let mut jt = DMatrix::zeros(p, m);
        let mut mu = opts.mu;
        let mut sse = mse(&net, train) * m as f64;
        let mut best = Trained {
            validation_mse: mse(&net, validation),
            training_mse: sse / m.max(1) as f64,
            net: net.clone(),
            epochs: 0,
        };
        let mut fails = 0;
        let mut trial = net.clone();
        for epoch in 1..=opts.max_epochs {
            if cancel.is_cancelled() {
                break;
            }
            residuals_and_jacobian(&net, train, &mut e, &mut jt);
            let (jtj, jte) = normal_equations(&jt, &e);
            if 2.0 * jte.norm() / (m.max(1) as f64) < opts.min_grad {
                break;
            }
            let mut stepped = false;
            while mu <= opts.mu_max {
                let mut a = jtj.clone();
                for i in 0..p {
                    a[(i, i)] += mu;
                }
                if let Some(step) = a.cholesky().map(|c| c.solve(&jte)) {
                    for ((t, w), s) in trial.weights.iter_mut().zip(&net.weights).zip(step.iter()) {
                        *t = w + s;
                    }
                    let new_sse = mse(&trial, train) * m as f64;
                    if new_sse.is_finite() && new_sse < sse {
                        std::mem::swap(&mut net, &mut trial);
                        sse = new_sse;
                        mu *= opts.mu_dec;
                        stepped = true;
                        break;
                    }
                }
                mu *= opts.mu_inc;
            }
            best.epochs = epoch;
            if !stepped {
                break;
            }
            let val = mse(&net, validation);
            if val < best.validation_mse {
                best.validation_mse = val;
                best.training_mse = sse / m as f64;
                best.net.weights.copy_from_slice(&net.weights);
                fails = 0;
            } else if val > best.validation_mse {
                fails += 1;
                if fails >= opts.max_fail {
                    break;
                }
            }
        }
        best
    }
}

/// Networks/s of the fit against the baseline in the same run, on the same networks: the
/// thesis-scale data (two planted engines of 300 rows, 40 candidates), random subsets of 1-8
/// candidates plus the operating point, 3 starts each, all threads, the fastest of five
/// alternating rounds each; whether both rank the planted subset first among those of its
/// size, and how far their fitness values differ.
fn fit_vs_baseline() {
    let threads = rayon::current_num_threads();
    let tables = [
        planted::planted_table(300, 21),
        planted::planted_table(300, 22),
    ];
    let candidates: Vec<String> = tables[0]
        .names()
        .iter()
        .filter(|n| !["c_m", "p_mf", "y"].contains(&n.as_str()))
        .cloned()
        .collect();
    let is_val: Vec<bool> = (0..300).map(|k| k % 10 >= 7).collect();
    let mut rng = Rng::new(17);
    let mut subsets: Vec<Vec<&str>> = vec![planted::DRIVERS.to_vec()];
    while subsets.len() < 120 {
        let size = 1 + (rng.uniform() * 8.0) as usize;
        let mut s: Vec<&str> = Vec::new();
        while s.len() < size {
            let c = candidates[(rng.uniform() * candidates.len() as f64) as usize].as_str();
            if !s.contains(&c) {
                s.push(c);
            }
        }
        subsets.push(s);
    }
    // (subset, dataset, start) -> the training and validation samples
    let jobs: Vec<(usize, usize, u64)> = (0..subsets.len())
        .flat_map(|s| (0..2).flat_map(move |d| (0..3).map(move |k| (s, d, k))))
        .collect();
    type Split = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);
    let data: Vec<Vec<Split>> = subsets
        .iter()
        .map(|s| {
            let names: Vec<&str> = ["c_m", "p_mf"]
                .into_iter()
                .chain(s.iter().copied())
                .collect();
            tables.iter().map(|t| samples(t, &names, &is_val)).collect()
        })
        .collect();
    let cancel = CancelFlag::new();
    let opts = LmOptions::default();
    let run = |fit: &(dyn Fn(Mlp, Samples, Samples, &LmOptions, &CancelFlag) -> f64 + Sync)| {
        let start = Instant::now();
        let mse: Vec<f64> = jobs
            .par_iter()
            .map(|&(s, d, k)| {
                let (xt, yt, xv, yv) = &data[s][d];
                let inputs = subsets[s].len() + 2;
                let train = Samples {
                    x: xt,
                    y: yt,
                    inputs,
                };
                let val = Samples {
                    x: xv,
                    y: yv,
                    inputs,
                };
                let net = Mlp::random(inputs, 5, &mut Rng::derive(1, &[s as u64, d as u64, k]));
                fit(net, train, val, &opts, &cancel)
            })
            .collect();
        (start.elapsed().as_secs_f64(), mse)
    };
    // alternating rounds, the fastest of each: the machine may be shared
    let (mut t_new, mut t_old) = (f64::INFINITY, f64::INFINITY);
    let (mut new, mut old) = (vec![], vec![]);
    for _ in 0..5 {
        let (t, m) = run(&|n, t, v, o, c| train_lm(n, t, v, o, c).validation_mse);
        (t_new, new) = (t_new.min(t), m);
        let (t, m) = run(&|n, t, v, o, c| baseline::train_lm(n, t, v, o, c).validation_mse);
        (t_old, old) = (t_old.min(t), m);
    }
    let fitness = |mse: &[f64]| -> Vec<f64> {
        (0..subsets.len())
            .map(|s| {
                (0..2)
                    .map(|d| {
                        (0..3)
                            .map(|k| mse[(s * 2 + d) * 3 + k])
                            .fold(f64::INFINITY, f64::min)
                    })
                    .sum()
            })
            .collect()
    };
    let (f_new, f_old) = (fitness(&new), fitness(&old));
    // the planted subset (entry 0) against the other subsets of its size
    let rank_first = |f: &[f64]| {
        (1..f.len())
            .filter(|&s| subsets[s].len() == 3)
            .all(|s| f[s] > f[0])
    };
    let worst = f_new
        .iter()
        .zip(&f_old)
        .map(|(a, b)| (a / b - 1.0).abs())
        .fold(0.0, f64::max);
    println!(
        "  fit vs baseline, same run, {} networks on {threads} threads: {:.0} networks/s vs {:.0} (baseline): {:.2}x; \
         planted subset best of the {} subsets of size 3: {} (baseline {}); largest fitness difference {:.1e} relative",
        jobs.len(),
        jobs.len() as f64 / t_new,
        jobs.len() as f64 / t_old,
        t_old / t_new,
        subsets.iter().filter(|s| s.len() == 3).count(),
        rank_first(&f_new),
        rank_first(&f_old),
        worst
    );
}

/// The thesis-scale run: population 500, 100 generations, 40 candidates, two engines of 300 points.
fn thesis() {
    let threads = rayon::current_num_threads();
    println!(
        "== thesis scale: population 500 x 100 generations, 40 candidates, 2 datasets x 300 rows, {threads} threads"
    );
    let inputs = [
        planted::planted_input("light", 300, 21),
        planted::planted_input("heavy", 300, 22),
    ];
    let p = IvsParams::new("y");
    let start = Instant::now();
    let r = ivs(&p, 1, &inputs);
    let dt = start.elapsed().as_secs_f64();
    let mut best = r.of_size(3).expect("evaluated")[0].inputs.clone();
    best.sort();
    println!(
        "  wall {dt:.1} s, {} networks ({:.0} networks/s; thesis ~0.1 networks/s = {:.0}x), {} unique subsets, {} cache hits",
        r.networks_trained,
        r.networks_trained as f64 / dt,
        r.networks_trained as f64 / dt / 0.1,
        r.unique_subsets,
        r.cache_hits
    );
    println!(
        "  best of size 3: {best:?} (planted: {})",
        best == planted::DRIVERS
    );
    fit_vs_baseline();
    for f in r.front.iter().filter(|f| (1..7).contains(&f.size)) {
        let e = &f.entries[0];
        println!(
            "    size {}: {:?} mse_sum {:.5}",
            f.size, e.inputs, e.mse_sum
        );
    }
}

/// Real data: gas-turbine NOx (UCI 551), trained on 2011-2012 and validated on 2013 as the
/// paper does (every `STRIDE`-th hour, to keep the run short; the rows are hourly and strongly
/// autocorrelated, so little information is lost).
fn real() {
    const STRIDE: usize = 8;
    let dir = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/data/gas_turbine_uci551/"
    );
    let inputs = ["AT", "AP", "AH", "AFDP", "GTEP", "TIT", "TAT", "TEY", "CDP"];
    let mut cols: Vec<Vec<f64>> = vec![vec![]; inputs.len() + 2];
    for (year, validation) in [("2011", 0.0), ("2012", 0.0), ("2013", 1.0)] {
        let bytes = std::fs::read(format!("{dir}gt_{year}.csv")).expect("gas turbine data");
        let t = calib_worker::csv::parse(&bytes, calib_worker::meta::DatasetKind::Table).unwrap();
        for (c, name) in inputs.iter().chain(["NOX"].iter()).enumerate() {
            cols[c].extend(t.column(name).unwrap().iter().step_by(STRIDE));
        }
        let rows = t.rows().div_ceil(STRIDE);
        cols[inputs.len() + 1].extend(std::iter::repeat_n(validation, rows));
    }
    let names = inputs
        .iter()
        .chain(["NOX", "year_2013"].iter())
        .map(|s| s.to_string());
    let table = calib_worker::table::Table::from_columns(names.zip(cols).collect());
    let input = DatasetInput {
        id: "gas_turbine".into(),
        name: "gas turbine 2011-2013".into(),
        kind: calib_worker::meta::DatasetKind::Table,
        meta: None,
        table: std::sync::Arc::new(table),
    };
    let p = IvsParams {
        candidates: Some(inputs.iter().map(|s| s.to_string()).collect()),
        always_in: Some(vec![]),
        split_column: Some("year_2013".into()),
        n_desired: 7,
        population: 100,
        generations: 30,
        ..IvsParams::new("NOX")
    };
    println!(
        "== real: gas turbine NOx, train 2011-2012 / validate 2013, every {STRIDE}th hour, n_desired 7, population 100 x 30, restarts 3"
    );
    let start = Instant::now();
    let r = ivs(&p, 1, std::slice::from_ref(&input));
    let d = &r.datasets[0];
    println!(
        "  {} train / {} validation rows, {} unique subsets of 511, {} networks, {:.1} s",
        d.train_rows,
        d.validation_rows,
        r.unique_subsets,
        r.networks_trained,
        start.elapsed().as_secs_f64()
    );
    let mut best: Option<(f64, Vec<String>)> = None;
    for size in &r.front {
        for (i, e) in size.entries.iter().take(3).enumerate() {
            let s = e.datasets[0].score;
            println!(
                "    size {} #{}: {:?} MSE {:.4} (std-y^2) = {:.2} (mg/m3)^2, RMSE {:.2} mg/m3, R2 {:.3}",
                size.size,
                i + 1,
                e.inputs,
                s.validation_mse,
                s.validation_mse_units,
                s.validation_mse_units.sqrt(),
                s.r2
            );
            if best.as_ref().is_none_or(|(m, _)| e.mse_sum < *m) {
                best = Some((e.mse_sum, e.inputs.clone()));
            }
        }
    }
    let (_, best) = best.unwrap();
    let has = |n: &str| best.iter().any(|i| i == n);
    println!(
        "  GA: lowest validation MSE at any size: {best:?}; AH left out: {}, GTEP left out: {}",
        !has("AH"),
        !has("GTEP")
    );
    exhaustive(&input, &inputs, &r);
}

/// All 511 subsets of the gas-turbine inputs with the fitness the job uses (same seed, so the
/// same values the search saw): the true best per size, and the paper's comparison.
fn exhaustive(input: &DatasetInput, inputs: &[&str], r: &IvsResult) {
    let t = &input.table;
    let cols: Vec<&[f64]> = inputs.iter().map(|n| t.column(n).unwrap()).collect();
    let is_val: Vec<bool> = t
        .column("year_2013")
        .unwrap()
        .iter()
        .map(|v| *v != 0.0)
        .collect();
    let fit = Fitness {
        datasets: vec![vec![Prepared::new(
            &cols,
            t.column("NOX").unwrap(),
            &is_val,
        )]],
        always_in: 0,
        n_desired: inputs.len(),
        hidden: 5,
        restarts: 3,
        lm: LmOptions::default(),
        seed: 1,
    };
    let start = Instant::now();
    let cancel = CancelFlag::new();
    let all: Vec<(Vec<bool>, f64)> = (1u32..1 << inputs.len())
        .into_par_iter()
        .map(|m| {
            let s: Vec<bool> = (0..inputs.len()).map(|i| m >> i & 1 == 1).collect();
            let e = fit.evaluate(&s, &cancel);
            (s, e.scores[0].validation_mse_units)
        })
        .collect();
    println!(
        "  exhaustive: 511 subsets in {:.1} s",
        start.elapsed().as_secs_f64()
    );
    let label = |s: &[bool]| {
        inputs
            .iter()
            .zip(s)
            .filter(|(_, b)| **b)
            .map(|(n, _)| n.to_string())
            .collect::<Vec<_>>()
    };
    for size in 1..=inputs.len() {
        let best = all
            .iter()
            .filter(|(s, _)| s.iter().filter(|b| **b).count() == size)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        let found = r
            .front
            .get(size)
            .and_then(|f| f.entries.first())
            .is_some_and(|e| e.inputs == label(&best.0));
        println!(
            "    size {size}: {:?} MSE {:.2} (mg/m3)^2; the search found it: {found}",
            label(&best.0),
            best.1
        );
    }
    let mse_without = |drop: &[&str]| {
        let s: Vec<bool> = inputs.iter().map(|n| !drop.contains(n)).collect();
        all.iter().find(|(x, _)| *x == s).unwrap().1
    };
    println!(
        "  all 9 inputs {:.2}, without AH and GTEP {:.2}, without AH {:.2}, without GTEP {:.2} (mg/m3)^2",
        mse_without(&[]),
        mse_without(&["AH", "GTEP"]),
        mse_without(&["AH"]),
        mse_without(&["GTEP"])
    );
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let want = |s: &str| args.is_empty() || args.iter().any(|a| a == s);
    if want("network") {
        network();
    }
    if want("recovery") {
        recovery();
    }
    if want("thesis") {
        thesis();
    }
    if want("real") {
        real();
    }
}
