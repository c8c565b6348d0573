//! Willans torque model with multiplicative efficiency factors (thesis 7.29-7.39).

use serde::{Deserialize, Serialize};

use super::ad::Real;
use super::smooth::ramp;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TorqueParams {
    /// e_omega = e_opt - k_omega (w_e - w_opt)^2 (7.35) [-, s^2/rad^2, rad/s].
    pub e_opt: f64,
    pub k_omega: f64,
    pub w_opt: f64,
    /// Air/fuel-ratio factor 1 - k_l[0] exp(-k_l[1] (lambda - 1)) (our reading of e_p2, 7.36).
    pub k_lambda: [f64; 2],
    /// e_xi = 1 - k_xi (phi_b50 - phi_b50_opt)^2 (7.37) [1/deg^2, deg CA aTDC].
    pub k_xi: f64,
    pub phi_b50_opt: f64,
    /// e_fp = 1 - k_fp ((p_f - p_f,opt) / 1e8 Pa)^2 (7.38), p_f,opt = p_fp[0] + p_fp[1] p_mf [Pa, -].
    pub k_fp: f64,
    pub p_fp: [f64; 2],
    /// e_bg = 1 - k_bg1 (1 + k_bg2 w_e) x_bg^2 (7.39) [-, s/rad].
    pub k_bg: [f64; 2],
    /// Friction p_m0,fr = k_fr[0] w^2 + k_fr[1] w + k_fr[2] + k_fr[3] p_mf (7.31) [Pa s^2, Pa s, Pa, -].
    pub k_fr: [f64; 4],
    /// Gas-exchange offset k_g of (7.32) [Pa].
    pub k_g: f64,
    /// High-pressure pump efficiency eta_hpp of (7.33) [-].
    pub eta_hpp: f64,
}

/// What the torque model needs at the combustion event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueInputs<T = f64> {
    /// Engine speed [rad/s].
    pub w_e: f64,
    /// Fuel mass flow [kg/s].
    pub m_f: T,
    /// Exhaust and intake manifold pressures [Pa] (pumping, 7.32).
    pub p_3: T,
    pub p_2: T,
    /// Air/fuel ratio of the charge [-].
    pub lambda: T,
    /// Burnt-gas fraction at intake valve closing [-].
    pub x_bg: T,
    /// Rail pressure [Pa] and fuel density [kg/m^3].
    pub p_f: T,
    pub rho_f: f64,
    /// 50 % burn point [deg CA aTDC] (an input: from the combustion model or its estimate).
    pub phi_b50: T,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueOut<T = f64> {
    /// Brake torque [N m].
    pub torque: T,
    /// Brake and fuel mean effective pressures [Pa].
    pub p_me: T,
    pub p_mf: T,
    /// Total thermodynamic efficiency e (7.34) [-].
    pub e: T,
    /// Combustion completeness: the air/fuel-ratio factor e_p2 (<= 1), the share of the fuel's
    /// heat that is released at all (used by the exhaust enthalpy balance).
    pub e_comb: T,
}

/// Fuel mean effective pressure p_mf = H_l m_f 4 pi / (V_d w_e) (5.2) [Pa].
pub fn p_mf<T: Real>(h_l: f64, m_f: T, v_d: f64, w_e: f64) -> T {
    m_f * h_l * 4.0 * std::f64::consts::PI / (v_d * w_e)
}

impl TorqueParams {
    /// The fuel-independent factors e_omega e_bg (Table 7.2, line 2).
    pub fn e_base<T: Real>(&self, w_e: f64, x_bg: T) -> T {
        let e_w = self.e_opt - self.k_omega * (w_e - self.w_opt).powi(2); // (7.35)
        let e_bg = (x_bg * (self.k_bg[0] * (1.0 + self.k_bg[1] * w_e)) * x_bg).rsub(1.0); // (7.39)
        e_bg * e_w
    }

    /// The injection-dependent factors e_p2 e_xi e_fp, each <= 1.
    ///
    /// (7.36) compares the delayed boost with an optimal boost map; the optimum is where the
    /// charge has enough air to burn the fuel completely, so we express it through the air/fuel
    /// ratio the boost produces (mvem-anchors 2.9), which needs no map of the virtual engine.
    /// (7.37) is written with the burn point phi_b50 instead of u_soi, so the factor sees the
    /// combustion the injection produces (SOI, ignition delay, rail pressure together).
    pub fn e_injection<T: Real>(&self, lambda: T, phi_b50: T, p_f: T, p_mf: T) -> T {
        let e_p2 = self.e_combustion(lambda);
        let e_xi = ramp(
            ((phi_b50 - self.phi_b50_opt).powi(2) * self.k_xi).rsub(1.0),
            0.02,
        );
        let p_opt = p_mf * self.p_fp[1] + self.p_fp[0];
        let e_fp = (((p_f - p_opt) / 1e8).powi(2) * self.k_fp).rsub(1.0);
        e_p2 * e_xi * ramp(e_fp, 0.02)
    }

    /// The air/fuel-ratio factor e_p2 = 1 - k_l0 exp(-k_l1 (lambda - 1)), floored smoothly at 0.
    pub fn e_combustion<T: Real>(&self, lambda: T) -> T {
        ramp(
            (((lambda - 1.0) * (-self.k_lambda[1])).exp() * self.k_lambda[0]).rsub(1.0),
            0.02,
        )
    }

    /// Loss pressures p_m0 = p_m0,fr + p_m0,g + p_m0,r (7.30)-(7.33) [Pa]. (7.33) as printed is a
    /// work per cycle; dividing by V_d makes it the pressure it is added to.
    #[allow(clippy::too_many_arguments)]
    pub fn p_m0<T: Real>(
        &self,
        w_e: f64,
        p_mf: T,
        p_2: T,
        p_3: T,
        m_f: T,
        p_f: T,
        rho_f: f64,
        v_d: f64,
    ) -> T {
        let k = &self.k_fr;
        let fr = p_mf * k[3] + (k[0] * w_e * w_e + k[1] * w_e + k[2]);
        let g = p_3 - p_2 - self.k_g;
        let r = m_f * p_f * 4.0 * std::f64::consts::PI / (self.eta_hpp * rho_f * w_e * v_d);
        fr + g + r
    }

    /// Brake torque (7.29) M_e = (e p_mf - p_m0) V_d / (4 pi).
    pub fn eval<T: Real>(&self, i: &TorqueInputs<T>, h_l: f64, v_d: f64) -> TorqueOut<T> {
        let p_mf = p_mf(h_l, i.m_f, v_d, i.w_e);
        let e = self.e_base(i.w_e, i.x_bg) * self.e_injection(i.lambda, i.phi_b50, i.p_f, p_mf);
        let p_me = e * p_mf - self.p_m0(i.w_e, p_mf, i.p_2, i.p_3, i.m_f, i.p_f, i.rho_f, v_d);
        TorqueOut {
            torque: p_me * v_d / (4.0 * std::f64::consts::PI),
            p_me,
            p_mf,
            e,
            e_comb: self.e_combustion(i.lambda),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mvem::params::EngineParams;

    #[test]
    fn willans_torque_by_hand() {
        let e = EngineParams::light_duty();
        let t = &e.torque;
        let w = 2250.0 * std::f64::consts::PI / 30.0;
        let m_f = 52.9e-6 * 6.0 * 2250.0 / 120.0;
        let i = TorqueInputs {
            w_e: w,
            m_f,
            p_3: 2.37e5,
            p_2: 2.35e5,
            lambda: 1.5,
            x_bg: 0.0,
            p_f: 1.6e8,
            rho_f: 830.0,
            phi_b50: t.phi_b50_opt,
        };
        let out = t.eval(&i, e.fuel.h_l, e.cylinder.displacement);
        let v_d = e.cylinder.displacement;
        let pmf = e.fuel.h_l * m_f * 4.0 * std::f64::consts::PI / (v_d * w);
        let e_w = t.e_opt - t.k_omega * (w - t.w_opt).powi(2);
        let e_l = 1.0 - t.k_lambda[0] * (-t.k_lambda[1] * 0.5f64).exp();
        let p_opt = t.p_fp[0] + t.p_fp[1] * pmf;
        let e_fp = 1.0 - t.k_fp * ((1.6e8 - p_opt) / 1e8).powi(2);
        let fr = t.k_fr[0] * w * w + t.k_fr[1] * w + t.k_fr[2] + t.k_fr[3] * pmf;
        let rail = m_f * 1.6e8 * 4.0 * std::f64::consts::PI / (t.eta_hpp * 830.0 * w * v_d);
        let pme = e_w * e_l * e_fp * pmf - fr - (0.02e5 - t.k_g) - rail;
        assert!((out.p_me - pme).abs() < 1e-6 * pme, "{} vs {pme}", out.p_me);
        assert!((out.torque - pme * v_d / (4.0 * std::f64::consts::PI)).abs() < 1e-6);
        // about the rated 440 N m of mvem-anchors 5.1 at this point
        assert!((out.torque - 440.0).abs() < 22.0, "{}", out.torque);
    }
}
