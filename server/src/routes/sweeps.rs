//! `/sweeps`: create, list, show, act on (cancel, pause, resume, retry), grow (more
//! seeds) and list the runs of a sweep.

use crate::auth::Caller;
use crate::domain::page::{PageRequest, encode_cursor};
use crate::domain::progress::RunTally;
use crate::domain::states::{SweepAction, next_sweep_state};
use crate::domain::sweep::{IDEMPOTENCY_KEY, IdempotencyKey, MAX_SPEC_BYTES, request_hash};
use crate::domain::time::{now_ms, rfc3339};
use crate::error::ApiError;
use crate::extract::{AppJson, AppPath, AppQuery};
use crate::queries::{ensure_sweep, from_json, to_json};
use crate::state::AppState;
use crate::store;
use axum::Router;
use axum::extract::{DefaultBodyLimit, Extension, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use raftsweep_api::Problem;
use raftsweep_api::spec::{Cell, Sweep, SweepEstimate};
use raftsweep_api::types::{
    ActionReply, AddSeeds, Page, Progress, RunState, RunSummaryView, SweepState, SweepSummary,
    SweepView,
};
use serde::Deserialize;
use serde_json::Value;
use sqlx::SqliteConnection;

pub fn router() -> Router<AppState> {
    Router::new()
        .route(
            "/sweeps",
            post(create_sweep)
                .layer(DefaultBodyLimit::max(MAX_SPEC_BYTES))
                .get(list_sweeps),
        )
        .route("/sweeps/{id}", get(get_sweep))
        .route("/sweeps/{id}/cancel", post(cancel_sweep))
        .route("/sweeps/{id}/pause", post(pause_sweep))
        .route("/sweeps/{id}/resume", post(resume_sweep))
        .route("/sweeps/{id}/retry", post(retry_sweep))
        .route("/sweeps/{id}/seeds", post(add_seeds))
        .route("/sweeps/{id}/runs", get(list_sweep_runs))
}

/// Submit a sweep specification (`api::spec::SweepSpec` as JSON). Returns 201 with the
/// new sweep; with an `Idempotency-Key` already used for the same document, 200 with
/// the sweep it created; for a different document, 422.
#[utoipa::path(
    post, path = "/api/v1/sweeps", tag = "sweeps",
    request_body(content = raftsweep_api::spec::SweepSpec, description = "The sweep specification"),
    params(("Idempotency-Key" = Option<String>, Header, description = "Makes a retried submit return the first sweep")),
    responses(
        (status = 201, description = "Created", body = SweepView,
         headers(("Location" = String, description = "/api/v1/sweeps/{id}"))),
        (status = 200, description = "The sweep this Idempotency-Key created", body = SweepView),
        (status = 400, description = "Not JSON", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Over 1 MiB", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid fields", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn create_sweep(
    State(state): State<AppState>,
    caller: Option<Extension<Caller>>,
    headers: HeaderMap,
    AppJson(doc): AppJson<Value>,
) -> Result<Response, ApiError> {
    let key = headers
        .get(IDEMPOTENCY_KEY)
        .map(|v| IdempotencyKey::parse(v.as_bytes()))
        .transpose()
        .map_err(|e| ApiError::Validation(vec![e]))?;
    let prepared = crate::queries::create::prepare(&doc, &state.config.sweep_limits())?;
    let hash = request_hash(&doc);
    let created_by = caller.as_ref().and_then(|Extension(c)| c.name());

    let now = now_ms();
    let mut tx = state.db.writer.begin().await?;
    if let Some(key) = &key
        && let Some((id, stored_hash)) =
            store::sweeps::find_sweep_by_idempotency_key(&mut tx, key.as_str()).await?
    {
        tx.rollback().await?;
        if stored_hash != hash {
            return Err(ApiError::field(
                IDEMPOTENCY_KEY,
                format!("was used for sweep {id} with a different document"),
            ));
        }
        let view = read_sweep_view(&state, id).await?;
        return Ok(created(StatusCode::OK, view));
    }
    let inserted = crate::queries::create::insert_sweep(
        &mut tx,
        &prepared,
        key.as_ref().map(|k| k.as_str()),
        &hash,
        created_by,
        now,
    )
    .await?;
    tx.commit().await?;
    if inserted.queued.computed > 0 {
        state.wake_claimers();
    }
    tracing::info!(
        sweep_id = inserted.sweep_id,
        name = %crate::text::for_log(&prepared.sweep.name),
        cells = prepared.cells.len(),
        runs = prepared.sweep.run_count(),
        reused = inserted.queued.reused,
        "sweep created"
    );
    let view = read_sweep_view(&state, inserted.sweep_id).await?;
    Ok(created(StatusCode::CREATED, view))
}

fn created(status: StatusCode, view: SweepView) -> Response {
    let location = format!("{}/sweeps/{}", raftsweep_api::API_PREFIX, view.id);
    let mut resp = (status, axum::Json(view)).into_response();
    if let Ok(v) = HeaderValue::from_str(&location) {
        resp.headers_mut().insert(header::LOCATION, v);
    }
    resp
}

/// `?state=&name=&limit=&cursor=` of the sweeps listing.
#[derive(Debug, Default, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct ListQuery {
    /// Only sweeps in this state (`active`, `paused`, `cancelled`, `completed`).
    pub state: Option<String>,
    /// Only sweeps whose name contains this text (case-insensitive).
    pub name: Option<String>,
    /// Items per page, 1–500 (default 50).
    pub limit: Option<String>,
    /// `next_cursor` of the previous page.
    pub cursor: Option<String>,
}

/// Sweeps, newest first, optionally only those in one state or with a name that
/// contains a text.
#[utoipa::path(
    get, path = "/api/v1/sweeps", tag = "sweeps", params(ListQuery),
    responses(
        (status = 200, body = Page<SweepSummary>),
        (status = 400, description = "Unknown query parameter", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Bad state, limit or cursor", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn list_sweeps(
    State(state): State<AppState>,
    AppQuery(q): AppQuery<ListQuery>,
) -> Result<axum::Json<Page<SweepSummary>>, ApiError> {
    let page = PageRequest::parse(q.limit.as_deref(), q.cursor.as_deref())
        .map_err(ApiError::Validation)?;
    let filter = store::sweeps::SweepFilter {
        state: q
            .state
            .as_deref()
            .filter(|s| !s.is_empty())
            .map(|s| {
                s.parse::<SweepState>()
                    .map_err(|e| ApiError::field("state", e.to_string()))
            })
            .transpose()?,
        name: q.name.as_deref().filter(|n| !n.is_empty()),
    };
    let mut tx = state.db.reader.begin().await?;
    let mut heads =
        store::sweeps::list_sweeps(&mut tx, page.after, page.limit + 1, &filter).await?;
    let next_cursor = if heads.len() > page.limit as usize {
        heads.truncate(page.limit as usize);
        heads.last().map(|h| encode_cursor(h.id))
    } else {
        None
    };
    let mut items = Vec::with_capacity(heads.len());
    for h in heads {
        let tally = read_tally(&mut tx, h.id, true).await?;
        let normalized: Sweep = from_json("normalized sweep", &h.normalized_json)?;
        let axes = normalized.solver_axes();
        items.push(SweepSummary {
            id: h.id,
            name: h.name,
            state: h.state,
            created_at: rfc3339(h.created_at_ms),
            composition: normalized.composition.name,
            model: axes.model,
            level: axes.level,
            runs: tally.counts.total(),
            progress: tally.progress(),
            eta_s: tally.eta_s(),
            counts: tally.counts,
        });
    }
    tx.commit().await?;
    Ok(axum::Json(Page { items, next_cursor }))
}

/// A sweep: its spec, counts per run state, progress and ETA.
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}", tag = "sweeps",
    params(("id" = i64, Path, description = "Sweep id")),
    responses(
        (status = 200, body = SweepView),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_sweep(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
) -> Result<axum::Json<SweepView>, ApiError> {
    Ok(axum::Json(read_sweep_view(&state, id).await?))
}

/// Tallies the runs of a sweep (with the mean succeeded wall time if `with_wall`).
pub(crate) async fn read_tally(
    conn: &mut SqliteConnection,
    sweep_id: i64,
    with_wall: bool,
) -> Result<RunTally, ApiError> {
    let mut tally = RunTally::default();
    for (state, n) in store::runs::tally_runs(conn, sweep_id).await? {
        tally.counts.add(state, n.max(0) as u64);
    }
    if tally.counts.running > 0 || tally.counts.cancelled > 0 {
        for (running, t_s, t_final_s) in store::runs::partial_progress(conn, sweep_id).await? {
            let p = Progress {
                t_s,
                t_final_s,
                ..Default::default()
            };
            if running {
                tally.running_fraction += p.fraction();
            } else {
                tally.cancelled_fraction += p.fraction();
            }
        }
    }
    if with_wall {
        tally.mean_succeeded_wall_s = store::runs::mean_succeeded_wall_s(conn, sweep_id).await?;
    }
    Ok(tally)
}

/// The view of sweep `id` in one read transaction; 404 if there is none.
pub(crate) async fn read_sweep_view(state: &AppState, id: i64) -> Result<SweepView, ApiError> {
    let mut tx = state.db.reader.begin().await?;
    let view = load_sweep_view(&mut tx, id).await?;
    tx.commit().await?;
    view.ok_or_else(|| ApiError::NotFound(format!("no sweep {id}")))
}

pub(crate) async fn load_sweep_view(
    conn: &mut SqliteConnection,
    id: i64,
) -> Result<Option<SweepView>, ApiError> {
    let Some(row) = store::sweeps::get_sweep(conn, id).await? else {
        return Ok(None);
    };
    let spec: Value = from_json("spec", &row.spec_json)?;
    let normalized: Sweep = from_json("normalized sweep", &row.normalized_json)?;
    let cells = store::cells::count_cells(conn, id).await?;
    let tally = read_tally(conn, id, true).await?;
    let calibration =
        store::calibrations::point_of_sweep(conn, id)
            .await?
            .map(|(calibration_id, index)| raftsweep_api::types::PointOf {
                calibration_id,
                point: u32::try_from(index + 1).unwrap_or(0),
            });
    Ok(Some(SweepView {
        id: row.id,
        name: row.name,
        state: row.state,
        created_at: rfc3339(row.created_at_ms),
        updated_at: rfc3339(row.updated_at_ms),
        created_by: row.created_by,
        spec,
        warnings: normalized.warnings.clone(),
        normalized,
        cells: cells.max(0) as u64,
        runs: tally.counts.total(),
        progress: tally.progress(),
        eta_s: tally.eta_s(),
        counts: tally.counts,
        calibration,
    }))
}

/// Cancel: pending runs are cancelled now; running runs are told to stop at their
/// next heartbeat. 409 on a completed sweep.
#[utoipa::path(
    post, path = "/api/v1/sweeps/{id}/cancel", tag = "sweeps",
    params(("id" = i64, Path, description = "Sweep id")),
    responses(
        (status = 200, body = ActionReply),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not allowed in the sweep's state", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn cancel_sweep(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
) -> Result<axum::Json<ActionReply>, ApiError> {
    act_on_sweep(&state, id, SweepAction::Cancel).await
}

/// Pause: queued runs wait; running runs are released at their next heartbeat.
#[utoipa::path(
    post, path = "/api/v1/sweeps/{id}/pause", tag = "sweeps",
    params(("id" = i64, Path, description = "Sweep id")),
    responses(
        (status = 200, body = ActionReply),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not allowed in the sweep's state", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn pause_sweep(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
) -> Result<axum::Json<ActionReply>, ApiError> {
    act_on_sweep(&state, id, SweepAction::Pause).await
}

/// Resume a paused sweep.
#[utoipa::path(
    post, path = "/api/v1/sweeps/{id}/resume", tag = "sweeps",
    params(("id" = i64, Path, description = "Sweep id")),
    responses(
        (status = 200, body = ActionReply),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not allowed in the sweep's state", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn resume_sweep(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
) -> Result<axum::Json<ActionReply>, ApiError> {
    act_on_sweep(&state, id, SweepAction::Resume).await
}

/// Retry: failed runs go back to the queue with a fresh attempt budget (their attempts
/// stay in the history); a completed sweep becomes active again.
#[utoipa::path(
    post, path = "/api/v1/sweeps/{id}/retry", tag = "sweeps",
    params(("id" = i64, Path, description = "Sweep id")),
    responses(
        (status = 200, body = ActionReply),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not allowed in the sweep's state", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn retry_sweep(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
) -> Result<axum::Json<ActionReply>, ApiError> {
    act_on_sweep(&state, id, SweepAction::Retry).await
}

/// Add seeds to every cell of a sweep, finished or not: `{"total": 10}` brings it to 10
/// seeds (consecutive after the largest used), `{"seeds": [11, 12]}` adds those. New
/// runs are queued (a paused sweep keeps them waiting), a completed sweep becomes
/// active again, and the statistics and contrasts take the new runs in as they finish.
/// Asking again for what is there adds nothing (`runs_changed: 0`).
#[utoipa::path(
    post, path = "/api/v1/sweeps/{id}/seeds", tag = "sweeps",
    params(("id" = i64, Path, description = "Sweep id")),
    request_body(content = AddSeeds),
    responses(
        (status = 200, description = "The sweep, and the runs added", body = ActionReply),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The sweep is cancelled", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Fewer seeds than it has, a seed listed twice, or more runs than a sweep may have", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn add_seeds(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppJson(request): AppJson<AddSeeds>,
) -> Result<axum::Json<ActionReply>, ApiError> {
    let now = now_ms();
    let mut tx = state.db.writer.begin().await?;
    let row = store::sweeps::get_sweep(&mut tx, id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no sweep {id}")))?;
    let to = next_sweep_state(SweepAction::AddSeeds, row.state)
        .map_err(|e| ApiError::Conflict(e.to_string()))?;
    let mut sweep: Sweep = from_json("normalized sweep", &row.normalized_json)?;
    let new_seeds =
        crate::domain::seeds::seeds_to_add(&sweep.seeds, &request).map_err(ApiError::Validation)?;
    let cells = store::cells::list_cells(&mut tx, id).await?;
    let max_runs = state.config.sweep_limits().max_runs;
    let runs_after = cells
        .len()
        .saturating_mul(sweep.seeds.len() + new_seeds.len());
    if runs_after > max_runs {
        let field = if request.total.is_some() {
            "/total"
        } else {
            "/seeds"
        };
        return Err(ApiError::field(
            field,
            format!(
                "{} cells × {} seeds would be {runs_after} runs; a sweep may have at most \
                 {max_runs}",
                cells.len(),
                sweep.seeds.len() + new_seeds.len()
            ),
        ));
    }
    let mut added = crate::queries::create::Queued::default();
    if !new_seeds.is_empty() {
        let mut parsed: Vec<Cell> = Vec::with_capacity(cells.len());
        for cell in &cells {
            parsed.push(from_json("cell", &cell.cell_json)?);
        }
        let queued_cells: Vec<_> = cells
            .iter()
            .zip(&parsed)
            .map(|(row, cell)| crate::queries::create::QueuedCell {
                id: row.id,
                identity: row.identity.clone(),
                cell,
            })
            .collect();
        let per_cell = crate::queries::create::queue_seeds(
            &mut tx,
            &sweep,
            id,
            &queued_cells,
            &new_seeds,
            now,
        )
        .await?;
        for q in &per_cell {
            added.computed += q.computed;
            added.reused += q.reused;
        }
        sweep.seeds.extend(&new_seeds);
        if let Some(before) = sweep.estimate {
            let mut e = SweepEstimate::of(&parsed, sweep.seeds.len());
            e.reused_runs = before.reused_runs;
            e.reused_core_hours = before.reused_core_hours;
            for (c, q) in parsed.iter().zip(&per_cell) {
                e.add_reused(c, q.reused);
            }
            sweep.estimate = Some(e);
        }
        let json = to_json("normalized sweep", &sweep)?;
        store::sweeps::set_normalized_json(&mut tx, id, &json, now).await?;
        store::sweeps::set_sweep_state(&mut tx, id, to, now).await?;
        if added.computed == 0 {
            store::sweeps::complete_sweep_if_done(&mut tx, id, now).await?;
        }
    }
    tx.commit().await?;
    if added.computed > 0 {
        state.wake_claimers();
    }
    tracing::info!(
        sweep_id = id,
        seeds_added = new_seeds.len(),
        seeds = sweep.seeds.len(),
        runs_added = added.computed + added.reused,
        reused = added.reused,
        "seeds added"
    );
    let view = read_sweep_view(&state, id).await?;
    Ok(axum::Json(ActionReply {
        sweep: view,
        runs_changed: added.computed + added.reused,
    }))
}

async fn act_on_sweep(
    state: &AppState,
    id: i64,
    action: SweepAction,
) -> Result<axum::Json<ActionReply>, ApiError> {
    let now = now_ms();
    let mut tx = state.db.writer.begin().await?;
    let from = store::sweeps::get_sweep_state(&mut tx, id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no sweep {id}")))?;
    let to = next_sweep_state(action, from).map_err(|e| ApiError::Conflict(e.to_string()))?;
    let mut runs_changed = 0;
    let mut wake = false;
    match action {
        SweepAction::Cancel => {
            store::sweeps::set_sweep_state(&mut tx, id, to, now).await?;
            runs_changed = store::runs::cancel_pending_runs(&mut tx, id, now).await?;
        }
        SweepAction::Pause => {
            store::sweeps::set_sweep_state(&mut tx, id, to, now).await?;
        }
        SweepAction::Resume => {
            wake = store::sweeps::set_sweep_state(&mut tx, id, to, now).await? > 0;
        }
        SweepAction::AddSeeds => {
            return Err(ApiError::Internal(anyhow::anyhow!(
                "seeds are added by add_seeds, not as a plain action"
            )));
        }
        SweepAction::Retry => {
            runs_changed = store::runs::requeue_failed_runs(&mut tx, id).await?;
            if runs_changed > 0 {
                store::sweeps::set_sweep_state(&mut tx, id, to, now).await?;
                wake = true;
            }
        }
    }
    tx.commit().await?;
    if wake {
        state.wake_claimers();
    }
    tracing::info!(
        sweep_id = id,
        action = action.as_str(),
        from = from.as_str(),
        runs_changed,
        "sweep action"
    );
    let sweep = read_sweep_view(state, id).await?;
    Ok(axum::Json(ActionReply {
        sweep,
        runs_changed,
    }))
}

/// `?state=&limit=&cursor=` of the runs listing.
#[derive(Debug, Default, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct RunsQuery {
    /// Only runs in this state (`queued`, `running`, `retry_wait`, `succeeded`,
    /// `failed`, `cancelled`).
    pub state: Option<String>,
    /// Items per page, 1–500 (default 50).
    pub limit: Option<String>,
    /// `next_cursor` of the previous page.
    pub cursor: Option<String>,
}

/// The runs of a sweep, by id.
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/runs", tag = "sweeps",
    params(("id" = i64, Path, description = "Sweep id"), RunsQuery),
    responses(
        (status = 200, body = Page<RunSummaryView>),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Bad state, limit or cursor", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn list_sweep_runs(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppQuery(q): AppQuery<RunsQuery>,
) -> Result<axum::Json<Page<RunSummaryView>>, ApiError> {
    let mut errors = Vec::new();
    let page = PageRequest::parse(q.limit.as_deref(), q.cursor.as_deref())
        .map_err(|e| errors.extend(e))
        .ok();
    let filter = match q.state.as_deref().filter(|s| !s.is_empty()) {
        None => None,
        Some(s) => match s.parse::<RunState>() {
            Ok(st) => Some(st),
            Err(e) => {
                errors.push(raftsweep_api::FieldError::new("state", e.to_string()));
                None
            }
        },
    };
    let Some(page) = page.filter(|_| errors.is_empty()) else {
        return Err(ApiError::Validation(errors));
    };
    let mut tx = state.db.reader.begin().await?;
    ensure_sweep(&mut tx, id).await?;
    let mut rows = store::runs::list_runs(&mut tx, id, filter, page.after, page.limit + 1).await?;
    tx.commit().await?;
    let next_cursor = if rows.len() > page.limit as usize {
        rows.truncate(page.limit as usize);
        rows.last().map(|r| encode_cursor(r.id))
    } else {
        None
    };
    let items = rows
        .into_iter()
        .map(|r| {
            Ok(RunSummaryView {
                id: r.id,
                cell_id: r.cell_key,
                seed: store::from_db(r.seed),
                state: r.state,
                model: wire_name("model", &r.model)?,
                level: u32::try_from(r.level).unwrap_or(0),
                line_tension_scale: r.line_tension_scale,
                potential_root: r.potential_root,
                eta_lo_pa_s_m: r.eta_lo_pa_s_m,
                eta_ld_pa_s_m: r.eta_ld_pa_s_m,
                line_tension_pn: r.line_tension_pn,
                progress: Progress {
                    t_s: r.t_s,
                    t_final_s: r.t_final_s,
                    steps: store::from_db(r.steps),
                    wall_s: r.wall_s,
                },
                attempts_used: r.attempts_used.max(0) as u32,
                reused_from: r.reused_from,
                domain_count: r.domain_count.map(store::from_db),
                error: r.error,
            })
        })
        .collect::<Result<Vec<_>, ApiError>>()?;
    Ok(axum::Json(Page { items, next_cursor }))
}

/// A contract enum read back from its JSON name in a stored cell.
fn wire_name<T: serde::de::DeserializeOwned>(what: &str, name: &str) -> Result<T, ApiError> {
    serde_json::from_value(serde_json::Value::String(name.to_string())).map_err(|e| {
        ApiError::Internal(anyhow::Error::new(e).context(format!("decoding stored {what}")))
    })
}
