//! Feed-forward fuel (torque) controller (thesis 7.2, eq. 7.52, Table 7.2): the fuel mass flow
//! that makes the torque model deliver a requested torque.

use super::ad::Real;

/// Required engine torque (7.52): T_e,req = T_l + Theta dw_e/dt [N m].
pub fn required_torque<T: Real>(load_torque: T, inertia: f64, dw_dt: f64) -> T {
    load_torque + inertia * dw_dt
}

/// Solves `torque(m_f) = t_req` for the fuel flow m_f [kg/s] in `[0, m_max]`.
///
/// Table 7.2: start from the estimate `m_lo` obtained with the injection-dependent efficiency
/// factors set to one (they never exceed one, so the true fuel flow is higher), increase the flow
/// stepwise until the requested torque is crossed, then shrink the bracket. Halving alone (as in
/// Table 7.2) needs ~40 torque evaluations for a converged result; we shrink the bracket with the
/// Illinois variant of regula falsi instead, which gives the same root (to 1e-12 relative, so the
/// result is smooth in the inputs, as finite-difference gradients require) in about 5 evaluations.
/// If even `m_max` cannot deliver `t_req`, `m_max` is returned; if no fuel is already too much,
/// zero.
pub fn fuel_for_torque(torque: impl Fn(f64) -> f64, t_req: f64, m_lo: f64, m_max: f64) -> f64 {
    let g = |m: f64| torque(m) - t_req;
    let mut a = m_lo.clamp(0.0, m_max);
    let mut ga = g(a);
    if ga >= 0.0 {
        // the estimate already suffices (only possible at or near zero fuel): search below it
        if a == 0.0 {
            return 0.0;
        }
        let g0 = g(0.0);
        if g0 >= 0.0 {
            return 0.0;
        }
        return illinois(&g, 0.0, g0, a, ga);
    }
    let mut step = 0.1 * a.max(0.05 * m_max);
    loop {
        let b = (a + step).min(m_max);
        let gb = g(b);
        if gb >= 0.0 {
            return illinois(&g, a, ga, b, gb);
        }
        if b >= m_max {
            return m_max;
        }
        a = b;
        ga = gb;
        step *= 2.0;
    }
}

fn illinois(g: &impl Fn(f64) -> f64, mut a: f64, mut ga: f64, mut b: f64, mut gb: f64) -> f64 {
    // invariant: ga < 0 <= gb
    let mut side = 0i8;
    for _ in 0..60 {
        if (b - a).abs() <= 1e-12 * b.abs().max(1e-9) {
            break;
        }
        let c = (a * gb - b * ga) / (gb - ga);
        let gc = g(c);
        if gc >= 0.0 {
            b = c;
            gb = gc;
            if side == 1 {
                ga *= 0.5;
            }
            side = 1;
        } else {
            a = c;
            ga = gc;
            if side == -1 {
                gb *= 0.5;
            }
            side = -1;
        }
        if gc == 0.0 {
            return c;
        }
    }
    if gb.abs() < ga.abs() { b } else { a }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_the_fuel_of_a_planted_torque_curve() {
        // concave torque curve, known root
        let torque = |m: f64| 1e5 * m - 2e6 * m * m - 30.0;
        let m_true = 4e-3;
        let t_req = torque(m_true);
        let m = fuel_for_torque(torque, t_req, 1e-3, 0.02);
        assert!((m - m_true).abs() < 1e-12, "{m}");
        // unreachable torque saturates at the maximum, negative request gives zero fuel
        assert_eq!(fuel_for_torque(torque, 1e4, 1e-3, 0.01), 0.01);
        assert_eq!(fuel_for_torque(torque, -100.0, 0.0, 0.01), 0.0);
        assert!((required_torque(100.0, 0.25, 4.0) - 101.0).abs() < 1e-12);
    }
}
