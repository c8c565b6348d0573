//! Optimal actuator trajectories by direct single shooting (thesis 7.3-7.4): the
//! bound-constrained NLP (7.58) ([`nlp`]) and its solver ([`solver`]), the problem trait with the
//! piecewise-constant input parametrisation and coarse-to-fine refinement ([`problem`]), the
//! emission and driveability costs (7.59), (7.62) with totals and optional path-constraint
//! penalties ([`cost`]), and the job parameters with the built-in test cases ([`params`]).
//!
//! The job ([`Optimize`], result [`OptimizeResult`]):
//! 1. [`params::OptimizeParams::resolve`] gives the transient, the inputs with their bounds, the
//!    window, the coarse-to-fine grids, the cost and the path constraints.
//! 2. [`engine::EngineCase::new`] settles the engine under the baseline ECU and records the ECU
//!    run (commands and delivered torque); for each grid an [`engine::EngineProblem`] implements
//!    [`TransientProblem`]: `cost(q)` replays the reference commands from a clone of the engine
//!    at the opening of the window with the optimised inputs piecewise constant inside it and
//!    blending back to the reference over the window's tail after it
//!    ([`engine::EngineCase::shooting_value`]; fixed-step integrator, so finite differences are
//!    not spoilt by step-size noise) up to the end of the tail, the fuel from the torque controller (7.52) for the reference
//!    torque, fills a [`cost::Transient`] with the emissions of the chosen model (the ground
//!    truth, or a fitted raw emission model, [`emissions`]) and returns
//!    [`cost::emission_cost`] or [`cost::driveability_cost`] over the window (7.55) and its
//!    tail plus [`cost::PathConstraints::penalty`] (the named terms of
//!    [`engine::EngineCase::cost_terms`]). Its gradient is exact by default
//!    ([`engine::EngineCase::cost_gradient`]: the same replay recorded on a reverse-mode tape,
//!    [`crate::mvem::ad`]); its finite-difference gradient (param `gradient`) restarts each
//!    perturbed run from the state where the perturbed segment opens.
//! 3. [`refine`] runs the grids from the reference (its segment means or midpoint values, the
//!    cheaper; progress as one overall fraction);
//!    [`engine::Run::totals`] and [`cost::totals_table`] give the Table 7.5-7.7 rows over the
//!    window, beside the whole horizon and, with a fitted model, the ground truth.

pub mod cost;
pub mod emissions;
pub mod engine;
pub mod nlp;
pub mod params;
pub mod problem;
pub mod run;
pub mod solver;
pub mod testproblems;
pub mod validity;

#[cfg(test)]
mod tests;

pub use nlp::TransientProblem;
pub use params::OptimizeParams;
pub use problem::{Parametrisation, Refinement, TimeGrid, default_refinement, refine};
pub use run::{Optimize, OptimizeResult};
pub use solver::{
    Differences, SolverOptions, SolverResult, Termination, minimize, minimize_projected_gradient,
};
