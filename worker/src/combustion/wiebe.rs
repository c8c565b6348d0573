//! Wiebe burn law and the ground-truth combustion duration (mvem-anchors 6.2).

use super::{Charge, EngineGeometry};

/// Wiebe efficiency parameter: x_b = 0.999 at the end of the duration (a = -ln 0.001).
pub const WIEBE_A: f64 = 6.908;
/// Shape exponent of the main (diffusion) Wiebe [assumed: diffusion-dominated, 0.5-1.0; 0.5
/// also makes y^m a square root, which keeps the pressure trace fast].
pub const M_DIFFUSION: f64 = 0.5;
/// Shape exponent and duration [deg CA] of the premixed Wiebe [assumed: m 2-3, a short spike].
pub const M_PREMIXED: f64 = 2.0;
pub const DPHI_PREMIXED: f64 = 8.0;

/// Burnt mass fraction of a single Wiebe x_b = 1 - exp(-a ((phi - phi_SOC)/dphi)^(m+1)) [-];
/// 0 before `soc`. Angles in deg CA.
pub fn fraction(phi: f64, soc: f64, dphi: f64, m: f64) -> f64 {
    if phi <= soc {
        return 0.0;
    }
    1.0 - (-WIEBE_A * ((phi - soc) / dphi).powf(m + 1.0)).exp()
}

/// Burn rate of a single Wiebe dx_b/dphi [1/deg CA].
pub fn rate(phi: f64, soc: f64, dphi: f64, m: f64) -> f64 {
    if phi <= soc {
        return 0.0;
    }
    let y = (phi - soc) / dphi;
    WIEBE_A * (m + 1.0) / dphi * y.powf(m) * (-WIEBE_A * y.powf(m + 1.0)).exp()
}

/// Closed-form inverse of a single Wiebe: phi_x = phi_SOC + dphi (-ln(1 - x)/a)^(1/(m+1)) [deg CA].
pub fn angle(x: f64, soc: f64, dphi: f64, m: f64) -> f64 {
    soc + dphi * (-(1.0 - x).ln() / WIEBE_A).powf(1.0 / (m + 1.0))
}

/// Double Wiebe: a premixed part (fraction `beta`, shape [`M_PREMIXED`], duration
/// [`DPHI_PREMIXED`]) and a diffusion part (shape [`M_DIFFUSION`], duration `dphi_c`), both
/// starting at the start of combustion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DoubleWiebe {
    pub soc: f64,
    pub dphi_c: f64,
    pub beta: f64,
}

impl DoubleWiebe {
    pub fn new(soc: f64, dphi_c: f64, beta: f64) -> Self {
        DoubleWiebe { soc, dphi_c, beta }
    }

    /// Burnt fraction [-].
    pub fn fraction(&self, phi: f64) -> f64 {
        self.fraction_and_rate(phi).0
    }

    /// Burn rate [1/deg CA].
    pub fn rate(&self, phi: f64) -> f64 {
        self.fraction_and_rate(phi).1
    }

    /// Burnt fraction [-] and burn rate [1/deg CA] together (they share their powers).
    pub fn fraction_and_rate(&self, phi: f64) -> (f64, f64) {
        if phi <= self.soc {
            return (0.0, 0.0);
        }
        let (xp, rp) = fraction_and_rate_of(phi - self.soc, DPHI_PREMIXED, M_PREMIXED);
        let (xd, rd) = fraction_and_rate_of(phi - self.soc, self.dphi_c, M_DIFFUSION);
        (
            self.beta * xp + (1.0 - self.beta) * xd,
            self.beta * rp + (1.0 - self.beta) * rd,
        )
    }

    /// The angle where the burnt fraction reaches `x` (0 < x < 0.999) [deg CA]. The sum of two
    /// Wiebes has no closed-form inverse: Newton's method on the monotone fraction, started at the
    /// closed-form inverse of the diffusion part and kept inside a shrinking bracket (bisection
    /// when a step leaves it); converged to 1e-12 deg CA.
    pub fn angle_at(&self, x: f64) -> f64 {
        let (mut lo, mut hi) = (self.soc, self.end());
        let mut phi = angle(x, self.soc, self.dphi_c, M_DIFFUSION).clamp(lo, hi);
        for _ in 0..100 {
            let (f, r) = self.fraction_and_rate(phi);
            let g = f - x;
            if g < 0.0 {
                lo = phi
            } else {
                hi = phi
            }
            let newton = phi - g / r;
            let next = if r > 0.0 && newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            if (next - phi).abs() < 1e-12 || hi - lo < 1e-12 {
                return next;
            }
            phi = next;
        }
        phi
    }

    /// The angle where combustion is practically over (x_b = 0.999) [deg CA].
    pub fn end(&self) -> f64 {
        self.soc + self.dphi_c.max(DPHI_PREMIXED)
    }
}

/// Fraction and rate of one Wiebe at `theta` = phi - phi_SOC > 0.
fn fraction_and_rate_of(theta: f64, dphi: f64, m: f64) -> (f64, f64) {
    let y = theta / dphi;
    if y > 3.0 {
        // exp(-a y^(m+1)) < 1e-15 for m >= 0.5: burnt out.
        return (1.0, 0.0);
    }
    let y_m = if m == 2.0 {
        y * y
    } else if m == 0.5 {
        y.sqrt()
    } else {
        y.powf(m)
    };
    let e = (-WIEBE_A * y_m * y).exp();
    (1.0 - e, WIEBE_A * (m + 1.0) / dphi * y_m * e)
}

/// Premixed fraction of the double Wiebe from the ignition delay in deg CA:
/// beta = 0.3 tau/(tau + 6) [assumed, mvem-anchors 6.2: 5-20 % of the fuel, larger at a long delay].
pub fn premixed_fraction(tau_deg: f64) -> f64 {
    0.3 * tau_deg.max(0.0) / (tau_deg.max(0.0) + 6.0)
}

/// Reference of the duration recipe: 50 deg CA at 30 mg/cycle, 1200 bar, 20.95 % O2 and
/// 2000 rpm on the light-duty engine (mvem-anchors 6.2).
pub const DPHI_REF: f64 = 50.0;
const M_F_REF_LD: f64 = 30e-6;
const V_CYL_LD: f64 = 0.4978e-3;
const P_F_REF: f64 = 1.2e8;
const X_O2_REF_PCT: f64 = 20.95;
/// Mean piston speed of 2000 rpm on the light-duty engine (S = 92 mm) [m/s].
const C_M_REF: f64 = 6.133;

/// Ground-truth duration of the main Wiebe Delta phi_c [deg CA] (mvem-anchors 6.2 recipe):
/// Delta phi_ref (m_f/m_f,ref)^0.5 (p_f,ref/p_f)^0.25 (X_O2,ref/X_O2)^0.5 (n/n_ref)^0.3 h(lambda_O2).
///
/// Two readings made here [assumed]: the reference fuel scales with the cylinder displacement
/// and the reference speed with the mean piston speed, so the heavy-duty engine burns like the
/// light-duty one at equal specific load and piston speed; and the factor
/// h = 1 + 0.4 exp(-3 (lambda_O2 - 1)) slows the late diffusion burn when the charge runs short of
/// oxygen (thesis 6.3, Fig. 6.6: "due to the smaller amount of air mass in the cylinder, the
/// combustion process takes longer during the transient phase").
pub fn burn_duration(
    geo: &EngineGeometry,
    charge: &Charge,
    x_o2_mole_pct: f64,
    lambda_o2: f64,
) -> f64 {
    let m_f_ref = M_F_REF_LD * geo.cylinder_displacement() / V_CYL_LD;
    let c_m = geo.mean_piston_speed(charge.n_e).max(0.5);
    let starvation = 1.0 + 0.4 * (-3.0 * (lambda_o2 - 1.0)).exp();
    DPHI_REF
        * (charge.m_f_cyc.max(0.2e-6) / m_f_ref).sqrt()
        * (P_F_REF / charge.p_f.max(1e7)).powf(0.25)
        * (X_O2_REF_PCT / x_o2_mole_pct.max(5.0)).sqrt()
        * (c_m / C_M_REF).powf(0.3)
        * starvation.min(3.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// mvem-anchors 6.2: fractions of Delta phi_c for m = 0.5, 1, 2.
    #[test]
    fn inverse_matches_the_anchor_fraction_table() {
        let table = [
            (0.5, [0.0381, 0.0615, 0.2159, 0.4807, 0.5729]),
            (1.0, [0.0862, 0.1235, 0.3168, 0.5773, 0.6585]),
            (2.0, [0.1951, 0.2480, 0.4647, 0.6934, 0.7569]),
        ];
        for (m, row) in table {
            for (x, want) in [0.05, 0.10, 0.50, 0.90, 0.95].into_iter().zip(row) {
                let got = angle(x, 0.0, 1.0, m);
                assert!((got - want).abs() < 1e-4, "m {m} x {x}: {got} vs {want}");
                assert!((fraction(got, 0.0, 1.0, m) - x).abs() < 1e-12);
            }
        }
        assert!((fraction(1.0, 0.0, 1.0, 1.0) - 0.999).abs() < 1e-5);
    }

    #[test]
    fn rate_is_the_derivative_of_the_fraction_and_integrates_to_one() {
        let w = DoubleWiebe::new(-3.0, 45.0, 0.12);
        let h = 1e-5;
        for phi in [-2.0, 0.0, 2.0, 10.0, 30.0] {
            let fd = (w.fraction(phi + h) - w.fraction(phi - h)) / (2.0 * h);
            assert!(
                (fd - w.rate(phi)).abs() < 1e-7 * w.rate(phi).max(1.0),
                "{phi}"
            );
        }
        let n = 20_000;
        let d = (w.end() + 20.0 - w.soc) / n as f64;
        let total: f64 = (0..n)
            .map(|i| w.rate(w.soc + (i as f64 + 0.5) * d) * d)
            .sum();
        assert!((total - 1.0).abs() < 2e-3, "{total}");
    }

    #[test]
    fn double_wiebe_inverse_reduces_to_the_closed_form_without_premixed_part() {
        let w = DoubleWiebe::new(-2.0, 50.0, 0.0);
        for x in [0.01, 0.1, 0.5, 0.9, 0.95] {
            assert!((w.angle_at(x) - angle(x, -2.0, 50.0, M_DIFFUSION)).abs() < 1e-8);
        }
        let w = DoubleWiebe::new(-2.0, 50.0, 0.15);
        let b = [0.01, 0.05, 0.1, 0.5, 0.9, 0.95].map(|x| w.angle_at(x));
        assert!(b.windows(2).all(|p| p[0] < p[1]), "{b:?}");
        assert!((w.fraction(b[3]) - 0.5).abs() < 1e-9);
    }

    #[test]
    fn recipe_reference_and_trends() {
        let geo = EngineGeometry::light_duty();
        let c = Charge {
            n_e: 2000.0,
            m_f_cyc: 30e-6,
            p_ivc: 1.5e5,
            temp_ivc: 320.0,
            m_e: 900e-6,
            x_bg: 0.0,
            p_f: 1.2e8,
            u_soi: -2.0,
        };
        // At the reference with plenty of oxygen (h -> 1) the duration is Delta phi_ref.
        let d = burn_duration(&geo, &c, 20.95, 50.0);
        assert!((d - 50.0).abs() < 0.05, "{d}");
        assert!(
            burn_duration(&geo, &Charge { p_f: 1.8e8, ..c }, 20.95, 2.0)
                < burn_duration(&geo, &c, 20.95, 2.0)
        );
        assert!(burn_duration(&geo, &c, 17.0, 2.0) > burn_duration(&geo, &c, 20.95, 2.0));
        assert!(burn_duration(&geo, &c, 20.95, 1.1) > 1.2 * burn_duration(&geo, &c, 20.95, 2.5));
        // The heavy-duty engine at equal fuel per displacement and equal piston speed.
        let hd = EngineGeometry::heavy_duty();
        let scale = hd.cylinder_displacement() / geo.cylinder_displacement();
        let c_hd = Charge {
            m_f_cyc: 30e-6 * scale,
            n_e: 2000.0 * geo.stroke / hd.stroke,
            ..c
        };
        assert!((burn_duration(&hd, &c_hd, 20.95, 50.0) - d).abs() < 0.05);
        assert!((premixed_fraction(6.0) - 0.15).abs() < 1e-15 && premixed_fraction(-1.0) == 0.0);
        // B10-B90 of 20-30 deg CA at the reference (mvem-anchors 6.2).
        let b10_90 = angle(0.9, 0.0, d, M_DIFFUSION) - angle(0.1, 0.0, d, M_DIFFUSION);
        assert!((20.0..30.0).contains(&b10_90), "{b10_90}");
    }
}
