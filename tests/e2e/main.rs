//! End-to-end tests of the real `calib` binary on real loopback ports, each with its own
//! SQLite file or PostgreSQL database (the queue, jobs and process tests run on both; `team`
//! on PostgreSQL only). One test binary with a module per area (as ripgrep does).

mod auth;
mod big;
mod browser;
mod cli;
mod dashboard;
mod datasets;
mod exports;
mod fuzz;
mod grpc;
mod hostile_specs;
mod jobs;
mod kinds;
mod load;
mod network;
mod predict;
mod process;
mod refusals;
mod robustness;
mod sweeps;
mod team;
mod traps;
mod uploads;
mod util;
mod validity;
