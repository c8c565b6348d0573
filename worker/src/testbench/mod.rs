//! The virtual test bench: "measures" the built-in engines the way the thesis's benches did
//! (Table 3.2) and returns the data sets the service seeds itself with.
//!
//! Per engine:
//! - a static set of about 280 points: a base map over speed x fuel (`base_map = 1`) and, in six
//!   operating points, single variations of boost, EGR rate, rail pressure, SOI and intake
//!   temperature plus double variations boost x EGR and rail x SOI, all at the operating point's
//!   speed and fuel (the thesis's operating point is (c_m, p_mf)). The ranges follow Table 3.2
//!   (light duty: boost 1.0-2.5 bar, EGR 0-35 %, rail 300-1800 bar, SOI -3..10 deg aTDC, intake
//!   25-75 C; heavy duty: boost 1.0-3.0 bar, EGR 0-25 %, rail 500-1600 bar, SOI -20..10 deg,
//!   25-70 C); the boost variations reach down toward ambient at the loaded points too (the
//!   boost of a turbo lag at that fuel, lambda down to about 0.6 of the map's), where the bench
//!   closes the intake throttle once the VTG is fully open;
//! - transient sets at 100 Hz: load steps 20 -> 80 % at 2250 and 2750 rpm, the load drop
//!   80 -> 20 % at 2750 rpm (series ECU, bench in speed control), and open-loop steps of SOI, rail
//!   pressure, VTG and EGR valve at 2000 rpm / 60 % load. The heavy-duty engine runs the same
//!   programme at the same mean piston speeds (speeds x 92/124) and, following Table 3.2, with
//!   load steps 40 -> 80 %.
//!
//! Every row carries the operating point, the actuators, the gas path and cylinder charge from
//! the MVEM ([`crate::mvem`]), the combustion, spray and ground-truth emissions from
//! [`crate::combustion`] (column names of data-format.md), with the seeded measurement noise and
//! analyser lags of [`NoiseModel`].

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::combustion::{self, EngineGeometry, NoiseModel};
use crate::meta::DatasetKind;
use crate::method::{DatasetInput, JobError, Method, NewDataset, Output};
use crate::mvem::ecu::Ecu;
use crate::mvem::{Command, Engine, EngineParams, Fuel, Sample, Settings};
use crate::progress::{Cancelled, Ctx};
use crate::spec::SpecError;
use crate::table::Table;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TestbenchParams {
    /// Built-in engines to measure (default both).
    #[serde(default = "default_engines")]
    pub engines: Vec<String>,
    /// Measure the static set (about 280 points per engine; default true).
    #[serde(default = "yes")]
    pub static_set: bool,
    /// Record the transient sets (load steps and actuator steps at 100 Hz; default true).
    #[serde(default = "yes")]
    pub transients: bool,
    /// Measurement noise and analyser lags (default: mvem-anchors 9.11).
    #[serde(default)]
    pub noise: NoiseModel,
}

fn default_engines() -> Vec<String> {
    vec!["light_duty".into(), "heavy_duty".into()]
}

fn yes() -> bool {
    true
}

impl Default for TestbenchParams {
    fn default() -> Self {
        TestbenchParams {
            engines: default_engines(),
            static_set: true,
            transients: true,
            noise: NoiseModel::default(),
        }
    }
}

impl TestbenchParams {
    pub fn validate(&self) -> Result<(), SpecError> {
        if self.engines.is_empty() {
            return Err(SpecError::new("params.engines", "name at least one engine"));
        }
        for (i, e) in self.engines.iter().enumerate() {
            if EngineParams::builtin(e).is_none() {
                return Err(SpecError::new(
                    format!("params.engines[{i}]"),
                    format!(
                        "unknown engine `{e}`; built-in: {}",
                        EngineParams::BUILTIN.join(", ")
                    ),
                ));
            }
        }
        if !self.static_set && !self.transients {
            return Err(SpecError::new(
                "params.transients",
                "nothing to measure: static_set and transients are both false",
            ));
        }
        Ok(())
    }
}

/// One produced data set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct DatasetSummary {
    pub name: String,
    pub kind: DatasetKind,
    pub rows: usize,
    pub columns: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TestbenchResult {
    pub datasets: Vec<DatasetSummary>,
}

/// Columns taken from the MVEM sample ([`Sample::COLUMNS`] reads them), in order (then the
/// combustion columns, then the outputs).
const MVEM_COLUMNS: [&str; 18] = [
    "n_e", "m_f", "t_e", "u_vtg", "u_egr", "u_thr", "u_soi", "p_f", "p_2", "temp_2", "m_egr",
    "m_ia", "p_3", "temp_3", "lambda", "w_tc", "m_e", "x_bg",
];

/// The column names of one measured row.
pub fn columns() -> Vec<&'static str> {
    let mut c: Vec<&str> = MVEM_COLUMNS.to_vec();
    c.extend(combustion::Combustion::COLUMNS);
    c.extend(combustion::Emissions::COLUMNS);
    c
}

/// The true (noise-free) values of one row for a model sample.
pub fn row(s: &Sample, geo: &EngineGeometry) -> Vec<f64> {
    let charge = s.charge();
    let comb = combustion::combustion(&charge, geo);
    let em = combustion::emissions(&charge, &comb, s.lambda);
    let mut v: Vec<f64> = MVEM_COLUMNS
        .iter()
        .map(|&c| Sample::column(c).expect("a column of the engine model")(s))
        .collect();
    v.extend(comb.values());
    v.extend(em.values(s.m_f));
    v
}

/// One static point of the measurement plan.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticPoint {
    pub label: String,
    /// Speed [rpm] and fuel as a fraction of the full-load fuel [-].
    pub n: f64,
    pub load: f64,
    pub base_map: bool,
    /// Boost set-point offset [Pa], EGR-rate set point [-], rail pressure [Pa], SOI [deg CA aTDC],
    /// intercooler coolant temperature [K]; `None` keeps the ECU's value.
    pub boost_offset: f64,
    pub egr_rate: Option<f64>,
    pub p_f: Option<f64>,
    pub u_soi: Option<f64>,
    pub t_cool: Option<f64>,
}

fn is_heavy(p: &EngineParams) -> bool {
    p.cylinder.displacement > 4e-3
}

/// Speeds of the light-duty programme (1000-4000 rpm) mapped linearly onto the heavy-duty
/// engine's 800-2400 rpm; the light-duty engine keeps them.
fn speed(p: &EngineParams, n_ld: f64) -> f64 {
    if is_heavy(p) {
        (800.0 + (n_ld - 1000.0) / 3000.0 * 1600.0).round()
    } else {
        n_ld
    }
}

/// The static measurement plan (Table 3.2) of an engine.
pub fn static_plan(p: &EngineParams) -> Vec<StaticPoint> {
    let heavy = is_heavy(p);
    let base = |label: String, n: f64, load: f64| StaticPoint {
        label,
        n,
        load,
        base_map: false,
        boost_offset: 0.0,
        egr_rate: None,
        p_f: None,
        u_soi: None,
        t_cool: None,
    };
    let mut plan = vec![];
    for i in 0..11 {
        let n = speed(p, 1000.0 + 300.0 * i as f64);
        for j in 1..=10 {
            let load = 0.1 * j as f64;
            plan.push(StaticPoint {
                base_map: true,
                ..base(format!("B{:02}{:02}", i, j), n, load)
            });
        }
    }
    let points = [
        (1500.0, 0.3),
        (2000.0, 0.6),
        (2250.0, 0.25),
        (2500.0, 0.5),
        (3000.0, 0.4),
        (3500.0, 0.75),
    ];
    let egr_levels: [f64; 4] = if heavy {
        [0.0, 0.08, 0.16, 0.24]
    } else {
        [0.0, 0.1, 0.2, 0.3]
    };
    let rail_levels: [f64; 4] = if heavy {
        [5e7, 8e7, 1.2e8, 1.6e8]
    } else {
        [3e7, 7e7, 1.2e8, 1.7e8]
    };
    let soi_levels: [f64; 4] = if heavy {
        [-15.0, -8.0, 0.0, 6.0]
    } else {
        [-3.0, 0.0, 4.0, 8.0]
    };
    for (k, &(n_ld, load)) in points.iter().enumerate() {
        let n = speed(p, n_ld);
        let op = |tag: &str, i: usize| base(format!("P{}{}{}", k + 1, tag, i), n, load);
        // boost from near ambient (the turbo lag's boost at this fuel) to above the map: set
        // points at 10, 40 and 70 % of the map's boost above ambient, and +0.15, +0.3 bar
        let above_ambient = p.ecu.boost.eval(n, load) - p.gas.p_amb;
        let boost_offsets = [
            -0.9 * above_ambient,
            -0.6 * above_ambient,
            -0.3 * above_ambient,
            0.15e5,
            0.3e5,
        ];
        for (i, d) in boost_offsets.into_iter().enumerate() {
            plan.push(StaticPoint {
                boost_offset: d,
                ..op("boost", i)
            });
        }
        for (i, x) in egr_levels.into_iter().enumerate() {
            plan.push(StaticPoint {
                egr_rate: Some(x),
                ..op("egr", i)
            });
        }
        for (i, r) in rail_levels.into_iter().enumerate() {
            plan.push(StaticPoint {
                p_f: Some(r),
                ..op("rail", i)
            });
        }
        for (i, s) in soi_levels.into_iter().enumerate() {
            plan.push(StaticPoint {
                u_soi: Some(s),
                ..op("soi", i)
            });
        }
        for (i, t) in [298.0, 323.0, 338.0, 353.0].into_iter().enumerate() {
            plan.push(StaticPoint {
                t_cool: Some(t),
                ..op("tint", i)
            });
        }
        for (i, (d, x)) in [
            (-0.2e5, egr_levels[1]),
            (-0.2e5, egr_levels[2]),
            (0.2e5, egr_levels[1]),
            (0.2e5, egr_levels[2]),
        ]
        .into_iter()
        .enumerate()
        {
            plan.push(StaticPoint {
                boost_offset: d,
                egr_rate: Some(x),
                ..op("boost_egr", i)
            });
        }
        for (i, (r, s)) in [
            (rail_levels[0], soi_levels[1]),
            (rail_levels[0], soi_levels[3]),
            (rail_levels[3], soi_levels[1]),
            (rail_levels[3], soi_levels[3]),
        ]
        .into_iter()
        .enumerate()
        {
            plan.push(StaticPoint {
                p_f: Some(r),
                u_soi: Some(s),
                ..op("rail_soi", i)
            });
        }
    }
    plan
}

/// Integral gain of the bench's throttle boost control [1/(Pa s)] and its travel [-].
const THROTTLE_GAIN: f64 = 1.5e-5;
const MAX_THROTTLE_CLOSING: f64 = 0.8;

/// The steady state of one static point under the series ECU with the point's overrides.
pub fn measure_static(p: &EngineParams, pt: &StaticPoint) -> Sample {
    let mut p = p.clone();
    if let Some(t) = pt.t_cool {
        p.intercooler.t_wall = t;
    }
    let h = Settings::default().step;
    let m_fl = p.ecu.full_load.eval(pt.n);
    let m_f = pt.load * m_fl * p.cylinder.cylinders as f64 * pt.n / 120.0;
    let mut ecu = Ecu {
        m_f_cyc: pt.load * m_fl,
        boost_offset: pt.boost_offset,
        egr_rate_set: pt.egr_rate,
        ..Ecu::default()
    };
    let boost_target = p.ecu.boost.eval(pt.n, pt.load) + pt.boost_offset;
    let mut throttle_closing = 0.0;
    let mut command = |ecu: &mut Ecu, s: &Sample| {
        let mut c = ecu.command(&p, s, pt.n, 0.0, 0.0, h);
        // Below the boost the open VTG gives, the bench reaches the boost set point with the
        // intake throttle (Sec. 7.4.2 of the thesis: the throttle "can be used ... to reduce the
        // boost pressure"): integral control [1/(Pa s)], only while the VTG is fully open.
        if c.u_vtg >= 0.999 || throttle_closing > 0.0 {
            throttle_closing = (throttle_closing + THROTTLE_GAIN * (s.p_2 - boost_target) * h)
                .clamp(0.0, MAX_THROTTLE_CLOSING);
        }
        c.u_thr = 1.0 - throttle_closing;
        c.fuel = Fuel::Flow(m_f);
        if let Some(r) = pt.p_f {
            c.p_f_des = r;
        }
        if let Some(u) = pt.u_soi {
            c.u_soi = u;
        }
        c
    };
    let c0 = command(
        &mut ecu,
        &Sample {
            m_ei: 1.0,
            p_2: p.gas.p_amb,
            ..Sample::default()
        },
    );
    let mut engine = Engine::new(p.clone(), Settings::default(), &c0);
    engine.quasi_static_walls = true;
    let mut s = engine.step(&c0);
    for _ in 0..(10.0 / h) as usize {
        let c = command(&mut ecu, &s);
        s = engine.step(&c);
    }
    s
}

/// The static data set of an engine: true values, then the bench's noise.
pub fn static_set(
    p: &EngineParams,
    noise: &NoiseModel,
    seed: u64,
    ctx: &Ctx,
) -> Result<Table, Cancelled> {
    let plan = static_plan(p);
    let geo = EngineGeometry::from_meta(&p.meta());
    let rows: Vec<Vec<f64>> = plan
        .par_iter()
        .map(|pt| {
            ctx.check()?;
            Ok(row(&measure_static(p, pt), &geo))
        })
        .collect::<Result<_, Cancelled>>()?;
    let names = columns();
    let mut cols: Vec<(String, Vec<f64>)> = vec![(
        "base_map".into(),
        plan.iter().map(|pt| pt.base_map as u8 as f64).collect(),
    )];
    for (j, name) in names.iter().enumerate() {
        cols.push((name.to_string(), rows.iter().map(|r| r[j]).collect()));
    }
    let mut table = Table::from_columns(cols);
    table.set_labels(plan.iter().map(|pt| pt.label.clone()).collect());
    Ok(noise.perturb_static(&table, seed))
}

/// One transient of the programme.
#[derive(Debug, Clone, PartialEq)]
pub enum Transient {
    /// Series ECU, load torque from `from` to `to` (fractions of full-load torque) at 1 s.
    Load { n: f64, from: f64, to: f64 },
    /// Open loop from the ECU's steady state at (n, load): one actuator steps at 1 s.
    Actuator {
        n: f64,
        load: f64,
        step: ActuatorStep,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActuatorStep {
    /// SOI by this many deg CA.
    Soi(f64),
    /// Rail pressure set point by this many Pa.
    Rail(f64),
    /// VTG position by this much.
    Vtg(f64),
    /// EGR valve from closed to this position (closed during the first second).
    Egr(f64),
}

/// The transient programme of an engine, with data set names.
pub fn transient_plan(p: &EngineParams) -> Vec<(String, Transient)> {
    let low = if is_heavy(p) { 0.4 } else { 0.2 };
    let (n1, n2, n3) = (speed(p, 2250.0), speed(p, 2750.0), speed(p, 2000.0));
    let pct = |x: f64| (100.0 * x).round();
    vec![
        (
            format!("load step {}-80 % at {n1} rpm", pct(low)),
            Transient::Load {
                n: n1,
                from: low,
                to: 0.8,
            },
        ),
        (
            format!("load step {}-80 % at {n2} rpm", pct(low)),
            Transient::Load {
                n: n2,
                from: low,
                to: 0.8,
            },
        ),
        (
            format!("load drop 80-{} % at {n2} rpm", pct(low)),
            Transient::Load {
                n: n2,
                from: 0.8,
                to: low,
            },
        ),
        (
            format!("SOI step at {n3} rpm 60 %"),
            Transient::Actuator {
                n: n3,
                load: 0.6,
                step: ActuatorStep::Soi(5.0),
            },
        ),
        (
            format!("rail step at {n3} rpm 60 %"),
            Transient::Actuator {
                n: n3,
                load: 0.6,
                step: ActuatorStep::Rail(4e7),
            },
        ),
        (
            format!("VTG step at {n3} rpm 60 %"),
            Transient::Actuator {
                n: n3,
                load: 0.6,
                step: ActuatorStep::Vtg(0.2),
            },
        ),
        (
            format!("EGR step at {n3} rpm 60 %"),
            Transient::Actuator {
                n: n3,
                load: 0.6,
                step: ActuatorStep::Egr(0.25),
            },
        ),
    ]
}

/// Length of every transient [s] and its sampling period [s] (100 Hz).
pub const TRANSIENT_SECONDS: f64 = 6.0;
pub const SAMPLE_PERIOD: f64 = 0.01;

/// Full-load torque at speed `n` [N m] (the ECU's full-load fuel under the smoke limiter).
pub fn full_load_torque(p: &EngineParams, n: f64) -> f64 {
    Ecu::steady(p, Settings::default(), n, 3.0 * p.rated_torque)
        .2
        .torque
}

/// Simulates one transient and returns its true samples every [`SAMPLE_PERIOD`].
pub fn run_transient(
    p: &EngineParams,
    tr: &Transient,
    ctx: &Ctx,
) -> Result<Vec<Sample>, Cancelled> {
    let settings = Settings::default();
    let h = settings.step;
    let every = (SAMPLE_PERIOD / h).round() as usize;
    let steps = (TRANSIENT_SECONDS / h).round() as usize;
    let mut out = Vec::with_capacity(steps / every + 1);
    match *tr {
        Transient::Load { n, from, to } => {
            let t_fl = full_load_torque(p, n);
            let (mut engine, mut ecu, mut s) = Ecu::steady(p, settings, n, from * t_fl);
            for k in 0..steps {
                if k % 50 == 0 {
                    ctx.check()?;
                }
                let load = if k as f64 * h < 1.0 { from } else { to };
                let c = ecu.command(p, &s, n, 0.0, load * t_fl, h);
                s = engine.step(&c);
                ecu.observe(p, &s);
                if k % every == 0 {
                    out.push(s);
                }
            }
        }
        Transient::Actuator { n, load, step } => {
            let t_fl = full_load_torque(p, n);
            let (mut engine, mut ecu, s0) = Ecu::steady(p, settings, n, load * t_fl);
            let mut base: Command = ecu.command(p, &s0, n, 0.0, load * t_fl, h);
            base.fuel = Fuel::Flow(s0.m_f);
            base.u_vtg = s0.u_vtg;
            base.u_egr = s0.u_egr;
            let mut before = base;
            if let ActuatorStep::Egr(_) = step {
                before.u_egr = 0.0;
                before.u_vtg = (before.u_vtg - 0.3).max(0.0);
                engine.settle(&before, 6.0);
            }
            let mut after = before;
            match step {
                ActuatorStep::Soi(d) => after.u_soi += d,
                ActuatorStep::Rail(d) => after.p_f_des = (after.p_f_des + d).min(1.8e8),
                ActuatorStep::Vtg(d) => after.u_vtg = (after.u_vtg + d).min(1.0),
                ActuatorStep::Egr(u) => after.u_egr = u,
            }
            for k in 0..steps {
                if k % 50 == 0 {
                    ctx.check()?;
                }
                let s = engine.step(if k as f64 * h < 1.0 { &before } else { &after });
                if k % every == 0 {
                    out.push(s);
                }
            }
        }
    }
    Ok(out)
}

/// One transient data set (true values, then analyser lags and noise), with a `t` column.
pub fn transient_set(
    p: &EngineParams,
    tr: &Transient,
    noise: &NoiseModel,
    seed: u64,
    ctx: &Ctx,
) -> Result<Table, Cancelled> {
    let geo = EngineGeometry::from_meta(&p.meta());
    let samples = run_transient(p, tr, ctx)?;
    let rows: Vec<Vec<f64>> = samples.iter().map(|s| row(s, &geo)).collect();
    let mut cols: Vec<(String, Vec<f64>)> = vec![(
        "t".into(),
        (0..rows.len()).map(|i| i as f64 * SAMPLE_PERIOD).collect(),
    )];
    for (j, name) in columns().iter().enumerate() {
        cols.push((name.to_string(), rows.iter().map(|r| r[j]).collect()));
    }
    Ok(noise.perturb_transient(&Table::from_columns(cols), SAMPLE_PERIOD, seed))
}

/// The `testbench` kind.
pub struct Testbench;

impl Method for Testbench {
    const KIND: &'static str = "testbench";
    const DATASETS: (usize, usize) = (0, 0);
    type Params = TestbenchParams;
    type Result = TestbenchResult;

    fn validate(p: &TestbenchParams) -> Result<(), SpecError> {
        p.validate()
    }

    /// Runs a validated `testbench` job: the measurements as datasets, their summary as result.
    fn run(
        params: &TestbenchParams,
        _inputs: &[DatasetInput],
        seed: u64,
        ctx: &Ctx,
    ) -> Result<Output<TestbenchResult>, JobError> {
        run(params, seed, ctx)
    }
}

fn run(
    params: &TestbenchParams,
    seed: u64,
    ctx: &Ctx,
) -> Result<Output<TestbenchResult>, JobError> {
    let mut datasets = vec![];
    let total =
        params.engines.len() * (params.static_set as usize + 7 * params.transients as usize);
    for (ei, name) in params.engines.iter().enumerate() {
        let p = EngineParams::builtin(name).ok_or_else(|| {
            JobError::Invalid(SpecError::new(
                format!("params.engines[{ei}]"),
                "unknown engine",
            ))
        })?;
        let meta = Some(p.meta());
        if params.static_set {
            ctx.report_now(
                datasets.len() as f64 / total as f64,
                "static",
                format!("{name}: static set"),
                &[],
            );
            let table = static_set(
                &p,
                &params.noise,
                crate::rng::Rng::derive(seed, &[ei as u64, 0]).next_u64(),
                ctx,
            )?;
            datasets.push(NewDataset {
                name: format!("{name} static"),
                kind: DatasetKind::Static,
                meta: meta.clone(),
                table,
            });
        }
        if params.transients {
            let plan = transient_plan(&p);
            let tables: Vec<Table> = plan
                .par_iter()
                .enumerate()
                .map(|(k, (_, tr))| {
                    let s = crate::rng::Rng::derive(seed, &[ei as u64, 1 + k as u64]).next_u64();
                    transient_set(&p, tr, &params.noise, s, ctx)
                })
                .collect::<Result<_, Cancelled>>()?;
            for ((label, _), table) in plan.into_iter().zip(tables) {
                datasets.push(NewDataset {
                    name: format!("{name} {label}"),
                    kind: DatasetKind::Transient,
                    meta: meta.clone(),
                    table,
                });
            }
            ctx.report_now(
                datasets.len() as f64 / total as f64,
                "transients",
                format!("{name}: transients"),
                &[],
            );
        }
    }
    let summary = datasets
        .iter()
        .map(|d| DatasetSummary {
            name: d.name.clone(),
            kind: d.kind,
            rows: d.table.rows(),
            columns: d.table.names().len(),
        })
        .collect();
    Ok(Output {
        result: TestbenchResult { datasets: summary },
        datasets,
    })
}

#[cfg(test)]
mod tests;
