//! Variable-geometry turbine (thesis B.5, eqs. B.30-B.38).

use serde::{Deserialize, Serialize};

use super::ad::Real;
use super::smooth::{ramp, smax, sqrt_lin};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TurbineParams {
    /// Wheel radius r_t [m].
    pub r_t: f64,
    /// c_t(u) = ct[0] + ct[1] u_vtg [m^2] (B.36), in the form `c_t p_us / sqrt(R T_us)`.
    pub ct: [f64; 2],
    /// k_t(u) = kt[0] + kt[1] u_vtg [-] (B.37).
    pub kt: [f64; 2],
    /// eta_t,max(u) = eta_max[0] - eta_max[1] (u - eta_max[2])^2 [-] (B.38).
    pub eta_max: [f64; 3],
    /// Blade speed ratio at maximum efficiency c_us,opt [-].
    pub bsr_opt: f64,
    /// Smooth floor of the efficiency [-].
    pub eta_min: f64,
    /// Below this value of 1 - Pi^k_t the root of (B.31) is linearised [-].
    pub x_lin: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TurbineState<T = f64> {
    pub mass_flow: T,
    /// Outlet temperature [K] (B.32).
    pub t_out: T,
    /// Power to the shaft [W] (B.33 times omega).
    pub power: T,
    pub eta: T,
    pub bsr: T,
}

pub struct Turbine<'a> {
    pub p: &'a TurbineParams,
    pub kappa: f64,
    pub cp: f64,
    pub r: f64,
}

impl Turbine<'_> {
    /// The turbine at VTG position `u` [0 closed .. 1 open], shaft speed `w_tc` [rad/s], inlet
    /// (p_us, t_us), outlet p_ds. (B.30) defines Pi_t = p_us/p_ds >= 1; the root of (B.31) is
    /// only real for the downstream/upstream ratio, which is what we use there (mvem-anchors 2.6).
    pub fn eval<T: Real>(&self, u: T, w_tc: T, p_us: T, t_us: T, p_ds: T) -> TurbineState<T> {
        let p = self.p;
        let pi = p_ds / p_us;
        let ct = u * p.ct[1] + p.ct[0];
        let kt = u * p.kt[1] + p.kt[0];
        let x = if pi.val() < 1.0 {
            pi.powr(kt).rsub(1.0)
        } else {
            T::cst(0.0)
        };
        let mass_flow = ct * p_us / (t_us * self.r).sqrt() * sqrt_lin(x, p.x_lin); // (B.31)
        let expansion = ramp(pi.powf((self.kappa - 1.0) / self.kappa).rsub(1.0), 1e-5);
        let c0 = (t_us * (2.0 * self.cp) * expansion.max(1e-9)).sqrt();
        let bsr = w_tc.max(0.0) * p.r_t / c0; // (B.35)
        let q = bsr / p.bsr_opt;
        let eta_max = ((u - p.eta_max[2]).powi(2) * p.eta_max[1]).rsub(p.eta_max[0]);
        let eta = smax(eta_max * (q * 2.0 - q * q), p.eta_min, 0.05); // (B.34)
        TurbineState {
            mass_flow,
            t_out: t_us * (expansion * eta).rsub(1.0), // (B.32)
            power: mass_flow * self.cp * t_us * expansion * eta, // (B.33)
            eta,
            bsr,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mvem::params::EngineParams;

    #[test]
    fn turbine_by_hand() {
        let e = EngineParams::light_duty();
        let t = Turbine {
            p: &e.turbine,
            kappa: e.gas.kappa_exh,
            cp: e.gas.cp_exh(),
            r: e.gas.r_exh,
        };
        let (u, w, p3, t3, p4) = (0.5, 15000.0, 2.2e5, 900.0, 1.1e5);
        let s = t.eval(u, w, p3, t3, p4);
        let p = &e.turbine;
        let pi: f64 = p4 / p3;
        let kt = p.kt[0] + p.kt[1] * u;
        let m =
            (p.ct[0] + p.ct[1] * u) * p3 / (e.gas.r_exh * t3).sqrt() * (1.0 - pi.powf(kt)).sqrt();
        assert!((s.mass_flow - m).abs() < 1e-12);
        let k = e.gas.kappa_exh;
        let exp = 1.0 - pi.powf((k - 1.0) / k);
        let bsr = p.r_t * w / (2.0 * e.gas.cp_exh() * t3 * exp).sqrt();
        let q = bsr / p.bsr_opt;
        let eta = (p.eta_max[0] - p.eta_max[1] * (u - p.eta_max[2]).powi(2)) * (2.0 * q - q * q);
        assert!((s.eta - eta).abs() < 1e-9, "{} {eta}", s.eta);
        assert!((s.power - m * e.gas.cp_exh() * t3 * exp * eta).abs() < 1e-6);
        // no flow, no power at equal pressures
        let z = t.eval(u, w, 1.1e5, t3, 1.1e5);
        assert_eq!(z.mass_flow, 0.0);
        assert!(z.power.abs() < 1e-9);
    }
}
