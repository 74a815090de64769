//! raftsweep-contract: what the solver and the service agree on, without the numerics.
//!
//! A run is described by a [`RunConfig`] (JSON, physical units, every key validated with
//! its name) and produces one [`Sample`] per output time. The solver, the worker, the
//! server, the HTTP client and the CLI all read and write these types, so they live here,
//! in a crate with no numerical dependencies: the HTTP-only CLI builds without faer or
//! METIS. (Rejected: keeping them in the solver, which made every client link the
//! sparse linear algebra.)

pub mod config;
pub mod cost;
pub mod dimensionless;
pub mod discretization;
pub mod number;
pub mod sample;

/// The version of the solver, recorded in every run's summary (`run.json`). Results
/// are only reused (and cells only pooled) between runs of the same version: the solver
/// and this contract are released together, so one constant serves both.
pub const SOLVER_VERSION: &str = env!("CARGO_PKG_VERSION");

pub use config::{FieldError, InitialCondition, LineTension, Model, RunConfig};
pub use dimensionless::Dimensionless;
pub use discretization::{Discretization, Ordering, Precision};
pub use number::{number, write_number};
pub use sample::Sample;
