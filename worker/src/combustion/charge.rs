//! The cylinder charge at intake valve closing and its composition (Table 5.1 "cylinder charge").

use serde::{Deserialize, Serialize};

use super::EngineGeometry;

/// O2 mass fraction of dry air [-].
pub const Y_O2_AIR: f64 = 0.2315;
/// Molar masses of air, O2, CO2 [kg/mol].
pub const M_AIR: f64 = 28.97e-3;
pub const M_O2: f64 = 32.00e-3;
pub const M_CO2: f64 = 44.01e-3;
/// Molar mass of stoichiometric burnt gas of a CH_1.8 fuel in air [kg/mol] (derived:
/// 1 CO2 + 0.9 H2O + 5.45 N2 per C atom, 213 g / 7.35 mol).
pub const M_BG: f64 = 28.96e-3;
/// Molar mass of the fuel per carbon atom, CH_1.8 [kg/mol] (sigma_0 = 14.5 for this fuel).
pub const M_FUEL_PER_C: f64 = 13.81e-3;

/// The cylinder charge and injection of one operating point (or one sample) at intake valve
/// closing. "Burnt gas" is stoichiometric combustion product (no O2), as in the MVEM receivers
/// (B.43-B.53) and thesis eq. (6.2); the rest of the charge is air.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Charge {
    /// Engine speed [rpm].
    pub n_e: f64,
    /// Injected fuel per cylinder and cycle [kg].
    pub m_f_cyc: f64,
    /// Pressure at IVC, about the intake manifold pressure p_2 [Pa].
    pub p_ivc: f64,
    /// Temperature at IVC [K].
    pub temp_ivc: f64,
    /// Cylinder charge per cylinder and cycle (fresh air + EGR + residual) [kg].
    pub m_e: f64,
    /// Burnt-gas mass fraction of the charge [-].
    pub x_bg: f64,
    /// Rail pressure [Pa].
    pub p_f: f64,
    /// Start of main injection [deg CA aTDC], negative = before TDC.
    pub u_soi: f64,
}

/// Mass and mole fractions of the charge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Composition {
    /// Air mass fraction x_air = 1 - x_bg [-].
    pub x_air: f64,
    /// O2 mass fraction x_O2 = Y_O2,air x_air [-].
    pub x_o2: f64,
    /// CO2 mass fraction x_CO2 = Y_CO2,bg x_bg [-] (ambient CO2 neglected).
    pub x_co2: f64,
    /// O2 mole fraction [%].
    pub x_o2_mole_pct: f64,
    /// Oxygen-based excess-air ratio lambda_O2 = m_O2 / (m_f sigma_0 Y_O2,air) [-]
    /// (mvem-anchors 6.5 a).
    pub lambda_o2: f64,
}

impl Composition {
    /// O2 mass fraction of the charge [-].
    pub fn y_o2(&self) -> f64 {
        self.x_o2
    }
}

/// CO2 mass fraction of stoichiometric burnt gas [-]: M_CO2 / M_fuel,C per kg fuel over
/// (1 + sigma_0) kg of products (0.206 for sigma_0 = 14.5).
pub fn y_co2_burnt_gas(stoich_afr: f64) -> f64 {
    M_CO2 / M_FUEL_PER_C / (1.0 + stoich_afr)
}

impl Charge {
    /// The charge at speed `n_e` [rpm] from (m_f_cyc, p_ivc, temp_ivc, m_e, x_bg, p_f, u_soi),
    /// in the units of the fields.
    pub fn from_values(n_e: f64, v: &[f64]) -> Charge {
        Charge {
            n_e,
            m_f_cyc: v[0],
            p_ivc: v[1],
            temp_ivc: v[2],
            m_e: v[3],
            x_bg: v[4],
            p_f: v[5],
            u_soi: v[6],
        }
    }

    /// The charge limited to where the correlations are defined: n_e >= 100 rpm, m_f >= 0,
    /// p_ivc >= 0.2 bar, 200 K <= T_ivc <= 600 K, m_e >= 1 mg, 0 <= x_bg <= 1, p_f >= 10 bar,
    /// -60 <= u_soi <= 40 deg CA aTDC. [`super::combustion`] applies it first, so a transient
    /// sample at the edge (fuel cut, a start-up state) still gives finite outputs.
    pub fn bounded(&self) -> Charge {
        Charge {
            n_e: self.n_e.max(100.0),
            m_f_cyc: self.m_f_cyc.max(0.0),
            p_ivc: self.p_ivc.max(2e4),
            temp_ivc: self.temp_ivc.clamp(200.0, 600.0),
            m_e: self.m_e.max(1e-6),
            x_bg: self.x_bg.clamp(0.0, 1.0),
            p_f: self.p_f.max(1e6),
            u_soi: self.u_soi.clamp(-60.0, 40.0),
        }
    }

    /// Composition of the charge; `x_bg` is clamped to [0, 1].
    pub fn composition(&self, geo: &EngineGeometry) -> Composition {
        let x_bg = self.x_bg.clamp(0.0, 1.0);
        let x_air = 1.0 - x_bg;
        let x_o2 = Y_O2_AIR * x_air;
        let moles = x_air / M_AIR + x_bg / M_BG;
        Composition {
            x_air,
            x_o2,
            x_co2: y_co2_burnt_gas(geo.stoich_afr) * x_bg,
            x_o2_mole_pct: 100.0 * (x_o2 / M_O2) / moles,
            lambda_o2: x_o2 * self.m_e / (self.m_f_cyc.max(1e-9) * geo.stoich_afr * Y_O2_AIR),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn composition_of_air_and_of_burnt_gas() {
        let g = EngineGeometry::light_duty();
        let mut c = Charge {
            n_e: 2000.0,
            m_f_cyc: 30e-6,
            p_ivc: 1.5e5,
            temp_ivc: 320.0,
            m_e: 870e-6,
            x_bg: 0.0,
            p_f: 1.2e8,
            u_soi: -2.0,
        };
        let a = c.composition(&g);
        assert!(
            (a.x_o2_mole_pct - 20.95).abs() < 0.05,
            "{}",
            a.x_o2_mole_pct
        );
        assert_eq!(a.x_co2, 0.0);
        // 870 mg air on 30 mg fuel: lambda = 870 / (30 * 14.5) = 2.0.
        assert!((a.lambda_o2 - 2.0).abs() < 1e-12);
        c.x_bg = 1.0;
        let b = c.composition(&g);
        assert_eq!(b.x_o2, 0.0);
        assert!((b.x_co2 - 0.2056).abs() < 0.001, "{}", b.x_co2);
    }
}
