//! Mean-value engine model (thesis 7.1 and Appendix B): one small unit per component, the
//! assembled engine with its fixed-step integrator ([`engine`]), the feed-forward fuel controller
//! (7.2, [`fuel`]), the series ECU ([`ecu`]) and the parameters of the built-in engines
//! ([`params`]).
//!
//! Use: build an engine at a steady state and step it with commands, one per step of
//! [`Settings::step`] (2 ms by default):
//! ```
//! use calib_worker::mvem::{ecu::Ecu, EngineParams, Settings};
//! let p = EngineParams::light_duty();
//! let (mut engine, mut ecu, mut s) = Ecu::steady(&p, Settings::default(), 2250.0, 88.0);
//! for _ in 0..500 {
//!     let cmd = ecu.command(&p, &s, 2250.0, 0.0, 352.0, engine.settings.step);
//!     s = engine.step(&cmd);
//!     ecu.observe(&p, &s);
//! }
//! assert!(s.torque > 88.0);
//! ```
//! For open-loop use (the optimizer) build [`Command`]s directly ([`Fuel::Torque`] runs the
//! feed-forward controller, [`Fuel::Flow`] imposes the fuel) and clone a settled [`Engine`] as
//! the initial state of every simulation: an `Engine` is plain data, and a run is a
//! deterministic function of its commands.
//!
//! Components and equations: [`restriction`] (B.1-B.11), [`heat_exchanger`] (B.12),
//! [`compressor`] (B.13-B.29), [`turbine`] (B.30-B.38), inertia in [`engine`] (B.42),
//! [`receiver`] (B.43-B.53, pipe receiver 7.1-7.17), [`delay`] (the delays of 7.15-7.28 and 7.47),
//! [`cylinder`] (7.18-7.28), [`torque`] (7.29-7.39), [`exhaust`] (7.40-7.46), [`actuator`] (7.47,
//! Table 7.1), [`rail`] (7.48-7.51), [`fuel`] (7.52, Table 7.2), [`smooth`] (the C1 clamps).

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

/// The scalar the model is generic over (at the crate root, as `combustion` uses it too).
pub use crate::ad;
pub use engine::{Command, Engine, Fuel, Method, Sample, Settings};
pub use params::EngineParams;

#[cfg(test)]
mod tests;
