//! `vsensor`: the raw emission model as a virtual sensor on transient data (thesis chapter 6).
//!
//! The cylinder charge at intake valve closing is estimated from standard ECU signals
//! ([`charge`], 6.1-6.4, with the pressure derivative of [`filter`]); the charge columns of the
//! transient (`m_egr`, `m_e`, `x_bg`, `x_air`, `m_air`, `m_bg`) are replaced by the estimates and
//! with a combustion model (thesis 6.2, the same spec type with `phi_b50` / `phi_b90` outputs)
//! the burn positions are estimated from that charge, the start of injection, rail pressure and
//! operating point and replace the measured ones; then the raw emission model
//! ([`crate::emission_model`]) is evaluated on every sample, next to the measured values and the
//! quasi-static estimate (the base maps alone).

pub mod charge;
pub mod filter;
pub mod job;

pub use job::{ErrorFigures, FilterParams, Signal, Vsensor, VsensorParams, VsensorResult};

#[cfg(test)]
mod tests;
