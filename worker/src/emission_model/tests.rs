use std::sync::Arc;

use super::*;
use crate::combustion::NoiseModel;
use crate::meta::DatasetKind;
use crate::method::{DatasetInput, JobError, Method};
use crate::mvem::EngineParams;
use crate::progress::{CancelFlag, Ctx, Silent};
use crate::qss::Qss;
use crate::qss::QssParams;
use crate::sr::Sr;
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
    let out = Qss::run(
        &QssParams::default(),
        &[input("static", DatasetKind::Static, table.clone())],
        0,
        &ctx(),
    )
    .unwrap();
    let result = out.result;
    (table, result, out.datasets[0].table.clone())
}

/// A correction formula with parameters k1, k2, ... = `k`.
pub(crate) fn formula(text: &str, inputs: &[&str], k: &[f64]) -> CorrectionFormula {
    CorrectionFormula {
        formula: text.into(),
        inputs: inputs.iter().map(|s| s.to_string()).collect(),
        parameters: k
            .iter()
            .enumerate()
            .map(|(i, &v)| (format!("k{}", i + 1), v))
            .collect(),
        ..Default::default()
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
        let out = Sr::run(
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
        let r = out.result;
        let f = CorrectionFormula::from_sr(&r, 0).unwrap();
        // the formula records where it was fitted and how well, as the sr result has it
        assert!(!f.validity_box.is_empty());
        assert_eq!(f.validity_box, r.datasets[0].validity_box);
        let q = f.quality.as_ref().unwrap();
        assert_eq!(q.target, target);
        assert_eq!(q.train, (&r.datasets[0].train).into());
        assert_eq!(q.train.r2, Some(r.datasets[0].train.r2));
        assert!(q.test.is_none());
        f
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
    // The flags of each used input are its rows outside its range, the region's the rows
    // outside the triangulation (by a separate point location).
    let v = model.validity();
    for o in [pred.nox.as_ref().unwrap(), pred.pm.as_ref().unwrap()] {
        for s in &o.inputs {
            let box_of = v
                .outputs
                .values()
                .find_map(|x| x.inputs.get(&s.name))
                .unwrap();
            let outside: Vec<usize> = (0..s.values.len())
                .filter(|&r| !(box_of[0]..=box_of[1]).contains(&s.values[r]))
                .collect();
            assert_eq!(o.validity.rows_by_reason[&s.name], outside, "{}", s.name);
        }
        let mesh = BaseMapMesh::from_stored(qss.points.clone(), &qss.triangles).unwrap();
        let region: Vec<usize> = (0..test.rows())
            .filter(|&r| mesh.locate_inside(pred.c_m[r], pred.p_mf[r]).is_none())
            .collect();
        assert_eq!(o.validity.rows_by_reason["region"], region);
        assert_eq!(o.validity.outside.len(), test.rows());
    }
    for (o, p) in [("nox", pred.nox.unwrap()), ("pm", pred.pm.unwrap())] {
        let measured = test.column(o).unwrap();
        let (e_model, e_base) = (rmse(&p.estimate, measured), rmse(&p.quasi_static, measured));
        assert!(
            e_model < 0.6 * e_base,
            "{o}: model rmse {e_model}, base map {e_base}"
        );
    }
}

/// A hand-made static set with a planted combustion model: on the base-map points (a grid of
/// speeds and fuel flows) the burn durations, m_e and p_f are linear in (c_m, p_mf), so the
/// base maps interpolate them exactly; the other rows vary m_e and p_f, and the burn positions
/// follow phi_B50 = u_soi + Delta phi_B50,0 gamma_m_e^-0.6 gamma_p_f^-0.3 (6.5)-(6.7) and
/// phi_B90 = u_soi + Delta phi_B90,0 gamma_m_e^-1 (6.8)-(6.10).
fn planted_combustion_set() -> Table {
    let meta = EngineMeta::light_duty();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); 7];
    for n_e in [1000.0, 2000.0, 3000.0, 4000.0] {
        for m_f in [1e-3, 3e-3, 5e-3] {
            let [c_m, p_mf] = operating_point(n_e, m_f, &meta);
            let d50 = 10.0 + 1.5 * c_m + 8e-6 * p_mf;
            let m_e0 = 5e-4 + 1e-10 * p_mf;
            let p_f0 = 6e7 + 1e7 * c_m;
            let soi0 = -5.0 + 0.1 * c_m;
            let variations = [
                (1.0, 1.0, 0.0),
                (0.8, 1.0, 2.0),
                (1.2, 0.9, -3.0),
                (0.9, 1.3, 1.0),
            ];
            for (k, (s_m, s_p, d_soi)) in variations.into_iter().enumerate() {
                let soi = soi0 + d_soi;
                let row = [
                    (k == 0) as u8 as f64,
                    n_e,
                    m_f,
                    m_e0 * s_m,
                    p_f0 * s_p,
                    soi,
                    soi + d50 * s_m.powf(-0.6) * s_p.powf(-0.3),
                ];
                for (c, v) in cols.iter_mut().zip(row) {
                    c.push(v);
                }
            }
        }
    }
    // phi_b90 from the same rows
    let phi_b90: Vec<f64> = (0..cols[0].len())
        .map(|r| {
            let [c_m, p_mf] = operating_point(cols[1][r], cols[2][r], &meta);
            let d90 = 2.0 * (10.0 + 1.5 * c_m + 8e-6 * p_mf) + 5.0;
            let m_e0 = 5e-4 + 1e-10 * p_mf;
            cols[5][r] + d90 * (cols[3][r] / m_e0).powf(-1.0)
        })
        .collect();
    let names = ["base_map", "n_e", "m_f", "m_e", "p_f", "u_soi", "phi_b50"];
    let mut columns: Vec<(String, Vec<f64>)> =
        names.iter().map(|n| n.to_string()).zip(cols).collect();
    columns.push(("phi_b90".into(), phi_b90));
    Table::from_columns(columns)
}

#[test]
fn a_planted_combustion_model_is_recovered_through_qss_and_sr() {
    let table = planted_combustion_set();
    let p = QssParams {
        outputs: vec!["phi_b50".into(), "phi_b90".into()],
        candidates: Some(vec!["m_e".into(), "p_f".into(), "u_soi".into()]),
        grid: 10,
    };
    let out = Qss::run(
        &p,
        &[input("planted", DatasetKind::Static, table.clone())],
        0,
        &ctx(),
    )
    .unwrap();
    let qss = out.result;
    // a burn position needs the start of injection it is measured from
    let no_soi: Vec<(String, Vec<f64>)> = table
        .columns()
        .filter(|(n, _)| *n != "u_soi")
        .map(|(n, c)| (n.to_string(), c.to_vec()))
        .collect();
    let q = QssParams {
        candidates: Some(vec!["m_e".into()]),
        ..p.clone()
    };
    let Err(JobError::Invalid(e)) = Qss::run(
        &q,
        &[input(
            "no soi",
            DatasetKind::Static,
            Table::from_columns(no_soi),
        )],
        0,
        &ctx(),
    ) else {
        panic!("a phi_b50 output without u_soi must be refused")
    };
    assert_eq!(
        (e.field.as_str(), e.column.as_deref()),
        ("params.outputs[0]", Some("u_soi"))
    );
    let derived = &out.datasets[0].table;
    let col = |c: &str| derived.column(c).unwrap();
    let close = |a: f64, b: f64, tol: f64| (a - b).abs() <= tol * (1.0 + b.abs());
    // qss: the burn durations (the +20 deg shift cancels), their base values and gammas
    let (soi, b50) = (
        table.column("u_soi").unwrap(),
        table.column("phi_b50").unwrap(),
    );
    for r in 0..table.rows() {
        assert!(close(col("dphi_soi_b50")[r], b50[r] - soi[r], 1e-12));
        let planted = col("gamma_m_e")[r].powf(-0.6) * col("gamma_p_f")[r].powf(-0.3);
        assert!(
            close(col("gamma_dphi_soi_b50")[r], planted, 1e-9),
            "row {r}"
        );
        assert!(close(
            col("gamma_dphi_soi_b90")[r],
            1.0 / col("gamma_m_e")[r],
            1e-9
        ));
    }
    assert!(
        qss.maps
            .iter()
            .any(|m| m.column == "dphi_soi_b90" && m.base_column == "u0_dphi_soi_b90")
    );
    // sr refits the planted structures' exponents
    let refit = |target: &str, inputs: &[&str], structure: &str| {
        let mut sp = SrParams::new(target, inputs);
        sp.formula = Some(structure.into());
        sp.train_fraction = 1.0;
        let out = Sr::run(
            &sp,
            &[input("derived", DatasetKind::Derived, derived.clone())],
            1,
            &ctx(),
        )
        .unwrap();
        let r = out.result;
        CorrectionFormula::from_sr(&r, 0).unwrap()
    };
    let f50 = refit(
        "gamma_dphi_soi_b50",
        &["gamma_m_e", "gamma_p_f", "c_m"],
        "gamma_m_e ^ k1 * gamma_p_f ^ k2",
    );
    let f90 = refit("gamma_dphi_soi_b90", &["gamma_m_e"], "gamma_m_e ^ k1");
    assert!(
        close(f50.parameters["k1"], -0.6, 1e-6) && close(f50.parameters["k2"], -0.3, 1e-6),
        "{f50:?}"
    );
    assert!(close(f90.parameters["k1"], -1.0, 1e-6), "{f90:?}");
    let spec = RawEmissionModelSpec::from_qss_outputs(
        &qss,
        vec![(Output::PhiB50, f50), (Output::PhiB90, f90)],
    )
    .unwrap();
    assert!(spec.nox.is_none() && spec.pm.is_none());
    let model = RawEmissionModel::new(spec).unwrap();
    assert_eq!(model.outputs(), [Output::PhiB50, Output::PhiB90]);
    let mut need = model.required_columns();
    need.sort();
    assert_eq!(need, ["m_e", "m_f", "n_e", "p_f", "u_soi"]);
    let pred = model.predict(&table, &EngineMeta::light_duty()).unwrap();
    let (p50, p90) = (pred.phi_b50.unwrap(), pred.phi_b90.unwrap());
    let b90 = table.column("phi_b90").unwrap();
    let base = table.column("base_map").unwrap();
    for r in 0..table.rows() {
        // (6.5), (6.8): the estimate is the planted position
        assert!(
            close(p50.estimate[r], b50[r], 1e-6) && close(p90.estimate[r], b90[r], 1e-6),
            "row {r}"
        );
        // quasi-static: u_soi + Delta phi_0, the planted position only at the base-map rows
        let [c_m, p_mf] = [pred.c_m[r], pred.p_mf[r]];
        let d50 = 10.0 + 1.5 * c_m + 8e-6 * p_mf;
        assert!(close(p50.mu_0[r], d50, 1e-9) && close(p50.quasi_static[r], soi[r] + d50, 1e-9));
        if base[r] == 1.0 {
            assert!(close(p50.quasi_static[r], b50[r], 1e-9));
        }
    }
    assert!(rmse(&p50.quasi_static, b50) > 1.0);
}

#[test]
fn stored_specs_without_combustion_outputs_still_read_and_omit_them() {
    let (_, qss, _) = qss_of(&NoiseModel::none());
    let spec = RawEmissionModelSpec::from_qss(
        &qss,
        Some(formula("k1 * gamma_p_2", &["gamma_p_2"], &[2.0])),
        None,
    )
    .unwrap();
    let json = serde_json::to_value(&spec).unwrap();
    // the JSON of a model stored before the combustion outputs existed
    assert_eq!(
        json.as_object().unwrap().keys().collect::<Vec<_>>(),
        ["maps", "nox", "pm", "points", "triangles"]
    );
    let back: RawEmissionModelSpec = serde_json::from_value(json).unwrap();
    assert!(back.phi_b50.is_none() && back.phi_b90.is_none());
    // ... and of one stored before ranges and quality were recorded: the region from its base
    // maps, no ranges, no quality, so only the region flags a row.
    assert!(
        !serde_json::to_string(&back)
            .unwrap()
            .contains("validity_box")
    );
    let model = RawEmissionModel::new(back).unwrap();
    let v = model.validity();
    assert_eq!(v.region.points, qss.points.len());
    assert!(v.outputs["nox"].inputs.is_empty() && v.outputs["nox"].quality.is_none());
    // an output given twice is refused
    let f = formula("gamma_m_e", &["gamma_m_e"], &[]);
    let e = RawEmissionModelSpec::from_qss_outputs(
        &qss,
        vec![(Output::Nox, f.clone()), (Output::Nox, f)],
    )
    .unwrap_err();
    assert_eq!(e.field, "nox");
    // a combustion output needs its duration map, which a default qss run does not make
    let e = RawEmissionModelSpec::from_qss_outputs(
        &qss,
        vec![(Output::PhiB50, formula("gamma_m_e", &["gamma_m_e"], &[]))],
    )
    .unwrap_err();
    assert_eq!(e.field, "phi_b50");
    assert!(e.message.contains("dphi_soi_b50"), "{}", e.message);
}
