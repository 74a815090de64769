//! `/runs/{id}`: one run with its attempts and provenance, and its time series (JSON,
//! or CSV for `Accept: text/csv` / `?format=csv`), readable while it runs.

use crate::csv_out::{self, CellColumns, ChunkWriter, TEXT_CSV};
use crate::domain::time::rfc3339;
use crate::error::ApiError;
use crate::extract::{AppPath, AppQuery};
use crate::queries::streaming::{ExportError, channel_body, finish_export_blocking};
use crate::queries::{from_json, snapshot_view};
use crate::state::AppState;
use crate::store;
use axum::Router;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use raftsweep_api::spec::Cell;
use raftsweep_api::types::{AttemptView, Progress, RunView, SnapshotList, TimeSeries};
use raftsweep_api::{Dimensionless, Problem, columns};
use serde::Deserialize;
use serde_json::Value;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/runs/{id}", get(get_run))
        .route("/runs/{id}/timeseries", get(get_timeseries))
        .route("/runs/{id}/snapshots", get(get_snapshots))
        // Its PUT is the worker's (`routes::workers`).
        .route(
            "/runs/{id}/snapshots/{index}/{kind}",
            get(get_snapshot_file),
        )
}

/// The run's snapshot times and the snapshots stored for them (a reused run's are its
/// source's), each with the paths of its PNG and VTU.
#[utoipa::path(
    get, path = "/api/v1/runs/{id}/snapshots", tag = "runs",
    params(("id" = i64, Path, description = "Run id")),
    responses(
        (status = 200, body = SnapshotList),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_snapshots(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
) -> Result<axum::Json<SnapshotList>, ApiError> {
    let mut tx = state.db.reader.begin().await?;
    let row = store::runs::get_run(&mut tx, id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no run {id}")))?;
    let rows = store::snapshots::list(&mut tx, id).await?;
    tx.commit().await?;
    let cell: Cell = from_json("cell", &row.cell_json)?;
    Ok(axum::Json(SnapshotList {
        run_id: id,
        snapshot_times_s: cell.solver.snapshot_times_s,
        snapshots: rows.iter().map(|r| snapshot_view(id, r)).collect(),
    }))
}

/// One file of a run's snapshot: `png` (rendered, with colour bar and time) or `vtu`
/// (ParaView), streamed from the file beside the database.
#[utoipa::path(
    get, path = "/api/v1/runs/{id}/snapshots/{index}/{kind}", tag = "runs",
    params(
        ("id" = i64, Path, description = "Run id"),
        ("index" = u32, Path, description = "Position in the run's snapshot_times_s"),
        ("kind" = String, Path, description = "png or vtu"),
    ),
    responses(
        (status = 200, description = "image/png or application/xml"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Not png or vtu", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_snapshot_file(
    State(state): State<AppState>,
    AppPath((id, index, kind)): AppPath<(i64, u32, String)>,
) -> Result<Response, ApiError> {
    use store::snapshots::SnapshotKind;
    let Some(kind) = SnapshotKind::parse(&kind) else {
        return Err(ApiError::field("kind", "must be png or vtu".to_string()));
    };
    let rows = {
        let mut conn = state.db.reader.acquire().await?;
        store::snapshots::list(&mut conn, id).await?
    };
    let file = rows
        .iter()
        .find(|r| r.snapshot_index == i64::from(index))
        .and_then(|r| match kind {
            SnapshotKind::Png => r.png_file.clone(),
            SnapshotKind::Vtu => r.vtu_file.clone(),
        })
        .ok_or_else(|| {
            ApiError::NotFound(format!(
                "run {id} has no {} of snapshot {index}",
                kind.ext()
            ))
        })?;
    let f = state.db.snapshots.open(&file).await.map_err(|e| {
        ApiError::Internal(anyhow::Error::new(e).context(format!("opening snapshot file {file}")))
    })?;
    let body = axum::body::Body::from_stream(tokio_util::io::ReaderStream::new(f));
    let mut resp = body.into_response();
    let headers = resp.headers_mut();
    headers.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(kind.content_type()),
    );
    if let Ok(v) = HeaderValue::from_str(&format!(
        "inline; filename=\"run-{id}-snapshot-{index}.{}\"",
        kind.ext()
    )) {
        headers.insert(header::CONTENT_DISPOSITION, v);
    }
    Ok(resp)
}

/// A run: cell, solver configuration, progress, attempts (with their sample counts),
/// provenance and error.
#[utoipa::path(
    get, path = "/api/v1/runs/{id}", tag = "runs",
    params(("id" = i64, Path, description = "Run id")),
    responses(
        (status = 200, body = RunView),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_run(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
) -> Result<axum::Json<RunView>, ApiError> {
    let mut tx = state.db.reader.begin().await?;
    let row = store::runs::get_run(&mut tx, id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no run {id}")))?;
    let attempts = store::attempts::list_attempts(&mut tx, id).await?;
    let checkpoint = store::checkpoints::checkpoint_info(&mut tx, id).await?;
    // A reused run has no attempts of its own: its samples are its source's.
    let source_samples = match (row.reused_from, row.current_attempt) {
        (Some(source), Some(attempt)) => {
            Some(store::samples::count_samples(&mut tx, source, attempt).await?)
        }
        _ => None,
    };
    tx.commit().await?;
    let cell: Cell = from_json("cell", &row.cell_json)?;
    let config = cell.run_config(store::from_db(row.seed));
    let provenance: Option<Value> = row
        .summary_json
        .as_deref()
        .map(|s| from_json("run summary", s))
        .transpose()?;
    let samples = source_samples.map_or_else(
        || {
            attempts
                .iter()
                .find(|a| Some(a.attempt) == row.current_attempt)
                .map_or(0, |a| a.samples.max(0) as u64)
        },
        |n| n.max(0) as u64,
    );
    let attempts = attempts
        .into_iter()
        .map(|a| {
            Ok(AttemptView {
                attempt: a.attempt.max(0) as u32,
                worker_id: a.worker_id,
                worker_name: a.worker_name,
                worker_token: a.worker_token,
                started_at: rfc3339(a.started_at_ms),
                ended_at: a.ended_at_ms.map(rfc3339),
                outcome: a.outcome,
                error_class: a
                    .error_class
                    .as_deref()
                    .map(store::decode_name)
                    .transpose()?,
                error: a.error,
                samples: a.samples.max(0) as u64,
                resumed_from_t_s: a.resumed_from_t_s,
            })
        })
        .collect::<Result<Vec<_>, ApiError>>()?;
    Ok(axum::Json(RunView {
        id: row.id,
        sweep_id: row.sweep_id,
        cell_id: row.cell_key,
        seed: store::from_db(row.seed),
        state: row.state,
        cell,
        dimensionless: Dimensionless::of(&config),
        config,
        progress: Progress {
            t_s: row.t_s,
            t_final_s: row.t_final_s,
            steps: store::from_db(row.steps),
            wall_s: row.wall_s,
        },
        attempts_used: row.attempts_used.max(0) as u32,
        max_attempts: row.max_attempts.max(0) as u32,
        attempts,
        reused_from: row.reused_from,
        current_attempt: row.current_attempt.map(|a| a.max(0) as u32),
        samples,
        provenance,
        error: row.error,
        created_at: rfc3339(row.created_at_ms),
        finished_at: row.finished_at_ms.map(rfc3339),
        checkpoint,
    }))
}

/// `?format=` of the time series.
#[derive(Debug, Default, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct FormatQuery {
    /// `json` (default) or `csv`; without it, `Accept: text/csv` asks for CSV.
    pub format: Option<String>,
}

/// The samples of the run's current attempt by output index.
#[utoipa::path(
    get, path = "/api/v1/runs/{id}/timeseries", tag = "runs",
    params(("id" = i64, Path, description = "Run id"), FormatQuery),
    responses(
        (status = 200, body = TimeSeries, description = "JSON, or text/csv with the timeseries.csv header"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Unknown format", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_timeseries(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppQuery(q): AppQuery<FormatQuery>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let csv = match q.format.as_deref() {
        Some("csv") => true,
        Some("json") => false,
        Some(other) => {
            return Err(ApiError::field(
                "format",
                format!("must be \"json\" or \"csv\", got {other:?}"),
            ));
        }
        None => headers
            .get(header::ACCEPT)
            .and_then(|v| v.to_str().ok())
            .is_some_and(|a| a.contains("text/csv")),
    };
    let mut conn = state.db.reader.acquire().await?;
    let row = store::runs::get_run(&mut conn, id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no run {id}")))?;
    let format = if csv {
        let cell: Cell = from_json("cell", &row.cell_json)?;
        let cell = CellColumns::new(row.cell_key.clone(), &cell);
        SeriesFormat::Csv(cell.run_prefix(row.sweep_id, id, store::from_db(row.seed)))
    } else {
        let attempt = row.current_attempt.map(|a| a.max(0) as u32);
        let head = serde_json::json!({"run_id": id, "state": row.state, "attempt": attempt});
        SeriesFormat::Json(head.to_string())
    };
    // Streamed from the reader connection as the sweep exports are: memory stays flat
    // however long the series (a whole reply in memory was 221 MiB at 600k samples).
    let (tx, body) = channel_body();
    let rt = tokio::runtime::Handle::current();
    let attempt = row.current_attempt;
    // A reused run's samples are stored under the run that computed them.
    let samples_of = row.reused_from.unwrap_or(id);
    tokio::task::spawn_blocking(move || {
        let mut w = ChunkWriter::new(tx);
        let r = rt
            .block_on(conn.lock_handle())
            .map_err(ExportError::from)
            .and_then(|mut handle| write_series(&mut handle, samples_of, attempt, &format, &mut w));
        finish_export_blocking(w, r, id, "run timeseries");
    });
    let mut resp = body.into_response();
    let content_type = if csv { TEXT_CSV } else { "application/json" };
    resp.headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    Ok(resp)
}

/// How [`write_series`] formats the samples: CSV rows behind the run's columns, or the
/// JSON of [`TimeSeries`] whose other fields are given (an object without its end).
enum SeriesFormat {
    Csv(Vec<u8>),
    Json(String),
}

/// Writes the series of `attempt` (none: no samples) into `w`, on a blocking thread.
fn write_series(
    handle: &mut sqlx::sqlite::LockedSqliteHandle<'_>,
    run_id: i64,
    attempt: Option<i64>,
    format: &SeriesFormat,
    w: &mut ChunkWriter,
) -> Result<(), ExportError> {
    match format {
        SeriesFormat::Csv(_) => csv_out::push_header(&mut w.buf, &columns::timeseries_header()),
        SeriesFormat::Json(head) => {
            // `{"run_id":…,"attempt":…,"state":…}` opened up for the samples.
            w.buf.extend_from_slice(&head.as_bytes()[..head.len() - 1]);
            w.buf.extend_from_slice(b",\"samples\":[");
        }
    }
    let mut stopped: Option<ExportError> = None;
    if let Some(attempt) = attempt {
        let mut first = true;
        store::samples::scan_run_samples(handle, run_id, attempt, |rec| {
            match format {
                SeriesFormat::Csv(prefix) => {
                    w.buf.extend_from_slice(prefix);
                    csv_out::push_int(&mut w.buf, rec.output_index);
                    csv_out::push_sample(&mut w.buf, &rec.sample);
                    csv_out::end_row(&mut w.buf);
                }
                SeriesFormat::Json(_) => {
                    if !first {
                        w.buf.push(b',');
                    }
                    if let Err(e) = serde_json::to_writer(&mut w.buf, rec) {
                        stopped = Some(ExportError::Failed(e.into()));
                        return false;
                    }
                }
            }
            first = false;
            match w.maybe_flush_blocking() {
                Ok(()) => true,
                Err(e) => {
                    stopped = Some(e.into());
                    false
                }
            }
        })?;
    }
    if let SeriesFormat::Json(_) = format {
        w.buf.extend_from_slice(b"]}");
    }
    stopped.map_or(Ok(()), Err)
}
