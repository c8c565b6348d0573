//! Optimal actuator trajectories by direct single shooting (issue 6, thesis 7.3-7.4): the
//! bound-constrained NLP (7.58) and its solver ([`solver`]), the problem trait with the
//! piecewise-constant input parametrisation and coarse-to-fine refinement ([`problem`]), the
//! emission and driveability costs (7.59), (7.62) with totals and optional path-constraint
//! penalties ([`cost`]), and the job parameters with the built-in test cases ([`params`]).
//!
//! The engine model is not used here: the job implements [`TransientProblem`] by simulating the
//! transient with the MVEM and feeding the sampled series to [`cost`].

pub mod cost;
pub mod params;
pub mod problem;
pub mod solver;
pub mod testproblems;

#[cfg(test)]
mod solver_tests;

pub use problem::{
    Parametrisation, Refinement, TimeGrid, TransientProblem, default_refinement, refine,
};
pub use solver::{
    Differences, SolverOptions, SolverResult, Termination, minimize, minimize_projected_gradient,
};
