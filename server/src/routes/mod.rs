//! HTTP routes, one module per resource, each with its `router()` (merged in
//! [`crate::startup::api_router`]). Handlers extract and check the request, ask
//! [`crate::domain`] what should happen, call [`crate::store`] inside one transaction
//! and map the rows to [`raftsweep_api::types`].

pub mod exports;
pub mod ops;
pub mod runs;
pub mod sweeps;
pub mod workers;

use crate::error::ApiError;
use raftsweep_api::types::{AttemptOutcome, FailureClass, RunState, SweepState};

/// A state column read back (the schema's CHECK constraints keep them valid).
pub(crate) fn run_state(s: &str) -> Result<RunState, ApiError> {
    RunState::parse(s).ok_or_else(|| {
        ApiError::Internal(anyhow::anyhow!("unknown run state {s:?} in the database"))
    })
}

pub(crate) fn sweep_state(s: &str) -> Result<SweepState, ApiError> {
    SweepState::parse(s).ok_or_else(|| {
        ApiError::Internal(anyhow::anyhow!("unknown sweep state {s:?} in the database"))
    })
}

pub(crate) fn attempt_outcome(s: &str) -> Result<AttemptOutcome, ApiError> {
    Ok(match s {
        "running" => AttemptOutcome::Running,
        "succeeded" => AttemptOutcome::Succeeded,
        "failed" => AttemptOutcome::Failed,
        "expired" => AttemptOutcome::Expired,
        "released" => AttemptOutcome::Released,
        "cancelled" => AttemptOutcome::Cancelled,
        other => {
            return Err(ApiError::Internal(anyhow::anyhow!(
                "unknown attempt outcome {other:?} in the database"
            )));
        }
    })
}

pub(crate) fn failure_class_str(c: FailureClass) -> &'static str {
    match c {
        FailureClass::Divergence => "divergence",
        FailureClass::InvalidInput => "invalid_input",
        FailureClass::Infrastructure => "infrastructure",
    }
}

pub(crate) fn failure_class(s: &str) -> Option<FailureClass> {
    [
        FailureClass::Divergence,
        FailureClass::InvalidInput,
        FailureClass::Infrastructure,
    ]
    .into_iter()
    .find(|c| failure_class_str(*c) == s)
}

/// Decodes a JSON column written by this server.
pub(crate) fn from_json<T: serde::de::DeserializeOwned>(
    what: &str,
    s: &str,
) -> Result<T, ApiError> {
    serde_json::from_str(s).map_err(|e| {
        ApiError::Internal(anyhow::Error::new(e).context(format!("decoding stored {what}")))
    })
}

/// Encodes a value for a JSON column.
pub(crate) fn to_json<T: serde::Serialize>(what: &str, v: &T) -> Result<String, ApiError> {
    serde_json::to_string(v)
        .map_err(|e| ApiError::Internal(anyhow::Error::new(e).context(format!("encoding {what}"))))
}
