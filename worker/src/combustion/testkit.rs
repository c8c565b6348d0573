//! A steady-state charge for tests (the MVEM computes the real one): speed-density filling
//! with a fixed volumetric efficiency and residual fraction, EGR as a mass fraction of the
//! intake, and the burnt-gas fraction of the exhaust by thesis eq. (6.2).

use super::{Charge, EngineGeometry};

/// An operating point given by its gas-path and injection settings.
#[derive(Debug, Clone, Copy)]
pub struct Point {
    pub n_e: f64,
    /// Fuel per cylinder and cycle [mg].
    pub fuel_mg: f64,
    /// Intake manifold pressure [bar].
    pub p2_bar: f64,
    /// Intake manifold temperature [K].
    pub temp2: f64,
    /// EGR mass fraction of the intake flow [-].
    pub egr: f64,
    /// Rail pressure [bar].
    pub rail_bar: f64,
    /// SOI [deg CA aTDC].
    pub soi: f64,
}

pub const ETA_VOL: f64 = 0.92;
pub const RESIDUAL: f64 = 0.03;

impl Point {
    /// The charge at IVC and the exhaust air/fuel ratio.
    pub fn charge(&self, geo: &EngineGeometry) -> (Charge, f64) {
        let m_e = ETA_VOL * self.p2_bar * 1e5 * geo.cylinder_displacement() / (287.0 * self.temp2);
        let m_f = self.fuel_mg * 1e-6;
        let fresh = (1.0 - RESIDUAL) * (1.0 - self.egr) * m_e;
        let lambda = fresh / (geo.stoich_afr * m_f);
        let x_bg_exhaust = ((geo.stoich_afr + 1.0) / (lambda * geo.stoich_afr + 1.0)).min(1.0);
        let recirculated = 1.0 - (1.0 - RESIDUAL) * (1.0 - self.egr);
        let charge = Charge {
            n_e: self.n_e,
            m_f_cyc: m_f,
            p_ivc: self.p2_bar * 1e5,
            temp_ivc: self.temp2,
            m_e,
            x_bg: recirculated * x_bg_exhaust,
            p_f: self.rail_bar * 1e5,
            u_soi: self.soi,
        };
        (charge, lambda)
    }
}

/// The light-duty reference point of the variation tests: 2000 rpm, 30 mg, 1.6 bar, 320 K,
/// 20 % EGR, 1200 bar, SOI -2 deg CA aTDC.
pub fn ld_base() -> Point {
    Point {
        n_e: 2000.0,
        fuel_mg: 30.0,
        p2_bar: 1.6,
        temp2: 320.0,
        egr: 0.20,
        rail_bar: 1200.0,
        soi: -2.0,
    }
}
