//! The nonlinear program the solver minimises (7.58), as a trait: the solver ([`super::solver`])
//! and the problems ([`super::problem`], the engine's in [`super::engine`]) both depend on it,
//! not on each other.

use rayon::prelude::*;

use crate::progress::CancelFlag;

/// A bound-constrained NLP (7.58): min J(q) over q in [lb, ub]. For the engine it is "simulate the
/// transient with the inputs of q and integrate the cost": the solver calls `cost` from several
/// rayon threads at once, so it must be `Sync` and must not depend on call order. An expensive
/// `cost` may return early (any value) once a cancel flag it shares with the job is raised; the
/// solver then discards it and stops with `Cancelled`.
pub trait TransientProblem: Sync {
    /// Number of decision variables.
    fn n(&self) -> usize;
    /// Lower and upper bounds, each of length n (infinite where unbounded).
    fn bounds(&self) -> (Vec<f64>, Vec<f64>);
    /// The cost J(q); non-finite values are treated as +infinity (rejected steps).
    fn cost(&self, q: &[f64]) -> f64;

    /// The cost and its gradient dJ/dq at q computed by the problem itself (exactly), or
    /// `None` (the default) when it has none: the solver then uses finite differences. `None`
    /// also once `cancel` is raised.
    fn cost_gradient(&self, _q: &[f64], _cancel: &CancelFlag) -> Option<(f64, Vec<f64>)> {
        None
    }

    /// The costs at q with one coordinate changed each: entry m is J(q with q_i = v) for
    /// `moves[m] = (i, v)` (the perturbed points of a finite-difference gradient). The default
    /// evaluates them independently on the rayon pool (`NaN` once `cancel` is raised); a problem
    /// may share work between them, e.g. single shooting restarts each from the state where the
    /// changed input begins. Must return the same values as [`TransientProblem::cost`].
    fn costs_along_axes(&self, q: &[f64], moves: &[(usize, f64)], cancel: &CancelFlag) -> Vec<f64> {
        moves
            .par_iter()
            .map(|&(i, v)| {
                if cancel.is_cancelled() {
                    return f64::NAN;
                }
                let mut qi = q.to_vec();
                qi[i] = v;
                self.cost(&qi)
            })
            .collect()
    }
}
