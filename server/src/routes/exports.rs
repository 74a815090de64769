//! Statistics and CSV downloads of a sweep: `GET /sweeps/{id}/stats` (JSON) and
//! `results.csv` (one row per run), `timeseries.csv` (one row per run per output,
//! streamed), `stats.csv` (one row per cell per output).
//!
//! Column orders come from [`raftsweep_api::columns`]; row orders are by run id then
//! output index, and by cell position then output index. Statistics are folded on read
//! (see [`crate::domain::stats`] for why they are not stored).

use super::from_json;
use crate::csv_out::{self, CellColumns, ChunkWriter, Disconnected, TEXT_CSV};
use crate::domain::stats::StatsFold;
use crate::error::ApiError;
use crate::extract::{AppPath, AppQuery};
use crate::state::AppState;
use crate::store;
use crate::store::cells::CellRow;
use axum::Router;
use axum::body::Body;
use axum::extract::State;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use bytes::Bytes;
use futures_util::TryStreamExt;
use raftsweep_api::spec::Cell;
use raftsweep_api::types::{CellStats, StatsPoint, SweepStats};
use raftsweep_api::{Problem, columns};
use sqlx::SqliteConnection;
use sqlx::sqlite::LockedSqliteHandle;
use std::collections::HashMap;
use tokio::sync::mpsc;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/sweeps/{id}/stats", get(get_stats))
        .route("/sweeps/{id}/results.csv", get(results_csv))
        .route("/sweeps/{id}/timeseries.csv", get(timeseries_csv))
        .route("/sweeps/{id}/stats.csv", get(stats_csv))
}

/// The cells of sweep `id` by position, or 404.
pub(crate) async fn sweep_cells(
    conn: &mut SqliteConnection,
    id: i64,
) -> Result<Vec<CellRow>, ApiError> {
    super::ensure_sweep(conn, id).await?;
    Ok(store::cells::list_cells(conn, id).await?)
}

/// The CSV columns of each cell by cell id.
fn cell_columns(cells: &[CellRow]) -> Result<HashMap<i64, CellColumns>, ApiError> {
    cells
        .iter()
        .map(|c| {
            let cell: Cell = from_json("cell", &c.cell_json)?;
            Ok((c.id, CellColumns::new(c.cell_key.clone(), &cell)))
        })
        .collect()
}

/// Folds the statistics of sweep `id` in one read transaction, of the metrics `only`
/// (every metric when `None`).
pub(crate) async fn compute_stats(
    state: &AppState,
    id: i64,
    only: Option<Vec<&'static str>>,
) -> Result<(SweepStats, Vec<CellRow>), ApiError> {
    let mut tx = state.db.reader.begin().await?;
    let cells = sweep_cells(&mut tx, id).await?;
    let counts: HashMap<i64, (i64, i64)> = store::cells::cell_run_counts(&mut tx, id)
        .await?
        .into_iter()
        .map(|(cell, total, succeeded)| (cell, (total, succeeded)))
        .collect();
    // The fold reads every sample of the sweep: a bulk scan on a blocking thread, in the
    // same read transaction as the cells and counts.
    let rt = tokio::runtime::Handle::current();
    let (tx, fold) = tokio::task::spawn_blocking(move || {
        let mut fold = only.map_or_else(StatsFold::<i64>::new, StatsFold::of);
        let scanned = rt.block_on(tx.lock_handle()).and_then(|mut handle| {
            store::samples::scan_stats_samples(&mut handle, id, |row| {
                fold.push(row.cell_id, row.output_index, &row.sample)
            })
        });
        (tx, scanned.map(|()| fold))
    })
    .await
    .map_err(|e| ApiError::Internal(anyhow::Error::new(e).context("statistics scan")))?;
    let fold = fold?;
    tx.commit().await?;
    let mut points: HashMap<i64, Vec<StatsPoint>> = HashMap::new();
    for (cell, point) in fold.finish() {
        points.entry(cell).or_default().push(point);
    }
    let stats = SweepStats {
        sweep_id: id,
        metrics: columns::metrics().into_iter().map(String::from).collect(),
        cells: cells
            .iter()
            .map(|c| {
                let (total, succeeded) = counts.get(&c.id).copied().unwrap_or((0, 0));
                let cell: Cell = from_json("cell", &c.cell_json)?;
                Ok(CellStats {
                    cell_id: c.cell_key.clone(),
                    model: cell.solver.model,
                    level: cell.solver.level,
                    line_tension_scale: cell.solver.line_tension_k(),
                    eta_lo_pa_s_m: c.eta_lo_pa_s_m,
                    eta_ld_pa_s_m: c.eta_ld_pa_s_m,
                    line_tension_pn: c.line_tension_pn,
                    seeds_total: total.max(0) as u64,
                    seeds_succeeded: succeeded.max(0) as u64,
                    points: points.remove(&c.id).unwrap_or_default(),
                })
            })
            .collect::<Result<_, ApiError>>()?,
    };
    Ok((stats, cells))
}

/// Per cell and output index: seeds counted and mean, min, max, std of every metric,
/// over the current attempts of running and succeeded runs (live while the sweep runs).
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
    Ok(axum::Json(compute_stats(&state, id, keep).await?.0))
}

/// `GET /sweeps/{id}/stats?metric=…`.
#[derive(Debug, Default, serde::Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
pub struct StatsQuery {
    /// Only these metrics in each point (comma-separated, e.g. `domain_count,perimeter_R`);
    /// `metrics` still lists every one. A figure of one metric needs a twentieth of the
    /// bytes.
    pub metric: Option<String>,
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

/// `name` as one of [`columns::metrics`], or a 422 naming the `metric` parameter.
pub(crate) fn known_metric(name: &str) -> Result<&'static str, ApiError> {
    let all = columns::metrics();
    all.iter().copied().find(|a| *a == name).ok_or_else(|| {
        ApiError::field(
            "metric",
            format!("unknown metric {name:?}; one of: {}", all.join(", ")),
        )
    })
}

/// A CSV attachment reply.
pub(crate) fn csv_response(body: Body, sweep_id: i64, file: &str) -> Response {
    let mut resp = body.into_response();
    let h = resp.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(TEXT_CSV));
    if let Ok(v) =
        HeaderValue::from_str(&format!("attachment; filename=\"sweep-{sweep_id}-{file}\""))
    {
        h.insert(header::CONTENT_DISPOSITION, v);
    }
    resp
}

/// A body fed by a producer task through a small bounded channel.
pub(crate) fn channel_body() -> (mpsc::Sender<Result<Bytes, std::io::Error>>, Body) {
    let (tx, rx) = mpsc::channel::<Result<Bytes, std::io::Error>>(4);
    let stream = futures_util::stream::unfold(rx, |mut rx| async move {
        rx.recv().await.map(|item| (item, rx))
    });
    (tx, Body::from_stream(stream))
}

/// Why an export stopped early.
pub(crate) enum ExportError {
    Disconnected,
    Failed(anyhow::Error),
}

impl From<Disconnected> for ExportError {
    fn from(_: Disconnected) -> Self {
        ExportError::Disconnected
    }
}

impl From<sqlx::Error> for ExportError {
    fn from(e: sqlx::Error) -> Self {
        ExportError::Failed(anyhow::Error::new(e).context("reading the export"))
    }
}

/// Ends a producer: flushes on success, aborts the body on failure.
async fn finish_export(mut w: ChunkWriter, r: Result<(), ExportError>, sweep_id: i64, file: &str) {
    let r = match r {
        Ok(()) => w.flush().await.map_err(ExportError::from),
        Err(e) => Err(e),
    };
    if let Some(e) = log_export(r, sweep_id, file) {
        w.fail(&e).await;
    }
}

/// [`finish_export`] on a blocking thread.
pub(crate) fn finish_export_blocking(
    mut w: ChunkWriter,
    r: Result<(), ExportError>,
    sweep_id: i64,
    file: &str,
) {
    let r = match r {
        Ok(()) => w.flush_blocking().map_err(ExportError::from),
        Err(e) => Err(e),
    };
    if let Some(e) = log_export(r, sweep_id, file) {
        w.fail_blocking(&e);
    }
}

/// Logs how an export ended; the error when the body must be aborted.
fn log_export(r: Result<(), ExportError>, id: i64, file: &str) -> Option<anyhow::Error> {
    match r {
        Ok(()) => tracing::debug!(id, file, "export sent"),
        Err(ExportError::Disconnected) => {
            tracing::info!(id, file, "export abandoned by the client")
        }
        Err(ExportError::Failed(e)) => {
            tracing::error!(id, file, error = ?e, "export failed");
            return Some(e);
        }
    }
    None
}

/// One row per run per output index (current attempts), by run id then output index.
/// Streamed from one reader connection in ~64 KiB chunks.
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/timeseries.csv", tag = "exports",
    params(("id" = i64, Path, description = "Sweep id")),
    responses(
        (status = 200, description = "text/csv; header = api::columns::timeseries_header()", content_type = "text/csv"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn timeseries_csv(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
) -> Result<Response, ApiError> {
    let mut conn = state.db.reader.acquire().await?;
    let cells = cell_columns(&sweep_cells(&mut conn, id).await?)?;
    let (tx, body) = channel_body();
    let rt = tokio::runtime::Handle::current();
    tokio::task::spawn_blocking(move || {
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
/// wall_s, error) and the last sample's metrics (`final_*`).
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/results.csv", tag = "exports",
    params(("id" = i64, Path, description = "Sweep id")),
    responses(
        (status = 200, description = "text/csv; header = api::columns::results_header()", content_type = "text/csv"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn results_csv(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
) -> Result<Response, ApiError> {
    let mut conn = state.db.reader.acquire().await?;
    let cells = cell_columns(&sweep_cells(&mut conn, id).await?)?;
    let (tx, body) = channel_body();
    tokio::spawn(async move {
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

/// One row per cell per output index, by cell position then output index: parameters,
/// level, output_index, t_s, n_seeds, then `{metric}_{mean,min,max,std}` (std empty for
/// one seed).
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/stats.csv", tag = "exports",
    params(("id" = i64, Path, description = "Sweep id")),
    responses(
        (status = 200, description = "text/csv; header = api::columns::stats_header()", content_type = "text/csv"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn stats_csv(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
) -> Result<Response, ApiError> {
    let (stats, cells) = compute_stats(&state, id, None).await?;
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
