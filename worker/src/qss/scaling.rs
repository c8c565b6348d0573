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

/// The outputs of the extended quasi-static models: the emissions of the raw emission model
/// (thesis 5.2) and the combustion model's burn positions (6.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// NOx mass flow `nox` [kg/s], scaled by the fuel mass flow.
    Nox,
    /// Filter smoke number `pm` [FSN, -].
    Pm,
    /// Combustion centre `phi_b50` [deg CA aTDC], modelled as the duration from the start of
    /// injection (6.5)-(6.7).
    PhiB50,
    /// Location of 90 % fuel mass burnt `phi_b90` [deg CA aTDC], as a duration from the start
    /// of injection (6.8)-(6.10).
    PhiB90,
}

impl Output {
    pub const ALL: [Output; 4] = [Output::Nox, Output::Pm, Output::PhiB50, Output::PhiB90];

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|o| o.column() == s)
    }

    /// The measured column (and the output's name in params and model specs).
    pub fn column(self) -> &'static str {
        match self {
            Output::Nox => "nox",
            Output::Pm => "pm",
            Output::PhiB50 => "phi_b50",
            Output::PhiB90 => "phi_b90",
        }
    }

    /// The column the scaling refers to: the fuel mass flow `m_f` for NOx, the start of
    /// injection `u_soi` for the burn positions, none for PM.
    pub fn reference(self) -> Option<&'static str> {
        match self {
            Output::Nox => Some("m_f"),
            Output::Pm => None,
            Output::PhiB50 | Output::PhiB90 => Some("u_soi"),
        }
    }

    /// Name of the scaled output mu_y and of its base map in a `qss` result: `nox`, `pm` (the
    /// derived columns are `mu_<y>`, `mu_<y>0`, `gamma_<y>`), and the burn durations
    /// `dphi_soi_b50`, `dphi_soi_b90` (derived columns `dphi_soi_b50`, `u0_dphi_soi_b50`,
    /// `gamma_dphi_soi_b50`, named like those of a process variable, since that is what the
    /// combustion model's outputs are for the emission model).
    pub fn map_name(self) -> &'static str {
        match self {
            Output::Nox => "nox",
            Output::Pm => "pm",
            Output::PhiB50 => "dphi_soi_b50",
            Output::PhiB90 => "dphi_soi_b90",
        }
    }

    /// Name of the scaled output's derived column.
    pub fn scaled_name(self) -> &'static str {
        match self {
            Output::Nox => "mu_nox",
            Output::Pm => "mu_pm",
            Output::PhiB50 => "dphi_soi_b50",
            Output::PhiB90 => "dphi_soi_b90",
        }
    }

    /// Name of the derived column of the scaled output's base value.
    pub fn base_name(self) -> String {
        match self {
            Output::Nox | Output::Pm => format!("{}0", self.scaled_name()),
            Output::PhiB50 | Output::PhiB90 => format!("u0_{}", self.scaled_name()),
        }
    }

    /// Name of the derived column of the output's correction factor.
    pub fn gamma_name(self) -> String {
        format!("gamma_{}", self.map_name())
    }

    /// Scaled output mu_y from the measured value and the [`Self::reference`] value: mu_nox =
    /// nox / m_f [kg NOx per kg fuel] (NOx mass flow [kg/s] over fuel mass flow [kg/s], thesis
    /// 5.2 before (5.9)); mu_pm = FSN [-]; Delta phi_B50 = phi_B50 - u_soi [deg CA] (6.5), the
    /// same for B90 (6.8). The +20 deg shift of crank-angle positions ([`shift_of`]) cancels in
    /// the difference, so the durations are formed from the positions as measured.
    pub fn scale(self, measured: f64, reference: f64) -> f64 {
        match self {
            Output::Nox => measured / reference,
            Output::Pm => measured,
            Output::PhiB50 | Output::PhiB90 => measured - reference,
        }
    }

    /// The inverse of [`Self::scale`]: nox = mu_nox m_f, FSN = mu_pm, phi_B50 = u_soi + Delta
    /// phi_B50 (6.5) and phi_B90 = u_soi + Delta phi_B90 (6.8).
    pub fn unscale(self, mu: f64, reference: f64) -> f64 {
        match self {
            Output::Nox => mu * reference,
            Output::Pm => mu,
            Output::PhiB50 | Output::PhiB90 => mu + reference,
        }
    }

    /// Correction factor of the scaled output: gamma_nox = mu_nox / mu_nox0 (5.8 solved for
    /// gamma); gamma_pm = (mu_pm + 1) / (mu_pm0 + 1) (5.9); gamma_dphi = Delta phi / Delta phi_0
    /// ((6.6), (6.9) solved for gamma).
    pub fn correction(self, mu: f64, mu_0: f64) -> f64 {
        match self {
            Output::Pm => (mu + 1.0) / (mu_0 + 1.0),
            Output::Nox | Output::PhiB50 | Output::PhiB90 => mu / mu_0,
        }
    }

    /// The inverse of [`Self::correction`], as the models use it: mu_nox = gamma_nox mu_nox0
    /// (5.8); mu_pm = (mu_pm0 + 1) gamma_pm - 1 (5.13); Delta phi = gamma Delta phi_0 (6.6), (6.9).
    pub fn from_correction(self, gamma: f64, mu_0: f64) -> f64 {
        match self {
            Output::Pm => (mu_0 + 1.0) * gamma - 1.0,
            Output::Nox | Output::PhiB50 | Output::PhiB90 => gamma * mu_0,
        }
    }

    /// The value whose base-map value must not vanish for the correction factor to exist.
    pub fn denominator(self, mu_0: f64) -> f64 {
        match self {
            Output::Pm => mu_0 + 1.0,
            Output::Nox | Output::PhiB50 | Output::PhiB90 => mu_0,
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
        // burn durations: phi_b50 = 8 deg aTDC after an injection at -4 deg is 12 deg long
        assert_eq!(Output::PhiB50.scale(8.0, -4.0), 12.0);
        assert_eq!(Output::PhiB50.unscale(12.0, -4.0), 8.0);
        assert_eq!(Output::PhiB90.gamma_name(), "gamma_dphi_soi_b90");
        assert_eq!(Output::PhiB90.base_name(), "u0_dphi_soi_b90");
        assert_eq!(Output::Nox.base_name(), "mu_nox0");
    }
}
