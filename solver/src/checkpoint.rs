//! Checkpoints: everything a run needs to continue from a point between two time steps
//! as if it had never stopped.
//!
//! A checkpoint holds the run's [`Progress`] whole (the state with the earlier solutions
//! that BDF2, its error estimate and its dense output use, the step control, the output
//! position) and what the solvers carry between steps: for each preconditioner the
//! matrix it was factored from (Cahn–Hilliard: the μμ block entries; the coupled flow
//! system: the phase field and step its matrix was assembled from), the flow in use and
//! the lagging policy's memory, so a resumed run factors the same matrices again and
//! its GMRES iterates, step sizes and outputs repeat the uninterrupted run's bit for bit
//! (tested in `run`, for `ch` and `nsch`). Rejected: storing only the state and
//! starting with fresh factorizations, which moves every later iterate by the Krylov
//! tolerance and can move the step sizes and the flow's re-solve times after it.
//!
//! Encoding: the 4 bytes `RSCP`, a little-endian u32 format version, then the postcard
//! encoding of [`Checkpoint`] (f64 as 8 little-endian bytes, so values are exact). The
//! service checks a SHA-256 of these bytes before a checkpoint is used.

use crate::config::RunConfig;
use crate::model::ch::ChModelCheckpoint;
use crate::model::flow::FlowCheckpoint;
use crate::progress::Progress;
use serde::{Deserialize, Serialize};

const MAGIC: &[u8; 4] = b"RSCP";
/// Bumped whenever [`Checkpoint`]'s layout changes: an old checkpoint is refused, and
/// the run starts over, rather than being misread.
pub const FORMAT_VERSION: u32 = 3;

/// A run between two time steps (see the module docs).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The run's configuration as canonical JSON, `threads` and `max_wall_s` left out
    /// (neither changes the numbers): a checkpoint resumes only the run it came from.
    pub(crate) fingerprint: String,
    pub(crate) solver_version: String,
    /// Wall time spent up to the checkpoint: the resumed run's `wall_s` and its
    /// `max_wall_s` count on from it.
    pub(crate) wall_s: f64,
    pub(crate) progress: Progress,
    pub(crate) model: ChModelCheckpoint,
    pub(crate) flow: Option<FlowCheckpoint>,
}

/// Why a checkpoint cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("not a raftsweep checkpoint (the file does not start with RSCP)")]
    NotACheckpoint,
    #[error("checkpoint format {found}, this solver reads format {FORMAT_VERSION}")]
    Format { found: u32 },
    #[error("the checkpoint cannot be decoded: {0}")]
    Decode(String),
    #[error("the checkpoint was made for another run configuration")]
    OtherRun,
    #[error("the checkpoint does not fit this run: {0}")]
    Mismatch(String),
}

impl Checkpoint {
    /// Simulated time reached (s).
    pub fn t_s(&self) -> f64 {
        self.progress.state.t
    }

    /// Samples emitted before the checkpoint: the resumed run's first sample has this
    /// output index.
    pub fn outputs_written(&self) -> usize {
        self.progress.outputs_written
    }

    /// Accepted time steps before the checkpoint.
    pub fn steps(&self) -> u64 {
        self.progress.steps.accepted
    }

    /// The encoded checkpoint (module docs).
    pub fn to_bytes(&self) -> Result<Vec<u8>, CheckpointError> {
        let mut out = Vec::with_capacity(8 + 48 * self.progress.state.c.len());
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        postcard::to_extend(self, out).map_err(|e| CheckpointError::Decode(e.to_string()))
    }

    /// Decodes [`Self::to_bytes`]'s output.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, CheckpointError> {
        let (magic, rest) = bytes
            .split_at_checked(4)
            .ok_or(CheckpointError::NotACheckpoint)?;
        if magic != MAGIC {
            return Err(CheckpointError::NotACheckpoint);
        }
        let (version, body) = rest
            .split_first_chunk::<4>()
            .ok_or(CheckpointError::NotACheckpoint)?;
        let found = u32::from_le_bytes(*version);
        if found != FORMAT_VERSION {
            return Err(CheckpointError::Format { found });
        }
        postcard::from_bytes(body).map_err(|e| CheckpointError::Decode(e.to_string()))
    }

    /// Refuses a checkpoint of another configuration.
    pub(crate) fn check_run(&self, config: &RunConfig) -> Result<(), CheckpointError> {
        if self.fingerprint == fingerprint(config) {
            Ok(())
        } else {
            Err(CheckpointError::OtherRun)
        }
    }
}

/// The configuration as canonical JSON without the keys that do not change the
/// numbers (`threads`, `max_wall_s`).
pub(crate) fn fingerprint(config: &RunConfig) -> String {
    let mut value = serde_json::to_value(config).unwrap_or_default();
    if let Some(map) = value.as_object_mut() {
        map.remove("threads");
        map.remove("max_wall_s");
    }
    value.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_foreign_or_newer_file_is_refused_with_its_reason() {
        assert!(matches!(
            Checkpoint::from_bytes(b"PK\x03\x04...."),
            Err(CheckpointError::NotACheckpoint)
        ));
        assert!(matches!(
            Checkpoint::from_bytes(b"RS"),
            Err(CheckpointError::NotACheckpoint)
        ));
        let mut newer = MAGIC.to_vec();
        newer.extend_from_slice(&(FORMAT_VERSION + 1).to_le_bytes());
        assert!(matches!(
            Checkpoint::from_bytes(&newer),
            Err(CheckpointError::Format { found }) if found == FORMAT_VERSION + 1
        ));
        let mut truncated = MAGIC.to_vec();
        truncated.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        truncated.extend_from_slice(&[7, 1, 2]);
        assert!(matches!(
            Checkpoint::from_bytes(&truncated),
            Err(CheckpointError::Decode(_))
        ));
    }

    #[test]
    fn the_fingerprint_ignores_threads_and_the_wall_limit_only() {
        let base = RunConfig::default();
        let other_threads = RunConfig {
            threads: Some(2),
            max_wall_s: 10.0,
            ..RunConfig::default()
        };
        assert_eq!(fingerprint(&base), fingerprint(&other_threads));
        let other_seed = RunConfig {
            seed: base.seed + 1,
            ..RunConfig::default()
        };
        assert_ne!(fingerprint(&base), fingerprint(&other_seed));
        // A run of another bulk potential is another run; the default's fingerprint is
        // the one it had before the key existed (the key is left out).
        let biased = RunConfig {
            potential_root: 0.125,
            ..RunConfig::default()
        };
        assert_ne!(fingerprint(&base), fingerprint(&biased));
        assert!(!fingerprint(&base).contains("potential_root"));
    }
}
