//! The lease ledger: the one place where an attempt ends, whoever ends it (the worker's
//! `complete`, `fail` or `release`, or the reaper for an expired lease).
//!
//! Ending an attempt is four writes in the caller's transaction, always in this order:
//! the fenced update of the run (`state = 'running' AND lease_token = ?`: a stale token
//! writes nothing and is reported as [`Ended::Stale`]), the attempt's record, the
//! checkpoint of a run that succeeded (it has served), and the sweep's completion once
//! the run is terminal. The callers decide the outcome and where the run goes next
//! (`domain::states`); the ledger only writes it. Rejected: each caller writing the
//! four steps itself, which let their order and their completeness drift apart.

use crate::store;
use crate::store::attempts::AttemptEnd;
use crate::store::runs::{LeaseEnd, LeasedRun};
use raftsweep_api::types::{AttemptOutcome, FailureClass};
use sqlx::SqliteConnection;

/// The lease whose attempt ends.
#[derive(Clone, Copy, Debug)]
pub struct Lease<'a> {
    pub run_id: i64,
    pub sweep_id: i64,
    pub attempt: i64,
    pub token: &'a str,
}

impl<'a> Lease<'a> {
    /// The lease `token` of run `run_id` as the fenced lookup found it.
    pub fn of(run_id: i64, run: &LeasedRun, token: &'a str) -> Self {
        Self {
            run_id,
            sweep_id: run.sweep_id,
            attempt: run.current_attempt,
            token,
        }
    }
}

/// How the attempt ends.
#[derive(Clone, Debug)]
pub enum Outcome<'a> {
    /// Every output is stored: the run succeeds with this summary.
    Succeeded {
        summary_json: &'a str,
        /// The solver's wall time at its last sample, if known.
        wall_s: Option<f64>,
    },
    /// Failed, released, cancelled or expired: the attempt's record, and where the run
    /// goes (`run.state`: queued, retry_wait, failed or cancelled).
    Ended {
        outcome: AttemptOutcome,
        error_class: Option<FailureClass>,
        /// The attempt's own error (or release reason).
        error: Option<&'a str>,
        run: LeaseEnd<'a>,
    },
}

/// What [`end_attempt`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ended {
    /// The token was not current: nothing was written.
    Stale,
    /// The attempt ended; `sweep_completed` if it was the sweep's last unfinished run.
    Done { sweep_completed: bool },
}

/// Ends the attempt of `lease` with `outcome` at `now_ms`, in the caller's transaction.
pub async fn end_attempt(
    tx: &mut SqliteConnection,
    lease: Lease<'_>,
    outcome: &Outcome<'_>,
    now_ms: i64,
) -> sqlx::Result<Ended> {
    let (fenced, record, terminal) = match outcome {
        Outcome::Succeeded {
            summary_json,
            wall_s,
        } => {
            let fenced = store::runs::succeed_run(
                tx,
                lease.run_id,
                lease.token,
                summary_json,
                *wall_s,
                now_ms,
            )
            .await?;
            let record = AttemptEnd {
                outcome: AttemptOutcome::Succeeded,
                error_class: None,
                error: None,
                now_ms,
            };
            (fenced, record, true)
        }
        Outcome::Ended {
            outcome,
            error_class,
            error,
            run,
        } => {
            let fenced = store::runs::end_lease(tx, lease.run_id, lease.token, run).await?;
            let record = AttemptEnd {
                outcome: *outcome,
                error_class: *error_class,
                error: *error,
                now_ms,
            };
            (fenced, record, run.state.is_terminal())
        }
    };
    if !fenced {
        return Ok(Ended::Stale);
    }
    store::attempts::end_attempt(tx, lease.run_id, lease.attempt, &record).await?;
    if matches!(outcome, Outcome::Succeeded { .. }) {
        store::checkpoints::delete_checkpoint(tx, lease.run_id).await?;
    }
    let sweep_completed =
        terminal && store::sweeps::complete_sweep_if_done(tx, lease.sweep_id, now_ms).await?;
    if sweep_completed {
        tracing::info!(sweep_id = lease.sweep_id, "sweep completed");
    }
    Ok(Ended::Done { sweep_completed })
}
