//! `sr` on real measurements against Operon, linear regression and gradient-boosted trees, on
//! fixed held-out rows, in one run. Per set and seed: held-out R2 and MAE,
//! formula size, wall and CPU time; then per set the means and the floor: calib's mean held-out
//! R2 at or above Operon's and above linear regression's, and no pole, base sign change or
//! overflow of calib's formula anywhere in the set's data box (interval arithmetic,
//! `sr::interval`).
//!
//! Sets (each README next to the data says where it comes from and under which licence):
//! - `vw_nox`, `vw_pm`: VW 1.9 TDI hot map (ORNL via NREL ADVISOR), reachable points only (982),
//!   NOx and PM [g/s] from speed [rpm] and torque [N m] (`tests/data`).
//! - `gas_random`: gas-turbine NOx (UCI 551), all five years, 9 inputs, random held-out rows.
//! - `gas_years`: the same, the paper's protocol: fit 2011-2013 (calib validates on 2013),
//!   held out 2014-2015.
//! - `auto_mpg`: UCI Auto MPG (392 cars, `tests/data/auto_mpg_uci9`), mpg from displacement,
//!   horsepower, weight, acceleration and model year.
//!
//! Held-out rows: 20 % of the rows drawn once with a fixed seed (the years split for
//! `gas_years`), the same for every method and seed; no method sees them. calib gets the other
//! rows and splits them itself (its defaults); Operon trains on the same rows (at most 2,000 of
//! them, drawn once, as calib's search does on the gas sets: `search_rows`), the baselines on all
//! of them. Budget: population 1000, 100 generations, 25 nodes, 10 LM iterations per tree for both
//! searches (Operon: add mul div exp powabs; its |a|^b is calib's (4.6)), 2 threads each.
//! Sizes are comparable: Operon's length counts a weighted variable w x as one node, and so
//! does calib's size (`Formula::size`, the nodes with each k x counted as one).
//!
//! Operon is pyoperon 0.6.2 through `benches/operon/compare.py`, the trees scikit-learn's
//! `GradientBoostingRegressor` through `benches/operon/baselines.py`; where either is missing
//! the bench prints a SKIP line and goes on without it.
//!
//! `cargo bench -p calib-worker --bench sr_real -- [vw_nox] [vw_pm] [gas_random] [gas_years]
//! [auto_mpg] [seeds=1,2,3]`
//!
//! Operon needs about five minutes per set and seed on this machine (calib under one). With
//! `SR_REAL_CACHE=<dir>` Operon's and the trees' figures are kept there as JSON per set and seed
//! and reused by later runs (they do not depend on calib); without it every run measures all.
//! `SR_REAL_PARAMS='{"max_params": 16}'` overrides calib's defaults (JSON of `SrParams` fields)
//! for experiments; the argument `peers` runs only the other methods (to fill the cache).

#[path = "common/sr.rs"]
mod common;
use common::{cpu_seconds, dataset, python_has, python_json as python, sr};

use std::path::{Path, PathBuf};
use std::time::Instant;

use calib_worker::meta::DatasetKind;
use calib_worker::rng::Rng;
use calib_worker::sr::interval::{Interval, bounds, observed_box};
use calib_worker::sr::params::MAX_PARAMS;
use calib_worker::sr::{Split, SrParams, format, predict};
use calib_worker::table::Table;
use serde_json::Value;

const OPERON: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/operon/compare.py");
const BASELINES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/operon/baselines.py");
/// Most training rows Operon (and calib's search on large sets) sees.
const SEARCH_ROWS: usize = 2000;

fn read(path: &str) -> Table {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    calib_worker::csv::parse(&bytes, DatasetKind::Table).expect("valid CSV")
}

fn real(rel: &str) -> String {
    format!("{}/../tests/data/{rel}", env!("CARGO_MANIFEST_DIR"))
}

/// One problem: the rows calib gets (`fit`, with the validation flag where the split is fixed)
/// and the held-out rows.
struct Set {
    name: &'static str,
    inputs: Vec<String>,
    fit_x: Vec<Vec<f64>>,
    fit_y: Vec<f64>,
    /// calib's validation rows, if the protocol fixes them (years); otherwise calib's default.
    fit_validation: Option<Vec<bool>>,
    test_x: Vec<Vec<f64>>,
    test_y: Vec<f64>,
    search_rows: Option<usize>,
}

/// Rows of `t` (where `keep`) as input columns and target.
fn columns(t: &Table, inputs: &[&str], target: &str, keep: &[usize]) -> (Vec<Vec<f64>>, Vec<f64>) {
    let col = |n: &str| t.column(n).unwrap_or_else(|| panic!("no column {n}"));
    (
        inputs
            .iter()
            .map(|n| keep.iter().map(|&r| col(n)[r]).collect())
            .collect(),
        keep.iter().map(|&r| col(target)[r]).collect(),
    )
}

/// A fixed 20 % of `rows` held out (seeded once; the same for every method and seed).
fn holdout(
    name: &'static str,
    t: &Table,
    inputs: &[&str],
    target: &str,
    rows: Vec<usize>,
    search_rows: Option<usize>,
) -> Set {
    let mut idx = rows;
    Rng::new(0x7E57).shuffle(&mut idx);
    let test = idx.split_off(idx.len() - idx.len() / 5);
    idx.sort_unstable();
    let (fit_x, fit_y) = columns(t, inputs, target, &idx);
    let (test_x, test_y) = columns(t, inputs, target, &test);
    Set {
        name,
        inputs: inputs.iter().map(|s| s.to_string()).collect(),
        fit_x,
        fit_y,
        fit_validation: None,
        test_x,
        test_y,
        search_rows,
    }
}

const GT_INPUTS: [&str; 9] = ["AT", "AP", "AH", "AFDP", "GTEP", "TIT", "TAT", "TEY", "CDP"];

fn gas_years(years: &[u32]) -> Table {
    let mut cols: Vec<(String, Vec<f64>)> = Vec::new();
    for (i, year) in years.iter().enumerate() {
        let t = read(&real(&format!("gas_turbine_uci551/gt_{year}.csv")));
        for (j, n) in GT_INPUTS.iter().chain(&["NOX"]).enumerate() {
            if i == 0 {
                cols.push((n.to_string(), Vec::new()));
            }
            cols[j].1.extend_from_slice(t.column(n).unwrap());
        }
        if i == 0 {
            cols.push(("year".into(), Vec::new()));
        }
        let last = cols.len() - 1;
        cols[last]
            .1
            .extend(std::iter::repeat_n(*year as f64, t.rows()));
    }
    Table::from_columns(cols)
}

fn sets(want: &dyn Fn(&str) -> bool) -> Vec<Set> {
    let mut out = Vec::new();
    if want("vw_nox") || want("vw_pm") {
        let t = read(&real(
            "diesel_vw19tdi_engine_map_ornl/vw19tdi_hot_map_long.csv",
        ));
        let flag = t.column("within_max_torque").unwrap();
        let rows: Vec<usize> = (0..t.rows()).filter(|&r| flag[r] == 1.0).collect();
        let inputs = ["speed_rpm", "torque_Nm"];
        if want("vw_nox") {
            out.push(holdout(
                "vw_nox",
                &t,
                &inputs,
                "NOx_g_per_s",
                rows.clone(),
                None,
            ));
        }
        if want("vw_pm") {
            out.push(holdout("vw_pm", &t, &inputs, "PM_g_per_s", rows, None));
        }
    }
    if want("gas_random") || want("gas_years") {
        let t = gas_years(&[2011, 2012, 2013, 2014, 2015]);
        let all: Vec<usize> = (0..t.rows()).collect();
        if want("gas_random") {
            out.push(holdout(
                "gas_random",
                &t,
                &GT_INPUTS,
                "NOX",
                all.clone(),
                Some(SEARCH_ROWS),
            ));
        }
        if want("gas_years") {
            let year = t.column("year").unwrap();
            let (fit, test): (Vec<usize>, Vec<usize>) =
                all.iter().partition(|&&r| year[r] < 2014.0);
            let (fit_x, fit_y) = columns(&t, &GT_INPUTS, "NOX", &fit);
            let (test_x, test_y) = columns(&t, &GT_INPUTS, "NOX", &test);
            out.push(Set {
                name: "gas_years",
                inputs: GT_INPUTS.iter().map(|s| s.to_string()).collect(),
                fit_x,
                fit_y,
                fit_validation: Some(fit.iter().map(|&r| year[r] == 2013.0).collect()),
                test_x,
                test_y,
                search_rows: Some(SEARCH_ROWS),
            });
        }
    }
    if want("auto_mpg") {
        let t = read(&format!(
            "{}/../tests/data/auto_mpg_uci9/auto_mpg.csv",
            env!("CARGO_MANIFEST_DIR")
        ));
        let inputs = [
            "displacement_cuin",
            "horsepower",
            "weight_lb",
            "acceleration_s",
            "model_year",
        ];
        out.push(holdout(
            "auto_mpg",
            &t,
            &inputs,
            "mpg",
            (0..t.rows()).collect(),
            None,
        ));
    }
    out
}

#[derive(Debug, Clone)]
struct Outcome {
    method: &'static str,
    seed: u64,
    r2: f64,
    mae: f64,
    size: Option<usize>,
    wall_s: f64,
    cpu_s: f64,
    model: String,
    /// Validity of calib's formula over the set's data box ("ok" or the reason).
    validity: Option<String>,
}

fn metrics(y: &[f64], f: &[f64]) -> (f64, f64) {
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    let sse: f64 = y.iter().zip(f).map(|(a, b)| (a - b).powi(2)).sum();
    let sst: f64 = y.iter().map(|a| (a - mean).powi(2)).sum();
    let mae = y.iter().zip(f).map(|(a, b)| (a - b).abs()).sum::<f64>() / n;
    (1.0 - sse / sst, mae)
}

fn test_table(s: &Set) -> Table {
    Table::from_columns(
        s.inputs
            .iter()
            .cloned()
            .zip(s.test_x.iter().cloned())
            .collect(),
    )
}

fn calib(s: &Set, seed: u64) -> Outcome {
    let mut cols: Vec<(String, Vec<f64>)> = s
        .inputs
        .iter()
        .cloned()
        .zip(s.fit_x.iter().cloned())
        .collect();
    cols.push(("y".into(), s.fit_y.clone()));
    let names: Vec<&str> = s.inputs.iter().map(String::as_str).collect();
    let mut p = SrParams::new("y", &names);
    if let Some(flag) = &s.fit_validation {
        cols.push((
            "is_validation".into(),
            flag.iter().map(|&b| b as u8 as f64).collect(),
        ));
        p.split = Split::Column("is_validation".into());
    }
    p.search_rows = s.search_rows;
    if let Ok(extra) = std::env::var("SR_REAL_PARAMS") {
        let mut v = serde_json::to_value(&p).expect("serialisable");
        let extra: Value = serde_json::from_str(&extra).expect("SR_REAL_PARAMS is JSON");
        for (k, x) in extra.as_object().expect("an object") {
            v[k] = x.clone();
        }
        p = serde_json::from_value(v).expect("SR_REAL_PARAMS are sr params");
    }
    let input = dataset(s.name, cols);
    let (t, cpu0) = (Instant::now(), cpu_seconds());
    let r = sr(p, std::slice::from_ref(&input), seed);
    let (wall_s, cpu_s) = (t.elapsed().as_secs_f64(), cpu_seconds() - cpu0);
    let params = &r.datasets[0].parameters;
    let f = predict(&r.formula.text, &s.inputs, params, &test_table(s)).expect("evaluates");
    let (r2, mae) = metrics(&s.test_y, &f);
    // The box of every row of the set, held-out rows included.
    let all: Vec<Vec<f64>> = s
        .fit_x
        .iter()
        .zip(&s.test_x)
        .map(|(a, b)| [&a[..], &b[..]].concat())
        .collect();
    let refs: Vec<&[f64]> = all.iter().map(Vec::as_slice).collect();
    let boxed: Vec<Interval> = observed_box(&refs);
    let e = format::parse(&r.formula.text, &s.inputs, MAX_PARAMS + 2).expect("parses");
    let mut k = vec![0.0; MAX_PARAMS + 2];
    for (name, v) in params {
        let i: usize = name[1..].parse().expect("k<n>");
        k[i - 1] = *v;
    }
    let validity = match bounds(&e, &boxed, &k, f64::INFINITY) {
        Ok(_) => "ok".to_string(),
        Err(why) => format!("{why:?}"),
    };
    Outcome {
        method: "calib",
        seed,
        r2,
        mae,
        size: Some(r.formula.size),
        wall_s,
        cpu_s,
        model: r.formula.text.clone(),
        validity: Some(validity),
    }
}

fn write_csv(path: &Path, names: &[String], x: &[Vec<f64>], y: &[f64], rows: Option<&[usize]>) {
    let mut s = names.join(",");
    s.push_str(",y\n");
    let all: Vec<usize> = (0..y.len()).collect();
    for &r in rows.unwrap_or(&all) {
        for c in x {
            s.push_str(&format!("{:e},", c[r]));
        }
        s.push_str(&format!("{:e}\n", y[r]));
    }
    std::fs::write(path, s).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

/// Writes the set's files for the Python sides: `_fit` (all fit rows), `_train` (Operon's rows)
/// and `_test`.
fn write_set(s: &Set, dir: &Path) {
    write_csv(
        &dir.join(format!("{}_fit.csv", s.name)),
        &s.inputs,
        &s.fit_x,
        &s.fit_y,
        None,
    );
    let mut rows: Vec<usize> = (0..s.fit_y.len()).collect();
    if rows.len() > SEARCH_ROWS {
        Rng::new(0x0FE7).shuffle(&mut rows);
        rows.truncate(SEARCH_ROWS);
        rows.sort_unstable();
    }
    write_csv(
        &dir.join(format!("{}_train.csv", s.name)),
        &s.inputs,
        &s.fit_x,
        &s.fit_y,
        Some(&rows),
    );
    write_csv(
        &dir.join(format!("{}_test.csv", s.name)),
        &s.inputs,
        &s.test_x,
        &s.test_y,
        None,
    );
}

/// A peer's figures from the cache (`SR_REAL_CACHE`), or measured by `run` and stored there.
fn cached(
    method: &'static str,
    s: &Set,
    seed: u64,
    run: impl FnOnce() -> Option<Outcome>,
) -> Option<Outcome> {
    let Some(dir) = std::env::var_os("SR_REAL_CACHE") else {
        return run();
    };
    let path = PathBuf::from(dir).join(format!("{}_{method}_{seed}.json", s.name));
    if let Some(v) = std::fs::read(&path)
        .ok()
        .and_then(|b| serde_json::from_slice::<Value>(&b).ok())
    {
        let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
        return Some(Outcome {
            method,
            seed,
            r2: f("r2"),
            mae: f("mae"),
            size: v["size"].as_u64().map(|n| n as usize),
            wall_s: f("wall_s"),
            cpu_s: f("cpu_s"),
            model: v["model"].as_str().unwrap_or("").to_string() + " (cached)",
            validity: None,
        });
    }
    let o = run()?;
    let v = serde_json::json!({
        "r2": o.r2, "mae": o.mae, "size": o.size, "wall_s": o.wall_s, "cpu_s": o.cpu_s,
        "model": o.model,
    });
    let _ = std::fs::create_dir_all(path.parent().expect("a folder"));
    let _ = std::fs::write(&path, v.to_string());
    Some(o)
}

fn operon(s: &Set, dir: &Path, seed: u64) -> Option<Outcome> {
    let settings = [
        "symbols=add,mul,div,exp,powabs".to_string(),
        "population=1000".into(),
        "generations=100".into(),
        "max_length=25".into(),
        "iterations=10".into(),
        format!("threads={}", rayon::current_num_threads()),
        format!("seed={seed}"),
    ];
    let mut args = vec!["sr", dir.to_str().unwrap(), s.name];
    args.extend(settings.iter().map(String::as_str));
    let o = python(OPERON, &args)?;
    Some(Outcome {
        method: "Operon",
        seed,
        r2: o["test"]["r2"].as_f64().unwrap_or(f64::NAN),
        mae: o["test"]["mae"].as_f64().unwrap_or(f64::NAN),
        size: o["length"].as_u64().map(|v| v as usize),
        wall_s: o["wall_s"].as_f64().unwrap_or(f64::NAN),
        cpu_s: o["cpu_s"].as_f64().unwrap_or(f64::NAN),
        model: o["model"].as_str().unwrap_or("").into(),
        validity: None,
    })
}

fn gbt(s: &Set, dir: &Path, seed: u64) -> Option<Outcome> {
    let seed_s = seed.to_string();
    let o = python(BASELINES, &["gbt", dir.to_str().unwrap(), s.name, &seed_s])?;
    Some(Outcome {
        method: "GBT",
        seed,
        r2: o["test"]["r2"].as_f64().unwrap_or(f64::NAN),
        mae: o["test"]["mae"].as_f64().unwrap_or(f64::NAN),
        size: None,
        wall_s: o["wall_s"].as_f64().unwrap_or(f64::NAN),
        cpu_s: o["cpu_s"].as_f64().unwrap_or(f64::NAN),
        model: "100 trees of depth 3".into(),
        validity: None,
    })
}

/// Ordinary least squares with intercept on all fit rows.
fn linear(s: &Set) -> Outcome {
    let (t, cpu0) = (Instant::now(), cpu_seconds());
    let (x, y) = (&s.fit_x, &s.fit_y);
    let (n, k) = (y.len(), x.len() + 1);
    let a = nalgebra::DMatrix::from_fn(n, k, |r, c| if c == 0 { 1.0 } else { x[c - 1][r] });
    let b = nalgebra::DVector::from_column_slice(y);
    let w = a.svd(true, true).solve(&b, 1e-12).expect("least squares");
    let f: Vec<f64> = (0..s.test_y.len())
        .map(|r| w[0] + (1..k).map(|c| w[c] * s.test_x[c - 1][r]).sum::<f64>())
        .collect();
    let (r2, mae) = metrics(&s.test_y, &f);
    Outcome {
        method: "linear",
        seed: 0,
        r2,
        mae,
        size: Some(2 * k - 1),
        wall_s: t.elapsed().as_secs_f64(),
        cpu_s: cpu_seconds() - cpu0,
        model: format!("{k} coefficients"),
        validity: None,
    }
}

fn workdir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("calib-sr-real-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let seeds: Vec<u64> = args
        .iter()
        .find_map(|a| a.strip_prefix("seeds="))
        .map_or(vec![1, 2, 3], |s| {
            s.split(',').map(|v| v.parse().expect("seed")).collect()
        });
    let peers_only = args.iter().any(|a| a == "peers");
    let names: Vec<&String> = args
        .iter()
        .filter(|a| !a.contains('=') && *a != "peers")
        .collect();
    let want = |n: &str| names.is_empty() || names.iter().any(|a| *a == n);
    let with_operon = python_has("pyoperon");
    let with_sklearn = python_has("sklearn");
    if !with_operon {
        println!(
            "SKIP Operon: `python3 -c \"import pyoperon\"` fails (pip install pyoperon==0.6.2)"
        );
    }
    if !with_sklearn {
        println!("SKIP GBT: `python3 -c \"import sklearn\"` fails (pip install scikit-learn)");
    }
    let dir = workdir();
    let mut floors = Vec::new();
    for s in sets(&want) {
        println!(
            "== {}: {} fit rows, {} held out, inputs {}",
            s.name,
            s.fit_y.len(),
            s.test_y.len(),
            s.inputs.join(" ")
        );
        write_set(&s, &dir);
        let mut out = vec![linear(&s)];
        for &seed in &seeds {
            if !peers_only {
                out.push(calib(&s, seed));
            }
            if with_operon {
                out.extend(cached("Operon", &s, seed, || operon(&s, &dir, seed)));
            }
            if with_sklearn {
                out.extend(cached("GBT", &s, seed, || gbt(&s, &dir, seed)));
            }
        }
        println!(
            "   {:<7} {:>4} {:>8} {:>10} {:>5} {:>7} {:>7}  validity / model",
            "method", "seed", "test R2", "test MAE", "size", "wall s", "CPU s"
        );
        for o in &out {
            println!(
                "   {:<7} {:>4} {:>8.4} {:>10.4e} {:>5} {:>7.1} {:>7.1}  {}{}",
                o.method,
                o.seed,
                o.r2,
                o.mae,
                o.size.map_or("-".into(), |v| v.to_string()),
                o.wall_s,
                o.cpu_s,
                o.validity
                    .as_ref()
                    .map_or(String::new(), |v| format!("[{v}] ")),
                o.model
            );
        }
        let by = |m: &str| -> Vec<&Outcome> { out.iter().filter(|o| o.method == m).collect() };
        let summary = |m: &str| {
            let v = by(m);
            (
                mean(&v.iter().map(|o| o.r2).collect::<Vec<_>>()),
                mean(&v.iter().map(|o| o.mae).collect::<Vec<_>>()),
                mean(&v.iter().map(|o| o.wall_s).collect::<Vec<_>>()),
                v.len(),
            )
        };
        for m in ["calib", "Operon", "linear", "GBT"] {
            let (r2, mae, wall, n) = summary(m);
            if n > 0 {
                println!(
                    "   mean {m:<7} test R2 {r2:.4} MAE {mae:.4e} wall {wall:.1} s ({n} runs)"
                );
            }
        }
        if peers_only {
            continue;
        }
        let (c, _, cw, _) = summary("calib");
        let (l, ..) = summary("linear");
        let valid = by("calib")
            .iter()
            .all(|o| o.validity.as_deref() == Some("ok"));
        let mut ok = c > l && valid;
        let mut line = format!(
            "   floor {}: calib R2 {c:.4} vs linear {l:.4} ({:+.4}); formulas valid on the box: {valid}",
            s.name,
            c - l
        );
        if with_operon {
            let (o, _, ow, _) = summary("Operon");
            ok &= c >= o;
            line += &format!(
                "; vs Operon {o:.4} ({:+.4}), wall time ratio calib / Operon {:.2}",
                c - o,
                cw / ow
            );
        }
        println!("{line} -> {}", if ok { "ok" } else { "NOT MET" });
        floors.push((s.name, ok));
    }
    println!(
        "floors: {}",
        floors
            .iter()
            .map(|(n, ok)| format!("{n} {}", if *ok { "ok" } else { "NOT MET" }))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = std::fs::remove_dir_all(&dir);
}
