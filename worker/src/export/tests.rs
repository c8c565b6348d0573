use std::process::Command;
use std::sync::Arc;

use super::grid::{MAX_AXIS_POINTS, fuel_flow};
use super::*;
use crate::combustion::NoiseModel;
use crate::emission_model::tests::formula;
use crate::emission_model::{RawEmissionModel, RawEmissionModelSpec};
use crate::meta::{DatasetKind, EngineMeta};
use crate::method::{DatasetInput, Method};
use crate::mvem::EngineParams;
use crate::progress::{CancelFlag, Ctx, Silent};
use crate::qss::{Qss, QssParams, QssResult, operating_point};
use crate::table::Table;
use crate::testbench::static_set;

fn ctx() -> Ctx<'static> {
    Ctx::new(&Silent, CancelFlag::new())
}

/// The light-duty static set (no noise) and its qss result.
fn qss_of() -> (Table, QssResult) {
    let table = static_set(&EngineParams::light_duty(), &NoiseModel::none(), 7, &ctx()).unwrap();
    let input = DatasetInput {
        id: "static".into(),
        name: "static".into(),
        kind: DatasetKind::Static,
        meta: Some(EngineMeta::light_duty()),
        table: Arc::new(table.clone()),
    };
    let out = Qss::run(&QssParams::default(), &[input], 0, &ctx()).unwrap();
    (table, out.result)
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1.0)
}

#[test]
fn injected_fuel_converts_by_hand() {
    let meta = EngineMeta::light_duty();
    // 2000 rpm, 6 cylinders (light duty): 1000 cycles/min per cylinder = 16.667 /s; 30 mg each
    // -> 6 * 16.667 * 30e-6 kg/s = 3.0e-3 kg/s.
    assert_eq!(meta.cylinders, 6);
    assert!(close(fuel_flow(30.0, 2000.0, &meta), 3.0e-3, 1e-12));
}

#[test]
fn dcm_of_the_engine_grid_reads_back_to_the_services_interpolation() {
    let (_, qss) = qss_of();
    let meta = EngineMeta::light_duty();
    let grid = resample(&qss, &meta, Axes::Engine, None, None).unwrap();
    // default axes: round values, at most 16, covering the base-map points' range
    let (n, q) = (&grid.x.values, &grid.y.values);
    assert!(n.len() <= 16 && q.len() <= 16 && n.len() >= 5 && q.len() >= 5);
    let (lo, hi) = crate::qss::BaseMapMesh::from_stored(qss.points.clone(), &qss.triangles)
        .unwrap()
        .bounds();
    assert!(n[0] <= 30.0 * lo[0] / meta.stroke && *n.last().unwrap() >= 30.0 * hi[0] / meta.stroke);
    assert!(n.iter().all(|v| (v / 10.0).fract() == 0.0), "{n:?}");
    let text = dcm::write(&grid, "qss job test");
    assert!(text.contains("KONSERVIERUNG_FORMAT 2.0"));
    let maps = dcm::read(&text).unwrap();
    assert_eq!(maps.len(), qss.maps.len());
    let mut some_outside = false;
    for (k, m) in maps.iter().zip(&qss.maps) {
        assert_eq!(k.units[0].as_deref(), Some("rpm"));
        assert_eq!(k.units[1].as_deref(), Some("mg/stroke"));
        assert_eq!(&k.x, n);
        assert_eq!(&k.y, q);
        let base = qss.base_map(&m.column).unwrap().unwrap();
        for (j, &qj) in q.iter().enumerate() {
            for (i, &ni) in n.iter().enumerate() {
                // the service's own interpolation at the grid point, from (n_e, m_f) (5.1), (5.2)
                let m_f = qj * 1e-6 * f64::from(meta.cylinders) * ni / 120.0;
                let [c, p] = operating_point(ni, m_f, &meta);
                let want = base.eval(c, p) - m.shift;
                assert!(
                    close(k.values[j][i], want, 1e-9),
                    "{} at ({ni}, {qj})",
                    m.column
                );
                some_outside |= !grid.inside[j][i];
            }
        }
    }
    assert!(
        some_outside,
        "a rectangular grid over a hull has corners outside it"
    );
    let u_soi = maps.iter().find(|k| k.name == "u_soi_0").unwrap();
    assert_eq!(u_soi.units[2].as_deref(), Some("degCA"));
    let nox = maps.iter().find(|k| k.name == "mu_nox0").unwrap();
    assert_eq!(nox.units[2].as_deref(), Some("kg/kg"));
}

#[test]
fn a_grid_through_a_base_map_point_gives_its_value_and_outside_the_hull_a_clamped_one() {
    let (table, qss) = qss_of();
    let meta = EngineMeta::light_duty();
    let (n_e, m_f, base) = (
        table.column("n_e").unwrap(),
        table.column("m_f").unwrap(),
        table.column("base_map").unwrap(),
    );
    let r = base.iter().position(|&b| b == 1.0).unwrap();
    let q = m_f[r] * 120.0 / (n_e[r] * f64::from(meta.cylinders)) * 1e6;
    let far = [n_e[r] * 0.1, n_e[r], n_e[r] * 10.0];
    let grid = resample(
        &qss,
        &meta,
        Axes::Engine,
        Some(far.to_vec()),
        Some(vec![q, q * 50.0]),
    )
    .unwrap();
    let [c, p] = operating_point(n_e[r], m_f[r], &meta);
    let k = qss
        .points
        .iter()
        .position(|pt| close(pt[0], c, 1e-9) && close(pt[1], p, 1e-9))
        .expect("the row is a base-map point");
    let p2 = qss.maps.iter().position(|m| m.column == "p_2").unwrap();
    assert!(close(
        grid.maps[p2].values[0][1],
        qss.maps[p2].values[k],
        1e-9
    ));
    // 10x the speed and 50x the fuel are far outside: clamped into the range of the values
    assert!(!grid.inside[1][2] && !grid.inside[0][0]);
    let v = &qss.maps[p2].values;
    let (lo, hi) = (
        v.iter().copied().fold(f64::INFINITY, f64::min),
        v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    );
    for row in &grid.maps[p2].values {
        assert!(row.iter().all(|&x| x.is_finite() && x >= lo && x <= hi));
    }
}

#[test]
fn the_scaled_grid_defaults_to_the_qss_plotting_grid_and_agrees_inside_the_hull() {
    let (_, qss) = qss_of();
    let grid = resample(&qss, &EngineMeta::light_duty(), Axes::Scaled, None, None).unwrap();
    assert_eq!(grid.x.values, qss.grid.c_m);
    assert_eq!(grid.y.values, qss.grid.p_mf);
    for (m, s) in grid.maps.iter().zip(&qss.maps) {
        for (j, row) in s.grid.iter().enumerate() {
            for (i, cell) in row.iter().enumerate() {
                match cell {
                    Some(v) => assert!(close(m.values[j][i], v - s.shift, 1e-9)),
                    None => assert!(!grid.inside[j][i]),
                }
            }
        }
    }
}

#[test]
fn the_csv_round_trips_through_the_services_parser() {
    let (_, qss) = qss_of();
    let grid = resample(&qss, &EngineMeta::light_duty(), Axes::Engine, None, None).unwrap();
    let table = grid.table();
    assert_eq!(table.rows(), grid.x.values.len() * grid.y.values.len());
    let names = table.names();
    assert_eq!(&names[..5], ["n_e", "q_inj", "c_m", "p_mf", "inside"]);
    let back = crate::csv::parse(&crate::csv::write(&table), DatasetKind::Table).unwrap();
    assert_eq!(back, table);
}

#[test]
fn bad_axes_are_refused_naming_the_axis() {
    let (_, qss) = qss_of();
    let meta = EngineMeta::light_duty();
    type Case = (Axes, Vec<f64>, Vec<f64>, &'static str, &'static str);
    let cases: Vec<Case> = vec![
        (Axes::Engine, vec![1000.0], vec![10.0, 20.0], "n_e", "2 to"),
        (
            Axes::Engine,
            vec![0.0; MAX_AXIS_POINTS + 1],
            vec![10.0, 20.0],
            "n_e",
            "2 to",
        ),
        (
            Axes::Engine,
            vec![1000.0, f64::NAN],
            vec![10.0, 20.0],
            "n_e",
            "finite",
        ),
        (
            Axes::Engine,
            vec![0.0, 1000.0],
            vec![10.0, 20.0],
            "n_e",
            "positive",
        ),
        (
            Axes::Engine,
            vec![1000.0, 2000.0],
            vec![-1.0, 20.0],
            "q_inj",
            "non-negative",
        ),
        (
            Axes::Engine,
            vec![2000.0, 1000.0],
            vec![10.0, 20.0],
            "n_e",
            "increase",
        ),
        (
            Axes::Scaled,
            vec![5.0, 6.0],
            vec![2e5, 2e5],
            "p_mf",
            "increase",
        ),
    ];
    for (axes, x, y, field, words) in cases {
        let e = resample(&qss, &meta, axes, Some(x), Some(y)).unwrap_err();
        assert_eq!(e.field, field, "{e}");
        assert!(e.message.contains(words), "{e}");
    }
}

#[test]
fn the_dcm_reader_refuses_what_it_cannot_read_with_the_line() {
    let ok = "KONSERVIERUNG_FORMAT 2.0\nKENNFELD a 2 1\n ST/X 1 2\n ST/Y 5\n WERT 3 4\nEND\n";
    let m = dcm::read(ok).unwrap();
    assert_eq!(m[0].values, vec![vec![3.0, 4.0]]);
    // other block kinds are skipped
    let other = "KONSERVIERUNG_FORMAT 2.0\nFESTWERT b\n WERT 1\nEND\n";
    assert!(dcm::read(other).unwrap().is_empty());
    let cases = [
        ("KENNFELD a 2 1\nEND\n", 1, "KONSERVIERUNG_FORMAT"),
        ("* only a comment\n", 1, "not a DCM file"),
        (
            "KONSERVIERUNG_FORMAT 2.0\nKENNFELD a\nEND\n",
            2,
            "two sizes",
        ),
        (
            "KONSERVIERUNG_FORMAT 2.0\nKENNFELD a 2 1\n ST/X 1 x\nEND\n",
            3,
            "`x` is not",
        ),
        (
            "KONSERVIERUNG_FORMAT 2.0\nKENNFELD a 2 1\n WERT 1 2\nEND\n",
            3,
            "WERT before",
        ),
        (
            "KONSERVIERUNG_FORMAT 2.0\nKENNFELD a 2 1\n ST/X 1 2\n",
            3,
            "no END",
        ),
        (
            "KONSERVIERUNG_FORMAT 2.0\nKENNFELD a 3 1\n ST/X 1 2\n ST/Y 5\n WERT 3 4\nEND\n",
            2,
            "declares 3 x 1",
        ),
    ];
    for (text, line, words) in cases {
        let e = dcm::read(text).unwrap_err();
        assert_eq!(e.line, line, "{e}");
        assert!(e.to_string().contains(words), "{e}");
    }
}

/// The static set with rows far outside the base maps' hull appended (n_e and m_f scaled).
fn with_outside_rows(table: &Table) -> Table {
    let rows = table.rows();
    let mut out = Table::with_rows(rows + 3);
    for (name, col) in table.columns() {
        let mut c = col.to_vec();
        for (k, f) in [(0, 0.3), (rows / 2, 2.5), (rows - 1, 1.7)] {
            let scale = match name {
                "n_e" => f,
                "m_f" => f * f,
                _ => 1.0,
            };
            c.push(col[k] * scale);
        }
        out.push(name, c);
    }
    out
}

#[test]
fn the_generated_c_compiled_by_cc_matches_the_services_predictions() {
    let (table, qss) = qss_of();
    let meta = EngineMeta::light_duty();
    // protected division, log and power, a crank-angle position (shift), c_m and p_mf
    let nox = formula(
        "k1 * gamma_p_2 ^ k2 * gamma_u_soi / (gamma_lambda - k3) + log(gamma_p_2) * c_m / p_mf",
        &["gamma_p_2", "gamma_u_soi", "gamma_lambda", "c_m", "p_mf"],
        &[1.1, 0.7, 0.2],
    );
    let pm = formula(
        "k1 / gamma_lambda + sqrt(c_m) * k2 + exp(k3 * gamma_u_soi)",
        &["gamma_lambda", "c_m", "gamma_u_soi"],
        &[0.9, 0.01, -0.3],
    );
    let model =
        RawEmissionModel::new(RawEmissionModelSpec::from_qss(&qss, Some(nox), Some(pm)).unwrap())
            .unwrap();
    let data = with_outside_rows(&table);
    let want = model.predict(&data, &meta).unwrap();
    let inputs = model.required_columns();
    let cols: Vec<&[f64]> = inputs.iter().map(|c| data.column(c).unwrap()).collect();
    let source = model_c(&model, &meta, "test model");
    if !Command::new("cc")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
    {
        println!("SKIP: no system `cc` to compile the generated C");
        return;
    }
    let dir = std::env::temp_dir().join(format!("calib_model_c_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut main = String::from("#include <stdio.h>\n");
    main.push_str(&source);
    main.push_str(&format!(
        "static const double rows[{}][CALIB_MODEL_N_IN] = {{\n",
        data.rows()
    ));
    for r in 0..data.rows() {
        let row: Vec<String> = cols.iter().map(|c| format!("{:e}", c[r])).collect();
        main.push_str(&format!("  {{{}}},\n", row.join(", ")));
    }
    main.push_str(&format!(
        "}};\nint main(void) {{\n  int r, k;\n  double out[CALIB_MODEL_N_OUT];\n  double stopped[CALIB_MODEL_N_IN] = {{0}};\n  /* a non-positive speed: status 1, outputs NaN */\n  if (calib_model(stopped, out) != 1 || out[0] == out[0]) return 3;\n  for (r = 0; r < {}; r++) {{\n    if (calib_model(rows[r], out)) return 2;\n    for (k = 0; k < CALIB_MODEL_N_OUT; k++) printf(\"%.17g%c\", out[k], k + 1 < CALIB_MODEL_N_OUT ? ' ' : '\\n');\n  }}\n  return 0;\n}}\n",
        data.rows()
    ));
    let (src, bin) = (dir.join("model.c"), dir.join("model"));
    std::fs::write(&src, &main).unwrap();
    let cc = Command::new("cc")
        .args(["-std=c99", "-O2", "-Wall", "-pedantic", "-o"])
        .arg(&bin)
        .arg(&src)
        .arg("-lm")
        .output()
        .unwrap();
    assert!(
        cc.status.success(),
        "cc refused the generated C:\n{}",
        String::from_utf8_lossy(&cc.stderr)
    );
    let out = Command::new(&bin).output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), data.rows());
    let (n, p) = (want.nox.unwrap().estimate, want.pm.unwrap().estimate);
    for (r, line) in lines.iter().enumerate() {
        let v: Vec<f64> = line.split(' ').map(|x| x.parse().unwrap()).collect();
        assert!(close(v[0], n[r], 1e-9), "row {r}: nox {} vs {}", v[0], n[r]);
        assert!(close(v[1], p[r], 1e-9), "row {r}: pm {} vs {}", v[1], p[r]);
    }
    // the appended rows lie outside the hull: the boundary rule was exercised
    let mesh = model.mesh();
    let outside = want
        .c_m
        .iter()
        .zip(&want.p_mf)
        .filter(|(c, p)| !mesh.locate(**c, **p).inside)
        .count();
    assert!(outside >= 2, "{outside}");
    let _ = std::fs::remove_dir_all(&dir);
}
