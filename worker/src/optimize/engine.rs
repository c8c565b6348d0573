//! The mean-value engine as the optimisation problem (7.58): the reference transient of a case
//! (the baseline ECU's run), the replay of its commands with some inputs replaced by the
//! piecewise-constant parameters (7.57), and the cost of a run (7.59), (7.62).
//!
//! Each simulation starts from a clone of the engine as it stands when the window opens (all
//! runs agree before t0: the inputs there are the reference's) and steps the fixed-step
//! integrator to the end of the cost interval (the window (7.55) and its tail by default, on
//! which the inputs return to the reference, [`EngineCase::shooting_value`]), so the cost is a
//! deterministic, smooth function of q. Finite-difference gradients go further
//! ([`EngineCase::costs_along_axes`]): a perturbed run starts from the unperturbed run's state
//! where the perturbed segment opens.
//! The fuel always comes from the feed-forward torque controller (7.52, Table 7.2): the torque
//! request is the torque the engine delivered in the reference run (the ECU's, whose smoke
//! limiter shapes it), so the optimised run delivers the reference torque, which removes the
//! speed path constraint (7.3.2) and keeps the comparison fair (same work). In the driveability
//! case the request is the optimised load torque T_l instead. The fuel is capped at the
//! full-load flow only: the ECU's smoke limiter is left out, or the optimiser would lower NOx by
//! starving the engine of fuel and torque; inputs that leave too little air for the request are
//! punished by the soot they produce (and, past the cap, by the torque they lose). The lost
//! work itself is not priced by (7.59): in the load drop with u_soi alone the optimum retards
//! injection and the window's work falls to 91 % of the reference's (measured: NOx 35 %, PM
//! 555 %, fuel 115 %; the NOx saved, 0.047 g, outweighs w = 10 times the PM added, 0.029 g);
//! our reading: late injection at the 80 % load before the drop needs more fuel than the cap. The reference
//! row is the replay of the ECU's commands under this rule, which reproduces the ECU run
//! (tested).

use serde::{Deserialize, Serialize};

use super::cost::{Totals, Transient, driveability_cost, emission_cost};
use rayon::prelude::*;
use std::sync::Mutex;

use super::emissions::FittedEmissions;
use super::params::{Cost, CostInterval, Input, OptimizeSpec};
use super::problem::{Parametrisation, TransientProblem};
use super::validity::{RunValidity, ValidityPenalty};
use crate::combustion::{self, Charge, EngineGeometry};
use crate::method::JobError;
use crate::mvem::ad::{self, Real, Tape, Var};
use crate::mvem::ecu::Ecu;
use crate::mvem::{Command, Engine, EngineParams, Fuel, Sample, Settings};
use crate::progress::{CancelFlag, Ctx};

/// Integrator step [s] (the model's default fixed step).
pub const STEP: f64 = 2e-3;
/// The transient is sampled (emission model, cost quadrature, output) every this many steps:
/// 10 ms, the period `simulate` evaluates emissions at.
pub const SAMPLE_EVERY: usize = 5;
/// The fraction of the recorded steps the first of the two halves of an exact gradient records
/// ([`EngineCase::cost_gradient`]): the second half also replays the first in `f64` and sweeps
/// its own tape before the first's can be swept, so the first takes the larger share.
const SPLIT: f64 = 0.6;

/// A run being recorded on the thread's tape: the parameters (the tape's inputs), the engine,
/// the samples so far and the fitted model's columns.
struct Recording {
    q: Vec<Var>,
    engine: Engine<Var>,
    transient: Transient<Var>,
    columns: Vec<Vec<Var>>,
}

impl Recording {
    /// The recorded values the rest of a run depends on, in the order the second half of a split
    /// gradient makes inputs of them: the engine state ([`Engine::lift_as_inputs`]), the samples
    /// ([`Transient::map`]), the columns.
    fn values(&self) -> Vec<Var> {
        let mut out = self.engine.recorded_values();
        let _ = self.transient.map(&mut |v: Var| {
            out.push(v);
            v.val()
        });
        out.extend(self.columns.iter().flatten());
        out
    }
}

/// The case prepared for optimisation: the engine settled at the initial load, the reference
/// commands of the ECU run (one per step), and the state at the opening of the window.
pub struct EngineCase {
    pub p: EngineParams,
    geo: EngineGeometry,
    /// Reference commands, step k acting at t = k [`STEP`].
    commands: Vec<Command>,
    /// Torque request at step k [N m]: the torque the engine delivered under the ECU.
    load: Vec<f64>,
    /// Full-load fuel flow at the case's speed [kg/s].
    max_flow: f64,
    cost: Cost,
    constraints: super::cost::PathConstraints,
    /// The optimisation window [t0, t1] [s]: totals integrate over it, and so does the cost
    /// unless `cost_interval` is the horizon.
    window: [f64; 2],
    cost_interval: CostInterval,
    /// The window's tail [s]: the optimised inputs blend back to the reference over
    /// [t1, t1 + tail], and the window cost integrates up to t1 + tail ([`EngineCase::shooting_value`]).
    tail: f64,
    /// Cost evaluations simulate up to (not including) this step: the one after the sample at t1
    /// (the end of the horizon when the cost integrates over it).
    end_step: usize,
    /// The fitted emission model the cost uses (`None`: the ground truth).
    fitted: Option<FittedEmissions>,
    /// With a fitted model: the penalty keeping runs inside its validity region.
    validity: Option<ValidityPenalty>,
    /// The replay up to the first step inside the window: state, samples so far, step index.
    prefix: Prefix,
    /// Tapes of earlier exact gradients, kept for their memory.
    tapes: Mutex<Vec<Tape>>,
}

/// A replay in progress: the engine state, the step it stands at and the samples so far (the
/// series only when the run is kept for output).
#[derive(Clone)]
struct Prefix {
    engine: Engine,
    step: usize,
    transient: Transient,
    series: Option<Series>,
    /// The fitted model's input columns so far (empty without a fitted model).
    model_columns: Vec<Vec<f64>>,
}

/// Sampled trajectories of one run (on the shared time axis of the result), in docs/data-format.md
/// names where one exists.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Series {
    /// Time [s].
    pub t: Vec<f64>,
    /// Actuator commands: VTG, EGR valve, throttle [-], rail pressure set point [Pa], start of
    /// injection [deg CA aTDC], load torque [N m].
    pub u_vtg: Vec<f64>,
    pub u_egr: Vec<f64>,
    pub u_thr: Vec<f64>,
    pub p_f_des: Vec<f64>,
    pub u_soi: Vec<f64>,
    pub t_l: Vec<f64>,
    /// Boost pressure [Pa].
    pub p_2: Vec<f64>,
    /// EGR rate [-].
    pub egr_rate: Vec<f64>,
    /// Air/fuel ratio [-].
    pub lambda: Vec<f64>,
    /// Engine torque [N m].
    pub torque: Vec<f64>,
    /// Fuel [g/s], NOx [g/s], PM [mg/s] mass flows and the filter smoke number [-].
    pub m_f: Vec<f64>,
    pub nox: Vec<f64>,
    pub pm: Vec<f64>,
    pub fsn: Vec<f64>,
    /// NOx [g/s] and PM [mg/s] by the fitted emission model (empty with the ground truth).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub nox_model: Vec<f64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub pm_model: Vec<f64>,
}

/// One simulated run over the whole horizon: the sampled transient (emissions by the ground
/// truth), the same with the fitted model's emissions when the cost uses one, the series and
/// totals.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    pub transient: Transient,
    pub modelled: Option<Transient>,
    /// With a fitted model: the samples outside its validity region and the penalty.
    pub validity: Option<RunValidity>,
    pub series: Series,
    /// The optimisation window [t0, t1] [s].
    pub window: [f64; 2],
}

impl Run {
    /// The transient by the emission model the cost uses.
    pub fn costed(&self) -> &Transient {
        self.modelled.as_ref().unwrap_or(&self.transient)
    }

    /// Totals over the optimisation window (Tables 7.5-7.7, see [`Transient::window`]), by the
    /// emission model the cost uses.
    pub fn totals(&self) -> Totals {
        self.costed()
            .window(self.window[0], self.window[1])
            .totals()
    }

    /// Totals over the whole simulated horizon, by the emission model the cost uses.
    pub fn totals_horizon(&self) -> Totals {
        self.costed().totals()
    }

    /// Totals over the window by the virtual engine's own emissions.
    pub fn totals_ground_truth(&self) -> Totals {
        self.transient
            .window(self.window[0], self.window[1])
            .totals()
    }
}

/// The value of `input` in a command (the load torque is the torque request of the fuel).
fn command_value(c: &Command, load: f64, input: Input) -> f64 {
    match input {
        Input::UVtg => c.u_vtg,
        Input::UEgr => c.u_egr,
        Input::UThr => c.u_thr,
        Input::PF => c.p_f_des,
        Input::USoi => c.u_soi,
        Input::TL => load,
    }
}

/// Sets `input` in a command (or the load torque) to `v`.
fn set_value<T: Real>(c: &mut Command<T>, load: &mut T, input: Input, v: T) {
    match input {
        Input::UVtg => c.u_vtg = v,
        Input::UEgr => c.u_egr = v,
        Input::UThr => c.u_thr = v,
        Input::PF => c.p_f_des = v,
        Input::USoi => c.u_soi = v,
        Input::TL => *load = v,
    }
}

impl EngineCase {
    /// Settles the engine under the ECU at the initial load and records the ECU's commands and
    /// delivered torque over the horizon (load step at `t_step`). Loads are percentages of the rated torque (the
    /// light-duty engine's maximum, 440 N m, is at 2250 rpm; we scale every case by it).
    /// Refused: an emission model that does not compile (see [`super::emissions::EmissionModelChoice::compile`]).
    pub fn new(spec: &OptimizeSpec, p: EngineParams, ctx: &Ctx) -> Result<Self, JobError> {
        let compiled = spec.emission_model.compile()?;
        let validity = compiled
            .clone()
            .map(|m| ValidityPenalty::new(m, p.meta(), spec.window[0]));
        let fitted = compiled.map(|m| FittedEmissions::new(m, p.meta()));
        let tr = spec.transient;
        let n = tr.speed_rpm;
        let t_from = tr.load_from / 100.0 * p.rated_torque;
        let t_to = tr.load_to / 100.0 * p.rated_torque;
        let settings = Settings {
            step: STEP,
            ..Settings::default()
        };
        let (engine, mut ecu, mut s) = Ecu::steady(&p, settings, n, t_from);
        ctx.check()?;
        let steps = (tr.duration / STEP).round() as usize;
        let mut ecu_engine = engine.clone();
        let mut commands = Vec::with_capacity(steps);
        let mut load = Vec::with_capacity(steps);
        for k in 0..steps {
            let t_l = if (k as f64) * STEP < tr.t_step {
                t_from
            } else {
                t_to
            };
            let cmd = ecu.command(&p, &s, n, 0.0, t_l, STEP);
            s = ecu_engine.step(&cmd);
            ecu.observe(&p, &s);
            commands.push(cmd);
            load.push(s.torque);
            if k.is_multiple_of(250) {
                ctx.check()?;
            }
        }
        let mut case = EngineCase {
            geo: EngineGeometry::from_meta(&p.meta()),
            max_flow: Ecu::full_load_flow(&p, n),
            p,
            commands,
            load,
            cost: spec.cost,
            constraints: spec.constraints.clone(),
            window: spec.window,
            cost_interval: spec.cost_interval,
            tail: spec.tail,
            // the sample at t1 + tail is recorded by step round((t1 + tail) / STEP)
            end_step: match spec.cost_interval {
                CostInterval::Window => {
                    ((((spec.window[1] + spec.tail) / STEP).round() as usize) + 1).min(steps)
                }
                CostInterval::Horizon => steps,
            },
            prefix: Prefix {
                engine,
                step: 0,
                transient: Transient::default(),
                series: Some(Series::default()),
                model_columns: vec![Vec::new(); fitted.as_ref().map_or(0, |f| f.columns.len())],
            },
            fitted,
            validity,
            tapes: Mutex::new(Vec::new()),
        };
        // advance the shared prefix to the first step inside the window
        let t0 = spec.window[0];
        let k0 = (0..steps).find(|&k| k as f64 * STEP >= t0).unwrap_or(steps);
        let mut prefix = case.prefix.clone();
        case.advance(&mut prefix, k0, &|_, _, _| {});
        case.prefix = prefix;
        if case.validity.is_some() {
            // the validity penalty in the scale of the reference's cost (super::validity)
            let reference = case
                .simulate(&[], None, Some(ctx.cancel_flag()))
                .ok_or(JobError::Cancelled)?;
            let j = case.cost_of(reference.costed());
            let window = spec.window[1] - spec.window[0];
            if let Some(v) = case.validity.as_mut() {
                v.scale_to(j, window);
            }
        }
        Ok(case)
    }

    /// Whether [`EngineCase::cost_gradient`] applies: always with the ground truth, with a
    /// fitted model when it reads sample columns only.
    pub fn differentiable(&self) -> bool {
        self.fitted.as_ref().is_none_or(|f| f.differentiable())
    }

    /// The reference (ECU) value of `input` at time t [s] (the command of the step holding t).
    pub fn reference(&self, input: Input, t: f64) -> f64 {
        let k = ((t / STEP).floor().max(0.0) as usize).min(self.commands.len() - 1);
        command_value(&self.commands[k], self.load[k], input)
    }

    /// Steps `run` up to (not including) step `until`, each command the reference's modified by
    /// `modify(k, t, &mut command, &mut load)`.
    fn advance(
        &self,
        run: &mut Prefix,
        until: usize,
        modify: &dyn Fn(f64, &mut Command, &mut f64),
    ) {
        while run.step < until {
            let k = run.step;
            let t = k as f64 * STEP;
            let mut cmd = self.commands[k];
            let mut t_l = self.load[k];
            modify(t, &mut cmd, &mut t_l);
            cmd.fuel = Fuel::Torque {
                torque: t_l,
                max_flow: self.max_flow,
            };
            let s = run.engine.step(&cmd);
            if k.is_multiple_of(SAMPLE_EVERY) {
                self.record(run, &s, &cmd, t_l);
            }
            run.step += 1;
        }
    }

    /// Appends the sample of one step (emissions from the combustion module).
    fn record(&self, run: &mut Prefix, s: &Sample, c: &Command, t_l: f64) {
        let em = match &self.fitted {
            Some(f) => {
                let (comb, em) = ground_truth_emissions(s, &self.geo);
                f.record(&mut run.model_columns, s, &comb);
                em
            }
            // the same emissions without the variables only a fitted model reads
            None => combustion::ground_truth(&s.charge(), &self.geo, s.lambda),
        };
        let tr = &mut run.transient;
        tr.t.push(s.t);
        tr.m_f.push(s.m_f);
        tr.mu_nox.push(em.ei_nox);
        tr.fsn.push(em.fsn);
        tr.m_exh.push(s.m_t);
        tr.torque.push(s.torque);
        tr.omega.push(s.n_e * std::f64::consts::PI / 30.0);
        tr.lambda.push(s.lambda);
        tr.p_exh.push(s.p_3);
        tr.omega_tc.push(s.w_tc);
        tr.surge_margin.push(1.0 - s.surge_ratio);
        let Some(se) = run.series.as_mut() else {
            return;
        };
        let i = tr.t.len() - 1;
        se.t.push(s.t);
        se.u_vtg.push(c.u_vtg);
        se.u_egr.push(c.u_egr);
        se.u_thr.push(c.u_thr);
        se.p_f_des.push(c.p_f_des);
        se.u_soi.push(c.u_soi);
        se.t_l.push(t_l);
        se.p_2.push(s.p_2);
        se.egr_rate.push(s.egr_rate);
        se.lambda.push(s.lambda);
        se.torque.push(s.torque);
        se.m_f.push(s.m_f * 1e3);
        se.nox.push(tr.nox_flow(i) * 1e3);
        se.pm.push(tr.pm_flow(i) * 1e6);
        se.fsn.push(em.fsn);
    }

    /// Simulates the horizon with `inputs` (channel c of `par`) set from q inside the window and
    /// the reference elsewhere; `None`: the reference replay. Returns `None` once `cancel` is
    /// raised (checked every 0.2 s of simulated time).
    pub fn simulate(
        &self,
        inputs: &[Input],
        shooting: Option<(&Parametrisation, &[f64])>,
        cancel: Option<&CancelFlag>,
    ) -> Option<Run> {
        let end = self.commands.len();
        let run = self.replay(self.prefix.clone(), inputs, shooting, cancel, end, None)?;
        let modelled = self.modelled(&run);
        let validity = self
            .validity
            .as_ref()
            .and_then(|v| v.of_run(&run.transient.t, &run.model_columns));
        let mut series = run.series.unwrap_or_default();
        if let Some(m) = &modelled {
            series.nox_model = (0..m.t.len()).map(|i| m.nox_flow(i) * 1e3).collect();
            series.pm_model = (0..m.t.len()).map(|i| m.pm_flow(i) * 1e6).collect();
        }
        Some(Run {
            transient: run.transient,
            modelled,
            validity,
            series,
            window: self.window,
        })
    }

    /// The run's transient with NOx and FSN from the fitted model (`None` without one, or if the
    /// model refuses the samples).
    fn modelled(&self, run: &Prefix) -> Option<Transient> {
        let (ei_nox, fsn) = self.fitted.as_ref()?.evaluate(&run.model_columns)?;
        let mut tr = run.transient.clone();
        tr.mu_nox = ei_nox;
        tr.fsn = fsn;
        Some(tr)
    }

    /// The cost of a replay: by the fitted model when there is one, else by the ground truth.
    fn cost_of_replay(&self, run: &Prefix) -> f64 {
        match &self.fitted {
            None => self.cost_of(&run.transient),
            Some(_) => self
                .modelled(run)
                .map_or(f64::NAN, |tr| self.cost_of(&tr) + self.penalty_of(run)),
        }
    }

    /// The validity penalty of a replay ([`super::validity`]; 0 without a fitted model).
    fn penalty_of(&self, run: &Prefix) -> f64 {
        self.validity
            .as_ref()
            .map_or(0.0, |v| v.penalty(&run.transient.t, &run.model_columns))
    }

    /// The cost (7.59) or (7.62) of q: the replay stops after the window's last sample and keeps
    /// no series. `NaN` once `cancel` is raised.
    pub fn cost(
        &self,
        inputs: &[Input],
        par: &Parametrisation,
        q: &[f64],
        cancel: &CancelFlag,
    ) -> f64 {
        let mut start = self.prefix.clone();
        start.series = None;
        self.replay(
            start,
            inputs,
            Some((par, q)),
            Some(cancel),
            self.end_step,
            None,
        )
        .map_or(f64::NAN, |run| self.cost_of_replay(&run))
    }

    /// The costs at q with one parameter changed each (`moves[m] = (index, value)`), in
    /// parallel: q is simulated once, keeping the state at the start of each segment, and each
    /// changed run starts from the state where its segment begins (the inputs before it are q's,
    /// so the state there is the same bits as a run from t0). A finite-difference gradient then
    /// simulates about half as much as restarting every run at t0.
    pub fn costs_along_axes(
        &self,
        inputs: &[Input],
        par: &Parametrisation,
        q: &[f64],
        moves: &[(usize, f64)],
        cancel: &CancelFlag,
    ) -> Vec<f64> {
        let mut start = self.prefix.clone();
        start.series = None;
        let mut checkpoints = Vec::with_capacity(par.grid.segments);
        let shooting = Some((par, q));
        if self
            .replay(
                start,
                inputs,
                shooting,
                Some(cancel),
                self.end_step,
                Some(&mut checkpoints),
            )
            .is_none()
        {
            return vec![f64::NAN; moves.len()];
        }
        moves
            .par_iter()
            .map(|&(i, v)| {
                let Some(from) = checkpoints.get(i % par.grid.segments) else {
                    return f64::NAN;
                };
                let mut qi = q.to_vec();
                qi[i] = v;
                self.replay(
                    from.clone(),
                    inputs,
                    Some((par, &qi)),
                    Some(cancel),
                    self.end_step,
                    None,
                )
                .map_or(f64::NAN, |run| self.cost_of_replay(&run))
            })
            .collect()
    }

    /// Steps `run` up to (not including) step `until` with `inputs` from `shooting` inside the
    /// window; with `checkpoints`, keeps a copy of the run at the first step of each segment.
    /// `None` once `cancel` is raised (checked every 100 steps).
    fn replay(
        &self,
        mut run: Prefix,
        inputs: &[Input],
        shooting: Option<(&Parametrisation, &[f64])>,
        cancel: Option<&CancelFlag>,
        until: usize,
        mut checkpoints: Option<&mut Vec<Prefix>>,
    ) -> Option<Prefix> {
        let modify = |t: f64, cmd: &mut Command, t_l: &mut f64| {
            if let Some((par, q)) = shooting {
                for (c, &input) in inputs.iter().enumerate() {
                    let reference = command_value(cmd, *t_l, input);
                    if let Some(v) = self.shooting_value(par, q, c, t, reference) {
                        set_value(cmd, t_l, input, v);
                    }
                }
            }
        };
        let chunk = 100;
        while run.step < until {
            if cancel.is_some_and(|c| c.is_cancelled()) {
                return None;
            }
            let mut stop = (run.step + chunk).min(until);
            if let (Some(saved), Some((par, _))) = (checkpoints.as_deref_mut(), shooting) {
                // one step at a time, saving the run where a segment opens
                if par.grid.segment_at(run.step as f64 * STEP) == Some(saved.len()) {
                    saved.push(run.clone());
                }
                stop = run.step + 1;
            }
            self.advance(&mut run, stop, &modify);
        }
        Some(run)
    }

    /// The cost J(q) and its exact gradient dJ/dq: the replay of [`EngineCase::cost`] recorded
    /// with the parameters as inputs of a reverse-mode tape ([`crate::mvem::ad`]), then one
    /// reverse sweep. The recorded run performs the same operations on the same values as the
    /// `f64` run (same cost bits), so this is the derivative of the discrete scheme actually
    /// computed, FD Jacobian refreshes of the integrator included (they are recorded too).
    /// Exceptions, each a derivative of what the scheme converges to rather than of its
    /// iterations: the torque controller's root (implicit function theorem), and the leaves
    /// evaluated in `f64` with central-difference partials ([`ad::leaf`]: the combustion
    /// model's burn point and emissions, a fitted emission model; about 1e-10 relative).
    /// Why reverse mode: one cost, 20-80 parameters, so one sweep gives all of them for a few
    /// cost evaluations' work, where forward sensitivities or dual numbers carry one derivative
    /// per parameter through every step (as finite differences do). `None` once `cancel` is
    /// raised; the cost `NaN` (gradient zero) when the fitted model refuses the samples.
    ///
    /// Two threads (rayon's `join`): the run is recorded in two halves, the first (about
    /// 60 % of the steps) from the window's opening, the second from the `f64` run's state
    /// where the first stops, every value of that state (and the samples so far) an input of
    /// the second tape. The second tape is swept first; its adjoints of those inputs seed the
    /// sweep of the first tape ([`Tape::sweep`]), and the two parts of dJ/dq add up. The chain
    /// rule makes that the one-tape derivative ([`EngineCase::cost_gradient_one_tape`]) up to
    /// the rounding of the sums; the work is the same on any pool, so the bits are too.
    pub fn cost_gradient(
        &self,
        inputs: &[Input],
        par: &Parametrisation,
        q: &[f64],
        cancel: &CancelFlag,
    ) -> Option<(f64, Vec<f64>)> {
        let (k0, end) = (self.prefix.step, self.end_step);
        let target = k0 + ((end.saturating_sub(k0)) as f64 * SPLIT) as usize;
        // the split: the first step at or after the target where the integrator refactors its
        // matrix, so the second half needs nothing of the first's factorisation
        let split_here = |k: usize, e: bool| k >= end || (k >= target && e);
        let (tape_a, tape_b) = (self.spare_tape(), self.spare_tape());
        let (first, second) = rayon::join(
            || {
                let spare = Tape::replace(tape_a);
                Tape::clear();
                let mut rec = self.start_recording(q);
                let mut k = k0;
                while !split_here(k, rec.engine.refreshes_jacobian()) {
                    if k.is_multiple_of(100) && cancel.is_cancelled() {
                        break;
                    }
                    self.record_step(&mut rec, inputs, par, k);
                    k += 1;
                }
                let outputs = rec.values();
                (Tape::replace(spare), rec.q, outputs, k)
            },
            || {
                let mut run = self.prefix.clone();
                run.series = None;
                let mut run =
                    self.replay(run, inputs, Some((par, q)), Some(cancel), target, None)?;
                let shooting = Some((par, q));
                while !split_here(run.step, run.engine.refreshes_jacobian()) {
                    self.replay(run.clone(), inputs, shooting, None, run.step + 1, None)
                        .map(|r| run = r)?;
                }
                let spare = Tape::replace(tape_b);
                Tape::clear();
                let mut rec = Recording {
                    q: q.iter().map(|&v| Var::input(v)).collect(),
                    engine: run.engine.lift_as_inputs(),
                    transient: run.transient.map(&mut Var::input),
                    columns: run
                        .model_columns
                        .iter()
                        .map(|c| c.iter().map(|&v| Var::input(v)).collect())
                        .collect(),
                };
                let carried = rec.values();
                let mut result = None;
                for k in run.step..end {
                    if k.is_multiple_of(100) && cancel.is_cancelled() {
                        Tape::replace(spare);
                        return None;
                    }
                    self.record_step(&mut rec, inputs, par, k);
                }
                let mut wrt = rec.q.clone();
                wrt.extend(&carried);
                if let Some(cost) = self.recorded_cost(rec) {
                    result = Some((cost.val(), ad::gradient(cost, &wrt)));
                }
                Some((Tape::replace(spare), result, run.step))
            },
        );
        let (mut tape_a, qa, outputs, split_a) = first;
        let Some((tape_b, result, split_b)) = second else {
            self.return_tapes([tape_a]);
            return None;
        };
        if cancel.is_cancelled() {
            self.return_tapes([tape_a, tape_b]);
            return None;
        }
        assert_eq!(split_a, split_b, "both halves split at the same step");
        let Some((cost, gb)) = result else {
            self.return_tapes([tape_a, tape_b]);
            return Some((f64::NAN, vec![0.0; q.len()]));
        };
        let (gq, carried) = gb.split_at(q.len());
        let seeds: Vec<(Var, f64)> = outputs.into_iter().zip(carried.iter().copied()).collect();
        let ga = tape_a.sweep(&seeds, &qa);
        self.return_tapes([tape_a, tape_b]);
        Some((cost, gq.iter().zip(&ga).map(|(b, a)| a + b).collect()))
    }

    /// [`EngineCase::cost_gradient`] on one tape: the whole run recorded and swept on the
    /// calling thread (the baseline of the two-thread split; the same derivative up to the
    /// rounding of the adjoint sums).
    pub fn cost_gradient_one_tape(
        &self,
        inputs: &[Input],
        par: &Parametrisation,
        q: &[f64],
        cancel: &CancelFlag,
    ) -> Option<(f64, Vec<f64>)> {
        Tape::clear();
        let mut rec = self.start_recording(q);
        for k in self.prefix.step..self.end_step {
            if k.is_multiple_of(100) && cancel.is_cancelled() {
                return None;
            }
            self.record_step(&mut rec, inputs, par, k);
        }
        let qv = rec.q.clone();
        Some(match self.recorded_cost(rec) {
            Some(cost) => (cost.val(), ad::gradient(cost, &qv)),
            None => (f64::NAN, vec![0.0; q.len()]),
        })
    }

    /// A tape with memory from earlier gradients (or a new one).
    fn spare_tape(&self) -> Tape {
        self.tapes
            .lock()
            .ok()
            .and_then(|mut t| t.pop())
            .unwrap_or_default()
    }

    fn return_tapes<const M: usize>(&self, tapes: [Tape; M]) {
        if let Ok(mut t) = self.tapes.lock() {
            t.extend(tapes);
        }
    }

    /// A recording at the opening of the window: q as the tape's inputs, the prefix as
    /// constants.
    fn start_recording(&self, q: &[f64]) -> Recording {
        Recording {
            q: q.iter().map(|&v| Var::input(v)).collect(),
            engine: self.prefix.engine.lift(),
            transient: self.prefix.transient.lift(),
            columns: self
                .prefix
                .model_columns
                .iter()
                .map(|c| c.iter().map(|&v| Var::cst(v)).collect())
                .collect(),
        }
    }

    /// Records step k of the replay (as [`EngineCase::advance`] steps it).
    fn record_step(&self, rec: &mut Recording, inputs: &[Input], par: &Parametrisation, k: usize) {
        let t = k as f64 * STEP;
        let mut cmd: Command<Var> = self.commands[k].lift();
        let mut t_l = Var::cst(self.load[k]);
        for (c, &input) in inputs.iter().enumerate() {
            let reference = command_value(&self.commands[k], self.load[k], input);
            if let Some(v) = self.shooting_value(par, &rec.q, c, t, reference) {
                set_value(&mut cmd, &mut t_l, input, v);
            }
        }
        cmd.fuel = Fuel::Torque {
            torque: t_l,
            max_flow: self.max_flow,
        };
        let s = rec.engine.step(&cmd);
        if k.is_multiple_of(SAMPLE_EVERY) {
            push_sample(&mut rec.transient, &s, &self.geo, self.fitted.is_none());
            if let Some(f) = &self.fitted {
                f.record_var(&mut rec.columns, &s);
            }
        }
    }

    /// The recorded cost of a finished recording; `None` when the fitted model refuses the
    /// samples.
    fn recorded_cost(&self, rec: Recording) -> Option<Var> {
        let Recording {
            mut transient,
            columns,
            ..
        } = rec;
        match &self.fitted {
            None => Some(self.cost_of(&transient)),
            Some(f) => {
                let (ei, fsn) = f.evaluate_var(&columns)?;
                transient.mu_nox = ei;
                transient.fsn = fsn;
                match &self.validity {
                    Some(v) => {
                        Some(self.cost_of(&transient) + v.penalty_var(&transient.t, &columns)?)
                    }
                    None => Some(self.cost_of(&transient)),
                }
            }
        }
    }

    /// Input `c` at time t [s] under the shooting parameters q (f64, or the tape's inputs):
    /// inside the window its segment's value; on the tail after t1 a linear blend from the last
    /// segment's value u_N to the reference u_ref(t),
    /// u(t) = u_N (1 - s) + u_ref(t) s with s = (t - t1) / tail in [0, 1);
    /// `None` elsewhere (the reference). The tail is the standard remedy against the end effect
    /// of a finite-horizon cost: the horizon is extended by a stretch on which a known
    /// controller (here the ECU's commands) takes over, so the cost counts what the state left
    /// at t1 costs under it, a terminal cost by simulation (Mayne, Rawlings, Rao and Scokaert,
    /// "Constrained model predictive control: stability and optimality", Automatica 36, 2000,
    /// section 3: the terminal cost as the cost-to-go of a local controller); the blend keeps
    /// the inputs continuous at t1 so no jump back to the ECU excites the gas path.
    pub fn shooting_value<T: Real>(
        &self,
        par: &Parametrisation,
        q: &[T],
        c: usize,
        t: f64,
        reference: f64,
    ) -> Option<T> {
        if let Some(k) = par.grid.segment_at(t) {
            return Some(q[par.index(c, k)]);
        }
        let s = (t - par.grid.t1) / self.tail;
        (t > par.grid.t1 && s < 1.0)
            .then(|| q[par.index(c, par.grid.segments - 1)] * (1.0 - s) + reference * s)
    }

    /// The named terms of the cost of a run over the cost interval (the window and its tail,
    /// or the horizon); [`EngineCase::cost_of`] is their sum.
    pub fn cost_terms<T: Real>(&self, tr: &Transient<T>) -> CostTerms<T> {
        let windowed;
        let tr = match self.cost_interval {
            CostInterval::Window => {
                windowed = tr.window(self.window[0], self.window[1] + self.tail);
                &windowed
            }
            CostInterval::Horizon => tr,
        };
        CostTerms {
            objective: match self.cost {
                Cost::Emissions { w } => emission_cost(tr, w),
                Cost::Driveability { w1, w2 } => driveability_cost(tr, w1, w2, self.p.fuel.h_l),
            },
            path: self.constraints.penalty(tr),
        }
    }

    /// The cost of a run: the sum of [`EngineCase::cost_terms`].
    pub fn cost_of<T: Real>(&self, tr: &Transient<T>) -> T {
        self.cost_terms(tr).total()
    }
}

/// The terms of the cost of one run, each over the cost interval; the cost is their sum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CostTerms<T> {
    /// (7.59) or (7.62).
    pub objective: T,
    /// The path-constraint penalty ([`super::cost::PathConstraints::penalty`], 0 when off).
    pub path: T,
}

impl<T: Real> CostTerms<T> {
    pub fn total(&self) -> T {
        self.objective + self.path
    }
}

/// Appends a recorded sample to `tr` (as [`EngineCase::record`] does), the ground-truth NOx
/// emission index and FSN as one leaf of the combustion model when `emissions` (else left to
/// the fitted model: zeros).
fn push_sample(tr: &mut Transient<Var>, s: &Sample<Var>, geo: &EngineGeometry, emissions: bool) {
    let (ei, fsn) = if emissions {
        ground_truth_emissions_var(s, geo)
    } else {
        (Var::cst(0.0), Var::cst(0.0))
    };
    tr.t.push(s.t);
    tr.m_f.push(s.m_f);
    tr.mu_nox.push(ei);
    tr.fsn.push(fsn);
    tr.m_exh.push(s.m_t);
    tr.torque.push(s.torque);
    tr.omega.push(Var::cst(s.n_e * std::f64::consts::PI / 30.0));
    tr.lambda.push(s.lambda);
    tr.p_exh.push(s.p_3);
    tr.omega_tc.push(s.w_tc);
    tr.surge_margin.push(s.surge_ratio.rsub(1.0));
}

/// [`ground_truth_emissions`] of a recorded sample: EI_NOx [g/kg] and FSN [-] as leaves over
/// the charge and lambda.
fn ground_truth_emissions_var(s: &Sample<Var>, geo: &EngineGeometry) -> (Var, Var) {
    let x = [
        s.m_f_cyc, s.p_ivc, s.temp_ivc, s.m_e, s.x_bg_ivc, s.p_f, s.u_soi, s.lambda,
    ];
    let n_e = s.n_e;
    let f = |v: &[f64; 8]| {
        let em = combustion::ground_truth(&Charge::from_values(n_e, &v[..7]), geo, v[7]);
        [em.ei_nox, em.fsn]
    };
    let [ei, fsn] = ad::leaf_n(&x, f);
    (ei, fsn)
}

/// The virtual engine's own emissions at a sample (the combustion and ground-truth emission
/// model, as `simulate` uses): the combustion variables, the NOx emission index [g/kg] and FSN
/// [-].
fn ground_truth_emissions(
    s: &Sample,
    geo: &EngineGeometry,
) -> (combustion::Combustion, combustion::Emissions) {
    let charge = s.charge();
    let comb = combustion::combustion(&charge, geo);
    let em = combustion::emissions(&charge, &comb, s.lambda);
    (comb, em)
}

/// The NLP (7.58) of one grid: the optimised inputs with their bounds on `par`.
pub struct EngineProblem<'a> {
    pub case: &'a EngineCase,
    pub inputs: Vec<(Input, (f64, f64))>,
    pub par: Parametrisation,
    /// The job's cancel flag: a running simulation stops early once it is raised.
    pub cancel: CancelFlag,
}

impl EngineProblem<'_> {
    fn names(&self) -> Vec<Input> {
        self.inputs.iter().map(|i| i.0).collect()
    }

    /// The run at q.
    pub fn run(&self, q: &[f64]) -> Option<Run> {
        self.case
            .simulate(&self.names(), Some((&self.par, q)), Some(&self.cancel))
    }
}

impl TransientProblem for EngineProblem<'_> {
    fn n(&self) -> usize {
        self.par.n()
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let per: Vec<(f64, f64)> = self.inputs.iter().map(|i| i.1).collect();
        self.par.bounds(&per)
    }
    fn cost(&self, q: &[f64]) -> f64 {
        self.case.cost(&self.names(), &self.par, q, &self.cancel)
    }
    fn cost_gradient(&self, q: &[f64], cancel: &CancelFlag) -> Option<(f64, Vec<f64>)> {
        if cancel.is_cancelled() || !self.case.differentiable() {
            return None;
        }
        self.case
            .cost_gradient(&self.names(), &self.par, q, &self.cancel)
    }
    fn costs_along_axes(&self, q: &[f64], moves: &[(usize, f64)], cancel: &CancelFlag) -> Vec<f64> {
        if cancel.is_cancelled() {
            return vec![f64::NAN; moves.len()];
        }
        self.case
            .costs_along_axes(&self.names(), &self.par, q, moves, &self.cancel)
    }
}
