//! The raw emission model (thesis 5.2, 5.5): base maps over (c_m, p_mf) from a `qss` run plus
//! correction formulas for NOx and PM from `sr` runs, evaluated on any dataset with the needed
//! columns.
//!
//! Per row: the operating point c_m (5.1), p_mf (5.2); for every process variable u a formula
//! uses, its base value u_0 (5.7) and correction factor gamma_u = u / u_0 (5.6), with crank-angle
//! positions shifted by +20 deg exactly as `qss` does ([`qss::shift_of`]); the formula's
//! gamma_nox / gamma_pm; then mu_nox = gamma_nox mu_nox0 and the NOx mass flow mu_nox m_f (5.8),
//! and the FSN mu_pm = (mu_pm0 + 1) gamma_pm - 1 (5.13). The quasi-static estimate (gamma = 1,
//! the base maps alone) comes with every prediction for comparison.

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

/// Parameter slots a stored formula may name (k1..k18, as [`crate::sr::predict`] accepts).
const MAX_K: usize = crate::sr::params::MAX_PARAMS + 2;

/// One correction formula: an `sr` structure with one dataset's (engine's) parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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

/// One emission output: the base map of its scaled value (mu_nox [kg/kg] or FSN) at the
/// base-map points and its correction formula.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    pub base_values: Vec<f64>,
    pub correction: CorrectionFormula,
}

/// Everything a raw emission model needs, as the server stores it (JSON) and as the `vsensor`
/// and `optimize` jobs take it inline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
}

impl RawEmissionModelSpec {
    /// A model from a `qss` result and the NOx / PM formulas (each `CorrectionFormula::from_sr`).
    /// Keeps only the base maps the formulas use. Refused (field `nox` / `pm`): an output or a
    /// formula input without a base map in the qss result.
    pub fn from_qss(
        qss: &QssResult,
        nox: Option<CorrectionFormula>,
        pm: Option<CorrectionFormula>,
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
        let mut maps: Vec<StoredMap> = Vec::new();
        let mut output =
            |o: Output, f: Option<CorrectionFormula>| -> Result<Option<OutputSpec>, SpecError> {
                let Some(f) = f else { return Ok(None) };
                let field = o.column();
                let expr = parse(&f, field)?;
                for v in expr.vars_used() {
                    if let Input::Gamma(u) = Input::of(&f.inputs[v as usize])
                        && !maps.iter().any(|m| m.column == u)
                    {
                        let values = map_of(u, field)?;
                        maps.push(StoredMap {
                            column: u.to_string(),
                            values,
                        });
                    }
                }
                Ok(Some(OutputSpec {
                    base_values: map_of(o.column(), field)?,
                    correction: f,
                }))
            };
        let nox = output(Output::Nox, nox)?;
        let pm = output(Output::Pm, pm)?;
        Ok(RawEmissionModelSpec {
            points: qss.points.clone(),
            triangles: qss.triangles.clone(),
            maps,
            nox,
            pm,
        })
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
}

#[derive(Debug, Clone)]
struct CompiledOutput {
    output: Output,
    base: BaseMap,
    expr: Expr,
    /// Per formula variable: its name (unused ones are never evaluated).
    inputs: Vec<String>,
    params: Vec<f64>,
}

/// The correction factors one output's formula used, by variable name.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InputSeries {
    pub name: String,
    pub values: Vec<f64>,
}

/// The estimate of one emission output on every row.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OutputPrediction {
    /// The formula's variables (`gamma_<u>`, `c_m`, `p_mf`) that it uses.
    pub inputs: Vec<InputSeries>,
    /// The formula's correction factor gamma_nox / gamma_pm.
    pub gamma: Vec<f64>,
    /// The scaled output's base value mu_nox0 [kg/kg] / mu_pm0 [FSN].
    pub mu_0: Vec<f64>,
    /// The estimate: NOx mass flow [kg/s] (5.8) or FSN [-] (5.13).
    pub estimate: Vec<f64>,
    /// The base maps alone (gamma = 1): mu_nox0 m_f [kg/s] or mu_pm0 [FSN].
    pub quasi_static: Vec<f64>,
}

/// A raw emission model evaluated on a table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Prediction {
    /// [m/s] (5.1) and [Pa] (5.2).
    pub c_m: Vec<f64>,
    pub p_mf: Vec<f64>,
    pub nox: Option<OutputPrediction>,
    pub pm: Option<OutputPrediction>,
}

impl RawEmissionModel {
    /// Checks and compiles a spec; errors name the field under `model`.
    pub fn new(spec: RawEmissionModelSpec) -> Result<Self, SpecError> {
        let mesh = BaseMapMesh::from_stored(spec.points.clone(), &spec.triangles)
            .map_err(|e| SpecError::new("model.triangles", e.to_string()))?;
        let mesh = Arc::new(mesh);
        let mut outputs = Vec::new();
        for (o, out) in [(Output::Nox, &spec.nox), (Output::Pm, &spec.pm)] {
            let Some(out) = out else { continue };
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
                inputs: f.inputs.clone(),
                params,
            });
        }
        if outputs.is_empty() {
            return Err(SpecError::new(
                "model",
                "the model has neither a NOx nor a PM output",
            ));
        }
        Ok(RawEmissionModel {
            spec,
            mesh,
            outputs,
        })
    }

    pub fn spec(&self) -> &RawEmissionModelSpec {
        &self.spec
    }

    /// The source columns a table must have: `n_e`, `m_f` and every u of a used gamma_u.
    pub fn required_columns(&self) -> Vec<String> {
        let mut cols = vec!["n_e".to_string(), "m_f".to_string()];
        for o in &self.outputs {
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
            let zeros = vec![0.0; table.rows()];
            let refs: Vec<&[f64]> = cols
                .iter()
                .map(|c| if c.is_empty() { &zeros[..] } else { &c[..] })
                .collect();
            let data = Data::new(&refs, &zeros);
            let mut gamma = Vec::new();
            Evaluator::new().predict(&o.expr, &data, &o.params, &mut gamma);
            let mu_0: Vec<f64> = locations.iter().map(|l| l.apply(o.base.values())).collect();
            let unscale = |mu: f64, r: usize| match o.output {
                Output::Nox => mu * m_f[r],
                Output::Pm => mu,
            };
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
            };
            match o.output {
                Output::Nox => prediction.nox = Some(p),
                Output::Pm => prediction.pm = Some(p),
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
mod tests;
