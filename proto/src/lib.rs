//! The gRPC contract (`calib.v1.Calibration`), generated from `proto/calib/v1/calib.proto`.
//! Only the server uses it; clients in other languages use the `.proto` file or reflection.

#![allow(clippy::all)]

tonic::include_proto!("calib.v1");

/// The encoded file descriptor set, for gRPC reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("calib_descriptor");
