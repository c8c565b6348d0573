//! Heat exchanger (thesis B.12): intercooler and EGR cooler.

use serde::{Deserialize, Serialize};

use super::ad::Real;

/// `T_ds = (T_us - T_w) exp(k_1 m^k_2) + T_w` (B.12) with a constant wall temperature.
/// With `k_2 = -1` and `k_1 = -hA/c_p` it is the classic effectiveness law `exp(-hA/(m c_p))`;
/// `k_2 > -1` lets the effectiveness fall off more slowly with flow (hA growing with flow).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeatExchanger {
    /// k_he,1 [(s/kg)^k_2], negative.
    pub k1: f64,
    /// k_he,2 [-], negative.
    pub k2: f64,
    /// Wall (coolant) temperature theta_w [K].
    pub t_wall: f64,
}

impl HeatExchanger {
    /// Outlet temperature [K] for flow `m` [kg/s] entering at `t_us` [K]. At (near) zero flow the
    /// gas leaves at wall temperature.
    pub fn outlet<T: Real>(&self, m: T, t_us: T) -> T {
        let m = m.abs().max(1e-6);
        (t_us - self.t_wall) * (m.powf(self.k2) * self.k1).exp() + self.t_wall
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outlet_by_hand() {
        let hx = HeatExchanger {
            k1: -1.35,
            k2: -0.2,
            t_wall: 318.0,
        };
        let hand = (400.0 - 318.0) * (-1.35 * 0.15f64.powf(-0.2)).exp() + 318.0;
        assert!((hx.outlet(0.15, 400.0) - hand).abs() < 1e-12);
        assert!((hx.outlet(0.0, 400.0) - 318.0).abs() < 1e-6);
        assert!(hx.outlet(1.0, 400.0) > hx.outlet(0.1, 400.0));
    }
}
