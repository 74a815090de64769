//! `raftsweep-server --submit SPEC.json`: the main job in one command.
//!
//! 1. [`SpecFile::load`] reads and checks the file before the server starts (a bad
//!    file exits 2 with a line per bad field, and nothing is created).
//! 2. Once the server serves, [`submit_and_follow`] posts the document, exactly as
//!    written, to the server's own `POST /api/v1/sweeps`, the route every client uses.
//! 3. It prints the sweep's id and URL, follows it on stderr ([`follow`]) and, when the
//!    sweep ends, prints on stdout how it ended and the commands that fetch its CSVs
//!    ([`report`]). The server goes on serving until it is stopped.
//!
//! Rejected: inserting the sweep through the store directly, which would be a second
//! creation path beside the route's (its idempotency, limits and logging).

pub mod follow;
pub mod report;
pub mod spec_file;

pub use spec_file::{SpecFile, SpecFileError};

use raftsweep_api::{Client, ClientError};
use std::io::Write;
use std::sync::{Arc, OnceLock};
use std::time::Instant;

/// Why a submission did not get to the end of its sweep.
#[derive(Debug, thiserror::Error)]
pub enum SubmitError {
    /// The server refused the document (it was checked at startup, so only if the
    /// server's rules differ from the check's).
    #[error("the server refused {path}: {problem}")]
    Refused {
        path: String,
        problem: Box<raftsweep_api::Problem>,
    },
    #[error(transparent)]
    Failed(#[from] anyhow::Error),
}

impl SubmitError {
    /// The lines for stderr: one per bad field for a refusal.
    pub fn lines(&self) -> Vec<String> {
        match self {
            SubmitError::Refused { path, problem } if !problem.errors.is_empty() => problem
                .errors
                .iter()
                .map(|e| format!("error: {path}: {}: {}", e.field, e.reason))
                .collect(),
            other => vec![format!("error: {other:#}")],
        }
    }
}

/// Submits `spec` to the server at `base` (its loopback URL), prints the sweep's id and
/// URL to `out`, follows it to the end and prints where its results are. `sweep_id` is
/// set as soon as the sweep exists, for the caller's message if it is stopped early.
pub async fn submit_and_follow(
    spec: SpecFile,
    base: String,
    token: String,
    local_workers: usize,
    sweep_id: Arc<OnceLock<i64>>,
    mut out: impl Write,
) -> Result<(), SubmitError> {
    let client = Client::with_token(&base, Some(&token))
        .map_err(|e| anyhow::anyhow!("client for {base}: {e}"))?;
    let start = Instant::now();
    let sweep = client
        .create_sweep(&spec.doc, None)
        .await
        .map_err(|e| match e {
            ClientError::Problem(problem) => SubmitError::Refused {
                path: spec.path.display().to_string(),
                problem: Box::new(problem),
            },
            other => SubmitError::Failed(anyhow::anyhow!("submitting the sweep: {other}")),
        })?;
    let _ = sweep_id.set(sweep.id);
    tracing::info!(
        sweep_id = sweep.id,
        file = %spec.path.display(),
        runs = spec.runs,
        "sweep submitted"
    );
    print(&mut out, &report::created(&sweep, &base, local_workers))?;
    let last = follow::follow(&client, sweep.id, sweep.runs).await;
    let how = report::Invocation::of(std::env::current_exe().ok().as_deref());
    print(
        &mut out,
        &report::finished(&last, &base, start.elapsed(), &how),
    )?;
    print(&mut out, &report::serving(&base))?;
    Ok(())
}

fn print(out: &mut impl Write, text: &str) -> Result<(), SubmitError> {
    out.write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .map_err(|e| SubmitError::Failed(anyhow::Error::new(e).context("writing to stdout")))
}
