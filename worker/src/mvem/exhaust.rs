//! Engine-out temperature (thesis 7.40-7.46): enthalpy balance with c_p linear in temperature and
//! a lag compensator for the heat stored in the cylinder walls during transients.

use serde::{Deserialize, Serialize};

use super::ad::Real;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExhaustParams {
    /// Share of the loss energy (1 - e) H_l m_f that leaves with the exhaust,
    /// k_theta = k_theta[0] + k_theta[1] / lambda [-] (7.41; "a function of the operating point").
    pub k_theta: [f64; 2],
    /// Lag compensator: wall time constant k_theta,1 [s] and flow scale k_theta,2 [kg/s] (7.45, 7.46).
    pub lag: [f64; 2],
    /// Exhaust-manifold wall heat transfer hA [W/K] and wall temperature [K] (B.39 with a fixed wall).
    pub manifold_ha: f64,
    pub manifold_t_wall: f64,
}

/// c_p of a mixture with burnt-gas fraction `x` at temperature `t` [J/kg/K] (7.40 = B.54):
/// c_p = alpha + beta T.
pub fn cp_mix<T: Real>(x: T, t: T) -> T {
    let (a, b) = cp_coeffs(x);
    a + b * t
}

fn cp_coeffs<T: Real>(x: T) -> (T, T) {
    (
        x * 999.2 + x.rsub(1.0) * 965.5,
        x * 0.240 + x.rsub(1.0) * 0.152,
    )
}

impl ExhaustParams {
    /// Quasi-static engine-out temperature from the enthalpy balance (7.41)-(7.43) [K]:
    /// c_p,out(T) m_out T = c_p,in m_out T_2 + k_theta (e_comb - e) H_l m_f, solved in closed form (a
    /// quadratic in T, the positive root; no iteration, smooth). Flows [kg/s] are the delayed ones.
    #[allow(clippy::too_many_arguments)]
    pub fn engine_out_static<T: Real>(
        &self,
        m_in: T,
        t_2: T,
        x_in: T,
        m_f: T,
        e: T,
        e_comb: T,
        lambda: T,
        h_l: f64,
        x_out: T,
    ) -> T {
        let k = lambda.max(0.5).rdiv(self.k_theta[1]) + self.k_theta[0];
        // (1 - e) of (7.41) counts the whole fuel energy; the share a poor charge leaves unburnt
        // (1 - e_comb, lambda near or below 1) is chemical energy, not heat: the loss heat is
        // (e_comb - e) H_l m_f, equal to (1 - e) H_l m_f whenever the charge burns completely.
        // The fuel's sensible enthalpy is counted at the charge temperature (7.42 counts none,
        // which would cool the exhaust below the intake when almost nothing burns).
        let h = cp_mix(x_in, t_2) * (m_in + m_f) * t_2 + k * (e_comb - e).max(0.0) * h_l * m_f;
        let m_out = (m_in + m_f).max(1e-9);
        let (a, b) = cp_coeffs(x_out);
        let q = h / m_out;
        q * 2.0 / (a + (a * a + b * 4.0 * q).sqrt())
    }
}

/// The lag compensator G(s) = (a s + 1)/(b s + 1) of (7.44), static gain one.
///
/// (7.45)-(7.46) as printed give a/b = (m + k2)/(m - k2): for k2 > 0 a lead, for k2 < 0 a pole
/// of b at m = |k2|. We keep what the text states, a lag whose parameters depend on the exhaust
/// flow with unit static gain, in the finite reading b = k_theta,1 (wall time constant) and
/// a = b m/(m + k_theta,2): at high flow the gas temperature follows more directly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LagCompensator<T = f64> {
    /// Filter state [K].
    pub z: T,
}

impl<T: Real> LagCompensator<T> {
    /// Advances one step `h` [s] with input `u` [K] and flow `m` [kg/s]; returns the output [K].
    pub fn step(&mut self, lag: [f64; 2], u: T, m: T, h: f64) -> T {
        let b = lag[0];
        if b <= 0.0 {
            self.z = u;
            return u;
        }
        let ratio = m.max(0.0) / (m.max(0.0) + lag[1]);
        let y = self.z + ratio * (u - self.z);
        self.z = u + (self.z - u) * (-h / b).exp();
        y
    }

    /// Output for input `u` without advancing.
    pub fn output(&self, lag: [f64; 2], u: T, m: T) -> T {
        if lag[0] <= 0.0 {
            return u;
        }
        let ratio = m.max(0.0) / (m.max(0.0) + lag[1]);
        self.z + ratio * (u - self.z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mvem::params::EngineParams;

    #[test]
    fn enthalpy_balance_closes() {
        let p = EngineParams::light_duty().exhaust;
        let (m_in, t2, m_f, e, lambda, hl, x_out) = (0.13, 330.0, 6e-3, 0.42, 1.5, 42.9e6, 0.67);
        let t = p.engine_out_static(m_in, t2, 0.0, m_f, e, 1.0, lambda, hl, x_out);
        let k = p.k_theta[0] + p.k_theta[1] / lambda;
        let lhs = cp_mix(x_out, t) * (m_in + m_f) * t;
        let rhs = cp_mix(0.0, t2) * (m_in + m_f) * t2 + k * (1.0 - e) * hl * m_f;
        assert!((lhs - rhs).abs() < 1e-6 * rhs);
        assert!(t > 850.0 && t < 1050.0, "{t}");
        assert!((cp_mix(0.0, 300.0) - (965.5 + 0.152 * 300.0)).abs() < 1e-12);
    }

    #[test]
    fn lag_has_unit_static_gain_and_a_direct_share() {
        let lag = [2.0, 0.05];
        let mut g = LagCompensator { z: 500.0 };
        let first = g.step(lag, 900.0, 0.1, 1e-3);
        // direct share m/(m + k2) = 2/3 of the step
        assert!((first - (500.0 + 400.0 * 2.0 / 3.0)).abs() < 1e-9);
        let mut y = first;
        for _ in 0..20000 {
            y = g.step(lag, 900.0, 0.1, 1e-3);
        }
        assert!((y - 900.0).abs() < 0.05, "{y}");
    }
}
