//! `sr` on real data: gas-turbine NOx (UCI 551) with the paper's year split (train 2011-2012,
//! validate 2013, test 2014-2015), a small budget. Baselines are measured here on the same
//! split: a linear regression (least squares with intercept on all 9 inputs) and the training
//! mean. The 2014-2015 rows are out of distribution in the target, not the inputs: NOx is
//! ~8 mg/m^3 lower there at similar inputs, so every model fitted on 2011-2013 that follows
//! the data closely overpredicts them (see `benches/sr_operon.rs`, section 4); the
//! assertions therefore test what the formula can learn (validation fit, correlation on the
//! test years), not a paper figure that no 2011-2013 model reaches in the 1 - SSE/SST sense.

use std::sync::Arc;

use calib_worker::job::{JobKind, JobParams, JobSpec};
use calib_worker::meta::DatasetKind;
use calib_worker::method::{DatasetInput, Method};
use calib_worker::progress::{CancelFlag, Ctx, Silent};
use calib_worker::sr::{Split, Sr, SrParams, predict};
use calib_worker::table::Table;

const INPUTS: [&str; 9] = ["AT", "AP", "AH", "AFDP", "GTEP", "TIT", "TAT", "TEY", "CDP"];

/// The inputs and NOX of the given years, one column per name.
fn years(list: &[u32]) -> Vec<(String, Vec<f64>)> {
    let mut cols: Vec<(String, Vec<f64>)> = INPUTS
        .iter()
        .chain(&["NOX"])
        .map(|n| (n.to_string(), Vec::new()))
        .collect();
    for y in list {
        let path = format!(
            "{}/../tests/data/gas_turbine_uci551/gt_{y}.csv",
            env!("CARGO_MANIFEST_DIR")
        );
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let t = calib_worker::csv::parse(&bytes, DatasetKind::Table).unwrap();
        for (name, c) in &mut cols {
            c.extend_from_slice(t.column(name).unwrap());
        }
    }
    cols
}

fn column<'a>(cols: &'a [(String, Vec<f64>)], name: &str) -> &'a [f64] {
    &cols.iter().find(|(n, _)| n == name).unwrap().1
}

/// (R^2 = 1 - SSE/SST, squared correlation, MAE).
fn scores(y: &[f64], f: &[f64]) -> (f64, f64, f64) {
    let n = y.len() as f64;
    let (my, mf) = (y.iter().sum::<f64>() / n, f.iter().sum::<f64>() / n);
    let sse: f64 = y.iter().zip(f).map(|(a, b)| (a - b).powi(2)).sum();
    let syy: f64 = y.iter().map(|a| (a - my).powi(2)).sum();
    let sff: f64 = f.iter().map(|b| (b - mf).powi(2)).sum();
    let syf: f64 = y.iter().zip(f).map(|(a, b)| (a - my) * (b - mf)).sum();
    let mae = y.iter().zip(f).map(|(a, b)| (a - b).abs()).sum::<f64>() / n;
    (1.0 - sse / syy, syf * syf / (syy * sff), mae)
}

/// Least squares with intercept on the inputs of `train`, predictions on `eval`.
fn linear_regression(train: &[(String, Vec<f64>)], eval: &[(String, Vec<f64>)]) -> Vec<f64> {
    let y = column(train, "NOX");
    let a = nalgebra::DMatrix::from_fn(y.len(), INPUTS.len() + 1, |r, c| {
        if c == 0 {
            1.0
        } else {
            column(train, INPUTS[c - 1])[r]
        }
    });
    let w = a
        .svd(true, true)
        .solve(&nalgebra::DVector::from_column_slice(y), 1e-12)
        .unwrap();
    let rows = column(eval, "NOX").len();
    (0..rows)
        .map(|r| {
            w[0] + (1..=INPUTS.len())
                .map(|c| w[c] * column(eval, INPUTS[c - 1])[r])
                .sum::<f64>()
        })
        .collect()
}

#[test]
fn gas_turbine_nox_formula_beats_linear_regression_on_the_year_split() {
    let train = years(&[2011, 2012]);
    let val = years(&[2013]);
    let test = years(&[2014, 2015]);
    let mut cols: Vec<(String, Vec<f64>)> = train
        .iter()
        .zip(&val)
        .map(|((n, a), (_, b))| (n.clone(), [&a[..], &b[..]].concat()))
        .collect();
    let n_train = column(&train, "NOX").len();
    let n_all = n_train + column(&val, "NOX").len();
    cols.push((
        "is_validation".into(),
        (0..n_all).map(|r| (r >= n_train) as u8 as f64).collect(),
    ));
    let input = DatasetInput {
        id: "gt".into(),
        name: "gt".into(),
        kind: DatasetKind::Table,
        meta: None,
        table: Arc::new(Table::from_columns(cols)),
    };
    let mut p = SrParams::new("NOX", &INPUTS);
    p.split = Split::Column("is_validation".into());
    p.linear_scaling = true;
    p.search_rows = Some(500);
    p.population = 200;
    p.generations = 15;
    let spec = JobSpec {
        kind: JobKind::Sr,
        datasets: vec!["gt".into()],
        params: JobParams::Sr(Box::new(p.clone())),
        seed: 3,
    };
    spec.validate().unwrap();
    let r = Sr::run(&p, &[input], 3, &Ctx::new(&Silent, CancelFlag::new()))
        .unwrap()
        .result;
    let names: Vec<String> = INPUTS.iter().map(|s| s.to_string()).collect();
    let test_table = Table::from_columns(test.clone());
    let f = predict(
        &r.formula.text,
        &names,
        &r.datasets[0].parameters,
        &test_table,
    )
    .unwrap();
    let y_test = column(&test, "NOX");
    let (r2, corr2, mae) = scores(y_test, &f);
    let lr_val = scores(column(&val, "NOX"), &linear_regression(&train, &val));
    let lr_test = scores(y_test, &linear_regression(&train, &test));
    let val_r2 = r.datasets[0].validation.as_ref().unwrap().r2;
    let mean = column(&train, "NOX").iter().sum::<f64>() / n_train as f64;
    let constant = scores(y_test, &vec![mean; y_test.len()]);
    eprintln!(
        "{} ({} nodes): validation R2 {val_r2:.3}; test MAE {mae:.2} R2 {r2:.3} corr2 {corr2:.3}; \
         linear regression: validation R2 {:.3}, test MAE {:.2} R2 {:.3} corr2 {:.3}; \
         training mean: test MAE {:.2} R2 {:.3}; paper (ELM): test MAE 7.91, R2 0.638",
        r.formula.text,
        r.formula.nodes,
        lr_val.0,
        lr_test.2,
        lr_test.0,
        lr_test.1,
        constant.2,
        constant.0
    );
    // The formula explains the validation year far better than a linear model does...
    assert!(
        val_r2 > lr_val.0 + 0.15,
        "validation R2 {val_r2} vs linear {}",
        lr_val.0
    );
    // ... and tracks the test years' variation better (correlation is blind to the level shift).
    assert!(
        corr2 > lr_test.1 + 0.1,
        "test corr2 {corr2} vs linear {}",
        lr_test.1
    );
    // The level shift costs it, but it does better than predicting the training mean.
    assert!(
        r2 > constant.0,
        "test R2 {r2} vs training mean {}",
        constant.0
    );
}
