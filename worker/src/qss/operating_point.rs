//! The operating point in the scaled variables of the base maps (thesis 5.1).

use crate::meta::EngineMeta;

/// Angular engine speed w_e = 2 pi n_e / 60 [rad/s] from n_e [rpm].
pub fn angular_speed(n_e: f64) -> f64 {
    2.0 * std::f64::consts::PI * n_e / 60.0
}

/// Mean piston speed c_m = w_e S / pi [m/s] (5.1), from n_e [rpm] and the stroke S [m].
/// (Equal to 2 S n_e / 60: the piston travels two strokes per revolution.)
pub fn mean_piston_speed(n_e: f64, stroke: f64) -> f64 {
    angular_speed(n_e) * stroke / std::f64::consts::PI
}

/// Fuel mean effective pressure p_mf = H_l m_f 4 pi / (V_d w_e) [Pa] (5.2), from the total
/// engine fuel mass flow m_f [kg/s], n_e [rpm], H_l [J/kg] and the total displacement V_d
/// [m^3]. 4 pi / w_e is the duration of one four-stroke cycle, so p_mf is the fuel energy per
/// cycle over the displacement. n_e must be positive.
pub fn fuel_mean_effective_pressure(m_f: f64, n_e: f64, meta: &EngineMeta) -> f64 {
    meta.lower_heating_value * m_f * 4.0 * std::f64::consts::PI
        / (meta.displacement * angular_speed(n_e))
}

/// (c_m [m/s], p_mf [Pa]) of an operating point (n_e [rpm], m_f [kg/s]).
pub fn operating_point(n_e: f64, m_f: f64, meta: &EngineMeta) -> [f64; 2] {
    [
        mean_piston_speed(n_e, meta.stroke),
        fuel_mean_effective_pressure(m_f, n_e, meta),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_values_for_the_light_duty_engine() {
        let meta = EngineMeta::light_duty();
        // 2000 rpm: w_e = 2 pi 2000 / 60 = 209.4395 rad/s; c_m = 2 * 0.092 * 2000 / 60 = 6.1333 m/s.
        assert!((angular_speed(2000.0) - 209.439_510_239_319_5).abs() < 1e-9);
        assert!((mean_piston_speed(2000.0, meta.stroke) - 6.133_333_333_333_333).abs() < 1e-12);
        // m_f = 2 g/s: cycle time 4 pi / w_e = 0.06 s, fuel per cycle 1.2e-4 kg, energy
        // 42.9e6 * 1.2e-4 = 5148 J, over V_d = 2.987e-3 m^3: 1.723468e6 Pa.
        let p = fuel_mean_effective_pressure(2e-3, 2000.0, &meta);
        assert!((p - 5148.0 / 2.987e-3).abs() < 1e-6, "{p}");
    }
}
