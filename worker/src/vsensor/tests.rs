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
