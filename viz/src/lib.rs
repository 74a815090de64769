//! raftsweep-viz: pictures of a run for people — a snapshot as a PNG of the shaded
//! vesicle with velocity arrows, a colour bar and its time (`raftsweep-sim render`) and
//! columns of `timeseries.csv` as an SVG or PNG line chart (`raftsweep-sim plot`).
//!
//! The crate reads the files a run leaves behind and knows nothing of the numerics:
//! [`vtu`] reads a snapshot, [`render`] lays out the picture (camera, colours,
//! arrows), [`raster`] draws it into pixels (these three with the default feature
//! `snapshots`), [`plot`] draws the charts of CSV columns and [`envelope`] the cross-seed
//! envelope figure of a sweep (`raftsweep plot`); with the feature `api`, [`sweep`] builds
//! that figure from the service's statistics (the CLI's and the server's one figure) and
//! [`slice`] draws an outcome against one parameter (`raftsweep slice`, `slice.svg`).

pub mod envelope;
pub mod plot;
#[cfg(feature = "snapshots")]
pub mod raster;
#[cfg(feature = "snapshots")]
pub mod render;
#[cfg(feature = "api")]
pub mod slice;
#[cfg(feature = "api")]
pub mod sweep;
#[cfg(feature = "snapshots")]
pub mod vtu;

/// Why a tool (`render`, `plot`) failed. The two kinds get different exit codes so a
/// script can tell "fix the command line" from "the file is missing or broken".
#[derive(Debug, thiserror::Error)]
pub enum ToolError {
    /// The arguments are wrong: an unknown field or column, a bad option value.
    #[error("{0}")]
    Usage(String),
    /// An input could not be read or understood, or the output could not be written.
    #[error("{0}")]
    Io(String),
}
