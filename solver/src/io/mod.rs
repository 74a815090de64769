//! Output formats: the time-series CSV and the VTK snapshots of a run. Pictures made
//! from them (`raftsweep-sim render`, `plot`) live in the raftsweep-viz crate.

pub mod csv;
pub mod vtk;
