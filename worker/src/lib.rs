//! calib's numerical engine.
//!
//! Everything a job computes lives here: the data model ([`table`]), the measurement-data
//! format ([`csv`]), the method interface every job kind implements ([`method`]), the registry of job kinds ([`job`]), and the methods of
//! the thesis (M. Benz, *Model-Based Optimal Emission Control of Diesel Engines*, ETH 2010).
//!
//! Architecture invariant: this crate does no I/O, and none of its normal dependencies is a
//! crate of JSON, SQL, HTTP, gRPC or an async runtime (`tests/module_graph.rs` checks the
//! manifest); its types derive serde's traits, the wire format is the server's. It takes bytes
//! or tables in, returns tables and typed results out, reports progress through
//! [`progress::Observer`] and stops when its [`progress::CancelFlag`] is raised. No module
//! imports another that imports it back (`tests/module_graph.rs` again).

#![forbid(unsafe_code)]

pub mod ad;
pub mod budget;
pub mod combustion;
pub mod csv;
pub mod emission_model;
pub mod export;
pub mod fastmath;
pub mod ivs;
pub mod job;
pub mod meta;
pub mod method;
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
#[cfg(feature = "test-jobs")]
pub mod spin;
pub mod sr;
pub mod table;
pub mod testbench;
pub mod vsensor;
