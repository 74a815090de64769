//! The raftsweep wire contract, shared by the server, the workers, the CLI and the
//! end-to-end tests (service.md).
//!
//! - [`spec`]: the sweep specification as a user writes it, its validation into a
//!   [`spec::Sweep`] with field-level errors, and its expansion into cells × seeds.
//! - [`composition`]: the published composition presets (Tables 1–2) and temperature
//!   interpolation.
//! - [`types`]: every request and response body of `/api/v1`.
//! - [`calibration`]: calibrations (a search for the parameters that reproduce
//!   measurements): their specification, validation and views.
//! - [`columns`]: the CSV column orders of `results.csv`, `timeseries.csv`, `stats.csv`.
//! - [`params`]: the six parameters that tell cells apart, as tables and legends name
//!   them (the CLI's tables, its figures and the server's).
//! - [`problem`]: `application/problem+json` errors and [`FieldError`].
//! - [`client`]: a typed async HTTP client (used by the worker, the CLI and tests).

pub mod calibration;
pub mod checkpoint;
pub mod client;
pub mod columns;
pub mod composition;
pub mod params;
pub mod problem;
pub mod spec;
pub mod token;
pub mod types;

pub use client::{Client, ClientError};
pub use problem::{FieldError, Problem};
pub use raftsweep_contract::SOLVER_VERSION;
pub use raftsweep_contract::Sample;
pub use raftsweep_contract::config::{LineTension, Model, RunConfig, SYMMETRIC_POTENTIAL_ROOT};
pub use raftsweep_contract::dimensionless::Dimensionless;

/// The path prefix of every endpoint.
pub const API_PREFIX: &str = "/api/v1";
