//! Actuators as a first-order lag after a dead time (7.47, Table 7.1).

use serde::{Deserialize, Serialize};

use super::ad::Real;
use super::delay::DelayLine;

/// Time constant tau_act and dead time dt_act [s] of one actuator (Table 7.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorParams {
    pub tau: f64,
    pub delay: f64,
}

/// `u_pos = 1/(tau s + 1) e^(-dt s) u_des` (7.47; the printed `s/tau_act` is read as `tau s`,
/// since Table 7.1 lists tau as a time constant). The lag is integrated exactly for an input held
/// over the step, so the actuator is stable and accurate for any step size.
#[derive(Debug, Clone)]
pub struct Actuator<T = f64> {
    p: ActuatorParams,
    decay: f64,
    desired: DelayLine<1, T>,
    pub position: T,
}

impl<T: Real> Actuator<T> {
    pub fn new(p: ActuatorParams, h: f64, u0: T) -> Self {
        Actuator {
            p,
            decay: (-h / p.tau.max(1e-9)).exp(),
            desired: DelayLine::new(h, p.delay, [u0]),
            position: u0,
        }
    }

    /// Steady at `u`.
    pub fn hold(&mut self, u: T) {
        self.desired.fill([u]);
        self.position = u;
    }

    /// Takes the desired position at the current step and returns the position to use over it.
    pub fn step(&mut self, u_des: T) -> T {
        self.desired.push([u_des]);
        let u = self.desired.at(self.p.delay)[0];
        self.position = u.lerp(self.position, self.decay);
        self.position
    }

    /// The same actuator over another scalar (values as constants).
    pub fn lift<U: Real>(&self) -> Actuator<U> {
        self.map(&mut |v| U::cst(v.val()))
    }

    /// The same actuator with every value mapped by `f`.
    pub fn map<U: Real>(&self, f: &mut impl FnMut(T) -> U) -> Actuator<U> {
        Actuator {
            p: self.p,
            decay: self.decay,
            desired: self.desired.map(f),
            position: f(self.position),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_response_is_dead_time_then_exponential() {
        let h = 1e-3;
        let mut a = Actuator::new(
            ActuatorParams {
                tau: 0.15,
                delay: 0.05,
            },
            h,
            0.0,
        );
        let mut trace = vec![];
        for _ in 0..400 {
            trace.push(a.step(1.0));
        }
        assert!(
            trace[48].abs() < 1e-12,
            "moves before the dead time: {}",
            trace[48]
        );
        // 0.15 s after the dead time: 1 - e^-1
        let v = trace[49 + 150];
        assert!((v - (1.0 - (-1.0f64).exp())).abs() < 0.01, "{v}");
    }
}
