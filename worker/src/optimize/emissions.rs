//! The emission model the cost is evaluated with: the virtual engine's own NOx and PM (the
//! ground truth) or a fitted raw emission model ([`crate::emission_model`], thesis 5.2, 5.5)
//! evaluated on the simulated samples. Either way the result also reports the ground truth, so
//! a user sees whether optimising a fitted model helps the true engine.

use serde::{Deserialize, Serialize};

use super::params::GROUND_TRUTH;
use crate::combustion::Combustion;
use crate::emission_model::{RawEmissionModel, RawEmissionModelSpec};
use crate::meta::EngineMeta;
use crate::mvem::Sample;
use crate::spec::SpecError;
use crate::table::Table;

/// `params.emission_model`: the string "ground_truth", or a raw emission model spec (the server
/// replaces a model id by the stored spec before the worker sees it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum EmissionModelChoice {
    Named(String),
    Fitted(Box<RawEmissionModelSpec>),
}

impl Default for EmissionModelChoice {
    fn default() -> Self {
        EmissionModelChoice::Named(GROUND_TRUTH.into())
    }
}

impl EmissionModelChoice {
    /// Checks the choice; `Some(model)` for a fitted one. Refused (field `params.emission_model`
    /// or below): a name other than "ground_truth" (an id the server did not resolve), an invalid
    /// spec, a model without NOx or PM output, and a model needing a column the simulation does
    /// not give ([`is_simulated`]).
    pub fn compile(&self) -> Result<Option<RawEmissionModel>, SpecError> {
        let field = "params.emission_model";
        let spec = match self {
            EmissionModelChoice::Named(name) if name == GROUND_TRUTH => return Ok(None),
            EmissionModelChoice::Named(name) if name.trim().is_empty() => {
                return Err(SpecError::new(field, "give `ground_truth` or a model id"));
            }
            EmissionModelChoice::Named(name) => {
                return Err(SpecError::new(
                    field,
                    format!(
                        "no model `{name}`: give `{GROUND_TRUTH}`, a stored model's id or a model spec"
                    ),
                ));
            }
            EmissionModelChoice::Fitted(spec) => spec,
        };
        for (output, present) in [("nox", spec.nox.is_some()), ("pm", spec.pm.is_some())] {
            if !present {
                return Err(SpecError::new(
                    format!("{field}.{output}"),
                    "the emission cost needs a model of both NOx and PM",
                ));
            }
        }
        // The model's refusals name fields below `model.` (the vsensor job's parameter).
        let model = RawEmissionModel::new((**spec).clone()).map_err(|mut e| {
            let below = e.field.strip_prefix("model.").unwrap_or(&e.field);
            e.field = format!("{field}.{below}");
            e
        })?;
        for c in model.required_columns() {
            if !is_simulated(&c) {
                return Err(SpecError::new(
                    field,
                    format!(
                        "the model needs column `{c}`, which the engine simulation does not give"
                    ),
                ));
            }
        }
        Ok(Some(model))
    }
}

/// Whether the simulation gives column `name` ([`simulated_value`]).
pub fn is_simulated(name: &str) -> bool {
    crate::simulate::COLUMNS.iter().any(|(n, _)| *n == name) || Combustion::COLUMNS.contains(&name)
}

/// The value of data-format.md column `name` at a simulated sample: the `simulate` job's
/// columns ([`crate::simulate`]) and the combustion, spray and charge-composition variables of
/// the combustion model ([`Combustion::COLUMNS`]); `None` for a column the simulation does not give.
pub fn simulated_value(name: &str, s: &Sample, c: &Combustion) -> Option<f64> {
    if let Some((_, get)) = crate::simulate::COLUMNS.iter().find(|(n, _)| *n == name) {
        return Some(get(s));
    }
    let i = Combustion::COLUMNS.iter().position(|n| *n == name)?;
    Some(c.values()[i])
}

/// A fitted model with the columns it reads, ready to evaluate on a run's samples.
pub struct FittedEmissions {
    model: RawEmissionModel,
    meta: EngineMeta,
    pub columns: Vec<String>,
}

impl FittedEmissions {
    pub fn new(model: RawEmissionModel, meta: EngineMeta) -> Self {
        let columns = model.required_columns();
        FittedEmissions {
            model,
            meta,
            columns,
        }
    }

    /// Appends the model's columns at one sample to `values` (one vector per column).
    pub fn record(&self, values: &mut [Vec<f64>], s: &Sample, c: &Combustion) {
        for (v, name) in values.iter_mut().zip(&self.columns) {
            v.push(simulated_value(name, s, c).expect("checked in compile()"));
        }
    }

    /// The NOx emission index [g/kg] (the model's NOx mass flow, kg/s, over the fuel flow) and
    /// the FSN [-] per sample from the recorded columns; `None` if the model refuses the rows.
    pub fn evaluate(&self, values: &[Vec<f64>]) -> Option<(Vec<f64>, Vec<f64>)> {
        let table = Table::from_columns(
            self.columns
                .iter()
                .cloned()
                .zip(values.iter().cloned())
                .collect(),
        );
        let p = self.model.predict(&table, &self.meta).ok()?;
        let m_f = table.column("m_f")?;
        let nox = p.nox?.estimate;
        let ei = nox
            .iter()
            .zip(m_f)
            .map(|(n, f)| 1e3 * n / f.max(1e-9))
            .collect();
        Some((ei, p.pm?.estimate))
    }
}
