//! HTTP routes, one module per resource, each with its `router()` (the application
//! merges them into one router). Handlers extract and check the request, ask
//! [`crate::domain`] what should happen, call [`crate::store`] inside one transaction
//! and map the rows to [`raftsweep_api::types`].

pub mod calibrations;
pub mod contrasts;
pub mod exports;
pub mod figures;
pub mod observations;
pub mod ops;
pub mod runs;
pub mod slices;
pub mod sweeps;
pub mod workers;
