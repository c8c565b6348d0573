//! `sr`: symbolic regression with calibrated parameters (thesis 4.2, 5.5).

pub mod eval;
pub mod expr;
pub mod fastmath;
pub mod local_search;
pub mod tree;
