//! Single-zone cylinder pressure trace over crank angle (compression polytropic, heat release
//! from the Wiebe law).

use super::EngineGeometry;
use super::wiebe::DoubleWiebe;

/// Crank-angle step of the trace [deg CA].
pub const STEP_DEG: f64 = 0.5;

/// Temperature [K] and pressure [Pa] at crank angle `phi` [deg CA aTDC] by polytropic
/// compression from the IVC state. IVC is taken at BDC, so at TDC this is the state of
/// mvem-anchors 6.1: T = T_2 r_c^(n_c - 1), p = p_2 r_c^n_c.
pub fn compressed_state(geo: &EngineGeometry, temp_ivc: f64, p_ivc: f64, phi: f64) -> (f64, f64) {
    let ratio = geo.volume(180.0) / geo.volume(phi);
    let n = geo.polytropic_exponent;
    (temp_ivc * ratio.powf(n - 1.0), p_ivc * ratio.powf(n))
}

/// Peak pressure and peak heat release rate of a single-zone trace.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureTrace {
    /// Peak cylinder pressure [Pa] and its location [deg CA aTDC].
    pub p_max: f64,
    pub phi_pmax: f64,
    /// Maximum heat release rate [J/deg CA] and its location [deg CA aTDC].
    pub q_max: f64,
    pub phi_qmax: f64,
}

impl PressureTrace {
    /// Integrates dp = (n - 1)/V dQ - n p dV/V over crank angle, with n the polytropic exponent
    /// (wall losses lumped into it, as in a one-zone heat release analysis read backwards) and
    /// dQ = Q_total dx_b, `q_total` = m_f H_l [J] (complete combustion). Before the start of
    /// combustion the trace is the polytropic compression itself, so the integration runs on a
    /// [`STEP_DEG`] grid anchored at phi_SOC; the motored TDC pressure competes for the peak
    /// when combustion starts after TDC. It stops at the first falling pressure after
    /// max(phi_B50, TDC): both Wiebe rates peak before phi_B50 and fall after it while the volume
    /// grows, so the pressure cannot rise again (a test checks this against integrating to
    /// phi_B95 over the operating range). A step is the exact polytropic change plus the heat
    /// released in the step at the mid-step volume, so a motored trace is exactly polytropic.
    /// Peaks are refined by a parabola through the three grid points around the grid maximum.
    pub fn run(geo: &EngineGeometry, p_ivc: f64, burn: &DoubleWiebe, q_total: f64) -> Self {
        Self::run_with_points(
            geo,
            p_ivc,
            burn,
            q_total,
            burn.angle_at(0.5),
            burn.angle_at(0.95),
        )
    }

    /// [`Self::run`] with phi_B50 and phi_B95 of `burn` already known [deg CA aTDC].
    pub fn run_with_points(
        geo: &EngineGeometry,
        p_ivc: f64,
        burn: &DoubleWiebe,
        q_total: f64,
        phi_b50: f64,
        phi_b95: f64,
    ) -> Self {
        Self::integrate(geo, p_ivc, burn, q_total, Some(phi_b50), phi_b95)
    }

    /// The trace with the early stop of [`Self::run`] after `phi_b50`, or without it (`None`) up
    /// to phi_B95 + 1 deg CA (at least 5 deg CA aTDC).
    fn integrate(
        geo: &EngineGeometry,
        p_ivc: f64,
        burn: &DoubleWiebe,
        q_total: f64,
        phi_b50: Option<f64>,
        phi_b95: f64,
    ) -> Self {
        let n = geo.polytropic_exponent;
        let v_bdc = geo.volume(180.0);
        let start = burn.soc;
        let stop_after = phi_b50.map(|b| b.max(0.0) + STEP_DEG);
        let end = phi_b95.max(5.0) + 2.0 * STEP_DEG;
        let steps = ((end - start) / STEP_DEG).ceil() as usize;
        let mut ln_v = geo.volume(start).ln();
        let mut p = p_ivc * (n * (v_bdc.ln() - ln_v)).exp();
        let mut x = 0.0;
        let mut p_peak = Peak::new(start, p);
        let mut q_peak = Peak::new(start, 0.0);
        // sin/cos advanced by half steps with the rotation recurrence (error ~1e-16 per step).
        let (mut sin, mut cos) = start.to_radians().sin_cos();
        let (sin_h, cos_h) = (0.5 * STEP_DEG).to_radians().sin_cos();
        let mut half_step = || {
            (sin, cos) = (sin * cos_h + cos * sin_h, cos * cos_h - sin * sin_h);
            geo.volume_at(sin, cos)
        };
        for k in 1..=steps {
            let phi = start + k as f64 * STEP_DEG;
            let v_mid = half_step();
            let ln_v_next = half_step().ln();
            let (x_next, rate) = burn.fraction_and_rate(phi);
            let p_next =
                p * (n * (ln_v - ln_v_next)).exp() + (n - 1.0) * q_total * (x_next - x) / v_mid;
            let falling = p_next < p;
            (p, ln_v, x) = (p_next, ln_v_next, x_next);
            p_peak.push(phi, p);
            q_peak.push(phi, q_total * rate);
            if falling && stop_after.is_some_and(|a| phi >= a) {
                break;
            }
        }
        let (mut phi_pmax, mut p_max) = p_peak.refined();
        let p_tdc = p_ivc * (v_bdc / geo.clearance_volume()).powf(n);
        if start > 0.0 && p_tdc > p_max {
            (phi_pmax, p_max) = (0.0, p_tdc);
        }
        let (phi_qmax, q_max) = q_peak.refined();
        PressureTrace {
            p_max,
            phi_pmax,
            q_max,
            phi_qmax,
        }
    }
}

/// Running maximum of a sampled curve with its two neighbours, for a parabolic refinement.
struct Peak {
    prev: f64,
    best: (f64, f64),
    before: f64,
    after: Option<f64>,
}

impl Peak {
    fn new(phi: f64, y: f64) -> Self {
        Peak {
            prev: y,
            best: (phi, y),
            before: y,
            after: None,
        }
    }

    fn push(&mut self, phi: f64, y: f64) {
        if y > self.best.1 {
            self.before = self.prev;
            self.best = (phi, y);
            self.after = None;
        } else if self.after.is_none() {
            self.after = Some(y);
        }
        self.prev = y;
    }

    /// Vertex of the parabola through (phi - h, before), (phi, best), (phi + h, after); the grid
    /// point itself at the ends of the range.
    fn refined(&self) -> (f64, f64) {
        let (phi, y0) = self.best;
        let Some(y1) = self.after else {
            return (phi, y0);
        };
        let ym = self.before;
        let curv = ym - 2.0 * y0 + y1;
        if curv >= 0.0 {
            return (phi, y0);
        }
        let s = 0.5 * (ym - y1) / curv;
        (phi + s * STEP_DEG, y0 - 0.25 * (ym - y1) * s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motored_trace_peaks_at_tdc_with_the_polytropic_pressure() {
        let geo = EngineGeometry::light_duty();
        let want = 1.0e5 * 17f64.powf(1.35);
        // Integrated through TDC (start at -30.3) and the analytic candidate (start after TDC).
        for soc in [-30.3, 10.0] {
            let burn = DoubleWiebe::new(soc, 50.0, 0.0);
            let t = PressureTrace::run(&geo, 1.0e5, &burn, 0.0);
            assert!(
                (t.p_max / want - 1.0).abs() < 1e-4,
                "{soc}: {} vs {want}",
                t.p_max
            );
            assert!(t.phi_pmax.abs() < 0.05, "{soc}: {}", t.phi_pmax);
        }
    }

    #[test]
    fn constant_volume_heat_release_near_tdc_matches_the_first_law() {
        // A very short burn at TDC: dp = (n - 1) Q / V_c on top of the motored pressure.
        let geo = EngineGeometry::light_duty();
        let q = 1000.0;
        let burn = DoubleWiebe::new(-0.5, 1.0, 0.0);
        let t = PressureTrace::run(&geo, 1.0e5, &burn, q);
        let want = 1.0e5 * 17f64.powf(1.35) + 0.35 * q / geo.clearance_volume();
        assert!((t.p_max / want - 1.0).abs() < 0.01, "{} vs {want}", t.p_max);
    }

    #[test]
    fn early_stop_finds_the_same_peaks_as_the_full_trace() {
        for geo in [EngineGeometry::light_duty(), EngineGeometry::heavy_duty()] {
            for soc in [-25.0, -12.0, -4.0, -0.3, 0.0, 0.4, 3.0, 9.0, 18.0] {
                for dphi in [12.0, 30.0, 55.0, 90.0, 140.0] {
                    for beta in [0.0, 0.08, 0.2] {
                        for q in [50.0, 800.0, 2500.0, 7000.0] {
                            let burn = DoubleWiebe::new(soc, dphi, beta);
                            let a = PressureTrace::run(&geo, 1.5e5, &burn, q);
                            let b95 = burn.angle_at(0.95);
                            let b = PressureTrace::integrate(&geo, 1.5e5, &burn, q, None, b95);
                            assert_eq!(a, b, "soc {soc} dphi {dphi} beta {beta} q {q}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn parabolic_peak_of_a_sampled_parabola_is_exact() {
        let mut pk = Peak::new(-2.0, -(-2.0f64 - 0.3).powi(2));
        for i in -3..8 {
            let phi = i as f64 * STEP_DEG;
            pk.push(phi, 5.0 - (phi - 0.3).powi(2));
        }
        let (phi, y) = pk.refined();
        assert!(
            (phi - 0.3).abs() < 1e-12 && (y - 5.0).abs() < 1e-12,
            "{phi} {y}"
        );
    }
}
