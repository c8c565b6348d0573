//! Ground-truth engine-out emissions of the virtual engines (mvem-anchors 6.4 b, 6.5 a).

use serde::{Deserialize, Serialize};

use super::{Charge, Combustion};

/// Engine-out NOx and smoke of one operating point or sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Emissions {
    /// NOx emission index [g NOx (as NO2) per kg fuel], the thesis's scaled NOx mu_NOx.
    pub ei_nox: f64,
    /// Filter smoke number [-] (AVL 415 range 0.002-8).
    pub fsn: f64,
}

impl Emissions {
    /// The docs/data-format.md output columns, in the order of [`Self::values`].
    pub const COLUMNS: [&'static str; 2] = ["nox", "pm"];

    /// `nox` NOx mass flow [kg/s] for the fuel mass flow `m_f` [kg/s], and `pm` the FSN [-].
    pub fn values(&self, m_f: f64) -> [f64; 2] {
        [self.nox_mass_flow(m_f), self.fsn]
    }

    /// NOx mass flow [kg/s] for the fuel mass flow `m_f` [kg/s] (the `nox` column).
    pub fn nox_mass_flow(&self, m_f: f64) -> f64 {
        self.ei_nox * 1e-3 * m_f
    }
}

/// NOx reference: 20 g/kg at 20.95 % O2, phi_B50 10 deg CA aTDC, 320 K, 1200 bar, lambda 2
/// (mvem-anchors 6.4 b, except k_O2, see [`emissions`]).
const EI_NOX_REF: f64 = 20.0;
const K_O2: f64 = 0.5;
const X_O2_REF_PCT: f64 = 20.95;
const K_PHI: f64 = 0.06;
const PHI_B50_REF: f64 = 10.0;
const K_TEMP: f64 = 2.0;
const TEMP_REF: f64 = 320.0;
const K_RAIL_NOX: f64 = 0.3;
const P_RAIL_REF: f64 = 1.2e8;
const LAMBDA_NOX_REF: f64 = 2.0;

/// Smoke reference: FSN 1.5 at lambda_O2 1.5, 1200 bar, Delta phi_c 50 deg CA and phi_H 3
/// (mvem-anchors 6.5 a, except c_p, see [`emissions`]).
const FSN_REF: f64 = 1.5;
const C_LAMBDA: f64 = 2.5;
const LAMBDA_O2_REF: f64 = 1.5;
const C_RAIL_FSN: f64 = 1.2;
const C_DURATION: f64 = 1.0;
const DPHI_C_REF: f64 = 50.0;
const C_LIFT_OFF: f64 = 0.5;
const PHI_H_REF: f64 = 3.0;
/// AVL 415 smoke-meter range.
pub const FSN_MIN: f64 = 0.002;
pub const FSN_MAX: f64 = 8.0;

/// Ground-truth engine-out emissions.
///
/// **True inputs.** NOx: the O2 mole fraction of the charge X_O2 [%] (`comb.x_o2_mole_pct`,
/// from `charge.x_bg`), the combustion centre phi_B50 [deg CA aTDC], the charge temperature at IVC
/// T_ivc [K] (`charge.temp_ivc`, standing in for the intake temperature T_2), the rail pressure
/// p_f [Pa], and the exhaust (global) air/fuel ratio `lambda` [-]. FSN: the oxygen-based
/// excess-air ratio of the charge lambda_O2 (`comb.lambda_o2`), p_f, the main Wiebe duration
/// Delta phi_c (`comb.dphi_c`), and the equivalence ratio at the lift-off length
/// phi_H = 1/lambda_co (`comb.lambda_co`). Nothing else enters.
///
/// NOx (mvem-anchors 6.4 b):
/// EI = EI_ref exp(k_O2 (X_O2 - 20.95)) exp(k_phi (10 - phi_B50)) (T_ivc/320)^2 (p_f/1200 bar)^0.3 g(lambda),
/// with k_O2 = 0.5 per %-point (the anchor's 0.4 gives only -35 % for 10 % EGR; 0.5 gives the
/// halving of thesis Fig. 6.9), k_phi = 0.06 per deg CA.
/// FSN (mvem-anchors 6.5 a):
/// FSN = 1.5 exp(-2.5 (lambda_O2 - 1.5)) (1200 bar/p_f)^1.2 (Delta phi_c/50)^1 (phi_H/3)^0.5,
/// with c_p = 1.2 instead of 1.5 because the lift-off factor carries part of the rail-pressure
/// effect (together still about half the soot for +50 % rail pressure).
///
/// **Structural twists** (mvem-anchors 9.11, so that a model fitted on these data is not
/// trivially exact): NOx carries the Zeldovich post-flame oxygen factor
/// g = sqrt(o(lambda)/o(2)), o(lambda) = softplus(lambda - 1)/lambda, the excess O2 per exhaust
/// mass, which [O2]^0.5 in the thermal-NO rate (Heywood 11.8) makes enter as a square root; it
/// is what makes NOx fall below its quasi-static value when lambda is low in the turbo lag
/// (thesis 6.3, "reduced amount of oxygen available during combustion"). FSN carries the
/// lift-off equivalence ratio phi_H (Pickett & Siebers: a richer lift-off mixture forms more
/// soot), which couples charge temperature, density, rail pressure and O2 in a way none of the
/// Table 5.1 columns gives as a product. Finally the smoke meter saturates smoothly:
/// FSN = FSN_MIN + s (FSN_MAX - FSN_MIN)/FSN_MAX with s = f/(1 + (f/FSN_MAX)^4)^(1/4) of the raw
/// value f, so FSN stays in [0.002, 8] without a kink. `lambda` is clamped to [0.1, 100]
/// (a fuel cut reports an infinite lambda).
pub fn emissions(charge: &Charge, comb: &Combustion, lambda: f64) -> Emissions {
    emissions_of(
        charge,
        comb.x_o2_mole_pct,
        comb.phi_b50,
        comb.lambda_o2,
        comb.dphi_c,
        comb.lambda_co,
        lambda,
    )
}

/// [`emissions`] from the combustion variables it reads.
pub(crate) fn emissions_of(
    charge: &Charge,
    x_o2_mole_pct: f64,
    phi_b50: f64,
    lambda_o2: f64,
    dphi_c: f64,
    lambda_co: f64,
    lambda: f64,
) -> Emissions {
    let charge = &charge.bounded();
    let lambda = lambda.clamp(0.1, 100.0);
    let post_flame_o2 = (excess_oxygen(lambda) / excess_oxygen(LAMBDA_NOX_REF)).sqrt();
    let ei_nox = EI_NOX_REF
        * (K_O2 * (x_o2_mole_pct - X_O2_REF_PCT)).exp()
        * (K_PHI * (PHI_B50_REF - phi_b50)).exp()
        * (charge.temp_ivc / TEMP_REF).powf(K_TEMP)
        * (charge.p_f.max(1e7) / P_RAIL_REF).powf(K_RAIL_NOX)
        * post_flame_o2;

    let phi_h = 1.0 / lambda_co.max(1e-3);
    let raw = FSN_REF
        * (-C_LAMBDA * (lambda_o2 - LAMBDA_O2_REF)).exp()
        * (P_RAIL_REF / charge.p_f.max(1e7)).powf(C_RAIL_FSN)
        * (dphi_c / DPHI_C_REF).powf(C_DURATION)
        * (phi_h / PHI_H_REF).powf(C_LIFT_OFF);
    Emissions {
        ei_nox,
        fsn: smoke_meter(raw),
    }
}

/// Excess O2 per exhaust mass, up to a constant: softplus(lambda - 1)/lambda with a 0.05 width,
/// so it is smooth and positive through lambda = 1.
fn excess_oxygen(lambda: f64) -> f64 {
    let eps = 0.05;
    let z = (lambda - 1.0) / eps;
    let softplus = if z > 30.0 { z } else { z.exp().ln_1p() };
    eps * softplus / lambda.max(0.1)
}

/// Smooth saturation of a raw smoke number into the meter range [FSN_MIN, FSN_MAX].
fn smoke_meter(raw: f64) -> f64 {
    let f = raw.max(0.0);
    let s = f / (1.0 + (f / FSN_MAX).powi(4)).powf(0.25);
    FSN_MIN + s * (FSN_MAX - FSN_MIN) / FSN_MAX
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoke_meter_stays_in_range_and_is_near_identity_mid_range() {
        for raw in [0.0, 1e-6, 0.1, 1.0, 3.0, 8.0, 20.0, 1e6] {
            let f = smoke_meter(raw);
            assert!((FSN_MIN..=FSN_MAX).contains(&f), "{raw}: {f}");
        }
        assert!((smoke_meter(1.0) - 1.0).abs() < 0.003);
        assert!(smoke_meter(20.0) > smoke_meter(10.0));
    }

    use crate::combustion::{EngineGeometry, combustion};

    /// A charge and combustion set to the reference of both formulas.
    fn reference() -> (Charge, Combustion) {
        let geo = EngineGeometry::light_duty();
        let c = Charge {
            n_e: 2000.0,
            m_f_cyc: 30e-6,
            p_ivc: 1.6e5,
            temp_ivc: 320.0,
            m_e: 800e-6,
            x_bg: 0.0,
            p_f: 1.2e8,
            u_soi: -2.0,
        };
        let k = combustion(&c, &geo);
        let k = Combustion {
            x_o2_mole_pct: 20.95,
            phi_b50: 10.0,
            lambda_o2: 1.5,
            dphi_c: 50.0,
            lambda_co: 1.0 / 3.0,
            ..k
        };
        (c, k)
    }

    #[test]
    fn nox_formula_hand_checked() {
        let (c, k) = reference();
        let e0 = emissions(&c, &k, 2.0).ei_nox;
        assert!((e0 - 20.0).abs() < 1e-12, "{e0}");
        let ei = |c: &Charge, k: &Combustion, l: f64| emissions(c, k, l).ei_nox / e0;
        // One %-point less O2: exp(-0.5); 5 deg CA later: exp(-0.3); 352 K: 1.1^2; 1800 bar: 1.5^0.3.
        let less_o2 = Combustion {
            x_o2_mole_pct: 19.95,
            ..k
        };
        assert!((ei(&c, &less_o2, 2.0) - (-0.5f64).exp()).abs() < 1e-12);
        assert!((ei(&c, &Combustion { phi_b50: 15.0, ..k }, 2.0) - (-0.3f64).exp()).abs() < 1e-12);
        assert!(
            (ei(
                &Charge {
                    temp_ivc: 352.0,
                    ..c
                },
                &k,
                2.0
            ) - 1.21)
                .abs()
                < 1e-12
        );
        assert!((ei(&Charge { p_f: 1.8e8, ..c }, &k, 2.0) - 1.5f64.powf(0.3)).abs() < 1e-12);
        // Post-flame oxygen twist: lambda 1.5 -> sqrt((0.5/1.5)/(1/2)) = 0.8165 (softplus ~ identity).
        assert!((ei(&c, &k, 1.5) - (2.0f64 / 3.0).sqrt()).abs() < 1e-5);
        assert!(ei(&c, &k, 0.9) < 0.15, "rich: little post-flame oxygen");
    }

    #[test]
    fn fsn_formula_hand_checked() {
        let (c, k) = reference();
        let f0 = emissions(&c, &k, 2.0).fsn;
        assert!(
            (f0 - smoke_meter(1.5)).abs() < 1e-12 && (f0 - 1.5).abs() < 0.01,
            "{f0}"
        );
        let raw = |c: &Charge, k: &Combustion| {
            let f = emissions(c, k, 2.0).fsn;
            // Undo the meter saturation (monotone) by bisection to compare raw values.
            let (mut lo, mut hi) = (0.0, 100.0);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if smoke_meter(mid) < f {
                    lo = mid
                } else {
                    hi = mid
                }
            }
            0.5 * (lo + hi) / 1.5
        };
        assert!(
            (raw(
                &c,
                &Combustion {
                    lambda_o2: 2.0,
                    ..k
                }
            ) - (-1.25f64).exp())
            .abs()
                < 1e-9
        );
        assert!((raw(&Charge { p_f: 1.8e8, ..c }, &k) - 1.5f64.powf(-1.2)).abs() < 1e-9);
        assert!((raw(&c, &Combustion { dphi_c: 60.0, ..k }) - 1.2).abs() < 1e-9);
        // Lift-off twist: phi_H 4 instead of 3 -> sqrt(4/3).
        assert!(
            (raw(
                &c,
                &Combustion {
                    lambda_co: 0.25,
                    ..k
                }
            ) - (4.0f64 / 3.0).sqrt())
            .abs()
                < 1e-9
        );
        // Anchor levels (mvem-anchors 6.5 a): about 3 at lambda_O2 1.25, 0.4 at 2, < 0.1 at 3.
        let at = |l: f64| emissions(&c, &Combustion { lambda_o2: l, ..k }, 2.0).fsn;
        assert!((at(1.25) - 2.8).abs() < 0.2 && (at(2.0) - 0.43).abs() < 0.03 && at(3.0) < 0.1);
    }

    #[test]
    fn output_columns_in_data_format_units() {
        let e = Emissions {
            ei_nox: 8.0,
            fsn: 1.2,
        };
        // 8 g/kg on 2 g/s of fuel is 16 mg/s.
        assert_eq!(e.values(2e-3), [16e-6, 1.2]);
    }

    #[test]
    fn excess_oxygen_is_smooth_and_positive() {
        assert!(excess_oxygen(0.8) > 0.0 && excess_oxygen(0.8) < 2e-3);
        assert!((excess_oxygen(2.0) - 0.5).abs() < 1e-9);
        assert!(excess_oxygen(1.2) < excess_oxygen(1.5));
    }
}
