//! The calibrator: every second, steps each running calibration
//! ([`crate::queries::calibration::advance`]): scores the points whose sweeps finished
//! and queues the next ones. One task per server, so proposals never race; a failed
//! step is logged (a failed proposal also shown as the calibration's note) and retried
//! at the next tick.

use crate::state::AppState;
use crate::store;
use tokio_util::sync::CancellationToken;

/// Steps the calibrations every `reaper_every_s` until `shutdown`.
pub async fn run_until_stopped(state: AppState, shutdown: CancellationToken) -> anyhow::Result<()> {
    crate::periodic::every(state.config.reaper_every(), shutdown, || async {
        if let Err(e) = step_all(&state).await {
            tracing::error!(error = ?e, "calibration pass failed");
        }
    })
    .await;
    Ok(())
}

/// One step of every calibration with one to take ([`store::calibrations::to_step`]).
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
