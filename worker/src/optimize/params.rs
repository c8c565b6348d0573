//! Parameters of an `optimize` job, the three built-in test cases of thesis 7.3.4 and
//! the input bounds of Table 7.3. [`OptimizeParams::resolve`] turns validated parameters into
//! the concrete [`OptimizeSpec`] the job runs.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::cost::{EmissionStandard, PathConstraints, VehicleClass, emission_weight};
use super::emissions::EmissionModelChoice;
use super::problem::{TimeGrid, default_refinement};
use super::solver::Differences;
use crate::mvem::EngineParams;
use crate::spec::{SpecError, check, in_range};

pub use super::emissions::GROUND_TRUTH;

/// The actuators (and the load torque) that can be optimised, with docs/data-format.md names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Input {
    UVtg,
    UEgr,
    UThr,
    /// Desired rail pressure p_f,des [Pa].
    PF,
    /// Start of injection [deg CA aTDC].
    USoi,
    /// Load torque [Nm] (driveability case only, 7.63).
    TL,
}

impl Input {
    pub const ALL: [Input; 6] = [
        Input::UVtg,
        Input::UEgr,
        Input::UThr,
        Input::PF,
        Input::USoi,
        Input::TL,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Input::UVtg => "u_vtg",
            Input::UEgr => "u_egr",
            Input::UThr => "u_thr",
            Input::PF => "p_f",
            Input::USoi => "u_soi",
            Input::TL => "t_l",
        }
    }

    pub fn parse(s: &str) -> Option<Input> {
        Input::ALL.into_iter().find(|i| i.name() == s)
    }

    /// The widest bounds allowed (Table 7.3), in docs/data-format.md units. Where the table gives no
    /// limit we choose one (marked): SOI no later than 10 deg CA aTDC (later injection hardly
    /// burns), rail pressure at least 200 bar, load torque at least 0 Nm. Table 7.3's SOI limit
    /// "10 deg CA bTDC" is the earliest injection allowed, i.e. u_soi >= -10 deg CA aTDC.
    pub fn limits(self, rail_max: f64, torque_max: f64) -> (f64, f64) {
        match self {
            Input::UVtg | Input::UEgr | Input::UThr => (0.0, 1.0),
            Input::PF => (200e5, rail_max),
            Input::USoi => (-10.0, 10.0),
            Input::TL => (0.0, torque_max),
        }
    }
}

/// Rail pressure limit [Pa]: 1600 bar, the manufacturer's maximum (Table 7.3).
pub const RAIL_MAX: f64 = 1600e5;
/// Rail pressure limit in the driveability case [Pa]: 1400 bar, to keep the noise reasonable
/// (7.4.3).
pub const RAIL_MAX_DRIVEABILITY: f64 = 1400e5;

/// Which transient.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Case {
    /// Case 1: load step 20 -> 80 % at 2250 rpm, window 0.3-2.3 s, cost (7.59) with w = 10.
    #[default]
    LoadStep,
    /// Case 2: load drop 80 -> 20 % at 2750 rpm, window 0.3-1.5 s, throttle included.
    LoadDrop,
    /// Case 3: driveability load step 20 -> 80 % at 2250 rpm, window 0.3-1.8 s, cost (7.62)
    /// with w1 = 40, w2 = 0.9, rail pressure at most 1400 bar.
    Driveability,
    /// A transient given in `transient`.
    Custom,
}

/// A load step or drop at constant speed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LoadTransient {
    /// Engine speed [rpm].
    pub speed_rpm: f64,
    /// Load before and after the step [% of the engine's rated (maximum) torque; the light-duty
    /// engine has its maximum, 440 N m, at 2250 rpm].
    pub load_from: f64,
    pub load_to: f64,
    /// Time of the step [s].
    pub t_step: f64,
    /// Simulated horizon [s].
    pub duration: f64,
}

/// The cost function and its weights.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum CostSpec {
    /// (7.59) with w given, or from Table 7.4 by `standard` and `vehicle`.
    Emissions {
        #[serde(default)]
        w: Option<f64>,
        #[serde(default)]
        standard: Option<EmissionStandard>,
        #[serde(default)]
        vehicle: Option<VehicleClass>,
    },
    /// (7.62).
    Driveability {
        #[serde(default = "default_w1")]
        w1: f64,
        #[serde(default = "default_w2")]
        w2: f64,
    },
}

fn default_w1() -> f64 {
    40.0
}
fn default_w2() -> f64 {
    0.9
}

/// The resolved cost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Cost {
    Emissions { w: f64 },
    Driveability { w1: f64, w2: f64 },
}

/// The interval the cost integrates over.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum CostInterval {
    /// The optimisation window [t0, t1], as (7.55) ("minimizes J during the time interval t0 to
    /// tf") and the totals of Table 7.5. The inputs of the last segments may then buy savings
    /// inside the window with emissions after it (reported in `totals_horizon`).
    #[default]
    Window,
    /// The whole simulated horizon: what the window's inputs cause after it counts too (our
    /// option against that end effect; evaluations simulate the whole horizon, about twice as
    /// long).
    Horizon,
}

/// Parameters of an `optimize` job. Fields left out take the case's defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct OptimizeParams {
    /// Engine name, one of [`EngineParams::BUILTIN`]. Default "light_duty".
    #[serde(default = "default_engine")]
    pub engine: String,
    /// The transient of thesis 7.3.4 (4 s simulated, the load changes at 0.5 s), or
    /// `custom` with `transient`.
    #[serde(default)]
    pub case: Case,
    /// The transient of a `custom` case (refused for the built-in ones).
    #[serde(default)]
    pub transient: Option<LoadTransient>,
    /// Inputs to optimise (names of [`Input`]); the others follow the reference. Default: the
    /// case's (u_vtg, u_egr; plus u_thr for the load drop).
    #[serde(default)]
    pub inputs: Option<Vec<String>>,
    /// Narrower bounds per input name, [lower, upper], inside the limits of Table 7.3.
    #[serde(default)]
    pub bounds: BTreeMap<String, [f64; 2]>,
    /// Optimisation window [t0, t1] [s]. Default: the case's.
    #[serde(default)]
    pub window: Option<[f64; 2]>,
    /// Final grid step [s], at least 0.01; must divide the window into whole segments. Default
    /// 0.1 (7.3.3: "a finer grid does not improve the cost").
    #[serde(default = "default_grid")]
    #[schemars(range(min = 0.01))]
    pub grid: f64,
    /// Coarse-to-fine steps [s], ending with `grid`. Default [`default_refinement`].
    #[serde(default)]
    pub grids: Option<Vec<f64>>,
    /// Default: the case's.
    #[serde(default)]
    pub cost: Option<CostSpec>,
    /// Where the cost integrates. Default: the window (and its tail).
    #[serde(default)]
    pub cost_interval: CostInterval,
    /// The window's tail [s]: after t1 each optimised input returns linearly from its last
    /// segment's value to the reference over this time, and the window cost integrates over
    /// [t0, t1 + tail] (clipped at the end of the horizon), so the last segments pay for what
    /// they leave behind (see [`super::engine`]). 0: the cost of (7.55) alone, which the
    /// optimum exploits at the window's end. Default 0.5.
    #[serde(default = "default_tail")]
    #[schemars(range(min = 0.0, max = 2.0))]
    pub tail: f64,
    /// "ground_truth" (the virtual engine's emissions) or a fitted raw emission model: its id
    /// (the server replaces it by the stored spec) or the spec itself.
    #[serde(default)]
    #[schemars(schema_with = "crate::schema::emission_model")]
    pub emission_model: EmissionModelChoice,
    /// Solver iterations per grid, 1..=1000. Default 100.
    #[serde(default = "default_max_iterations")]
    #[schemars(range(min = 1, max = 1000))]
    pub max_iterations: usize,
    /// Optional path constraints, off by default.
    #[serde(default)]
    pub constraints: PathConstraints,
    /// How the solver forms gradients: "exact" (default: reverse-mode differentiation of the
    /// simulation, [`super::engine::EngineCase::cost_gradient`]), or the thesis's finite
    /// differences, "forward" or "central".
    #[serde(default)]
    pub gradient: Differences,
}

fn default_engine() -> String {
    "light_duty".into()
}
fn default_grid() -> f64 {
    0.1
}
fn default_max_iterations() -> usize {
    100
}
fn default_tail() -> f64 {
    0.5
}

impl Default for OptimizeParams {
    fn default() -> Self {
        OptimizeParams {
            engine: default_engine(),
            case: Case::default(),
            transient: None,
            inputs: None,
            bounds: BTreeMap::new(),
            window: None,
            grid: default_grid(),
            grids: None,
            cost: None,
            cost_interval: CostInterval::Window,
            tail: default_tail(),
            emission_model: EmissionModelChoice::default(),
            max_iterations: default_max_iterations(),
            constraints: PathConstraints::default(),
            gradient: Differences::Exact,
        }
    }
}

/// At most this many decision variables (the thesis's largest problem has 80).
pub const MAX_PARAMETERS: usize = 400;

/// Validated, resolved parameters: what the job simulates and optimises.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptimizeSpec {
    pub engine: String,
    pub case: Case,
    pub transient: LoadTransient,
    /// Optimised inputs with their bounds (lower, upper), in docs/data-format.md units.
    pub inputs: Vec<(Input, (f64, f64))>,
    pub window: [f64; 2],
    /// Coarse to fine, the last one the final grid.
    pub grids: Vec<TimeGrid>,
    pub cost: Cost,
    pub cost_interval: CostInterval,
    /// The window's tail [s] (`OptimizeParams::tail`), clipped at the end of the horizon.
    pub tail: f64,
    pub emission_model: EmissionModelChoice,
    pub max_iterations: usize,
    pub constraints: PathConstraints,
    pub gradient: Differences,
}

/// The built-in transients. The load step "takes four seconds" (7.3.4); the step time 0.5 s
/// (inside the window, which opens 0.3 s in) is our choice, as is the 4 s of the load drop.
pub fn builtin_transient(case: Case) -> Option<LoadTransient> {
    let step = |speed_rpm, load_from, load_to| LoadTransient {
        speed_rpm,
        load_from,
        load_to,
        t_step: 0.5,
        duration: 4.0,
    };
    match case {
        Case::LoadStep | Case::Driveability => Some(step(2250.0, 20.0, 80.0)),
        Case::LoadDrop => Some(step(2750.0, 80.0, 20.0)),
        Case::Custom => None,
    }
}

fn default_window(case: Case) -> [f64; 2] {
    match case {
        Case::LoadStep | Case::Custom => [0.3, 2.3],
        Case::LoadDrop => [0.3, 1.5],
        Case::Driveability => [0.3, 1.8],
    }
}

fn default_inputs(case: Case) -> Vec<Input> {
    match case {
        Case::LoadDrop => vec![Input::UVtg, Input::UEgr, Input::UThr],
        Case::Driveability => vec![Input::UVtg, Input::UEgr, Input::TL],
        _ => vec![Input::UVtg, Input::UEgr],
    }
}

fn default_cost(case: Case) -> Cost {
    match case {
        Case::Driveability => Cost::Driveability { w1: 40.0, w2: 0.9 },
        _ => Cost::Emissions { w: 10.0 },
    }
}

/// `true` if `span / step` is within 1e-6 of a whole number of at least 1.
fn divides(span: f64, step: f64) -> bool {
    let k = span / step;
    k >= 1.0 - 1e-9 && (k - k.round()).abs() <= 1e-6 * k.max(1.0)
}

impl OptimizeParams {
    pub fn validate(&self) -> Result<(), SpecError> {
        self.resolve().map(|_| ())
    }

    /// Validates and resolves the defaults of the case. Refusals name the field path.
    pub fn resolve(&self) -> Result<OptimizeSpec, SpecError> {
        let engine = EngineParams::builtin(&self.engine).ok_or_else(|| {
            SpecError::new(
                "params.engine",
                format!(
                    "unknown engine `{}`; known: {}",
                    self.engine,
                    EngineParams::BUILTIN.join(", ")
                ),
            )
        })?;
        // The T_l bound of Table 7.3: the engine's maximum (rated) torque.
        let torque_max = engine.rated_torque;
        let transient = match (self.case, self.transient) {
            (Case::Custom, Some(t)) => t,
            (Case::Custom, None) => {
                return Err(SpecError::new(
                    "params.transient",
                    "a custom case needs a transient",
                ));
            }
            (_, Some(_)) => {
                return Err(SpecError::new(
                    "params.transient",
                    "only a custom case takes a transient; use case `custom`",
                ));
            }
            (case, None) => builtin_transient(case).expect("built-in case"),
        };
        in_range(
            transient.speed_rpm,
            engine.n_min,
            engine.n_max,
            "params.transient.speed_rpm",
        )?;
        in_range(
            transient.load_from,
            0.0,
            100.0,
            "params.transient.load_from",
        )?;
        in_range(transient.load_to, 0.0, 100.0, "params.transient.load_to")?;
        in_range(transient.duration, 0.5, 20.0, "params.transient.duration")?;
        check(
            transient.t_step > 0.0 && transient.t_step < transient.duration,
            "params.transient.t_step",
            || {
                format!(
                    "must be inside the simulated horizon (0, {}) s, got {}",
                    transient.duration, transient.t_step
                )
            },
        )?;

        let cost = match self.cost {
            None => default_cost(self.case),
            Some(CostSpec::Emissions {
                w: Some(w),
                standard,
                vehicle,
            }) => {
                check(
                    standard.is_none() && vehicle.is_none(),
                    "params.cost.w",
                    || "give either w or standard and vehicle, not both".into(),
                )?;
                check(w.is_finite() && w > 0.0, "params.cost.w", || {
                    format!("must be positive, got {w}")
                })?;
                Cost::Emissions { w }
            }
            Some(CostSpec::Emissions {
                w: None,
                standard,
                vehicle,
            }) => {
                let s = standard.ok_or_else(|| {
                    SpecError::new("params.cost.standard", "give w, or standard and vehicle")
                })?;
                let v = vehicle.ok_or_else(|| {
                    SpecError::new("params.cost.vehicle", "give w, or standard and vehicle")
                })?;
                let w = emission_weight(s, v).ok_or_else(|| {
                    SpecError::new(
                        "params.cost.standard",
                        format!("Table 7.4 has no weight for {s:?} and {v:?}"),
                    )
                })?;
                Cost::Emissions { w }
            }
            Some(CostSpec::Driveability { w1, w2 }) => {
                check(w1.is_finite() && w1 >= 0.0, "params.cost.w1", || {
                    format!("must be >= 0, got {w1}")
                })?;
                check(w2.is_finite() && w2 > 0.0, "params.cost.w2", || {
                    format!("must be positive, got {w2}")
                })?;
                Cost::Driveability { w1, w2 }
            }
        };
        let driveability = matches!(cost, Cost::Driveability { .. });
        let rail_max = if self.case == Case::Driveability {
            RAIL_MAX_DRIVEABILITY
        } else {
            RAIL_MAX
        };

        let inputs: Vec<Input> = match &self.inputs {
            None => default_inputs(self.case),
            Some(names) => {
                check(!names.is_empty(), "params.inputs", || {
                    "name at least one input".into()
                })?;
                let mut inputs = Vec::new();
                for (i, name) in names.iter().enumerate() {
                    let field = format!("params.inputs[{i}]");
                    let input = Input::parse(name).ok_or_else(|| {
                        let known: Vec<&str> = Input::ALL.iter().map(|i| i.name()).collect();
                        SpecError::new(
                            &field,
                            format!(
                                "unknown input `{name}`; the inputs are {}",
                                known.join(", ")
                            ),
                        )
                    })?;
                    check(!inputs.contains(&input), &field, || {
                        format!("input `{name}` is listed twice")
                    })?;
                    check(input != Input::TL || driveability, &field, || {
                        "the load torque t_l is optimised only with the driveability cost (7.62)"
                            .into()
                    })?;
                    inputs.push(input);
                }
                inputs
            }
        };
        let mut bounded = Vec::with_capacity(inputs.len());
        for input in &inputs {
            bounded.push((*input, input.limits(rail_max, torque_max)));
        }
        for (name, [lo, hi]) in &self.bounds {
            let field = format!("params.bounds.{name}");
            let Some(entry) = bounded.iter_mut().find(|(i, _)| i.name() == name) else {
                return Err(SpecError::new(
                    field,
                    format!("`{name}` is not among the optimised inputs"),
                ));
            };
            let (l, u) = entry.0.limits(rail_max, torque_max);
            check(lo.is_finite() && hi.is_finite() && lo < hi, &field, || {
                format!("need lower < upper, got [{lo}, {hi}]")
            })?;
            check(*lo >= l && *hi <= u, &field, || {
                format!("must lie inside the limits [{l}, {u}] of Table 7.3, got [{lo}, {hi}]")
            })?;
            entry.1 = (*lo, *hi);
        }

        let window = self.window.unwrap_or_else(|| default_window(self.case));
        let [t0, t1] = window;
        check(
            t0.is_finite() && t1.is_finite() && t0 >= 0.0 && t0 < t1,
            "params.window",
            || format!("need 0 <= t0 < t1, got [{t0}, {t1}]"),
        )?;
        check(t1 <= transient.duration, "params.window", || {
            format!(
                "must end inside the simulated horizon of {} s, got t1 = {t1}",
                transient.duration
            )
        })?;
        check(
            self.tail.is_finite() && (0.0..=2.0).contains(&self.tail),
            "params.tail",
            || format!("must lie in [0, 2] s, got {}", self.tail),
        )?;
        check(
            self.grid.is_finite() && self.grid > 0.0,
            "params.grid",
            || format!("must be positive, got {}", self.grid),
        )?;
        check(self.grid >= 0.01, "params.grid", || {
            format!("must be at least 0.01 s, got {}", self.grid)
        })?;
        check(divides(t1 - t0, self.grid), "params.grid", || {
            format!(
                "must divide the window length {} s into whole segments, got {}",
                t1 - t0,
                self.grid
            )
        })?;
        let last = TimeGrid::with_step(window, self.grid);
        let grids = match &self.grids {
            None => default_refinement(last),
            Some(steps) => {
                check(!steps.is_empty(), "params.grids", || {
                    "give at least the final grid".into()
                })?;
                for (i, s) in steps.iter().enumerate() {
                    let field = format!("params.grids[{i}]");
                    check(
                        s.is_finite() && *s > 0.0 && divides(t1 - t0, *s),
                        &field,
                        || {
                            format!(
                                "must be positive and divide the window length {} s, got {s}",
                                t1 - t0
                            )
                        },
                    )?;
                    check(i == 0 || *s < steps[i - 1], &field, || {
                        "grids go from coarse to fine: steps must decrease".into()
                    })?;
                }
                let final_step = *steps.last().expect("non-empty");
                check(
                    (final_step - self.grid).abs() <= 1e-9,
                    "params.grids",
                    || {
                        format!(
                            "must end with the final grid {} s, ends with {final_step}",
                            self.grid
                        )
                    },
                )?;
                steps
                    .iter()
                    .map(|s| TimeGrid::with_step(window, *s))
                    .collect()
            }
        };
        let n = inputs.len() * last.segments;
        check(n <= MAX_PARAMETERS, "params.grid", || {
            format!(
                "{} inputs x {} segments = {n} parameters; at most {MAX_PARAMETERS}",
                inputs.len(),
                last.segments
            )
        })?;

        self.emission_model.compile()?;
        in_range(self.max_iterations, 1, 1000, "params.max_iterations")?;
        validate_constraints(&self.constraints)?;

        Ok(OptimizeSpec {
            engine: self.engine.clone(),
            case: self.case,
            transient,
            inputs: bounded,
            window,
            grids,
            cost,
            cost_interval: self.cost_interval,
            tail: self.tail.min(transient.duration - t1),
            emission_model: self.emission_model.clone(),
            max_iterations: self.max_iterations,
            constraints: self.constraints.clone(),
            gradient: self.gradient,
        })
    }
}

fn validate_constraints(c: &PathConstraints) -> Result<(), SpecError> {
    if let Some(l) = c.lambda_min {
        in_range(l, 1.0, 5.0, "params.constraints.lambda_min")?;
    }
    if let Some(p) = c.p_exh_max {
        in_range(p, 1.1e5, 10e5, "params.constraints.p_exh_max")?;
    }
    if let Some(w) = c.omega_tc_max {
        check(
            w.is_finite() && w > 0.0,
            "params.constraints.omega_tc_max",
            || format!("must be positive, got {w}"),
        )?;
    }
    if let Some(m) = c.surge_margin_min {
        in_range(m, -1.0, 1.0, "params.constraints.surge_margin_min")?;
    }
    check(
        c.weight.is_finite() && c.weight > 0.0,
        "params.constraints.weight",
        || format!("must be positive, got {}", c.weight),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(json: &str) -> OptimizeParams {
        serde_json::from_str(json).unwrap()
    }

    fn refused(json: &str) -> SpecError {
        parse(json).validate().expect_err(json)
    }

    #[test]
    fn defaults_are_the_load_step_case() {
        let s = parse("{}").resolve().unwrap();
        assert_eq!(s.engine, "light_duty");
        assert_eq!(s.transient, builtin_transient(Case::LoadStep).unwrap());
        assert_eq!(
            (
                s.transient.speed_rpm,
                s.transient.load_from,
                s.transient.load_to
            ),
            (2250.0, 20.0, 80.0)
        );
        assert_eq!(s.window, [0.3, 2.3]);
        assert_eq!(s.cost, Cost::Emissions { w: 10.0 });
        assert_eq!(
            s.inputs,
            vec![(Input::UVtg, (0.0, 1.0)), (Input::UEgr, (0.0, 1.0))]
        );
        let segments: Vec<usize> = s.grids.iter().map(|g| g.segments).collect();
        assert_eq!(segments, vec![5, 10, 20]);
        assert_eq!(
            s.emission_model,
            EmissionModelChoice::Named("ground_truth".into())
        );
        assert_eq!(s.cost_interval, CostInterval::Window);
        assert_eq!(s.tail, 0.5);
        // The tail is clipped at the end of the 4 s horizon.
        let clipped = parse(r#"{"window": [0.4, 3.6]}"#).resolve().unwrap().tail;
        assert!((clipped - 0.4).abs() < 1e-12, "{clipped}");
        assert_eq!(
            parse(r#"{"cost_interval": "horizon"}"#)
                .resolve()
                .unwrap()
                .cost_interval,
            CostInterval::Horizon
        );
        assert_eq!(s.max_iterations, 100);
        assert!(!s.constraints.is_active());
        assert_eq!(OptimizeParams::default(), parse("{}"));
    }

    #[test]
    fn built_in_cases_take_their_thesis_defaults() {
        let s = parse(r#"{"case": "load_drop"}"#).resolve().unwrap();
        assert_eq!(
            (
                s.transient.speed_rpm,
                s.transient.load_from,
                s.transient.load_to
            ),
            (2750.0, 80.0, 20.0)
        );
        assert_eq!(s.window, [0.3, 1.5]);
        assert!(s.inputs.iter().any(|i| i.0 == Input::UThr));
        let s = parse(r#"{"case": "driveability", "inputs": ["p_f", "t_l"]}"#)
            .resolve()
            .unwrap();
        assert_eq!(s.cost, Cost::Driveability { w1: 40.0, w2: 0.9 });
        assert_eq!(s.window, [0.3, 1.8]);
        assert_eq!(
            s.inputs,
            vec![(Input::PF, (200e5, 1400e5)), (Input::TL, (0.0, 440.0))]
        );
        // All four inputs of case 1 at 100 ms: the thesis's 80 parameters.
        let s = parse(r#"{"inputs": ["u_soi", "p_f", "u_vtg", "u_egr"]}"#)
            .resolve()
            .unwrap();
        assert_eq!(s.inputs.len() * s.grids.last().unwrap().segments, 80);
        assert_eq!(s.inputs[1].1, (200e5, 1600e5));
        assert_eq!(s.inputs[0].1, (-10.0, 10.0));
    }

    #[test]
    fn custom_cases_weights_and_bounds_resolve() {
        let s = parse(
            r#"{"case": "custom", "transient": {"speed_rpm": 1800, "load_from": 10, "load_to": 60, "t_step": 0.4, "duration": 3},
                "window": [0.2, 1.4], "grid": 0.2, "grids": [0.6, 0.2],
                "cost": {"type": "emissions", "standard": "euro5", "vehicle": "heavy_duty"},
                "bounds": {"u_egr": [0.0, 0.5]}, "constraints": {"lambda_min": 1.2}}"#,
        )
        .resolve()
        .unwrap();
        assert_eq!(s.cost, Cost::Emissions { w: 175.0 });
        assert_eq!(s.inputs[1], (Input::UEgr, (0.0, 0.5)));
        assert_eq!(
            s.grids.iter().map(|g| g.segments).collect::<Vec<_>>(),
            vec![2, 6]
        );
        assert_eq!(s.constraints.lambda_min, Some(1.2));
    }

    #[test]
    fn unknown_fields_are_refused() {
        assert!(serde_json::from_str::<OptimizeParams>(r#"{"population": 3}"#).is_err());
        assert!(
            serde_json::from_str::<OptimizeParams>(r#"{"cost": {"type": "emissions", "ww": 3}}"#)
                .is_err()
        );
        assert!(
            serde_json::from_str::<OptimizeParams>(r#"{"constraints": {"lambda": 1.2}}"#).is_err()
        );
    }

    #[test]
    fn each_refusal_names_its_field() {
        let cases = [
            (r#"{"engine": "tractor"}"#, "params.engine"),
            (
                r#"{"engine": "heavy_duty", "case": "load_drop"}"#,
                "params.transient.speed_rpm",
            ),
            (r#"{"case": "custom"}"#, "params.transient"),
            (
                r#"{"transient": {"speed_rpm": 2000, "load_from": 20, "load_to": 80, "t_step": 0.5, "duration": 4}}"#,
                "params.transient",
            ),
            (
                r#"{"case": "custom", "transient": {"speed_rpm": 9000, "load_from": 20, "load_to": 80, "t_step": 0.5, "duration": 4}}"#,
                "params.transient.speed_rpm",
            ),
            (
                r#"{"case": "custom", "transient": {"speed_rpm": 2000, "load_from": 20, "load_to": 120, "t_step": 0.5, "duration": 4}}"#,
                "params.transient.load_to",
            ),
            (
                r#"{"case": "custom", "transient": {"speed_rpm": 2000, "load_from": 20, "load_to": 80, "t_step": 5, "duration": 4}}"#,
                "params.transient.t_step",
            ),
            (r#"{"inputs": []}"#, "params.inputs"),
            (r#"{"inputs": ["u_vtg", "u_fuel"]}"#, "params.inputs[1]"),
            (r#"{"inputs": ["u_vtg", "u_vtg"]}"#, "params.inputs[1]"),
            (r#"{"inputs": ["t_l"]}"#, "params.inputs[0]"),
            (
                r#"{"bounds": {"u_soi": [-12, 5]}, "inputs": ["u_soi"]}"#,
                "params.bounds.u_soi",
            ),
            (
                r#"{"bounds": {"p_f": [3e7, 1.7e8]}, "inputs": ["p_f"]}"#,
                "params.bounds.p_f",
            ),
            (
                r#"{"case": "driveability", "bounds": {"p_f": [3e7, 1.5e8]}, "inputs": ["p_f"]}"#,
                "params.bounds.p_f",
            ),
            (
                r#"{"case": "driveability", "bounds": {"t_l": [0, 500]}, "inputs": ["t_l"]}"#,
                "params.bounds.t_l",
            ),
            (
                r#"{"bounds": {"u_egr": [0.0, 1.2]}}"#,
                "params.bounds.u_egr",
            ),
            (
                r#"{"bounds": {"u_egr": [0.6, 0.4]}}"#,
                "params.bounds.u_egr",
            ),
            (
                r#"{"bounds": {"u_thr": [0.0, 1.0]}}"#,
                "params.bounds.u_thr",
            ),
            (r#"{"window": [1.0, 0.5]}"#, "params.window"),
            (r#"{"window": [0.3, 4.5]}"#, "params.window"),
            (r#"{"tail": -0.1}"#, "params.tail"),
            (r#"{"tail": 2.5}"#, "params.tail"),
            (r#"{"grid": 0}"#, "params.grid"),
            (r#"{"grid": 0.001}"#, "params.grid"),
            (r#"{"grid": 0.3}"#, "params.grid"),
            (
                r#"{"grid": 0.01, "inputs": ["u_vtg", "u_egr", "p_f"]}"#,
                "params.grid",
            ),
            (r#"{"grids": [0.2, 0.4, 0.1]}"#, "params.grids[1]"),
            (r#"{"grids": [0.4, 0.3]}"#, "params.grids[1]"),
            (r#"{"grids": [0.4, 0.2]}"#, "params.grids"),
            (r#"{"grids": []}"#, "params.grids"),
            (
                r#"{"cost": {"type": "emissions", "w": -1}}"#,
                "params.cost.w",
            ),
            (
                r#"{"cost": {"type": "emissions", "w": 10, "standard": "euro4"}}"#,
                "params.cost.w",
            ),
            (
                r#"{"cost": {"type": "emissions", "vehicle": "passenger"}}"#,
                "params.cost.standard",
            ),
            (
                r#"{"cost": {"type": "emissions", "standard": "euro4"}}"#,
                "params.cost.vehicle",
            ),
            (
                r#"{"cost": {"type": "emissions", "standard": "euro2", "vehicle": "passenger"}}"#,
                "params.cost.standard",
            ),
            (
                r#"{"cost": {"type": "driveability", "w1": -1}}"#,
                "params.cost.w1",
            ),
            (
                r#"{"cost": {"type": "driveability", "w2": 0}}"#,
                "params.cost.w2",
            ),
            (r#"{"emission_model": " "}"#, "params.emission_model"),
            (r#"{"emission_model": "m-123"}"#, "params.emission_model"),
            (r#"{"max_iterations": 0}"#, "params.max_iterations"),
            (
                r#"{"constraints": {"lambda_min": 0.5}}"#,
                "params.constraints.lambda_min",
            ),
            (
                r#"{"constraints": {"p_exh_max": 5e6}}"#,
                "params.constraints.p_exh_max",
            ),
            (
                r#"{"constraints": {"omega_tc_max": -1}}"#,
                "params.constraints.omega_tc_max",
            ),
            (
                r#"{"constraints": {"surge_margin_min": 2}}"#,
                "params.constraints.surge_margin_min",
            ),
            (
                r#"{"constraints": {"weight": 0}}"#,
                "params.constraints.weight",
            ),
        ];
        for (json, field) in cases {
            let e = refused(json);
            assert_eq!(e.field, field, "{json}: {e}");
            assert!(!e.message.is_empty());
        }
    }
}
