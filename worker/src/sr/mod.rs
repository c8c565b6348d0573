//! `sr`: symbolic regression with calibrated parameters (thesis 4.2, 5.5).

pub mod eval;
pub mod expr;
pub mod fastmath;
pub mod format;
pub mod gp;
pub mod local_search;
pub mod params;
pub mod run;
pub mod simplify;
pub mod tree;

pub use local_search::Method;
pub use params::{Split, SrParams};
pub use run::{SrResult, run};
