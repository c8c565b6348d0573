//! Cylinder mass flow, residual gas and composition (thesis 7.1.2, eqs. 7.18-7.28).

use serde::{Deserialize, Serialize};

use super::ad::Real;
use super::smooth::{ramp, smin};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CylinderParams {
    /// Displaced volume V_d [m^3], cylinders n_cyl, stroke S [m], compression ratio r_c [-].
    pub displacement: f64,
    pub cylinders: u32,
    pub stroke: f64,
    pub compression_ratio: f64,
    /// Volumetric efficiency k_lambda,0..2 [-, s/m, s^2/m^2] (7.19).
    pub k_lambda: [f64; 3],
    /// Polytropic exponent of (7.19) [-].
    pub kappa_vol: f64,
    /// Exhaust-to-induction, induction-to-combustion, combustion-to-exhaust delays [deg CA]
    /// (213, 255, 251 in the thesis).
    pub delays_deg: [f64; 3],
}

impl CylinderParams {
    /// Mean piston speed c_m = 2 S n / 60 [m/s] for speed `n` [rpm].
    pub fn mean_piston_speed(&self, n: f64) -> f64 {
        2.0 * self.stroke * n / 60.0
    }

    /// Clearance (TDC) volume of one cylinder V_c [m^3].
    pub fn clearance_volume(&self) -> f64 {
        self.displacement / self.cylinders as f64 / (self.compression_ratio - 1.0)
    }

    /// Crank-angle delay `deg` converted to time at `n` [rpm]: deg / (6 n) [s].
    pub fn delay_time(deg: f64, n: f64) -> f64 {
        deg / (6.0 * n.max(1.0))
    }

    /// Volumetric efficiency lambda_l (7.19), floored smoothly at 0 (for p_3/p_2 beyond
    /// r_c^kappa the printed formula turns negative, which would pump gas backwards).
    pub fn volumetric_efficiency<T: Real>(&self, n: f64, p_2: T, p_3: T) -> T {
        let c = self.mean_piston_speed(n);
        let k = &self.k_lambda;
        let r_c = self.compression_ratio;
        let geo = (p_3 / p_2).powf(1.0 / self.kappa_vol).rsub(r_c) / (r_c - 1.0);
        ramp(geo, 0.02) * (k[0] + k[1] * c + k[2] * c * c)
    }

    /// Mass flow into the cylinders (7.18) [kg/s] at intake density `rho_2` [kg/m^3].
    pub fn intake_flow<T: Real>(&self, lambda_l: T, n: f64, rho_2: T) -> T {
        let w = n * std::f64::consts::PI / 30.0;
        lambda_l * self.displacement * w * rho_2 / (4.0 * std::f64::consts::PI)
    }

    /// h_cyl = 4 pi / (n_cyl w_e) [s] (7.24): turns a flow [kg/s] into a mass per cylinder and cycle.
    pub fn h_cyl(&self, n: f64) -> f64 {
        120.0 / (self.cylinders as f64 * n.max(1.0))
    }
}

/// Residual gas mass per cylinder (7.21) [kg].
pub fn residual_mass<T: Real>(p_3: T, v_c: f64, r_exh: f64, t_eo: T) -> T {
    p_3 * v_c / (t_eo * r_exh)
}

/// Air and burnt gas per cylinder at the induction event (7.22)-(7.23) [kg]: the inducted
/// charge `m_in` [kg/cyl] of burnt-gas fraction `x_in`, plus the residual gas `m_rg` of
/// fraction `x_rg` (both taken `dt_ex-in` earlier by the caller).
pub fn induction<T: Real>(m_in: T, x_in: T, m_rg: T, x_rg: T) -> (T, T) {
    (
        x_in.rsub(1.0) * m_in + x_rg.rsub(1.0) * m_rg,
        x_in * m_in + x_rg * m_rg,
    )
}

/// Composition at the combustion event (7.25)-(7.27) for fuel `m_f` [kg/cyl]: returns
/// (x_bg,co, lambda). Rich charges (lambda < 1) burn only the fuel the air allows (a C1 min);
/// the unburnt fuel is counted with the burnt gas so that mass is conserved and x_bg,co <= 1.
pub fn combustion<T: Real>(m_air: T, m_bg: T, m_f: T, sigma0: f64) -> (T, T) {
    let lambda = m_air / (m_f.max(1e-12) * sigma0);
    let burnt = smin(m_f, m_air / sigma0, m_f.max(1e-9) * 0.02);
    let air_co = m_air - burnt * sigma0;
    let bg_co = m_bg + burnt * (1.0 + sigma0) + (m_f - burnt);
    (bg_co / (air_co + bg_co), lambda)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mvem::params::EngineParams;

    #[test]
    fn intake_flow_by_hand() {
        let c = EngineParams::light_duty().cylinder;
        let (n, p2, p3, t2): (f64, f64, f64, f64) = (2000.0, 1.5e5, 1.7e5, 320.0);
        let cm: f64 = 2.0 * 0.092 * 2000.0 / 60.0;
        let k = c.k_lambda;
        let lam =
            (k[0] + k[1] * cm + k[2] * cm * cm) * (17.0 - (p3 / p2).powf(1.0 / c.kappa_vol)) / 16.0;
        assert!((c.volumetric_efficiency(n, p2, p3) - lam).abs() < 1e-12);
        let rho = p2 / (287.0 * t2);
        // V_d n/120 rho lambda_l
        let hand = lam * c.displacement * n / 120.0 * rho;
        assert!((c.intake_flow(lam, n, rho) - hand).abs() < 1e-12);
        assert!((c.h_cyl(n) * hand * 6.0 - hand * 120.0 / n).abs() < 1e-15);
    }

    #[test]
    fn steady_burnt_gas_balance_of_the_cylinder() {
        // With the residual at the exhaust composition, the exhaust burnt-gas fraction must satisfy
        // x_out (m_in + m_f) = x_in m_in + (1 + sigma0) m_f (burnt gas is conserved).
        let (m_in, x_in, m_f, m_rg, s0) = (1.0e-3, 0.2, 3.0e-5, 4.0e-5, 14.5);
        let mut x_out = 0.5;
        for _ in 0..50 {
            let (a, b) = induction(m_in, x_in, m_rg, x_out);
            x_out = combustion(a, b, m_f, s0).0;
        }
        let want = (x_in * m_in + (1.0 + s0) * m_f) / (m_in + m_f);
        assert!((x_out - want).abs() < 1e-12);
        // rich: never above one
        let (x, l) = combustion(1e-4, 0.0, 1e-5, s0);
        assert!(x <= 1.0 && l < 1.0);
    }
}
