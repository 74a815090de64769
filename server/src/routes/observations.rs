//! Measured data beside a sweep: `POST/GET/DELETE /sweeps/{id}/observations` and the
//! comparison with the computed envelope, `GET /sweeps/{id}/envelope` (JSON) and
//! `envelope.csv`.
//!
//! A posted body is parsed and checked whole ([`crate::domain::observations`]) before
//! one transaction stores it, so a bad row stores nothing.

use crate::csv_out;
use crate::domain::observations::{self, Allowed};
use crate::domain::time::now_ms;
use crate::error::ApiError;
use crate::extract::{AppPath, AppQuery};
use crate::queries::ensure_sweep;
use crate::queries::envelope::envelope_and_stats;
use crate::queries::stats::{known_metric, pool_param};
use crate::queries::streaming::csv_response;
use crate::state::AppState;
use crate::store;
use crate::store::observations::NewObservationRow;
use axum::Router;
use axum::body::{Body, Bytes};
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::routing::get;
use raftsweep_api::Problem;
use raftsweep_api::columns;
use raftsweep_api::types::{
    Envelope, NewObservation, Observation, ObservationList, ObservationsChanged, Scores,
};
use serde::Deserialize;
use std::collections::HashMap;

/// Largest observations body: 100,000 rows of about 80 bytes.
pub const OBSERVATIONS_BODY_LIMIT: usize = 8 * 1024 * 1024;

pub fn router() -> Router<AppState> {
    Router::new()
        .route(
            "/sweeps/{id}/observations",
            get(list_observations)
                .post(post_observations)
                .delete(delete_observations)
                .layer(DefaultBodyLimit::max(OBSERVATIONS_BODY_LIMIT)),
        )
        .route("/sweeps/{id}/envelope", get(get_envelope))
        .route("/sweeps/{id}/scores", get(get_scores))
        .route("/sweeps/{id}/envelope.csv", get(envelope_csv))
}

/// `POST /sweeps/{id}/observations?replace=`.
#[derive(Debug, Default, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct PostQuery {
    /// `true`: delete the sweep's observations first, in the same transaction.
    pub replace: Option<bool>,
}

/// Stores measured values: a CSV body (`Content-Type: text/csv`, header row with
/// `t_s,metric,value` and optionally `cell_id,label`) or a JSON array of
/// [`NewObservation`](raftsweep_api::types::NewObservation). Every bad row is named
/// (`line 7/t_s`, `/6/t_s`) and nothing is stored. Without `replace`, rows that repeat
/// a stored observation exactly are refused (the same file twice would count twice).
#[utoipa::path(
    post, path = "/api/v1/sweeps/{id}/observations", tag = "observations",
    params(("id" = i64, Path, description = "Sweep id"), PostQuery),
    request_body(content = Vec<raftsweep_api::types::NewObservation>, description = "JSON array, or text/csv with the same columns"),
    responses(
        (status = 201, body = ObservationsChanged),
        (status = 400, description = "Neither CSV nor JSON", body = Problem, content_type = "application/problem+json"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 413, body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Bad rows, or rows that repeat stored ones, each named", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn post_observations(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppQuery(q): AppQuery<PostQuery>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<(StatusCode, axum::Json<ObservationsChanged>), ApiError> {
    let body = body.map_err(|r| {
        if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::PayloadTooLarge(format!(
                "observations bodies are limited to {OBSERVATIONS_BODY_LIMIT} bytes"
            ))
        } else {
            ApiError::BadRequest(r.body_text())
        }
    })?;
    let kind = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .map(|v| v.trim().to_ascii_lowercase());
    // Parse and check on a reader: the single writer connection serves every worker's
    // heartbeats and uploads, and a sweep's cells never change after it is created.
    let replace = q.replace.unwrap_or(false);
    let (cells, stored) = {
        let mut rx = state.db.reader.begin().await?;
        ensure_sweep(&mut rx, id).await?;
        let cells = store::cells::list_cells(&mut rx, id).await?;
        let stored = if replace {
            Vec::new()
        } else {
            store::observations::list_observations(&mut rx, id, None).await?
        };
        rx.commit().await?;
        (cells, stored)
    };
    let keys: Vec<&str> = cells.iter().map(|c| c.cell_key.as_str()).collect();
    let metrics = columns::metrics();
    let allowed = Allowed {
        metrics: &metrics,
        cells: &keys,
    };
    let rows = match kind.as_deref() {
        Some("text/csv") => observations::parse_csv(&body, &allowed),
        Some("application/json") => observations::parse_json(&body, &allowed),
        other => {
            return Err(ApiError::BadRequest(format!(
                "expected Content-Type text/csv or application/json, got {}",
                other.unwrap_or("none")
            )));
        }
    }
    .map_err(ApiError::Validation)?;
    let stored: Vec<NewObservation> = stored
        .into_iter()
        .map(|o| NewObservation {
            t_s: o.t_s,
            metric: o.metric,
            value: o.value,
            cell_id: o.cell_key,
            label: o.label,
        })
        .collect();
    let repeats = observations::repeats_of_stored(&rows, &stored);
    if !repeats.is_empty() {
        return Err(ApiError::Validation(repeats));
    }
    let by_key: HashMap<&str, i64> = cells.iter().map(|c| (c.cell_key.as_str(), c.id)).collect();
    let mut tx = state.db.writer.begin().await?;
    let deleted = if replace {
        store::observations::delete_observations(&mut tx, id, None).await?
    } else {
        0
    };
    let now = now_ms();
    for r in rows.iter().map(|l| &l.row) {
        store::observations::insert_observation(
            &mut tx,
            &NewObservationRow {
                sweep_id: id,
                cell_id: r.cell_id.as_deref().and_then(|k| by_key.get(k).copied()),
                label: r.label.as_deref(),
                metric: &r.metric,
                t_s: r.t_s,
                value: r.value,
                created_at_ms: now,
            },
        )
        .await?;
    }
    tx.commit().await?;
    tracing::info!(
        sweep_id = id,
        stored = rows.len(),
        deleted,
        "observations stored"
    );
    Ok((
        StatusCode::CREATED,
        axum::Json(ObservationsChanged {
            sweep_id: id,
            stored: rows.len() as u64,
            deleted,
        }),
    ))
}

/// `GET /sweeps/{id}/observations?metric=`.
#[derive(Debug, Default, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct ListQuery {
    /// Only this metric.
    pub metric: Option<String>,
}

/// The sweep's observations, by metric, time and id.
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/observations", tag = "observations",
    params(("id" = i64, Path, description = "Sweep id"), ListQuery),
    responses(
        (status = 200, body = ObservationList),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn list_observations(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppQuery(q): AppQuery<ListQuery>,
) -> Result<axum::Json<ObservationList>, ApiError> {
    let mut tx = state.db.reader.begin().await?;
    ensure_sweep(&mut tx, id).await?;
    let rows = store::observations::list_observations(&mut tx, id, q.metric.as_deref()).await?;
    tx.commit().await?;
    Ok(axum::Json(ObservationList {
        sweep_id: id,
        observations: rows.into_iter().map(Observation::from).collect(),
    }))
}

/// `DELETE /sweeps/{id}/observations?label=`.
#[derive(Debug, Default, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct DeleteQuery {
    /// Only the observations with this label.
    pub label: Option<String>,
}

/// Deletes the sweep's observations (or one label's).
#[utoipa::path(
    delete, path = "/api/v1/sweeps/{id}/observations", tag = "observations",
    params(("id" = i64, Path, description = "Sweep id"), DeleteQuery),
    responses(
        (status = 200, body = ObservationsChanged),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn delete_observations(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppQuery(q): AppQuery<DeleteQuery>,
) -> Result<axum::Json<ObservationsChanged>, ApiError> {
    let mut tx = state.db.writer.begin().await?;
    ensure_sweep(&mut tx, id).await?;
    let deleted = store::observations::delete_observations(&mut tx, id, q.label.as_deref()).await?;
    tx.commit().await?;
    Ok(axum::Json(ObservationsChanged {
        sweep_id: id,
        stored: 0,
        deleted,
    }))
}

/// `GET /sweeps/{id}/envelope?metric=&cell_id=`.
#[derive(Debug, Default, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct EnvelopeQuery {
    /// The metric compared (default `domain_count`).
    pub metric: Option<String>,
    /// Compare only with this cell (observations tied to another cell are left out).
    pub cell_id: Option<String>,
    /// `sweep` (default): each cell's own runs; `identity`: every sweep's runs of a cell
    /// with the same identity, one per seed.
    pub pool: Option<String>,
}

/// Each observation of a metric against the cross-seed min, mean and max of its cell
/// (or of every cell, for observations without one) at its time, and the fraction that
/// lies inside [min, max], overall, per label and per cell.
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/envelope", tag = "observations",
    params(("id" = i64, Path, description = "Sweep id"), EnvelopeQuery),
    responses(
        (status = 200, body = Envelope),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Unknown metric or cell", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_envelope(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppQuery(q): AppQuery<EnvelopeQuery>,
) -> Result<axum::Json<Envelope>, ApiError> {
    Ok(axum::Json(compute_envelope(&state, id, &q).await?))
}

/// `?metric=&pool=` of the scores.
#[derive(Debug, Default, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct ScoresQuery {
    /// The metric scored (default `domain_count`).
    pub metric: Option<String>,
    /// `sweep` (default) or `identity` (each cell pooled across sweeps).
    pub pool: Option<String>,
}

/// The cells ranked by the mean fair CRPS of their seeds against the observations of a
/// metric, with its jackknife standard error and the fraction inside beside it
/// (docs/service.md, "Scores").
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/scores", tag = "observations",
    params(("id" = i64, Path, description = "Sweep id"), ScoresQuery),
    responses(
        (status = 200, body = Scores),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Unknown metric or pool", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_scores(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppQuery(q): AppQuery<ScoresQuery>,
) -> Result<axum::Json<Scores>, ApiError> {
    let metric = known_metric(q.metric.as_deref().unwrap_or("domain_count"))?;
    let pool = pool_param(q.pool.as_deref())?;
    Ok(axum::Json(
        crate::queries::envelope::scores(&state, id, metric, pool).await?,
    ))
}

/// [`get_envelope`] as CSV: one row per observation and cell compared.
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/envelope.csv", tag = "observations",
    params(("id" = i64, Path, description = "Sweep id"), EnvelopeQuery),
    responses(
        (status = 200, description = "text/csv: observation_id, cell_id, label, metric, t_s, value, n_seeds, min, mean, max, inside", content_type = "text/csv"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 422, body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn envelope_csv(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppQuery(q): AppQuery<EnvelopeQuery>,
) -> Result<axum::response::Response, ApiError> {
    let env = compute_envelope(&state, id, &q).await?;
    let mut b = Vec::new();
    csv_out::push_header(&mut b, &ENVELOPE_COLUMNS.map(String::from));
    for r in &env.rows {
        csv_out::push_int(&mut b, r.observation_id);
        b.push(b',');
        csv_out::push_text(&mut b, &r.cell_id);
        b.push(b',');
        csv_out::push_text(&mut b, r.label.as_deref().unwrap_or(""));
        b.push(b',');
        csv_out::push_text(&mut b, &env.metric);
        for x in [r.t_s, r.value] {
            b.push(b',');
            csv_out::push_number(&mut b, x);
        }
        b.push(b',');
        csv_out::push_int(&mut b, r.n_seeds);
        for x in [r.min, r.mean, r.max] {
            b.push(b',');
            if let Some(x) = x {
                csv_out::push_number(&mut b, x);
            }
        }
        b.push(b',');
        if let Some(inside) = r.inside {
            b.extend_from_slice(if inside { b"true" } else { b"false" });
        }
        csv_out::end_row(&mut b);
    }
    Ok(csv_response(Body::from(b), id, "envelope.csv"))
}

/// The header of `envelope.csv`.
pub const ENVELOPE_COLUMNS: [&str; 11] = [
    "observation_id",
    "cell_id",
    "label",
    "metric",
    "t_s",
    "value",
    "n_seeds",
    "min",
    "mean",
    "max",
    "inside",
];

async fn compute_envelope(
    state: &AppState,
    id: i64,
    q: &EnvelopeQuery,
) -> Result<Envelope, ApiError> {
    let metric = known_metric(q.metric.as_deref().unwrap_or("domain_count"))?;
    let pool = pool_param(q.pool.as_deref())?;
    Ok(
        envelope_and_stats(state, id, metric, q.cell_id.as_deref(), pool)
            .await?
            .0,
    )
}
