//! What a run of the engine model adds up to: fuel, emissions and work over a time interval,
//! in the units of thesis Tables 7.5-7.7. One type for `simulate`'s run totals and
//! `optimize`'s window and horizon totals.

use serde::{Deserialize, Serialize};

/// Totals over a transient (Tables 7.5-7.7).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Totals {
    /// Fuel [g].
    pub m_f: f64,
    /// NOx (as NO2) [g].
    pub m_nox: f64,
    /// PM (soot) [mg].
    pub m_pm: f64,
    /// Mechanical (brake) energy [kJ].
    pub e_mech: f64,
}

impl Totals {
    /// Each total as a percentage of `reference`'s (the tables' "(96%)").
    pub fn percent_of(&self, reference: &Totals) -> Totals {
        let p = |a: f64, b: f64| 100.0 * a / b;
        Totals {
            m_f: p(self.m_f, reference.m_f),
            m_nox: p(self.m_nox, reference.m_nox),
            m_pm: p(self.m_pm, reference.m_pm),
            e_mech: p(self.e_mech, reference.e_mech),
        }
    }
}
