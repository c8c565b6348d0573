//! Tests of the virtual test bench: plan, columns, format, the behaviour the thesis measured.

use super::*;
use crate::progress::{CancelFlag, Silent};

fn ctx() -> Ctx<'static> {
    Ctx::new(&Silent, CancelFlag::new())
}

#[test]
fn static_plan_follows_table_3_2() {
    for p in [EngineParams::light_duty(), EngineParams::heavy_duty()] {
        let plan = static_plan(&p);
        assert!((250..=350).contains(&plan.len()), "{} points", plan.len());
        assert_eq!(plan.iter().filter(|pt| pt.base_map).count(), 110);
        let mut labels: Vec<&str> = plan.iter().map(|pt| pt.label.as_str()).collect();
        labels.sort();
        labels.dedup();
        assert_eq!(labels.len(), plan.len(), "labels must be unique");
        assert!(plan.iter().all(|pt| pt.n >= p.n_min && pt.n <= p.n_max));
    }
    assert_eq!(columns().len(), 45);
}

#[test]
fn light_duty_static_set_is_valid_data_with_the_thesis_correction_factor_spans() {
    let p = EngineParams::light_duty();
    let truth = static_set(&p, &NoiseModel::none(), 1, &ctx()).unwrap();
    let noisy = static_set(&p, &NoiseModel::default(), 1, &ctx()).unwrap();
    // the service's own parser accepts what the bench writes (required columns, physical ranges)
    let parsed = crate::csv::parse(&crate::csv::write(&noisy), DatasetKind::Static).unwrap();
    assert_eq!(parsed.rows(), noisy.rows());
    assert!(
        truth
            .columns()
            .all(|(_, c)| c.iter().all(|v| v.is_finite()))
    );
    // correction factors of the variations against the unvaried operating point (5.2)
    let labels = truth.labels().unwrap();
    let (nox, m_f, fsn) = (
        truth.column("nox").unwrap(),
        truth.column("m_f").unwrap(),
        truth.column("pm").unwrap(),
    );
    let geo = EngineGeometry::from_meta(&p.meta());
    let (mut g_nox, mut g_pm) = (vec![], vec![]);
    for k in 1..=6 {
        let rows: Vec<usize> = (0..truth.rows())
            .filter(|&r| labels[r].starts_with(&format!("P{k}")))
            .collect();
        let pt = StaticPoint {
            boost_offset: 0.0,
            egr_rate: None,
            p_f: None,
            u_soi: None,
            t_cool: None,
            ..static_plan(&p)[rows[0]].clone()
        };
        let base = row(&measure_static(&p, &pt), &geo);
        let names = columns();
        let at = |name: &str| base[names.iter().position(|c| *c == name).unwrap()];
        let (mu0, fsn0) = (at("nox") / at("m_f"), at("pm"));
        for r in rows {
            g_nox.push(nox[r] / m_f[r] / mu0);
            g_pm.push((fsn[r] + 1.0) / (fsn0 + 1.0));
        }
    }
    let span = |g: &[f64]| {
        (
            g.iter().cloned().fold(f64::INFINITY, f64::min),
            g.iter().cloned().fold(0.0, f64::max),
        )
    };
    let (nox_lo, nox_hi) = span(&g_nox);
    let (pm_lo, pm_hi) = span(&g_pm);
    assert!(
        nox_lo < 0.6 && nox_hi > 1.6 && nox_lo > 0.1 && nox_hi < 6.0,
        "NOx factors {nox_lo}..{nox_hi}"
    );
    assert!(
        pm_lo < 0.9 && pm_hi > 1.8 && pm_hi < 10.0,
        "PM factors {pm_lo}..{pm_hi}"
    );
}

#[test]
fn load_step_shows_smoke_up_and_nox_down_in_the_turbo_lag() {
    let p = EngineParams::light_duty();
    let plan = transient_plan(&p);
    let table = transient_set(&p, &plan[0].1, &NoiseModel::none(), 3, &ctx()).unwrap();
    assert_eq!(table.rows(), 600);
    let (t, nox, m_f, fsn, p2) = (
        table.column("t").unwrap(),
        table.column("nox").unwrap(),
        table.column("m_f").unwrap(),
        table.column("pm").unwrap(),
        table.column("p_2").unwrap(),
    );
    assert!((t[1] - t[0] - 0.01).abs() < 1e-12);
    let end = table.rows() - 1;
    let lag = (100..200)
        .max_by(|&a, &b| fsn[a].total_cmp(&fsn[b]))
        .unwrap();
    assert!(
        fsn[lag] > 2.5 * fsn[end],
        "no smoke peak: {} vs {}",
        fsn[lag],
        fsn[end]
    );
    assert!(
        nox[lag] / m_f[lag] < 0.8 * nox[end] / m_f[end],
        "EI NOx in the lag not below quasi-static"
    );
    assert!(p2[lag] < 0.8 * p2[end]);
    // the same seed gives the same noisy set
    let a = transient_set(&p, &plan[3].1, &NoiseModel::default(), 9, &ctx()).unwrap();
    let b = transient_set(&p, &plan[3].1, &NoiseModel::default(), 9, &ctx()).unwrap();
    assert_eq!(a, b);
    crate::csv::parse(&crate::csv::write(&a), DatasetKind::Transient).unwrap();
}

#[test]
fn egr_step_roughly_halves_nox() {
    let p = EngineParams::light_duty();
    let plan = transient_plan(&p);
    let (_, egr) = plan.iter().find(|(n, _)| n.starts_with("EGR")).unwrap();
    let table = transient_set(&p, egr, &NoiseModel::none(), 3, &ctx()).unwrap();
    let (nox, m_f) = (table.column("nox").unwrap(), table.column("m_f").unwrap());
    let (m_egr, m_ia) = (
        table.column("m_egr").unwrap(),
        table.column("m_ia").unwrap(),
    );
    let rate = m_egr[590] / (m_egr[590] + m_ia[590]);
    assert!(
        m_egr[90] < 1e-6 && rate > 0.07 && rate < 0.2,
        "EGR rate after the step {rate}"
    );
    let before = nox[90] / m_f[90];
    let after = nox[590] / m_f[590];
    assert!(
        after < 0.7 * before && after > 0.25 * before,
        "NOx {before} -> {after} at EGR {rate}"
    );
}

#[test]
fn testbench_params_are_checked() {
    let ok = TestbenchParams::default();
    ok.validate().unwrap();
    let bad = TestbenchParams {
        engines: vec!["light_duty".into(), "v8".into()],
        ..ok.clone()
    };
    assert_eq!(bad.validate().unwrap_err().field, "params.engines[1]");
    let none = TestbenchParams {
        engines: vec![],
        ..ok.clone()
    };
    assert_eq!(none.validate().unwrap_err().field, "params.engines");
    let nothing = TestbenchParams {
        static_set: false,
        transients: false,
        ..ok
    };
    assert_eq!(nothing.validate().unwrap_err().field, "params.transients");
}

#[test]
fn heavy_duty_static_set_is_valid_data() {
    let p = EngineParams::heavy_duty();
    let t = static_set(&p, &NoiseModel::default(), 2, &ctx()).unwrap();
    assert_eq!(t.rows(), static_plan(&p).len());
    let parsed = crate::csv::parse(&crate::csv::write(&t), DatasetKind::Static).unwrap();
    assert_eq!(
        parsed
            .column("base_map")
            .unwrap()
            .iter()
            .filter(|&&b| b == 1.0)
            .count(),
        110
    );
    let boost = t.column("p_2").unwrap().iter().cloned().fold(0.0, f64::max);
    assert!(boost > 2.4e5 && boost < 3.3e5, "max boost {boost}");
}
