//! The exported forms of `sr` formulas mean what calib computes: the sympy string parsed by real
//! sympy (`parse_expr`) and the C function compiled by the system `cc` give calib's predictions
//! to 1e-9, on columns named like sympy's and C's own words (`pi`, `lambda`, `gamma`, `E`, `k1`,
//! `exp`, ...), with spaces and brackets, on rows where protected division and log act.
//!
//! Without python3 + sympy (`pip install sympy`) or without `cc` the test in question prints a
//! SKIP line and passes.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use calib_worker::job::{JobKind, JobParams, JobSpec};
use calib_worker::meta::DatasetKind;
use calib_worker::method::{DatasetInput, Method};
use calib_worker::progress::{CancelFlag, Ctx, Silent};
use calib_worker::rng::Rng;
use calib_worker::sr::eval::{Data, Evaluator};
use calib_worker::sr::expr::{Expr, Func};
use calib_worker::sr::format::{self, symbols};
use calib_worker::sr::tree::Grammar;
use calib_worker::sr::{Sr, SrParams, SrResult};
use calib_worker::table::Table;

/// Column names sympy, Python or C would read as something else, or that collide once escaped.
const HOSTILE: [&str; 16] = [
    "pi",
    "lambda",
    "gamma",
    "beta",
    "exp",
    "sqrt",
    "Abs",
    "re",
    "ln",
    "E",
    "k1",
    "p 2 [bar]",
    "x[1]",
    "v_E",
    "I",
    "Piecewise",
];

fn names() -> Vec<String> {
    HOSTILE.iter().map(|s| s.to_string()).collect()
}

/// Columns in [0.5, 2), except `re` (exactly 0 in every third row: protected division and log
/// act there) and `ln` (negative: |a| in log, sqrt and pow matters).
fn columns(rows: usize) -> Vec<Vec<f64>> {
    let mut rng = Rng::new(14);
    (0..HOSTILE.len())
        .map(|c| {
            (0..rows)
                .map(|r| match HOSTILE[c] {
                    "re" if r % 3 == 0 => 0.0,
                    "ln" => -rng.range(0.5, 2.0),
                    _ => rng.range(0.5, 2.0),
                })
                .collect()
        })
        .collect()
}

/// Hand-written trees for each protected construct, then random trees over every function;
/// only trees finite on every row (calib never reports others).
fn trees(names: &[String], data: &Data, params: &[f64]) -> Vec<Expr> {
    let hand = [
        "`pi` * `lambda` / (`gamma` - `gamma`) + `beta`",
        "`exp` / `re` + log(`re`) * `sqrt`",
        "`Abs` / k3 + `E` * `k1` * k1",
        "`ln`^k2 + sqrt(`ln`) + log(`ln` * `Piecewise`)",
        "`p 2 [bar]` / `x[1]` - `v_E` * `I` / (k1 - k1)",
        "exp(`re` * -2) ^ `gamma` + square(`lambda` / -0.5)",
        "-(`pi` - -(3)) / (`re` * 0.5)",
    ];
    let mut out: Vec<Expr> = hand
        .iter()
        .map(|t| format::parse(t, names, 8).unwrap_or_else(|e| panic!("{t}: {e}")))
        .collect();
    let g = Grammar::new(&Func::ALL, names.len(), 8);
    let mut rng = Rng::new(18);
    let mut ev = Evaluator::new();
    let mut vals = Vec::new();
    while out.len() < 150 {
        let e = g.random_tree(&mut rng, 7, 30);
        ev.predict(&e, data, params, &mut vals);
        if vals.iter().all(|v| v.is_finite() && v.abs() < 1e12) {
            out.push(e);
        }
    }
    out
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * b.abs().max(1.0)
}

fn python_with_sympy() -> bool {
    Command::new("python3")
        .args(["-c", "import sympy"])
        .output()
        .is_ok_and(|o| o.status.success())
}

fn workdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("calib-sr-exports-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// Evaluates every sympy string with sympy (`parse_expr`, then `lambdify` on Python floats) on
/// every row; `None` where Python raised (calib's value is then not finite either).
fn sympy_values(
    dir: &Path,
    exprs: &[String],
    ids: &[String],
    cols: &[Vec<f64>],
    params: &[f64],
) -> Vec<Vec<Option<f64>>> {
    let job = serde_json::json!({
        "exprs": exprs,
        "symbols": ids,
        "params": (1..=params.len()).map(|k| format!("k{k}")).collect::<Vec<_>>(),
        "param_values": params,
        "columns": cols,
    });
    let input = dir.join("job.json");
    std::fs::write(&input, job.to_string()).expect("write job");
    let script = r#"
import json, sys
from sympy import Symbol, lambdify
from sympy.parsing.sympy_parser import parse_expr
job = json.load(open(sys.argv[1]))
syms = [Symbol(s) for s in job["symbols"]]
ks = [Symbol(k) for k in job["params"]]
allowed = set(job["symbols"]) | set(job["params"])
out = []
for text in job["exprs"]:
    e = parse_expr(text)
    stray = {str(s) for s in e.free_symbols} - allowed
    if stray:
        sys.exit(f"{text}: sympy reads unknown symbols {stray}")
    # sympy does not know the symbols are real: Abs(exp(a)) becomes exp(re(a)).
    f = lambdify(syms + ks, e, modules=[{"re": lambda v: v.real, "im": lambda v: v.imag}, "math"])
    vals = []
    for r in range(len(job["columns"][0])):
        try:
            vals.append(float(f(*[c[r] for c in job["columns"]], *job["param_values"])))
        except (ArithmeticError, ValueError):
            vals.append(None)
    out.append(vals)
print(json.dumps(out))
"#;
    let out = Command::new("python3")
        .args(["-c", script])
        .arg(&input)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "sympy script failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON from the sympy script")
}

#[test]
fn sympy_strings_evaluate_to_calibs_predictions_on_hostile_column_names() {
    if !python_with_sympy() {
        println!("SKIP: python3 with sympy not found (pip install sympy)");
        return;
    }
    let n = names();
    let cols = columns(30);
    let refs: Vec<&[f64]> = cols.iter().map(Vec::as_slice).collect();
    let data = Data::new(&refs, &cols[0]);
    // k1 = 0 exactly: the protected division by a parameter acts.
    let params = [0.0, 0.7, -1.3, 0.25, 2.0, -0.5, 1.5, 0.9];
    let trees = trees(&n, &data, &params);
    let ids: Vec<String> = symbols(&n).into_iter().map(|s| s.identifier).collect();
    let exprs: Vec<String> = trees.iter().map(|e| format::sympy(e, &n)).collect();
    let dir = workdir("sympy");
    let got = sympy_values(&dir, &exprs, &ids, &cols, &params);
    let mut ev = Evaluator::new();
    let mut want = Vec::new();
    for (i, e) in trees.iter().enumerate() {
        ev.predict(e, &data, &params, &mut want);
        for (r, w) in want.iter().enumerate() {
            let g = got[i][r].unwrap_or(f64::NAN);
            assert!(
                close(g, *w),
                "tree {i} row {r}: sympy {g} vs calib {w}\n text:  {}\n sympy: {}",
                format::text(e, &n),
                exprs[i]
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

fn c_literal(v: f64) -> String {
    format!("{v:e}")
}

#[test]
fn c_functions_compiled_by_cc_evaluate_to_calibs_predictions() {
    if !Command::new("cc")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
    {
        println!("SKIP: no system `cc`");
        return;
    }
    let n = names();
    let cols = columns(30);
    let refs: Vec<&[f64]> = cols.iter().map(Vec::as_slice).collect();
    let data = Data::new(&refs, &cols[0]);
    let params = [0.0, 0.7, -1.3, 0.25, 2.0, -0.5, 1.5, 0.9];
    let trees = trees(&n, &data, &params);
    let mut src = String::new();
    for (i, e) in trees.iter().enumerate() {
        src.push_str(&format::c_function(e, &n, &format!("f{i}")));
    }
    src.push_str("\n#include <stdio.h>\nint main(void) {\n");
    for (c, col) in cols.iter().enumerate() {
        let vals: Vec<String> = col.iter().map(|&v| c_literal(v)).collect();
        src.push_str(&format!(
            "    static const double c{c}[] = {{{}}};\n",
            vals.join(", ")
        ));
    }
    src.push_str(&format!(
        "    for (int r = 0; r < {}; r++) {{\n",
        data.rows()
    ));
    for (i, e) in trees.iter().enumerate() {
        let mut args: Vec<String> = e.vars_used().iter().map(|v| format!("c{v}[r]")).collect();
        args.extend(
            e.params_used()
                .iter()
                .map(|&k| c_literal(params[k as usize])),
        );
        src.push_str(&format!(
            "        printf(\"%.17g\\n\", f{i}({}));\n",
            args.join(", ")
        ));
    }
    src.push_str("    }\n    return 0;\n}\n");
    let dir = workdir("c");
    let (file, bin) = (dir.join("formulas.c"), dir.join("formulas"));
    std::fs::write(&file, &src).expect("write C");
    let cc = Command::new("cc")
        .args(["-std=c99", "-O1", "-Wall", "-Wextra", "-Werror", "-o"])
        .arg(&bin)
        .arg(&file)
        .arg("-lm")
        .output()
        .expect("cc runs");
    assert!(
        cc.status.success(),
        "cc refused the generated C:\n{}",
        String::from_utf8_lossy(&cc.stderr)
    );
    let out = Command::new(&bin).output().expect("the program runs");
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).expect("utf-8");
    let got: Vec<f64> = text
        .lines()
        .map(|l| l.parse().unwrap_or(f64::NAN))
        .collect();
    assert_eq!(got.len(), trees.len() * data.rows());
    let mut ev = Evaluator::new();
    let mut want = Vec::new();
    for (i, e) in trees.iter().enumerate() {
        ev.predict(e, &data, &params, &mut want);
        for (r, w) in want.iter().enumerate() {
            let g = got[r * trees.len() + i];
            assert!(
                close(g, *w),
                "tree {i} row {r}: C {g} vs calib {w}\n text: {}\n {}",
                format::text(e, &n),
                format::c_function(e, &n, "f")
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A real search on hostile column names: the reported formula's sympy string and C function
/// give the job's own training predictions.
#[test]
fn a_found_formula_exports_to_its_own_predictions() {
    let n = names();
    let cols = columns(120);
    // y = pi * lambda / gamma + 0.5 * E (protected division is not needed here: gamma >= 0.5).
    let y: Vec<f64> = (0..120)
        .map(|r| cols[0][r] * cols[1][r] / cols[2][r] + 0.5 * cols[9][r])
        .collect();
    let mut table: Vec<(String, Vec<f64>)> = n.iter().cloned().zip(cols.clone()).collect();
    table.push(("y".into(), y));
    let input = DatasetInput {
        id: "ds0".into(),
        name: "ds0".into(),
        kind: DatasetKind::Table,
        meta: None,
        table: Arc::new(Table::from_columns(table)),
    };
    let p = SrParams {
        population: 200,
        generations: 8,
        ..SrParams::new("y", &["pi", "lambda", "gamma", "E", "k1", "p 2 [bar]"])
    };
    let spec = JobSpec {
        kind: JobKind::Sr,
        datasets: vec!["ds0".into()],
        params: JobParams::Sr(Box::new(p.clone())),
        seed: 3,
    };
    spec.validate().expect("valid spec");
    let r: SrResult = Sr::run(
        &p,
        std::slice::from_ref(&input),
        3,
        &Ctx::new(&Silent, CancelFlag::new()),
    )
    .expect("sr runs")
    .result;
    let f = &r.formula;
    assert_eq!(f.symbols.len(), f.variables.len());
    for (s, v) in f.symbols.iter().zip(&f.variables) {
        assert_eq!(&s.column, v);
        assert!(s.identifier.starts_with("v_"), "{s:?}");
    }
    assert!(f.c.contains("double calib_formula("), "{}", f.c);
    if !python_with_sympy() {
        println!("SKIP: python3 with sympy not found (pip install sympy)");
        return;
    }
    // Evaluate on the training rows: the inputs of the spec, in order, as the job read them.
    let train = &r.datasets[0];
    let all: Vec<&str> = HOSTILE.to_vec();
    let order: Vec<usize> = p
        .inputs
        .iter()
        .map(|i| all.iter().position(|h| h == i).unwrap())
        .collect();
    // Recover each training row's inputs from the measured target: the job's rows are a
    // subset of the table's; find them by the target value (distinct here).
    let table_y: Vec<f64> = input.table.column("y").unwrap().to_vec();
    let rows: Vec<usize> = train
        .train_points
        .measured
        .iter()
        .map(|m| table_y.iter().position(|y| y == m).expect("a table row"))
        .collect();
    let sel: Vec<Vec<f64>> = order
        .iter()
        .map(|&c| rows.iter().map(|&r| cols[c][r]).collect())
        .collect();
    let ids: Vec<String> = symbols(&p.inputs)
        .into_iter()
        .map(|s| s.identifier)
        .collect();
    let k: Vec<f64> = (1..=p.max_params + 2)
        .map(|i| {
            train
                .parameters
                .get(&format!("k{i}"))
                .copied()
                .unwrap_or(0.0)
        })
        .collect();
    let dir = workdir("found");
    let got = sympy_values(&dir, std::slice::from_ref(&f.sympy), &ids, &sel, &k);
    for (r, w) in train.train_points.predicted.iter().enumerate() {
        let g = got[0][r].unwrap_or(f64::NAN);
        assert!(close(g, *w), "row {r}: sympy {g} vs calib {w}: {}", f.sympy);
    }
    std::fs::remove_dir_all(&dir).ok();
}
