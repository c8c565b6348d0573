//! The assembled mean-value engine model and its fixed-step integrator.
//!
//! Gas path (thesis Fig. 1.1 / 7.1): ambient -> compressor -> intercooler -> boost receiver ->
//! throttle -> intake receiver (pipe receiver, EGR mixing) -> cylinders -> exhaust receiver (pipe
//! receiver) -> turbine -> after-turbine receiver -> tail pipe -> ambient, plus the EGR valve and
//! cooler from the exhaust to the intake receiver. Twelve states: mass and temperature of the four
//! receivers, burnt-gas fraction of the intake and exhaust receivers, turbocharger speed and rail
//! pressure. Actuator lags (exact exponential update), delays (history buffers), the wall lag of
//! the engine-out temperature and the rail controller advance once per step outside the ODE.
//!
//! # Integrator and stiffness
//! The receivers are stiff (mvem-anchors 5.3: eigenvalues from about -2600 1/s, the boost and
//! intake receivers across the open throttle and the after-turbine receiver, down to -1 1/s, the
//! turbocharger). An explicit method needs h < 2.8/2600 s (RK4) and ~30 000 RHS evaluations for a
//! 4 s transient: too slow for the optimizer. Merging receivers would remove the throttle as an
//! actuator. We keep all four receivers and integrate with the **linearly implicit (Rosenbrock)
//! Euler** method on a fixed grid, `(I - h J) dy = h f(y)`, with the Jacobian J by forward
//! differences refreshed every `jacobian_every` steps (a W-method: stable as long as J does not
//! underestimate the fast eigenvalues by more than about a factor two, which holds over a few tens
//! of milliseconds). It is L-stable, so the fast receiver modes are damped at any step, and the
//! step is chosen for the slow dynamics and the delays (1-2 ms). The grid and the Jacobian refresh
//! points are fixed, so results are deterministic and smooth in the inputs (no adaptive step-size
//! noise in finite-difference gradients). Fixed-step RK4 (h <= 0.5 ms) is kept as the reference.
//!
//! The engine is generic over its scalar ([`super::ad::Real`]): `f64` for every simulation, and
//! the recorded [`super::ad::Var`] for the exact gradient of the optimisation cost,
//! which differentiates this scheme as computed, the forward-difference Jacobian refreshes
//! included.

use nalgebra::SVector;

use super::actuator::Actuator;
use super::ad::{self, Real, Var, VarLu};
use super::compressor::Compressor;
use super::cylinder::{self, CylinderParams};
use super::delay::{DelayLine, TransportDelay};
use super::exhaust::LagCompensator;
use super::fuel;
use super::params::{EngineParams, ValveParams};
use super::rail::RailController;
use super::receiver::{GasProps, Inflow};
use super::restriction::Psi;
use super::smooth::{smax, smin};
use super::torque::{self, TorqueInputs, TorqueOut};
use super::turbine::Turbine;
use crate::combustion::{self, Charge, EngineGeometry};

/// Number of ODE states (the size [`crate::ad`]'s integrator solve is built for).
pub const N: usize = crate::ad::N;
pub type State<T = f64> = SVector<T, N>;

/// State indices.
mod ix {
    pub const M21: usize = 0;
    pub const T21: usize = 1;
    pub const M2: usize = 2;
    pub const T2: usize = 3;
    pub const X2: usize = 4;
    pub const M3: usize = 5;
    pub const T3: usize = 6;
    pub const X3: usize = 7;
    pub const M4: usize = 8;
    pub const T4: usize = 9;
    pub const WTC: usize = 10;
    pub const PF: usize = 11;
}

/// Which states each quantity of the right-hand side depends on (bit i: state i), for the
/// Jacobian's perturbed evaluations ([`Engine::rates`]): the pressures, the flow
/// components of [`Engine::flows`], and the rows of each balance.
mod dep {
    use super::ix::*;

    pub const fn bit(i: usize) -> u16 {
        1 << i
    }
    pub const P21: u16 = bit(M21) | bit(T21);
    pub const P2: u16 = bit(M2) | bit(T2);
    pub const P3: u16 = bit(M3) | bit(T3);
    pub const P4: u16 = bit(M4) | bit(T4);
    pub const COMPRESSOR: u16 = P21 | bit(WTC);
    pub const THROTTLE: u16 = P21 | P2;
    pub const EGR: u16 = P3 | P2;
    pub const CYLINDER: u16 = P2 | P3;
    pub const TURBINE: u16 = bit(WTC) | P3 | P4;
    /// The boost receiver: its state, the compressor, the throttle.
    pub const R21: u16 = P21 | COMPRESSOR | THROTTLE;
    /// The intake receiver: its state, the throttle (and T21), the EGR, the cylinder flow,
    /// the exhaust's burnt-gas fraction.
    pub const R2: u16 = P2 | bit(X2) | THROTTLE | EGR | CYLINDER | bit(X3);
    /// The exhaust receiver: its state, the turbine, the EGR, the manifold's heat loss (T3).
    pub const R3: u16 = P3 | bit(X3) | TURBINE | EGR;
    /// The after-turbine receiver: its state, the turbine, the tail pipe.
    pub const R4: u16 = P4 | TURBINE;
    /// The turbocharger: its speed, the turbine and compressor powers.
    pub const RWTC: u16 = bit(WTC) | TURBINE | COMPRESSOR;
}

/// The integration method (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Method {
    /// Linearly implicit Euler with a Jacobian refreshed every `jacobian_every` steps.
    LinearlyImplicitEuler { jacobian_every: usize },
    /// Classic fixed-step RK4 (reference; needs h <= 0.5 ms).
    Rk4,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Fixed step [s].
    pub step: f64,
    pub method: Method,
    /// Every this many seconds the combustion model ([`crate::combustion`], ~10 us a call) sets
    /// the level of phi_b50; in between, the fast [`super::params::BurnEstimate`] carries its
    /// dependence on fuel, SOI and rail pressure (so the torque controller's iteration stays cheap
    /// and smooth). 0: the estimate alone.
    pub combustion_period: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            step: 2e-3,
            method: Method::LinearlyImplicitEuler { jacobian_every: 10 },
            combustion_period: 0.05,
        }
    }
}

/// How the fuel is commanded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fuel<T = f64> {
    /// Fuel mass flow [kg/s].
    Flow(T),
    /// Requested engine torque [N m] through the feed-forward controller (7.2), fuel capped at
    /// `max_flow` [kg/s].
    Torque { torque: T, max_flow: f64 },
}

/// Desired inputs at one step. Speed is imposed (test bench in speed control).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command<T = f64> {
    /// Engine speed [rpm] and its rate [rpm/s] (for the inertia term of 7.52).
    pub n: f64,
    pub dn_dt: f64,
    /// Desired actuator positions [0..1] (EGR, VTG: 0 closed, 1 open; throttle 1 open).
    pub u_vtg: T,
    pub u_egr: T,
    pub u_thr: T,
    /// Rail pressure set point [Pa] and start of injection [deg CA aTDC].
    pub p_f_des: T,
    pub u_soi: T,
    pub fuel: Fuel<T>,
}

impl Command {
    /// The command over another scalar (values as constants).
    pub fn lift<U: Real>(&self) -> Command<U> {
        Command {
            n: self.n,
            dn_dt: self.dn_dt,
            u_vtg: U::cst(self.u_vtg),
            u_egr: U::cst(self.u_egr),
            u_thr: U::cst(self.u_thr),
            p_f_des: U::cst(self.p_f_des),
            u_soi: U::cst(self.u_soi),
            fuel: match self.fuel {
                Fuel::Flow(m) => Fuel::Flow(U::cst(m)),
                Fuel::Torque { torque, max_flow } => Fuel::Torque {
                    torque: U::cst(torque),
                    max_flow,
                },
            },
        }
    }
}

/// Algebraic quantities of the gas path at one state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Flows<T = f64> {
    pub p_21: T,
    pub p_2: T,
    pub p_3: T,
    pub p_4: T,
    /// Compressor flow, outlet temperature, power, surge ratio Psi/Psi_0.
    pub m_c: T,
    pub t_c: T,
    pub power_c: T,
    pub surge_ratio: T,
    pub t_ic: T,
    pub m_thr: T,
    pub m_egr: T,
    pub t_egr: T,
    /// Cylinder intake flow (7.18) and volumetric efficiency.
    pub m_ei: T,
    pub lambda_l: T,
    pub m_t: T,
    pub t_t: T,
    pub power_t: T,
    pub m_tail: T,
    pub q_manifold: T,
}

/// The right-hand side dy/dt at a state and the flows there ([`Engine::rhs`]).
type Rhs<T> = (State<T>, Flows<T>);

/// Everything held constant over one step.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Held<T> {
    n: f64,
    u_vtg: T,
    u_egr: T,
    u_thr: T,
    u_dcv: T,
    u_pcv: T,
    m_f: T,
    /// Cylinder outflow (7.20), engine-out temperature and burnt-gas fraction (7.28).
    m_out: T,
    t_eo: T,
    x_out: T,
    /// Delayed burnt-gas fractions at the pipe/receiver intersections (7.15).
    x_pipe2: T,
    x_pipe3: T,
}

/// One output sample (at the start of a step).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample<T = f64> {
    pub t: f64,
    pub n_e: f64,
    /// Actuator positions [-].
    pub u_vtg: T,
    pub u_egr: T,
    pub u_thr: T,
    pub u_soi: T,
    /// Rail pressure and its set point [Pa].
    pub p_f: T,
    pub p_f_des: T,
    /// Fuel mass flow [kg/s] and per cylinder and cycle [kg].
    pub m_f: T,
    /// Fuel the torque request alone would need (before the ECU's limits) [kg/s].
    pub m_f_demand: T,
    pub m_f_cyc: T,
    /// Brake torque [N m].
    pub torque: T,
    pub p_21: T,
    pub p_2: T,
    pub p_3: T,
    pub p_4: T,
    pub temp_21: T,
    pub temp_2: T,
    pub temp_3: T,
    pub temp_4: T,
    pub temp_eo: T,
    /// Burnt-gas fractions of the intake and exhaust receivers [-].
    pub x_2: T,
    pub x_3: T,
    /// EGR rate m_egr / (m_egr + m_thr) [-].
    pub egr_rate: T,
    pub lambda: T,
    pub w_tc: T,
    /// Fresh air (compressor), throttle, EGR, cylinder and turbine flows [kg/s].
    pub m_air: T,
    pub m_thr: T,
    pub m_egr: T,
    pub m_ei: T,
    pub m_t: T,
    pub surge_ratio: T,
    pub phi_b50: T,
    /// Cylinder charge at intake valve closing (per cylinder and cycle): total mass and air [kg],
    /// burnt-gas fraction [-], pressure [Pa], temperature [K].
    pub m_e: T,
    pub m_air_ivc: T,
    pub x_bg_ivc: T,
    pub p_ivc: T,
    pub temp_ivc: T,
    pub power_c: T,
    pub power_t: T,
}

/// A column of a sample: its docs/data-format.md name and how it is read.
pub type Column = (&'static str, fn(&Sample) -> f64);

impl Sample {
    /// The sample's columns as docs/data-format.md names them, each with how it is read from a
    /// sample: the one column table of the engine model (the `simulate` job's series, the test
    /// bench's measured rows, the fitted emission models' inputs in `optimize`).
    pub const COLUMNS: &'static [Column] = &[
        ("n_e", |s| s.n_e),
        ("m_f", |s| s.m_f),
        ("t_e", |s| s.torque),
        ("u_vtg", |s| s.u_vtg),
        ("u_egr", |s| s.u_egr),
        ("u_thr", |s| s.u_thr),
        ("u_soi", |s| s.u_soi),
        ("p_f", |s| s.p_f),
        ("p_f_des", |s| s.p_f_des),
        ("p_21", |s| s.p_21),
        ("p_2", |s| s.p_2),
        ("p_3", |s| s.p_3),
        ("p_4", |s| s.p_4),
        ("temp_2", |s| s.temp_2),
        ("temp_3", |s| s.temp_3),
        ("temp_eo", |s| s.temp_eo),
        ("x_2", |s| s.x_2),
        ("x_bg", |s| s.x_bg_ivc),
        ("egr_rate", |s| s.egr_rate),
        ("m_egr", |s| s.m_egr),
        ("m_ia", |s| s.m_air),
        ("lambda", |s| s.lambda),
        ("w_tc", |s| s.w_tc),
        ("m_e", |s| s.m_e),
        ("surge_ratio", |s| s.surge_ratio),
    ];

    /// How the column `name` of [`Self::COLUMNS`] is read, if it is one.
    pub fn column(name: &str) -> Option<fn(&Sample) -> f64> {
        Self::COLUMNS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|&(_, get)| get)
    }

    /// The cylinder charge at intake valve closing of this sample: what the combustion model
    /// (5.3, 6.2) and the ground-truth emissions read. The one conversion from the engine
    /// model's sample to the combustion model's input.
    pub fn charge(&self) -> Charge {
        Charge {
            n_e: self.n_e,
            m_f_cyc: self.m_f_cyc,
            p_ivc: self.p_ivc,
            temp_ivc: self.temp_ivc,
            m_e: self.m_e,
            x_bg: self.x_bg_ivc,
            p_f: self.p_f,
            u_soi: self.u_soi,
        }
    }
}

/// Cylinder history record layout.
mod rec {
    pub const M_EI: usize = 0;
    pub const T2: usize = 1;
    pub const X2: usize = 2;
    pub const AIR_IN: usize = 3;
    pub const BG_IN: usize = 4;
    pub const P2: usize = 5;
    pub const M_F: usize = 6;
    pub const E: usize = 7;
    pub const LAMBDA: usize = 8;
    pub const X_CO: usize = 9;
    pub const M_RG: usize = 10;
    pub const X_OUT: usize = 11;
    pub const T_IVC: usize = 12;
    pub const E_COMB: usize = 13;
    pub const K: usize = 14;
}

/// The engine: parameters, state and the histories of its delays.
#[derive(Debug, Clone)]
pub struct Engine<T: Real = f64> {
    pub p: EngineParams,
    pub settings: Settings,
    pub t: f64,
    pub y: State<T>,
    air: GasProps,
    exh: GasProps,
    psi_thr: Psi,
    psi_egr: Psi,
    psi_orifice: Psi,
    cyl: DelayLine<{ rec::K }, T>,
    pipe2: TransportDelay<T>,
    pipe3: TransportDelay<T>,
    act_vtg: Actuator<T>,
    act_egr: Actuator<T>,
    act_thr: Actuator<T>,
    act_dcv: Actuator<T>,
    act_pcv: Actuator<T>,
    rail_ctrl: RailController<T>,
    wall_lag: LagCompensator<T>,
    geometry: EngineGeometry,
    /// phi_b50 of the combustion model minus the estimate, at the last update [deg CA].
    burn_offset: T,
    last_m_f_cyc: T,
    /// Bypass the wall lag (steady-state search).
    pub quasi_static_walls: bool,
    steps: u64,
    lu: Option<T::Lu>,
}

/// Throttle area law A_eff(u) (B.4): a butterfly valve, A = A_max (leak + (1 - leak)(1 - cos(pi u / 2))).
fn throttle_area<T: Real>(v: &ValveParams, u: T) -> T {
    let u = u.clamp(0.0, 1.0);
    ((u * std::f64::consts::FRAC_PI_2).cos().rsub(1.0) * (1.0 - v.leak) + v.leak) * v.cd_area
}

/// EGR valve area law A_eff(u) (B.4): linear in the position.
fn egr_area<T: Real>(v: &ValveParams, u: T) -> T {
    let u = u.clamp(0.0, 1.0);
    (u * (1.0 - v.leak) + v.leak) * v.cd_area
}

/// Longest history any delay needs [s].
const HORIZON: f64 = 1.0;

impl Engine {
    /// An engine at a rough initial state for `cmd`; call [`Engine::settle`] to reach its steady state.
    pub fn new(p: EngineParams, settings: Settings, cmd: &Command) -> Self {
        let air = p.gas.air();
        let exh = p.gas.exhaust();
        let h = settings.step;
        let mut y = State::zeros();
        let r = &p.receivers;
        y[ix::T21] = 320.0;
        y[ix::M21] = r.boost.mass(air, 1.2e5, 320.0);
        y[ix::T2] = 325.0;
        y[ix::M2] = r.intake.mass(air, 1.2e5, 325.0);
        y[ix::X2] = 0.05;
        y[ix::T3] = 700.0;
        y[ix::M3] = r.exhaust.mass(exh, 1.3e5, 700.0);
        y[ix::X3] = 0.3;
        y[ix::T4] = 650.0;
        y[ix::M4] = r.after_turbine.mass(exh, 1.05e5, 650.0);
        y[ix::WTC] = 8000.0;
        y[ix::PF] = cmd.p_f_des.max(2e7);
        let a = &p.actuators;
        let mut e = Engine {
            psi_thr: Psi::new(p.gas.kappa_air, p.throttle.pi_tr),
            psi_egr: Psi::new(p.gas.kappa_exh, p.egr_valve.pi_tr),
            psi_orifice: Psi::new(p.gas.kappa_air, 0.98),
            cyl: DelayLine::new(h, HORIZON, [0.0; rec::K]),
            pipe2: TransportDelay::new(h, HORIZON, 0.05),
            pipe3: TransportDelay::new(h, HORIZON, 0.3),
            act_vtg: Actuator::new(a.vtg, h, cmd.u_vtg),
            act_egr: Actuator::new(a.egr, h, cmd.u_egr),
            act_thr: Actuator::new(a.throttle, h, cmd.u_thr),
            act_dcv: Actuator::new(a.dcv, h, 0.3),
            act_pcv: Actuator::new(a.pcv, h, 0.0),
            rail_ctrl: RailController::default(),
            wall_lag: LagCompensator { z: 700.0 },
            geometry: EngineGeometry::from_meta(&p.meta()),
            burn_offset: 0.0,
            last_m_f_cyc: 0.0,
            quasi_static_walls: false,
            steps: 0,
            lu: None,
            p,
            settings,
            t: 0.0,
            y,
            air,
            exh,
        };
        e.hold_histories(cmd);
        e
    }

    /// Sets every delay history to the present (as if the engine had been running like this).
    fn hold_histories(&mut self, cmd: &Command) {
        let f = self.flows(&self.y, cmd.n, cmd.u_vtg, cmd.u_egr, cmd.u_thr);
        let n = cmd.n;
        let m_f = match cmd.fuel {
            Fuel::Flow(m) => m,
            Fuel::Torque { max_flow, .. } => 0.5 * max_flow,
        };
        let h_cyl = self.p.cylinder.h_cyl(n);
        let x2 = self.y[ix::X2];
        let x3 = self.y[ix::X3];
        let t_eo = self.y[ix::T3];
        let m_rg = cylinder::residual_mass(
            f.p_3,
            self.p.cylinder.clearance_volume(),
            self.p.gas.r_exh,
            t_eo,
        );
        let (air, bg) = cylinder::induction(f.m_ei * h_cyl, x2, m_rg, x3);
        let (x_co, lambda) = cylinder::combustion(air, bg, m_f * h_cyl, self.p.fuel.sigma0);
        let mut r = [0.0; rec::K];
        r[rec::M_EI] = f.m_ei;
        r[rec::T2] = self.y[ix::T2];
        r[rec::X2] = x2;
        r[rec::AIR_IN] = air;
        r[rec::BG_IN] = bg;
        r[rec::P2] = f.p_2;
        r[rec::M_F] = m_f;
        r[rec::E] = 0.4;
        r[rec::E_COMB] = 1.0;
        r[rec::LAMBDA] = lambda;
        r[rec::X_CO] = x_co;
        r[rec::M_RG] = m_rg;
        r[rec::X_OUT] = x_co;
        r[rec::T_IVC] = self.y[ix::T2];
        self.cyl.fill(r);
        self.pipe2.fill(x2);
        self.pipe3.fill(x3);
        self.wall_lag.z = t_eo;
        self.act_vtg.hold(cmd.u_vtg);
        self.act_egr.hold(cmd.u_egr);
        self.act_thr.hold(cmd.u_thr);
        let w_e = n * std::f64::consts::PI / 30.0;
        let (u_dcv, u_pcv) = self.rail_ctrl.hold(&self.p.rail, cmd.p_f_des, w_e, m_f);
        self.act_dcv.hold(u_dcv);
        self.act_pcv.hold(u_pcv);
        self.y[ix::PF] = cmd.p_f_des;
        self.lu = None;
    }

    /// Runs `cmd` for `seconds` with the wall lag bypassed: the steady state of the model
    /// (all states at rest; the wall lag has unit static gain so it does not change it).
    pub fn settle(&mut self, cmd: &Command, seconds: f64) {
        self.quasi_static_walls = true;
        let steps = (seconds / self.settings.step).round() as usize;
        for _ in 0..steps {
            self.step(cmd);
        }
        self.quasi_static_walls = false;
        self.t = 0.0;
    }

    /// The engine over another scalar: the same state, as constants (the start of a recorded
    /// run).
    pub fn lift(&self) -> Engine<Var> {
        let mut e = self.map(&mut Var::cst);
        e.lu = self.lu.as_ref().map(VarLu::lift);
        e
    }

    /// The engine with every state value an input of the thread's recording, in the order of
    /// [`Engine::map`] (the start of a recording that continues another one: see
    /// [`Engine::<Var>::recorded_values`]). The integrator's factorisation is carried as a
    /// constant, which is exact when the next step refreshes it ([`Engine::refreshes_jacobian`]).
    pub fn lift_as_inputs(&self) -> Engine<Var> {
        let mut e = self.map(&mut Var::input);
        e.lu = self.lu.as_ref().map(VarLu::lift);
        e
    }
}

impl Engine<Var> {
    /// The recorded values of the state, in the order [`Engine::lift_as_inputs`] makes inputs of
    /// them.
    pub fn recorded_values(&self) -> Vec<Var> {
        let mut out = Vec::new();
        let _ = self.map(&mut |v: Var| {
            out.push(v);
            v.val()
        });
        out
    }
}

impl<T: Real> Engine<T> {
    /// The engine with every state value mapped by `f` (in a fixed order: the ODE state, the
    /// delay lines, the actuators, the controllers, the combustion terms), without the cached
    /// factorisation of the integrator.
    pub fn map<U: Real>(&self, f: &mut impl FnMut(T) -> U) -> Engine<U> {
        Engine {
            p: self.p.clone(),
            settings: self.settings,
            t: self.t,
            y: self.y.map(&mut *f),
            air: self.air,
            exh: self.exh,
            psi_thr: self.psi_thr,
            psi_egr: self.psi_egr,
            psi_orifice: self.psi_orifice,
            cyl: self.cyl.map(f),
            pipe2: self.pipe2.map(f),
            pipe3: self.pipe3.map(f),
            act_vtg: self.act_vtg.map(f),
            act_egr: self.act_egr.map(f),
            act_thr: self.act_thr.map(f),
            act_dcv: self.act_dcv.map(f),
            act_pcv: self.act_pcv.map(f),
            rail_ctrl: RailController {
                integral: f(self.rail_ctrl.integral),
            },
            wall_lag: LagCompensator {
                z: f(self.wall_lag.z),
            },
            geometry: self.geometry.clone(),
            burn_offset: f(self.burn_offset),
            last_m_f_cyc: f(self.last_m_f_cyc),
            quasi_static_walls: self.quasi_static_walls,
            steps: self.steps,
            lu: None,
        }
    }

    /// Whether the next step refactors the integrator's matrix (so it uses nothing of the
    /// cached factorisation).
    pub fn refreshes_jacobian(&self) -> bool {
        match self.settings.method {
            Method::LinearlyImplicitEuler { jacobian_every } => {
                self.lu.is_none() || self.steps.is_multiple_of(jacobian_every.max(1) as u64)
            }
            Method::Rk4 => true,
        }
    }

    /// Gas-path flows at state `y` for the given actuator positions.
    fn flows(&self, y: &State<T>, n: f64, u_vtg: T, u_egr: T, u_thr: T) -> Flows<T> {
        self.flows_reusing(y, n, u_vtg, u_egr, u_thr, None)
    }

    /// [`Engine::flows`], with `reuse = Some((base, changed))`: `base` the flows at a state that
    /// differs from `y` only in the states of the bit set `changed` (bit i: state i), each
    /// quantity that depends on none of them taken from `base` (the same inputs, so the same
    /// value: the Jacobian's perturbed evaluations, [`Engine::jacobian`], recompute only what
    /// the perturbed state changes).
    fn flows_reusing(
        &self,
        y: &State<T>,
        n: f64,
        u_vtg: T,
        u_egr: T,
        u_thr: T,
        reuse: Option<(&Flows<T>, u16)>,
    ) -> Flows<T> {
        // the base's value of a quantity that depends on the states `mask` only, when none of
        // them changed
        let kept = |mask: u16| {
            reuse
                .filter(|&(_, changed)| changed & mask == 0)
                .map(|r| r.0)
        };
        let p = &self.p;
        let g = &p.gas;
        let r = &p.receivers;
        let (t21, t2, t3, t4) = (y[ix::T21], y[ix::T2], y[ix::T3], y[ix::T4]);
        let p_21 =
            kept(dep::P21).map_or_else(|| r.boost.pressure(self.air, y[ix::M21], t21), |b| b.p_21);
        let p_2 =
            kept(dep::P2).map_or_else(|| r.intake.pressure(self.air, y[ix::M2], t2), |b| b.p_2);
        let p_3 =
            kept(dep::P3).map_or_else(|| r.exhaust.pressure(self.exh, y[ix::M3], t3), |b| b.p_3);
        let p_4 = kept(dep::P4).map_or_else(
            || r.after_turbine.pressure(self.exh, y[ix::M4], t4),
            |b| b.p_4,
        );
        let (m_c, t_c, power_c, surge_ratio, t_ic) = match kept(dep::COMPRESSOR) {
            Some(b) => (b.m_c, b.t_c, b.power_c, b.surge_ratio, b.t_ic),
            None => {
                let comp = Compressor::with_orifice(
                    &p.compressor,
                    g.kappa_air,
                    g.cp_air,
                    g.r_air,
                    self.psi_orifice,
                );
                let c = comp.eval(y[ix::WTC], g.p_amb, g.t_amb, p_21);
                let t_ic = p.intercooler.outlet(c.mass_flow, c.t_out);
                (c.mass_flow, c.t_out, c.power, c.surge_ratio, t_ic)
            }
        };
        let m_thr = kept(dep::THROTTLE).map_or_else(
            || {
                self.psi_thr
                    .mass_flow(throttle_area(&p.throttle, u_thr), p_21, t21, p_2, g.r_air)
            },
            |b| b.m_thr,
        );
        let (m_egr, t_egr) = match kept(dep::EGR) {
            Some(b) => (b.m_egr, b.t_egr),
            None => {
                let m_egr =
                    self.psi_egr
                        .mass_flow(egr_area(&p.egr_valve, u_egr), p_3, t3, p_2, g.r_exh);
                (m_egr, p.egr_cooler.outlet(m_egr, t3))
            }
        };
        let (lambda_l, m_ei) = match kept(dep::CYLINDER) {
            Some(b) => (b.lambda_l, b.m_ei),
            None => {
                let lambda_l = p.cylinder.volumetric_efficiency(n, p_2, p_3);
                (
                    lambda_l,
                    p.cylinder.intake_flow(lambda_l, n, p_2 / (t2 * g.r_air)),
                )
            }
        };
        let (m_t, t_t, power_t) = match kept(dep::TURBINE) {
            Some(b) => (b.m_t, b.t_t, b.power_t),
            None => {
                let turb = Turbine {
                    p: &p.turbine,
                    kappa: g.kappa_exh,
                    cp: g.cp_exh(),
                    r: g.r_exh,
                };
                let tu = turb.eval(u_vtg.clamp(0.0, 1.0), y[ix::WTC], p_3, t3, p_4);
                (tu.mass_flow, tu.t_out, tu.power)
            }
        };
        let m_tail = kept(dep::P4).map_or_else(
            || p.tailpipe.mass_flow(p_4, t4, g.p_amb, g.r_exh),
            |b| b.m_tail,
        );
        let q_manifold = kept(dep::bit(ix::T3)).map_or_else(
            || t3.rsub(p.exhaust.manifold_t_wall) * p.exhaust.manifold_ha,
            |b| b.q_manifold,
        );
        Flows {
            p_21,
            p_2,
            p_3,
            p_4,
            m_c,
            t_c,
            power_c,
            surge_ratio,
            t_ic,
            m_thr,
            m_egr,
            t_egr,
            m_ei,
            lambda_l,
            m_t,
            t_t,
            power_t,
            m_tail,
            q_manifold,
        }
    }

    /// The right-hand side dy/dt for the inputs held over a step, and the flows.
    fn rhs(&self, y: &State<T>, h: &Held<T>) -> Rhs<T> {
        let f = self.flows(y, h.n, h.u_vtg, h.u_egr, h.u_thr);
        (self.rates(y, h, &f, None).0, f)
    }

    /// The right-hand side dy/dt at `y` from the flows `f` there (the balances of the
    /// receivers, the turbocharger and the rail). With `reuse = Some((base, changed))`, `base`
    /// the right-hand side at a state that differs from `y` only in the states of the bit set
    /// `changed`: the rows that depend on none of them are `base`'s (as in
    /// [`Engine::flows_reusing`]). Also returns the bit set of the rows computed afresh.
    fn rates(
        &self,
        y: &State<T>,
        h: &Held<T>,
        f: &Flows<T>,
        reuse: Option<(&State<T>, u16)>,
    ) -> (State<T>, u16) {
        let p = &self.p;
        let r = &p.receivers;
        let (mut d, mut fresh) = match reuse {
            Some((b, _)) => (*b, 0u16),
            None => (State::<T>::from_element(T::cst(0.0)), u16::MAX),
        };
        // whether the rows `rows`, which depend on the states `mask`, are to be computed
        let mut due = |mask: u16, rows: u16| {
            let due = reuse.is_none_or(|(_, changed)| changed & mask != 0);
            if due {
                fresh |= rows;
            }
            due
        };
        let zero = T::cst(0.0);
        if due(dep::R21, dep::bit(ix::M21) | dep::bit(ix::T21)) {
            let r21 = r.boost.rates(
                self.air,
                y[ix::M21],
                y[ix::T21],
                zero,
                &[Inflow {
                    m: f.m_c,
                    t: f.t_ic,
                    x: zero,
                }],
                f.m_thr,
                zero,
                zero,
            );
            d[ix::M21] = r21.dm;
            d[ix::T21] = r21.dt;
        }
        if due(
            dep::R2,
            dep::bit(ix::M2) | dep::bit(ix::T2) | dep::bit(ix::X2),
        ) {
            let r2 = r.intake.rates(
                self.air,
                y[ix::M2],
                y[ix::T2],
                y[ix::X2],
                &[
                    Inflow {
                        m: f.m_thr,
                        t: y[ix::T21],
                        x: zero,
                    },
                    Inflow {
                        m: f.m_egr,
                        t: f.t_egr,
                        x: y[ix::X3],
                    },
                ],
                f.m_ei,
                zero,
                h.x_pipe2,
            );
            d[ix::M2] = r2.dm;
            d[ix::T2] = r2.dt;
            d[ix::X2] = r2.dx;
        }
        if due(
            dep::R3,
            dep::bit(ix::M3) | dep::bit(ix::T3) | dep::bit(ix::X3),
        ) {
            let r3 = r.exhaust.rates(
                self.exh,
                y[ix::M3],
                y[ix::T3],
                y[ix::X3],
                &[Inflow {
                    m: h.m_out,
                    t: h.t_eo,
                    x: h.x_out,
                }],
                f.m_t + f.m_egr,
                f.q_manifold,
                h.x_pipe3,
            );
            d[ix::M3] = r3.dm;
            d[ix::T3] = r3.dt;
            d[ix::X3] = r3.dx;
        }
        if due(dep::R4, dep::bit(ix::M4) | dep::bit(ix::T4)) {
            let r4 = r.after_turbine.rates(
                self.exh,
                y[ix::M4],
                y[ix::T4],
                zero,
                &[Inflow {
                    m: f.m_t,
                    t: f.t_t,
                    x: zero,
                }],
                f.m_tail,
                zero,
                zero,
            );
            d[ix::M4] = r4.dm;
            d[ix::T4] = r4.dt;
        }
        if due(dep::RWTC, dep::bit(ix::WTC)) {
            // Turbocharger inertia (B.42) as a power balance: Theta w dw/dt = P_t - P_c - k w^2.
            let tc = &p.turbo;
            let w = y[ix::WTC];
            d[ix::WTC] = (f.power_t - f.power_c)
                / (smax(w, tc.w_floor, 0.5 * tc.w_floor) * tc.inertia)
                - w * tc.damping / tc.inertia;
        }
        if due(dep::bit(ix::PF), dep::bit(ix::PF)) {
            let w_e = h.n * std::f64::consts::PI / 30.0;
            d[ix::PF] = p.rail.dp_dt(y[ix::PF], w_e, h.m_f, h.u_dcv, h.u_pcv);
        }
        (d, fresh)
    }

    /// Torque model at the current combustion event for fuel `m_f` [kg/s], with the burn
    /// offset `burn_offset` [deg CA] (over any scalar: the fuel controller's derivative).
    #[allow(clippy::too_many_arguments)]
    fn torque_at<U: Real>(
        p: &EngineParams,
        n: f64,
        m_f: U,
        ivc: &[U; rec::K],
        f: &Flows<U>,
        p_f: U,
        u_soi: U,
        burn_offset: U,
    ) -> (TorqueOut<U>, U, U) {
        let w_e = n * std::f64::consts::PI / 30.0;
        let m_f_cyc = m_f * p.cylinder.h_cyl(n);
        let lambda = ivc[rec::AIR_IN] / (m_f_cyc.max(1e-12) * p.fuel.sigma0);
        let m_e = ivc[rec::AIR_IN] + ivc[rec::BG_IN];
        let x_bg = ivc[rec::BG_IN] / m_e.max(1e-12);
        let phi_b50 = p.burn.phi_b50(u_soi, n, m_f_cyc, p_f) + burn_offset;
        let ti = TorqueInputs {
            w_e,
            m_f,
            p_3: f.p_3,
            p_2: f.p_2,
            lambda,
            x_bg,
            p_f,
            rho_f: p.rail.rho_f,
            phi_b50,
        };
        (
            p.torque.eval(&ti, p.fuel.h_l, p.cylinder.displacement),
            lambda,
            phi_b50,
        )
    }

    /// Feed-forward fuel controller (7.2) for the current state: the root in `f64`
    /// ([`fuel_value`]); recorded, its derivative by the implicit function theorem (the exact
    /// derivative of the root the solver converges to, 1e-12 relative).
    #[allow(clippy::too_many_arguments)]
    fn fuel_for(
        &self,
        n: f64,
        t_req: T,
        max_flow: f64,
        ivc: &[T; rec::K],
        f: &Flows<T>,
        p_f: T,
        u_soi: T,
    ) -> T {
        let (ivc_v, f_v) = (ivc.map(|v| v.val()), f.vals());
        let (p_fv, u_soiv, offset) = (p_f.val(), u_soi.val(), self.burn_offset.val());
        let m = fuel_value(
            &self.p,
            n,
            t_req.val(),
            max_flow,
            &ivc_v,
            &f_v,
            p_fv,
            u_soiv,
            offset,
        );
        if !(T::TAPED && m > 0.0 && m < max_flow) {
            return T::cst(m);
        }
        let residual = Self::torque_at(&self.p, n, T::cst(m), ivc, f, p_f, u_soi, self.burn_offset)
            .0
            .torque
            - t_req;
        let (ivc_c, f_c) = (ivc_v.map(Var::cst), f_v.lift::<Var>());
        let slope = ad::local_derivative(m, |mv| {
            Engine::<Var>::torque_at(
                &self.p,
                n,
                mv,
                &ivc_c,
                &f_c,
                Var::cst(p_fv),
                Var::cst(u_soiv),
                Var::cst(offset),
            )
            .0
            .torque
        });
        ad::implicit(m, residual, slope)
    }

    /// Advances one step with the desired inputs `cmd`; returns the outputs at the step's start.
    pub fn step(&mut self, cmd: &Command<T>) -> Sample<T> {
        let hstep = self.settings.step;
        let n = cmd.n.max(1.0);
        let w_e = n * std::f64::consts::PI / 30.0;
        let u_vtg = self.act_vtg.step(cmd.u_vtg.clamp(0.0, 1.0));
        let u_egr = self.act_egr.step(cmd.u_egr.clamp(0.0, 1.0));
        let u_thr = self.act_thr.step(cmd.u_thr.clamp(0.0, 1.0));
        let f0 = self.flows(&self.y, n, u_vtg, u_egr, u_thr);
        let [d_ex_in, d_in_co, d_co_ex] = self
            .p
            .cylinder
            .delays_deg
            .map(|d| CylinderParams::delay_time(d, n));
        let age = |d: f64| d - hstep;
        // each lookup with the derivatives of the fields this step reads from it
        let fields = |f: &[usize]| f.iter().fold(0u32, |m, &j| m | 1 << j);
        let rec_exin = self
            .cyl
            .at_fields(age(d_ex_in), fields(&[rec::M_RG, rec::X_OUT]));
        let rec_ivc = self.cyl.at_fields(
            age(d_in_co),
            fields(&[rec::AIR_IN, rec::BG_IN, rec::P2, rec::T_IVC]),
        );
        let rec_coex = self.cyl.at_fields(
            age(d_co_ex),
            fields(&[rec::M_F, rec::X_CO, rec::E, rec::E_COMB, rec::LAMBDA]),
        );
        let rec_inex = self.cyl.at_fields(
            age(d_in_co + d_co_ex),
            fields(&[rec::M_EI, rec::T2, rec::X2]),
        );
        let p_f = self.y[ix::PF];
        let every = (self.settings.combustion_period / hstep).round() as u64;
        if every > 0 && self.steps.is_multiple_of(every) {
            self.update_burn_offset(n, &rec_ivc, p_f, cmd.u_soi);
        }
        // combustion event now: fuel, composition, torque
        // The torque rises monotonically with fuel, so the capped solution is the smooth minimum of
        // the uncapped one (the driver's demand, which the ECU maps use) and the cap.
        let (m_f, m_f_demand) = match cmd.fuel {
            Fuel::Flow(m) => (m.max(0.0), m.max(0.0)),
            Fuel::Torque { torque, max_flow } => {
                let t_req = fuel::required_torque(
                    torque,
                    self.p.inertia,
                    cmd.dn_dt * std::f64::consts::PI / 30.0,
                );
                let ceiling = 4.0 * max_flow.max(1e-4);
                let demand = self.fuel_for(n, t_req, ceiling, &rec_ivc, &f0, p_f, cmd.u_soi);
                (
                    smin(demand, max_flow.max(0.0), 0.01 * max_flow.max(1e-6)).max(0.0),
                    demand,
                )
            }
        };
        let cp = &self.p.cylinder;
        let h_cyl = cp.h_cyl(n);
        let m_f_cyc = m_f * h_cyl;
        let (tq, lambda, phi_b50) = Self::torque_at(
            &self.p,
            n,
            m_f,
            &rec_ivc,
            &f0,
            p_f,
            cmd.u_soi,
            self.burn_offset,
        );
        let (x_co, _) = cylinder::combustion(
            rec_ivc[rec::AIR_IN],
            rec_ivc[rec::BG_IN],
            m_f_cyc,
            self.p.fuel.sigma0,
        );
        // exhaust event now (7.20, 7.28, 7.41-7.46)
        let m_out = rec_inex[rec::M_EI] + rec_coex[rec::M_F];
        let x_out = rec_coex[rec::X_CO];
        let t_static = self.p.exhaust.engine_out_static(
            rec_inex[rec::M_EI],
            rec_inex[rec::T2],
            rec_inex[rec::X2],
            rec_coex[rec::M_F],
            rec_coex[rec::E],
            rec_coex[rec::E_COMB],
            rec_coex[rec::LAMBDA],
            self.p.fuel.h_l,
            x_out,
        );
        let lag = if self.quasi_static_walls {
            [0.0, 0.0]
        } else {
            self.p.exhaust.lag
        };
        let t_eo = self.wall_lag.step(lag, t_static, m_out, hstep);
        // induction event now (7.21-7.24)
        let m_rg = cylinder::residual_mass(f0.p_3, cp.clearance_volume(), self.p.gas.r_exh, t_eo);
        let m_in = f0.m_ei * h_cyl;
        let (air_in, bg_in) = cylinder::induction(
            m_in,
            self.y[ix::X2],
            rec_exin[rec::M_RG],
            rec_exin[rec::X_OUT],
        );
        let t_ivc = (m_in * self.y[ix::T2] + rec_exin[rec::M_RG] * t_eo)
            / (m_in + rec_exin[rec::M_RG]).max(1e-12);
        // rail controller and valves
        let (dcv_des, pcv_des) =
            self.rail_ctrl
                .step(&self.p.rail, cmd.p_f_des, p_f, w_e, m_f, hstep);
        let u_dcv = self.act_dcv.step(dcv_des);
        let u_pcv = self.act_pcv.step(pcv_des);
        let held = Held {
            n,
            u_vtg,
            u_egr,
            u_thr,
            u_dcv,
            u_pcv,
            m_f,
            m_out,
            t_eo,
            x_out,
            x_pipe2: self.pipe2.delayed(self.p.receivers.intake.pipe_volume()),
            x_pipe3: self.pipe3.delayed(self.p.receivers.exhaust.pipe_volume()),
        };
        let sample = Sample {
            t: self.t,
            n_e: n,
            u_vtg,
            u_egr,
            u_thr,
            u_soi: cmd.u_soi,
            p_f,
            p_f_des: cmd.p_f_des,
            m_f,
            m_f_demand,
            m_f_cyc,
            torque: tq.torque,
            p_21: f0.p_21,
            p_2: f0.p_2,
            p_3: f0.p_3,
            p_4: f0.p_4,
            temp_21: self.y[ix::T21],
            temp_2: self.y[ix::T2],
            temp_3: self.y[ix::T3],
            temp_4: self.y[ix::T4],
            temp_eo: t_eo,
            x_2: self.y[ix::X2],
            x_3: self.y[ix::X3],
            egr_rate: f0.m_egr / (f0.m_egr + f0.m_thr).max(1e-9),
            lambda,
            w_tc: self.y[ix::WTC],
            m_air: f0.m_c,
            m_thr: f0.m_thr,
            m_egr: f0.m_egr,
            m_ei: f0.m_ei,
            m_t: f0.m_t,
            surge_ratio: f0.surge_ratio,
            phi_b50,
            m_e: rec_ivc[rec::AIR_IN] + rec_ivc[rec::BG_IN],
            m_air_ivc: rec_ivc[rec::AIR_IN],
            x_bg_ivc: rec_ivc[rec::BG_IN] / (rec_ivc[rec::AIR_IN] + rec_ivc[rec::BG_IN]).max(1e-12),
            p_ivc: rec_ivc[rec::P2],
            temp_ivc: rec_ivc[rec::T_IVC],
            power_c: f0.power_c,
            power_t: f0.power_t,
        };
        // integrate the gas path over [t, t + h]
        self.integrate(&held, &f0);
        // record this step's events in the histories
        let mut r = [T::cst(0.0); rec::K];
        r[rec::M_EI] = f0.m_ei;
        r[rec::T2] = sample.temp_2;
        r[rec::X2] = sample.x_2;
        r[rec::AIR_IN] = air_in;
        r[rec::BG_IN] = bg_in;
        r[rec::P2] = f0.p_2;
        r[rec::M_F] = m_f;
        r[rec::E] = tq.e;
        r[rec::E_COMB] = tq.e_comb;
        r[rec::LAMBDA] = lambda;
        r[rec::X_CO] = x_co;
        r[rec::M_RG] = m_rg;
        r[rec::X_OUT] = x_out;
        r[rec::T_IVC] = t_ivc;
        self.cyl.push(r);
        self.last_m_f_cyc = m_f_cyc;
        let rho2 = f0.p_2 / (sample.temp_2 * self.p.gas.r_air);
        let m2_in = f0.m_thr + f0.m_egr;
        self.pipe2.push(
            m2_in * hstep / rho2,
            f0.m_egr * sample.x_3 / m2_in.max(1e-12),
        );
        let rho3 = f0.p_3 / (sample.temp_3 * self.p.gas.r_exh);
        self.pipe3.push(m_out * hstep / rho3, x_out);
        self.t += hstep;
        self.steps += 1;
        sample
    }

    /// Re-levels phi_b50 on the combustion model for the charge at IVC and the last fuel
    /// (recorded: the combustion model as a leaf, [`ad::leaf`]).
    fn update_burn_offset(&mut self, n: f64, ivc: &[T; rec::K], p_f: T, u_soi: T) {
        let m_e = ivc[rec::AIR_IN] + ivc[rec::BG_IN];
        let m_f_cyc = if self.last_m_f_cyc.val() > 0.0 {
            self.last_m_f_cyc
        } else {
            T::cst(0.3 * self.p.ecu.full_load.eval(n))
        };
        let x_bg = ivc[rec::BG_IN] / m_e.max(1e-12);
        let geo = &self.geometry;
        let inputs = [
            m_f_cyc,
            ivc[rec::P2],
            ivc[rec::T_IVC],
            m_e,
            x_bg,
            p_f,
            u_soi,
        ];
        let phi = ad::leaf(&inputs, |v| {
            combustion::phi_b50(&Charge::from_values(n, v), geo)
        });
        self.burn_offset = phi - self.p.burn.phi_b50(u_soi, n, m_f_cyc, p_f);
    }

    /// One step of the integrator from the state `y` where the flows are `f0` (those the step
    /// computed for its events: the same inputs).
    fn integrate(&mut self, held: &Held<T>, f0: &Flows<T>) {
        let h = self.settings.step;
        match self.settings.method {
            Method::LinearlyImplicitEuler { jacobian_every } => {
                let base = (self.rates(&self.y, held, f0, None).0, *f0);
                let refresh =
                    self.lu.is_none() || self.steps.is_multiple_of(jacobian_every.max(1) as u64);
                let j = refresh.then(|| self.jacobian(&self.y, held, &base));
                let dy = T::w_solve(&mut self.lu, j.as_ref(), h, &base.0.into());
                for (y, d) in self.y.iter_mut().zip(dy) {
                    *y += d;
                }
            }
            Method::Rk4 => {
                let y = self.y;
                let shifted = |k: &State<T>, c: f64| State::<T>::from_fn(|i, _| y[i] + k[i] * c);
                let k1 = self.rates(&y, held, f0, None).0;
                let k2 = self.rhs(&shifted(&k1, 0.5 * h), held).0;
                let k3 = self.rhs(&shifted(&k2, 0.5 * h), held).0;
                let k4 = self.rhs(&shifted(&k3, h), held).0;
                self.y = State::<T>::from_fn(|i, _| {
                    y[i] + (k1[i] + k2[i] * 2.0 + k3[i] * 2.0 + k4[i]) * (h / 6.0)
                });
            }
        }
        self.sanitize();
    }

    /// Forward-difference Jacobian of the held right-hand side, by columns (`j[i]` = df/dy_i),
    /// at `y` where the right-hand side and flows are `base`. Each perturbed evaluation
    /// recomputes only what depends on the perturbed state ([`Engine::rates`]); a row it
    /// takes from `base` has the difference (f_r - f_r) / d, a constant 0 (in the same
    /// operations, so the same bits as the dense evaluation), which records nothing.
    fn jacobian(&self, y: &State<T>, held: &Held<T>, base: &Rhs<T>) -> [[T; N]; N] {
        let f = &base.0;
        let mut j = [[T::cst(0.0); N]; N];
        for (i, col) in j.iter_mut().enumerate() {
            let d = jacobian_step(y, i);
            let mut yp = *y;
            yp[i] += d;
            let changed = dep::bit(i);
            let (u_vtg, u_egr, u_thr) = (held.u_vtg, held.u_egr, held.u_thr);
            let fl = self.flows_reusing(&yp, held.n, u_vtg, u_egr, u_thr, Some((&base.1, changed)));
            let (fp, fresh) = self.rates(&yp, held, &fl, Some((&base.0, changed)));
            for (r, c) in col.iter_mut().enumerate() {
                *c = if fresh & dep::bit(r) != 0 {
                    (fp[r] - f[r]) / d
                } else {
                    T::cst((fp[r].val() - f[r].val()) / d.val())
                };
            }
        }
        j
    }

    /// Keeps the state physical after a step (a guard that never acts on a normal trajectory).
    fn sanitize(&mut self) {
        for i in [ix::M21, ix::M2, ix::M3, ix::M4] {
            self.y[i] = self.y[i].max(1e-7);
        }
        for i in [ix::T21, ix::T2, ix::T3, ix::T4] {
            self.y[i] = self.y[i].clamp(200.0, 2500.0);
        }
        for i in [ix::X2, ix::X3] {
            self.y[i] = self.y[i].clamp(0.0, 1.0);
        }
        self.y[ix::WTC] = self.y[ix::WTC].max(0.0);
        self.y[ix::PF] = self.y[ix::PF].max(1e5);
    }

    /// Gas-path flows at the current state (for balances and tests).
    pub fn current_flows(&self, n: f64) -> Flows<T> {
        self.flows(
            &self.y,
            n,
            self.act_vtg.position,
            self.act_egr.position,
            self.act_thr.position,
        )
    }
}

/// The forward-difference step of state i in [`Engine::jacobian`]: 1e-7 (|y_i| + scale_i),
/// in the state's units.
fn jacobian_step<T: Real>(y: &State<T>, i: usize) -> T {
    const SCALE: [f64; N] = [
        1e-4, 300.0, 1e-4, 300.0, 1.0, 1e-4, 300.0, 1.0, 1e-4, 300.0, 1e4, 1e8,
    ];
    (y[i].abs() + SCALE[i]) * 1e-7
}

/// The fuel flow [kg/s] of the feed-forward controller (7.2, Table 7.2) for the values of the
/// state (see [`Engine::fuel_for`]).
#[allow(clippy::too_many_arguments)]
fn fuel_value(
    p: &EngineParams,
    n: f64,
    t_req: f64,
    max_flow: f64,
    ivc: &[f64; rec::K],
    f: &Flows,
    p_f: f64,
    u_soi: f64,
    burn_offset: f64,
) -> f64 {
    let w_e = n * std::f64::consts::PI / 30.0;
    let v_d = p.cylinder.displacement;
    // Table 7.2 lines 1-3: losses at p_mf = 0 and injection factors set to 1 give a lower bound.
    let m_e = ivc[rec::AIR_IN] + ivc[rec::BG_IN];
    let e_b = p.torque.e_base(w_e, ivc[rec::BG_IN] / m_e.max(1e-12));
    let c = torque::p_mf(p.fuel.h_l, 1.0, v_d, w_e);
    let loss0 = p
        .torque
        .p_m0(w_e, 0.0, f.p_2, f.p_3, 0.0, p_f, p.rail.rho_f, v_d);
    let per_kg = p
        .torque
        .p_m0(w_e, c, f.p_2, f.p_3, 1.0, p_f, p.rail.rho_f, v_d)
        - loss0;
    let slope = e_b * c - per_kg;
    let p_req = t_req * 4.0 * std::f64::consts::PI / v_d;
    let m_lo = if slope > 0.0 {
        ((p_req + loss0) / slope).max(0.0)
    } else {
        0.0
    };
    fuel::fuel_for_torque(
        |m| {
            Engine::<f64>::torque_at(p, n, m, ivc, f, p_f, u_soi, burn_offset)
                .0
                .torque
        },
        t_req,
        m_lo,
        max_flow,
    )
}

impl<T: Real> Flows<T> {
    /// The values.
    pub fn vals(&self) -> Flows {
        self.map(|v| v.val())
    }

    /// The flows over another scalar (values as constants).
    pub fn lift<U: Real>(&self) -> Flows<U> {
        self.map(|v| U::cst(v.val()))
    }

    fn map<U: Real>(&self, g: impl Fn(T) -> U) -> Flows<U> {
        Flows {
            p_21: g(self.p_21),
            p_2: g(self.p_2),
            p_3: g(self.p_3),
            p_4: g(self.p_4),
            m_c: g(self.m_c),
            t_c: g(self.t_c),
            power_c: g(self.power_c),
            surge_ratio: g(self.surge_ratio),
            t_ic: g(self.t_ic),
            m_thr: g(self.m_thr),
            m_egr: g(self.m_egr),
            t_egr: g(self.t_egr),
            m_ei: g(self.m_ei),
            lambda_l: g(self.lambda_l),
            m_t: g(self.m_t),
            t_t: g(self.t_t),
            power_t: g(self.power_t),
            m_tail: g(self.m_tail),
            q_manifold: g(self.q_manifold),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_jacobian_reusing_the_unperturbed_evaluation_is_the_dense_one_bit_for_bit() {
        // Away from a steady state (a VTG and EGR step), every column against the full
        // right-hand side at the perturbed state: the same bits, and the skipped rows zero.
        let mut cmd = Command {
            n: 2000.0,
            dn_dt: 0.0,
            u_vtg: 0.6,
            u_egr: 0.2,
            u_thr: 1.0,
            p_f_des: 1e8,
            u_soi: -4.0,
            fuel: Fuel::Flow(4e-3),
        };
        let mut e = Engine::new(EngineParams::light_duty(), Settings::default(), &cmd);
        e.settle(&cmd, 0.3);
        (cmd.u_vtg, cmd.u_egr) = (0.3, 0.5);
        for _ in 0..15 {
            e.step(&cmd);
        }
        let f = e.current_flows(cmd.n);
        let held = Held {
            n: cmd.n,
            u_vtg: e.act_vtg.position,
            u_egr: e.act_egr.position,
            u_thr: e.act_thr.position,
            u_dcv: e.act_dcv.position,
            u_pcv: e.act_pcv.position,
            m_f: 4e-3,
            m_out: f.m_ei + 4e-3,
            t_eo: e.y[ix::T3] + 50.0,
            x_out: 0.35,
            x_pipe2: e.y[ix::X2] * 1.1,
            x_pipe3: e.y[ix::X3] * 0.9,
        };
        let base = e.rhs(&e.y, &held);
        let j = e.jacobian(&e.y, &held, &base);
        let mut zeros = 0;
        for (i, col) in j.iter().enumerate() {
            let d = jacobian_step(&e.y, i);
            let mut yp = e.y;
            yp[i] += d;
            let (fp, _) = e.rhs(&yp, &held);
            for (r, c) in col.iter().enumerate() {
                assert_eq!(
                    c.to_bits(),
                    ((fp[r] - base.0[r]) / d).to_bits(),
                    "J[{r}][{i}]"
                );
                zeros += usize::from(*c == 0.0);
            }
        }
        assert!(zeros > 40, "{zeros} zeros: the sparsity the reuse skips");
    }
}
