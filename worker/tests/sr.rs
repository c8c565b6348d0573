//! `sr` job end to end: planted formulas come back, one structure across datasets, determinism
//! across thread counts, refit, lags, cancel.

use std::sync::Arc;

use calib_worker::job::{JobKind, JobParams, JobSpec};
use calib_worker::meta::DatasetKind;
use calib_worker::method::{DatasetInput, JobError, Method as _};
use calib_worker::progress::{CancelFlag, Ctx, Observer, Progress, Silent};
use calib_worker::rng::Rng;
use calib_worker::sr::{Sr, SrParams, SrResult};
use calib_worker::table::Table;

fn dataset(id: &str, kind: DatasetKind, cols: Vec<(&str, Vec<f64>)>) -> DatasetInput {
    let table = Table::from_columns(cols.into_iter().map(|(n, v)| (n.to_string(), v)).collect());
    DatasetInput {
        id: id.into(),
        name: id.into(),
        kind,
        meta: None,
        table: Arc::new(table),
    }
}

/// `p` for `n` datasets, checked as the server checks a job's spec.
fn spec(p: SrParams, n: usize, seed: u64) -> SrParams {
    let s = JobSpec {
        kind: JobKind::Sr,
        datasets: (0..n).map(|i| format!("ds{i}")).collect(),
        params: JobParams::Sr(Box::new(p.clone())),
        seed,
    };
    s.validate().unwrap();
    p
}

fn sr(p: SrParams, inputs: &[DatasetInput], seed: u64) -> SrResult {
    let p = spec(p, inputs.len(), seed);
    Sr::run(&p, inputs, seed, &Ctx::new(&Silent, CancelFlag::new()))
        .unwrap()
        .result
}

/// x1..x5 uniform in [0.5, 2] and y = f(x) * (1 + noise N(0, 1)).
fn planted(rows: usize, seed: u64, noise: f64, f: impl Fn(&[f64]) -> f64) -> DatasetInput {
    let mut rng = Rng::new(seed);
    let xs: Vec<Vec<f64>> = (0..5)
        .map(|_| (0..rows).map(|_| rng.range(0.5, 2.0)).collect())
        .collect();
    let y: Vec<f64> = (0..rows)
        .map(|r| {
            f(&[xs[0][r], xs[1][r], xs[2][r], xs[3][r], xs[4][r]]) * (1.0 + noise * rng.normal())
        })
        .collect();
    let mut cols = vec![("y", y)];
    for (i, name) in ["x1", "x2", "x3", "x4", "x5"].iter().enumerate() {
        cols.push((name, xs[i].clone()));
    }
    dataset("ds0", DatasetKind::Table, cols)
}

fn small(inputs: &[&str]) -> SrParams {
    let mut p = SrParams::new("y", inputs);
    p.population = 200;
    p.generations = 30;
    p
}

#[test]
fn noisy_power_formula_reaches_the_noise_floor_with_the_right_variables() {
    // y = (x1 (x3 + 0.5))^(0.3 x2) with 5 % noise and two distractors.
    let f = |x: &[f64]| (x[0] * (x[2] + 0.5)).powf(0.3 * x[1]);
    let d = planted(400, 1, 0.05, f);
    let mut p = small(&["x1", "x2", "x3", "x4", "x5"]);
    p.population = 1000;
    p.generations = 20;
    let r = sr(p, std::slice::from_ref(&d), 5);
    // The noise floor on the validation rows: the MSE of the true function there.
    let col = |c: &str| d.table.column(c).unwrap();
    let (x1, x2, x3, y) = (col("x1"), col("x2"), col("x3"), col("y"));
    let v = &r.datasets[0].validation_points;
    let floor = v
        .measured
        .iter()
        .map(|m| {
            let i = y.iter().position(|yi| yi.to_bits() == m.to_bits()).unwrap();
            (m - f(&[x1[i], x2[i], x3[i]])).powi(2)
        })
        .sum::<f64>()
        / v.measured.len() as f64;
    let val = r.datasets[0].validation.as_ref().unwrap();
    eprintln!(
        "{} val mse {} floor {floor} r2 {} nodes {}",
        r.formula.text, val.mse, val.r2, r.formula.nodes
    );
    assert!(
        val.mse < 1.1 * floor,
        "validation MSE {} vs noise floor {floor}: {}",
        val.mse,
        r.formula.text
    );
    assert!(
        r.formula
            .variables
            .iter()
            .all(|v| ["x1", "x2", "x3"].contains(&v.as_str())),
        "{:?}",
        r.formula
    );
}

fn exact(inputs: &[&str], f: impl Fn(&[f64]) -> f64, seed: u64) -> SrResult {
    let d = planted(200, seed, 0.0, f);
    let mut p = small(inputs);
    p.target_mse = Some(1e-24);
    sr(p, std::slice::from_ref(&d), seed)
}

#[test]
fn noise_free_product_comes_back_exactly() {
    let r = exact(&["x1", "x2", "x3", "x4"], |x| x[0] * x[1] * x[2], 3);
    eprintln!("{} {:?}", r.formula.text, r.datasets[0].parameters);
    assert!(r.formula.parameters.is_empty(), "{}", r.formula.text);
    assert_eq!(r.formula.nodes, 5, "{}", r.formula.text);
    assert_eq!(r.formula.variables, ["x1", "x2", "x3"]);
    assert!(r.validation_fitness.unwrap() < 1e-24);
}

/// `max_nodes` bounds the size, in which a weighted variable k x counts one node: the planted
/// 1.7 x1 - 0.6 x2 (7 nodes, size 3) comes back within `max_nodes: 5`, which no tree of 7
/// nodes would fit if every node counted.
#[test]
fn a_weighted_sum_fits_in_a_size_of_five() {
    let d = planted(200, 5, 0.0, |x| 1.7 * x[0] - 0.6 * x[1]);
    let mut p = small(&["x1", "x2", "x3"]);
    p.max_nodes = 5;
    p.target_mse = Some(1e-24);
    let r = sr(p, std::slice::from_ref(&d), 5);
    eprintln!("{} {:?}", r.formula.text, r.datasets[0].parameters);
    assert_eq!(
        (r.formula.size, r.formula.nodes),
        (3, 7),
        "{}",
        r.formula.text
    );
    assert_eq!(r.formula.variables, ["x1", "x2"]);
    assert!(r.validation_fitness.unwrap() < 1e-20, "{r:?}");
    assert!(
        r.pareto_front.iter().all(|q| q.size <= 5),
        "{:?}",
        r.pareto_front
    );
}

/// `weighted_variables`: new trees carry k x leaves, so a weighted sum of four columns (size 7,
/// 15 nodes) comes back exactly, its weights to 1e-9, beside a distractor column (with bare
/// variables this budget ends at an inexact 19-node sum: measured, seed 2).
#[test]
fn weighted_variable_leaves_recover_a_weighted_sum_of_four_columns() {
    let w = [1.7, -0.6, 0.9, -2.2];
    let d = planted(200, 3, 0.0, |x| (0..4).map(|i| w[i] * x[i]).sum());
    let mut p = small(&["x1", "x2", "x3", "x4", "x5"]);
    p.weighted_variables = 1.0;
    p.target_mse = Some(1e-24);
    let r = sr(p, std::slice::from_ref(&d), 2);
    eprintln!("{} {:?}", r.formula.text, r.datasets[0].parameters);
    assert_eq!(
        r.formula.variables,
        ["x1", "x2", "x3", "x4"],
        "{}",
        r.formula.text
    );
    assert!(r.validation_fitness.unwrap() < 1e-20, "{r:?}");
    let mut k: Vec<f64> = r.datasets[0].parameters.values().copied().collect();
    k.sort_by(f64::total_cmp);
    let mut want = w.to_vec();
    want.sort_by(f64::total_cmp);
    assert_eq!(k.len(), 4, "{}", r.formula.text);
    for (a, b) in k.iter().zip(&want) {
        assert!((a - b).abs() < 1e-9, "{k:?}");
    }
}

#[test]
fn noise_free_ratio_comes_back_exactly() {
    let r = exact(&["x1", "x2", "x3"], |x| x[0] / x[1], 4);
    eprintln!("{} {:?}", r.formula.text, r.datasets[0].parameters);
    assert_eq!(r.formula.text, "x1 / x2");
    assert!(r.validation_fitness.unwrap() < 1e-24);
}

#[test]
fn one_structure_two_datasets_each_with_its_parameters() {
    // y = a x1 exp(b x2): (a, b) = (2, 0.5) and (3.5, -0.3).
    let mk = |id: &str, a: f64, b: f64, seed| {
        let mut d = planted(200, seed, 0.0, |x| a * x[0] * (b * x[1]).exp());
        d.id = id.into();
        d
    };
    let inputs = [mk("light", 2.0, 0.5, 5), mk("heavy", 3.5, -0.3, 6)];
    let mut p = small(&["x1", "x2", "x3"]);
    p.target_mse = Some(1e-20);
    let r = sr(p, &inputs, 5);
    eprintln!(
        "{} {:?} {:?}",
        r.formula.text, r.datasets[0].parameters, r.datasets[1].parameters
    );
    assert_eq!(r.datasets.len(), 2);
    for fit in &r.datasets {
        assert!(
            fit.validation.as_ref().unwrap().mse < 1e-18,
            "{}: {:?}",
            r.formula.text,
            fit.validation
        );
    }
    assert!(r.formula.parameters.len() <= 3, "{}", r.formula.text);
    // The parameters differ between the datasets (one structure, two calibrations).
    assert_ne!(r.datasets[0].parameters, r.datasets[1].parameters);
    // Portability (Fig. 5.9): the light-duty parameters on the heavy-duty data are worse than
    // its own; the formula evaluates on any table with the inputs.
    let own = calib_worker::sr::predict(
        &r.formula.text,
        &["x1".into(), "x2".into(), "x3".into()],
        &r.datasets[1].parameters,
        &inputs[1].table,
    )
    .unwrap();
    let other = calib_worker::sr::predict(
        &r.formula.text,
        &["x1".into(), "x2".into(), "x3".into()],
        &r.datasets[0].parameters,
        &inputs[1].table,
    )
    .unwrap();
    let y = inputs[1].table.column("y").unwrap();
    let mse =
        |f: &[f64]| f.iter().zip(y).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / y.len() as f64;
    assert!(
        mse(&own) < 1e-18 && mse(&other) > 1e-3,
        "{} {}",
        mse(&own),
        mse(&other)
    );
    // With the structure found, the refit mode gives each dataset's own values back.
    let mut q = SrParams::new("y", &["x1", "x2", "x3"]);
    q.formula = Some("k1 * x1 * exp(k2 * x2)".into());
    // Starting from the light-duty values (the portability workflow) gives the same fits.
    q.formula_parameters = Some(
        [("k1".to_string(), 2.0), ("k2".to_string(), 0.5)]
            .into_iter()
            .collect(),
    );
    let r = sr(q, &inputs, 1);
    let k = |i: usize, name: &str| r.datasets[i].parameters[name];
    assert!(
        (k(0, "k1") - 2.0).abs() < 1e-9 && (k(0, "k2") - 0.5).abs() < 1e-9,
        "{:?}",
        r.datasets[0].parameters
    );
    assert!(
        (k(1, "k1") - 3.5).abs() < 1e-9 && (k(1, "k2") + 0.3).abs() < 1e-9,
        "{:?}",
        r.datasets[1].parameters
    );
}

fn fingerprint(r: &SrResult) -> (String, Vec<Vec<u64>>, Vec<u64>, u64, u64) {
    (
        r.formula.text.clone(),
        r.datasets
            .iter()
            .map(|d| d.parameters.values().map(|v| v.to_bits()).collect())
            .collect(),
        r.history
            .iter()
            .map(|h| h.best_fitness.to_bits() ^ h.median_fitness.to_bits())
            .collect(),
        r.counts.trees_evaluated,
        r.counts.node_evaluations,
    )
}

#[test]
fn same_seed_same_bits_on_one_and_two_threads() {
    let d = planted(150, 9, 0.05, |x| x[0] * x[1].exp() + x[2]);
    let mut p = small(&["x1", "x2", "x3"]);
    p.population = 100;
    p.generations = 8;
    let go = |threads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| fingerprint(&sr(p.clone(), std::slice::from_ref(&d), 42)))
    };
    let one = go(1);
    assert_eq!(one, go(2));
    assert_eq!(one, go(2));
    let other = {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        pool.install(|| fingerprint(&sr(p.clone(), std::slice::from_ref(&d), 43)))
    };
    assert_ne!(one.2, other.2);
}

struct CancelOnFirstReport(CancelFlag);
impl Observer for CancelOnFirstReport {
    fn observe(&self, _: &Progress) {
        self.0.cancel();
    }
}

#[test]
fn cancel_stops_the_search() {
    let d = planted(150, 9, 0.0, |x| x[0]);
    let p = spec(small(&["x1"]), 1, 1);
    let flag = CancelFlag::new();
    let obs = CancelOnFirstReport(flag.clone());
    // The first report comes after generation 0; the next generation sees the flag.
    let r = Sr::run(&p, std::slice::from_ref(&d), 1, &Ctx::new(&obs, flag));
    assert!(matches!(r, Err(JobError::Cancelled)), "{:?}", r.map(|_| ()));
}

/// The service's wall-clock limit (a deadline on the `Ctx`) stops the search at the next
/// generation with the best formula so far, as the search's own `time_limit_s` does.
#[test]
fn a_deadline_keeps_the_best_formula_so_far() {
    let d = planted(150, 9, 0.0, |x| x[0] * 2.0);
    let mut p = small(&["x1"]);
    p.generations = 1_000_000;
    let p = spec(p, 1, 1);
    let start = std::time::Instant::now();
    let ctx = Ctx::new(&Silent, CancelFlag::new())
        .with_deadline(start + std::time::Duration::from_millis(300));
    let r = Sr::run(&p, std::slice::from_ref(&d), 1, &ctx)
        .unwrap()
        .result;
    assert_eq!(
        r.stop,
        Some(calib_worker::sr::gp::StopReason::TimeLimit),
        "{:?}",
        r.stop
    );
    assert!(r.history.len() < 1_000_000 && !r.history.is_empty());
    assert!(!r.formula.text.is_empty());
    assert!(start.elapsed().as_secs_f64() < 30.0);
}

#[test]
fn time_delayed_inputs_on_transient_data() {
    // y(t) = 2 u(t - 3) + u(t): only the lagged input explains it (4.7, 4.8).
    let mut rng = Rng::new(12);
    let u: Vec<f64> = (0..300).map(|_| rng.range(0.0, 1.0)).collect();
    let y: Vec<f64> = (0..300)
        .map(|t| if t >= 3 { 2.0 * u[t - 3] + u[t] } else { 0.0 })
        .collect();
    let t: Vec<f64> = (0..300).map(|i| i as f64 * 0.1).collect();
    let d = dataset(
        "tr",
        DatasetKind::Transient,
        vec![("t", t), ("y", y), ("u", u)],
    );
    let mut p = small(&["u"]);
    p.lags.insert("u".into(), vec![1, 2, 3]);
    p.target_mse = Some(1e-20);
    p.train_fractions = Some(vec![0.2, 0.5]);
    let r = sr(p, std::slice::from_ref(&d), 3);
    eprintln!("{}", r.formula.text);
    assert!(
        r.formula.variables.contains(&"u_lag3".to_string()),
        "{}",
        r.formula.text
    );
    assert!(r.validation_fitness.unwrap() < 1e-18);
    assert_eq!(r.counts.rows_dropped, vec![3]);
    assert_eq!(r.train_fraction_sweep.len(), 2);
    assert!(
        r.train_fraction_sweep
            .iter()
            .all(|s| s.validation_r2[0] > 0.999999),
        "{:?}",
        r.train_fraction_sweep
    );
}

#[test]
fn linear_scaling_and_row_subsets_for_large_data() {
    // y = 50 + 3 x1 x2 on 2,000 rows; the search sees 100 of them, the fits use all training rows.
    let d = planted(2000, 13, 0.0, |x| 50.0 + 3.0 * x[0] * x[1]);
    let mut p = small(&["x1", "x2", "x3"]);
    p.linear_scaling = true;
    p.search_rows = Some(100);
    p.target_mse = Some(1e-20);
    let r = sr(p, std::slice::from_ref(&d), 2);
    eprintln!("{} {:?}", r.formula.text, r.datasets[0].parameters);
    assert_eq!(r.formula.variables, ["x1", "x2"], "{}", r.formula.text);
    assert!(r.formula.parameters.len() <= 2, "{}", r.formula.text);
    assert_eq!(r.datasets[0].train.rows, 1400);
    assert!(
        r.datasets[0].validation.as_ref().unwrap().mse < 1e-18,
        "{:?}",
        r.datasets[0].validation
    );
}

#[test]
fn time_limit_stops_early_and_says_so() {
    let d = planted(300, 14, 0.05, |x| x[0].exp() * x[1] / (x[2] + 1.0));
    let mut p = small(&["x1", "x2", "x3", "x4", "x5"]);
    p.generations = 100_000;
    p.time_limit_s = Some(0.5);
    let r = sr(p, std::slice::from_ref(&d), 2);
    assert_eq!(r.stop, Some(calib_worker::sr::gp::StopReason::TimeLimit));
    assert!(r.counts.generations >= 1 && r.counts.generations < 100_000);
    assert!(!r.formula.sympy.is_empty() && !r.formula.latex.is_empty());
}

/// With `folds`, `time_limit_s` bounds the job, not each of its k + 1 searches: 5 folds under
/// a limit of 1.5 s end in about 1.5 s, where a limit per search would take 9 s.
#[test]
fn time_limit_bounds_all_the_searches_of_k_folds_together() {
    let d = planted(300, 14, 0.05, |x| x[0].exp() * x[1] / (x[2] + 1.0));
    let mut p = small(&["x1", "x2", "x3", "x4", "x5"]);
    p.generations = 100_000;
    p.folds = Some(5);
    p.time_limit_s = Some(1.5);
    let r = sr(p, std::slice::from_ref(&d), 2);
    assert_eq!(r.stop, Some(calib_worker::sr::gp::StopReason::TimeLimit));
    assert!(r.counts.elapsed_s < 4.5, "{}", r.counts.elapsed_s);
    assert!(!r.formula.text.is_empty());
}

#[test]
fn formulas_are_valid_over_the_box_and_test_rows_are_held_out() {
    // x1 crosses zero: a pole-free answer may not divide by it or raise it to a power < 1.
    let mut rng = Rng::new(21);
    let x1: Vec<f64> = (0..300).map(|_| rng.range(-2.0, 2.0)).collect();
    let x2: Vec<f64> = (0..300).map(|_| rng.range(0.5, 2.0)).collect();
    let y: Vec<f64> = x1
        .iter()
        .zip(&x2)
        .map(|(a, b)| 1.0 + a * b + 0.01 * rng.normal())
        .collect();
    let d = dataset(
        "ds0",
        DatasetKind::Table,
        vec![("y", y), ("x1", x1.clone()), ("x2", x2)],
    );
    let mut p = small(&["x1", "x2"]);
    p.test_fraction = Some(0.2);
    let r = sr(p, std::slice::from_ref(&d), 4);
    let fit = &r.datasets[0];
    assert!(fit.valid_on_box, "{}", r.formula.text);
    assert_eq!(fit.test.as_ref().unwrap().rows, 60);
    assert_eq!(fit.train.rows + fit.validation.as_ref().unwrap().rows, 240);
    assert!(fit.test.as_ref().unwrap().r2 > 0.99, "{}", r.formula.text);
    let [lo, hi] = fit.validity_box["x1"];
    assert!(
        lo < -1.8 && hi > 1.8 && lo >= -2.0 && hi <= 2.0,
        "{lo} {hi}"
    );
}

/// `validity_margin`: y = sqrt(x1) x2 with x1 observed in [0.02, 2]. Without a margin (the
/// default) the search returns the exact law, whose cusp at x1 = 0 is just outside the rows;
/// with a margin of 0.1 (x1 down to -0.18) the reported formula is valid on the widened box and
/// still fits, and the reported `validity_box` stays the observed range.
#[test]
fn the_reported_formula_is_valid_a_margin_beyond_the_rows() {
    use calib_worker::sr::format;
    use calib_worker::sr::interval::{Interval, bounds};
    let mut rng = Rng::new(8);
    let x1: Vec<f64> = (0..300).map(|_| rng.range(0.02, 2.0)).collect();
    let x2: Vec<f64> = (0..300).map(|_| rng.range(0.5, 2.0)).collect();
    let y: Vec<f64> = x1.iter().zip(&x2).map(|(a, b)| a.sqrt() * b).collect();
    let d = dataset(
        "ds0",
        DatasetKind::Table,
        vec![("y", y), ("x1", x1), ("x2", x2)],
    );
    let names = ["x1".to_string(), "x2".to_string()];
    let on = |r: &SrResult, b: &[Interval]| {
        let e = format::parse(&r.formula.text, &names, 10).unwrap();
        let mut k = vec![0.0; 10];
        for (n, v) in &r.datasets[0].parameters {
            k[n[1..].parse::<usize>().unwrap() - 1] = *v;
        }
        bounds(&e, b, &k, f64::INFINITY)
    };
    let fit_box = |r: &SrResult| {
        let b = &r.datasets[0].validity_box;
        [
            Interval::new(b["x1"][0], b["x1"][1]),
            Interval::new(b["x2"][0], b["x2"][1]),
        ]
    };
    let widened = |b: [Interval; 2]| {
        b.map(|i| Interval::new(i.lo - 0.1 * (i.hi - i.lo), i.hi + 0.1 * (i.hi - i.lo)))
    };

    let exact = sr(small(&["x1", "x2"]), std::slice::from_ref(&d), 3);
    eprintln!("margin 0: {}", exact.formula.text);
    assert!(exact.datasets[0].validation.as_ref().unwrap().r2 > 0.999999);
    assert!(on(&exact, &fit_box(&exact)).is_ok());
    assert!(
        on(&exact, &widened(fit_box(&exact))).is_err(),
        "{}",
        exact.formula.text
    );

    let mut p = small(&["x1", "x2"]);
    p.validity_margin = 0.1;
    let r = sr(p, std::slice::from_ref(&d), 3);
    eprintln!(
        "margin 0.1: {} {:?}",
        r.formula.text, r.datasets[0].validation
    );
    let b = fit_box(&r);
    assert!(b[0].lo >= 0.02 && b[0].lo < 0.05, "{b:?}");
    assert!(on(&r, &widened(b)).is_ok(), "{}", r.formula.text);
    assert!(r.datasets[0].valid_on_box);
    assert!(r.datasets[0].validation.as_ref().unwrap().r2 > 0.99);
}

/// `folds`: the validation of `k1 * x1 + k2` refitted on 30 rows with 5 folds is, row by row,
/// the prediction of the least-squares line through the other four folds' rows (hand-computed
/// here from the reported out-of-fold values: each fold is a contiguous block of them).
#[test]
fn k_fold_validation_predicts_each_fold_from_a_fit_on_the_others() {
    let mut rng = Rng::new(30);
    let x: Vec<f64> = (0..30).map(|_| rng.range(0.0, 3.0)).collect();
    let y: Vec<f64> = x
        .iter()
        .map(|x| 2.0 * x + 1.0 + 0.3 * rng.normal())
        .collect();
    let d = dataset(
        "ds0",
        DatasetKind::Table,
        vec![("y", y.clone()), ("x1", x.clone())],
    );
    let mut p = SrParams::new("y", &["x1"]);
    p.formula = Some("k1 * x1 + k2".into());
    p.folds = Some(5);
    let r = sr(p, std::slice::from_ref(&d), 1);
    let fit = &r.datasets[0];
    assert_eq!(fit.train.rows, 30, "every row trains");
    let v = &fit.validation_points;
    assert_eq!(v.measured.len(), 30, "every row validates once");
    let row = |m: f64| y.iter().position(|yi| yi.to_bits() == m.to_bits()).unwrap();
    let rows: Vec<usize> = v.measured.iter().map(|&m| row(m)).collect();
    let mut sorted = rows.clone();
    sorted.sort_unstable();
    assert_eq!(sorted, (0..30).collect::<Vec<_>>());
    let mut sse = 0.0;
    for f in 0..5 {
        let held = &rows[f * 6..(f + 1) * 6];
        let others: Vec<usize> = (0..30).filter(|r| !held.contains(r)).collect();
        let n = others.len() as f64;
        let (sx, sy) = others
            .iter()
            .fold((0.0, 0.0), |(a, b), &r| (a + x[r], b + y[r]));
        let (mx, my) = (sx / n, sy / n);
        let sxy: f64 = others.iter().map(|&r| (x[r] - mx) * (y[r] - my)).sum();
        let sxx: f64 = others.iter().map(|&r| (x[r] - mx) * (x[r] - mx)).sum();
        let (slope, icpt) = (sxy / sxx, my - sxy / sxx * mx);
        for (j, &r) in held.iter().enumerate() {
            let want = slope * x[r] + icpt;
            let got = v.predicted[f * 6 + j];
            assert!(
                (got - want).abs() < 1e-9,
                "fold {f} row {r}: {got} vs {want}"
            );
            sse += (y[r] - want).powi(2);
        }
    }
    let val = fit.validation.as_ref().unwrap();
    assert!(
        (val.mse - sse / 30.0).abs() < 1e-9 * val.mse,
        "{} vs {}",
        val.mse,
        sse / 30.0
    );
    assert!(
        val.mse > fit.train.mse,
        "out-of-fold error exceeds the in-sample error"
    );
    assert_eq!(r.validation_fitness, Some(val.mse));
}

/// `folds` in a search: a planted formula at 5 % noise with distractors comes back exactly,
/// selected by 5-fold cross-validation, and the same seed gives the same bits.
#[test]
fn k_fold_selection_recovers_a_planted_formula() {
    let d = planted(300, 3, 0.05, |x| x[0] * x[1] / x[2]);
    let mut p = small(&["x1", "x2", "x3", "x4", "x5"]);
    p.folds = Some(5);
    let r = sr(p.clone(), std::slice::from_ref(&d), 2);
    eprintln!("{} {:?}", r.formula.text, r.datasets[0].validation);
    let mut vars = r.formula.variables.clone();
    vars.sort();
    assert_eq!(vars, ["x1", "x2", "x3"], "{}", r.formula.text);
    assert!(r.formula.nodes <= 7, "{}", r.formula.text);
    assert_eq!(r.datasets[0].validation.as_ref().unwrap().rows, 300);
    let again = sr(p, std::slice::from_ref(&d), 2);
    assert_eq!(
        serde_json::to_string(&again.formula).unwrap(),
        serde_json::to_string(&r.formula).unwrap()
    );
    assert_eq!(
        again.datasets[0].validation_points.predicted,
        r.datasets[0].validation_points.predicted
    );
}

/// `folds` on noise-free data returns the exact formula, with out-of-fold errors at rounding.
#[test]
fn k_fold_selection_takes_the_exact_formula_of_noise_free_data() {
    let d = planted(200, 7, 0.0, |x| x[0] * x[1] / x[2]);
    let mut p = small(&["x1", "x2", "x3"]);
    p.folds = Some(3);
    let r = sr(p, std::slice::from_ref(&d), 1);
    assert_eq!(r.formula.nodes, 5, "{}", r.formula.text);
    assert!(r.datasets[0].validation.as_ref().unwrap().mse < 1e-25);
}

/// `folds` reports every search's progress in turn: fractions never go back, and the messages
/// name the fold and then the run on all rows.
#[test]
fn k_fold_progress_runs_through_the_folds_then_all_rows() {
    let d = planted(60, 5, 0.01, |x| x[0] * x[1]);
    let mut p = small(&["x1", "x2"]);
    p.folds = Some(3);
    p.generations = 3;
    let p = spec(p, 1, 1);
    let rec = calib_worker::progress::Recorder::default();
    Sr::run(
        &p,
        std::slice::from_ref(&d),
        1,
        &Ctx::new(&rec, CancelFlag::new()),
    )
    .unwrap();
    let reports = rec.0.lock().unwrap();
    assert!(
        reports.windows(2).all(|w| w[0].fraction <= w[1].fraction),
        "{:?}",
        reports.iter().map(|r| r.fraction).collect::<Vec<_>>()
    );
    let first = |needle: &str| reports.iter().position(|r| r.message.starts_with(needle));
    let (f1, f3, all) = (
        first("fold 1 of 3: "),
        first("fold 3 of 3: "),
        first("all rows, size at most "),
    );
    assert!(f1 < f3 && f3 < all && f1.is_some(), "{f1:?} {f3:?} {all:?}");
    assert_eq!(reports.last().unwrap().fraction, 1.0);
}

/// `folds` on too few rows is refused at `params.folds`, naming the dataset and the rows needed.
#[test]
fn k_folds_need_two_rows_per_fold() {
    let d = planted(9, 4, 0.0, |x| x[0]);
    let mut p = small(&["x1"]);
    p.folds = Some(5);
    let p = spec(p, 1, 1);
    let r = Sr::run(
        &p,
        std::slice::from_ref(&d),
        1,
        &Ctx::new(&Silent, CancelFlag::new()),
    );
    match r {
        Err(JobError::Invalid(e)) => {
            assert_eq!(e.field, "params.folds");
            assert!(
                e.message
                    .contains("ds0 has 9 rows for 5 folds; at least 10"),
                "{e}"
            );
        }
        other => panic!("{:?}", other.map(|_| ())),
    }
}

/// The front marks exactly the reported formula (same text and LaTeX), and every progress report
/// of the search names the generation's best formula in the service's text syntax.
#[test]
fn the_front_marks_the_reported_formula_and_progress_names_the_best_formula() {
    let d = planted(200, 4, 0.0, |x| x[0] / x[1]);
    let mut p = small(&["x1", "x2", "x3"]);
    p.target_mse = Some(1e-24);
    let p = spec(p, 1, 4);
    let rec = calib_worker::progress::Recorder::default();
    let r = Sr::run(
        &p,
        std::slice::from_ref(&d),
        4,
        &Ctx::new(&rec, CancelFlag::new()),
    )
    .unwrap()
    .result;
    let chosen: Vec<_> = r.pareto_front.iter().filter(|q| q.chosen).collect();
    assert_eq!(chosen.len(), 1, "{:?}", r.pareto_front);
    assert_eq!(chosen[0].text, r.formula.text);
    assert_eq!(chosen[0].latex, r.formula.latex);
    assert_eq!(chosen[0].nodes, r.formula.nodes);
    assert!(r.pareto_front.iter().all(|q| !q.latex.is_empty()));
    let names: Vec<String> = ["x1", "x2", "x3"].map(String::from).to_vec();
    let reports = rec.0.lock().unwrap();
    let evolving: Vec<_> = reports.iter().filter(|q| q.phase == "evolving").collect();
    assert!(!evolving.is_empty());
    for q in evolving {
        let (_, text) = q
            .message
            .split_once("best formula ")
            .unwrap_or_else(|| panic!("no formula in {:?}", q.message));
        calib_worker::sr::format::parse(text, &names, p.max_params)
            .unwrap_or_else(|e| panic!("{text:?} does not parse: {e}"));
    }
}
