//! Property test of `qss`: on any valid static table (positive process variables, a base map
//! that spans an area) every derived value is finite, and base-map rows get gamma = 1.

use std::sync::Arc;

use calib_worker::meta::{DatasetKind, EngineMeta};
use calib_worker::method::{DatasetInput, Method};
use calib_worker::progress::{CancelFlag, Ctx, Silent};
use calib_worker::qss::{Qss, QssParams};
use calib_worker::table::Table;
use proptest::prelude::*;

/// One row: n_e [rpm], m_f [kg/s], base flag, p_2 [Pa], u_soi [deg CA aTDC], phi_b50,
/// dphi_b10_b50 [deg CA], x_bg [-], nox [kg/s], pm [FSN].
type Row = (f64, f64, bool, [f64; 7]);

fn row(base: bool) -> impl Strategy<Value = Row> {
    (
        800.0f64..4500.0,
        1e-4f64..8e-3,
        [
            0.8e5f64..3.5e5,
            -15.0f64..5.0,
            -5.0f64..40.0,
            2.0f64..40.0,
            0.01f64..0.6,
            1e-7f64..1e-3,
            0.0f64..6.0,
        ],
    )
        .prop_map(move |(n, m, v)| (n, m, base, v))
}

/// Three base rows that span a triangle in (n_e, m_f) (speeds and fuel flows in separate
/// bands), more base rows anywhere, and variation rows anywhere (also outside the hull).
fn tables() -> impl Strategy<Value = Table> {
    let corner = |n: std::ops::Range<f64>, m: std::ops::Range<f64>| {
        (n, m, row(true)).prop_map(|(n, m, (_, _, b, v))| (n, m, b, v))
    };
    (
        corner(800.0..1200.0, 1e-4..1e-3),
        corner(3500.0..4500.0, 1e-4..1e-3),
        corner(800.0..1200.0, 5e-3..8e-3),
        proptest::collection::vec(row(true), 0..20),
        proptest::collection::vec(row(false), 0..20),
    )
        .prop_map(|(a, b, c, more, variations)| {
            let rows: Vec<Row> = [a, b, c]
                .into_iter()
                .chain(more)
                .chain(variations)
                .collect();
            let col = |f: &dyn Fn(&Row) -> f64| rows.iter().map(f).collect::<Vec<f64>>();
            let mut t = Table::with_rows(rows.len());
            t.push("n_e", col(&|r| r.0));
            t.push("m_f", col(&|r| r.1));
            t.push("base_map", col(&|r| if r.2 { 1.0 } else { 0.0 }));
            for (k, name) in [
                "p_2",
                "u_soi",
                "phi_b50",
                "dphi_b10_b50",
                "x_bg",
                "nox",
                "pm",
            ]
            .iter()
            .enumerate()
            {
                t.push(*name, col(&|r| r.3[k]));
            }
            t
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn derived_values_are_finite(t in tables()) {
        let base: Vec<bool> = t.column("base_map").unwrap().iter().map(|&b| b == 1.0).collect();
        let input = DatasetInput {
            id: "ds".into(),
            name: "random".into(),
            kind: DatasetKind::Static,
            meta: Some(EngineMeta::heavy_duty()),
            table: Arc::new(t),
        };
        let out = Qss::run(&QssParams::default(), std::slice::from_ref(&input), 0, &Ctx::new(&Silent, CancelFlag::new()))
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        let d = &out.datasets[0].table;
        prop_assert_eq!(d.rows(), input.table.rows());
        for (name, c) in d.columns() {
            prop_assert!(c.iter().all(|v| v.is_finite()), "{} has a non-finite value: {:?}", name, c);
        }
        // Rows at a distinct base point reproduce it (merged duplicates average instead).
        let single = |r: usize| (0..base.len()).filter(|&s| base[s]).all(|s| {
            s == r || (d.column("c_m").unwrap()[s], d.column("p_mf").unwrap()[s])
                != (d.column("c_m").unwrap()[r], d.column("p_mf").unwrap()[r])
        });
        for r in (0..base.len()).filter(|&r| base[r] && single(r)) {
            for g in ["gamma_p_2", "gamma_u_soi", "gamma_nox", "gamma_pm"] {
                let v = d.column(g).unwrap()[r];
                prop_assert!((v - 1.0).abs() < 1e-12, "{} at base row {}: {}", g, r, v);
            }
        }
    }
}
