//! Output formats: time-series CSV and VTK snapshots.

pub mod csv;
pub mod vtk;
