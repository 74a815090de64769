//! raftsweep-solver: trace finite elements for lipid-domain coarsening on vesicles.
//!
//! The numerical specification is `shared/design/solver.md`; module names follow it.

pub mod cut;
pub mod levelset;
pub mod mesh;
pub mod quadrature;
pub mod assembly;
pub mod linalg;
pub mod space;
pub mod discretization;
pub mod verify;
pub mod model;
pub mod observables;
pub mod timestep;
pub mod ic;
pub mod units;
pub mod config;
pub mod io;
pub mod run;
pub mod bench;
pub mod ordering;
