//! The `sr` parameters and result as the server sees them: JSON in (defaults, unknown fields
//! refused, the split forms), JSON out.

use std::sync::Arc;

use calib_worker::job::JobResult;
use calib_worker::meta::DatasetKind;
use calib_worker::method::{DatasetInput, Method as _};
use calib_worker::progress::{CancelFlag, Ctx, Silent};
use calib_worker::sr::{Method, Split, Sr, SrParams};
use calib_worker::table::Table;
use serde::Deserialize;

fn params(json: &str) -> Result<SrParams, serde_json::Error> {
    // What `JobParams::deserialize_for(JobKind::Sr, ..)` runs.
    SrParams::deserialize(&mut serde_json::Deserializer::from_str(json))
}

#[test]
fn held_out_rows_and_validity_fields_are_accepted() {
    let p = params(
        r#"{"target": "y", "inputs": ["u"], "test_fraction": 0.2, "refuse_invalid": false,
            "max_params": 16}"#,
    )
    .unwrap();
    assert_eq!(
        (p.test_fraction, p.refuse_invalid, p.max_params),
        (Some(0.2), false, 16)
    );
    p.validate().unwrap();
    let d = params(r#"{"target": "y", "inputs": ["u"]}"#).unwrap();
    assert!(d.refuse_invalid && d.test_fraction.is_none());
    let bad = params(r#"{"target": "y", "inputs": ["u"], "test_fraction": 1.5}"#).unwrap();
    assert_eq!(bad.validate().unwrap_err().field, "params.test_fraction");
}

#[test]
fn params_from_json_with_defaults_and_refusals() {
    let p = params(r#"{"target": "gamma_nox", "inputs": ["c_m", "gamma_x_air"]}"#).unwrap();
    assert_eq!(p, SrParams::new("gamma_nox", &["c_m", "gamma_x_air"]));
    assert_eq!(p.local_search, Method::LevenbergMarquardt);
    let p = params(
        r#"{"target": "y", "inputs": ["u"], "local_search": "nelder_mead", "split": {"column": "is_val"},
            "lags": {"u": [1, 2]}, "time_limit_s": 30, "functions": ["add", "sub", "sqrt"]}"#,
    )
    .unwrap();
    assert_eq!(p.local_search, Method::NelderMead);
    assert_eq!(p.split, Split::Column("is_val".into()));
    assert_eq!(p.variable_names(), ["u", "u_lag1", "u_lag2"]);
    p.validate().unwrap();
    assert_eq!(
        params(r#"{"target": "y", "inputs": ["u"], "split": "ordered"}"#)
            .unwrap()
            .split,
        Split::Ordered
    );
    let err = params(r#"{"target": "y", "inputs": ["u"], "populaton": 10}"#).unwrap_err();
    assert!(err.to_string().contains("populaton"), "{err}");
    assert!(params(r#"{"target": "y", "inputs": ["u"], "local_search": "bfgs"}"#).is_err());
    assert!(params(r#"{"inputs": ["u"]}"#).is_err());
}

#[test]
fn result_serialises_to_json() {
    let x: Vec<f64> = (0..60).map(|i| 0.5 + i as f64 * 0.05).collect();
    let y: Vec<f64> = x.iter().map(|v| 2.0 * v).collect();
    let table = Table::from_columns(vec![("x".into(), x), ("y".into(), y)]);
    let input = DatasetInput {
        id: "d".into(),
        name: "d".into(),
        kind: DatasetKind::Table,
        meta: None,
        table: Arc::new(table),
    };
    let mut p = SrParams::new("y", &["x"]);
    p.population = 20;
    p.generations = 2;
    p.train_fractions = Some(vec![0.5]);
    let r = Sr::run(&p, &[input], 1, &Ctx::new(&Silent, CancelFlag::new()))
        .unwrap()
        .result;
    // As the runner stores it: the registry's result enum.
    let json = serde_json::to_value(JobResult::Sr(Box::new(r.clone()))).unwrap();
    assert_eq!(json, serde_json::to_value(&r).unwrap());
    assert_eq!(json["formula"]["text"], r.formula.text);
    assert!(json["datasets"][0]["parameters"].is_object());
    assert!(
        json["pareto_front"]
            .as_array()
            .is_some_and(|a| !a.is_empty())
    );
    assert_eq!(json["history"].as_array().unwrap().len(), 3);
    assert_eq!(json["settings"]["population"], 20);
}
