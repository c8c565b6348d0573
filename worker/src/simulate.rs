//! `simulate`: one run of the mean-value engine model (thesis 7.1) on a test bench in speed
//! control, driven either by actuator trajectories or by the series ECU with a load-torque
//! profile. Returns decimated time series and totals (fuel, NOx, PM, mechanical energy); NOx and
//! PM come from the combustion and ground-truth emission model ([`crate::combustion`]).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::combustion::{self, EngineGeometry};
use crate::meta::{DatasetKind, EngineMeta};
use crate::method::{DatasetInput, JobError, Method, NewDataset, Output};
pub use crate::mvem::Totals;
use crate::mvem::ecu::Ecu;
use crate::mvem::{Command, Engine, EngineParams, Fuel, Sample, Settings};
use crate::progress::Ctx;
use crate::spec::SpecError;
use crate::table::Table;

/// An engine: a built-in name (`"light_duty"`, `"heavy_duty"`) or a full parameter object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum EngineSpec {
    Builtin(String),
    Params(Box<EngineParams>),
}

impl Default for EngineSpec {
    fn default() -> Self {
        EngineSpec::Builtin("light_duty".into())
    }
}

impl EngineSpec {
    pub fn resolve(&self) -> Option<EngineParams> {
        match self {
            EngineSpec::Builtin(name) => EngineParams::builtin(name),
            EngineSpec::Params(p) => Some((**p).clone()),
        }
    }
}

/// How a trajectory is interpolated between its points.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Interp {
    #[default]
    Linear,
    /// Piecewise constant: each value holds until the next time point.
    Hold,
}

/// A signal over time: points `t` [s] (strictly increasing) with values `v`; before the first
/// point the first value holds, after the last the last.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Trajectory {
    pub t: Vec<f64>,
    pub v: Vec<f64>,
    #[serde(default)]
    pub interp: Interp,
}

/// A constant or a trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum Signal {
    Constant(f64),
    Trajectory(Trajectory),
}

impl Signal {
    pub fn at(&self, time: f64) -> f64 {
        match self {
            Signal::Constant(v) => *v,
            Signal::Trajectory(tr) => {
                let (t, v) = (&tr.t, &tr.v);
                if time <= t[0] {
                    return v[0];
                }
                let i = t.partition_point(|&x| x <= time);
                if i >= t.len() {
                    return v[v.len() - 1];
                }
                match tr.interp {
                    Interp::Hold => v[i - 1],
                    Interp::Linear => {
                        v[i - 1] + (time - t[i - 1]) / (t[i] - t[i - 1]) * (v[i] - v[i - 1])
                    }
                }
            }
        }
    }

    /// Rate of change [1/s] (zero for held and constant signals).
    pub fn rate(&self, time: f64) -> f64 {
        match self {
            Signal::Trajectory(tr) if tr.interp == Interp::Linear => {
                let t = &tr.t;
                let i = t.partition_point(|&x| x <= time);
                if i == 0 || i >= t.len() {
                    0.0
                } else {
                    (tr.v[i] - tr.v[i - 1]) / (t[i] - t[i - 1])
                }
            }
            _ => 0.0,
        }
    }

    /// Checks shape and bounds; `field` is the path of the signal (e.g. `params.inputs.u_egr`).
    pub fn validate(&self, field: &str, lo: f64, hi: f64) -> Result<(), SpecError> {
        let check_value = |v: f64, at: String| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(SpecError::new(
                    at,
                    format!("must be between {lo} and {hi}, got {v}"),
                ))
            }
        };
        match self {
            Signal::Constant(v) => check_value(*v, field.to_string()),
            Signal::Trajectory(tr) => {
                if tr.t.is_empty() {
                    return Err(SpecError::new(
                        format!("{field}.t"),
                        "needs at least one time point",
                    ));
                }
                if tr.v.len() != tr.t.len() {
                    return Err(SpecError::new(
                        format!("{field}.v"),
                        format!("has {} values for {} time points", tr.v.len(), tr.t.len()),
                    ));
                }
                for (i, &t) in tr.t.iter().enumerate() {
                    if !t.is_finite() || t < 0.0 {
                        return Err(SpecError::new(
                            format!("{field}.t[{i}]"),
                            "must be a finite time >= 0",
                        ));
                    }
                    if i > 0 && t <= tr.t[i - 1] {
                        return Err(SpecError::new(
                            format!("{field}.t[{i}]"),
                            "times must increase strictly",
                        ));
                    }
                }
                for (i, &v) in tr.v.iter().enumerate() {
                    check_value(v, format!("{field}.v[{i}]"))?;
                }
                Ok(())
            }
        }
    }
}

/// Open-loop inputs. Each actuator left out follows the engine's ECU feed-forward map at the
/// current speed and fuel (no feedback); exactly one of `m_f` and `torque` must be given.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct InputSignals {
    /// VTG position [-] (0 closed, 1 open).
    #[serde(default)]
    pub u_vtg: Option<Signal>,
    /// EGR valve position [-] (0 closed, 1 open).
    #[serde(default)]
    pub u_egr: Option<Signal>,
    /// Throttle position [-] (1 open); default 1.
    #[serde(default)]
    pub u_thr: Option<Signal>,
    /// Rail pressure set point [Pa].
    #[serde(default)]
    pub p_f: Option<Signal>,
    /// Start of injection [deg CA aTDC].
    #[serde(default)]
    pub u_soi: Option<Signal>,
    /// Fuel mass flow [kg/s].
    #[serde(default)]
    pub m_f: Option<Signal>,
    /// Requested engine torque [N m], met by the feed-forward fuel controller (7.2).
    #[serde(default)]
    pub torque: Option<Signal>,
}

/// The series ECU with a load-torque profile [N m].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EcuSignals {
    pub load_torque: Signal,
}

/// Parameters of a `simulate` job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SimulateParams {
    /// Default `"light_duty"`.
    #[serde(default)]
    #[schemars(schema_with = "crate::schema::engine")]
    pub engine: EngineSpec,
    /// Open-loop actuator trajectories; give either `inputs` or `ecu`.
    #[serde(default)]
    pub inputs: Option<InputSignals>,
    /// The series ECU following a load-torque profile; give either `inputs` or `ecu`.
    #[serde(default)]
    pub ecu: Option<EcuSignals>,
    /// Engine speed [rpm], imposed by the bench.
    #[schemars(example = 2000.0)]
    pub speed: Signal,
    /// Simulated time [s] (at most 3600).
    #[schemars(range(max = 3600.0), extend("exclusiveMinimum" = 0))]
    #[schemars(example = 10.0)]
    pub duration: f64,
    /// Rate of the returned time series [Hz] (default 100, at most 500).
    #[serde(default = "default_rate")]
    #[schemars(range(max = 500.0), extend("exclusiveMinimum" = 0))]
    pub output_rate: f64,
}

fn default_rate() -> f64 {
    100.0
}

/// Step of the model [s] (the integrator's default, see [`crate::mvem::engine`]).
const STEP: f64 = 2e-3;
/// The emission model is evaluated at this period at least (for the NOx and PM totals) [s].
const EMISSION_PERIOD: f64 = 0.01;

impl SimulateParams {
    pub fn validate(&self) -> Result<(), SpecError> {
        let p = self.engine.resolve().ok_or_else(|| {
            SpecError::new(
                "params.engine",
                format!(
                    "unknown engine; built-in: {}",
                    EngineParams::BUILTIN.join(", ")
                ),
            )
        })?;
        p.validate("params.engine")?;
        if !(self.duration.is_finite() && self.duration > 0.0 && self.duration <= 3600.0) {
            return Err(SpecError::new(
                "params.duration",
                format!("must be in (0, 3600] s, got {}", self.duration),
            ));
        }
        if !(self.output_rate.is_finite() && self.output_rate > 0.0 && self.output_rate <= 500.0) {
            return Err(SpecError::new(
                "params.output_rate",
                format!("must be in (0, 500] Hz, got {}", self.output_rate),
            ));
        }
        self.speed.validate("params.speed", p.n_min, p.n_max)?;
        let torque_hi = 1.1 * p.rated_torque;
        let torque_lo = -0.5 * p.rated_torque;
        match (&self.inputs, &self.ecu) {
            (Some(_), Some(_)) => Err(SpecError::new(
                "params.ecu",
                "give either `inputs` or `ecu`, not both",
            )),
            (None, None) => Err(SpecError::new(
                "params.inputs",
                "give either `inputs` or `ecu`",
            )),
            (None, Some(e)) => {
                e.load_torque
                    .validate("params.ecu.load_torque", torque_lo, torque_hi)
            }
            (Some(i), None) => {
                let unit = [
                    ("u_vtg", &i.u_vtg),
                    ("u_egr", &i.u_egr),
                    ("u_thr", &i.u_thr),
                ];
                for (name, s) in unit {
                    if let Some(s) = s {
                        s.validate(&format!("params.inputs.{name}"), 0.0, 1.0)?;
                    }
                }
                if let Some(s) = &i.p_f {
                    s.validate("params.inputs.p_f", 1e7, 1.8e8)?;
                }
                if let Some(s) = &i.u_soi {
                    s.validate("params.inputs.u_soi", -20.0, 10.0)?;
                }
                let m_max = 1.5
                    * p.ecu.full_load.y.iter().fold(0.0, |a: f64, &b| a.max(b))
                    * p.cylinder.cylinders as f64
                    * p.n_max
                    / 120.0;
                match (&i.m_f, &i.torque) {
                    (Some(m), None) => m.validate("params.inputs.m_f", 0.0, m_max),
                    (None, Some(t)) => t.validate("params.inputs.torque", torque_lo, torque_hi),
                    (Some(_), Some(_)) => Err(SpecError::new(
                        "params.inputs.torque",
                        "give either `m_f` or `torque`",
                    )),
                    (None, None) => Err(SpecError::new(
                        "params.inputs.m_f",
                        "give `m_f` or `torque`",
                    )),
                }
            }
        }
    }
}

/// Result of a `simulate` job: time series at `output_rate` (columns named as docs/data-format.md
/// where the quantity has a name there) and totals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SimulateResult {
    pub engine: String,
    pub output_rate: f64,
    /// Sample times [s].
    pub t: Vec<f64>,
    pub series: BTreeMap<String, Vec<f64>>,
    pub totals: Totals,
}

impl SimulateResult {
    /// The series as a `transient` dataset named `<engine> simulate`: `t` [s], then every
    /// series under its name (docs/data-format.md names and units; `m_pm` the PM mass flow
    /// [kg/s]).
    pub fn dataset(&self, meta: Option<EngineMeta>) -> NewDataset {
        let mut columns = vec![("t".to_string(), self.t.clone())];
        columns.extend(self.series.iter().map(|(k, v)| (k.clone(), v.clone())));
        NewDataset {
            name: format!("{} simulate", self.engine),
            kind: DatasetKind::Transient,
            meta,
            table: Table::from_columns(columns),
        }
    }
}

/// NOx mass flow [kg/s], FSN [-] and PM mass flow [kg/s] of one sample.
fn emissions_of(s: &Sample, geo: &EngineGeometry) -> (f64, f64, f64, f64) {
    let charge = s.charge();
    let comb = combustion::combustion(&charge, geo);
    let em = combustion::emissions(&charge, &comb, s.lambda);
    let pm = combustion::pm_mass_flow(em.fsn, combustion::exhaust_volume_flow_std(s.m_t));
    (em.nox_mass_flow(s.m_f), em.fsn, pm, comb.phi_b50)
}

enum Driver<'a> {
    Open(&'a InputSignals),
    Ecu(&'a EcuSignals, Ecu),
}

/// The open-loop command at time `t` for speed `n`; `load` is the map load axis.
fn open_command(
    p: &EngineParams,
    i: &InputSignals,
    t: f64,
    n: f64,
    dn_dt: f64,
    load: f64,
) -> Command {
    let e = &p.ecu;
    let or_map = |s: &Option<Signal>, map: &crate::mvem::maps::Map2| {
        s.as_ref().map_or(map.eval(n, load), |s| s.at(t))
    };
    let fuel = match (&i.m_f, &i.torque) {
        (Some(m), _) => Fuel::Flow(m.at(t)),
        (None, Some(tq)) => Fuel::Torque {
            torque: tq.at(t),
            max_flow: Ecu::full_load_flow(p, n),
        },
        (None, None) => Fuel::Flow(0.0),
    };
    Command {
        n,
        dn_dt,
        u_vtg: or_map(&i.u_vtg, &e.vtg),
        u_egr: or_map(&i.u_egr, &e.egr),
        u_thr: i.u_thr.as_ref().map_or(1.0, |s| s.at(t)),
        p_f_des: or_map(&i.p_f, &e.rail),
        u_soi: or_map(&i.u_soi, &e.soi),
        fuel,
    }
}

/// The `simulate` kind.
pub struct Simulate;

impl Method for Simulate {
    const KIND: &'static str = "simulate";
    const DATASETS: (usize, usize) = (0, 0);
    type Params = SimulateParams;
    type Result = SimulateResult;

    fn validate(p: &SimulateParams) -> Result<(), SpecError> {
        p.validate()
    }

    /// Runs a validated `simulate` job ([`simulate`]; no inputs, no random draws). The series
    /// are also stored as a `transient` dataset ([`SimulateResult::dataset`]).
    fn run(
        params: &SimulateParams,
        _inputs: &[DatasetInput],
        _seed: u64,
        ctx: &Ctx,
    ) -> Result<Output<SimulateResult>, JobError> {
        let result = simulate(params, ctx)?;
        let meta = params.engine.resolve().map(|p| p.meta());
        Ok(Output {
            datasets: vec![result.dataset(meta)],
            result,
        })
    }
}

/// The simulation itself (see the module documentation).
pub fn simulate(params: &SimulateParams, ctx: &Ctx) -> Result<SimulateResult, JobError> {
    let p = params
        .engine
        .resolve()
        .ok_or_else(|| JobError::Invalid(SpecError::new("params.engine", "unknown engine")))?;
    let geo = EngineGeometry::from_meta(&p.meta());
    let settings = Settings {
        step: STEP,
        ..Settings::default()
    };
    let h = settings.step;
    let n0 = params.speed.at(0.0);
    // start from the steady state of the inputs at t = 0
    let (mut engine, mut driver, mut last) = match (&params.inputs, &params.ecu) {
        (_, Some(e)) => {
            let (engine, ecu, s) = Ecu::steady(&p, settings, n0, e.load_torque.at(0.0));
            (engine, Driver::Ecu(e, ecu), s)
        }
        (Some(i), None) => {
            let guess = match &i.m_f {
                Some(m) => m.at(0.0) / Ecu::full_load_flow(&p, n0),
                None => 0.5,
            };
            let c0 = open_command(&p, i, 0.0, n0, 0.0, guess);
            let mut engine = Engine::new(p.clone(), settings, &c0);
            engine.settle(&c0, 10.0);
            let s = engine.step(&c0);
            engine.t = 0.0;
            (engine, Driver::Open(i), s)
        }
        (None, None) => {
            return Err(JobError::Invalid(SpecError::new(
                "params.inputs",
                "give either `inputs` or `ecu`",
            )));
        }
    };
    ctx.check()?;
    let steps = (params.duration / h).round() as usize;
    let every = ((1.0 / (params.output_rate * h)).round() as usize).max(1);
    let emission_every = every.min(((EMISSION_PERIOD / h).round() as usize).max(1));
    let check_every = ((0.1 / h).round() as usize).max(1);
    let mut t_out = Vec::with_capacity(steps / every + 1);
    let mut series: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut totals = Totals {
        m_f: 0.0,
        m_nox: 0.0,
        m_pm: 0.0,
        e_mech: 0.0,
    };
    let mut emission = (0.0, 0.0, 0.0, 0.0);
    for k in 0..steps {
        if k % check_every == 0 {
            ctx.check()?;
            ctx.report(
                k as f64 / steps as f64,
                "simulating",
                || format!("{:.1} s of {} s", k as f64 * h, params.duration),
                &[],
            );
        }
        let t = k as f64 * h;
        let n = params.speed.at(t);
        let dn_dt = params.speed.rate(t);
        let cmd = match &mut driver {
            Driver::Ecu(e, ecu) => ecu.command(&p, &last, n, dn_dt, e.load_torque.at(t), h),
            Driver::Open(i) => {
                let load = last.m_f_demand * p.cylinder.h_cyl(n) / p.ecu.full_load.eval(n);
                open_command(&p, i, t, n, dn_dt, load)
            }
        };
        let s = engine.step(&cmd);
        if let Driver::Ecu(_, ecu) = &mut driver {
            ecu.observe(&p, &s);
        }
        if k % emission_every == 0 {
            emission = emissions_of(&s, &geo);
        }
        let w_e = s.n_e * std::f64::consts::PI / 30.0;
        totals.m_f += s.m_f * h * 1e3;
        totals.e_mech += s.torque * w_e * h * 1e-3;
        totals.m_nox += emission.0 * h * 1e3;
        totals.m_pm += emission.2 * h * 1e6;
        if k % every == 0 {
            t_out.push(t);
            for (name, get) in Sample::COLUMNS {
                series.entry((*name).to_string()).or_default().push(get(&s));
            }
            series.entry("nox".into()).or_default().push(emission.0);
            series.entry("pm".into()).or_default().push(emission.1);
            series.entry("m_pm".into()).or_default().push(emission.2);
            series.entry("phi_b50".into()).or_default().push(emission.3);
        }
        last = s;
    }
    ctx.report_now(
        1.0,
        "simulating",
        "done",
        &[("m_f_g", totals.m_f), ("e_mech_kj", totals.e_mech)],
    );
    Ok(SimulateResult {
        engine: p.name.clone(),
        output_rate: params.output_rate,
        t: t_out,
        series,
        totals,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::{CancelFlag, Silent};

    fn traj(t: &[f64], v: &[f64]) -> Signal {
        Signal::Trajectory(Trajectory {
            t: t.to_vec(),
            v: v.to_vec(),
            interp: Interp::Hold,
        })
    }

    #[test]
    fn the_series_are_a_transient_dataset_that_round_trips_through_the_csv_parser() {
        let mut p = ecu_step();
        p.duration = 1.0;
        let out = Simulate::run(&p, &[], 0, &Ctx::new(&Silent, CancelFlag::new())).unwrap();
        let [d] = &out.datasets[..] else {
            panic!("one dataset, got {}", out.datasets.len())
        };
        assert_eq!(d.kind, DatasetKind::Transient);
        assert_eq!(d.name, format!("{} simulate", out.result.engine));
        assert_eq!(d.meta, Some(EngineParams::light_duty().meta()));
        assert_eq!(d.table.column("t").unwrap(), &out.result.t[..]);
        for (name, v) in &out.result.series {
            assert_eq!(d.table.column(name).unwrap(), &v[..], "{name}");
        }
        let bytes = crate::csv::write(&d.table);
        assert_eq!(
            crate::csv::parse(&bytes, DatasetKind::Transient).unwrap(),
            d.table
        );
    }

    fn ecu_step() -> SimulateParams {
        SimulateParams {
            engine: EngineSpec::default(),
            inputs: None,
            ecu: Some(EcuSignals {
                load_torque: traj(&[0.0, 0.5], &[88.0, 352.0]),
            }),
            speed: Signal::Constant(2250.0),
            duration: 3.0,
            output_rate: 50.0,
        }
    }

    #[test]
    fn params_parse_from_json_with_a_builtin_or_a_user_engine() {
        let j = r#"{"engine": "light_duty", "ecu": {"load_torque": {"t": [0, 1], "v": [50, 200], "interp": "hold"}},
                    "speed": 2000, "duration": 2}"#;
        let p: SimulateParams = serde_json::from_str(j).unwrap();
        p.validate().unwrap();
        assert_eq!(p.output_rate, 100.0);
        // a third engine as a full parameter object
        let mut third = EngineParams::light_duty();
        third.name = "my engine".into();
        third.receivers.intake.volume = 3.1e-3;
        let mut v: serde_json::Value = serde_json::from_str(j).unwrap();
        v["engine"] = serde_json::to_value(&third).unwrap();
        let p: SimulateParams = serde_json::from_value(v.clone()).unwrap();
        assert_eq!(p.engine.resolve().unwrap(), third);
        // unknown fields are refused, also inside the engine
        v["engine"]["receivers"]["intake"]["colour"] = serde_json::json!("red");
        assert!(serde_json::from_value::<SimulateParams>(v).is_err());
        assert!(
            serde_json::from_str::<SimulateParams>(r#"{"speed": 2000, "duration": 1, "extra": 1}"#)
                .is_err()
        );
    }

    #[test]
    fn signals_interpolate_by_hand() {
        let lin = Signal::Trajectory(Trajectory {
            t: vec![0.0, 1.0, 3.0],
            v: vec![0.0, 1.0, 0.0],
            interp: Interp::Linear,
        });
        assert_eq!(lin.at(-1.0), 0.0);
        assert!((lin.at(0.5) - 0.5).abs() < 1e-12);
        assert!((lin.at(2.0) - 0.5).abs() < 1e-12);
        assert_eq!(lin.at(5.0), 0.0);
        assert!((lin.rate(2.0) + 0.5).abs() < 1e-12);
        let hold = traj(&[0.0, 1.0], &[3.0, 4.0]);
        assert_eq!(hold.at(0.99), 3.0);
        assert_eq!(hold.at(1.0), 4.0);
    }

    #[test]
    fn bad_trajectories_are_refused_with_the_field_path() {
        let with_inputs = |i: InputSignals| SimulateParams {
            inputs: Some(i),
            ecu: None,
            ..ecu_step()
        };
        let cases = [
            (
                with_inputs(InputSignals {
                    u_egr: Some(traj(&[0.0, 1.0, 2.0, 3.0], &[0.1, 0.2, 0.3, 1.3])),
                    m_f: Some(Signal::Constant(3e-3)),
                    ..Default::default()
                }),
                "params.inputs.u_egr.v[3]",
            ),
            (
                with_inputs(InputSignals {
                    u_vtg: Some(traj(&[0.0, 1.0, 1.0], &[0.5, 0.5, 0.5])),
                    m_f: Some(Signal::Constant(3e-3)),
                    ..Default::default()
                }),
                "params.inputs.u_vtg.t[2]",
            ),
            (
                with_inputs(InputSignals {
                    u_vtg: Some(traj(&[0.0, 1.0], &[0.5])),
                    ..Default::default()
                }),
                "params.inputs.u_vtg.v",
            ),
            (with_inputs(InputSignals::default()), "params.inputs.m_f"),
            (
                SimulateParams {
                    ecu: None,
                    ..ecu_step()
                },
                "params.inputs",
            ),
            (
                SimulateParams {
                    speed: Signal::Constant(9000.0),
                    ..ecu_step()
                },
                "params.speed",
            ),
            (
                SimulateParams {
                    duration: 0.0,
                    ..ecu_step()
                },
                "params.duration",
            ),
            (
                SimulateParams {
                    output_rate: 1e4,
                    ..ecu_step()
                },
                "params.output_rate",
            ),
            (
                SimulateParams {
                    engine: EngineSpec::Builtin("v12".into()),
                    ..ecu_step()
                },
                "params.engine",
            ),
            (
                SimulateParams {
                    ecu: Some(EcuSignals {
                        load_torque: traj(&[0.0], &[2000.0]),
                    }),
                    ..ecu_step()
                },
                "params.ecu.load_torque.v[0]",
            ),
        ];
        for (p, field) in cases {
            assert_eq!(p.validate().unwrap_err().field, field);
        }
        ecu_step().validate().unwrap();
    }

    #[test]
    fn ecu_load_step_totals_are_consistent_with_the_series() {
        let p = ecu_step();
        let ctx = Ctx::new(&Silent, CancelFlag::new());
        let r = simulate(&p, &ctx).unwrap();
        assert_eq!(r.t.len(), 150);
        let m_f = &r.series["m_f"];
        let torque = &r.series["t_e"];
        // totals integrate the same signals the series sample (to within the decimation)
        let fuel_from_series: f64 = m_f.iter().map(|m| m * 0.02 * 1e3).sum();
        assert!((fuel_from_series - r.totals.m_f).abs() < 0.02 * r.totals.m_f);
        let w = 2250.0 * std::f64::consts::PI / 30.0;
        let e_from_series: f64 = torque.iter().map(|t| t * w * 0.02 * 1e-3).sum();
        assert!((e_from_series - r.totals.e_mech).abs() < 0.02 * r.totals.e_mech);
        assert!(r.totals.m_nox > 0.0 && r.totals.m_pm > 0.0);
        // the turbo lag: torque lags the request, smoke rises above its starting value
        assert!(torque[30] < 0.9 * 352.0 && (torque[140] - 352.0).abs() < 3.0);
        let fsn = &r.series["pm"];
        assert!(fsn[35..60].iter().cloned().fold(0.0, f64::max) > 2.0 * fsn[10]);
    }

    #[test]
    fn acceleration_at_constant_load_adds_the_inertia_torque_of_7_52() {
        // Table 3.2: accelerations at constant load, 1250 -> 2750 rpm
        let ramp = Signal::Trajectory(Trajectory {
            t: vec![0.5, 3.5],
            v: vec![1250.0, 2750.0],
            interp: Interp::Linear,
        });
        let p = SimulateParams {
            ecu: Some(EcuSignals {
                load_torque: Signal::Constant(150.0),
            }),
            speed: ramp,
            duration: 4.0,
            output_rate: 10.0,
            ..ecu_step()
        };
        p.validate().unwrap();
        let ctx = Ctx::new(&Silent, CancelFlag::new());
        let r = simulate(&p, &ctx).unwrap();
        let (t_e, n) = (&r.series["t_e"], &r.series["n_e"]);
        let inertia = EngineParams::light_duty().inertia;
        let dw = 1500.0 / 3.0 * std::f64::consts::PI / 30.0;
        assert!((n[20] - 2000.0).abs() < 1.0);
        assert!(
            (t_e[20] - (150.0 + inertia * dw)).abs() < 1.5,
            "{} vs {}",
            t_e[20],
            150.0 + inertia * dw
        );
        assert!((t_e[38] - 150.0).abs() < 1.5);
        // a run is a deterministic function of its parameters
        assert_eq!(simulate(&p, &ctx).unwrap(), r);
    }

    #[test]
    fn open_loop_inputs_run_and_cancel_stops() {
        let p = SimulateParams {
            inputs: Some(InputSignals {
                u_vtg: Some(traj(&[0.0, 0.3], &[0.6, 0.3])),
                m_f: Some(traj(&[0.0, 0.3], &[1.5e-3, 4.5e-3])),
                ..Default::default()
            }),
            ecu: None,
            duration: 1.0,
            ..ecu_step()
        };
        p.validate().unwrap();
        let ctx = Ctx::new(&Silent, CancelFlag::new());
        let r = simulate(&p, &ctx).unwrap();
        assert!((r.series["m_f"][40] - 4.5e-3).abs() < 1e-12);
        assert!(r.series["u_vtg"][49] < 0.32);
        assert!(r.series.values().all(|v| v.iter().all(|x| x.is_finite())));
        let flag = CancelFlag::new();
        flag.cancel();
        let ctx = Ctx::new(&Silent, flag);
        assert_eq!(simulate(&p, &ctx).unwrap_err(), JobError::Cancelled);
    }
}
