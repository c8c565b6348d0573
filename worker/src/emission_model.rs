//! Extended quasi-static models (thesis 5.2, 5.5, 6.2): base maps over (c_m, p_mf) from a `qss`
//! run plus correction formulas from `sr` runs, evaluated on any dataset with the needed columns.
//! One spec type carries any of four named outputs ([`Output`]): the raw emission model's NOx
//! and PM, and the combustion model's burn positions phi_B50 and phi_B90 (6.5)-(6.10).
//!
//! Per row: the operating point c_m (5.1), p_mf (5.2); for every process variable u a formula
//! uses, its base value u_0 (5.7) and correction factor gamma_u = u / u_0 (5.6), with crank-angle
//! positions shifted by +20 deg exactly as `qss` does ([`qss::shift_of`]); the formula's
//! gamma_y; then mu_nox = gamma_nox mu_nox0 and the NOx mass flow mu_nox m_f (5.8), the FSN
//! mu_pm = (mu_pm0 + 1) gamma_pm - 1 (5.13), and phi_B50 = u_soi + gamma Delta phi_B50,0 (6.5),
//! (6.6) (phi_B90 alike, (6.8), (6.9)). The quasi-static estimate (gamma = 1, the base maps
//! alone) comes with every prediction for comparison.

use std::collections::BTreeMap;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::meta::EngineMeta;
use crate::qss::{
    BaseMap, BaseMapMesh, Location, Output, QssResult, correction_factor, operating_point, shift_of,
};
use crate::spec::SpecError;
use crate::sr::eval::{Data, Evaluator};
use crate::sr::expr::Expr;
use crate::sr::{SrResult, format};
use crate::table::Table;

pub mod validity;

use validity::{
    CheckedInput, FormulaQuality, ModelValidity, OutputValidity, Region, SampleValidity,
};

/// Formula variables with their training ranges [min, max].
pub type InputRanges = Vec<(String, [f64; 2])>;

/// Parameter slots a stored formula may name (k1..k18, as [`crate::sr::predict`] accepts).
const MAX_K: usize = crate::sr::params::MAX_PARAMS + 2;

/// One correction formula: an `sr` structure with one dataset's (engine's) parameters.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CorrectionFormula {
    /// The formula in the `sr` text syntax (`SrResult::formula.text`).
    pub formula: String,
    /// The variable names the formula is parsed over (the `sr` job's `inputs`): `gamma_<u>`
    /// correction factors of the qss derived data, or `c_m` / `p_mf` (the operating point, as
    /// (6.7) allows). Only the ones the formula uses must be computable.
    pub inputs: Vec<String>,
    /// `k1` -> value, for one dataset.
    pub parameters: BTreeMap<String, f64>,
    /// Each input's training range [min, max] (the sr dataset's `validity_box`: its training
    /// and validation rows). Empty in specs stored before ranges were recorded, and for
    /// hand-made formulas: then no input is flagged or kept inside.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub validity_box: BTreeMap<String, [f64; 2]>,
    /// The fit quality on the sr job's rows (absent in specs stored before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quality: Option<FormulaQuality>,
}

impl CorrectionFormula {
    /// The best formula of an `sr` result with the parameters of its `dataset`-th dataset.
    /// Refused: a dataset index out of range, and formulas with lagged inputs (a static model).
    pub fn from_sr(result: &SrResult, dataset: usize) -> Result<Self, SpecError> {
        let fit = result.datasets.get(dataset).ok_or_else(|| {
            SpecError::new(
                "dataset",
                format!(
                    "the sr result has {} dataset(s), not {}",
                    result.datasets.len(),
                    dataset + 1
                ),
            )
        })?;
        if !result.settings.lags.is_empty() {
            return Err(SpecError::new(
                "lags",
                "a raw emission model uses static correction formulas; this sr run used lagged inputs",
            ));
        }
        Ok(CorrectionFormula {
            formula: result.formula.text.clone(),
            inputs: result.settings.inputs.clone(),
            parameters: fit.parameters.clone(),
            validity_box: fit.validity_box.clone(),
            quality: Some(FormulaQuality {
                target: result.settings.target.clone(),
                dataset_id: fit.dataset_id.clone(),
                dataset_name: fit.name.clone(),
                engine: None,
                train: (&fit.train).into(),
                validation: fit.validation.as_ref().map(Into::into),
                test: fit.test.as_ref().map(Into::into),
            }),
        })
    }
}

/// The base map of one process variable u: its values at the base-map points (shift included).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StoredMap {
    /// The source column (e.g. `p_2`, `u_soi`).
    pub column: String,
    pub values: Vec<f64>,
}

/// One output: the base map of its scaled value (mu_nox [kg/kg], FSN, or the burn duration
/// from the start of injection [deg CA]) at the base-map points and its correction formula.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    pub base_values: Vec<f64>,
    pub correction: CorrectionFormula,
}

/// Everything a raw emission model (or a combustion model, or both in one) needs, as the server
/// stores it (JSON) and as the `vsensor` and `optimize` jobs take it inline. Stored specs from
/// before the combustion outputs read unchanged (the new fields default to absent).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawEmissionModelSpec {
    /// Base-map operating points (c_m [m/s], p_mf [Pa]) and their triangulation (`QssResult`).
    pub points: Vec<[f64; 2]>,
    pub triangles: Vec<[usize; 3]>,
    /// Base maps of the process variables the formulas use.
    #[serde(default)]
    pub maps: Vec<StoredMap>,
    #[serde(default)]
    pub nox: Option<OutputSpec>,
    #[serde(default)]
    pub pm: Option<OutputSpec>,
    /// Combustion centre (6.5)-(6.7): the map of Delta phi_B50 = phi_B50 - u_soi.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phi_b50: Option<OutputSpec>,
    /// Location of 90 % burnt (6.8)-(6.10): the map of Delta phi_B90 = phi_B90 - u_soi.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phi_b90: Option<OutputSpec>,
}

impl RawEmissionModelSpec {
    /// A raw emission model from a `qss` result and the NOx / PM formulas (each
    /// `CorrectionFormula::from_sr`); see [`Self::from_qss_outputs`].
    pub fn from_qss(
        qss: &QssResult,
        nox: Option<CorrectionFormula>,
        pm: Option<CorrectionFormula>,
    ) -> Result<Self, SpecError> {
        let outputs: Vec<(Output, CorrectionFormula)> = [(Output::Nox, nox), (Output::Pm, pm)]
            .into_iter()
            .filter_map(|(o, f)| f.map(|f| (o, f)))
            .collect();
        Self::from_qss_outputs(qss, outputs)
    }

    /// A model of any outputs from a `qss` result, one formula per output. Keeps only the base
    /// maps the formulas use. Refused (field: the output's name): an output listed twice, or an
    /// output or formula input without a base map in the qss result.
    pub fn from_qss_outputs(
        qss: &QssResult,
        outputs: Vec<(Output, CorrectionFormula)>,
    ) -> Result<Self, SpecError> {
        let map_of = |column: &str, field: &str| {
            qss.maps
                .iter()
                .find(|m| m.column == column)
                .map(|m| m.values.clone())
                .ok_or_else(|| {
                    SpecError::new(
                        field,
                        format!("the qss result has no base map of `{column}`"),
                    )
                })
        };
        let mut spec = RawEmissionModelSpec {
            points: qss.points.clone(),
            triangles: qss.triangles.clone(),
            ..Default::default()
        };
        for (o, f) in outputs {
            let field = o.column();
            if spec.output(o).is_some() {
                return Err(SpecError::new(field, "the output is given twice"));
            }
            let expr = parse(&f, field)?;
            for v in expr.vars_used() {
                if let Input::Gamma(u) = Input::of(&f.inputs[v as usize])
                    && !spec.maps.iter().any(|m| m.column == u)
                {
                    let values = map_of(u, field)?;
                    spec.maps.push(StoredMap {
                        column: u.to_string(),
                        values,
                    });
                }
            }
            *spec.output_mut(o) = Some(OutputSpec {
                base_values: map_of(o.map_name(), field)?,
                correction: f,
            });
        }
        Ok(spec)
    }

    /// The spec of one output, if the model has it.
    pub fn output(&self, o: Output) -> Option<&OutputSpec> {
        match o {
            Output::Nox => self.nox.as_ref(),
            Output::Pm => self.pm.as_ref(),
            Output::PhiB50 => self.phi_b50.as_ref(),
            Output::PhiB90 => self.phi_b90.as_ref(),
        }
    }

    pub fn output_mut(&mut self, o: Output) -> &mut Option<OutputSpec> {
        match o {
            Output::Nox => &mut self.nox,
            Output::Pm => &mut self.pm,
            Output::PhiB50 => &mut self.phi_b50,
            Output::PhiB90 => &mut self.phi_b90,
        }
    }

    /// The outputs the model has, in [`Output::ALL`] order.
    pub fn outputs(&self) -> Vec<Output> {
        Output::ALL
            .into_iter()
            .filter(|&o| self.output(o).is_some())
            .collect()
    }
}

/// What a formula variable stands for.
enum Input<'a> {
    PistonSpeed,
    FuelPressure,
    /// `gamma_<u>`: the correction factor of column u.
    Gamma(&'a str),
    Unknown,
}

impl<'a> Input<'a> {
    fn of(name: &'a str) -> Self {
        match name {
            "c_m" => Input::PistonSpeed,
            "p_mf" => Input::FuelPressure,
            _ => name
                .strip_prefix("gamma_")
                .map_or(Input::Unknown, Input::Gamma),
        }
    }
}

fn parse(f: &CorrectionFormula, field: &str) -> Result<Expr, SpecError> {
    format::parse(&f.formula, &f.inputs, MAX_K)
        .map_err(|e| SpecError::new(format!("{field}.correction.formula"), e.to_string()))
}

/// A checked, ready-to-evaluate raw emission model.
#[derive(Debug, Clone)]
pub struct RawEmissionModel {
    spec: RawEmissionModelSpec,
    mesh: Arc<BaseMapMesh>,
    outputs: Vec<CompiledOutput>,
    /// Evaluate each formula with its inputs saturated at their training ranges
    /// ([`Self::saturating`]).
    saturate: bool,
}

#[derive(Debug, Clone)]
struct CompiledOutput {
    output: Output,
    base: BaseMap,
    expr: Expr,
    /// Per formula variable: its name (unused ones are never evaluated).
    inputs: Vec<String>,
    /// Per formula variable: its training range, where recorded.
    ranges: Vec<Option<[f64; 2]>>,
    params: Vec<f64>,
}

/// The correction factors one output's formula used, by variable name.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputSeries {
    pub name: String,
    pub values: Vec<f64>,
}

/// The estimate of one output on every row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutputPrediction {
    /// The formula's variables (`gamma_<u>`, `c_m`, `p_mf`) that it uses.
    pub inputs: Vec<InputSeries>,
    /// The formula's correction factor gamma_y.
    pub gamma: Vec<f64>,
    /// The scaled output's base value mu_nox0 [kg/kg] / mu_pm0 [FSN] / Delta phi_0 [deg CA].
    pub mu_0: Vec<f64>,
    /// The estimate: NOx mass flow [kg/s] (5.8), FSN [-] (5.13), or the burn position
    /// [deg CA aTDC] (6.5), (6.8).
    pub estimate: Vec<f64>,
    /// The base maps alone (gamma = 1): mu_nox0 m_f [kg/s], mu_pm0 [FSN], u_soi + Delta phi_0.
    pub quasi_static: Vec<f64>,
    /// Per row: outside the base-map region or a used input's training range, and why
    /// ([`RawEmissionModel::validity`]); the inputs are checked as computed, before any
    /// saturation. Empty in predictions stored before the check existed.
    #[serde(default)]
    pub validity: SampleValidity,
}

/// A raw emission model evaluated on a table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Prediction {
    /// [m/s] (5.1) and [Pa] (5.2).
    pub c_m: Vec<f64>,
    pub p_mf: Vec<f64>,
    pub nox: Option<OutputPrediction>,
    pub pm: Option<OutputPrediction>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub phi_b50: Option<OutputPrediction>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub phi_b90: Option<OutputPrediction>,
}

impl Prediction {
    /// The prediction of one output, if the model has it.
    pub fn output(&self, o: Output) -> Option<&OutputPrediction> {
        match o {
            Output::Nox => self.nox.as_ref(),
            Output::Pm => self.pm.as_ref(),
            Output::PhiB50 => self.phi_b50.as_ref(),
            Output::PhiB90 => self.phi_b90.as_ref(),
        }
    }
}

impl RawEmissionModel {
    /// Checks and compiles a spec; errors name the field under `model`.
    pub fn new(spec: RawEmissionModelSpec) -> Result<Self, SpecError> {
        let mesh = BaseMapMesh::from_stored(spec.points.clone(), &spec.triangles)
            .map_err(|e| SpecError::new("model.triangles", e.to_string()))?;
        let mesh = Arc::new(mesh);
        let mut outputs = Vec::new();
        for o in Output::ALL {
            let Some(out) = spec.output(o) else { continue };
            let field = format!("model.{}", o.column());
            let base = BaseMap::new(mesh.clone(), out.base_values.clone())
                .map_err(|e| SpecError::new(format!("{field}.base_values"), e.to_string()))?;
            let f = &out.correction;
            let expr = parse(f, &field)?;
            for v in expr.vars_used() {
                let name = &f.inputs[v as usize];
                match Input::of(name) {
                    Input::PistonSpeed | Input::FuelPressure => {}
                    Input::Gamma(u) => {
                        let Some(m) = spec.maps.iter().find(|m| m.column == u) else {
                            return Err(SpecError::new(
                                format!("{field}.correction.inputs"),
                                format!(
                                    "`{name}` needs a base map of `{u}`, which the model has not"
                                ),
                            ));
                        };
                        BaseMap::new(mesh.clone(), m.values.clone())
                            .map_err(|e| SpecError::new("model.maps", format!("`{u}`: {e}")))?;
                    }
                    Input::Unknown => {
                        return Err(SpecError::new(
                            format!("{field}.correction.inputs"),
                            format!(
                                "`{name}` is neither a gamma_<u> correction factor nor c_m / p_mf"
                            ),
                        ));
                    }
                }
            }
            let mut params = vec![0.0; MAX_K];
            for k in expr.params_used() {
                let name = format!("k{}", k + 1);
                params[k as usize] = *f.parameters.get(&name).ok_or_else(|| {
                    SpecError::new(
                        format!("{field}.correction.parameters"),
                        format!("no value for {name}"),
                    )
                })?;
            }
            outputs.push(CompiledOutput {
                output: o,
                base,
                expr,
                ranges: f
                    .inputs
                    .iter()
                    .map(|n| f.validity_box.get(n).copied())
                    .collect(),
                inputs: f.inputs.clone(),
                params,
            });
        }
        if outputs.is_empty() {
            return Err(SpecError::new(
                "model",
                "the model has no output (nox, pm, phi_b50 or phi_b90)",
            ));
        }
        Ok(RawEmissionModel {
            spec,
            mesh,
            outputs,
            saturate: false,
        })
    }

    pub fn spec(&self) -> &RawEmissionModelSpec {
        &self.spec
    }

    /// The mesh of the base-map points the model interpolates on.
    pub fn mesh(&self) -> &BaseMapMesh {
        &self.mesh
    }

    /// One output's compiled correction formula: the tree, the variable names it is parsed
    /// over and the parameter values by slot (k1 at 0); `None` if the model lacks the output.
    pub fn correction(&self, o: Output) -> Option<(&Expr, &[String], &[f64])> {
        self.outputs
            .iter()
            .find(|c| c.output == o)
            .map(|c| (&c.expr, &c.inputs[..], &c.params[..]))
    }

    /// The model evaluating each formula with every used input clamped to its training range
    /// (min(max(x, lo), hi)), so that a formula never extrapolates: outside its range it gives
    /// its value at the range's bound (the base maps never extrapolate either,
    /// [`BaseMapMesh::locate`]). The flags still report the inputs as computed.
    pub fn saturating(mut self) -> Self {
        self.saturate = true;
        self
    }

    /// Where the model was fitted: the base-map region, and per output the training range of
    /// each variable its formula uses and the formula's quality figures.
    pub fn validity(&self) -> ModelValidity {
        let outputs = self
            .input_ranges()
            .into_iter()
            .map(|(o, inputs)| {
                let quality = self
                    .spec
                    .output(o)
                    .and_then(|s| s.correction.quality.clone());
                let inputs = inputs.into_iter().collect();
                (o.column().to_string(), OutputValidity { inputs, quality })
            })
            .collect();
        ModelValidity {
            region: Region::of(&self.mesh),
            outputs,
        }
    }

    /// The distance [-] of an operating point (c_m [m/s], p_mf [Pa]) from the base-map region,
    /// in the coordinates normalised by the base-map points' bounding box (0 inside).
    pub fn region_distance(&self, c_m: f64, p_mf: f64) -> f64 {
        let l = self.mesh.locate(c_m, p_mf);
        if l.inside {
            return 0.0;
        }
        let points = self.mesh.points();
        let near = |k: usize| {
            (0..3)
                .map(|j| l.weights[j] * points[l.vertices[j]][k])
                .sum::<f64>()
        };
        let (lo, hi) = self.mesh.bounds();
        let d = |k: usize, x: f64| (x - near(k)) / (hi[k] - lo[k]);
        d(0, c_m).hypot(d(1, p_mf))
    }

    /// Per output (in [`Self::outputs`] order) the used formula variables with their training
    /// ranges, where recorded.
    pub fn input_ranges(&self) -> Vec<(Output, InputRanges)> {
        self.outputs
            .iter()
            .map(|o| {
                let r = o
                    .expr
                    .vars_used()
                    .into_iter()
                    .filter_map(|v| Some((o.inputs[v as usize].clone(), o.ranges[v as usize]?)))
                    .collect();
                (o.output, r)
            })
            .collect()
    }

    /// The outputs the model has, in [`Output::ALL`] order.
    pub fn outputs(&self) -> Vec<Output> {
        self.outputs.iter().map(|o| o.output).collect()
    }

    /// The source columns a table must have: `n_e`, `m_f`, `u_soi` for a burn position, and
    /// every u of a used gamma_u.
    pub fn required_columns(&self) -> Vec<String> {
        let mut cols = vec!["n_e".to_string(), "m_f".to_string()];
        for o in &self.outputs {
            if let Some(c) = o.output.reference()
                && !cols.iter().any(|x| x == c)
            {
                cols.push(c.to_string());
            }
            for v in o.expr.vars_used() {
                if let Input::Gamma(u) = Input::of(&o.inputs[v as usize])
                    && !cols.iter().any(|c| c == u)
                {
                    cols.push(u.to_string());
                }
            }
        }
        cols
    }

    /// Evaluates the model on every row (see the module doc). Refused: a missing column
    /// ([`SpecError::missing_column`], field `datasets[0]`) and a row with n_e <= 0.
    pub fn predict(&self, table: &Table, meta: &EngineMeta) -> Result<Prediction, SpecError> {
        let columns = self.required_columns();
        for c in &columns {
            if !table.has(c) {
                return Err(SpecError::missing_column("datasets[0]", "datasets[0]", c));
            }
        }
        let n_e = table.column("n_e").expect("checked");
        let m_f = table.column("m_f").expect("checked");
        if let Some(r) = n_e.iter().position(|&v| v <= 0.0 || v.is_nan()) {
            return Err(SpecError::new(
                "datasets[0]",
                format!(
                    "row {}: n_e = {}; c_m and p_mf (5.1), (5.2) need a positive speed",
                    r + 1,
                    n_e[r]
                ),
            ));
        }
        let op: Vec<[f64; 2]> = (0..table.rows())
            .map(|r| operating_point(n_e[r], m_f[r], meta))
            .collect();
        let locations: Vec<Location> = op.iter().map(|&[c, p]| self.mesh.locate(c, p)).collect();
        let c_m: Vec<f64> = op.iter().map(|p| p[0]).collect();
        let p_mf: Vec<f64> = op.iter().map(|p| p[1]).collect();
        let mut prediction = Prediction {
            c_m,
            p_mf,
            nox: None,
            pm: None,
            phi_b50: None,
            phi_b90: None,
        };
        for o in &self.outputs {
            let used = o.expr.vars_used();
            let mut inputs = Vec::new();
            let mut cols: Vec<Vec<f64>> = vec![Vec::new(); o.inputs.len()];
            for &v in &used {
                let name = &o.inputs[v as usize];
                let values = match Input::of(name) {
                    Input::PistonSpeed => prediction.c_m.clone(),
                    Input::FuelPressure => prediction.p_mf.clone(),
                    Input::Gamma(u) => self.gamma(u, table, &locations),
                    Input::Unknown => unreachable!("refused in new()"),
                };
                cols[v as usize] = values.clone();
                inputs.push(InputSeries {
                    name: name.clone(),
                    values,
                });
            }
            let inside: Vec<bool> = locations.iter().map(|l| l.inside).collect();
            let checked: Vec<CheckedInput> = used
                .iter()
                .map(|&v| {
                    let i = v as usize;
                    (o.inputs[i].as_str(), &cols[i][..], o.ranges[i])
                })
                .collect();
            let validity = SampleValidity::of(&inside, &checked);
            if self.saturate {
                for &v in &used {
                    if let Some([lo, hi]) = o.ranges[v as usize] {
                        for x in &mut cols[v as usize] {
                            *x = x.clamp(lo, hi);
                        }
                    }
                }
            }
            let zeros = vec![0.0; table.rows()];
            let refs: Vec<&[f64]> = cols
                .iter()
                .map(|c| if c.is_empty() { &zeros[..] } else { &c[..] })
                .collect();
            let data = Data::new(&refs, &zeros);
            let mut gamma = Vec::new();
            Evaluator::new().predict(&o.expr, &data, &o.params, &mut gamma);
            let mu_0: Vec<f64> = locations.iter().map(|l| l.apply(o.base.values())).collect();
            let reference = o
                .output
                .reference()
                .map(|c| table.column(c).expect("checked"));
            let unscale = |mu: f64, r: usize| o.output.unscale(mu, reference.map_or(0.0, |c| c[r]));
            let estimate = (0..table.rows())
                .map(|r| unscale(o.output.from_correction(gamma[r], mu_0[r]), r))
                .collect();
            let quasi_static = (0..table.rows()).map(|r| unscale(mu_0[r], r)).collect();
            let p = OutputPrediction {
                inputs,
                gamma,
                mu_0,
                estimate,
                quasi_static,
                validity,
            };
            match o.output {
                Output::Nox => prediction.nox = Some(p),
                Output::Pm => prediction.pm = Some(p),
                Output::PhiB50 => prediction.phi_b50 = Some(p),
                Output::PhiB90 => prediction.phi_b90 = Some(p),
            }
        }
        Ok(prediction)
    }

    /// gamma_u = (u + shift) / u_0 per row (5.6), the shift and base map as `qss` formed them.
    fn gamma(&self, u: &str, table: &Table, locations: &[Location]) -> Vec<f64> {
        let values = &self
            .spec
            .maps
            .iter()
            .find(|m| m.column == u)
            .expect("checked in new()")
            .values;
        let shift = shift_of(u);
        let column = table.column(u).expect("checked in predict()");
        locations
            .iter()
            .zip(column)
            .map(|(l, &x)| correction_factor(x + shift, l.apply(values)))
            .collect()
    }
}

#[cfg(test)]
pub(crate) mod tests;
