use std::sync::Arc;

use super::*;
use crate::combustion::NoiseModel;
use crate::job::{DatasetInput, JobResult};
use crate::meta::DatasetKind;
use crate::mvem::EngineParams;
use crate::progress::{CancelFlag, Ctx, Silent};
use crate::qss::QssParams;
use crate::sr::SrParams;
use crate::testbench::static_set;

fn ctx() -> Ctx<'static> {
    Ctx::new(&Silent, CancelFlag::new())
}

fn input(name: &str, kind: DatasetKind, table: Table) -> DatasetInput {
    DatasetInput {
        id: name.into(),
        name: name.into(),
        kind,
        meta: Some(EngineMeta::light_duty()),
        table: Arc::new(table),
    }
}

/// The light-duty static set and its qss run (result and derived table).
fn qss_of(noise: &NoiseModel) -> (Table, QssResult, Table) {
    let p = EngineParams::light_duty();
    let table = static_set(&p, noise, 7, &ctx()).unwrap();
    let out = crate::qss::run(
        &QssParams::default(),
        &input("static", DatasetKind::Static, table.clone()),
        &ctx(),
    )
    .unwrap();
    let JobResult::Qss(result) = out.result else {
        panic!("not a qss result")
    };
    (table, result, out.datasets[0].table.clone())
}

fn formula(text: &str, inputs: &[&str], k: &[f64]) -> CorrectionFormula {
    CorrectionFormula {
        formula: text.into(),
        inputs: inputs.iter().map(|s| s.to_string()).collect(),
        parameters: k
            .iter()
            .enumerate()
            .map(|(i, &v)| (format!("k{}", i + 1), v))
            .collect(),
    }
}

#[test]
fn planted_formulas_reproduce_the_qss_factors_and_the_hand_computed_outputs() {
    let (table, qss, derived) = qss_of(&NoiseModel::none());
    // u_soi is a crank-angle position: its gamma must carry the +20 deg shift as qss's does.
    let nox = formula(
        "k1 * gamma_p_2 ^ k2 * gamma_u_soi",
        &["gamma_p_2", "gamma_u_soi", "gamma_m_e"],
        &[1.1, 0.7],
    );
    let pm = formula(
        "k1 / gamma_lambda + c_m * k2",
        &["gamma_lambda", "c_m"],
        &[0.9, 0.01],
    );
    let spec = RawEmissionModelSpec::from_qss(&qss, Some(nox), Some(pm)).unwrap();
    // only the used maps are kept (gamma_m_e is listed but unused)
    let mut kept: Vec<&str> = spec.maps.iter().map(|m| m.column.as_str()).collect();
    kept.sort();
    assert_eq!(kept, ["lambda", "p_2", "u_soi"]);
    let model = RawEmissionModel::new(spec).unwrap();
    let pred = model.predict(&table, &EngineMeta::light_duty()).unwrap();
    let col = |c: &str| derived.column(c).unwrap();
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + b.abs());
    let m_f = table.column("m_f").unwrap();
    let (n, p) = (pred.nox.as_ref().unwrap(), pred.pm.as_ref().unwrap());
    #[allow(clippy::needless_range_loop)] // one row of many columns
    for r in 0..table.rows() {
        assert!(close(pred.c_m[r], col("c_m")[r]) && close(pred.p_mf[r], col("p_mf")[r]));
        let (g_p2, g_soi, g_l) = (
            col("gamma_p_2")[r],
            col("gamma_u_soi")[r],
            col("gamma_lambda")[r],
        );
        assert!(
            close(n.inputs[0].values[r], g_p2) && close(n.inputs[1].values[r], g_soi),
            "row {r}"
        );
        assert!(close(p.inputs[0].values[r], g_l));
        assert!(close(n.mu_0[r], col("mu_nox0")[r]) && close(p.mu_0[r], col("mu_pm0")[r]));
        let g_nox = 1.1 * g_p2.powf(0.7) * g_soi;
        assert!(
            close(n.gamma[r], g_nox),
            "row {r}: {} vs {g_nox}",
            n.gamma[r]
        );
        // (5.8): nox = gamma_nox mu_nox0 m_f
        assert!(close(n.estimate[r], g_nox * col("mu_nox0")[r] * m_f[r]));
        assert!(close(n.quasi_static[r], col("mu_nox0")[r] * m_f[r]));
        // (5.13): FSN = (mu_pm0 + 1) gamma_pm - 1
        let g_pm = 0.9 / g_l + col("c_m")[r] * 0.01;
        assert!(close(p.estimate[r], (col("mu_pm0")[r] + 1.0) * g_pm - 1.0));
        assert!(close(p.quasi_static[r], col("mu_pm0")[r]));
    }
    // a planted truth: gamma_nox = gamma_p_2^0.7 gamma_u_soi gives back exactly the nox it implies
    let exact: Vec<f64> = (0..table.rows())
        .map(|r| col("gamma_p_2")[r].powf(0.7) * col("gamma_u_soi")[r] * col("mu_nox0")[r] * m_f[r])
        .collect();
    let unit = RawEmissionModel::new(
        RawEmissionModelSpec::from_qss(
            &qss,
            Some(formula(
                "gamma_p_2 ^ k1 * gamma_u_soi",
                &["gamma_p_2", "gamma_u_soi"],
                &[0.7],
            )),
            None,
        )
        .unwrap(),
    )
    .unwrap();
    let got = unit
        .predict(&table, &EngineMeta::light_duty())
        .unwrap()
        .nox
        .unwrap()
        .estimate;
    assert!(got.iter().zip(&exact).all(|(a, b)| close(*a, *b)));
}

#[test]
fn spec_round_trips_through_json() {
    let (table, qss, _) = qss_of(&NoiseModel::none());
    let spec = RawEmissionModelSpec::from_qss(
        &qss,
        Some(formula("k1 * gamma_p_2", &["gamma_p_2"], &[2.0])),
        None,
    )
    .unwrap();
    let json = serde_json::to_string(&spec).unwrap();
    let back: RawEmissionModelSpec = serde_json::from_str(&json).unwrap();
    // serde_json's default float parsing may differ in the last bit: compare predictions
    assert_eq!(back.maps.len(), spec.maps.len());
    assert_eq!(
        back.nox.as_ref().unwrap().correction,
        spec.nox.as_ref().unwrap().correction
    );
    let meta = EngineMeta::light_duty();
    let a = RawEmissionModel::new(spec)
        .unwrap()
        .predict(&table, &meta)
        .unwrap()
        .nox
        .unwrap();
    let b = RawEmissionModel::new(back)
        .unwrap()
        .predict(&table, &meta)
        .unwrap()
        .nox
        .unwrap();
    assert!(
        a.estimate
            .iter()
            .zip(&b.estimate)
            .all(|(x, y)| (x - y).abs() <= 1e-12 * x.abs())
    );
}

#[test]
fn bad_models_and_tables_are_refused() {
    let (table, qss, _) = qss_of(&NoiseModel::none());
    let meta = EngineMeta::light_duty();
    // an input column qss never mapped
    let e =
        RawEmissionModelSpec::from_qss(&qss, Some(formula("gamma_zz", &["gamma_zz"], &[])), None)
            .unwrap_err();
    assert_eq!(e.field, "nox");
    // neither output
    assert_eq!(
        RawEmissionModelSpec::from_qss(&qss, None, None)
            .map(RawEmissionModel::new)
            .unwrap()
            .unwrap_err()
            .field,
        "model"
    );
    // a variable that is no gamma
    let mut spec = RawEmissionModelSpec::from_qss(
        &qss,
        Some(formula("k1 * gamma_p_2", &["gamma_p_2"], &[2.0])),
        None,
    )
    .unwrap();
    spec.nox.as_mut().unwrap().correction = formula("p_2", &["p_2"], &[]);
    assert_eq!(
        RawEmissionModel::new(spec.clone()).unwrap_err().field,
        "model.nox.correction.inputs"
    );
    // a parameter without a value
    spec.nox.as_mut().unwrap().correction = formula("k2 * gamma_p_2", &["gamma_p_2"], &[1.0]);
    assert_eq!(
        RawEmissionModel::new(spec.clone()).unwrap_err().field,
        "model.nox.correction.parameters"
    );
    // the table lacks p_2
    spec.nox.as_mut().unwrap().correction = formula("k1 * gamma_p_2", &["gamma_p_2"], &[1.0]);
    let model = RawEmissionModel::new(spec).unwrap();
    let without: Vec<(String, Vec<f64>)> = table
        .columns()
        .filter(|(n, _)| *n != "p_2")
        .map(|(n, c)| (n.to_string(), c.to_vec()))
        .collect();
    let e = model
        .predict(&Table::from_columns(without), &meta)
        .unwrap_err();
    assert_eq!(e.column.as_deref(), Some("p_2"));
}

fn rmse(a: &[f64], b: &[f64]) -> f64 {
    (a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>() / a.len() as f64).sqrt()
}

#[test]
fn formulas_fitted_by_sr_predict_held_out_static_rows_better_than_the_base_maps() {
    let (table, qss, derived) = qss_of(&NoiseModel::default());
    // odd rows train the formulas, even rows are held out
    let train: Vec<bool> = (0..derived.rows()).map(|r| r % 2 == 1).collect();
    let held: Vec<bool> = train.iter().map(|t| !t).collect();
    let fit = |target: &str, inputs: &[&str]| {
        let mut p = SrParams::new(target, inputs);
        p.population = 200;
        p.generations = 15;
        p.max_nodes = 15;
        p.train_fraction = 1.0;
        let out = crate::sr::run(
            &p,
            &[input(
                "derived",
                DatasetKind::Derived,
                derived.filter_rows(&train),
            )],
            3,
            &ctx(),
        )
        .unwrap();
        let JobResult::Sr(r) = out.result else {
            panic!()
        };
        CorrectionFormula::from_sr(&r, 0).unwrap()
    };
    let nox = fit(
        "gamma_nox",
        &["gamma_x_bg", "gamma_p_2", "gamma_u_soi", "gamma_p_f"],
    );
    let pm = fit(
        "gamma_pm",
        &["gamma_lambda", "gamma_p_f", "gamma_u_soi", "gamma_x_bg"],
    );
    let model =
        RawEmissionModel::new(RawEmissionModelSpec::from_qss(&qss, Some(nox), Some(pm)).unwrap())
            .unwrap();
    let test = table.filter_rows(&held);
    let pred = model.predict(&test, &EngineMeta::light_duty()).unwrap();
    for (o, p) in [("nox", pred.nox.unwrap()), ("pm", pred.pm.unwrap())] {
        let measured = test.column(o).unwrap();
        let (e_model, e_base) = (rmse(&p.estimate, measured), rmse(&p.quasi_static, measured));
        assert!(
            e_model < 0.6 * e_base,
            "{o}: model rmse {e_model}, base map {e_base}"
        );
    }
}
