//! Single-zone cylinder pressure trace over crank angle (compression polytropic, heat release
//! from the Wiebe law).

use super::EngineGeometry;
use super::wiebe::DoubleWiebe;

/// Crank-angle step of the trace [deg CA].
pub const STEP_DEG: f64 = 0.5;
/// The trace starts at this angle, or at the start of combustion if earlier [deg CA aTDC].
const START_DEG: f64 = -40.0;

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
    /// dQ = Q_total dx_b. The step uses the exact polytropic change over the step plus the heat
    /// released in it at the mid-step volume, so a motored trace is exactly polytropic.
    /// `q_total` = m_f H_l [J] (complete combustion). Peaks are refined by a parabola through the
    /// three grid points around the grid maximum, so they move smoothly with the inputs.
    pub fn run(geo: &EngineGeometry, p_ivc: f64, burn: &DoubleWiebe, q_total: f64) -> Self {
        let n = geo.polytropic_exponent;
        let start = START_DEG.min(burn.soc - STEP_DEG);
        let end = (burn.end() + 5.0).clamp(60.0, 180.0);
        let steps = ((end - start) / STEP_DEG).ceil() as usize;
        let mut phi = start;
        let mut v = geo.volume(phi);
        let mut p = p_ivc * (geo.volume(180.0) / v).powf(n);
        let mut x = burn.fraction(phi);
        let mut p_peak = Peak::new(phi, p);
        let mut q_peak = Peak::new(phi, q_total * burn.rate(phi));
        for _ in 0..steps {
            let phi_next = phi + STEP_DEG;
            let v_next = geo.volume(phi_next);
            let x_next = burn.fraction(phi_next);
            let v_mid = geo.volume(phi + 0.5 * STEP_DEG);
            p = p * (v / v_next).powf(n) + (n - 1.0) * q_total * (x_next - x) / v_mid;
            phi = phi_next;
            v = v_next;
            x = x_next;
            p_peak.push(phi, p);
            q_peak.push(phi, q_total * burn.rate(phi));
        }
        let (phi_pmax, p_max) = p_peak.refined();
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
        let burn = DoubleWiebe::new(200.0, 50.0, 0.0); // never burns inside the trace
        let t = PressureTrace::run(&geo, 1.0e5, &burn, 0.0);
        let want = 1.0e5 * 17f64.powf(1.35);
        assert!((t.p_max / want - 1.0).abs() < 1e-4, "{} vs {want}", t.p_max);
        assert!(t.phi_pmax.abs() < 0.05, "{}", t.phi_pmax);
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
