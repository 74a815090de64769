//! Integration tests of the server: the real `Application` on port 0 with a fresh
//! SQLite file, driven over HTTP with `raftsweep_api::Client` (no solver: tests act as
//! the worker). One test binary, so the crates link once.

mod auth;
mod binary;
mod bounds;
mod calibrations;
mod checkpoints;
mod contrasts;
mod exports;
mod figures;
mod helpers;
mod lifecycle;
mod migrations;
mod observations;
mod ops;
mod reuse;
mod slices;
mod snapshots;
mod sweeps;
mod worker_protocol;
