//! The emission model the cost is evaluated with: the virtual engine's own NOx and PM (the
//! ground truth) or a fitted raw emission model ([`crate::emission_model`], thesis 5.2, 5.5)
//! evaluated on the simulated samples. Either way the result also reports the ground truth, so
//! a user sees whether optimising a fitted model helps the true engine.

use serde::{Deserialize, Serialize};

use crate::combustion::Combustion;
use crate::emission_model::{RawEmissionModel, RawEmissionModelSpec};
use crate::meta::EngineMeta;
use crate::mvem::Sample;
use crate::mvem::ad::{Real, Var};
use crate::spec::SpecError;
use crate::table::Table;

/// The emission model named by a string: the virtual engine's own NOx and PM.
pub const GROUND_TRUTH: &str = "ground_truth";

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
    Sample::column(name).is_some() || Combustion::COLUMNS.contains(&name)
}

/// The value of docs/data-format.md column `name` at a simulated sample: the engine model's
/// columns ([`Sample::COLUMNS`], the `simulate` job's series) and the combustion, spray and charge-composition variables of
/// the combustion model ([`Combustion::COLUMNS`]); `None` for a column the simulation does not give.
pub fn simulated_value(name: &str, s: &Sample, c: &Combustion) -> Option<f64> {
    if let Some(get) = Sample::column(name) {
        return Some(get(s));
    }
    let i = Combustion::COLUMNS.iter().position(|n| *n == name)?;
    Some(c.values()[i])
}

/// The value of `simulate` column `name` at a sample of any scalar (the columns of
/// [`Sample::COLUMNS`], which a test checks this against); `None` for other columns.
pub fn sample_value<T: Real>(name: &str, s: &Sample<T>) -> Option<T> {
    Some(match name {
        "n_e" => T::cst(s.n_e),
        "m_f" => s.m_f,
        "t_e" => s.torque,
        "u_vtg" => s.u_vtg,
        "u_egr" => s.u_egr,
        "u_thr" => s.u_thr,
        "u_soi" => s.u_soi,
        "p_f" => s.p_f,
        "p_f_des" => s.p_f_des,
        "p_21" => s.p_21,
        "p_2" => s.p_2,
        "p_3" => s.p_3,
        "p_4" => s.p_4,
        "temp_2" => s.temp_2,
        "temp_3" => s.temp_3,
        "temp_eo" => s.temp_eo,
        "x_2" => s.x_2,
        "x_bg" => s.x_bg_ivc,
        "egr_rate" => s.egr_rate,
        "m_egr" => s.m_egr,
        "m_ia" => s.m_air,
        "lambda" => s.lambda,
        "w_tc" => s.w_tc,
        "m_e" => s.m_e,
        "surge_ratio" => s.surge_ratio,
        _ => return None,
    })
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

    /// Whether every column the model reads is a sample column ([`sample_value`]): then a
    /// recorded run can differentiate the model ([`Self::evaluate_var`]).
    pub fn differentiable(&self) -> bool {
        self.columns
            .iter()
            .all(|c| sample_value(c, &Sample::<f64>::default()).is_some())
    }

    /// [`Self::record`] of a recorded sample (the sample columns only, see
    /// [`Self::differentiable`]; others as constant zeros).
    pub fn record_var(&self, values: &mut [Vec<Var>], s: &Sample<Var>) {
        for (v, name) in values.iter_mut().zip(&self.columns) {
            v.push(sample_value(name, s).unwrap_or(Var::cst(0.0)));
        }
    }

    /// [`Self::evaluate`] of recorded columns: each sample's EI_NOx and FSN a leaf over that
    /// sample's model inputs, their partial derivatives by central differences (relative step
    /// 1e-7 per column, all samples at once: each row's prediction depends on its row only).
    /// Why so small a step: the base maps (5.7) are linear on each triangle and kink at its
    /// edges, and a difference that straddles an edge blends the two slopes where the run's own
    /// perturbation sees one (at a relative step of 1e-5 that put the gradient 5.5e-6 off the
    /// difference oracle on a light-duty load step); the rounding error at 1e-7 is about 2e-9
    /// relative, far below the 1e-6 the gradient is checked to.
    pub fn evaluate_var(&self, values: &[Vec<Var>]) -> Option<(Vec<Var>, Vec<Var>)> {
        let v: Vec<Vec<f64>> = values
            .iter()
            .map(|c| c.iter().map(|x| x.val()).collect())
            .collect();
        let (ei, fsn) = self.evaluate(&v)?;
        let rows = ei.len();
        let mut edges_ei: Vec<Vec<(Var, f64)>> = vec![Vec::new(); rows];
        let mut edges_fsn: Vec<Vec<(Var, f64)>> = vec![Vec::new(); rows];
        for (j, column) in values.iter().enumerate() {
            if column.iter().all(|x| x.is_const()) {
                continue;
            }
            let step: Vec<f64> = v[j]
                .iter()
                .map(|&x| if x == 0.0 { 1e-8 } else { 1e-7 * x.abs() })
                .collect();
            let shifted = |sign: f64| {
                let mut w = v.clone();
                for (x, h) in w[j].iter_mut().zip(&step) {
                    *x += sign * h;
                }
                w
            };
            let (up, down) = (shifted(1.0), shifted(-1.0));
            let (eu, fu) = self.evaluate(&up)?;
            let (ed, fd) = self.evaluate(&down)?;
            for i in 0..rows {
                let dx = up[j][i] - down[j][i];
                edges_ei[i].push((column[i], (eu[i] - ed[i]) / dx));
                edges_fsn[i].push((column[i], (fu[i] - fd[i]) / dx));
            }
        }
        let ei = (0..rows)
            .map(|i| Var::custom(ei[i], &edges_ei[i]))
            .collect();
        let fsn = (0..rows)
            .map(|i| Var::custom(fsn[i], &edges_fsn[i]))
            .collect();
        Some((ei, fsn))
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_values_are_the_simulate_columns() {
        let mut s = Sample {
            n_e: 1.0,
            ..Sample::default()
        };
        // distinct values in every field the columns read
        let fields: [&mut f64; 22] = [
            &mut s.m_f,
            &mut s.torque,
            &mut s.u_vtg,
            &mut s.u_egr,
            &mut s.u_thr,
            &mut s.u_soi,
            &mut s.p_f,
            &mut s.p_f_des,
            &mut s.p_21,
            &mut s.p_2,
            &mut s.p_3,
            &mut s.p_4,
            &mut s.temp_2,
            &mut s.temp_3,
            &mut s.temp_eo,
            &mut s.x_2,
            &mut s.x_bg_ivc,
            &mut s.egr_rate,
            &mut s.m_egr,
            &mut s.m_air,
            &mut s.lambda,
            &mut s.w_tc,
        ];
        for (k, f) in fields.into_iter().enumerate() {
            *f = 2.0 + k as f64;
        }
        s.m_e = 30.0;
        s.surge_ratio = 31.0;
        for (name, get) in Sample::COLUMNS {
            assert_eq!(sample_value(name, &s), Some(get(&s)), "{name}");
        }
        assert_eq!(sample_value::<f64>("phi_b50", &s), None);
    }
}
