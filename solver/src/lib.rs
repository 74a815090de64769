//! raftsweep-solver: trace finite elements for lipid-domain coarsening on vesicles.
//!
//! The method, with the reasons for each choice, is in docs/numerics.md; module names
//! follow its sections.

pub mod allocator;
pub mod assembly;
pub mod checkpoint;
pub mod config;
pub mod cut;
pub mod discretization;
pub mod ic;
pub mod io;
pub mod levelset;
pub mod linalg;
pub mod mesh;
pub mod model;
pub mod observables;
pub mod ordering;
pub mod progress;
pub mod quadrature;
pub mod run;
pub mod signals;
pub mod space;
pub mod timestep;
pub mod units;
pub mod verify;
