//! End-to-end tests of the real `calib` binary on real loopback ports, each with its own
//! SQLite file. One test binary with a module per area (as ripgrep does).

mod auth;
mod cli;
mod datasets;
mod grpc;
mod jobs;
mod kinds;
mod load;
mod predict;
mod process;
mod util;
