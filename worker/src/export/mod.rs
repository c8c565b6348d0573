//! Results in the forms an ECU workflow takes: a `qss` job's base maps resampled onto a
//! rectangular grid ([`grid`]) and written as CSV or as an ASAM DCM 2.0 file of `KENNFELD`
//! blocks ([`dcm`], with a reader for the blocks it writes), and a raw emission model as one
//! standalone C99 function ([`code`]).
//!
//! The grid is either the calibration engineer's (engine speed n_e [rpm] x injected fuel
//! q_inj [mg per cylinder and stroke]) or the scaled one the base maps are defined on (c_m
//! [m/s] x p_mf [Pa], (5.1), (5.2)). Every grid point is interpolated by the base maps' own
//! rule ([`crate::qss::BaseMapMesh::locate`]): linear on the triangle that holds it (5.7), and
//! outside the triangulated hull the value at the nearest point of the hull's boundary, so no
//! grid cell is NaN and no value leaves the range of the values at the base-map points. The
//! CSV marks each grid point `inside` (1) or clamped to the hull (0).

pub mod code;
pub mod dcm;
pub mod grid;

pub use code::model_c;
pub use grid::{Axes, Axis, MapGrid, ResampledMap, resample};

#[cfg(test)]
mod tests;
