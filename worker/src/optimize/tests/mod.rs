//! The `optimize` tests, by topic: the job on the virtual engine ([`engine`]) and the solver on
//! problems with known optima ([`solver`]).

mod engine;
mod solver;
