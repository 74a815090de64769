//! The calibrator: every second, steps each running calibration
//! ([`crate::queries::calibration::advance`]): scores the points whose sweeps finished
//! and queues the next ones. One task per server, so proposals never race; a failed
//! step is logged (and shown as the calibration's note) and retried at the next tick.

use crate::state::AppState;
use crate::store;
use tokio::time::MissedTickBehavior;
use tokio_util::sync::CancellationToken;

/// Steps the running calibrations every `reaper_every_s` until `shutdown`.
pub async fn run_until_stopped(state: AppState, shutdown: CancellationToken) -> anyhow::Result<()> {
    let mut tick = tokio::time::interval(state.config.reaper_every());
    tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => return Ok(()),
            _ = tick.tick() => {}
        }
        if let Err(e) = step_all(&state).await {
            tracing::error!(error = ?e, "calibration pass failed");
        }
    }
}

/// One step of every running calibration.
pub async fn step_all(state: &AppState) -> anyhow::Result<()> {
    let ids = {
        let mut conn = state.db.reader.acquire().await?;
        store::calibrations::to_step(&mut conn).await?
    };
    for id in ids {
        if let Err(e) = crate::queries::calibration::advance(state, id).await {
            tracing::warn!(calibration_id = id, error = %e, "calibration step failed");
        }
    }
    Ok(())
}
