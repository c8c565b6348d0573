//! The `qss` job end to end on small tables whose every derived value is computed by hand.

use std::sync::Arc;

use calib_worker::csv;
use calib_worker::job::{self, JobKind, JobParams, JobResult, JobSpec};
use calib_worker::meta::{DatasetKind, EngineMeta};
use calib_worker::method::{DatasetInfo, DatasetInput, JobError, Method, Output};
use calib_worker::progress::{CancelFlag, Ctx, Recorder, Silent};
use calib_worker::qss::{self, Qss, QssParams, QssResult};
use calib_worker::spec::SpecError;
use calib_worker::table::Table;

/// An engine with round numbers: S = 0.09 m, V_d = 2 l, H_l = 40 MJ/kg. Then
/// c_m = 2 S n_e / 60 = 0.003 n_e [m/s] and
/// p_mf = H_l m_f 4 pi / (V_d 2 pi n_e / 60) = 40e6 * 120 / 2e-3 * m_f / n_e = 2.4e12 m_f / n_e [Pa].
fn engine() -> EngineMeta {
    EngineMeta {
        name: "round numbers".into(),
        displacement: 2e-3,
        stroke: 0.09,
        cylinders: 4,
        compression_ratio: 17.0,
        lower_heating_value: 40e6,
        stoich_afr: 14.5,
    }
}

/// Three base-map points and two variations:
///
/// | id | n_e  | m_f    | c_m | p_mf   | normalised | base |
/// |----|------|--------|-----|--------|------------|------|
/// | A  | 1000 | 0.5e-3 | 3   | 1.2e6  | (0, 0)     | 1    |
/// | B  | 1000 | 1.0e-3 | 3   | 2.4e6  | (0, 1)     | 1    |
/// | C  | 2000 | 1.0e-3 | 6   | 1.2e6  | (1, 0)     | 1    |
/// | V  | 1500 | 1.0e-3 | 4.5 | 1.6e6  | (1/2, 1/3) | 0    |
/// | W  | 2000 | 2.0e-3 | 6   | 2.4e6  | (1, 1)     | 0    |
///
/// V lies inside the triangle ABC with barycentric weights A 1/6, B 1/3, C 1/2. W lies
/// outside; its nearest hull point is the middle of BC (normalised (1/2, 1/2)): B 1/2, C 1/2.
fn table() -> Table {
    let col = |n: &str, v: [f64; 5]| (n.to_string(), v.to_vec());
    let mut t = Table::from_columns(vec![
        col("n_e", [1000.0, 1000.0, 2000.0, 1500.0, 2000.0]),
        col("m_f", [0.5e-3, 1.0e-3, 1.0e-3, 1.0e-3, 2.0e-3]),
        col("base_map", [1.0, 1.0, 1.0, 0.0, 0.0]),
        col("p_2", [1.0e5, 1.5e5, 1.2e5, 1.9e5, 1.6e5]),
        col("u_soi", [-5.0, 0.0, -2.0, 1.8, 0.0]),
        col("dphi_b10_b50", [10.0, 12.0, 6.0, 13.0, 8.0]),
        col("u_egr", [0.0, 0.3, 0.2, 0.1, 0.2]),
        col("t_e", [50.0, 100.0, 90.0, 95.0, 180.0]),
        col("nox", [1e-5, 3e-5, 1.2e-5, 2.9e-5, 2e-5]),
        col("pm", [0.2, 0.5, 0.8, 2.2, 1.0]),
    ]);
    t.set_labels(["A", "B", "C", "V", "W"].map(String::from).to_vec());
    t
}

fn input(t: Table) -> DatasetInput {
    DatasetInput {
        id: "ds1".into(),
        name: "bench".into(),
        kind: DatasetKind::Static,
        meta: Some(engine()),
        table: Arc::new(t),
    }
}

fn run(p: &QssParams, i: &DatasetInput) -> Result<Output<QssResult>, JobError> {
    Qss::run(
        p,
        std::slice::from_ref(i),
        0,
        &Ctx::new(&Silent, CancelFlag::new()),
    )
}

fn ok(p: &QssParams, i: &DatasetInput) -> (QssResult, Table) {
    let mut out = run(p, i).expect("qss succeeds");
    assert_eq!(out.datasets.len(), 1);
    let d = out.datasets.pop().unwrap();
    assert_eq!(d.kind, DatasetKind::Derived);
    assert_eq!(
        d.name,
        qss::derived_name(&i.name, &p.outputs, &out.result.candidates)
    );
    assert_eq!(d.meta, i.meta);
    (out.result, d.table)
}

fn refused(p: &QssParams, i: &DatasetInput) -> SpecError {
    match run(p, i) {
        Err(JobError::Invalid(e)) => e,
        other => panic!("expected a refusal, got {:?}", other.map(|o| o.result)),
    }
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * b.abs().max(1e-300)
}

fn assert_column(t: &Table, name: &str, want: [f64; 5]) {
    let got = t.column(name).unwrap_or_else(|| panic!("no column {name}"));
    for (r, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(close(*g, w), "{name} row {r}: got {g}, want {w}");
    }
}

fn explicit(candidates: &[&str]) -> QssParams {
    QssParams {
        candidates: Some(candidates.iter().map(|c| c.to_string()).collect()),
        ..QssParams::default()
    }
}

#[test]
fn hand_computed_values_on_a_small_table() {
    let (r, t) = ok(&QssParams::default(), &input(table()));
    // Columns in the order of docs/data-format.md; t_e is not a default candidate, u_egr is
    // skipped because its base value at A is 0.
    assert_eq!(
        t.names(),
        [
            "c_m",
            "p_mf",
            "u0_p_2",
            "gamma_p_2",
            "u0_u_soi",
            "gamma_u_soi",
            "u0_dphi_b10_b50",
            "gamma_dphi_b10_b50",
            "mu_nox",
            "mu_nox0",
            "gamma_nox",
            "mu_pm",
            "mu_pm0",
            "gamma_pm",
            "n_e",
            "m_f",
            "base_map"
        ]
    );
    assert_eq!(t.labels().unwrap(), ["A", "B", "C", "V", "W"]);
    assert_eq!(r.candidates, ["p_2", "u_soi", "dphi_b10_b50"]);
    assert_eq!(r.dataset, "bench qss (nox, pm; p_2, u_soi, dphi_b10_b50)");
    assert_eq!(r.skipped.len(), 1);
    assert_eq!(r.skipped[0].column, "u_egr");
    assert!(
        r.skipped[0].reason.contains("row 1 (point_id A)"),
        "{}",
        r.skipped[0].reason
    );

    assert_column(&t, "c_m", [3.0, 3.0, 6.0, 4.5, 6.0]);
    assert_column(&t, "p_mf", [1.2e6, 2.4e6, 1.2e6, 1.6e6, 2.4e6]);
    // p_2: V: 1e5/6 + 1.5e5/3 + 1.2e5/2 = 126666.67 -> gamma 1.9e5 / 126666.67 = 1.5;
    // W: (1.5e5 + 1.2e5) / 2 = 1.35e5 -> gamma 1.6e5 / 1.35e5.
    assert_column(&t, "u0_p_2", [1.0e5, 1.5e5, 1.2e5, 1.9e5 / 1.5, 1.35e5]);
    assert_column(&t, "gamma_p_2", [1.0, 1.0, 1.0, 1.5, 1.6e5 / 1.35e5]);
    // u_soi shifted by +20: A 15, B 20, C 18, V 21.8, W 20. V: 15/6 + 20/3 + 18/2 = 18.1667
    // -> gamma 21.8 / 18.1667 = 1.2; W: (20 + 18) / 2 = 19 -> 20 / 19.
    assert_column(&t, "u0_u_soi", [15.0, 20.0, 18.0, 21.8 / 1.2, 19.0]);
    assert_column(&t, "gamma_u_soi", [1.0, 1.0, 1.0, 1.2, 20.0 / 19.0]);
    // A duration is not shifted: V: 10/6 + 12/3 + 6/2 = 8.6667 -> 13 / 8.6667 = 1.5; W: 9.
    assert_column(&t, "u0_dphi_b10_b50", [10.0, 12.0, 6.0, 13.0 / 1.5, 9.0]);
    assert_column(&t, "gamma_dphi_b10_b50", [1.0, 1.0, 1.0, 1.5, 8.0 / 9.0]);
    // mu_nox = nox / m_f: A 0.02, B 0.03, C 0.012, V 0.029, W 0.01. Base at V: 0.02/6 +
    // 0.03/3 + 0.012/2 = 0.019333 -> gamma 1.5; at W: 0.021 -> 0.01 / 0.021.
    assert_column(&t, "mu_nox", [0.02, 0.03, 0.012, 0.029, 0.01]);
    assert_column(&t, "mu_nox0", [0.02, 0.03, 0.012, 0.029 / 1.5, 0.021]);
    assert_column(&t, "gamma_nox", [1.0, 1.0, 1.0, 1.5, 0.01 / 0.021]);
    // PM: base at V: 0.2/6 + 0.5/3 + 0.8/2 = 0.6 -> (2.2 + 1) / (0.6 + 1) = 2 (5.9); at W:
    // 0.65 -> 2 / 1.65.
    assert_column(&t, "mu_pm", [0.2, 0.5, 0.8, 2.2, 1.0]);
    assert_column(&t, "mu_pm0", [0.2, 0.5, 0.8, 0.6, 0.65]);
    assert_column(&t, "gamma_pm", [1.0, 1.0, 1.0, 2.0, 2.0 / 1.65]);
    // (5.13) takes gamma_pm back to the FSN.
    assert!(close(qss::Output::Pm.from_correction(2.0, 0.6), 2.2));

    // The result: the three base points, one triangle, ranges and the rebuilt maps.
    assert_eq!(r.rows, 5);
    assert_eq!(r.base_rows, 3);
    assert_eq!(r.points, [[3.0, 1.2e6], [3.0, 2.4e6], [6.0, 1.2e6]]);
    assert_eq!(r.triangles.len(), 1);
    let soi = r.maps.iter().find(|m| m.column == "u_soi").unwrap();
    assert_eq!(
        (
            soi.base_column.as_str(),
            soi.gamma_column.as_str(),
            soi.shift
        ),
        ("u0_u_soi", "gamma_u_soi", 20.0)
    );
    assert_eq!(soi.values, [15.0, 20.0, 18.0]);
    assert!(close(soi.gamma_min, 1.0) && close(soi.gamma_max, 1.2));
    let nox = r.maps.iter().find(|m| m.column == "nox").unwrap();
    assert_eq!(
        (nox.base_column.as_str(), nox.gamma_column.as_str()),
        ("mu_nox0", "gamma_nox")
    );
    let p2 = r.base_map("p_2").unwrap().unwrap();
    assert!(close(p2.eval(4.5, 1.6e6), 1.9e5 / 1.5));
    assert!(close(p2.eval(6.0, 2.4e6), 1.35e5));
}

#[test]
fn the_plotting_grid_spans_the_bounding_box_and_is_empty_outside_the_hull() {
    let p = QssParams {
        grid: 3,
        ..QssParams::default()
    };
    let (r, _) = ok(&p, &input(table()));
    assert_eq!(r.grid.c_m, [3.0, 4.5, 6.0]);
    assert_eq!(r.grid.p_mf, [1.2e6, 1.8e6, 2.4e6]);
    let p2 = &r.maps.iter().find(|m| m.column == "p_2").unwrap().grid;
    // grid[j][i] at (c_m[i], p_mf[j]): A at (0, 0), B at (0, 2), C at (2, 0); the middle of BC
    // at (1, 1); the corner (2, 2) and the points beyond BC are outside.
    assert_eq!(p2[0][0], Some(1.0e5));
    assert_eq!(p2[2][0], Some(1.5e5));
    assert_eq!(p2[0][2], Some(1.2e5));
    assert!(close(p2[1][1].unwrap(), 1.35e5));
    assert_eq!((p2[2][2], p2[2][1], p2[1][2]), (None, None, None));
}

#[test]
fn exact_at_base_points_of_a_larger_map() {
    // A 6 x 5 grid in (n_e, m_f): in (c_m, p_mf) a fan, not a grid. Base values planted as
    // an arbitrary function; every base row must get exactly its own value back.
    let mut rows = Vec::new();
    for i in 0..6 {
        for j in 0..5 {
            let n_e = 1000.0 + 500.0 * i as f64;
            let m_f = 2e-4 + 4e-4 * j as f64 * (1.0 + 0.3 * i as f64);
            rows.push((
                n_e,
                m_f,
                1.0 + (i * 7 + j * 3) as f64 % 5.0 + 0.1 * (i * j) as f64,
            ));
        }
    }
    let n = rows.len();
    let mut t = Table::from_columns(vec![
        ("n_e".into(), rows.iter().map(|r| r.0).collect()),
        ("m_f".into(), rows.iter().map(|r| r.1).collect()),
        ("base_map".into(), vec![1.0; n]),
        ("p_2".into(), rows.iter().map(|r| r.2 * 1e5).collect()),
        ("phi_b50".into(), rows.iter().map(|r| r.2 - 10.0).collect()),
    ]);
    t.push("nox", rows.iter().map(|r| r.1 * r.2 * 1e-2).collect());
    t.push("pm", rows.iter().map(|r| r.2 / 10.0).collect());
    let (r, d) = ok(&QssParams::default(), &input(t.clone()));
    assert_eq!(r.points.len(), n);
    for name in ["p_2", "phi_b50", "nox", "pm"] {
        let gamma = d.column(&format!("gamma_{name}")).unwrap();
        assert!(gamma.iter().all(|&g| g == 1.0), "{name}: {gamma:?}");
    }
    assert_eq!(d.column("u0_p_2").unwrap(), t.column("p_2").unwrap());
    let shifted: Vec<f64> = t
        .column("phi_b50")
        .unwrap()
        .iter()
        .map(|v| v + 20.0)
        .collect();
    assert_eq!(d.column("u0_phi_b50").unwrap(), shifted);
}

#[test]
fn a_point_inside_a_triangle_is_the_barycentric_combination() {
    // The same larger map: a variation row somewhere inside; find its triangle in the result
    // and compare with the barycentric combination computed here in raw units.
    let mut t = table();
    let mut n_e = t.column("n_e").unwrap().to_vec();
    let mut m_f = t.column("m_f").unwrap().to_vec();
    n_e.push(1300.0);
    m_f.push(0.7e-3);
    let mut rows: Vec<(String, Vec<f64>)> = vec![("n_e".into(), n_e), ("m_f".into(), m_f)];
    for name in ["base_map", "p_2", "nox", "pm"] {
        let mut v = t.column(name).unwrap().to_vec();
        v.push(if name == "base_map" { 0.0 } else { v[3] });
        rows.push((name.into(), v));
    }
    t = Table::from_columns(rows);
    let (r, d) = ok(&explicit(&["p_2"]), &input(t));
    // (1300 rpm, 0.7 g/s): c_m 3.9, p_mf 2.4e12 * 0.7e-3 / 1300 = 1.2923e6.
    let (c, p) = (3.9, 2.4e12 * 0.7e-3 / 1300.0);
    let [a, b, cc] = r.triangles[0].map(|k| r.points[k]);
    let area = (b[0] - a[0]) * (cc[1] - a[1]) - (b[1] - a[1]) * (cc[0] - a[0]);
    let w = |u: [f64; 2], v: [f64; 2]| ((u[0] - c) * (v[1] - p) - (u[1] - p) * (v[0] - c)) / area;
    let weights = [w(b, cc), w(cc, a), w(a, b)];
    assert!(weights.iter().all(|&x| x > 0.0), "inside: {weights:?}");
    let values = r.maps[0].values.clone();
    let want: f64 = r.triangles[0]
        .iter()
        .zip(weights)
        .map(|(&k, w)| w * values[k])
        .sum();
    assert!((d.column("u0_p_2").unwrap()[5] - want).abs() < 1e-9 * want);
}

#[test]
fn duplicate_base_points_are_averaged() {
    // A second measurement at A with p_2 = 1.2e5: A's base value becomes 1.1e5.
    let mut cols: Vec<(String, Vec<f64>)> = Vec::new();
    let t = table();
    for (name, v) in t.columns() {
        let mut v = v.to_vec();
        v.push(v[0]);
        if name == "p_2" {
            *v.last_mut().unwrap() = 1.2e5;
        }
        cols.push((name.to_string(), v));
    }
    let (r, d) = ok(&explicit(&["p_2"]), &input(Table::from_columns(cols)));
    assert_eq!((r.base_rows, r.points.len()), (4, 3));
    let u0 = d.column("u0_p_2").unwrap();
    assert!(close(u0[0], 1.1e5) && close(u0[5], 1.1e5));
    // V: 1.1e5/6 + 1.5e5/3 + 1.2e5/2.
    assert!(close(u0[3], 1.1e5 / 6.0 + 1.5e5 / 3.0 + 1.2e5 / 2.0));
}

#[test]
fn numeric_point_ids_stay_a_column() {
    let mut t = Table::from_columns(
        table()
            .columns()
            .map(|(n, c)| (n.to_string(), c.to_vec()))
            .collect(),
    );
    t.push("point_id", vec![11.0, 12.0, 13.0, 14.0, 15.0]);
    let (_, d) = ok(&explicit(&["p_2"]), &input(t));
    assert_eq!(d.names()[0], "point_id");
    assert_eq!(
        d.column("point_id").unwrap(),
        [11.0, 12.0, 13.0, 14.0, 15.0]
    );
    assert!(d.labels().is_none());
}

#[test]
fn deterministic_to_the_bit() {
    let (r1, t1) = ok(&QssParams::default(), &input(table()));
    let (r2, t2) = ok(&QssParams::default(), &input(table()));
    assert_eq!(r1, r2);
    assert_eq!(csv::write(&t1), csv::write(&t2));
}

#[test]
fn reports_phases_and_stops_when_cancelled() {
    let rec = Recorder::default();
    Qss::run(
        &QssParams::default(),
        &[input(table())],
        0,
        &Ctx::new(&rec, CancelFlag::new()),
    )
    .unwrap();
    let phases: Vec<String> = rec
        .0
        .lock()
        .unwrap()
        .iter()
        .map(|p| p.phase.clone())
        .collect();
    for want in [
        "operating points",
        "base maps",
        "correction factors",
        "done",
    ] {
        assert!(phases.iter().any(|p| p == want), "{want} in {phases:?}");
    }
    let cancel = CancelFlag::new();
    cancel.cancel();
    let r = Qss::run(
        &QssParams::default(),
        &[input(table())],
        0,
        &Ctx::new(&Silent, cancel),
    );
    assert!(matches!(r, Err(JobError::Cancelled)));
}

fn with_column(name: &str, values: [f64; 5]) -> Table {
    replace(table(), name, values)
}

/// `t` with column `name` replaced by (or, if absent, extended with) `values`.
fn replace(t: Table, name: &str, values: [f64; 5]) -> Table {
    let mut cols: Vec<(String, Vec<f64>)> = t
        .columns()
        .filter(|(n, _)| *n != name)
        .map(|(n, c)| (n.to_string(), c.to_vec()))
        .collect();
    cols.push((name.to_string(), values.to_vec()));
    let mut out = Table::from_columns(cols);
    if let Some(l) = t.labels() {
        out.set_labels(l.to_vec());
    }
    out
}

fn without(name: &str) -> Table {
    let mut t = Table::from_columns(
        table()
            .columns()
            .filter(|(n, _)| *n != name)
            .map(|(n, c)| (n.to_string(), c.to_vec()))
            .collect(),
    );
    t.set_labels(["A", "B", "C", "V", "W"].map(String::from).to_vec());
    t
}

#[test]
fn refuses_data_without_enough_base_map_points() {
    let p = explicit(&["p_2"]);
    let e = refused(&p, &input(with_column("base_map", [0.0; 5])));
    assert_eq!(e.field, "datasets[0]");
    assert!(
        e.message.contains("no rows with base_map = 1"),
        "{}",
        e.message
    );

    let e = refused(
        &p,
        &input(with_column("base_map", [1.0, 1.0, 0.0, 0.0, 0.0])),
    );
    assert!(
        e.message.contains("2 distinct") && e.message.contains("at least 3"),
        "{}",
        e.message
    );

    // Three base rows, but two at the same operating point: still only 2 distinct points.
    let mut t = with_column("base_map", [1.0, 1.0, 0.0, 0.0, 0.0]);
    t = Table::from_columns(
        t.columns()
            .map(|(n, c)| {
                let mut c = c.to_vec();
                c.push(if n == "base_map" { 1.0 } else { c[0] });
                (n.to_string(), c)
            })
            .collect(),
    );
    let e = refused(&p, &input(t));
    assert!(e.message.contains("2 distinct"), "{}", e.message);

    // A, B and a third point at the same speed: collinear in (c_m, p_mf).
    let t = with_column("n_e", [1000.0, 1000.0, 1000.0, 1500.0, 2000.0]);
    let e = refused(
        &p,
        &input(replace(t, "m_f", [0.5e-3, 1e-3, 1.5e-3, 1e-3, 2e-3])),
    );
    assert!(e.message.contains("one line"), "{}", e.message);
}

#[test]
fn refuses_a_zero_base_value_naming_column_and_point() {
    let e = refused(&explicit(&["p_2", "u_egr"]), &input(table()));
    assert_eq!(e.field, "params.candidates[1]");
    assert!(
        e.message.contains("`u_egr`") && e.message.contains("row 1 (point_id A)"),
        "{}",
        e.message
    );
    // A crank angle of -20 deg is 0 after the shift.
    let e = refused(
        &explicit(&["u_soi"]),
        &input(with_column("u_soi", [-5.0, -20.0, -2.0, 0.0, 0.0])),
    );
    assert_eq!(e.field, "params.candidates[0]");
    assert!(
        e.message.contains("shifted") && e.message.contains("point_id B"),
        "{}",
        e.message
    );
    // Zero NOx at the base points.
    let e = refused(
        &QssParams::default(),
        &input(with_column("nox", [0.0, 0.0, 0.0, 1e-5, 1e-5])),
    );
    assert_eq!(e.field, "params.outputs[0]");
    assert!(e.message.contains("`nox`"), "{}", e.message);
}

#[test]
fn refuses_rows_without_a_usable_operating_point() {
    let e = refused(
        &explicit(&["p_2"]),
        &input(with_column("n_e", [1000.0, 0.0, 2000.0, 1500.0, 2000.0])),
    );
    assert_eq!(e.field, "datasets[0]");
    assert!(
        e.message.contains("row 2 (point_id B)") && e.message.contains("n_e"),
        "{}",
        e.message
    );
    let e = refused(
        &explicit(&["p_2"]),
        &input(with_column("m_f", [0.5e-3, 1e-3, 1e-3, 0.0, 2e-3])),
    );
    assert_eq!(e.field, "params.outputs[0]");
    assert!(
        e.message.contains("point_id V") && e.message.contains("m_f"),
        "{}",
        e.message
    );
    // Without the NOx output a zero fuel flow is a valid operating point (p_mf = 0).
    let p = QssParams {
        outputs: vec!["pm".into()],
        ..explicit(&["p_2"])
    };
    ok(
        &p,
        &input(with_column("m_f", [0.5e-3, 1e-3, 1e-3, 0.0, 2e-3])),
    );
}

#[test]
fn refuses_missing_metadata_kind_and_columns() {
    let p = QssParams::default();
    let mut i = input(table());
    i.meta = None;
    let e = refused(&p, &i);
    assert_eq!(e.field, "datasets[0]");
    assert!(e.message.contains("metadata"));

    let mut i = input(table());
    i.kind = DatasetKind::Table;
    assert_eq!(refused(&p, &i).field, "datasets[0]");

    for c in ["n_e", "m_f", "base_map"] {
        let e = refused(&explicit(&["p_2"]), &input(without(c)));
        assert_eq!(
            (e.field.as_str(), e.column.as_deref()),
            ("datasets[0]", Some(c))
        );
    }
    let e = refused(&p, &input(without("pm")));
    assert_eq!(
        (e.field.as_str(), e.column.as_deref()),
        ("params.outputs[1]", Some("pm"))
    );
    let e = refused(&explicit(&["p_2", "x_egr"]), &input(table()));
    assert_eq!(
        (e.field.as_str(), e.column.as_deref()),
        ("params.candidates[1]", Some("x_egr"))
    );
}

#[test]
fn check_inputs_sees_the_same_problems_from_column_names() {
    let t = table();
    let info = |columns: Vec<String>, meta: Option<EngineMeta>| DatasetInfo {
        id: "ds1".into(),
        kind: DatasetKind::Static,
        columns,
        meta,
    };
    let all = t.all_names();
    let p = QssParams::default();
    assert_eq!(p.check_inputs(&[info(all.clone(), Some(engine()))]), Ok(()));
    assert_eq!(
        p.check_inputs(&[info(all.clone(), None)])
            .unwrap_err()
            .field,
        "datasets[0]"
    );
    let no_mf: Vec<String> = all.iter().filter(|c| *c != "m_f").cloned().collect();
    assert_eq!(
        p.check_inputs(&[info(no_mf, Some(engine()))])
            .unwrap_err()
            .column
            .as_deref(),
        Some("m_f")
    );
    let no_nox: Vec<String> = all.iter().filter(|c| *c != "nox").cloned().collect();
    let e = p.check_inputs(&[info(no_nox, Some(engine()))]).unwrap_err();
    assert_eq!(
        (e.field.as_str(), e.column.as_deref()),
        ("params.outputs[0]", Some("nox"))
    );
    let e = explicit(&["q_max"])
        .check_inputs(&[info(all, Some(engine()))])
        .unwrap_err();
    assert_eq!(
        (e.field.as_str(), e.column.as_deref()),
        ("params.candidates[0]", Some("q_max"))
    );
}

#[test]
fn validate_refuses_bad_parameters() {
    let bad = |p: QssParams| p.validate().unwrap_err().field;
    assert_eq!(QssParams::default().validate(), Ok(()));
    assert_eq!(
        bad(QssParams {
            outputs: vec!["co".into()],
            ..QssParams::default()
        }),
        "params.outputs[0]"
    );
    assert_eq!(
        bad(QssParams {
            outputs: vec!["pm".into(), "pm".into()],
            ..QssParams::default()
        }),
        "params.outputs[1]"
    );
    assert_eq!(bad(explicit(&["p_2", "n_e"])), "params.candidates[1]");
    assert_eq!(bad(explicit(&["nox"])), "params.candidates[0]");
    assert_eq!(bad(explicit(&["base_map"])), "params.candidates[0]");
    assert_eq!(bad(explicit(&["p_2", "p_2"])), "params.candidates[1]");
    assert_eq!(bad(explicit(&[" "])), "params.candidates[0]");
    assert_eq!(
        bad(QssParams {
            grid: 1,
            ..QssParams::default()
        }),
        "params.grid"
    );
    assert_eq!(
        bad(QssParams {
            grid: 201,
            ..QssParams::default()
        }),
        "params.grid"
    );
}

/// The VW 1.9 l TDI hot map (ORNL, tests/data): base maps from a coarse sub-grid (every
/// 200 rpm and 10 ft lbf) must predict the held-out points of the fine grid: gamma close to 1,
/// and closer than the nearest base point's value would be (linear beats constant).
#[test]
fn base_maps_of_a_real_engine_map_predict_held_out_points() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/data/diesel_vw19tdi_engine_map_ornl/vw19tdi_hot_map_long.csv"
    );
    let Ok(bytes) = std::fs::read(path) else {
        panic!("shared data missing at {path}");
    };
    let raw = csv::parse(&bytes, DatasetKind::Table).unwrap();
    let keep: Vec<bool> = raw
        .column("within_max_torque")
        .unwrap()
        .iter()
        .map(|&w| w == 1.0)
        .collect();
    let raw = raw.filter_rows(&keep);
    let speed = raw.column("speed_rpm").unwrap();
    let torque = raw.column("torque_ftlbf").unwrap();
    let base: Vec<f64> = speed
        .iter()
        .zip(torque)
        .map(|(&n, &t)| {
            if n % 200.0 == 0.0 && t % 10.0 == 0.0 {
                1.0
            } else {
                0.0
            }
        })
        .collect();
    let t = Table::from_columns(vec![
        ("n_e".into(), speed.to_vec()),
        (
            "m_f".into(),
            raw.column("fuel_g_per_s")
                .unwrap()
                .iter()
                .map(|v| v * 1e-3)
                .collect(),
        ),
        ("base_map".into(), base.clone()),
        (
            "temp_3".into(),
            raw.column("exhaust_temp_degC")
                .unwrap()
                .iter()
                .map(|v| v + 273.15)
                .collect(),
        ),
        (
            "nox".into(),
            raw.column("NOx_g_per_s")
                .unwrap()
                .iter()
                .map(|v| v * 1e-3)
                .collect(),
        ),
    ]);
    // VW 1.9 TDI (ALH): 4 cylinders, 79.5 x 95.5 mm, 1.896 l, r_c 19.5.
    let meta = EngineMeta {
        name: "VW 1.9 TDI".into(),
        displacement: 1.896e-3,
        stroke: 0.0955,
        cylinders: 4,
        compression_ratio: 19.5,
        lower_heating_value: 42.8e6,
        stoich_afr: 14.5,
    };
    let i = DatasetInput {
        id: "vw".into(),
        name: "vw".into(),
        kind: DatasetKind::Static,
        meta: Some(meta),
        table: Arc::new(t),
    };
    let p = QssParams {
        outputs: vec!["nox".into()],
        candidates: Some(vec!["temp_3".into()]),
        grid: 30,
    };
    let (r, d) = ok(&p, &i);
    let held_out: Vec<usize> = (0..d.rows()).filter(|&k| base[k] == 0.0).collect();
    assert!(
        r.points.len() > 150 && held_out.len() > 600,
        "{} base points, {} held out",
        r.points.len(),
        held_out.len()
    );

    // The nearest base point's value, in the same normalised coordinates.
    let (c_m, p_mf) = (d.column("c_m").unwrap(), d.column("p_mf").unwrap());
    let (lo, hi) = (
        [r.grid.c_m[0], r.grid.p_mf[0]],
        [*r.grid.c_m.last().unwrap(), *r.grid.p_mf.last().unwrap()],
    );
    let unit = |c: f64, p: f64| [(c - lo[0]) / (hi[0] - lo[0]), (p - lo[1]) / (hi[1] - lo[1])];
    let nearest = |k: usize| {
        let q = unit(c_m[k], p_mf[k]);
        (0..r.points.len())
            .min_by(|&a, &b| {
                let d = |j: usize| {
                    let u = unit(r.points[j][0], r.points[j][1]);
                    (u[0] - q[0]).powi(2) + (u[1] - q[1]).powi(2)
                };
                d(a).total_cmp(&d(b))
            })
            .unwrap()
    };
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    // The measured values the maps hold: temp_3 as is, NOx scaled to mu_nox.
    let temp_3 = i.table.column("temp_3").unwrap();
    let mu_nox = d.column("mu_nox").unwrap();
    for (column, gamma, actual, tol) in [
        ("temp_3", "gamma_temp_3", temp_3, 0.005),
        ("nox", "gamma_nox", mu_nox, 0.02),
    ] {
        let map = &r.maps.iter().find(|m| m.column == column).unwrap().values;
        let g = d.column(gamma).unwrap();
        let linear = median(held_out.iter().map(|&k| (g[k] - 1.0).abs()).collect());
        let constant = median(
            held_out
                .iter()
                .map(|&k| (actual[k] / map[nearest(k)] - 1.0).abs())
                .collect(),
        );
        assert!(linear < tol, "{column}: median |gamma - 1| = {linear}");
        assert!(
            linear < 0.3 * constant,
            "{column}: linear {linear} vs nearest point {constant}"
        );
    }
}

#[test]
fn params_deserialize_with_defaults_and_refuse_unknown_fields() {
    let p: QssParams = serde_json::from_str("{}").unwrap();
    assert_eq!(p, QssParams::default());
    assert_eq!(
        (p.outputs, p.candidates, p.grid),
        (vec!["nox".to_string(), "pm".to_string()], None, 30)
    );
    let p: QssParams =
        serde_json::from_str(r#"{"outputs": ["pm"], "candidates": ["p_2", "u_soi"]}"#).unwrap();
    assert_eq!(
        p,
        QssParams {
            outputs: vec!["pm".into()],
            ..explicit(&["p_2", "u_soi"])
        }
    );
    let e = serde_json::from_str::<QssParams>(r#"{"output": ["pm"]}"#).unwrap_err();
    assert!(e.to_string().contains("unknown field `output`"), "{e}");
    // Through the job registry, as the server parses a spec.
    let params = serde_json::json!({"candidates": ["p_2"], "grid": 10});
    let spec = JobSpec {
        kind: JobKind::Qss,
        datasets: vec!["ds1".into()],
        params: JobParams::deserialize_for(JobKind::Qss, params).unwrap(),
        seed: 0,
    };
    assert_eq!(spec.validate(), Ok(()));
    let out = job::run(
        &spec,
        &[input(table())],
        &Ctx::new(&Silent, CancelFlag::new()),
    )
    .unwrap();
    assert!(
        matches!(out.result, JobResult::Qss(ref r) if r.grid.c_m.len() == 10 && r.candidates == ["p_2"])
    );
}

#[test]
fn the_result_serialises_with_null_outside_the_hull() {
    let (r, _) = ok(
        &QssParams {
            grid: 3,
            ..explicit(&["p_2"])
        },
        &input(table()),
    );
    let v = serde_json::to_value(&r).unwrap();
    assert_eq!(v["points"][1], serde_json::json!([3.0, 2.4e6]));
    assert_eq!(v["triangles"].as_array().unwrap().len(), 1);
    let p2 = &v["maps"][0];
    assert_eq!(
        (p2["column"].as_str(), p2["base_column"].as_str()),
        (Some("p_2"), Some("u0_p_2"))
    );
    assert!(p2["grid"][2][2].is_null());
    assert_eq!(p2["grid"][0][0], serde_json::json!(1.0e5));
    assert_eq!(v["skipped"], serde_json::json!([]));
}
