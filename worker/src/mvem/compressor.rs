//! Compressor (thesis B.4, eqs. B.13-B.29): head/flow map with Mach-dependent coefficients, surge
//! (zero flow), choke (upper bound of the corrected flow), elliptic efficiency, and the blend with a
//! fixed orifice at low shaft speed.

use serde::{Deserialize, Serialize};

use super::ad::Real;
use super::restriction::Psi;
use super::smooth::{ramp, smax, smin, smoothstep};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CompressorParams {
    /// Wheel radius r_c used for the head parameter and the Mach number [m].
    pub r_head: f64,
    /// Inducer radius used for the flow parameter [m] (B.17 uses r_c for both; a separate flow
    /// radius keeps the non-dimensional map of mvem-anchors 2.5 when the wheel is rescaled).
    pub r_flow: f64,
    /// k_c,i = k[i][0] + k[i][1] Ma for i = 1..3 (B.18, B.19) [-].
    pub k: [[f64; 2]; 3],
    /// Choked corrected mass flow mu_c,max [kg/s].
    pub mu_max: f64,
    /// Optimal efficiency eta_c,opt [-], corrected flow and pressure ratio there [kg/s], [-].
    pub eta_opt: f64,
    pub mu_opt: f64,
    pub pi_opt: f64,
    /// Efficiency ellipse [k_eta1, k_eta2, k_eta3, k_eta4] over (mu [kg/s], Pi_res [-]) (B.27).
    pub k_eta: [f64; 4],
    /// Smooth floor of the efficiency [-] (mvem-anchors 9.9: the ellipse goes negative far away).
    pub eta_min: f64,
    /// Shaft speed below which the compressor is an orifice, and the half width of the blend [rad/s].
    pub w_min: f64,
    pub w_tol: f64,
    /// Reference inlet state of the map [Pa], [K].
    pub p_ref: f64,
    pub t_ref: f64,
}

/// What the compressor does at one operating point.
/// What the compressor does at one operating point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompressorState<T = f64> {
    /// Mass flow [kg/s].
    pub mass_flow: T,
    /// Outlet temperature [K] (B.26).
    pub t_out: T,
    /// Power taken from the shaft [W] (B.25 times omega).
    pub power: T,
    /// Head parameter over its zero-flow (surge) value Psi_c / (k_c1/k_c3) [-]; >= 1 is surge.
    pub surge_ratio: T,
    /// Isentropic efficiency [-].
    pub eta: T,
}

pub struct Compressor<'a> {
    pub p: &'a CompressorParams,
    pub kappa: f64,
    pub cp: f64,
    pub r: f64,
    orifice: Psi,
}

impl<'a> Compressor<'a> {
    pub fn new(p: &'a CompressorParams, kappa: f64, cp: f64, r: f64) -> Self {
        Self::with_orifice(p, kappa, cp, r, Psi::new(kappa, 0.98))
    }

    /// As [`Compressor::new`] with a precomputed Psi for the low-speed orifice.
    pub fn with_orifice(
        p: &'a CompressorParams,
        kappa: f64,
        cp: f64,
        r: f64,
        orifice: Psi,
    ) -> Self {
        Compressor {
            p,
            kappa,
            cp,
            r,
            orifice,
        }
    }

    /// Map coefficients at Mach number `ma` (B.19).
    fn coeffs<T: Real>(&self, ma: T) -> (T, T, T) {
        let k = &self.p.k;
        (
            ma * k[0][1] + k[0][0],
            ma * k[1][1] + k[1][0],
            ma * k[2][1] + k[2][0],
        )
    }

    /// Corrected mass flow of the map (B.16)-(B.21) [kg/s] for corrected speed `w` [rad/s] and Pi_c.
    /// Surge (Psi above k1/k3, where B.20 turns negative) gives exactly zero flow through a C1 ramp;
    /// choke bounds the flow by mu_max.
    fn map_flow<T: Real>(&self, w: T, pi: T) -> (T, T) {
        let p = self.p;
        let u = smax(w * p.r_head, 1.0, 0.5);
        let ma = u / (self.kappa * self.r * p.t_ref).sqrt();
        let (k1, k2, k3) = self.coeffs(ma);
        let head =
            (pi.powf((self.kappa - 1.0) / self.kappa) - 1.0) * (self.cp * p.t_ref) / (u * 0.5 * u);
        let psi0 = k1 / k3;
        // keep clear of the pole of (B.20) at Psi = -k2, deep inside the surge region
        let cap = psi0 + (-k2 - psi0) * 0.5;
        let head_c = smin(head, cap, (cap - psi0) * 0.05);
        let phi = ramp((k3 * head_c - k1) / (k2 + head_c), 0.004);
        let rho_ref = p.p_ref / (self.r * p.t_ref);
        let mu = phi * rho_ref * std::f64::consts::PI * p.r_flow * p.r_flow * u;
        (smin(mu, p.mu_max, 0.02 * p.mu_max), head / psi0)
    }

    /// The compressor at shaft speed `w_tc` [rad/s] between inlet (p_us, t_us) and outlet p_ds.
    pub fn eval<T: Real>(&self, w_tc: T, p_us: f64, t_us: f64, p_ds: T) -> CompressorState<T> {
        let p = self.p;
        let pi = p_ds / p_us;
        let w_corr = w_tc * (p.t_ref / t_us).sqrt(); // (B.13)
        let (mu_map, surge_ratio) = self.map_flow(w_corr, pi);
        // Low-speed regime: a fixed orifice (flow only for Pi_c < 1) sized to choke at mu_max under
        // reference conditions. (B.23) written as the weight of the map; a smoothstep makes it C1.
        let area = p.mu_max * (self.r * p.t_ref).sqrt() / (p.p_ref * self.orifice.psi_max);
        let mu_ls = self.orifice.mass_flow(
            T::cst(area),
            T::cst(p.p_ref),
            T::cst(p.t_ref),
            pi * p.p_ref,
            self.r,
        );
        let w_map = smoothstep((w_tc - (p.w_min - p.w_tol)) / (2.0 * p.w_tol));
        let mu = w_map * mu_map + w_map.rsub(1.0) * mu_ls; // (B.24)
        let mass_flow = mu * (p_us / p.p_ref) * (p.t_ref / t_us).sqrt(); // (B.14) inverted
        // Efficiency (B.27)-(B.29) with the rescaled pressure ratio 1 + sqrt(Pi_c - 1).
        let pi_res = ((ramp(pi - 1.0, 1e-3) + 1e-6).sqrt() + 1.0) - 1e-3;
        let pi_res_opt = 1.0 + (p.pi_opt - 1.0).max(0.0).sqrt();
        let (c1, c2) = (mu - p.mu_opt, pi_res - pi_res_opt);
        let k = &p.k_eta;
        let eta_raw = (c1 * (c1 * k[0] + c2 * k[1]) + c2 * (c1 * k[2] + c2 * k[3])).rsub(p.eta_opt);
        let eta = smax(eta_raw, p.eta_min, 0.1);
        // (B.25), (B.26) [B.26 as printed lacks the factor theta_us]. A windmilling compressor
        // (Pi_c < 1) delivers no work to the shaft.
        let dh = ramp(pi.powf((self.kappa - 1.0) / self.kappa) - 1.0, 1e-4);
        CompressorState {
            mass_flow,
            t_out: ((dh / eta) + 1.0) * t_us,
            power: mass_flow * self.cp * t_us * dh / eta,
            surge_ratio,
            eta,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mvem::params::EngineParams;

    fn comp(p: &EngineParams) -> Compressor<'_> {
        Compressor::new(&p.compressor, p.gas.kappa_air, p.gas.cp_air, p.gas.r_air)
    }

    #[test]
    fn map_flow_by_hand_at_one_point() {
        let e = EngineParams::light_duty();
        let c = comp(&e);
        let w = 15000.0;
        let pi = 1.8;
        let st = c.eval(w, 1e5, e.compressor.t_ref, pi * 1e5);
        let p = &e.compressor;
        let u = w * p.r_head;
        let ma = u / (1.396 * 287.0 * p.t_ref).sqrt();
        let (k1, k2, k3) = (
            p.k[0][0] + p.k[0][1] * ma,
            p.k[1][0] + p.k[1][1] * ma,
            p.k[2][0] + p.k[2][1] * ma,
        );
        let psi = 1011.0 * p.t_ref * (pi.powf(0.396 / 1.396) - 1.0) / (0.5 * u * u);
        let phi = (k3 * psi - k1) / (k2 + psi);
        let rho = p.p_ref / (287.0 * p.t_ref);
        let hand = phi * rho * std::f64::consts::PI * p.r_flow * p.r_flow * u * 1e5 / p.p_ref;
        assert!(phi > 0.01);
        assert!(
            (st.mass_flow - hand).abs() < 1e-9,
            "{} vs {hand}",
            st.mass_flow
        );
    }

    #[test]
    fn zero_flow_in_surge_and_bounded_by_choke() {
        let e = EngineParams::light_duty();
        let c = comp(&e);
        // far beyond the zero-flow line at this speed
        let st = c.eval(8000.0, 1e5, 298.0, 2.5e5);
        assert!(st.surge_ratio > 1.1);
        assert_eq!(st.mass_flow, 0.0);
        // choked: the corrected flow never exceeds mu_max however low the pressure ratio
        for pi in [0.3, 0.6, 0.9, 1.0, 1.2] {
            let st = c.eval(22000.0, 1e5, 298.0, pi * 1e5);
            assert!(
                st.mass_flow
                    <= e.compressor.mu_max * (298.0f64 / e.compressor.t_ref).sqrt() + 1e-12
            );
            assert!(st.mass_flow >= 0.0 && st.power >= 0.0 && st.t_out >= 298.0 - 1e-9);
        }
    }

    #[test]
    fn low_speed_is_an_orifice_flowing_only_for_pressure_ratios_below_one() {
        let e = EngineParams::light_duty();
        let c = comp(&e);
        assert_eq!(c.eval(100.0, 1e5, 298.0, 1.05e5).mass_flow, 0.0);
        let m = c.eval(100.0, 1e5, 298.0, 0.9e5).mass_flow;
        assert!(m > 0.0);
        // speed lines are monotone: more speed, more flow at the same ratio
        let a = c.eval(12000.0, 1e5, 298.0, 1.5e5).mass_flow;
        let b = c.eval(16000.0, 1e5, 298.0, 1.5e5).mass_flow;
        assert!(b > a);
    }
}
