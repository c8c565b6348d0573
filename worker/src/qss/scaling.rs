//! Correction factors and scaled emission outputs (thesis 5.2, 5.3).

/// Crank-angle *positions* (deg CA aTDC). The thesis expresses "all crank angle based signals"
/// as crank angle after 20 deg CA bTDC (5.3) so that no ratio divides by a value near TDC.
/// Only positions are shifted: a duration (the `dphi_*` columns) is a difference of two
/// positions, which the shift leaves unchanged, so it is used as measured.
pub const CRANK_ANGLE_POSITIONS: &[&str] = &[
    "u_soi", "phi_b01", "phi_b05", "phi_b10", "phi_b50", "phi_b90", "phi_b95", "phi_pmax",
    "phi_qmax",
];

/// The shift applied to crank-angle positions before forming ratios [deg CA].
pub const CRANK_ANGLE_SHIFT: f64 = 20.0;

/// What is added to a column's values before its base map and correction factor are formed:
/// [`CRANK_ANGLE_SHIFT`] for crank-angle positions, 0 otherwise.
pub fn shift_of(column: &str) -> f64 {
    if CRANK_ANGLE_POSITIONS.contains(&column) {
        CRANK_ANGLE_SHIFT
    } else {
        0.0
    }
}

/// Correction factor gamma_u = u / u_0 (5.6) of a (shifted) value and its base-map value.
pub fn correction_factor(u: f64, u_0: f64) -> f64 {
    u / u_0
}

/// The emission outputs of the raw emission model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// NOx mass flow `nox` [kg/s], scaled by the fuel mass flow.
    Nox,
    /// Filter smoke number `pm` [FSN, -].
    Pm,
}

impl Output {
    pub const ALL: [Output; 2] = [Output::Nox, Output::Pm];

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|o| o.column() == s)
    }

    /// The measured column.
    pub fn column(self) -> &'static str {
        match self {
            Output::Nox => "nox",
            Output::Pm => "pm",
        }
    }

    /// Name of the scaled output mu_y (the derived columns are `mu_<y>`, `mu_<y>0`, `gamma_<y>`).
    pub fn scaled_name(self) -> &'static str {
        match self {
            Output::Nox => "mu_nox",
            Output::Pm => "mu_pm",
        }
    }

    /// Scaled output mu_y from the measured value: mu_nox = nox / m_f [kg NOx per kg fuel]
    /// (NOx mass flow [kg/s] over fuel mass flow [kg/s], thesis 5.2 before (5.9)); mu_pm = FSN [-].
    pub fn scale(self, measured: f64, m_f: f64) -> f64 {
        match self {
            Output::Nox => measured / m_f,
            Output::Pm => measured,
        }
    }

    /// Correction factor of the scaled output: gamma_nox = mu_nox / mu_nox0 (5.8 solved for
    /// gamma); gamma_pm = (mu_pm + 1) / (mu_pm0 + 1) (5.9).
    pub fn correction(self, mu: f64, mu_0: f64) -> f64 {
        match self {
            Output::Nox => mu / mu_0,
            Output::Pm => (mu + 1.0) / (mu_0 + 1.0),
        }
    }

    /// The inverse of [`Self::correction`], as the raw emission model uses it: mu_nox =
    /// gamma_nox mu_nox0 (5.8); mu_pm = (mu_pm0 + 1) gamma_pm - 1 (5.13).
    pub fn from_correction(self, gamma: f64, mu_0: f64) -> f64 {
        match self {
            Output::Nox => gamma * mu_0,
            Output::Pm => (mu_0 + 1.0) * gamma - 1.0,
        }
    }

    /// The value whose base-map value must not vanish for the correction factor to exist.
    pub fn denominator(self, mu_0: f64) -> f64 {
        match self {
            Output::Nox => mu_0,
            Output::Pm => mu_0 + 1.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shifts_positions_not_durations() {
        assert_eq!(shift_of("u_soi"), 20.0);
        assert_eq!(shift_of("phi_b50"), 20.0);
        assert_eq!(shift_of("dphi_b10_b50"), 0.0);
        assert_eq!(shift_of("p_2"), 0.0);
    }

    #[test]
    fn output_scaling_and_its_inverse() {
        // 1e-5 kg/s NOx at 2e-3 kg/s fuel: 5e-3 kg/kg.
        assert!((Output::Nox.scale(1e-5, 2e-3) - 5e-3).abs() < 1e-18);
        // FSN 0.5 on a base value 0.1: (1.5) / (1.1).
        assert!((Output::Pm.correction(0.5, 0.1) - 1.5 / 1.1).abs() < 1e-15);
        for o in Output::ALL {
            for (mu, mu0) in [(0.5, 0.1), (3.0, 2.0), (1e-3, 4e-3)] {
                let back = o.from_correction(o.correction(mu, mu0), mu0);
                assert!((back - mu).abs() < 1e-12 * (1.0 + mu.abs()), "{o:?}");
            }
            assert_eq!(Output::parse(o.column()), Some(o));
        }
        assert_eq!(Output::parse("co"), None);
    }
}
