//! Output formats: time-series CSV and VTK snapshots, and the tools that turn them
//! into pictures for people (`render`: a snapshot as PNG, `plot`: series as SVG).

pub mod csv;
pub mod plot;
pub mod render;
pub mod vtk;

use std::process::ExitCode;

/// Why a file tool (`render`, `plot`) failed. The two kinds get different exit codes
/// so a script can tell "fix the command line" from "the file is missing or broken".
#[derive(Debug, thiserror::Error)]
pub enum ToolError {
    /// The arguments are wrong: an unknown field or column, a bad option value.
    #[error("{0}")]
    Usage(String),
    /// An input could not be read or understood, or the output could not be written.
    #[error("{0}")]
    Io(String),
}

impl ToolError {
    /// Maps a tool's result onto `raftsweep-sim`'s conventions: usage errors come back
    /// as `Err` (printed as `error: …`, exit 2, like every other bad-argument error of
    /// the binary); input/output errors are printed the same way here and exit 1.
    pub fn exit_code(result: Result<(), ToolError>) -> anyhow::Result<ExitCode> {
        match result {
            Ok(()) => Ok(ExitCode::SUCCESS),
            Err(ToolError::Usage(msg)) => Err(anyhow::anyhow!(msg)),
            Err(ToolError::Io(msg)) => {
                eprintln!("error: {msg}");
                Ok(ExitCode::from(1))
            }
        }
    }
}
