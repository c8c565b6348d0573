//! Mean-value engine model (thesis 7.1 and Appendix B): one small unit per component, the
//! assembled engine with its fixed-step integrator ([`engine`]), the feed-forward fuel controller
//! (7.2, [`fuel`]) and the parameters of the built-in engines ([`params`]).

pub mod actuator;
pub mod compressor;
pub mod cylinder;
pub mod delay;
pub mod ecu;
pub mod engine;
pub mod exhaust;
pub mod fuel;
pub mod heat_exchanger;
pub mod maps;
pub mod params;
pub mod rail;
pub mod receiver;
pub mod restriction;
pub mod smooth;
pub mod torque;
pub mod turbine;

pub use engine::{Command, Engine, Fuel, Method, Sample, Settings};
pub use params::EngineParams;

#[cfg(test)]
mod tests;
