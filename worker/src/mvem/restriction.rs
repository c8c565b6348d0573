//! Flow restrictions (thesis Appendix B.1, B.2). Both are isothermal (B.3, B.11: the downstream
//! temperature equals the upstream one) and pass no reverse flow: for `p_ds >= p_us` the flow is 0.

use serde::{Deserialize, Serialize};

use super::ad::Real;
use super::smooth::sqrt_lin;

/// Incompressible restriction (B.1)-(B.2): `m = sqrt(p_us / (k_1 T_us)) sqrt(p_us - p_ds)`, with
/// `k_1 = R / (2 (c_d A)^2)` so that it equals `c_d A sqrt(2 rho dp)`; below the linearisation
/// limit `k_2` the root is replaced by a C1 quadratic of finite slope (B.2 uses a linear piece,
/// which is only C0; ours has the same purpose and keeps the gradient continuous).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Incompressible {
    /// Effective flow area c_d A [m^2].
    pub cd_area: f64,
    /// Linearisation limit k_ifr,2 [Pa].
    pub dp_lin: f64,
}

impl Incompressible {
    /// Mass flow [kg/s] from upstream (p_us [Pa], t_us [K]) to downstream p_ds [Pa]; r [J/kg/K].
    pub fn mass_flow<T: Real>(&self, p_us: T, t_us: T, p_ds: f64, r: f64) -> T {
        let k1 = r / (2.0 * self.cd_area * self.cd_area);
        (p_us / (t_us * k1)).sqrt() * sqrt_lin(p_us - p_ds, self.dp_lin)
    }
}

/// The Psi function of the compressible restriction (B.7)-(B.10) for one ratio of specific heats,
/// with the cubic continuation `a (Pi - 1)^3 + b (Pi - 1)` between the threshold `Pi_tr` and 1
/// (finite slope at Pi = 1) and the choked value below the critical ratio `Pi_cr`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Psi {
    kappa: f64,
    /// Threshold pressure ratio Pi_tr [-].
    pub pi_tr: f64,
    /// Critical pressure ratio (B.10) [-].
    pub pi_cr: f64,
    /// Choked value sqrt(kappa (2/(kappa+1))^((kappa+1)/(kappa-1))) [-].
    pub psi_max: f64,
    a: f64,
    b: f64,
}

impl Psi {
    pub fn new(kappa: f64, pi_tr: f64) -> Self {
        let pi_cr = (2.0 / (kappa + 1.0)).powf(kappa / (kappa - 1.0));
        let psi_max = (kappa * (2.0 / (kappa + 1.0)).powf((kappa + 1.0) / (kappa - 1.0))).sqrt();
        let mut psi = Psi {
            kappa,
            pi_tr,
            pi_cr,
            psi_max,
            a: 0.0,
            b: 0.0,
        };
        let (v, d) = psi.subsonic(pi_tr);
        let z = pi_tr - 1.0;
        // (B.8), (B.9)
        psi.a = (d * z - v) / (2.0 * z * z * z);
        psi.b = d - 3.0 * psi.a * z * z;
        psi
    }

    /// The isentropic branch of (B.7) and its derivative d Psi / d Pi.
    fn subsonic(&self, pi: f64) -> (f64, f64) {
        let k = self.kappa;
        let c = 2.0 * k / (k - 1.0);
        let g = 1.0 - pi.powf((k - 1.0) / k);
        let root = (c * g).max(0.0).sqrt();
        let p1k = pi.powf(1.0 / k);
        let v = p1k * root;
        let dg = -((k - 1.0) / k) * pi.powf(-1.0 / k);
        let d = p1k / (k * pi) * root + p1k * c * dg / (2.0 * root.max(1e-300));
        (v, d)
    }

    /// Psi(Pi) (B.7) [-].
    pub fn value<T: Real>(&self, pi: T) -> T {
        if pi.val() >= 1.0 {
            T::cst(0.0)
        } else if pi.val() >= self.pi_tr {
            let z = pi - 1.0;
            z * self.a * z * z + z * self.b
        } else if pi.val() >= self.pi_cr {
            // the value of `subsonic`, in the same operations
            let k = self.kappa;
            let c = 2.0 * k / (k - 1.0);
            let g = pi.powf((k - 1.0) / k).rsub(1.0);
            let root = (g * c).max(0.0).sqrt();
            pi.powf(1.0 / k) * root
        } else {
            T::cst(self.psi_max)
        }
    }

    /// Mass flow (B.5) [kg/s] through effective area `a_eff` [m^2].
    pub fn mass_flow<T: Real>(&self, a_eff: T, p_us: T, t_us: T, p_ds: T, r: f64) -> T {
        a_eff * p_us / (t_us * r).sqrt() * self.value(p_ds / p_us)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn psi_choked_value_and_critical_ratio_by_hand() {
        let psi = Psi::new(1.4, 0.98);
        // (2/2.4)^3.5 = 0.528282, sqrt(1.4 (2/2.4)^6) = 0.684731
        assert!((psi.pi_cr - 0.528_282).abs() < 1e-6);
        assert!((psi.psi_max - 0.684_731).abs() < 1e-6);
        assert_eq!(psi.value(0.2), psi.psi_max);
        // unchoked by hand at Pi = 0.8: 0.8^(1/1.4) sqrt(7 (1 - 0.8^(0.4/1.4)))
        let hand = 0.8f64.powf(1.0 / 1.4) * (7.0 * (1.0 - 0.8f64.powf(0.4 / 1.4))).sqrt();
        assert!((psi.value(0.8) - hand).abs() < 1e-12);
        assert_eq!(psi.value(1.0), 0.0);
        assert_eq!(psi.value(1.2), 0.0);
    }

    #[test]
    fn psi_is_continuous_with_continuous_slope_at_threshold_and_critical_ratio() {
        for (kappa, pi_tr) in [(1.4, 0.98), (1.33, 0.95), (1.396, 0.97)] {
            let psi = Psi::new(kappa, pi_tr);
            for p in [psi.pi_tr, psi.pi_cr] {
                let d = 1e-7;
                let (lo, mid, hi) = (psi.value(p - d), psi.value(p), psi.value(p + d));
                assert!((hi - lo).abs() < 1e-5, "jump at {p}");
                let (sl, sr) = ((mid - lo) / d, (hi - mid) / d);
                assert!(
                    (sl - sr).abs() < 1e-3 * (1.0 + sl.abs()),
                    "slope jump at {p}: {sl} vs {sr}"
                );
            }
            // finite slope at Pi = 1 from below
            let s = (psi.value(1.0 - 1e-6) - psi.value(1.0)) / 1e-6;
            assert!(s.is_finite() && s > 0.0 && s < 50.0);
        }
    }

    #[test]
    fn incompressible_flow_matches_bernoulli_and_is_zero_backwards() {
        let r = Incompressible {
            cd_area: 1.6e-3,
            dp_lin: 200.0,
        };
        let (p, t, dp): (f64, f64, f64) = (1.1e5, 600.0, 5000.0);
        let rho = p / (287.0 * t);
        let hand = 1.6e-3 * (2.0 * rho * dp).sqrt();
        assert!((r.mass_flow(p, t, p - dp, 287.0) - hand).abs() < 1e-12);
        assert_eq!(r.mass_flow(p, t, p + 10.0, 287.0), 0.0);
        let small = r.mass_flow(p, t, p - 1.0, 287.0);
        assert!(small > 0.0 && small < r.mass_flow(p, t, p - 200.0, 287.0));
    }
}
