//! Statistics and CSV downloads of a sweep: `GET /sweeps/{id}/stats` (JSON) and
//! `results.csv` (one row per run), `timeseries.csv` (one row per run per output,
//! streamed), `stats.csv` (one row per cell per output).
//!
//! Column orders come from [`raftsweep_api::columns`]; row orders are by run id then
//! output index, and by cell position then output index. Statistics are folded on read
//! (see [`crate::domain::stats`] for why they are not stored).

use crate::csv_out::{self, CellColumns, ChunkWriter};
use crate::error::ApiError;
use crate::extract::{AppPath, AppQuery, Peer};
use crate::queries::stats::{cell_columns, compute_stats, known_metric, pool_param, sweep_cells};
use crate::queries::streaming::{
    ExportError, channel_body, csv_response, finish_export, finish_export_blocking,
};
use crate::state::AppState;
use crate::store;
use axum::Router;
use axum::body::Body;
use axum::extract::State;
use axum::response::Response;
use axum::routing::get;
use futures_util::TryStreamExt;
use raftsweep_api::types::SweepStats;
use raftsweep_api::{Problem, columns};
use sqlx::SqliteConnection;
use sqlx::sqlite::LockedSqliteHandle;
use std::collections::HashMap;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/sweeps/{id}/stats", get(get_stats))
        .route("/sweeps/{id}/results.csv", get(results_csv))
        .route("/sweeps/{id}/timeseries.csv", get(timeseries_csv))
        .route("/sweeps/{id}/stats.csv", get(stats_csv))
}

/// Per cell and output index: seeds counted and mean, min, max, std of every metric,
/// over the current attempts of every run but the failed and cancelled ones (live while
/// the sweep runs, and still there while it is paused).
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/stats", tag = "exports",
    params(("id" = i64, Path, description = "Sweep id"), StatsQuery),
    responses(
        (status = 200, body = SweepStats),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Unknown metric", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_stats(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppQuery(q): AppQuery<StatsQuery>,
) -> Result<axum::Json<SweepStats>, ApiError> {
    let keep = q.metrics()?;
    let pool = pool_param(q.pool.as_deref())?;
    Ok(axum::Json(compute_stats(&state, id, keep, pool).await?.0))
}

/// `GET /sweeps/{id}/stats?metric=…`.
#[derive(Debug, Default, serde::Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct StatsQuery {
    /// Only these metrics in each point (comma-separated, e.g. `domain_count,perimeter_R`);
    /// `metrics` still lists every one. A figure of one metric needs a twentieth of the
    /// bytes.
    pub metric: Option<String>,
    /// `sweep` (default): each cell's own runs; `identity`: every sweep's runs of a cell
    /// with the same identity, one per seed.
    pub pool: Option<String>,
}

impl StatsQuery {
    /// The metrics asked for, each checked; `None` for all.
    fn metrics(&self) -> Result<Option<Vec<&'static str>>, ApiError> {
        let Some(list) = self.metric.as_deref().filter(|s| !s.is_empty()) else {
            return Ok(None);
        };
        list.split(',')
            .map(|m| known_metric(m.trim()))
            .collect::<Result<Vec<_>, _>>()
            .map(Some)
    }
}

/// One row per run per output index (current attempts), by run id then output index.
/// Streamed from one reader connection in ~64 KiB chunks.
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/timeseries.csv", tag = "exports",
    params(("id" = i64, Path, description = "Sweep id")),
    responses(
        (status = 200, description = "text/csv; header = api::columns::timeseries_header()", content_type = "text/csv"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 429, description = "This client already has two downloads open (Retry-After)", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Every export connection is busy (Retry-After)", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn timeseries_csv(
    State(state): State<AppState>,
    peer: Peer,
    AppPath(id): AppPath<i64>,
) -> Result<Response, ApiError> {
    let slot = state.downloads.take(peer.addr())?;
    let mut conn = state.db.exports.acquire().await?;
    let cells = cell_columns(&sweep_cells(&mut conn, id).await?)?;
    let (tx, body) = channel_body();
    let rt = tokio::runtime::Handle::current();
    tokio::task::spawn_blocking(move || {
        let _slot = slot;
        let mut w = ChunkWriter::new(tx);
        let r = rt
            .block_on(conn.lock_handle())
            .map_err(ExportError::from)
            .and_then(|mut handle| write_timeseries(&mut handle, id, &cells, &mut w));
        finish_export_blocking(w, r, id, "timeseries.csv");
    });
    Ok(csv_response(body, id, "timeseries.csv"))
}

/// Formats the time series into `w`, on a blocking thread (a bulk scan, see
/// [`store::raw`]); flushing waits while the client is slow, so memory stays flat.
fn write_timeseries(
    handle: &mut LockedSqliteHandle<'_>,
    sweep_id: i64,
    cells: &HashMap<i64, CellColumns>,
    w: &mut ChunkWriter,
) -> Result<(), ExportError> {
    csv_out::push_header(&mut w.buf, &columns::timeseries_header());
    let mut prefix = Vec::new();
    let mut prefix_run = None;
    let mut stopped: Option<ExportError> = None;
    store::samples::scan_sweep_timeseries(handle, sweep_id, |row| {
        if prefix_run != Some(row.run_id) {
            let Some(cell) = cells.get(&row.cell_id) else {
                let e = anyhow::anyhow!("run {} has no cell", row.run_id);
                stopped = Some(ExportError::Failed(e));
                return false;
            };
            prefix = cell.run_prefix(sweep_id, row.run_id, row.seed);
            prefix_run = Some(row.run_id);
        }
        w.buf.extend_from_slice(&prefix);
        csv_out::push_int(&mut w.buf, row.output_index);
        csv_out::push_sample(&mut w.buf, &row.sample);
        csv_out::end_row(&mut w.buf);
        match w.maybe_flush_blocking() {
            Ok(()) => true,
            Err(e) => {
                stopped = Some(e.into());
                false
            }
        }
    })?;
    stopped.map_or(Ok(()), Err)
}

/// One row per run by id: parameters, level, outcome (state, attempts_used, outputs,
/// wall_s, error, reused_from) and the last sample's metrics (`final_*`).
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/results.csv", tag = "exports",
    params(("id" = i64, Path, description = "Sweep id")),
    responses(
        (status = 200, description = "text/csv; header = api::columns::results_header()", content_type = "text/csv"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 429, description = "This client already has two downloads open (Retry-After)", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Every export connection is busy (Retry-After)", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn results_csv(
    State(state): State<AppState>,
    peer: Peer,
    AppPath(id): AppPath<i64>,
) -> Result<Response, ApiError> {
    let slot = state.downloads.take(peer.addr())?;
    let mut conn = state.db.exports.acquire().await?;
    let cells = cell_columns(&sweep_cells(&mut conn, id).await?)?;
    let (tx, body) = channel_body();
    tokio::spawn(async move {
        let _slot = slot;
        let mut w = ChunkWriter::new(tx);
        let r = write_results(&mut conn, id, &cells, &mut w).await;
        finish_export(w, r, id, "results.csv").await;
    });
    Ok(csv_response(body, id, "results.csv"))
}

async fn write_results(
    conn: &mut SqliteConnection,
    sweep_id: i64,
    cells: &HashMap<i64, CellColumns>,
    w: &mut ChunkWriter,
) -> Result<(), ExportError> {
    csv_out::push_header(&mut w.buf, &columns::results_header());
    let metrics = columns::metrics();
    let mut rows = store::samples::stream_sweep_results(conn, sweep_id);
    while let Some(row) = rows.try_next().await? {
        let cell = cells.get(&row.cell_id).ok_or_else(|| {
            ExportError::Failed(anyhow::anyhow!("run {} has no cell", row.run_id))
        })?;
        let b = &mut w.buf;
        b.extend_from_slice(&cell.run_prefix(sweep_id, row.run_id, row.seed));
        csv_out::push_text(b, row.state.as_str());
        b.push(b',');
        csv_out::push_int(b, row.attempts_used);
        b.push(b',');
        csv_out::push_int(b, row.outputs);
        b.push(b',');
        csv_out::push_number(b, row.wall_s);
        b.push(b',');
        csv_out::push_text(b, row.error.as_deref().unwrap_or(""));
        b.push(b',');
        if let Some(source) = row.reused_from {
            csv_out::push_int(b, source);
        }
        for m in &metrics {
            b.push(b',');
            if let Some(x) = row.last.as_ref().and_then(|s| columns::metric(s, m)) {
                csv_out::push_number(b, x);
            }
        }
        csv_out::end_row(b);
        w.maybe_flush().await?;
    }
    Ok(())
}

/// `?pool=` alone.
#[derive(Debug, Default, serde::Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct PoolQuery {
    /// `sweep` (default): each cell's own runs; `identity`: every sweep's runs of a cell
    /// with the same identity, one per seed.
    pub pool: Option<String>,
}

/// One row per cell per output index, by cell position then output index: parameters,
/// level, output_index, t_s, n_seeds, then `{metric}_{mean,min,max,std}` (std empty for
/// one seed).
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/stats.csv", tag = "exports",
    params(("id" = i64, Path, description = "Sweep id"), PoolQuery),
    responses(
        (status = 200, description = "text/csv; header = api::columns::stats_header()", content_type = "text/csv"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn stats_csv(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppQuery(q): AppQuery<PoolQuery>,
) -> Result<Response, ApiError> {
    let pool = pool_param(q.pool.as_deref())?;
    let (stats, cells) = compute_stats(&state, id, None, pool).await?;
    let cols = cell_columns(&cells)?;
    let by_key: HashMap<&str, &CellColumns> = cols.values().map(|c| (c.key.as_str(), c)).collect();
    let metrics = columns::metrics();
    let mut b = Vec::new();
    csv_out::push_header(&mut b, &columns::stats_header());
    for cell in &stats.cells {
        let prefix = by_key
            .get(cell.cell_id.as_str())
            .map(|c| c.cell_prefix(id))
            .ok_or_else(|| ApiError::Internal(anyhow::anyhow!("cell {} vanished", cell.cell_id)))?;
        for p in &cell.points {
            b.extend_from_slice(&prefix);
            csv_out::push_int(&mut b, p.output_index);
            b.push(b',');
            csv_out::push_number(&mut b, p.t_s);
            b.push(b',');
            csv_out::push_int(&mut b, p.n_seeds);
            for m in &metrics {
                match p.metrics.get(*m) {
                    Some(s) => {
                        for x in [Some(s.mean), Some(s.min), Some(s.max), s.std] {
                            b.push(b',');
                            if let Some(x) = x {
                                csv_out::push_number(&mut b, x);
                            }
                        }
                    }
                    None => b.extend_from_slice(b",,,,"),
                }
            }
            csv_out::end_row(&mut b);
        }
    }
    Ok(csv_response(Body::from(b), id, "stats.csv"))
}
