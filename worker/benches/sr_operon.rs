//! calib's `sr` against Operon (pyoperon 0.6.2) on the same data and budget, in one run; figures
//! as ratios calib / Operon. PySR is not compared: it needs a Julia toolchain, which cannot be
//! installed on these machines.
//!
//! This binary writes the data to a temporary folder and runs `benches/operon/compare.py` (our
//! script around pyoperon) as a child process for Operon's side. Without pyoperon
//! (`python3 -c "import pyoperon"` fails) it prints a skip line and runs calib's side alone.
//!
//! 1. `interp`: interpreter throughput on the same 2,000 random trees (<= 35 nodes, + - * / exp
//!    pow) and the same 300 rows, 1 thread: calib (f64) vs Operon's `EvaluateTrees` (float32:
//!    pyoperon evaluates in float32 only).
//! 2. `power`: y = (x1 (x3 + 0.5))^(0.3 x2), 5 % noise, distractors x4, x5.
//! 3. `ratio`: y = x1 x2 / x3, noise free, distractors x4, x5.
//! 4. `gas`: gas-turbine NOx (UCI 551), train 2011-2012, validate 2013, test 2014-2015, with the
//!    training mean, a linear regression and the ivs network as baselines on the same split; both
//!    searches train on the same 2,000 random training rows ("calib +LS all": the search scores
//!    trees on 2,000 rows, the final fits use all 15,039); three seeds; the paper's inputs.
//!
//! Search problems: population 1000, 100 generations, max
//! size 25 nodes, functions add mul div exp pow (Operon: add mul div exp powabs, its |a|^b is our
//! (4.6)), 10 LM iterations per tree, 2 threads each. Operon picks its final model by training
//! error (single objective R^2), calib by validation error on its Pareto front; both models are
//! scored on the same held-out test rows.
//!
//! 5. `suite`: the selection suite of `tests/support/sr_suite.rs` (eight planted formulas over
//!    x1..x5 with distractors, 0 %, 1 % and 5 % noise, seeds 1 and 2, population 500, 50
//!    generations, both on the same 210 training rows; calib also validates on 90): how often
//!    each reports the exact formula (numbers rounded to 3 significant digits, predictions on
//!    500 fresh points within `sr_suite::tolerance` of the truth's, exactly the truth's
//!    columns) and how often it reads a distractor.
//!
//! `cargo bench --bench sr_operon -- [interp] [power] [ratio] [gas] [suite]` runs a subset;
//! `SR_SUITE_NOISE=5` (per cent, comma separated) runs only those noise levels of the suite,
//! `SR_SUITE_SEEDS=1,2,3,4` those seeds (default 1, 2).

#[path = "common/sr.rs"]
mod common;
#[path = "../tests/support/sr_suite.rs"]
mod suite;
use common::{columns, cpu_seconds, dataset, interpreter_set, python_has, python_json, sr};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use calib_worker::ivs::network::{LmOptions, Mlp, Samples, train_lm};
use calib_worker::meta::DatasetKind;
use calib_worker::progress::CancelFlag;
use calib_worker::rng::Rng;
use calib_worker::sr::eval::{Data, Evaluator};
use calib_worker::sr::expr::Expr;
use calib_worker::sr::format;
use calib_worker::sr::{Split, SrParams, predict};
use calib_worker::table::Table;
use serde_json::Value;

const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/operon/compare.py");

fn operon_available() -> bool {
    python_has("pyoperon")
}

/// Runs the Operon script and parses its JSON line.
fn operon(args: &[&str]) -> Option<Value> {
    python_json(SCRIPT, args)
}

fn write_csv(path: &Path, names: &[String], cols: &[&[f64]]) {
    let mut s = names.join(",");
    s.push('\n');
    for r in 0..cols[0].len() {
        let row: Vec<String> = cols.iter().map(|c| format!("{:e}", c[r])).collect();
        s.push_str(&row.join(","));
        s.push('\n');
    }
    std::fs::write(path, s).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

fn workdir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("calib-sr-operon-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// Error measures of predictions `f` of `y`.
#[derive(Debug, Clone, Copy)]
struct Metrics {
    mse: f64,
    mae: f64,
    r2: f64,
    /// Mean prediction - mean measurement.
    bias: f64,
    /// Squared Pearson correlation of prediction and measurement (blind to bias and scale).
    corr2: f64,
}

fn metrics(y: &[f64], f: &[f64]) -> Metrics {
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    let sse: f64 = y.iter().zip(f).map(|(a, b)| (a - b).powi(2)).sum();
    let sst: f64 = y.iter().map(|a| (a - mean).powi(2)).sum();
    let fmean = f.iter().sum::<f64>() / n;
    let sff: f64 = f.iter().map(|b| (b - fmean).powi(2)).sum();
    let syf: f64 = y.iter().zip(f).map(|(a, b)| (a - mean) * (b - fmean)).sum();
    Metrics {
        mse: sse / n,
        mae: y.iter().zip(f).map(|(a, b)| (a - b).abs()).sum::<f64>() / n,
        r2: 1.0 - sse / sst,
        bias: fmean - mean,
        corr2: syf * syf / (sst * sff),
    }
}

fn json_metrics(v: &Value) -> Metrics {
    let g = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    Metrics {
        mse: g("mse"),
        mae: g("mae"),
        r2: g("r2"),
        bias: g("bias"),
        corr2: g("corr2"),
    }
}

// ---------------------------------------------------------------- 1. interpreter

fn interpreter(dir: &Path, with_operon: bool) {
    println!(
        "== 1. interpreter, same trees and rows: node evaluations per second, 300 rows, 1 thread"
    );
    let (x, trees) = interpreter_set();
    let refs: Vec<&[f64]> = x.iter().map(Vec::as_slice).collect();
    let data = Data::new(&refs, &x[0]);
    let nodes: usize = trees.iter().map(Expr::len).sum();
    let names: Vec<String> = (1..=5).map(|i| format!("X{i}")).collect();
    let text: String = trees
        .iter()
        .map(|e| format::text(e, &names) + "\n")
        .collect();
    std::fs::write(dir.join("trees.txt"), text).expect("write trees");
    write_csv(
        &dir.join("rows.csv"),
        &[names.clone(), vec!["y".into()]].concat(),
        &[&refs[..], &[&x[0][..]]].concat(),
    );
    // Best of 7 rounds of 4 passes over the trees, at the detected SIMD level and at the
    // build's baseline (SSE2), rounds interleaved so that both see the same machine load.
    let (mut fast, mut slow) = (Evaluator::new(), Evaluator::new());
    slow.baseline_only = true;
    let (mut ours, mut base) = (0.0f64, 0.0f64);
    let mut s = 0.0;
    for _ in 0..7 {
        for (ev, best) in [(&mut fast, &mut ours), (&mut slow, &mut base)] {
            let t = Instant::now();
            for _ in 0..4 {
                for e in &trees {
                    s += ev.sse(e, &data, &[]);
                }
            }
            *best = best.max((nodes * 300 * 4) as f64 / t.elapsed().as_secs_f64());
        }
    }
    std::hint::black_box(s);
    #[cfg(target_arch = "x86_64")]
    let level = if std::arch::is_x86_feature_detected!("avx512f") {
        "AVX-512"
    } else if std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma")
    {
        "AVX2"
    } else {
        "baseline"
    };
    #[cfg(not(target_arch = "x86_64"))]
    let level = "baseline";
    println!(
        "   {} trees, mean {:.1} nodes; calib (f64, forward + SSE): {ours:.3e} node-evals/s at the \
         detected level ({level}), {base:.3e} at the SSE2 baseline ({:.2}x)",
        trees.len(),
        nodes as f64 / trees.len() as f64,
        ours / base
    );
    let mut ev = Evaluator::new();
    if !with_operon {
        return;
    }
    let Some(o) = operon(&["interp", dir.to_str().unwrap()]) else {
        return;
    };
    let theirs = o["node_evals_per_s"].as_f64().unwrap_or(f64::NAN);
    let their_nodes = o["nodes"].as_u64().unwrap_or(0);
    let mut first = Vec::new();
    ev.predict(&trees[0], &data, &[], &mut first);
    println!(
        "   Operon EvaluateTrees ({}): {theirs:.3e} node-evals/s (its parse has {their_nodes} nodes, ours {nodes}); \
         first tree, first rows: Operon {:?}, calib {:?}",
        o["dtype"].as_str().unwrap_or("?"),
        o["first_values"],
        &first[..3]
    );
    // Same trees, same rows: the time ratio is the ratio of rates on our node count.
    let theirs_same = theirs * nodes as f64 / their_nodes.max(1) as f64;
    println!(
        "   ratio calib / Operon (same trees x rows per second): {:.2}x",
        ours / theirs_same
    );
}

// ---------------------------------------------------------------- 2.-4. search problems

/// One problem: named input columns and target per split (train, validation, test).
struct Problem {
    name: &'static str,
    inputs: Vec<String>,
    /// (columns, target) per split.
    train: (Vec<Vec<f64>>, Vec<f64>),
    val: (Vec<Vec<f64>>, Vec<f64>),
    test: (Vec<Vec<f64>>, Vec<f64>),
    /// Training rows the search scores trees on (None = all).
    search_rows: Option<Vec<usize>>,
    population: usize,
    generations: usize,
    /// Print calib's Pareto front on the test rows.
    show_front: bool,
}

/// One side's figures.
struct Outcome {
    label: String,
    wall_s: f64,
    /// CPU time of all threads during the fit [s] (the machine is shared: wall time varies).
    cpu_s: f64,
    trees: f64,
    residual_evals: f64,
    val: Metrics,
    test: Metrics,
    nodes: usize,
    model: String,
    /// calib's parameters (k-name -> value); empty for Operon.
    parameters: BTreeMap<String, f64>,
}

/// calib on the problem; `all_rows`: the search scores trees on `search_rows` random training
/// rows but the final fits use all of them (otherwise calib trains on exactly Operon's rows).
fn calib_side(pb: &Problem, linear_scaling: bool, all_rows: bool, seed: u64) -> Outcome {
    let subset = |c: &[f64]| -> Vec<f64> {
        match (&pb.search_rows, all_rows) {
            (Some(rows), false) => rows.iter().map(|&r| c[r]).collect(),
            _ => c.to_vec(),
        }
    };
    let train = (
        pb.train.0.iter().map(|c| subset(c)).collect::<Vec<_>>(),
        subset(&pb.train.1),
    );
    let mut cols: Vec<(String, Vec<f64>)> = pb
        .inputs
        .iter()
        .enumerate()
        .map(|(i, n)| (n.clone(), [&train.0[i][..], &pb.val.0[i][..]].concat()))
        .collect();
    cols.push(("y".into(), [&train.1[..], &pb.val.1[..]].concat()));
    let flag: Vec<f64> = (0..train.1.len() + pb.val.1.len())
        .map(|r| (r >= train.1.len()) as u8 as f64)
        .collect();
    cols.push(("is_validation".into(), flag));
    let input = dataset(pb.name, cols);
    let names: Vec<&str> = pb.inputs.iter().map(String::as_str).collect();
    let mut p = SrParams::new("y", &names);
    p.split = Split::Column("is_validation".into());
    p.population = pb.population;
    p.generations = pb.generations;
    p.linear_scaling = linear_scaling;
    if all_rows {
        p.search_rows = pb.search_rows.as_ref().map(Vec::len);
    }
    let label = format!(
        "calib{}{}",
        if linear_scaling { " +LS" } else { "" },
        if all_rows { " all" } else { "" }
    );
    let (t, cpu0) = (Instant::now(), cpu_seconds());
    let r = sr(p, std::slice::from_ref(&input), seed);
    let (wall_s, cpu_s) = (t.elapsed().as_secs_f64(), cpu_seconds() - cpu0);
    let test_table = Table::from_columns(
        pb.inputs
            .iter()
            .cloned()
            .zip(pb.test.0.iter().cloned())
            .collect(),
    );
    let f = predict(
        &r.formula.text,
        &pb.inputs,
        &r.datasets[0].parameters,
        &test_table,
    )
    .expect("formula evaluates");
    if pb.show_front {
        println!(
            "   {label}: Pareto front on the test rows (nodes: validation MSE -> test MAE, R2, bias):"
        );
        for pt in &r.pareto_front {
            let f =
                predict(&pt.text, &pb.inputs, &pt.parameters[0], &test_table).expect("evaluates");
            let m = metrics(&pb.test.1, &f);
            println!(
                "     {:>2}: {:>8.2} -> {:>6.2}, {:>6.3}, {:>+6.2}   {}",
                pt.nodes, pt.validation_fitness, m.mae, m.r2, m.bias, pt.text
            );
        }
    }
    Outcome {
        label,
        wall_s,
        cpu_s,
        trees: r.counts.trees_evaluated as f64,
        residual_evals: r.counts.local_search_evaluations as f64,
        val: {
            let vp = &r.datasets[0].validation_points;
            metrics(&vp.measured, &vp.predicted)
        },
        test: metrics(&pb.test.1, &f),
        nodes: r.formula.nodes,
        model: r.formula.text.clone(),
        parameters: r.datasets[0].parameters.clone(),
    }
}

fn operon_side(pb: &Problem, dir: &Path, seed: u64) -> Option<Outcome> {
    let header: Vec<String> = [pb.inputs.clone(), vec!["y".into()]].concat();
    let write = |split: &str, (x, y): &(Vec<Vec<f64>>, Vec<f64>), rows: Option<&Vec<usize>>| {
        let pick = |c: &[f64]| -> Vec<f64> {
            match rows {
                Some(r) => r.iter().map(|&i| c[i]).collect(),
                None => c.to_vec(),
            }
        };
        let cols: Vec<Vec<f64>> = x.iter().map(|c| pick(c)).chain([pick(y)]).collect();
        let refs: Vec<&[f64]> = cols.iter().map(Vec::as_slice).collect();
        write_csv(
            &dir.join(format!("{}_{split}.csv", pb.name)),
            &header,
            &refs,
        );
    };
    write("train", &pb.train, pb.search_rows.as_ref());
    write("val", &pb.val, None);
    write("test", &pb.test, None);
    let settings = [
        "symbols=add,mul,div,exp,powabs".to_string(),
        format!("population={}", pb.population),
        format!("generations={}", pb.generations),
        "max_length=25".into(),
        "iterations=10".into(),
        format!("threads={}", rayon::current_num_threads()),
        format!("seed={seed}"),
    ];
    let mut args = vec!["sr", dir.to_str().unwrap(), pb.name];
    args.extend(settings.iter().map(String::as_str));
    let o = operon(&args)?;
    Some(Outcome {
        label: "Operon".into(),
        wall_s: o["wall_s"].as_f64().unwrap_or(f64::NAN),
        cpu_s: o["cpu_s"].as_f64().unwrap_or(f64::NAN),
        trees: o["evaluations"].as_f64().unwrap_or(f64::NAN),
        residual_evals: o["residual_evaluations"].as_f64().unwrap_or(f64::NAN),
        val: json_metrics(&o["val"]),
        test: json_metrics(&o["test"]),
        nodes: o["length"].as_u64().unwrap_or(0) as usize,
        model: o["model"].as_str().unwrap_or("").into(),
        parameters: BTreeMap::new(),
    })
}

fn print_outcomes(outcomes: &[Outcome], floor: Option<f64>) {
    println!(
        "   {:<14} {:>6} {:>6} {:>8} {:>10} {:>10} {:>7} {:>10} {:>7} {:>7} {:>7} {:>7} {:>5}",
        "",
        "wall s",
        "CPU s",
        "trees/s",
        "resid.ev/s",
        "val MSE",
        "val R2",
        "test MSE",
        "test R2",
        "test MAE",
        "bias",
        "corr2",
        "nodes"
    );
    for o in outcomes {
        println!(
            "   {:<14} {:>6.1} {:>6.1} {:>8.0} {:>10.0} {:>10.3e} {:>7.4} {:>10.3e} {:>7.4} {:>7.3} {:>+7.3} {:>7.4} {:>5}",
            o.label,
            o.wall_s,
            o.cpu_s,
            o.trees / o.wall_s,
            o.residual_evals / o.wall_s,
            o.val.mse,
            o.val.r2,
            o.test.mse,
            o.test.r2,
            o.test.mae,
            o.test.bias,
            o.test.corr2,
            o.nodes
        );
    }
    for o in outcomes {
        println!(
            "   {} (validation bias {:+.3e}): {}",
            o.label, o.val.bias, o.model
        );
    }
    if let Some(f) = floor {
        for o in outcomes {
            println!(
                "   {}: test MSE / noise floor = {:.3}",
                o.label,
                o.test.mse / f
            );
        }
    }
    let Some(op) = outcomes.iter().find(|o| o.label == "Operon") else {
        return;
    };
    for o in outcomes.iter().filter(|o| o.label != "Operon") {
        println!(
            "   ratio {} / Operon: wall time {:.2}, CPU time {:.2}, trees per CPU s {:.2}, val MSE {:.3}, test MSE {:.3}, test R2 {:+.4} (difference)",
            o.label,
            o.wall_s / op.wall_s,
            o.cpu_s / op.cpu_s,
            (o.trees / o.cpu_s) / (op.trees / op.cpu_s),
            o.val.mse / op.val.mse,
            o.test.mse / op.test.mse,
            o.test.r2 - op.test.r2
        );
    }
}

/// x1..x5 uniform in [0.5, 2], y = f(x) (1 + noise N(0, 1)).
fn planted(
    rows: usize,
    rng: &mut Rng,
    noise: f64,
    f: &dyn Fn(&[f64]) -> f64,
) -> (Vec<Vec<f64>>, Vec<f64>) {
    let xs = columns(rows, 5, rng);
    let y = (0..rows)
        .map(|r| {
            let x: Vec<f64> = xs.iter().map(|c| c[r]).collect();
            f(&x) * (1.0 + noise * rng.normal())
        })
        .collect();
    (xs, y)
}

fn planted_problem(
    dir: &Path,
    with_operon: bool,
    name: &'static str,
    noise: f64,
    f: &dyn Fn(&[f64]) -> f64,
) {
    let mut rng = Rng::new(5);
    let pb = Problem {
        name,
        inputs: (1..=5).map(|i| format!("x{i}")).collect(),
        train: planted(210, &mut rng, noise, f),
        val: planted(90, &mut rng, noise, f),
        test: planted(1000, &mut rng, noise, f),
        search_rows: None,
        population: 1000,
        generations: 100,
        show_front: false,
    };
    let floor = (noise > 0.0).then(|| {
        let (x, y) = &pb.test;
        (0..y.len())
            .map(|r| {
                let row: Vec<f64> = x.iter().map(|c| c[r]).collect();
                (y[r] - f(&row)).powi(2)
            })
            .sum::<f64>()
            / y.len() as f64
    });
    let mut out = vec![
        calib_side(&pb, false, false, 7),
        calib_side(&pb, true, false, 7),
    ];
    if with_operon {
        out.extend(operon_side(&pb, dir, 7));
    }
    print_outcomes(&out, floor);
}

// ---------------------------------------------------------------- 4. gas turbine

const GT_INPUTS: [&str; 9] = ["AT", "AP", "AH", "AFDP", "GTEP", "TIT", "TAT", "TEY", "CDP"];

fn read_years(years: &[u32]) -> (Vec<Vec<f64>>, Vec<f64>) {
    let mut x = vec![Vec::new(); GT_INPUTS.len()];
    let mut y = Vec::new();
    for year in years {
        let path = format!(
            "{}/../tests/data/gas_turbine_uci551/gt_{year}.csv",
            env!("CARGO_MANIFEST_DIR")
        );
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let t = calib_worker::csv::parse(&bytes, DatasetKind::Table).expect("valid CSV");
        for (c, n) in x.iter_mut().zip(GT_INPUTS) {
            c.extend_from_slice(t.column(n).unwrap());
        }
        y.extend_from_slice(t.column("NOX").unwrap());
    }
    (x, y)
}

/// Ordinary least squares with intercept; predictions on `test`.
fn linear_regression(train: &(Vec<Vec<f64>>, Vec<f64>), tests: &[&[Vec<f64>]]) -> Vec<Vec<f64>> {
    let (x, y) = train;
    let (n, k) = (y.len(), x.len() + 1);
    let a = nalgebra::DMatrix::from_fn(n, k, |r, c| if c == 0 { 1.0 } else { x[c - 1][r] });
    let b = nalgebra::DVector::from_column_slice(y);
    let w = a
        .clone()
        .svd(true, true)
        .solve(&b, 1e-12)
        .expect("least squares");
    tests
        .iter()
        .map(|x| {
            (0..x[0].len())
                .map(|r| w[0] + (1..k).map(|c| w[c] * x[c - 1][r]).sum::<f64>())
                .collect()
        })
        .collect()
}

/// The ivs network (5 tanh neurons, trainlm with validation stop on 2013): best of 5 starts by
/// validation MSE; predictions on `tests`. Inputs scaled to [-1, 1] by the training range.
fn network(
    train: &(Vec<Vec<f64>>, Vec<f64>),
    val: &(Vec<Vec<f64>>, Vec<f64>),
    tests: &[&[Vec<f64>]],
) -> Vec<Vec<f64>> {
    let k = train.0.len();
    let range: Vec<(f64, f64)> = train
        .0
        .iter()
        .map(|c| {
            c.iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                    (a.min(v), b.max(v))
                })
        })
        .collect();
    let rowmajor = |x: &[Vec<f64>]| -> Vec<f64> {
        (0..x[0].len())
            .flat_map(|r| (0..k).map(move |c| (r, c)))
            .map(|(r, c)| 2.0 * (x[c][r] - range[c].0) / (range[c].1 - range[c].0) - 1.0)
            .collect()
    };
    let (xt, xv) = (rowmajor(&train.0), rowmajor(&val.0));
    let st = Samples {
        x: &xt,
        y: &train.1,
        inputs: k,
    };
    let sv = Samples {
        x: &xv,
        y: &val.1,
        inputs: k,
    };
    let mut best: Option<(f64, Mlp)> = None;
    for s in 0..5 {
        let mut rng = Rng::derive(11, &[s]);
        let t = train_lm(
            Mlp::random(k, 5, &mut rng),
            st,
            sv,
            &LmOptions::default(),
            &CancelFlag::new(),
        );
        if best.as_ref().is_none_or(|b| t.validation_mse < b.0) {
            best = Some((t.validation_mse, t.net));
        }
    }
    let net = best.expect("five starts").1;
    tests
        .iter()
        .map(|x| rowmajor(x).chunks(k).map(|row| net.predict(row)).collect())
        .collect()
}

fn gas_turbine(dir: &Path, with_operon: bool) {
    println!("== 4. gas-turbine NOx (UCI 551): train 2011-2012, validate 2013, test 2014-2015");
    let train = read_years(&[2011, 2012]);
    let val = read_years(&[2013]);
    let test = read_years(&[2014, 2015]);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    println!(
        "   mean NOx: train {:.2}, validation {:.2}, test {:.2} mg/m3",
        mean(&train.1),
        mean(&val.1),
        mean(&test.1)
    );
    for (i, n) in GT_INPUTS.iter().enumerate() {
        let (a, b, c) = (mean(&train.0[i]), mean(&val.0[i]), mean(&test.0[i]));
        let sd = (train.0[i].iter().map(|v| (v - a).powi(2)).sum::<f64>()
            / train.0[i].len() as f64)
            .sqrt();
        print!(
            "   {n}: shift test - train {:+.2} sd{}",
            (c - a) / sd,
            if i % 3 == 2 { "\n" } else { ";" }
        );
        let _ = b;
    }
    // Baselines on the same split.
    let lr = linear_regression(&train, &[&val.0, &test.0]);
    let nn = network(&train, &val, &[&val.0, &test.0]);
    let both = (
        train
            .0
            .iter()
            .zip(&val.0)
            .map(|(a, b)| [&a[..], &b[..]].concat())
            .collect::<Vec<_>>(),
        [&train.1[..], &val.1[..]].concat(),
    );
    let lr13 = linear_regression(&both, &[&val.0, &test.0]);
    let constant = |x: &[Vec<f64>]| vec![mean(&train.1); x[0].len()];
    let baseline = |label: &str, pv: &[f64], pt: &[f64]| {
        let (v, t) = (metrics(&val.1, pv), metrics(&test.1, pt));
        println!(
            "   {label:<30} validation MAE {:>5.2} R2 {:>6.3} bias {:>+6.2}; test MAE {:>5.2} R2 {:>6.3} bias {:>+6.2} corr2 {:.3}",
            v.mae, v.r2, v.bias, t.mae, t.r2, t.bias, t.corr2
        );
    };
    baseline(
        "training mean (constant)",
        &constant(&val.0),
        &constant(&test.0),
    );
    baseline("linear regression", &lr[0], &lr[1]);
    baseline("ivs network (5 tanh, trainlm)", &nn[0], &nn[1]);
    baseline("linear regression on 2011-2013", &lr13[0], &lr13[1]);
    let mut rows: Vec<usize> = (0..train.1.len()).collect();
    Rng::new(9).shuffle(&mut rows);
    rows.truncate(2000);
    rows.sort_unstable();
    let pb = Problem {
        name: "gas",
        inputs: GT_INPUTS.iter().map(|s| s.to_string()).collect(),
        train,
        val,
        test,
        search_rows: Some(rows),
        population: 1000,
        generations: 100,
        show_front: true,
    };
    let mut out = vec![
        calib_side(&pb, false, false, 7),
        calib_side(&pb, true, false, 7),
        calib_side(&pb, true, true, 7),
    ];
    if with_operon {
        out.extend(operon_side(&pb, dir, 7));
    }
    print_outcomes(&out, None);
    println!("   paper's best (ELM ensemble): test MAE 7.91, R2 0.638");
    recalibrated(&pb, &out[2]);
    // Seed spread: two more seeds of calib (Operon's rows) and Operon.
    let show = |o: &Outcome, seed: u64| {
        println!(
            "   seed {seed} {:<10} val MSE {:.2} test MAE {:.2} R2 {:.3} bias {:+.2} corr2 {:.3}, {} nodes, {:.1} s",
            o.label, o.val.mse, o.test.mae, o.test.r2, o.test.bias, o.test.corr2, o.nodes, o.wall_s
        );
    };
    let quiet = Problem {
        show_front: false,
        ..pb
    };
    for seed in [8, 9] {
        show(&calib_side(&quiet, true, false, seed), seed);
        if with_operon && let Some(o) = operon_side(&quiet, dir, seed) {
            show(&o, seed);
        }
    }
    // The inputs: the paper's feature selection (its best NOx MAE 7.27) drops AH and GTEP.
    let keep = ["AT", "AP", "AFDP", "TIT", "TAT", "TEY", "CDP"];
    let idx: Vec<usize> = keep
        .iter()
        .map(|k| GT_INPUTS.iter().position(|g| g == k).expect("known input"))
        .collect();
    let sel = |x: &[Vec<f64>]| idx.iter().map(|&i| x[i].clone()).collect::<Vec<_>>();
    let (train, val, test) = (
        (sel(&quiet.train.0), quiet.train.1.clone()),
        (sel(&quiet.val.0), quiet.val.1.clone()),
        (sel(&quiet.test.0), quiet.test.1.clone()),
    );
    let paper = Problem {
        name: "gas_paper_inputs",
        inputs: keep.map(String::from).to_vec(),
        train,
        val,
        test,
        ..quiet
    };
    println!("   the paper's selected inputs (all but AH, GTEP):");
    show(&calib_side(&paper, true, false, 7), 7);
    for o in &out {
        println!(
            "   {}: test MAE / paper {:.3}, R2 - paper {:+.3}",
            o.label,
            o.test.mae / 7.91,
            o.test.r2 - 0.638
        );
    }
}

/// Not the paper's protocol: the level of NOx at given inputs moved in 2014-2015. A deployed
/// model would be recalibrated on a few reference measurements: here the formula's parameters
/// (calib's refit mode) and the linear regression's offset on the first two weeks of 2014
/// (336 hourly rows), scored on the remaining test rows.
fn recalibrated(pb: &Problem, calib: &Outcome) {
    const N: usize = 336;
    let (x, y) = &pb.test;
    let head: Vec<(String, Vec<f64>)> = pb
        .inputs
        .iter()
        .cloned()
        .zip(x.iter().map(|c| c[..N].to_vec()))
        .chain([("y".to_string(), y[..N].to_vec())])
        .collect();
    let names: Vec<&str> = pb.inputs.iter().map(String::as_str).collect();
    let mut q = SrParams::new("y", &names);
    q.formula = Some(calib.model.clone());
    q.formula_parameters = Some(calib.parameters.clone());
    q.max_params = 16;
    q.train_fraction = 1.0;
    q.split = Split::Ordered;
    let rf = sr(q, &[dataset("first-2-weeks-2014", head)], 5);
    let rest = Table::from_columns(
        pb.inputs
            .iter()
            .cloned()
            .zip(x.iter().map(|c| c[N..].to_vec()))
            .collect(),
    );
    let f = predict(
        &rf.formula.text,
        &pb.inputs,
        &rf.datasets[0].parameters,
        &rest,
    )
    .expect("evaluates");
    let m = metrics(&y[N..], &f);
    let lr = linear_regression(&pb.train, &[&x[..]]).remove(0);
    let shift = y[..N].iter().zip(&lr).map(|(a, b)| a - b).sum::<f64>() / N as f64;
    let ml = metrics(
        &y[N..],
        &lr[N..].iter().map(|v| v + shift).collect::<Vec<_>>(),
    );
    println!(
        "   recalibrated on the first {N} rows of 2014 (not the paper's protocol), scored on the other {} test rows:",
        y.len() - N
    );
    println!(
        "     {} refitted: test MAE {:.2} R2 {:.3} bias {:+.2}; linear regression offset-shifted: MAE {:.2} R2 {:.3}",
        calib.label, m.mae, m.r2, m.bias, ml.mae, ml.r2
    );
}

// ---------------------------------------------------------------- 5. selection suite

/// Operon on a suite case (training rows only; the test rows are the fresh noise-free ones):
/// the verdict on its model with numbers rounded to 3 significant digits.
fn operon_suite(
    dir: &Path,
    case: &suite::Case,
    noise: f64,
    s: &suite::Split,
    population: usize,
    generations: usize,
    seed: u64,
) -> Option<(suite::Verdict, String)> {
    let header: Vec<String> = suite::NAMES
        .iter()
        .map(|n| n.to_string())
        .chain(["y".into()])
        .collect();
    for (split, (x, y)) in [("train", &s.train), ("test", &s.fresh)] {
        let refs: Vec<&[f64]> = x.iter().map(Vec::as_slice).chain([&y[..]]).collect();
        write_csv(&dir.join(format!("suite_{split}.csv")), &header, &refs);
    }
    let settings = [
        "symbols=add,mul,div,exp,powabs".to_string(),
        format!("population={population}"),
        format!("generations={generations}"),
        "max_length=25".into(),
        "iterations=10".into(),
        format!("threads={}", rayon::current_num_threads()),
        format!("seed={seed}"),
        "round=3".into(),
    ];
    let mut args = vec!["sr", dir.to_str().unwrap(), "suite"];
    args.extend(settings.iter().map(String::as_str));
    let o = operon(&args)?;
    let r = &o["rounded"];
    let vars: Vec<usize> = r["variables"]
        .as_array()?
        .iter()
        .filter_map(|v| suite::NAMES.iter().position(|n| Some(*n) == v.as_str()))
        .collect();
    let f: Vec<f64> = r["predicted"]
        .as_array()?
        .iter()
        .map(|v| v.as_f64().unwrap_or(f64::NAN))
        .collect();
    let v = suite::verdict(case, noise, &vars, &f, &s.fresh.1);
    Some((v, r["model"].as_str().unwrap_or("").to_string()))
}

/// The suite's noise levels: 0, 1 and 5 %, or those `SR_SUITE_NOISE` lists in per cent
/// (e.g. `SR_SUITE_NOISE=5` runs only the 5 % level).
fn suite_noise_levels() -> Vec<f64> {
    match std::env::var("SR_SUITE_NOISE") {
        Ok(list) => list
            .split(',')
            .map(|v| {
                v.trim()
                    .parse::<f64>()
                    .expect("SR_SUITE_NOISE: per cent values, comma separated")
                    / 100.0
            })
            .collect(),
        Err(_) => vec![0.0, 0.01, 0.05],
    }
}

fn selection_suite(dir: &Path, with_operon: bool) {
    let (population, generations) = (500, 50);
    let seeds: Vec<u64> = match std::env::var("SR_SUITE_SEEDS") {
        Ok(s) => s
            .split(',')
            .map(|x| {
                x.trim()
                    .parse()
                    .expect("SR_SUITE_SEEDS: seeds, comma separated")
            })
            .collect(),
        Err(_) => vec![1, 2],
    };
    println!(
        "== 5. selection suite: {} planted formulas x seeds {seeds:?}, x4 x5 (and unused x1..x3) distractors, \
         population {population}, {generations} generations; exact = rounded to 3 digits, within \
         1e-3 + 0.2 noise relative RMS of the truth on 500 fresh points, the truth's columns",
        suite::CASES.len()
    );
    let mut table = Vec::new();
    for noise in suite_noise_levels() {
        let (mut ce, mut cd, mut oe, mut od, mut n, mut on) = (0, 0, 0, 0, 0, 0);
        for case in &suite::CASES {
            for &seed in &seeds {
                let s = suite::split(case, noise, seed);
                let t = Instant::now();
                let r = suite::run_calib(&s, population, generations, seed);
                let v = suite::calib_verdict(
                    case,
                    noise,
                    &r.formula.text,
                    &r.datasets[0].parameters,
                    &s.fresh,
                );
                let wall = t.elapsed().as_secs_f64();
                (ce, cd, n) = (ce + v.exact as usize, cd + v.distractor as usize, n + 1);
                println!(
                    "   {:>4.0} % {:<14} seed {seed} calib  exact {:<5} distractor {:<5} err {:.1e} {wall:>5.1} s  {}",
                    noise * 100.0,
                    case.name,
                    v.exact,
                    v.distractor,
                    v.error,
                    r.formula.text
                );
                if with_operon
                    && let Some((v, model)) =
                        operon_suite(dir, case, noise, &s, population, generations, seed)
                {
                    (oe, od, on) = (oe + v.exact as usize, od + v.distractor as usize, on + 1);
                    println!(
                        "   {:>4.0} % {:<14} seed {seed} Operon exact {:<5} distractor {:<5} err {:.1e}  {model}",
                        noise * 100.0,
                        case.name,
                        v.exact,
                        v.distractor,
                        v.error
                    );
                }
            }
        }
        table.push((noise, ce, cd, n, oe, od, on));
    }
    println!("   noise | calib exact | calib distractor | Operon exact | Operon distractor");
    for (noise, ce, cd, n, oe, od, on) in table {
        println!(
            "   {:>4.0} % | {ce:>5} / {n:<3} | {cd:>8} / {n:<3}  | {oe:>6} / {on:<3} | {od:>8} / {on:<3}",
            noise * 100.0
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let want = |name: &str| args.is_empty() || args.iter().any(|a| a == name);
    let with_operon = operon_available();
    if !with_operon {
        println!(
            "SKIP Operon: `python3 -c \"import pyoperon\"` fails (pip install pyoperon==0.6.2); calib's side only"
        );
    }
    println!("PySR: not compared (needs Julia, which cannot be installed on this machine)");
    let dir = workdir();
    if want("interp") {
        interpreter(&dir, with_operon);
    }
    if want("power") {
        println!(
            "== 2. y = (x1 (x3 + 0.5))^(0.3 x2), 5 % noise, x4 x5 distractors; 210 train, 90 validation, 1000 test rows"
        );
        planted_problem(&dir, with_operon, "power", 0.05, &|x| {
            (x[0] * (x[2] + 0.5)).powf(0.3 * x[1])
        });
    }
    if want("ratio") {
        println!(
            "== 3. y = x1 x2 / x3, noise free, x4 x5 distractors; 210 train, 90 validation, 1000 test rows"
        );
        planted_problem(&dir, with_operon, "ratio", 0.0, &|x| x[0] * x[1] / x[2]);
    }
    if want("gas") {
        gas_turbine(&dir, with_operon);
    }
    if want("suite") {
        selection_suite(&dir, with_operon);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
