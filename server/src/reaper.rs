//! The reaper: takes back runs whose lease expired (the worker crashed or lost
//! contact). Each expired attempt is kept with outcome `expired`; the run waits for a
//! retry with backoff while attempts remain, fails once they are spent (its error names
//! the expired attempts), and is cancelled if its sweep was.

use crate::domain::backoff::retry_backoff_ms;
use crate::domain::states::{AttemptFailure, after_failure};
use crate::domain::time::now_ms;
use crate::ledger;
use crate::metrics::Metrics;
use crate::state::AppState;
use crate::store;
use crate::store::runs::LeaseEnd;
use anyhow::Context;
use raftsweep_api::types::{AttemptOutcome, RunState};
use tokio_util::sync::CancellationToken;

/// Runs a reaper pass every `reaper_every_s` until `shutdown` is cancelled.
pub async fn run_until_stopped(state: AppState, shutdown: CancellationToken) -> anyhow::Result<()> {
    crate::periodic::every(state.config.reaper_every(), shutdown, || async {
        if let Err(e) = reap_expired_leases(&state).await {
            tracing::error!(error = ?e, "reaper pass failed");
        }
        if let Err(e) = collect_checkpoints(&state).await {
            tracing::error!(error = ?e, "checkpoint collection failed");
        }
        if let Err(e) = collect_snapshot_files(&state).await {
            tracing::error!(error = ?e, "snapshot file collection failed");
        }
    })
    .await;
    Ok(())
}

/// Drops the checkpoints of runs that were cancelled (or succeeded, should `complete`
/// have missed one) and removes their files, then removes the checkpoint files no row
/// names (replaced, dropped at success, or left by an upload cut off); how many files
/// were removed.
pub async fn collect_checkpoints(state: &AppState) -> anyhow::Result<u64> {
    let files = &state.db.checkpoints;
    let dropped = {
        let mut conn = state
            .db
            .writer
            .acquire()
            .await
            .context("checkpoints: acquire")?;
        store::checkpoints::collect_garbage(&mut conn).await?
    };
    let orphans = files
        .orphans(|| async {
            let mut conn = state
                .db
                .reader
                .acquire()
                .await
                .context("checkpoint files: acquire")?;
            anyhow::Ok(store::checkpoints::referenced_files(&mut conn).await?)
        })
        .await?;
    let mut removed = 0;
    for name in dropped.iter().chain(&orphans) {
        match files.remove(name).await {
            Ok(()) => removed += 1,
            Err(e) => {
                tracing::warn!(file = %name, error = %e, "could not remove a checkpoint file")
            }
        }
    }
    if removed > 0 {
        tracing::debug!(
            dropped = dropped.len(),
            orphans = orphans.len(),
            "checkpoint files removed"
        );
    }
    Ok(removed)
}

/// Removes the snapshot files no row names (replaced by a later attempt's upload, or
/// left by an upload cut off); how many.
pub async fn collect_snapshot_files(state: &AppState) -> anyhow::Result<u64> {
    let files = &state.db.snapshots;
    let orphans = files
        .orphans(|| async {
            let mut conn = state
                .db
                .reader
                .acquire()
                .await
                .context("snapshot files: acquire")?;
            anyhow::Ok(store::snapshots::referenced_files(&mut conn).await?)
        })
        .await?;
    let mut removed = 0;
    for name in &orphans {
        match files.remove(name).await {
            Ok(()) => removed += 1,
            Err(e) => tracing::warn!(file = %name, error = %e, "could not remove a snapshot file"),
        }
    }
    Ok(removed)
}

/// One pass, in one write transaction; how many leases it took back.
pub async fn reap_expired_leases(state: &AppState) -> anyhow::Result<usize> {
    let now = now_ms();
    let mut tx = state.db.writer.begin().await.context("reaper: begin")?;
    let expired = store::runs::find_expired_runs(&mut tx, now).await?;
    if expired.is_empty() {
        return Ok(0);
    }
    let mut requeued = false;
    for run in &expired {
        let used = run.attempts_used.max(0) as u32;
        let next = after_failure(
            AttemptFailure::LeaseExpired,
            used,
            run.max_attempts.max(0) as u32,
            run.sweep_state,
        );
        let error = match next {
            RunState::Failed => {
                // The earlier expired attempts, and this one (still recorded as running).
                let mut lost = store::attempts::expired_attempts(&mut tx, run.id).await?;
                lost.push(run.current_attempt);
                let list: Vec<String> = lost.iter().map(i64::to_string).collect();
                Some(format!(
                    "lease expired on attempt{} {} of {}; giving up",
                    if lost.len() == 1 { "" } else { "s" },
                    list.join(", "),
                    run.max_attempts
                ))
            }
            RunState::RetryWait => Some(format!("attempt {}: lease expired", run.current_attempt)),
            _ => None,
        };
        let not_before = (next == RunState::RetryWait)
            .then(|| now + retry_backoff_ms(state.config.retry_backoff(), used));
        let lease = ledger::Lease {
            run_id: run.id,
            sweep_id: run.sweep_id,
            attempt: run.current_attempt,
            token: &run.lease_token,
        };
        let outcome = ledger::Outcome::Ended {
            outcome: AttemptOutcome::Expired,
            error_class: None,
            error: Some("lease expired"),
            run: LeaseEnd {
                state: next,
                not_before_ms: not_before,
                error: error.as_deref(),
                refund_attempt: false,
                now_ms: now,
            },
        };
        // Found in this transaction, so the token is current.
        ledger::end_attempt(&mut tx, lease, &outcome, now).await?;
        requeued |= next == RunState::RetryWait;
        tracing::info!(
            run_id = run.id,
            sweep_id = run.sweep_id,
            attempt = run.current_attempt,
            worker_id = run.worker_id,
            next = next.as_str(),
            "lease expired"
        );
    }
    tx.commit().await.context("reaper: commit")?;
    Metrics::inc(&state.metrics.reaped_leases, expired.len() as u64);
    if requeued {
        state.wake_claimers();
    }
    Ok(expired.len())
}
