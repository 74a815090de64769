//! Operations: `/healthz` (the process answers), `/readyz` (the database answers),
//! `/metrics` (Prometheus text). `/api/v1/openapi.json` is served by
//! [`crate::openapi`], which reads every route's annotations.

use crate::domain::time::now_ms;
use crate::error::ApiError;
use crate::metrics::Gauges;
use crate::state::AppState;
use crate::store;
use axum::Router;
use axum::extract::State;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use raftsweep_api::Problem;
use raftsweep_api::types::Health;
use std::time::Duration;

/// How long `/readyz` waits for the database.
const READY_TIMEOUT: Duration = Duration::from_secs(2);

/// Routes outside `/api/v1`.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
}

fn health(status: &str) -> Health {
    Health {
        status: status.into(),
        version: env!("CARGO_PKG_VERSION").into(),
    }
}

/// The process is up.
#[utoipa::path(get, path = "/healthz", tag = "ops", responses((status = 200, body = Health)))]
pub async fn healthz() -> axum::Json<Health> {
    axum::Json(health("ok"))
}

/// The database answers a `SELECT 1` on a reader connection.
#[utoipa::path(
    get, path = "/readyz", tag = "ops",
    responses(
        (status = 200, body = Health),
        (status = 503, body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn readyz(State(state): State<AppState>) -> Result<axum::Json<Health>, ApiError> {
    let probe = async {
        let mut conn = state.db.reader.acquire().await?;
        store::ping(&mut conn).await
    };
    match tokio::time::timeout(READY_TIMEOUT, probe).await {
        Ok(Ok(())) => Ok(axum::Json(health("ready"))),
        Ok(Err(e)) => Err(ApiError::Unavailable(format!("database: {e}"))),
        Err(_) => Err(ApiError::Unavailable(format!(
            "database did not answer within {READY_TIMEOUT:?}"
        ))),
    }
}

/// Prometheus text exposition.
#[utoipa::path(
    get, path = "/metrics", tag = "ops",
    responses((status = 200, description = "Prometheus text format 0.0.4", content_type = "text/plain"))
)]
pub async fn metrics(State(state): State<AppState>) -> Result<Response, ApiError> {
    let mut conn = state.db.reader.acquire().await?;
    let mut gauges = Gauges::default();
    for (s, n) in store::runs::count_runs_by_state(&mut conn).await? {
        gauges.runs_by_state.push((s, n.max(0) as u64));
    }
    let seen_since = now_ms() - 3 * crate::domain::time::millis(state.config.lease_ttl());
    gauges.workers = store::workers::count_workers_seen_since(&mut conn, seen_since)
        .await?
        .max(0) as u64;
    gauges.workers_last_minute =
        store::workers::count_workers_seen_since(&mut conn, now_ms() - 60_000)
            .await?
            .max(0) as u64;
    gauges.sweeps = store::sweeps::count_sweeps(&mut conn).await?.max(0) as u64;
    gauges.sweep_runs = store::runs::unfinished_runs_by_sweep(&mut conn).await?;
    gauges.oldest_claimable_s = store::runs::oldest_claimable_ms(&mut conn, now_ms())
        .await?
        .map_or(0.0, |ms| ms.max(0) as f64 / 1000.0);
    drop(conn);
    let mut resp = state.metrics.render(&gauges).into_response();
    resp.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
    );
    Ok(resp)
}
