//! End-to-end tests and the load generator (being written).
pub mod loadgen;
