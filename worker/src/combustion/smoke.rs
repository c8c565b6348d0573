//! Filter smoke number to soot mass (mvem-anchors 6.5 c).

/// Standard reference conditions of the exhaust volume: 273.15 K, 101 325 Pa.
use crate::ad::Real;

pub const T_STD: f64 = 273.15;
pub const P_STD: f64 = 101_325.0;
/// Molar mass of diesel exhaust [kg/mol] (lean exhaust is close to air).
const M_EXHAUST: f64 = 28.9e-3;

/// Soot concentration [mg/m^3] from the filter smoke number by the AVL 415 correlation
/// (Christian et al., MTZ 54, 1993): C = (1/0.405) 4.95 FSN exp(0.38 FSN), valid for FSN <= ~8.
/// The volume is exhaust at standard conditions ([`T_STD`], [`P_STD`]) [assumed: the
/// correlation's convention, mvem-anchors 6.5 c asks to confirm 0 vs 25 deg C].
pub fn soot_concentration<T: Real>(fsn: T) -> T {
    let f = fsn.max(0.0);
    f * (4.95 / 0.405) * (f * 0.38).exp()
}

/// Exhaust volume flow at standard conditions [m^3/s] for an exhaust mass flow [kg/s]
/// (ideal gas, rho_std = p_std M / (R T_std) = 1.29 kg/m^3).
pub fn exhaust_volume_flow_std<T: Real>(exhaust_mass_flow: T) -> T {
    exhaust_mass_flow / (P_STD * M_EXHAUST / (8.3145 * T_STD))
}

/// PM (soot) mass flow [kg/s] from the filter smoke number and the exhaust volume flow at
/// standard conditions [m^3/s]: m_PM = C_soot(FSN) V_std, with C in mg/m^3 converted to kg/m^3.
pub fn pm_mass_flow<T: Real>(fsn: T, exhaust_volume_flow_std: T) -> T {
    soot_concentration(fsn) * 1e-6 * exhaust_volume_flow_std
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn avl_correlation_matches_the_anchor_table() {
        for (fsn, want) in [
            (0.5, 7.4),
            (1.0, 17.9),
            (2.0, 52.3),
            (3.0, 114.6),
            (5.0, 408.6),
        ] {
            let c = soot_concentration(fsn);
            assert!((c - want).abs() < 0.06, "FSN {fsn}: {c} vs {want}");
        }
        assert_eq!(soot_concentration(0.0), 0.0);
    }

    #[test]
    fn benz_load_step_sanity_anchor() {
        // mvem-anchors 6.5 c: 197 g of exhaust at FSN 2 is about 0.152 m^3 and about 7.6-8 mg PM
        // (Benz Table 7.5: 7.63 mg); a 1 s window with 197 g/s gives the same number.
        let v = exhaust_volume_flow_std(0.197);
        assert!((v - 0.152).abs() < 0.002, "{v}");
        let m = pm_mass_flow(2.0, v) * 1e6;
        assert!((7.5..8.2).contains(&m), "{m} mg");
    }
}
