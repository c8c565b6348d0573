//! calib's numerical engine.
//!
//! Everything a job computes lives here: the data model ([`table`]), the measurement-data
//! format ([`csv`]), the job kinds and their typed parameters ([`job`]), and the methods of
//! the thesis (M. Benz, *Model-Based Optimal Emission Control of Diesel Engines*, ETH 2010).
//!
//! Architecture invariant: this crate does no I/O and knows nothing of HTTP, gRPC, SQL or
//! JSON. It takes bytes or tables in, returns tables and typed results out, reports progress
//! through [`progress::Observer`] and stops when its [`progress::CancelFlag`] is raised.

#![forbid(unsafe_code)]

pub mod budget;
pub mod combustion;
pub mod csv;
pub mod emission_model;
pub mod fastmath;
pub mod ivs;
pub mod job;
pub mod meta;
pub mod mvem;
pub mod names;
pub mod optimize;
pub mod pool;
pub mod progress;
pub mod qss;
pub mod rng;
pub mod schema;
pub mod simulate;
pub mod spec;
pub mod sr;
pub mod table;
pub mod testbench;
pub mod vsensor;
