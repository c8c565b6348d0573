//! The `vsensor` job: parameters, checks, run and result.

use serde::{Deserialize, Serialize};

use super::charge::{self, Charge, ChargeParams, Signals};
use super::filter::SlopeFilter;
use crate::combustion::charge::Y_O2_AIR;
use crate::combustion::smoke;
use crate::emission_model::{Prediction, RawEmissionModel, RawEmissionModelSpec};
use crate::meta::{DatasetKind, EngineMeta};
use crate::method::{self, DatasetInfo, DatasetInput, JobError, Method};
use crate::mvem::EngineParams;
use crate::progress::Ctx;
use crate::qss::Output;
use crate::spec::{SpecError, in_range};
use crate::table::Table;

/// The ECU signals the charge estimate reads (thesis 6.1): time, speed, fuel, intake mass flow
/// sensor, manifold pressures and temperatures, air/fuel ratio.
pub const SIGNALS: [&str; 9] = [
    "t", "n_e", "m_f", "m_ia", "p_2", "p_3", "temp_2", "temp_3", "lambda",
];

/// The charge columns the estimate provides (replacing measured ones): the EGR flow and the
/// composition at intake valve closing (x_air = 1 - x_bg, x_o2 = Y_O2,air x_air, masses = m_e x).
pub const ESTIMATED: [&str; 8] = [
    "m_egr", "m_e", "x_bg", "x_air", "m_air", "m_bg", "x_o2", "m_o2",
];

/// The combustion columns a combustion model provides (replacing measured ones):
/// `phi_b50`, `phi_b90` (6.5), (6.8), and with both `dphi_b50_b90` = phi_b90 - phi_b50.
pub const COMBUSTION: [&str; 3] = ["phi_b50", "phi_b90", "dphi_b50_b90"];

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FilterParams {
    /// Window of the pressure-derivative filter [s], 0.02..=2 (default 0.1): the lag bound of an
    /// EGR step (see [`SlopeFilter`]).
    #[serde(default = "default_window")]
    #[schemars(range(min = 0.02, max = 2.0))]
    pub window_s: f64,
}

fn default_window() -> f64 {
    0.1
}

impl Default for FilterParams {
    fn default() -> Self {
        FilterParams {
            window_s: default_window(),
        }
    }
}

/// Parameters of a `vsensor` job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct VsensorParams {
    /// The raw emission model (the server resolves a model id to its spec).
    #[schemars(schema_with = "crate::schema::model")]
    pub model: RawEmissionModelSpec,
    /// The combustion model (thesis 6.2; a model with a `phi_b50` and / or `phi_b90` output;
    /// the server resolves a model id). When given, phi_B50 / phi_B90 are estimated on every
    /// sample from the estimated charge and replace the measured columns; when absent, the
    /// measured combustion columns are used.
    #[serde(default)]
    #[schemars(schema_with = "crate::schema::optional_model")]
    pub combustion_model: Option<RawEmissionModelSpec>,
    /// Gas-path constants of a built-in engine (`light_duty`, `heavy_duty`)...
    #[serde(default)]
    pub engine: Option<String>,
    /// ... or given inline; exactly one of the two.
    #[serde(default)]
    pub charge: Option<ChargeParams>,
    /// The pressure-derivative filter of the charge estimate.
    #[serde(default)]
    pub filter: FilterParams,
    /// Rate of the returned time series [Hz], 0 < rate <= 1000 (default 10); the error
    /// figures use every sample.
    #[serde(default = "default_rate")]
    #[schemars(range(max = 1000.0), extend("exclusiveMinimum" = 0))]
    pub output_rate_hz: f64,
    /// Run the models on a dataset of another engine than the ones they were made for
    /// (default false: the server refuses such a job at `params.model`, naming both engines;
    /// the method itself does not read it).
    #[serde(default)]
    pub allow_engine_mismatch: bool,
}

fn default_rate() -> f64 {
    10.0
}

fn prefixed(mut e: SpecError) -> SpecError {
    e.field = format!("params.{}", e.field);
    e
}

/// The burn positions a combustion model estimates.
const BURN_POSITIONS: [Output; 2] = [Output::PhiB50, Output::PhiB90];

impl VsensorParams {
    /// The compiled combustion model, if any. Refused (field `params.combustion_model...`): a
    /// spec that does not compile, or one without a `phi_b50` or `phi_b90` output.
    pub fn combustion(&self) -> Result<Option<RawEmissionModel>, SpecError> {
        let Some(spec) = &self.combustion_model else {
            return Ok(None);
        };
        let m = RawEmissionModel::new(spec.clone()).map_err(|mut e| {
            let rest = e.field.strip_prefix("model").unwrap_or(&e.field);
            e.field = format!("params.combustion_model{rest}");
            e
        })?;
        if !m.outputs().iter().any(|o| BURN_POSITIONS.contains(o)) {
            return Err(SpecError::new(
                "params.combustion_model",
                "a combustion model needs a phi_b50 or phi_b90 output",
            ));
        }
        Ok(Some(m))
    }

    pub fn validate(&self) -> Result<(), SpecError> {
        RawEmissionModel::new(self.model.clone()).map_err(prefixed)?;
        self.combustion()?;
        self.charge_params()?;
        if let Some(c) = &self.charge {
            let positive = [
                (c.kappa_vol, "kappa_vol"),
                (c.intake_volume, "intake_volume"),
                (c.r_air, "r_air"),
                (c.r_exh, "r_exh"),
            ];
            for (v, f) in positive {
                if !(v.is_finite() && v > 0.0) {
                    return Err(SpecError::new(
                        format!("params.charge.{f}"),
                        format!("must be positive, got {v}"),
                    ));
                }
            }
            if c.delays_deg
                .iter()
                .any(|d| !(d.is_finite() && (0.0..=720.0).contains(d)))
            {
                return Err(SpecError::new(
                    "params.charge.delays_deg",
                    "delays must be 0..=720 deg CA",
                ));
            }
        }
        in_range(self.filter.window_s, 0.02, 2.0, "params.filter.window_s")?;
        if !(self.output_rate_hz.is_finite()
            && self.output_rate_hz > 0.0
            && self.output_rate_hz <= 1000.0)
        {
            return Err(SpecError::new(
                "params.output_rate_hz",
                "must be in (0, 1000] Hz",
            ));
        }
        Ok(())
    }

    /// The gas-path constants: of the named engine or inline.
    pub fn charge_params(&self) -> Result<ChargeParams, SpecError> {
        match (&self.engine, &self.charge) {
            (Some(_), Some(_)) => Err(SpecError::new(
                "params.charge",
                "give either `engine` or `charge`, not both",
            )),
            (None, None) => Err(SpecError::new(
                "params.engine",
                "the charge estimate needs gas-path constants: name a built-in `engine` or give `charge`",
            )),
            (None, Some(c)) => Ok(c.clone()),
            (Some(name), None) => match name.as_str() {
                "light_duty" => Ok(ChargeParams::of_engine(&EngineParams::light_duty())),
                "heavy_duty" => Ok(ChargeParams::of_engine(&EngineParams::heavy_duty())),
                _ => Err(SpecError::new(
                    "params.engine",
                    format!(
                        "unknown engine `{name}`; the built-in engines are light_duty and heavy_duty"
                    ),
                )),
            },
        }
    }

    /// The columns a transient must have: [`SIGNALS`] and the models' inputs not estimated
    /// (the charge always; for the emission model also the combustion columns the combustion
    /// model provides, which itself runs before them and so cannot use them).
    fn required(
        &self,
        model: &RawEmissionModel,
        combustion: Option<&RawEmissionModel>,
    ) -> Vec<String> {
        let provided = combustion.map_or(vec![], |c| provided_columns(&c.outputs()));
        let mut cols: Vec<String> = SIGNALS.iter().map(|s| s.to_string()).collect();
        let needed = combustion
            .map_or(vec![], |c| c.required_columns())
            .into_iter()
            .map(|c| (c, false))
            .chain(model.required_columns().into_iter().map(|c| (c, true)));
        for (c, by_emissions) in needed {
            let given = ESTIMATED.contains(&c.as_str()) || (by_emissions && provided.contains(&c));
            if !given && !cols.contains(&c) {
                cols.push(c);
            }
        }
        cols
    }

    pub fn check_inputs(&self, datasets: &[DatasetInfo]) -> Result<(), SpecError> {
        let d = datasets
            .first()
            .ok_or_else(|| SpecError::new("datasets", "a vsensor job takes one dataset"))?;
        let model = RawEmissionModel::new(self.model.clone()).map_err(prefixed)?;
        let combustion = self.combustion()?;
        check_dataset(
            &d.id,
            d.kind,
            d.meta.is_some(),
            |c| d.columns.iter().any(|n| n == c),
            &self.required(&model, combustion.as_ref()),
        )
    }
}

/// The [`COMBUSTION`] columns a combustion model with these outputs provides.
fn provided_columns(outputs: &[Output]) -> Vec<String> {
    let mut cols: Vec<String> = BURN_POSITIONS
        .iter()
        .filter(|o| outputs.contains(o))
        .map(|o| o.column().to_string())
        .collect();
    if cols.len() == 2 {
        cols.push(COMBUSTION[2].to_string());
    }
    cols
}

fn check_dataset(
    id: &str,
    kind: DatasetKind,
    has_meta: bool,
    has: impl Fn(&str) -> bool,
    required: &[String],
) -> Result<(), SpecError> {
    if kind != DatasetKind::Transient {
        return Err(SpecError::new(
            "datasets[0]",
            format!(
                "vsensor takes a transient dataset; {id} is {}",
                kind.as_str()
            ),
        ));
    }
    if !has_meta {
        return Err(SpecError::new(
            "datasets[0]",
            format!(
                "dataset {id} has no engine metadata; the charge estimate and the model need it"
            ),
        ));
    }
    match required.iter().find(|c| !has(c)) {
        Some(c) => Err(SpecError::missing_column("datasets[0]", id, c)),
        None => Ok(()),
    }
}

/// Error figures of an estimate against the measured signal, over every sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ErrorFigures {
    pub rmse: f64,
    /// 1 - SSE / SST.
    pub r2: f64,
    /// Trapezoidal integrals over the transient [signal unit x s].
    pub integral_measured: f64,
    pub integral_estimated: f64,
    /// (estimated - measured) / |measured| of the integrals.
    pub integral_relative_error: f64,
}

impl ErrorFigures {
    pub fn of(estimate: &[f64], measured: &[f64], t: &[f64]) -> Self {
        let n = measured.len() as f64;
        let mean = measured.iter().sum::<f64>() / n;
        let sse: f64 = estimate
            .iter()
            .zip(measured)
            .map(|(e, m)| (e - m) * (e - m))
            .sum();
        let sst: f64 = measured.iter().map(|m| (m - mean) * (m - mean)).sum();
        let (im, ie) = (integral(measured, t), integral(estimate, t));
        ErrorFigures {
            rmse: (sse / n).sqrt(),
            r2: if sst > 0.0 { 1.0 - sse / sst } else { f64::NAN },
            integral_measured: im,
            integral_estimated: ie,
            integral_relative_error: (ie - im) / im.abs(),
        }
    }
}

fn integral(x: &[f64], t: &[f64]) -> f64 {
    crate::ad::trapezoid(&t[..x.len()], |k| x[k])
}

/// One signal: the estimate, and where available the measured and the quasi-static series
/// (decimated) with error figures (all samples).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Signal {
    pub name: String,
    pub unit: String,
    pub estimated: Vec<f64>,
    pub measured: Option<Vec<f64>>,
    pub quasi_static: Option<Vec<f64>>,
    pub error: Option<ErrorFigures>,
    pub quasi_static_error: Option<ErrorFigures>,
}

/// Result of a `vsensor` job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct VsensorResult {
    /// Samples of the input, its sample period [s], and every how many samples the series keep.
    pub rows: usize,
    pub sample_period: f64,
    pub decimation: usize,
    /// Time [s] of the kept samples.
    pub t: Vec<f64>,
    /// Charge (`m_egr` kg/s, `x_bg` -, `m_e` kg/cyl/cycle, `x_2` -; measured series and errors
    /// where the dataset has the column), with a combustion model its burn positions
    /// (`phi_b50`, `phi_b90` deg CA aTDC, with the quasi-static u_soi + Delta phi_0), and the
    /// outputs the emission model has (`nox` kg/s, `pm` FSN), with the quasi-static estimate;
    /// with PM also `pm_mass` [kg/s], the FSN converted to a soot mass flow ([`pm_mass_flow`]),
    /// whose integral is the transient's PM mass.
    /// Without a combustion model the measured combustion columns are used.
    pub signals: Vec<Signal>,
}

/// PM mass flow [kg/s] from the FSN and the exhaust mass flow [kg/s] (intake air sensor plus
/// fuel): the AVL 415 soot concentration over the exhaust volume at standard conditions
/// ([`smoke::pm_mass_flow`]). The PM of a transient is this integrated over time.
pub(crate) fn pm_mass_flow(fsn: &[f64], exhaust: &[f64]) -> Vec<f64> {
    fsn.iter()
        .zip(exhaust)
        .map(|(&f, &m)| smoke::pm_mass_flow(f, smoke::exhaust_volume_flow_std(m.max(0.0))))
        .collect()
}

/// The sample period of a time column: its median step; refuses non-increasing time.
fn sample_period(t: &[f64]) -> Result<f64, JobError> {
    if t.len() < 3 {
        return Err(JobError::Invalid(SpecError::new(
            "datasets[0]",
            "a transient needs at least 3 samples",
        )));
    }
    let mut steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    if let Some(k) = steps.iter().position(|&d| d.is_nan() || d <= 0.0) {
        return Err(JobError::Invalid(SpecError::new(
            "datasets[0]",
            format!("column `t` does not increase at row {}", k + 2),
        )));
    }
    steps.sort_by(f64::total_cmp);
    Ok(steps[steps.len() / 2])
}

/// The table with these columns replaced (or added).
fn replaced(table: &Table, columns: Vec<(&str, Vec<f64>)>) -> Table {
    let mut out = Table::with_rows(table.rows());
    for (name, col) in table.columns() {
        if !columns.iter().any(|(n, _)| *n == name) {
            out.push(name, col.to_vec());
        }
    }
    for (name, col) in columns {
        out.push(name, col);
    }
    out
}

/// The transient with its charge columns replaced by the estimates.
pub(crate) fn with_estimates(table: &Table, c: &Charge) -> Table {
    let x_air: Vec<f64> = c.x_bg.iter().map(|x| 1.0 - x).collect();
    let m_air: Vec<f64> = c.m_e.iter().zip(&x_air).map(|(m, x)| m * x).collect();
    let m_bg: Vec<f64> = c.m_e.iter().zip(&c.x_bg).map(|(m, x)| m * x).collect();
    let x_o2: Vec<f64> = x_air.iter().map(|x| Y_O2_AIR * x).collect();
    let m_o2: Vec<f64> = c.m_e.iter().zip(&x_o2).map(|(m, x)| m * x).collect();
    replaced(
        table,
        vec![
            ("m_egr", c.m_egr.clone()),
            ("m_e", c.m_e.clone()),
            ("x_bg", c.x_bg.clone()),
            ("x_air", x_air),
            ("m_air", m_air),
            ("m_bg", m_bg),
            ("x_o2", x_o2),
            ("m_o2", m_o2),
        ],
    )
}

/// The transient with the burn positions the combustion model estimates in place of the
/// measured ones ([`COMBUSTION`]).
fn with_combustion(table: &Table, p: &Prediction) -> Table {
    let mut cols: Vec<(&str, Vec<f64>)> = BURN_POSITIONS
        .iter()
        .filter_map(|&o| p.output(o).map(|x| (o.column(), x.estimate.clone())))
        .collect();
    if let (Some(b50), Some(b90)) = (&p.phi_b50, &p.phi_b90) {
        let d = b90
            .estimate
            .iter()
            .zip(&b50.estimate)
            .map(|(a, b)| a - b)
            .collect();
        cols.push((COMBUSTION[2], d));
    }
    replaced(table, cols)
}

/// The `vsensor` kind.
pub struct Vsensor;

impl Method for Vsensor {
    const KIND: &'static str = "vsensor";
    const DATASETS: (usize, usize) = (1, 1);
    const INPUT_KINDS: Option<&'static [DatasetKind]> = Some(&[DatasetKind::Transient]);
    type Params = VsensorParams;
    type Result = VsensorResult;

    fn validate(p: &VsensorParams) -> Result<(), SpecError> {
        p.validate()
    }

    fn check_inputs(p: &VsensorParams, datasets: &[DatasetInfo]) -> Result<(), SpecError> {
        p.check_inputs(datasets)
    }

    /// Estimates charge and emissions on every sample of one transient (see the module doc);
    /// the seed is unused.
    fn run(
        p: &VsensorParams,
        inputs: &[DatasetInput],
        _seed: u64,
        ctx: &Ctx,
    ) -> Result<method::Output<VsensorResult>, JobError> {
        run(p, method::single::<Vsensor>(inputs)?, ctx)
    }
}

fn run(
    p: &VsensorParams,
    input: &DatasetInput,
    ctx: &Ctx,
) -> Result<method::Output<VsensorResult>, JobError> {
    let model = RawEmissionModel::new(p.model.clone()).map_err(prefixed)?;
    let combustion_model = p.combustion()?;
    let table = input.table.as_ref();
    check_dataset(
        &input.id,
        input.kind,
        input.meta.is_some(),
        |c| table.has(c),
        &p.required(&model, combustion_model.as_ref()),
    )?;
    let meta: &EngineMeta = input.meta.as_ref().expect("checked");
    let col = |c: &str| table.column(c).expect("checked");
    let t = col("t");
    let dt = sample_period(t)?;
    ctx.report_now(0.0, "charge", format!("{} samples", table.rows()), &[]);
    let filter = SlopeFilter::of_duration(p.filter.window_s, dt);
    let signals = Signals {
        n_e: col("n_e"),
        m_hfm: col("m_ia"),
        p_2: col("p_2"),
        temp_2: col("temp_2"),
        p_3: col("p_3"),
        temp_3: col("temp_3"),
        lambda: col("lambda"),
    };
    let charge = charge::estimate(&signals, &p.charge_params()?, meta, filter, dt);
    ctx.check()?;
    let mut estimated = with_estimates(table, &charge);
    let combustion = match &combustion_model {
        Some(m) => {
            ctx.report_now(0.3, "combustion", "evaluating the combustion model", &[]);
            let c = m.predict(&estimated, meta)?;
            estimated = with_combustion(&estimated, &c);
            ctx.check()?;
            Some(c)
        }
        None => None,
    };
    ctx.report_now(0.4, "emissions", "evaluating the raw emission model", &[]);
    let prediction: Prediction = model.predict(&estimated, meta)?;
    ctx.check()?;
    let decimation = ((1.0 / (p.output_rate_hz * dt)).round() as usize).max(1);
    let keep = |x: &[f64]| x.iter().step_by(decimation).copied().collect::<Vec<f64>>();
    let signal_of =
        |name: &str, unit: &str, est: &[f64], qs: Option<&[f64]>, measured: Option<&[f64]>| {
            Signal {
                name: name.into(),
                unit: unit.into(),
                estimated: keep(est),
                measured: measured.map(keep),
                quasi_static: qs.map(keep),
                error: measured.map(|m| ErrorFigures::of(est, m, t)),
                quasi_static_error: measured.zip(qs).map(|(m, q)| ErrorFigures::of(q, m, t)),
            }
        };
    let signal = |name: &str, unit: &str, est: &[f64], qs: Option<&[f64]>| {
        signal_of(name, unit, est, qs, table.column(name))
    };
    let mut out = vec![
        signal("m_egr", "kg/s", &charge.m_egr, None),
        signal("x_bg", "-", &charge.x_bg, None),
        signal("m_e", "kg", &charge.m_e, None),
        signal("x_2", "-", &charge.x_2, None),
    ];
    let burn = BURN_POSITIONS
        .iter()
        .filter_map(|&o| Some((o, combustion.as_ref()?.output(o)?, "deg CA")));
    let emissions = [(Output::Nox, "kg/s"), (Output::Pm, "FSN")]
        .into_iter()
        .filter_map(|(o, unit)| Some((o, prediction.output(o)?, unit)));
    for (o, x, unit) in burn.chain(emissions) {
        out.push(signal(o.column(), unit, &x.estimate, Some(&x.quasi_static)));
    }
    if let Some(pm) = &prediction.pm {
        let exhaust: Vec<f64> = col("m_ia")
            .iter()
            .zip(col("m_f"))
            .map(|(a, f)| a + f)
            .collect();
        let mass = |fsn: &[f64]| pm_mass_flow(fsn, &exhaust);
        let measured = table.column("pm").map(mass);
        out.push(signal_of(
            "pm_mass",
            "kg/s",
            &mass(&pm.estimate),
            Some(&mass(&pm.quasi_static)),
            measured.as_deref(),
        ));
    }
    ctx.report_now(1.0, "done", format!("{} signals", out.len()), &[]);
    Ok(method::Output::new(VsensorResult {
        rows: table.rows(),
        sample_period: dt,
        decimation,
        t: keep(t),
        signals: out,
    }))
}
