//! Ignition delay correlations (mvem-anchors 6.1).

/// Universal gas constant [J/(mol K)].
const R_UNIVERSAL: f64 = 8.3143;

/// Hardenberg-Hase ignition delay [deg CA] (Heywood eq. 10.37):
/// tau = (0.36 + 0.22 c_m) exp[E_A (1/(R T) - 1/17190) (21.2/(p - 12.4))^0.63],
/// E_A = 618 840/(CN + 25) J/mol, with `c_m` the mean piston speed [m/s], `temp` [K] and
/// `p` [Pa] the cylinder state (converted to bar inside). Below 12.4 bar the correlation is
/// singular; the pressure is floored smoothly at 13.4 bar (far below any compressed state of the
/// operating range, documented guard only).
pub fn hardenberg_hase_deg(c_m: f64, temp: f64, p: f64, cetane_number: f64) -> f64 {
    let p_bar = p / 1e5;
    let excess = smooth_floor(p_bar - 12.4, 1.0);
    let e_a = 618_840.0 / (cetane_number + 25.0);
    (0.36 + 0.22 * c_m)
        * (e_a * (1.0 / (R_UNIVERSAL * temp) - 1.0 / 17_190.0) * (21.2 / excess).powf(0.63)).exp()
}

/// Watson (1980) ignition delay [s]: tau[ms] = 3.52 exp(2100/T) p^-1.022, p in bar; an
/// alternative kept for comparison (it gives about three times the Hardenberg-Hase delay).
pub fn watson_s(temp: f64, p: f64) -> f64 {
    3.52e-3 * (2100.0 / temp).exp() * (p / 1e5).powf(-1.022)
}

/// max(x, floor) without a kink: floor + softplus-like blend that equals x for x >> floor.
fn smooth_floor(x: f64, floor: f64) -> f64 {
    0.5 * (x + floor + ((x - floor).powi(2) + 0.01).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// mvem-anchors 6.1 example: CN 52, r_c 17, T_2 330 K, n_c 1.35, 2250 rpm, S = 92 mm.
    fn tdc(p2: f64) -> (f64, f64) {
        (330.0 * 17f64.powf(0.35), p2 * 17f64.powf(1.35))
    }

    #[test]
    fn hardenberg_hase_matches_the_anchor_example() {
        let c_m = 2.0 * 0.092 * 2250.0 / 60.0;
        let (t, p) = tdc(1.1e5);
        let low = hardenberg_hase_deg(c_m, t, p, 52.0);
        assert!((low - 2.88).abs() < 0.02, "{low}");
        let (t, p) = tdc(2.45e5);
        let high = hardenberg_hase_deg(c_m, t, p, 52.0);
        assert!((high - 2.37).abs() < 0.02, "{high}");
    }

    #[test]
    fn watson_matches_the_anchor_example() {
        let (t, p) = tdc(1.1e5);
        assert!(
            (watson_s(t, p) * 1e3 - 0.676).abs() < 0.005,
            "{}",
            watson_s(t, p)
        );
        let (t, p) = tdc(2.45e5);
        assert!((watson_s(t, p) * 1e3 - 0.30).abs() < 0.005);
    }

    #[test]
    fn delay_shrinks_with_temperature_pressure_and_cetane_number() {
        let d = |t, p, cn| hardenberg_hase_deg(6.0, t, p, cn);
        assert!(d(950.0, 60e5, 52.0) < d(850.0, 60e5, 52.0));
        assert!(d(900.0, 90e5, 52.0) < d(900.0, 60e5, 52.0));
        assert!(d(900.0, 60e5, 60.0) < d(900.0, 60e5, 45.0));
        assert!(d(900.0, 5e5, 52.0).is_finite());
    }
}
