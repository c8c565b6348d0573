use super::charge::{self, ChargeParams, Signals};
use super::filter::SlopeFilter;
use crate::meta::EngineMeta;
use crate::mvem::EngineParams;
use crate::mvem::cylinder::CylinderParams;
use crate::rng::Rng;

/// Hand-made signals at 100 Hz: constant speed, fresh air and exhaust state; the intake
/// manifold filled by (6.1) with a planted EGR step at 1 s, integrated finely; p_2 with noise.
struct EgrStep {
    p_2: Vec<f64>,
    m_egr: Vec<f64>,
    n: usize,
}

const DT: f64 = 0.01;
const STEP: f64 = 0.012; // kg/s
const M_HFM: f64 = 0.06; // kg/s

fn egr_step(cp: &ChargeParams, meta: &EngineMeta, noise_pa: f64) -> EgrStep {
    let cyl = CylinderParams {
        displacement: meta.displacement,
        cylinders: meta.cylinders,
        stroke: meta.stroke,
        compression_ratio: meta.compression_ratio,
        k_lambda: cp.k_lambda,
        kappa_vol: cp.kappa_vol,
        delays_deg: [0.0; 3],
    };
    let (n_e, t_2, p_3) = (2000.0, 320.0, 1.9e5);
    let m_ei = |p2: f64| {
        cyl.intake_flow(
            cyl.volumetric_efficiency(n_e, p2, p_3),
            n_e,
            p2 / (cp.r_air * t_2),
        )
    };
    // start at the steady pressure without EGR (bisection on m_ei(p2) = M_HFM)
    let (mut lo, mut hi) = (0.5e5, 4e5);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if m_ei(mid) > M_HFM {
            hi = mid
        } else {
            lo = mid
        }
    }
    let mut p2 = 0.5 * (lo + hi);
    let mut rng = Rng::new(11);
    let n = 400;
    let (mut p_out, mut egr) = (Vec::new(), Vec::new());
    let fine = 100;
    for k in 0..n {
        let m_egr = if k as f64 * DT >= 1.0 { STEP } else { 0.0 };
        p_out.push(p2 + noise_pa * rng.normal());
        egr.push(m_egr);
        for _ in 0..fine {
            let dm2 = M_HFM + m_egr - m_ei(p2);
            p2 += dm2 * cp.r_air * t_2 / cp.intake_volume * DT / fine as f64;
        }
    }
    EgrStep {
        p_2: p_out,
        m_egr: egr,
        n,
    }
}

#[test]
fn a_planted_egr_step_is_recovered_with_its_size_within_the_stated_lag() {
    let meta = EngineMeta::light_duty();
    let cp = ChargeParams::of_engine(&EngineParams::light_duty());
    let s = egr_step(&cp, &meta, 30.0);
    let c = |v: f64| vec![v; s.n];
    let (n_e, hfm, t_2, p_3, t_3, lambda) =
        (c(2000.0), c(M_HFM), c(320.0), c(1.9e5), c(800.0), c(1.6));
    let signals = Signals {
        n_e: &n_e,
        m_hfm: &hfm,
        p_2: &s.p_2,
        temp_2: &t_2,
        p_3: &p_3,
        temp_3: &t_3,
        lambda: &lambda,
    };
    let filter = SlopeFilter::of_duration(0.1, DT);
    let est = charge::estimate(&signals, &cp, &meta, filter, DT);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    // before the step: no EGR; after the window: the step's size within 2 %
    assert!(
        mean(&est.m_egr[20..100]).abs() < 0.02 * STEP,
        "{}",
        mean(&est.m_egr[20..100])
    );
    let after = mean(&est.m_egr[112..400]);
    assert!((after / STEP - 1.0).abs() < 0.02, "{after}");
    // once the manifold has settled (its time constant is about 0.12 s), the noise of 30 Pa
    // on p_2 stays small on the EGR estimate
    let sd = (est.m_egr[200..400]
        .iter()
        .map(|v| (v - STEP).powi(2))
        .sum::<f64>()
        / 200.0)
        .sqrt();
    assert!(sd < 0.02 * STEP, "{sd}");
    // lag: 90 % of the step within the filter's settling time (+ one sample for the sampling)
    let first = (100..s.n).find(|&k| est.m_egr[k] > 0.9 * STEP).unwrap();
    let lag = (first - 100) as f64 * DT;
    assert!(lag <= filter.settling_time(DT) + DT, "lag {lag}");
    assert_eq!(s.m_egr[100], STEP);
    // steady composition at the end, by hand: x_exh (6.2), manifold mixing, residual (6.4)
    let x_exh: f64 = (14.5 + 1.0) / (1.6 * 14.5 + 1.0);
    assert!((est.x_exh[399] - x_exh).abs() < 1e-12);
    let x_2 = after * x_exh / (after + M_HFM);
    assert!(
        (est.x_2[399] / x_2 - 1.0).abs() < 0.03,
        "{} vs {x_2}",
        est.x_2[399]
    );
    let v_c = meta.displacement / 6.0 / 16.0;
    let m_rg = 1.9e5 * v_c / (cp.r_exh * 800.0);
    assert!((est.m_rg[399] - m_rg).abs() < 1e-15);
    let m_in = est.m_ei[399] * 120.0 / (6.0 * 2000.0);
    assert!((est.m_e[399] - (m_in + m_rg)).abs() < 1e-3 * m_in);
    let x_bg = (m_in * est.x_2[399] + m_rg * x_exh) / (m_in + m_rg);
    assert!((est.x_bg[399] - x_bg).abs() < 1e-3 * x_bg);
}

#[test]
fn burnt_gas_fraction_by_hand() {
    // lambda = 1: all burnt; lambda = 2, sigma0 14.5: 15.5 / 30
    assert_eq!(charge::burnt_gas_fraction(1.0, 14.5), 1.0);
    assert!((charge::burnt_gas_fraction(2.0, 14.5) - 15.5 / 30.0).abs() < 1e-15);
    assert_eq!(charge::burnt_gas_fraction(0.8, 14.5), 1.0);
}

mod job {
    use std::sync::Arc;

    use super::super::Vsensor;
    use super::super::job::{ErrorFigures, FilterParams, VsensorParams, VsensorResult};
    use crate::combustion::NoiseModel;
    use crate::emission_model::{CorrectionFormula, RawEmissionModelSpec};
    use crate::meta::{DatasetKind, EngineMeta};
    use crate::method::{DatasetInfo, DatasetInput, Method};
    use crate::mvem::EngineParams;
    use crate::progress::{CancelFlag, Ctx, Silent};
    use crate::qss::Qss;
    use crate::qss::{Output, QssParams, QssResult};
    use crate::sr::Sr;
    use crate::sr::SrParams;
    use crate::table::Table;
    use crate::testbench::{Transient, static_set, transient_plan, transient_set};

    fn ctx() -> Ctx<'static> {
        Ctx::new(&Silent, CancelFlag::new())
    }

    fn input(kind: DatasetKind, table: Table) -> DatasetInput {
        DatasetInput {
            id: "d".into(),
            name: "d".into(),
            kind,
            meta: Some(EngineMeta::light_duty()),
            table: Arc::new(table),
        }
    }

    fn qss() -> (QssResult, Table) {
        let table = static_set(
            &EngineParams::light_duty(),
            &NoiseModel::default(),
            7,
            &ctx(),
        )
        .unwrap();
        let p = QssParams {
            outputs: ["nox", "pm", "phi_b50", "phi_b90"]
                .map(String::from)
                .to_vec(),
            ..QssParams::default()
        };
        let out = Qss::run(&p, &[input(DatasetKind::Static, table)], 0, &ctx()).unwrap();
        let r = out.result;
        (r, out.datasets[0].table.clone())
    }

    /// A small sr run on the static set's derived data, or with `structure` the sr refit of
    /// that formula's parameters.
    fn fit(
        derived: &Table,
        target: &str,
        inputs: &[&str],
        structure: Option<&str>,
    ) -> CorrectionFormula {
        let mut p = SrParams::new(target, inputs);
        p.formula = structure.map(str::to_string);
        p.population = 200;
        // The combustion model's searches (five and six inputs) get the larger budget.
        p.generations = if structure.is_none() && inputs.len() >= 5 {
            40
        } else {
            15
        };
        p.max_nodes = if structure.is_none() && inputs.len() >= 5 {
            21
        } else {
            15
        };
        p.train_fraction = 1.0;
        let out = Sr::run(
            &p,
            &[input(DatasetKind::Derived, derived.clone())],
            3,
            &ctx(),
        )
        .unwrap();
        let r = out.result;
        CorrectionFormula::from_sr(&r, 0).unwrap()
    }

    fn simple_model(qss: &QssResult) -> RawEmissionModelSpec {
        let f = CorrectionFormula {
            formula: "gamma_lambda ^ k1".into(),
            inputs: vec!["gamma_lambda".into()],
            parameters: [("k1".to_string(), -2.0)].into(),
            ..Default::default()
        };
        RawEmissionModelSpec::from_qss(qss, None, Some(f)).unwrap()
    }

    fn params(model: RawEmissionModelSpec) -> VsensorParams {
        VsensorParams {
            model,
            combustion_model: None,
            engine: Some("light_duty".into()),
            charge: None,
            filter: FilterParams::default(),
            output_rate_hz: 10.0,
            allow_engine_mismatch: false,
        }
    }

    fn load_step(noise: &NoiseModel) -> Table {
        let p = EngineParams::light_duty();
        let (_, tr) = transient_plan(&p)
            .into_iter()
            .find(|(_, t)| matches!(t, Transient::Load { n, from, .. } if *n == 2250.0 && *from == 0.2))
            .unwrap();
        transient_set(&p, &tr, noise, 5, &ctx()).unwrap()
    }

    fn run(p: &VsensorParams, table: Table) -> VsensorResult {
        let out = Vsensor::run(p, &[input(DatasetKind::Transient, table)], 0, &ctx()).unwrap();
        out.result
    }

    #[test]
    fn the_estimate_follows_the_turbo_lag_pm_peak_better_than_the_quasi_static_one() {
        // NOx: a small sr run; PM: the structure gamma_pm = gamma_lambda^k1 refitted by sr on
        // the static set (an sr search on these inputs picks formulas without lambda, which
        // miss the turbo lag).
        let (qss, derived) = qss();
        let nox = fit(
            &derived,
            "gamma_nox",
            &["gamma_x_bg", "gamma_p_2", "gamma_u_soi", "gamma_m_e"],
            None,
        );
        let pm = fit(
            &derived,
            "gamma_pm",
            &["gamma_lambda"],
            Some("gamma_lambda ^ k1"),
        );
        let spec = RawEmissionModelSpec::from_qss(&qss, Some(nox), Some(pm)).unwrap();
        let p = params(spec);
        p.validate().unwrap();
        let r = run(&p, load_step(&NoiseModel::default()));
        assert_eq!((r.rows, r.decimation), (600, 10));
        assert_eq!(r.t.len(), 60);
        let sig = |n: &str| r.signals.iter().find(|s| s.name == n).unwrap();
        let pm = sig("pm");
        let (e, q) = (
            pm.error.as_ref().unwrap(),
            pm.quasi_static_error.as_ref().unwrap(),
        );
        // Measured: integrated FSN error +3.0 % against -17.7 % quasi-static (ratio 0.17, the
        // issue's floor is 0.5), RMSE 0.51 against 1.12 FSN, R^2 0.80 against 0.07; k1 = -2.41.
        assert!(
            e.integral_relative_error.abs() <= 0.5 * q.integral_relative_error.abs(),
            "integrated PM: estimate {e:?}, quasi-static {q:?}"
        );
        assert!(e.rmse < 0.6 * q.rmse && e.r2 > q.r2 + 0.5, "{e:?} {q:?}");
        // The quasi-static FSN integral error is a net of two errors of opposite sign: the
        // turbo lag (1-2.5 s), where the base map misses most of the peak, and the loaded end
        // (2.5-6 s), where the base map at the 80 % point is too high. The estimate recovers
        // most of the turbo-lag deficit (measured 4.30 FSN s, quasi-static 1.93, estimate 4.40)
        // and a third of the offset at the end (measured 4.01, quasi-static 4.97, estimate 4.31).
        let window = |x: &[f64], from: f64, to: f64| -> f64 {
            let kept = r.t.iter().zip(x).filter(|(t, _)| (from..to).contains(*t));
            kept.map(|(_, v)| v).sum::<f64>() * 0.1
        };
        let (m, est, qs) = (
            pm.measured.as_ref().unwrap(),
            &pm.estimated,
            pm.quasi_static.as_ref().unwrap(),
        );
        let lag = |x: &[f64]| window(x, 1.0, 2.5) - window(m, 1.0, 2.5);
        let end = |x: &[f64]| window(x, 2.5, 6.0) - window(m, 2.5, 6.0);
        assert!(
            lag(qs) < 0.0 && lag(est).abs() < 0.5 * lag(qs).abs(),
            "{} {}",
            lag(est),
            lag(qs)
        );
        assert!(
            end(qs) > 0.0 && end(est).abs() < end(qs),
            "{} {}",
            end(est),
            end(qs)
        );
        // Why the peak is followed: in the turbo lag lambda falls to about 0.67 of its base-map
        // value (0.668), and the static set's boost variations toward ambient at the loaded
        // operating points (the bench throttles below the open VTG's boost) reach further
        // (gamma_lambda 0.57-1.26), so the formula fitted on the static set interpolates there.
        let lambda_map = qss.maps.iter().find(|m| m.column == "lambda").unwrap();
        let model = crate::emission_model::RawEmissionModel::new(p.model.clone()).unwrap();
        let step = load_step(&NoiseModel::default());
        let pred = model.predict(&step, &EngineMeta::light_duty()).unwrap();
        let pm_pred = pred.pm.unwrap();
        let g_lambda = &pm_pred
            .inputs
            .iter()
            .find(|i| i.name == "gamma_lambda")
            .unwrap()
            .values;
        let lag_min = g_lambda[100..250]
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        assert!(
            lambda_map.gamma_min <= lag_min,
            "turbo lag {lag_min}, static {}",
            lambda_map.gamma_min
        );
        // PM as mass (the FSN converted with the exhaust flow): the peak weighs more; measured
        // -6.6 % against -40 % quasi-static.
        let mass = sig("pm_mass");
        let (e, q) = (
            mass.error.as_ref().unwrap(),
            mass.quasi_static_error.as_ref().unwrap(),
        );
        assert_eq!(mass.unit, "kg/s");
        assert!(
            e.integral_relative_error.abs() <= 0.5 * q.integral_relative_error.abs(),
            "{e:?} {q:?}"
        );
        // the charge estimate tracks the bench's (simulated) EGR and charge
        let m_e = sig("m_e").error.clone().unwrap();
        assert!(
            m_e.integral_relative_error.abs() < 0.05 && m_e.r2 > 0.8,
            "m_e {m_e:?}"
        );
        let egr = sig("m_egr").error.clone().unwrap();
        assert!(egr.integral_relative_error.abs() < 0.15, "m_egr {egr:?}");
        let nox = sig("nox").error.clone().unwrap();
        assert!(nox.r2 > 0.5, "nox {nox:?}");
    }

    #[test]
    fn the_charge_composition_columns_by_hand() {
        let zeros = || vec![0.0; 2];
        let charge = super::charge::Charge {
            m_ei: zeros(),
            dm2_dt: zeros(),
            m_egr: vec![0.0, 0.01],
            x_exh: zeros(),
            x_2: zeros(),
            m_rg: zeros(),
            m_e: vec![1e-3, 2e-3],
            x_bg: vec![0.0, 0.5],
        };
        let measured = Table::from_columns(vec![
            ("t".into(), vec![0.0, 0.01]),
            ("x_o2".into(), vec![9.0, 9.0]),
        ]);
        let t = super::super::job::with_estimates(&measured, &charge);
        let col = |c: &str| t.column(c).unwrap().to_vec();
        assert_eq!(col("t"), [0.0, 0.01]);
        assert_eq!(col("x_air"), [1.0, 0.5]);
        assert_eq!(col("x_o2"), [0.2315, 0.2315 * 0.5]);
        assert_eq!(col("m_o2"), [1e-3 * 0.2315, 2e-3 * (0.2315 * 0.5)]);
        assert_eq!(col("m_bg"), [0.0, 1e-3]);
        assert_eq!(col("m_egr"), [0.0, 0.01]);
    }

    #[test]
    fn pm_mass_by_hand() {
        // mvem-anchors 6.5 c: FSN 2 in 197 g/s of exhaust is about 7.6-8 mg/s of soot
        let m = super::super::job::pm_mass_flow(&[2.0, 0.0], &[0.197, 0.197]);
        assert!((7.5e-6..8.2e-6).contains(&m[0]), "{}", m[0]);
        assert_eq!(m[1], 0.0);
    }

    #[test]
    fn error_figures_by_hand() {
        let t = [0.0, 1.0, 2.0];
        let e = ErrorFigures::of(&[1.0, 2.0, 4.0], &[1.0, 2.0, 3.0], &t);
        assert!((e.rmse - (1.0f64 / 3.0).sqrt()).abs() < 1e-15);
        // SST = 2, SSE = 1
        assert!((e.r2 - 0.5).abs() < 1e-15);
        assert_eq!((e.integral_measured, e.integral_estimated), (4.0, 4.5));
        assert!((e.integral_relative_error - 0.125).abs() < 1e-15);
    }

    #[test]
    fn bad_params_and_inputs_are_refused() {
        let (qss, _) = qss();
        let ok = params(simple_model(&qss));
        ok.validate().unwrap();
        let field = |p: VsensorParams| p.validate().unwrap_err().field;
        let mut p = ok.clone();
        p.engine = None;
        assert_eq!(field(p.clone()), "params.engine");
        p.charge = Some(super::ChargeParams::of_engine(&EngineParams::light_duty()));
        p.validate().unwrap();
        p.engine = Some("light_duty".into());
        assert_eq!(field(p.clone()), "params.charge");
        p.engine = None;
        p.charge.as_mut().unwrap().intake_volume = 0.0;
        assert_eq!(field(p.clone()), "params.charge.intake_volume");
        p.charge = Some(super::ChargeParams::of_engine(&EngineParams::light_duty()));
        p.charge.as_mut().unwrap().delays_deg[1] = -1.0;
        assert_eq!(field(p), "params.charge.delays_deg");
        let mut p = ok.clone();
        p.engine = Some("moped".into());
        assert_eq!(field(p), "params.engine");
        let mut p = ok.clone();
        p.filter.window_s = 0.0;
        assert_eq!(field(p), "params.filter.window_s");
        let mut p = ok.clone();
        p.output_rate_hz = 0.0;
        assert_eq!(field(p), "params.output_rate_hz");
        let mut p = ok.clone();
        p.model.pm.as_mut().unwrap().correction.parameters.clear();
        assert_eq!(field(p), "params.model.pm.correction.parameters");
        // a combustion model without burn positions, or with a broken formula
        let mut p = ok.clone();
        p.combustion_model = Some(simple_model(&qss));
        assert_eq!(field(p.clone()), "params.combustion_model");
        let duration = CorrectionFormula {
            formula: "gamma_m_e ^ k1".into(),
            inputs: vec!["gamma_m_e".into()],
            parameters: [("k1".to_string(), -0.5)].into(),
            ..Default::default()
        };
        let burn =
            RawEmissionModelSpec::from_qss_outputs(&qss, vec![(Output::PhiB50, duration)]).unwrap();
        p.combustion_model = Some(burn.clone());
        p.validate().unwrap();
        p.combustion_model
            .as_mut()
            .unwrap()
            .phi_b50
            .as_mut()
            .unwrap()
            .correction
            .parameters
            .clear();
        assert_eq!(
            field(p),
            "params.combustion_model.phi_b50.correction.parameters"
        );
        // inputs: kind, metadata, columns
        let table = load_step(&NoiseModel::none());
        let info = |kind, meta: bool, drop: &str| DatasetInfo {
            id: "d".into(),
            kind,
            columns: table
                .names()
                .iter()
                .filter(|n| *n != drop)
                .cloned()
                .collect(),
            meta: meta.then(EngineMeta::light_duty),
        };
        ok.check_inputs(&[info(DatasetKind::Transient, true, "")])
            .unwrap();
        let e = ok
            .check_inputs(&[info(DatasetKind::Static, true, "")])
            .unwrap_err();
        assert_eq!(e.field, "datasets[0]");
        assert!(
            ok.check_inputs(&[info(DatasetKind::Transient, false, "")])
                .unwrap_err()
                .message
                .contains("metadata")
        );
        for c in ["m_ia", "lambda", "t"] {
            let e = ok
                .check_inputs(&[info(DatasetKind::Transient, true, c)])
                .unwrap_err();
            assert_eq!(e.column.as_deref(), Some(c));
        }
        // the model's estimated inputs need not be measured
        for u in ["x_bg", "x_o2"] {
            let f = CorrectionFormula {
                formula: format!("gamma_{u}"),
                inputs: vec![format!("gamma_{u}")],
                parameters: Default::default(),
                ..Default::default()
            };
            let m = RawEmissionModelSpec::from_qss(&qss, None, Some(f)).unwrap();
            params(m)
                .check_inputs(&[info(DatasetKind::Transient, true, u)])
                .unwrap();
        }
        // an emission model on gamma_phi_b50 needs the measured phi_b50, unless the combustion
        // model provides it; the combustion model needs u_soi
        let on_b50 = CorrectionFormula {
            formula: "gamma_phi_b50".into(),
            inputs: vec!["gamma_phi_b50".into()],
            parameters: Default::default(),
            ..Default::default()
        };
        let mut p = params(RawEmissionModelSpec::from_qss(&qss, None, Some(on_b50)).unwrap());
        let e = p
            .check_inputs(&[info(DatasetKind::Transient, true, "phi_b50")])
            .unwrap_err();
        assert_eq!(e.column.as_deref(), Some("phi_b50"), "{e:?}");
        p.combustion_model = Some(burn);
        p.check_inputs(&[info(DatasetKind::Transient, true, "phi_b50")])
            .unwrap();
        let e = p
            .check_inputs(&[info(DatasetKind::Transient, true, "u_soi")])
            .unwrap_err();
        assert_eq!(e.column.as_deref(), Some("u_soi"));
        // a combustion model on the combustion centre itself needs it measured
        let on_b50 = CorrectionFormula {
            formula: "gamma_phi_b50".into(),
            inputs: vec!["gamma_phi_b50".into()],
            parameters: Default::default(),
            ..Default::default()
        };
        let b50 = p
            .combustion_model
            .as_ref()
            .unwrap()
            .phi_b50
            .clone()
            .unwrap()
            .correction;
        let circular = RawEmissionModelSpec::from_qss_outputs(
            &qss,
            vec![(Output::PhiB50, b50), (Output::PhiB90, on_b50)],
        )
        .unwrap();
        p.combustion_model = Some(circular);
        let e = p
            .check_inputs(&[info(DatasetKind::Transient, true, "phi_b50")])
            .unwrap_err();
        assert_eq!(e.column.as_deref(), Some("phi_b50"), "{e:?}");
        // a time column that does not increase
        let mut cols: Vec<(String, Vec<f64>)> = table
            .columns()
            .map(|(n, c)| (n.to_string(), c.to_vec()))
            .collect();
        cols[0].1[5] = cols[0].1[4];
        let e = Vsensor::run(
            &ok,
            &[input(DatasetKind::Transient, Table::from_columns(cols))],
            0,
            &ctx(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("does not increase"), "{e}");
    }

    /// The combustion model (6.5)-(6.10) by small sr searches on the static set's burn
    /// durations over the inputs of (6.7) and (6.10).
    fn combustion_model(qss: &QssResult, derived: &Table) -> RawEmissionModelSpec {
        let b50 = fit(
            derived,
            "gamma_dphi_soi_b50",
            &["gamma_m_e", "gamma_x_air", "gamma_p_f", "c_m", "p_mf"],
            None,
        );
        let b90 = fit(
            derived,
            "gamma_dphi_soi_b90",
            &[
                "gamma_m_e",
                "gamma_x_air",
                "gamma_p_f",
                "gamma_u_soi",
                "c_m",
                "p_mf",
            ],
            None,
        );
        RawEmissionModelSpec::from_qss_outputs(
            qss,
            vec![(Output::PhiB50, b50), (Output::PhiB90, b90)],
        )
        .unwrap()
    }

    #[test]
    fn the_combustion_model_follows_the_burn_positions_of_the_load_step() {
        let (qss, derived) = qss();
        // NOx on the combustion centre and the charge composition (thesis Fig. 6.4: coupled
        // with the combustion model)
        let nox = fit(
            &derived,
            "gamma_nox",
            &["gamma_x_o2", "gamma_phi_b50", "gamma_p_f"],
            None,
        );
        let spec = RawEmissionModelSpec::from_qss(&qss, Some(nox), None).unwrap();
        let measured_burn = params(spec);
        let mut p = measured_burn.clone();
        p.combustion_model = Some(combustion_model(&qss, &derived));
        p.validate().unwrap();
        let table = load_step(&NoiseModel::default());
        let r = run(&p, table.clone());
        let nox = |r: &VsensorResult| {
            let s = r.signals.iter().find(|s| s.name == "nox").unwrap();
            (
                s.error.clone().unwrap(),
                s.quasi_static_error.clone().unwrap(),
            )
        };
        let (coupled, qs) = nox(&r);
        let (alone, _) = nox(&run(&measured_burn, table.clone()));
        // measured: R^2 0.81 coupled, 0.82 on the measured burn positions, 0.27 quasi-static;
        // integral +21.1 %, +20.6 %, +28.1 %
        assert!(
            coupled.r2 > qs.r2 + 0.4
                && (coupled.r2 - alone.r2).abs() < 0.05
                && coupled.rmse < 0.6 * qs.rmse,
            "coupled {coupled:?}, measured burn {alone:?}, quasi-static {qs:?}"
        );
        let sig = |n: &str| r.signals.iter().find(|s| s.name == n).unwrap();
        for n in ["phi_b50", "phi_b90"] {
            let s = sig(n);
            let (e, q) = (
                s.error.as_ref().unwrap(),
                s.quasi_static_error.as_ref().unwrap(),
            );
            // measured (pole-free search, 200 x 40): phi_b50 RMSE 0.33 against 0.81 deg, R^2
            // 0.84 against 0.03; phi_b90 RMSE 1.03 against 1.90 deg, R^2 0.91 against 0.70
            assert!(
                e.rmse < 0.85 * q.rmse && e.r2 > q.r2 + 0.1,
                "{n}: {e:?} {q:?}"
            );
            assert_eq!(s.unit, "deg CA");
            assert_eq!(s.estimated.len(), r.t.len());
        }
        // without the measured burn positions the job still runs on the combustion model
        let without: Vec<(String, Vec<f64>)> = table
            .columns()
            .filter(|(n, _)| !n.starts_with("phi_") && !n.starts_with("dphi_"))
            .map(|(n, c)| (n.to_string(), c.to_vec()))
            .collect();
        let r2 = run(&p, Table::from_columns(without));
        let s2 = r2.signals.iter().find(|s| s.name == "phi_b50").unwrap();
        assert!(s2.measured.is_none() && s2.error.is_none());
        assert_eq!(s2.estimated, sig("phi_b50").estimated);
    }

    #[test]
    fn the_estimates_are_a_transient_dataset_that_round_trips_through_the_csv_parser() {
        let (qss, _) = qss();
        let p = params(simple_model(&qss));
        let out = Vsensor::run(
            &p,
            &[input(
                DatasetKind::Transient,
                load_step(&NoiseModel::none()),
            )],
            0,
            &ctx(),
        )
        .unwrap();
        let [d] = &out.datasets[..] else {
            panic!("one dataset, got {}", out.datasets.len())
        };
        assert_eq!(
            (d.name.as_str(), d.kind),
            ("d vsensor", DatasetKind::Transient)
        );
        assert_eq!(d.meta, Some(EngineMeta::light_duty()));
        let r = &out.result;
        assert_eq!(d.table.column("t").unwrap(), &r.t[..]);
        let pm = r.signals.iter().find(|s| s.name == "pm").unwrap();
        assert_eq!(d.table.column("pm_est").unwrap(), &pm.estimated[..]);
        assert_eq!(
            d.table.column("pm_qs").unwrap(),
            &pm.quasi_static.clone().unwrap()[..]
        );
        assert_eq!(d.table.column("n_e").unwrap().len(), r.t.len());
        let bytes = crate::csv::write(&d.table);
        assert_eq!(
            crate::csv::parse(&bytes, DatasetKind::Transient).unwrap(),
            d.table
        );
    }
}
