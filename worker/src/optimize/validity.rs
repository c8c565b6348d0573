//! Keeping an optimised trajectory inside a fitted emission model's validity region
//! ([`crate::emission_model::validity`]): the region where its correction formulas (thesis
//! 5.5) were fitted.
//!
//! Two measures, both on the samples from the window's opening on:
//! 1. The fitted model is evaluated with each formula input saturated at its training range
//!    ([`RawEmissionModel::saturating`]): a formula never extrapolates, so a trajectory that
//!    leaves the range (the reference included) is costed by the model's value at the range's
//!    bound, not by a polynomial or power law far outside its data. This is what keeps the
//!    starting cost of the search of the order of the emissions.
//! 2. A smooth exterior penalty (a quadratic penalty, as for the path constraints of
//!    [`super::cost::PathConstraints`]): P = rho int sum_y sum_x d_x(t)^2 dt with
//!    d_x = max(0, lo' - x, x - hi') / (hi - lo) the relative distance of input x of output y's
//!    formula outside its range [lo, hi] backed off by [`MARGIN`] of its width on each side
//!    ([lo', hi'] = [lo + m, hi - m], m = MARGIN (hi - lo)): a quadratic penalty leaves a
//!    violation of about (dJ/dd) / (2 rho) at the optimum, which the back-off keeps inside
//!    the true range (constraint tightening), rho = [`RELATIVE_WEIGHT`] J_ref / (t1 - t0) with
//!    J_ref the reference's cost over the window [t0, t1] (so the penalty is in the cost's
//!    units and scale, whichever cost and case; [`ValidityPenalty::scale_to`]). Saturation alone
//!    makes the cost flat outside, so nothing would pull a trajectory back in; the penalty
//!    does, and it is zero inside.
//!
//! Why a penalty and not a constraint: the solver takes bounds on the parameters only
//! ([`super::nlp`]); the formula inputs are functions of the simulated states (gamma_lambda,
//! gamma_x_bg, ...), i.e. path constraints, which direct single shooting handles by a penalty
//! or by a constrained NLP solver (thesis 7.3.3). The quadratic penalty is C1, so the
//! quasi-Newton solver and the exact-gradient machinery ([`crate::mvem::ad`]) apply unchanged;
//! its derivative per sample is taken like the fitted model's (central differences of the
//! f64 evaluation per model column, [`row_leaves`]). The operating point's base-map region is
//! reported but not penalised: (c_m, p_mf) follow the speed and the torque demand, which the
//! actuators do not set, and the base maps never extrapolate (they take the value at the
//! region's boundary outside it).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::ad::trapezoid;
use crate::emission_model::RawEmissionModel;
use crate::meta::EngineMeta;
use crate::mvem::ad::{Real, Var};
use crate::table::Table;

/// The penalty weight relative to the reference's mean cost per second: a trajectory one
/// range width outside for the whole window costs 30 times the reference's cost; 10 %
/// outside, 0.3 times. Chosen on the load step with a fitted model (`validity/tests.rs`):
/// weight 10 left the optimum 8 % of a range outside at 15 % of its samples; 30 with the
/// back-off keeps it inside while the reference's penalty stays of the order of its
/// emissions (not 1e8 times them, as an extrapolating formula made it).
pub const RELATIVE_WEIGHT: f64 = 30.0;

/// The back-off of the penalised box from each bound, as a share of the range's width [-].
pub const MARGIN: f64 = 0.05;

/// A run's samples outside the fitted model's validity region (from the window's opening on).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct RunValidity {
    /// Samples checked and the share of them outside some formula input's range [-].
    pub samples: usize,
    pub share_outside: f64,
    /// Per reason (a formula input, or `region` for the base-map region, not penalised): the
    /// share of samples outside it [-].
    pub share_outside_by: BTreeMap<String, f64>,
    /// The penalty P the cost includes (0 inside) [cost unit].
    pub penalty: f64,
}

/// The reference's and the optimum's [`RunValidity`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct OptimizeValidity {
    pub reference: RunValidity,
    pub optimized: RunValidity,
}

/// The penalty of a fitted model: its inputs' ranges, evaluated on a run's model columns.
pub struct ValidityPenalty {
    model: RawEmissionModel,
    meta: EngineMeta,
    columns: Vec<String>,
    /// Samples from this time on are checked [s].
    from: f64,
    /// rho [cost unit / s].
    weight: f64,
}

impl ValidityPenalty {
    /// The penalty of `model` (read from the columns of [`RawEmissionModel::required_columns`]
    /// in that order) on samples from `from` [s] on.
    pub fn new(model: RawEmissionModel, meta: EngineMeta, from: f64) -> Self {
        let columns = model.required_columns();
        ValidityPenalty {
            model: model.saturating(),
            meta,
            columns,
            from,
            weight: RELATIVE_WEIGHT,
        }
    }

    /// Sets rho = [`RELATIVE_WEIGHT`] `reference_cost` / `window` (the reference's cost and the
    /// window's length [s]); a cost that is not positive and finite leaves rho at
    /// [`RELATIVE_WEIGHT`] per second.
    pub fn scale_to(&mut self, reference_cost: f64, window: f64) {
        let per_second = reference_cost / window;
        if per_second.is_finite() && per_second > 0.0 {
            self.weight = RELATIVE_WEIGHT * per_second;
        }
    }

    /// rho [cost unit / s].
    pub fn weight(&self) -> f64 {
        self.weight
    }

    /// Per sample: sum_y sum_x d_x^2 (see the module doc); `None` if the model refuses the
    /// rows.
    pub fn squared_distances(&self, values: &[Vec<f64>]) -> Option<Vec<f64>> {
        let table = self.table(values);
        let p = self.model.predict(&table, &self.meta).ok()?;
        let mut d2 = vec![0.0; table.rows()];
        for (o, ranges) in self.model.input_ranges() {
            let out = p.output(o)?;
            for (name, [lo, hi]) in ranges {
                let series = out.inputs.iter().find(|s| s.name == name)?;
                let width = if hi > lo {
                    hi - lo
                } else {
                    lo.abs().max(1e-12)
                };
                let (lo, hi) = (lo + MARGIN * width, hi - MARGIN * width);
                for (d, &x) in d2.iter_mut().zip(&series.values) {
                    let out = (lo - x).max(x - hi).max(0.0) / width;
                    *d += out * out;
                }
            }
        }
        Some(d2)
    }

    /// P of a run: times `t` [s] and the model columns recorded at them.
    pub fn penalty(&self, t: &[f64], values: &[Vec<f64>]) -> f64 {
        let a = self.first(t);
        let Some(d2) = self.squared_distances(&tail(values, a)) else {
            return f64::NAN;
        };
        trapezoid(&t[a..], |k| d2[k]) * self.weight
    }

    /// [`Self::penalty`] on a tape: each sample's d^2 a leaf over its model columns.
    pub fn penalty_var(&self, t: &[f64], values: &[Vec<Var>]) -> Option<Var> {
        let a = self.first(t);
        let rows = tail(values, a);
        let d2 = row_leaves(&rows, |v| Some(vec![self.squared_distances(v)?]))?;
        Some(trapezoid(&t[a..], |k| d2[0][k]) * self.weight)
    }

    /// The samples of a run outside, per reason, and its penalty.
    pub fn of_run(&self, t: &[f64], values: &[Vec<f64>]) -> Option<RunValidity> {
        let a = self.first(t);
        let table = self.table(&tail(values, a));
        let p = self.model.predict(&table, &self.meta).ok()?;
        let n = table.rows();
        let mut outside = vec![false; n];
        let mut by = BTreeMap::new();
        for o in self.model.outputs() {
            let v = &p.output(o)?.validity;
            for (reason, rows) in &v.rows_by_reason {
                let share = if n == 0 {
                    0.0
                } else {
                    rows.len() as f64 / n as f64
                };
                let e = by.entry(reason.clone()).or_insert(0.0f64);
                *e = e.max(share);
                if reason != crate::emission_model::validity::REGION {
                    for &r in rows {
                        outside[r] = true;
                    }
                }
            }
        }
        let count = outside.iter().filter(|&&o| o).count();
        Some(RunValidity {
            samples: n,
            share_outside: if n == 0 { 0.0 } else { count as f64 / n as f64 },
            share_outside_by: by,
            penalty: self.penalty(t, values),
        })
    }

    fn first(&self, t: &[f64]) -> usize {
        t.partition_point(|&x| x < self.from - 1e-6)
    }

    fn table(&self, values: &[Vec<f64>]) -> Table {
        Table::from_columns(
            self.columns
                .iter()
                .cloned()
                .zip(values.iter().cloned())
                .collect(),
        )
    }
}

/// The columns from row `a` on.
fn tail<T: Clone>(values: &[Vec<T>], a: usize) -> Vec<Vec<T>> {
    values
        .iter()
        .map(|c| c[a.min(c.len())..].to_vec())
        .collect()
}

/// Row-wise functions of columns on a tape: `f` maps the columns' values to K series (one
/// value per row each, a row's values depending on that row only); each value becomes a leaf
/// over its row's column variables, with partial derivatives by central differences (relative
/// step 1e-7 per column, all rows at once: small, so that a difference rarely straddles a
/// base-map triangle's edge, see [`super::emissions::FittedEmissions::evaluate_var`]). `None`
/// where `f` refuses.
pub fn row_leaves(
    values: &[Vec<Var>],
    f: impl Fn(&[Vec<f64>]) -> Option<Vec<Vec<f64>>>,
) -> Option<Vec<Vec<Var>>> {
    let v: Vec<Vec<f64>> = values
        .iter()
        .map(|c| c.iter().map(|x| x.val()).collect())
        .collect();
    let y = f(&v)?;
    let rows = y.first().map_or(0, Vec::len);
    let mut edges: Vec<Vec<Vec<(Var, f64)>>> = vec![vec![Vec::new(); rows]; y.len()];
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
        let (yu, yd) = (f(&up)?, f(&down)?);
        for (k, e) in edges.iter_mut().enumerate() {
            for i in 0..rows {
                let dx = up[j][i] - down[j][i];
                e[i].push((column[i], (yu[k][i] - yd[k][i]) / dx));
            }
        }
    }
    Some(
        y.iter()
            .zip(&edges)
            .map(|(yk, ek)| (0..rows).map(|i| Var::custom(yk[i], &ek[i])).collect())
            .collect(),
    )
}

#[cfg(test)]
pub(crate) mod tests;
