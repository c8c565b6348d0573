//! The baseline "series" ECU: map-based actuator set points over (speed, fuel), PI feedback on
//! boost pressure (through the VTG) and EGR rate (through the EGR valve), and a smoke limiter that
//! caps the fuel at the fresh air the cylinders take in over sigma_0 lambda_min. Fuel comes from the
//! feed-forward torque controller (7.2) for the requested load torque; speed is imposed by the
//! test bench.

use super::engine::{Command, Engine, Fuel, Sample, Settings};
use super::maps::Map2;
use super::params::EngineParams;
use super::smooth::smin;

/// Controller memory: the two PI integrators and the last injected fuel (the map load axis).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Ecu {
    pub boost_integral: f64,
    pub egr_integral: f64,
    /// Last fuel demand per cylinder and cycle [kg]: the load axis of the maps (the demand, not the
    /// limited injection, so that the set points move with the driver's request).
    pub m_f_cyc: f64,
    /// Calibration-bench offsets: added to the boost set point [Pa]; replaces the EGR-rate set
    /// point when given [-] (the test bench's boost and EGR variations).
    pub boost_offset: f64,
    pub egr_rate_set: Option<f64>,
}

/// One PI step with conditional integration (anti-windup): returns the clamped output.
fn pi(ff: f64, err: f64, gains: [f64; 2], integral: &mut f64, h: f64) -> f64 {
    let raw = ff + gains[0] * err + *integral;
    let pushes_up = gains[1] * err > 0.0;
    if (raw < 1.0 || !pushes_up) && (raw > 0.0 || pushes_up) {
        *integral += gains[1] * err * h;
    }
    raw.clamp(0.0, 1.0)
}

impl Ecu {
    /// Full-load fuel flow at speed `n` [rpm] [kg/s].
    pub fn full_load_flow(p: &EngineParams, n: f64) -> f64 {
        p.ecu.full_load.eval(n) * p.cylinder.cylinders as f64 * n / 120.0
    }

    /// The command for the next step from the last measurements `s`, the speed `n` [rpm], its rate
    /// [rpm/s] and the load torque [N m]; `h` is the controller period [s].
    pub fn command(
        &mut self,
        p: &EngineParams,
        s: &Sample,
        n: f64,
        dn_dt: f64,
        load_torque: f64,
        h: f64,
    ) -> Command {
        let e = &p.ecu;
        let m_fl = e.full_load.eval(n);
        let load = (self.m_f_cyc / m_fl).clamp(0.0, 1.2);
        let fl_flow = Self::full_load_flow(p, n);
        // the fresh air the cylinders take in (speed-density air model of the ECU)
        let smoke_flow = s.m_ei * (1.0 - s.x_2) / (p.fuel.sigma0 * e.lambda_min);
        let max_flow = smin(fl_flow, smoke_flow.max(0.0), 0.02 * fl_flow);
        // VTG closes (u down) when boost is too low: the PI acts with a negative sign.
        let boost_err = e.boost.eval(n, load) + self.boost_offset - s.p_2;
        let u_vtg = 1.0
            - pi(
                1.0 - e.vtg.eval(n, load),
                boost_err,
                e.boost_pi,
                &mut self.boost_integral,
                h,
            );
        let egr_err = self
            .egr_rate_set
            .unwrap_or_else(|| e.egr_rate.eval(n, load))
            - s.egr_rate;
        let u_egr = pi(
            e.egr.eval(n, load),
            egr_err,
            e.egr_pi,
            &mut self.egr_integral,
            h,
        );
        Command {
            n,
            dn_dt,
            u_vtg,
            u_egr,
            u_thr: 1.0,
            p_f_des: e.rail.eval(n, load),
            u_soi: e.soi.eval(n, load),
            fuel: Fuel::Torque {
                torque: load_torque,
                max_flow,
            },
        }
    }

    /// Takes in the sample of the step just simulated.
    pub fn observe(&mut self, p: &EngineParams, s: &Sample) {
        self.m_f_cyc = s.m_f_demand * p.cylinder.h_cyl(s.n_e);
    }

    /// Runs the engine under this ECU at constant speed and load for `seconds` (wall lag bypassed,
    /// as in [`Engine::settle`]) and returns the last sample.
    pub fn settle(
        &mut self,
        engine: &mut Engine,
        n: f64,
        load_torque: f64,
        seconds: f64,
    ) -> Sample {
        engine.quasi_static_walls = true;
        let h = engine.settings.step;
        let steps = (seconds / h).round() as usize;
        let mut s = engine.step(&self.command(
            &engine.p.clone(),
            &Sample::default(),
            n,
            0.0,
            load_torque,
            h,
        ));
        for _ in 0..steps {
            let cmd = self.command(&engine.p, &s, n, 0.0, load_torque, h);
            s = engine.step(&cmd);
            self.observe(&engine.p, &s);
        }
        engine.quasi_static_walls = false;
        engine.t = 0.0;
        s
    }

    /// An engine and ECU at the steady state for `load_torque` at `n` rpm.
    pub fn steady(
        p: &EngineParams,
        settings: Settings,
        n: f64,
        load_torque: f64,
    ) -> (Engine, Ecu, Sample) {
        let mut ecu = Ecu {
            m_f_cyc: 0.5 * p.ecu.full_load.eval(n),
            ..Ecu::default()
        };
        let cmd0 = ecu.command(
            p,
            &Sample {
                m_ei: 1.0,
                ..Sample::default()
            },
            n,
            0.0,
            load_torque,
            settings.step,
        );
        let mut engine = Engine::new(p.clone(), settings, &cmd0);
        let s = ecu.settle(&mut engine, n, load_torque, 12.0);
        (engine, ecu, s)
    }

    /// The steady (VTG, EGR) positions [-] of this ECU at speed `n` [rpm] and load fraction
    /// `load` = m_f / m_f,full(n) [-]: the engine runs under the ECU with the fuel held at that
    /// load (`Fuel::Flow`) for 12 s with quasi-static walls (as [`Ecu::settle`]), and the PI
    /// outputs once their errors have settled are what a feed-forward table should hold by
    /// itself (the VTG PI acts on 1 - u_vtg, [`Ecu::command`], so both are positions).
    pub fn steady_positions(p: &EngineParams, n: f64, load: f64) -> (f64, f64) {
        let settings = Settings::default();
        let h = settings.step;
        let m_f_cyc = load * p.ecu.full_load.eval(n);
        let flow = m_f_cyc * p.cylinder.cylinders as f64 * n / 120.0;
        let mut ecu = Ecu {
            m_f_cyc,
            ..Ecu::default()
        };
        let start = Sample {
            m_ei: 1.0,
            ..Sample::default()
        };
        let mut cmd = ecu.command(p, &start, n, 0.0, 0.0, h);
        cmd.fuel = Fuel::Flow(flow);
        let mut engine = Engine::new(p.clone(), settings, &cmd);
        engine.quasi_static_walls = true;
        let mut s = engine.step(&cmd);
        for _ in 0..(12.0 / h).round() as usize {
            cmd = ecu.command(p, &s, n, 0.0, 0.0, h);
            cmd.fuel = Fuel::Flow(flow);
            s = engine.step(&cmd);
            ecu.observe(p, &s);
        }
        (cmd.u_vtg, cmd.u_egr)
    }

    /// The feed-forward tables (VTG, EGR) that [`Ecu::steady_positions`] gives over the grid of
    /// `p`'s tables, rounded to three decimals as the literals in
    /// [`EngineParams`](super::params::EngineParams) are (`cargo run -p calib-worker --example
    /// feedforward_tables` prints them; a test checks the literals against this).
    pub fn feedforward_tables(p: &EngineParams) -> (Map2, Map2) {
        let round3 = |v: f64| (v * 1000.0).round() / 1000.0;
        let grid = &p.ecu.vtg;
        let (vtg, egr): (Vec<Vec<f64>>, Vec<Vec<f64>>) = grid
            .speeds
            .iter()
            .map(|&n| {
                grid.loads
                    .iter()
                    .map(|&l| {
                        let (v, e) = Self::steady_positions(p, n, l);
                        (round3(v), round3(e))
                    })
                    .unzip()
            })
            .unzip();
        let table = |values| Map2 {
            speeds: grid.speeds.clone(),
            loads: grid.loads.clone(),
            values,
        };
        (table(vtg), table(egr))
    }
}
