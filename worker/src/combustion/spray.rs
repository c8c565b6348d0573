//! Spray: Siebers liquid length, Siebers-Higgins lift-off length, the equivalence ratio at
//! lift-off (mvem-anchors 6.3) and the injection duration.

use super::EngineGeometry;
use super::charge::M_AIR;

/// Liquid fuel density at the nozzle [kg/m^3] (diesel, also the rail model's rho_f).
pub const RHO_FUEL: f64 = 830.0;
/// Siebers' spray constants: a = 0.66, b = 0.41, area contraction C_a = 0.86, spreading
/// constant c_theta = 0.26 (nozzle specific; Siebers 1999, SAE 1999-01-0528).
const SIEBERS_A: f64 = 0.66;
const SIEBERS_B: f64 = 0.41;
const C_AREA: f64 = 0.86;
const C_THETA: f64 = 0.26;
/// Velocity coefficient of the nozzle, U = C_v sqrt(2 dp / rho_f) [assumed].
const C_VELOCITY: f64 = 0.9;
/// Stoichiometric O2 per fuel mass of the lift-off correlation [kg/kg] (Z_st = 0.063 in air).
const S_O2: f64 = 3.45;

/// Single-component surrogate for vaporisation: n-dodecane. Molar mass [kg/mol], normal
/// boiling point [K], critical point [K], [Pa], heat of vaporisation at the boiling point
/// [J/kg], liquid heat capacity [J/(kg K)], fuel temperature at the nozzle [K] [assumed].
const M_FUEL: f64 = 170.33e-3;
const T_BOIL: f64 = 489.5;
const T_CRIT: f64 = 658.1;
const P_BOIL: f64 = 101_325.0;
const P_CRIT: f64 = 18.2e5;
const H_VAP_BOIL: f64 = 256e3;
const CP_LIQUID: f64 = 2400.0;
const T_FUEL: f64 = 363.0;

/// Spray quantities at the state of the cylinder gas at start of injection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spray {
    /// Liquid length [m].
    pub liquid_length: f64,
    /// Lift-off length [m].
    pub lift_off_length: f64,
    /// Relative air/fuel ratio at the lift-off length, 1/phi_H [-].
    pub lambda_lift_off: f64,
}

impl Spray {
    /// `temp_a` [K], `rho_a` [kg/m^3]: cylinder gas at SOI; `dp` = rail minus cylinder pressure
    /// [Pa]; `y_o2`: O2 mass fraction of the cylinder gas [-].
    pub fn at(geo: &EngineGeometry, temp_a: f64, rho_a: f64, dp: f64, y_o2: f64) -> Self {
        let d = geo.nozzle_diameter;
        let p_a = rho_a * (8.3145 / M_AIR) * temp_a;
        let (lift_off, lambda_lift_off) = Self::lift_off_at(geo, temp_a, rho_a, dp, y_o2);
        Spray {
            liquid_length: liquid_length(temp_a, p_a, rho_a, d),
            lift_off_length: lift_off,
            lambda_lift_off,
        }
    }

    /// The lift-off length [m] and lambda there [-] of [`Self::at`] alone.
    pub fn lift_off_at(
        geo: &EngineGeometry,
        temp_a: f64,
        rho_a: f64,
        dp: f64,
        y_o2: f64,
    ) -> (f64, f64) {
        let d = geo.nozzle_diameter;
        let lift_off = lift_off_length(temp_a, rho_a, d, jet_velocity(dp), y_o2);
        (lift_off, lambda_at_lift_off(lift_off, rho_a, d, y_o2))
    }
}

/// Spreading half-angle tan(theta/2) = c_theta [(rho_a/rho_f)^0.19 - 0.0043 sqrt(rho_f/rho_a)]
/// (Siebers 1999).
pub fn tan_half_angle(rho_a: f64) -> f64 {
    C_THETA * ((rho_a / RHO_FUEL).powf(0.19) - 0.0043 * (RHO_FUEL / rho_a).sqrt())
}

/// Spray length scale x+ = sqrt(rho_f/rho_a) sqrt(C_a) d / (a tan(theta/2)) [m] (Naber-Siebers).
fn length_scale(rho_a: f64, d: f64) -> f64 {
    (RHO_FUEL / rho_a).sqrt() * C_AREA.sqrt() * d / (SIEBERS_A * tan_half_angle(rho_a))
}

/// Jet velocity U = C_v sqrt(2 dp / rho_f) [m/s], `dp` [Pa] floored at 10 bar.
pub fn jet_velocity(dp: f64) -> f64 {
    C_VELOCITY * (2.0 * dp.max(1e6) / RHO_FUEL).sqrt()
}

/// Vapour pressure of the surrogate [Pa]: ln p = A - B/T through the normal boiling point and
/// the critical point (Clausius-Clapeyron with constant heat of vaporisation).
fn vapour_pressure(t: f64) -> f64 {
    let b = (P_CRIT / P_BOIL).ln() / (1.0 / T_BOIL - 1.0 / T_CRIT);
    P_BOIL * (b * (1.0 / T_BOIL - 1.0 / t)).exp()
}

/// Heat of vaporisation by Watson's relation h_v = h_v,b ((T_c - T)/(T_c - T_b))^0.38 [J/kg].
fn heat_of_vaporisation(t: f64) -> f64 {
    H_VAP_BOIL * ((T_CRIT - t).max(0.0) / (T_CRIT - T_BOIL)).powf(0.38)
}

/// Sensible enthalpy of the ambient gas with c_p = 948 + 0.19 T J/(kg K) [J/kg].
fn enthalpy_gas(t: f64) -> f64 {
    948.0 * t + 0.095 * t * t
}

/// Siebers (1999) liquid length [m]:
/// L = (b/a) sqrt(rho_f/rho_a) sqrt(C_a) d / tan(theta/2) sqrt((2/B + 1)^2 - 1), with
/// B = p_s(T_s) M_f / ((p_a - p_s(T_s)) M_a) at the saturation temperature T_s of the adiabatic
/// mixing balance h_a(T_a) - h_a(T_s) = B [h_f(T_s) - h_f(T_f)] (ideal gas, Z = 1), solved by
/// regula falsi. `temp_a` [K], `p_a` [Pa], `rho_a` [kg/m^3], `d` [m].
pub fn liquid_length(temp_a: f64, p_a: f64, rho_a: f64, d: f64) -> f64 {
    let (_, b) = saturation(temp_a, p_a);
    let x = 2.0 / b + 1.0;
    SIEBERS_B / SIEBERS_A * (RHO_FUEL / rho_a).sqrt() * C_AREA.sqrt() * d / tan_half_angle(rho_a)
        * (x * x - 1.0).sqrt()
}

/// Saturation temperature T_s [K] and fuel/ambient mass ratio B [-] of Siebers' mixing balance
/// for ambient gas at `temp_a` [K] and `p_a` [Pa].
pub fn saturation(temp_a: f64, p_a: f64) -> (f64, f64) {
    let ratio = |t: f64| {
        let ps = vapour_pressure(t).min(0.999 * p_a);
        ps * M_FUEL / ((p_a - ps) * M_AIR)
    };
    let excess = |t: f64| {
        enthalpy_gas(temp_a)
            - enthalpy_gas(t)
            - ratio(t) * (CP_LIQUID * (t - T_FUEL) + heat_of_vaporisation(t))
    };
    let t_sat = (vapour_pressure_inverse(0.999 * p_a)).min(T_CRIT);
    let (mut lo, mut hi) = (T_FUEL, t_sat.min(temp_a).max(T_FUEL + 1.0));
    let (mut g_lo, mut g_hi) = (excess(lo), excess(hi));
    if g_hi > 0.0 {
        return (hi, ratio(hi));
    }
    // Illinois regula falsi: the bracket shrinks superlinearly to 1e-9 K.
    let mut side = 0;
    for _ in 0..100 {
        let t = (lo * g_hi - hi * g_lo) / (g_hi - g_lo);
        let g = excess(t);
        if g > 0.0 {
            (lo, g_lo) = (t, g);
            if side == 1 {
                g_hi *= 0.5;
            }
            side = 1;
        } else {
            (hi, g_hi) = (t, g);
            if side == -1 {
                g_lo *= 0.5;
            }
            side = -1;
        }
        if hi - lo < 1e-9 || g == 0.0 {
            break;
        }
    }
    let t_s = 0.5 * (lo + hi);
    (t_s, ratio(t_s))
}

/// Temperature at which the surrogate's vapour pressure is `p` [K].
fn vapour_pressure_inverse(p: f64) -> f64 {
    let b = (P_CRIT / P_BOIL).ln() / (1.0 / T_BOIL - 1.0 / T_CRIT);
    1.0 / (1.0 / T_BOIL - (p / P_BOIL).ln() / b)
}

/// Stoichiometric mixture fraction Z_st = Y_O2/(Y_O2 + s_O2) [-], Y_O2 floored at 0.01.
pub fn stoich_mixture_fraction(y_o2: f64) -> f64 {
    let y = y_o2.max(0.01);
    y / (y + S_O2)
}

/// Siebers-Higgins (2001) lift-off length with the O2 effect of Siebers, Higgins & Pickett
/// (2002): H[mm] = 7.04e8 T_a^-3.74 rho_a^-0.85 d[um]^0.34 U Z_st^-1, returned in m. `d` [m]
/// is converted to um (mvem-anchors 6.3 units note: with d in mm H comes out ~10x too small).
pub fn lift_off_length(temp_a: f64, rho_a: f64, d: f64, u: f64, y_o2: f64) -> f64 {
    let h_mm = 7.04e8 * temp_a.powf(-3.74) * rho_a.powf(-0.85) * (d * 1e6).powf(0.34) * u
        / stoich_mixture_fraction(y_o2);
    h_mm * 1e-3
}

/// Relative air/fuel ratio of the spray at the lift-off length, the thesis's lambda_co
/// ("air/fuel ratio of initial combustion") read as 1/phi_H with the cross-sectional average
/// equivalence ratio of Naber-Siebers / Pickett-Siebers:
/// phi(x) = 2 (A/F)_st / (sqrt(1 + 16 (x/x+)^2) - 1), (A/F)_st = s_O2/Y_O2 of the cylinder gas.
/// The premixed flame at the lift-off length is where initial (diffusion-flame) combustion sets
/// in, so its mixture is the natural reading [assumed].
pub fn lambda_at_lift_off(lift_off: f64, rho_a: f64, d: f64, y_o2: f64) -> f64 {
    let x = lift_off / length_scale(rho_a, d);
    let afr_st = S_O2 / y_o2.max(0.01);
    ((1.0 + 16.0 * x * x).sqrt() - 1.0) / (2.0 * afr_st)
}

/// Injection duration t = m_f / (n_holes C_d (pi/4) d^2 sqrt(2 rho_f dp)) [s] for `m_f` [kg]
/// per cylinder and cycle and `dp` [Pa] across the nozzle (floored at 10 bar).
pub fn injection_duration(geo: &EngineGeometry, m_f: f64, dp: f64) -> f64 {
    let area = geo.nozzle_holes as f64 * std::f64::consts::PI / 4.0 * geo.nozzle_diameter.powi(2);
    m_f.max(0.0) / (geo.nozzle_discharge * area * (2.0 * RHO_FUEL * dp.max(1e6)).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lift_off_matches_the_anchor_check() {
        // mvem-anchors 6.3: 900 K, 30 kg/m^3, 120 um, 540 m/s, air -> 15 mm.
        let h = lift_off_length(900.0, 30.0, 120e-6, 540.0, 0.2315);
        assert!((h - 15.2e-3).abs() < 0.2e-3, "{h}");
        // Less O2 -> longer lift-off (Z_st^-1), faster jet -> longer.
        assert!(lift_off_length(900.0, 30.0, 120e-6, 540.0, 0.18) > h);
        assert!(lift_off_length(900.0, 30.0, 120e-6, 600.0, 0.2315) > h);
        assert!((stoich_mixture_fraction(0.2315) - 0.0629).abs() < 1e-3);
    }

    #[test]
    fn liquid_length_range_and_trends_of_siebers() {
        // mvem-anchors 6.3: L about 10-25 mm for d 0.1-0.15 mm at 800-1000 K and 15-40 kg/m^3.
        let p = |t: f64, rho: f64| rho * (8.3145 / M_AIR) * t;
        for (t, rho, d) in [
            (800.0, 15.0, 0.15e-3),
            (900.0, 30.0, 0.12e-3),
            (1000.0, 40.0, 0.10e-3),
        ] {
            let l = liquid_length(t, p(t, rho), rho, d);
            assert!((5e-3..35e-3).contains(&l), "{t} {rho} {d}: {l}");
        }
        let l0 = liquid_length(900.0, p(900.0, 30.0), 30.0, 0.12e-3);
        assert!((10e-3..25e-3).contains(&l0), "{l0}");
        assert!(
            liquid_length(1000.0, p(1000.0, 30.0), 30.0, 0.12e-3) < l0,
            "hotter -> shorter"
        );
        assert!(
            liquid_length(900.0, p(900.0, 40.0), 40.0, 0.12e-3) < l0,
            "denser -> shorter"
        );
        let l_wide = liquid_length(900.0, p(900.0, 30.0), 30.0, 0.24e-3);
        assert!((l_wide / l0 - 2.0).abs() < 1e-9, "proportional to d");
    }

    #[test]
    fn saturation_balance_is_satisfied() {
        for (ta, pa) in [(700.0, 40e5), (900.0, 80e5), (1100.0, 120e5)] {
            let (ts, b) = saturation(ta, pa);
            let gained = enthalpy_gas(ta) - enthalpy_gas(ts);
            let spent = b * (CP_LIQUID * (ts - T_FUEL) + heat_of_vaporisation(ts));
            assert!(
                (gained - spent).abs() < 1e-6 * gained,
                "{ta} {pa}: {gained} vs {spent}"
            );
            let pv = vapour_pressure(ts);
            assert!((b - pv * M_FUEL / ((pa - pv) * M_AIR)).abs() < 1e-12);
            assert!(ts > T_FUEL && ts < ta.min(T_CRIT), "{ts}");
        }
        // Clausius-Clapeyron line through the boiling and critical points.
        assert!((vapour_pressure(T_BOIL) / P_BOIL - 1.0).abs() < 1e-12);
        assert!((vapour_pressure(T_CRIT) / P_CRIT - 1.0).abs() < 1e-12);
        assert!((vapour_pressure_inverse(5e5) - 560.0).abs() < 20.0);
        // Hotter ambient -> more fuel vaporised at saturation -> shorter liquid length.
        assert!(saturation(1000.0, 80e5).1 > saturation(900.0, 80e5).1);
    }

    #[test]
    fn equivalence_ratio_at_lift_off_and_injection_duration() {
        // 15 mm lift-off in air at 30 kg/m^3 with a 0.12 mm hole: phi_H of a few (sooting
        // conventional diesel, Pickett & Siebers 2004: about 2-4).
        let lam = lambda_at_lift_off(15e-3, 30.0, 0.12e-3, 0.2315);
        assert!((0.2..0.5).contains(&lam), "{lam}");
        assert!(lambda_at_lift_off(25e-3, 30.0, 0.12e-3, 0.2315) > lam);
        // 30 mg through 8 x 0.12 mm holes at 1200 bar: about 1 ms.
        let geo = super::super::EngineGeometry::light_duty();
        let t = injection_duration(&geo, 30e-6, 1.2e8);
        let want = 30e-6
            / (0.75 * 8.0 * std::f64::consts::PI / 4.0
                * geo.nozzle_diameter.powi(2)
                * (2.0 * 830.0 * 1.2e8f64).sqrt());
        assert!(
            (t - want).abs() < 1e-12 && (0.8e-3..1.2e-3).contains(&t),
            "{t}"
        );
    }
}
