//! Common-rail pressure dynamics (thesis 7.48-7.51) with the rail's own controller (a
//! feed-forward plus PI on the delivery control valve, P on the pressure control valve).

use serde::{Deserialize, Serialize};

use super::ad::Real;
use super::smooth::sclamp;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RailParams {
    /// Rail volume V_rail [m^3], fuel density rho_f [kg/m^3].
    pub volume: f64,
    pub rho_f: f64,
    /// Pump volume per engine cycle V_hpp [m^3] (7.50) and its volumetric efficiency eta_hpp [-].
    pub v_hpp: f64,
    pub eta_hpp: f64,
    /// Pressure control valve: maximal effective area [m^2] (7.51).
    pub pcv_area: f64,
    /// Leakage coefficient [m^3/(s Pa)].
    pub c_leak: f64,
    /// Delivery valve PI gains [1/Pa, 1/(Pa s)] and pressure valve P gain [1/Pa].
    pub kp: f64,
    pub ki: f64,
    pub kp_pcv: f64,
}

/// Bulk modulus K_f = 1.2e9 (1 + p_f / 1e9 Pa) [Pa] (7.49, the garbled "1 Pa +" read as 1).
pub fn bulk_modulus<T: Real>(p_f: T) -> T {
    ((p_f / 1e9) + 1.0) * 1.2e9
}

impl RailParams {
    /// Pump delivery (7.50) [kg/s] at speed `w_e` [rad/s] and valve position u_dcv.
    pub fn pump_flow<T: Real>(&self, w_e: f64, u_dcv: T) -> T {
        u_dcv * (w_e / (4.0 * std::f64::consts::PI) * self.v_hpp * self.rho_f * self.eta_hpp)
    }

    /// Pressure-control-valve flow (7.51) [kg/s]: A_eff(u) = pcv_area u.
    pub fn pcv_flow<T: Real>(&self, p_f: T, u_pcv: T) -> T {
        u_pcv * self.pcv_area * (p_f.max(0.0) * 2.0 * self.rho_f).sqrt()
    }

    /// dp_f/dt (7.48) [Pa/s] with injection `m_f` [kg/s]; leakage added to the valve flow.
    pub fn dp_dt<T: Real>(&self, p_f: T, w_e: f64, m_f: T, u_dcv: T, u_pcv: T) -> T {
        let leak = p_f.max(0.0) * self.c_leak * self.rho_f;
        bulk_modulus(p_f) / (self.volume * self.rho_f)
            * (self.pump_flow(w_e, u_dcv) - m_f - self.pcv_flow(p_f, u_pcv) - leak)
    }
}

/// Rail pressure controller: valve set points from the pressure error (before their actuators).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RailController<T = f64> {
    pub integral: T,
}

impl<T: Real> RailController<T> {
    /// Desired (u_dcv, u_pcv) for set point `p_des` and measured `p_f` [Pa]; advances the integrator.
    pub fn step(&mut self, p: &RailParams, p_des: T, p_f: T, w_e: f64, m_f: T, h: f64) -> (T, T) {
        let err = p_des - p_f;
        let full = p.pump_flow(w_e, 1.0).max(1e-9);
        let ff = (m_f + p_des * p.c_leak * p.rho_f) / full;
        let raw = ff + err * p.kp + self.integral;
        // anti-windup: integrate only while the valve is not saturated against the error
        let (r, e) = (raw.val(), err.val());
        if (r < 1.0 || e < 0.0) && (r > 0.0 || e > 0.0) {
            self.integral += err * p.ki * h;
        }
        let u_dcv = sclamp(raw, 0.0, 1.0, 0.02);
        let u_pcv = sclamp(err * (-p.kp_pcv), 0.0, 1.0, 0.02);
        (u_dcv, u_pcv)
    }

    /// The steady valve positions for set point `p_des` (integrator at rest).
    pub fn hold(&mut self, p: &RailParams, p_des: f64, w_e: f64, m_f: f64) -> (f64, f64) {
        self.integral = T::cst(0.0);
        let full = p.pump_flow(w_e, 1.0).max(1e-9);
        (
            sclamp((m_f + p.c_leak * p_des * p.rho_f) / full, 0.0, 1.0, 0.02),
            0.0,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mvem::params::EngineParams;

    #[test]
    fn rail_balance_by_hand() {
        let r = EngineParams::light_duty().rail;
        let w = 2000.0 * std::f64::consts::PI / 30.0;
        let pump = r.pump_flow(w, 0.5);
        assert!((pump - 2000.0 / 120.0 * r.v_hpp * r.rho_f * r.eta_hpp * 0.5).abs() < 1e-12);
        assert!((bulk_modulus(1e9) - 2.4e9).abs() < 1e-3);
        // delivery that exactly matches injection and leakage holds the pressure
        let p = 1.2e8;
        let m_f = 4e-3;
        let leak = r.c_leak * p * r.rho_f;
        let u = (m_f + leak) / r.pump_flow(w, 1.0);
        assert!(r.dp_dt(p, w, m_f, u, 0.0).abs() < 1e-3);
        assert!(r.dp_dt(p, w, m_f, u, 0.1) < 0.0);
    }
}
