//! Receivers: the standard lumped receiver with burnt-gas fraction (thesis B.8, B.43-B.53) and the
//! pipe receiver whose burnt-gas fraction passes a transport delay (7.1-7.17). One type covers both:
//! with pipe fraction r_p = 0 it is the standard receiver.

use serde::{Deserialize, Serialize};

use super::ad::Real;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReceiverParams {
    /// Total volume V_tot [m^3].
    pub volume: f64,
    /// Pipe volume fraction r_p [-] (7.1, 7.2); 0 for a standard receiver.
    #[serde(default)]
    pub pipe_fraction: f64,
}

/// Gas properties of a receiver's content: ratio of specific heats, gas constant [J/kg/K].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GasProps {
    pub kappa: f64,
    pub r: f64,
}

impl GasProps {
    pub fn cp(&self) -> f64 {
        self.kappa * self.r / (self.kappa - 1.0)
    }
    pub fn cv(&self) -> f64 {
        self.r / (self.kappa - 1.0)
    }
}

/// One stream entering a receiver: mass flow [kg/s], temperature [K], burnt-gas fraction [-].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inflow<T = f64> {
    pub m: T,
    pub t: T,
    pub x: T,
}

/// Time derivatives of the receiver states (total mass [kg/s], temperature [K/s], burnt-gas
/// fraction of the receiver part [1/s]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReceiverRates<T = f64> {
    pub dm: T,
    pub dt: T,
    pub dx: T,
}

impl ReceiverParams {
    /// Pressure from the ideal gas law (B.53, 7.5 with m_r / V_r = m / V_tot by 7.3) [Pa].
    pub fn pressure<T: Real>(&self, gas: GasProps, m: T, t: T) -> T {
        m * gas.r * t / self.volume
    }

    /// Mass for a given pressure and temperature [kg].
    pub fn mass(&self, gas: GasProps, p: f64, t: f64) -> f64 {
        p * self.volume / (gas.r * t)
    }

    /// Volume of the pipe part V_p (7.1) [m^3].
    pub fn pipe_volume(&self) -> f64 {
        self.volume * self.pipe_fraction
    }

    /// Mass, energy and burnt-gas balances.
    ///
    /// * mass (B.43 + B.44, 7.13 summed over pipe and receiver part): dm/dt = sum in - out;
    /// * energy (B.52, 7.9 with U = (m_r + m_p) c_v T): dT/dt = (H_in - H_out + Q - c_v T dm/dt) / (m c_v);
    /// * burnt gas (B.44/B.45; 7.14/7.17 for a pipe receiver): the receiver part is fed by
    ///   m_p-r = (1 - r_p) sum in + r_p out (7.10-7.13) carrying `x_pipe`, the delayed inflow
    ///   fraction x_bg,dt (7.15); for r_p = 0 each inflow mixes directly.
    ///
    /// `m_out` [kg/s] leaves at the receiver state; `q_in` [W] is heat into the gas.
    #[allow(clippy::too_many_arguments)]
    pub fn rates<T: Real>(
        &self,
        gas: GasProps,
        m: T,
        t: T,
        x: T,
        inflows: &[Inflow<T>],
        m_out: T,
        q_in: T,
        x_pipe: T,
    ) -> ReceiverRates<T> {
        let cp = gas.cp();
        let cv = gas.cv();
        let (mut m_in, mut h_in, mut bg_in) = (T::cst(0.0), T::cst(0.0), T::cst(0.0));
        for f in inflows {
            m_in += f.m;
            h_in += f.m * cp * f.t;
            bg_in += f.m * (f.x - x);
        }
        let dm = m_in - m_out;
        let dt = (h_in - m_out * cp * t + q_in - t * cv * dm) / (m * cv);
        let dx = if self.pipe_fraction > 0.0 {
            let feed = m_in * (1.0 - self.pipe_fraction) + m_out * self.pipe_fraction;
            feed * (x_pipe - x) / (m * (1.0 - self.pipe_fraction))
        } else {
            bg_in / m
        };
        ReceiverRates { dm, dt, dx }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const AIR: GasProps = GasProps {
        kappa: 1.4,
        r: 287.0,
    };

    #[test]
    fn adiabatic_filling_by_hand() {
        // Filling an adiabatic receiver with gas at its own temperature raises T by (kappa - 1) T dm / m.
        let r = ReceiverParams {
            volume: 2e-3,
            pipe_fraction: 0.0,
        };
        let (m, t) = (r.mass(AIR, 1e5, 300.0), 300.0);
        let rates = r.rates(
            AIR,
            m,
            t,
            0.0,
            &[Inflow {
                m: 0.01,
                t: 300.0,
                x: 0.0,
            }],
            0.0,
            0.0,
            0.0,
        );
        assert!((rates.dm - 0.01).abs() < 1e-15);
        assert!((rates.dt - 0.4 * 300.0 * 0.01 / m).abs() < 1e-9);
        // dp/dt = kappa R T dm / V for the adiabatic receiver
        let dp = AIR.r * (rates.dm * t + m * rates.dt) / r.volume;
        assert!((dp - 1.4 * 287.0 * 300.0 * 0.01 / 2e-3).abs() < 1e-6);
    }

    #[test]
    fn steady_through_flow_is_at_rest_and_mixes_burnt_gas() {
        let r = ReceiverParams {
            volume: 2e-3,
            pipe_fraction: 0.0,
        };
        let m = r.mass(AIR, 1.5e5, 320.0);
        let ins = [
            Inflow {
                m: 0.08,
                t: 320.0,
                x: 0.0,
            },
            Inflow {
                m: 0.02,
                t: 320.0,
                x: 0.5,
            },
        ];
        let rates = r.rates(AIR, m, 320.0, 0.1, &ins, 0.1, 0.0, 0.0);
        assert!(rates.dm.abs() < 1e-15 && rates.dt.abs() < 1e-9 && rates.dx.abs() < 1e-12);
        // the pipe receiver relaxes to its delayed feed
        let pipe = ReceiverParams {
            volume: 2e-3,
            pipe_fraction: 0.5,
        };
        let rp = pipe.rates(AIR, m, 320.0, 0.1, &ins, 0.1, 0.0, 0.3);
        assert!((rp.dx - 0.1 * 0.2 / (0.5 * m)).abs() < 1e-9);
    }
}
