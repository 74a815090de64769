//! The worker protocol: register, claim (long-poll), and the lease-fenced writes
//! heartbeat, samples, complete, fail and release.
//!
//! Fencing: each write checks `state = 'running' AND lease_token = ?` and writes in the
//! same transaction on the single writer connection; a stale token gets a 409
//! `/problems/stale-lease` and changes nothing.

use crate::auth::Caller;
use crate::domain::backoff::retry_backoff_ms;
use crate::domain::lease::LeaseToken;
use crate::domain::schedule::{Schedule, check_sample};
use crate::domain::states::{AttemptFailure, after_failure, after_release, command_for};
use crate::domain::time::{millis, now_ms};
use crate::error::ApiError;
use crate::extract::{AppJson, AppPath};
use crate::ledger;
use crate::metrics::Metrics;
use crate::queries::{from_json, to_json};
use crate::state::AppState;
use crate::store;
use crate::store::checkpoint_files::Incoming;
use crate::store::runs::{LeaseEnd, LeasedRun, ProgressUpdate};
use crate::store::snapshots::SnapshotKind;
use axum::Router;
use axum::body::Body;
use axum::extract::{DefaultBodyLimit, Extension, State};
use axum::http::HeaderMap;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::{post, put};
use raftsweep_api::spec::Cell;
use raftsweep_api::types::{
    AttemptOutcome, CheckpointInfo, ClaimRequest, CompleteRun, FailRun, FailureClass, Heartbeat,
    HeartbeatReply, Lease, RegisterWorker, ReleaseRun, RunState, RunStateReply, SampleBatch,
    SamplesAccepted, SnapshotView, WorkerRegistered,
};
use raftsweep_api::{FieldError, Problem, RunConfig};
use sqlx::SqliteConnection;
use std::time::Duration;
use tokio::time::Instant;

/// Largest sample batch accepted.
pub const SAMPLES_BODY_LIMIT: usize = 16 * 1024 * 1024;

/// Largest checkpoint accepted: room beyond level 7 with flow, at the growth per level
/// that docs/service.md, “Runs, workers and leases” gives for checkpoint sizes.
pub const CHECKPOINT_BODY_LIMIT: usize = 256 * 1024 * 1024;

/// Longest worker name, host name (a DNS name has at most 253 characters) and version
/// string accepted at registration, and the most concurrent runs one worker may claim.
const MAX_WORKER_NAME: usize = 200;
const MAX_WORKER_HOST: usize = 253;
const MAX_WORKER_VERSION: usize = 64;
const MAX_WORKER_CONCURRENCY: u32 = 1024;

/// Longest error text stored from a worker.
const MAX_ERROR_CHARS: usize = 8000;

/// Longest a claim waits between looks at the queue when nobody wakes it: retry_wait
/// backoffs end without a notification.
const CLAIM_TICK: Duration = Duration::from_secs(1);

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/workers/register", post(register))
        .route("/workers/{id}/claim", post(claim))
        .route("/runs/{id}/heartbeat", post(heartbeat))
        .route(
            "/runs/{id}/samples",
            post(upload_samples).layer(DefaultBodyLimit::max(SAMPLES_BODY_LIMIT)),
        )
        // No body limit layer: the upload reads its body as a stream, bounded by
        // `checkpoint_limit` of the run's level before the first byte.
        .route(
            "/runs/{id}/checkpoint",
            put(put_checkpoint).get(get_checkpoint),
        )
        // Streamed too, bounded by `snapshot_limit` before the first byte.
        .route("/runs/{id}/snapshots/{index}/{kind}", put(put_snapshot))
        .route("/runs/{id}/complete", post(complete))
        .route("/runs/{id}/fail", post(fail))
        .route("/runs/{id}/release", post(release))
}

/// Register a worker; the reply carries its id and the timing it must keep.
#[utoipa::path(
    post, path = "/api/v1/workers/register", tag = "workers",
    request_body = RegisterWorker,
    responses(
        (status = 200, body = WorkerRegistered),
        (status = 422, body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn register(
    State(state): State<AppState>,
    caller: CallerExt,
    AppJson(req): AppJson<RegisterWorker>,
) -> Result<axum::Json<WorkerRegistered>, ApiError> {
    let mut problems = Vec::new();
    for (field, value, max) in [
        ("/name", &req.name, MAX_WORKER_NAME),
        ("/host", &req.host, MAX_WORKER_HOST),
        ("/version", &req.version, MAX_WORKER_VERSION),
    ] {
        let n = value.chars().count();
        if (field == "/name" && value.trim().is_empty()) || n > max {
            problems.push(FieldError::new(
                field,
                format!("must be 1 to {max} characters, got {n}"),
            ));
        } else if value.chars().any(char::is_control) {
            problems.push(FieldError::new(
                field,
                "must not contain control characters (newlines, escapes)",
            ));
        }
    }
    if req.concurrency == 0 || req.concurrency > MAX_WORKER_CONCURRENCY {
        problems.push(FieldError::new(
            "/concurrency",
            format!(
                "must be in 1..={MAX_WORKER_CONCURRENCY}, got {}",
                req.concurrency
            ),
        ));
    }
    if !problems.is_empty() {
        return Err(ApiError::Validation(problems));
    }
    let mut conn = state.db.writer.acquire().await?;
    let caller = caller_of(&caller);
    let worker_id = store::workers::insert_worker(&mut conn, &req, caller.name(), now_ms()).await?;
    drop(conn);
    // Debug formatting quotes and escapes: a name cannot forge a log line.
    tracing::info!(
        worker_id,
        name = ?req.name,
        host = ?req.host,
        concurrency = req.concurrency,
        version = ?req.version,
        token = ?caller.name(),
        "worker registered"
    );
    let c = &state.config;
    Ok(axum::Json(WorkerRegistered {
        worker_id,
        lease_ttl_s: c.lease_ttl_s,
        heartbeat_every_s: c.heartbeat_every_s,
        max_poll_s: c.max_poll_s,
    }))
}

/// Claim the next run: 200 with a lease, or 204 if none became claimable within
/// min(`wait_s`, max_poll_s).
#[utoipa::path(
    post, path = "/api/v1/workers/{id}/claim", tag = "workers",
    params(("id" = i64, Path, description = "Worker id")),
    request_body = ClaimRequest,
    responses(
        (status = 200, body = Lease),
        (status = 204, description = "Nothing to do within the wait"),
        (status = 404, description = "Unknown worker", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn claim(
    State(state): State<AppState>,
    caller: CallerExt,
    AppPath(worker_id): AppPath<i64>,
    AppJson(req): AppJson<ClaimRequest>,
) -> Result<Response, ApiError> {
    if !(req.wait_s >= 0.0) || !req.wait_s.is_finite() {
        return Err(ApiError::field(
            "/wait_s",
            format!(
                "must be a non-negative number of seconds, got {}",
                req.wait_s
            ),
        ));
    }
    let wait = Duration::from_secs_f64(req.wait_s.min(state.config.max_poll_s));
    let deadline = Instant::now() + wait;
    {
        let mut conn = state.db.writer.acquire().await?;
        ensure_owner(&mut conn, &caller_of(&caller), worker_id).await?;
        if !store::workers::touch_worker(&mut conn, worker_id, now_ms()).await? {
            return Err(ApiError::NotFound(format!(
                "no worker {worker_id}; register first"
            )));
        }
    }
    let polling = Instant::now();
    loop {
        // Listen before looking, so a wake-up between the look and the wait is not lost.
        let notified = state.claimable.notified();
        tokio::pin!(notified);
        notified.as_mut().enable();
        if let Some(lease) = try_claim(&state, worker_id).await? {
            let waited = polling.elapsed().as_micros();
            Metrics::inc(
                &state.metrics.claim_wait_us,
                waited.try_into().unwrap_or(u64::MAX),
            );
            return Ok(axum::Json(lease).into_response());
        }
        let now = Instant::now();
        if now >= deadline || state.shutdown.is_cancelled() {
            Metrics::inc(&state.metrics.claims_empty, 1);
            return Ok(StatusCode::NO_CONTENT.into_response());
        }
        tokio::select! {
            _ = &mut notified => {}
            _ = tokio::time::sleep(CLAIM_TICK.min(deadline - now)) => {}
            _ = state.shutdown.cancelled() => {}
        }
    }
}

/// One claim attempt: lease the next run and open its attempt, in one transaction.
async fn try_claim(state: &AppState, worker_id: i64) -> Result<Option<Lease>, ApiError> {
    let token = LeaseToken::generate();
    let ttl = state.config.lease_ttl();
    let mut tx = state.db.writer.begin().await?;
    // After the writer is ours (see `heartbeat`).
    let now = now_ms();
    let Some(run) =
        store::runs::claim_next_run(&mut tx, worker_id, token.as_str(), now, now + millis(ttl))
            .await?
    else {
        return Ok(None);
    };
    store::attempts::insert_attempt(&mut tx, run.id, run.current_attempt, worker_id, now).await?;
    let config = run_config(&mut tx, run.cell_id, store::from_db(run.seed)).await?;
    // Resume from the latest checkpoint: its samples become this attempt's.
    let checkpoint = store::checkpoints::checkpoint_info(&mut tx, run.id).await?;
    if let Some(cp) = &checkpoint {
        let from = i64::from(cp.attempt);
        store::checkpoints::carry_samples(&mut tx, run.id, from, run.current_attempt, cp.outputs)
            .await?;
        store::checkpoints::mark_resumed(&mut tx, run.id, run.current_attempt, cp.t_s).await?;
        store::runs::set_progress_from(&mut tx, run.id, cp.t_s).await?;
    }
    tx.commit().await?;
    if let Some(cp) = &checkpoint {
        Metrics::inc(&state.metrics.resumes, 1);
        tracing::info!(
            run_id = run.id,
            attempt = run.current_attempt,
            t_s = cp.t_s,
            outputs = cp.outputs,
            "resuming from a checkpoint"
        );
    }
    Metrics::inc(&state.metrics.claims, 1);
    tracing::info!(
        run_id = run.id,
        sweep_id = run.sweep_id,
        attempt = run.current_attempt,
        worker_id,
        "run claimed"
    );
    Ok(Some(Lease {
        run_id: run.id,
        sweep_id: run.sweep_id,
        attempt: run.current_attempt.max(0) as u32,
        lease_token: token.to_string(),
        lease_ttl_s: state.config.lease_ttl_s,
        config,
        checkpoint,
    }))
}

/// A header's value as text, or a 422 naming it.
fn header<'h>(headers: &'h HeaderMap, name: &str) -> Result<&'h str, ApiError> {
    headers
        .get(name)
        .ok_or_else(|| ApiError::field(name, "is required".to_string()))?
        .to_str()
        .map_err(|_| ApiError::field(name, "must be visible ASCII".to_string()))
}

/// A header's value parsed as `T`, or a 422 naming it.
fn parsed_header<T: std::str::FromStr>(
    headers: &HeaderMap,
    name: &str,
    what: &str,
) -> Result<T, ApiError> {
    let text = header(headers, name)?;
    text.trim()
        .parse()
        .map_err(|_| ApiError::field(name, format!("must be {what}, got {:?}", clip(text))))
}

/// Store a checkpoint of the leased run (bytes as `application/octet-stream`; lease
/// token, time, sample count and SHA-256 as headers). Refused unless the hash matches
/// and every sample before the checkpoint is stored, so a resumed attempt never misses
/// an output. Replaces the run's previous checkpoint.
#[utoipa::path(
    put, path = "/api/v1/runs/{id}/checkpoint", tag = "workers",
    params(
        ("id" = i64, Path, description = "Run id"),
        ("raftsweep-lease-token" = String, Header, description = "The lease's fencing token"),
        ("raftsweep-checkpoint-sha256" = String, Header, description = "SHA-256 of the body, hex"),
        ("raftsweep-checkpoint-t" = f64, Header, description = "Simulated time of the checkpoint (s)"),
        ("raftsweep-checkpoint-outputs" = u32, Header, description = "Samples before the checkpoint"),
    ),
    request_body(content = Vec<u8>, content_type = "application/octet-stream"),
    responses(
        (status = 200, body = CheckpointInfo),
        (status = 409, description = "Stale lease", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Longer than the run's level allows (checked from Content-Length, before the body)", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Hash mismatch, t beyond t_final_s, no Content-Length, or samples before it missing", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn put_checkpoint(
    State(state): State<AppState>,
    caller: CallerExt,
    AppPath(run_id): AppPath<i64>,
    headers: HeaderMap,
    body: axum::body::Body,
) -> Result<axum::Json<CheckpointInfo>, ApiError> {
    use raftsweep_api::checkpoint as h;
    let token = header(&headers, h::LEASE_TOKEN_HEADER)?.to_string();
    let claimed = header(&headers, h::SHA256_HEADER)?
        .trim()
        .to_ascii_lowercase();
    let t_s: f64 = parsed_header(&headers, h::T_HEADER, "a number of seconds")?;
    check_finite(h::T_HEADER, t_s)?;
    let outputs: u32 = parsed_header(&headers, h::OUTPUTS_HEADER, "a sample count")?;
    let declared: u64 = parsed_header(
        &headers,
        axum::http::header::CONTENT_LENGTH.as_str(),
        "the body's length in bytes",
    )?;
    if declared == 0 {
        return Err(ApiError::field("body", "is empty".to_string()));
    }
    // Everything the headers allow checking is checked before a byte of the body is
    // read, on a reader: a bogus lease or an oversized body costs nothing.
    {
        let mut conn = state.db.reader.acquire().await?;
        let run = leased(&state, &mut conn, &caller, run_id, &token, "checkpoint").await?;
        let config = run_config(&mut conn, run.cell_id, 0).await?;
        let limit = checkpoint_limit(config.level);
        if declared > limit {
            return Err(ApiError::PayloadTooLarge(format!(
                "a level-{} checkpoint may have at most {limit} bytes, the request declares \
                 {declared}",
                config.level
            )));
        }
        if t_s > config.t_final_s {
            return Err(ApiError::field(
                h::T_HEADER,
                format!(
                    "must be within [0, t_final_s = {}] s, got {t_s}",
                    config.t_final_s
                ),
            ));
        }
    }
    let (mut incoming, actual) =
        receive(&state.db.checkpoints, run_id, "ckpt", body, declared).await?;
    if actual != claimed {
        return Err(ApiError::field(
            h::SHA256_HEADER,
            format!(
                "the body's SHA-256 is {actual}, the header says {}",
                clip(&claimed)
            ),
        ));
    }
    incoming.sync().await.map_err(storage_error)?;
    // Only now the writer, for the fenced row that names the synced file.
    let mut tx = state.db.writer.begin().await?;
    let run = leased(&state, &mut tx, &caller, run_id, &token, "checkpoint").await?;
    let schedule = schedule_of(&state, &mut tx, run.cell_id).await?;
    if outputs as usize > schedule.len() {
        return Err(ApiError::field(
            h::OUTPUTS_HEADER,
            format!("the run has {} outputs, got {outputs}", schedule.len()),
        ));
    }
    let stored =
        store::checkpoints::samples_before(&mut tx, run_id, run.current_attempt, outputs).await?;
    if stored != i64::from(outputs) {
        return Err(ApiError::field(
            h::OUTPUTS_HEADER,
            format!(
                "the checkpoint follows {outputs} samples, {stored} of them are stored: upload the samples first"
            ),
        ));
    }
    let now = now_ms();
    let replaced = store::checkpoints::put_checkpoint(
        &mut tx,
        &store::checkpoints::NewCheckpoint {
            run_id,
            attempt: run.current_attempt,
            t_s,
            outputs,
            sha256: &actual,
            size_bytes: declared,
            file: incoming.name(),
            now_ms: now,
        },
    )
    .await?;
    tx.commit().await?;
    let file = incoming.keep();
    if let Some(old) = replaced
        && let Err(e) = state.db.checkpoints.remove(&old).await
    {
        // Left as an orphan; the reaper tries again.
        tracing::warn!(run_id, file = %old, error = %e, "could not remove a replaced checkpoint");
    }
    Metrics::inc(&state.metrics.checkpoints_stored, 1);
    tracing::debug!(run_id, t_s, outputs, bytes = declared, %file, "checkpoint stored");
    Ok(axum::Json(CheckpointInfo {
        attempt: u32::try_from(run.current_attempt).unwrap_or(0),
        t_s,
        outputs,
        sha256: actual,
        size_bytes: declared,
    }))
}

/// Largest rendered snapshot (the worker draws it at 640 × 640 pixels: a few hundred kB).
pub const SNAPSHOT_PNG_LIMIT: u64 = 8 << 20;

/// Largest snapshot of a run at `level`, by kind: the VTU (ASCII, about 200 bytes per
/// cut point) is allowed what a checkpoint of that level is.
fn snapshot_limit(kind: SnapshotKind, level: u32) -> u64 {
    match kind {
        SnapshotKind::Png => SNAPSHOT_PNG_LIMIT,
        SnapshotKind::Vtu => checkpoint_limit(level),
    }
}

/// Stores one file of a leased run's snapshot: `kind` `png` (the field rendered with
/// its colour bar and time) or `vtu` (for ParaView), of snapshot `index` of the run's
/// `snapshot_times_s`. The lease, the index and the size are checked before the body
/// is read; the body streams to a file beside the database. A later attempt's upload
/// replaces the earlier one.
#[utoipa::path(
    put, path = "/api/v1/runs/{id}/snapshots/{index}/{kind}", tag = "workers",
    params(
        ("id" = i64, Path, description = "Run id"),
        ("index" = u32, Path, description = "Position in the run's snapshot_times_s"),
        ("kind" = String, Path, description = "png or vtu"),
        ("raftsweep-lease-token" = String, Header, description = "The lease's fencing token"),
    ),
    request_body(content = Vec<u8>, content_type = "application/octet-stream"),
    responses(
        (status = 200, body = SnapshotView),
        (status = 409, description = "Stale lease", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Too large for the run's level", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "No such snapshot or kind", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn put_snapshot(
    State(state): State<AppState>,
    caller: CallerExt,
    AppPath((run_id, index, kind)): AppPath<(i64, u32, String)>,
    headers: HeaderMap,
    body: axum::body::Body,
) -> Result<axum::Json<SnapshotView>, ApiError> {
    use raftsweep_api::checkpoint as h;
    let Some(kind) = SnapshotKind::parse(&kind) else {
        return Err(ApiError::field(
            "kind",
            format!("must be png or vtu, got {:?}", clip(&kind)),
        ));
    };
    let token = header(&headers, h::LEASE_TOKEN_HEADER)?.to_string();
    let declared: u64 = parsed_header(
        &headers,
        axum::http::header::CONTENT_LENGTH.as_str(),
        "the body's length in bytes",
    )?;
    if declared == 0 {
        return Err(ApiError::field("body", "is empty".to_string()));
    }
    let t_s = {
        let mut conn = state.db.reader.acquire().await?;
        let run = leased(&state, &mut conn, &caller, run_id, &token, "snapshot").await?;
        let config = run_config(&mut conn, run.cell_id, 0).await?;
        let Some(&t_s) = config.snapshot_times_s.get(index as usize) else {
            return Err(ApiError::field(
                "index",
                format!(
                    "the run has {} snapshot times, got index {index}",
                    config.snapshot_times_s.len()
                ),
            ));
        };
        let limit = snapshot_limit(kind, config.level);
        if declared > limit {
            return Err(ApiError::PayloadTooLarge(format!(
                "a level-{} snapshot's {} may have at most {limit} bytes, the request declares \
                 {declared}",
                config.level,
                kind.ext()
            )));
        }
        t_s
    };
    let (mut incoming, _sha) =
        receive(&state.db.snapshots, run_id, kind.ext(), body, declared).await?;
    incoming.sync().await.map_err(storage_error)?;
    let mut tx = state.db.writer.begin().await?;
    let run = leased(&state, &mut tx, &caller, run_id, &token, "snapshot").await?;
    let replaced = store::snapshots::put_file(
        &mut tx,
        run_id,
        index,
        run.current_attempt,
        t_s,
        kind,
        incoming.name(),
        declared,
        now_ms(),
    )
    .await?;
    let rows = store::snapshots::list(&mut tx, run_id).await?;
    tx.commit().await?;
    let file = incoming.keep();
    if let Some(old) = replaced
        && let Err(e) = state.db.snapshots.remove(&old).await
    {
        tracing::warn!(run_id, file = %old, error = %e, "could not remove a replaced snapshot");
    }
    tracing::debug!(run_id, index, kind = kind.ext(), bytes = declared, %file, "snapshot stored");
    let row = rows
        .iter()
        .find(|r| r.snapshot_index == i64::from(index))
        .ok_or_else(|| {
            ApiError::Internal(anyhow::anyhow!(
                "snapshot {index} of run {run_id} not stored"
            ))
        })?;
    Ok(axum::Json(crate::queries::snapshot_view(run_id, row)))
}

/// The leased run's latest checkpoint (the lease token as a header); its SHA-256 in
/// the `raftsweep-checkpoint-sha256` header.
#[utoipa::path(
    get, path = "/api/v1/runs/{id}/checkpoint", tag = "workers",
    params(
        ("id" = i64, Path, description = "Run id"),
        ("raftsweep-lease-token" = String, Header, description = "The lease's fencing token"),
    ),
    responses(
        (status = 200, content_type = "application/octet-stream", body = Vec<u8>),
        (status = 404, description = "No checkpoint", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Stale lease", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_checkpoint(
    State(state): State<AppState>,
    caller: CallerExt,
    AppPath(run_id): AppPath<i64>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    use raftsweep_api::checkpoint as h;
    let token = header(&headers, h::LEASE_TOKEN_HEADER)?.to_string();
    let (stored, sha) = {
        let mut conn = state.db.reader.acquire().await?;
        leased(&state, &mut conn, &caller, run_id, &token, "checkpoint").await?;
        store::checkpoints::checkpoint_data(&mut conn, run_id)
            .await?
            .ok_or_else(|| ApiError::NotFound(format!("run {run_id} has no checkpoint")))?
    };
    // The file is streamed with no connection held; once open it stays readable even
    // if a newer checkpoint replaces it meanwhile.
    let (length, body) = match stored {
        store::checkpoints::Stored::Inline(data) => (data.len() as u64, Body::from(data)),
        store::checkpoints::Stored::File(name) => {
            let file = state.db.checkpoints.open(&name).await.map_err(|e| {
                ApiError::Internal(
                    anyhow::Error::new(e)
                        .context(format!("opening checkpoint file {name} of run {run_id}")),
                )
            })?;
            let length = file
                .metadata()
                .await
                .map_err(|e| ApiError::Internal(e.into()))?
                .len();
            let stream = tokio_util::io::ReaderStream::with_capacity(file, 256 << 10);
            (length, Body::from_stream(stream))
        }
    };
    Ok((
        [
            (
                axum::http::header::CONTENT_TYPE,
                "application/octet-stream".to_string(),
            ),
            (axum::http::header::CONTENT_LENGTH, length.to_string()),
            (axum::http::HeaderName::from_static(h::SHA256_HEADER), sha),
        ],
        body,
    )
        .into_response())
}

/// The 409 (or 404 for an unknown run) of a write whose token is not current.
async fn refuse(
    state: &AppState,
    conn: &mut SqliteConnection,
    run_id: i64,
    what: &str,
) -> ApiError {
    match store::runs::run_exists(conn, run_id).await {
        Ok(false) => ApiError::NotFound(format!("no run {run_id}")),
        Ok(true) => {
            Metrics::inc(&state.metrics.stale_lease_rejections, 1);
            tracing::info!(run_id, what, "stale lease refused");
            ApiError::StaleLease { run_id }
        }
        Err(e) => e.into(),
    }
}

/// The run under `token`, or the refusal.
async fn leased(
    state: &AppState,
    conn: &mut SqliteConnection,
    caller: &CallerExt,
    run_id: i64,
    token: &str,
    what: &str,
) -> Result<LeasedRun, ApiError> {
    match store::runs::find_leased_run(conn, run_id, token).await? {
        Some(run) => {
            ensure_owner(conn, &caller_of(caller), run.worker_id).await?;
            Ok(run)
        }
        None => Err(refuse(state, conn, run_id, what).await),
    }
}

/// The caller the auth middleware found (always there on worker routes; anonymous
/// only when no tokens exist).
type CallerExt = Option<Extension<Caller>>;

fn caller_of(ext: &CallerExt) -> Caller {
    ext.as_ref()
        .map_or(Caller::Anonymous, |Extension(c)| c.clone())
}

/// A 403 unless `caller` may act for worker `worker_id` (the token that registered it);
/// a 404 for an unknown worker.
async fn ensure_owner(
    conn: &mut SqliteConnection,
    caller: &Caller,
    worker_id: i64,
) -> Result<(), ApiError> {
    if caller.owns_every_worker() {
        // No query on the heartbeat and upload path of a server without tokens.
        return Ok(());
    }
    match store::tokens::worker_owner(conn, worker_id).await? {
        None => Err(ApiError::NotFound(format!(
            "no worker {worker_id}; register first"
        ))),
        Some(owner) if caller.owns_worker(owner.as_deref()) => Ok(()),
        Some(_) => Err(ApiError::Forbidden(format!(
            "worker {worker_id} was registered with another token"
        ))),
    }
}

/// What a run executes: its cell's solver configuration with its seed
/// (`Cell::run_config`). Stored once per cell; copies per run multiplied a long output
/// grid by the number of seeds.
async fn run_config(
    conn: &mut SqliteConnection,
    cell_row: i64,
    seed: u64,
) -> Result<RunConfig, ApiError> {
    let json = store::cells::cell_json(conn, cell_row)
        .await?
        .ok_or_else(|| ApiError::Internal(anyhow::anyhow!("run of missing cell row {cell_row}")))?;
    let cell: Cell = from_json("cell", &json)?;
    Ok(cell.run_config(seed))
}

/// Largest checkpoint of a run at `level`: ten times the measured sizes (about 1.4 MB at
/// level 4 with flow, four times more per level; docs/service.md, "Runs, workers and
/// leases"), at least 1 MiB and at most [`CHECKPOINT_BODY_LIMIT`].
pub fn checkpoint_limit(level: u32) -> u64 {
    let at_4 = 16u64 << 20;
    let scaled = if level >= 4 {
        at_4.saturating_mul(4u64.saturating_pow(level - 4))
    } else {
        at_4 >> (2 * (4 - level).min(10))
    };
    scaled.clamp(1 << 20, CHECKPOINT_BODY_LIMIT as u64)
}

/// Streams a body of `declared` bytes into a new checkpoint file of run `run_id`,
/// hashing it as it arrives (SHA-256, lowercase hex); 413 if it runs past `declared`,
/// 400 if it ends short or breaks off. The file is removed on any error (and if the
/// request is dropped), since [`Incoming`] is.
async fn receive(
    files: &std::sync::Arc<crate::store::checkpoint_files::CheckpointFiles>,
    run_id: i64,
    ext: &str,
    body: axum::body::Body,
    declared: u64,
) -> Result<(Incoming, String), ApiError> {
    use futures_util::StreamExt;
    use sha2::Digest;
    let mut hasher = sha2::Sha256::new();
    let mut incoming = files
        .create_with(run_id, ext)
        .await
        .map_err(storage_error)?;
    let mut stream = body.into_data_stream();
    while let Some(chunk) = stream.next().await {
        let chunk = chunk.map_err(|e| ApiError::BadRequest(format!("reading the upload: {e}")))?;
        if incoming.written() + chunk.len() as u64 > declared {
            return Err(ApiError::PayloadTooLarge(format!(
                "the body is longer than the {declared} bytes its Content-Length declares"
            )));
        }
        hasher.update(&chunk);
        incoming.write(&chunk).await.map_err(storage_error)?;
    }
    if incoming.written() < declared {
        return Err(ApiError::BadRequest(format!(
            "the body ended after {} of the {declared} bytes its Content-Length declares",
            incoming.written()
        )));
    }
    let hex = raftsweep_api::checkpoint::hex(&hasher.finalize());
    Ok((incoming, hex))
}

/// A checkpoint file that could not be written: 503 with `Retry-After` when the disk
/// is full (the worker keeps its run and tries at its next checkpoint), else a 500.
fn storage_error(e: std::io::Error) -> ApiError {
    if e.kind() == std::io::ErrorKind::StorageFull {
        tracing::warn!("a checkpoint was refused: the disk is full");
        ApiError::Unavailable("the server's disk is full; the checkpoint was not stored".into())
    } else {
        ApiError::Internal(anyhow::Error::new(e).context("writing a checkpoint file"))
    }
}

/// The output times of the runs of cell row `cell_row`.
async fn schedule_of(
    state: &AppState,
    conn: &mut SqliteConnection,
    cell_row: i64,
) -> Result<Schedule, ApiError> {
    if let Some(schedule) = state.schedules.get(cell_row) {
        return Ok(schedule);
    }
    let config = run_config(conn, cell_row, 0).await?;
    Ok(state.schedules.insert(cell_row, config.output_times()))
}

fn check_finite(field: &str, x: f64) -> Result<(), ApiError> {
    if x.is_finite() && x >= 0.0 {
        Ok(())
    } else {
        Err(ApiError::field(
            field,
            format!("must be a non-negative number, got {x}"),
        ))
    }
}

/// Renew the lease and report progress; the reply says whether to go on.
#[utoipa::path(
    post, path = "/api/v1/runs/{id}/heartbeat", tag = "workers",
    params(("id" = i64, Path, description = "Run id")),
    request_body = Heartbeat,
    responses(
        (status = 200, body = HeartbeatReply),
        (status = 409, description = "Stale lease", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn heartbeat(
    State(state): State<AppState>,
    caller: CallerExt,
    AppPath(run_id): AppPath<i64>,
    AppJson(hb): AppJson<Heartbeat>,
) -> Result<axum::Json<HeartbeatReply>, ApiError> {
    let p = &hb.progress;
    check_finite("/progress/t_s", p.t_s)?;
    check_finite("/progress/t_final_s", p.t_final_s)?;
    check_finite("/progress/wall_s", p.wall_s)?;
    let mut tx = state.db.writer.begin().await?;
    // The expiry counts from when the writer is ours, not from the request's arrival:
    // a heartbeat that waited behind a long write still renews a full lease.
    let now = now_ms();
    let expires = now + millis(state.config.lease_ttl());
    let update = ProgressUpdate {
        t_s: p.t_s,
        steps: p.steps,
        wall_s: p.wall_s,
    };
    let Some(renewed) =
        store::runs::heartbeat_run(&mut tx, run_id, &hb.lease_token, expires, update).await?
    else {
        return Err(refuse(&state, &mut tx, run_id, "heartbeat").await);
    };
    ensure_owner(&mut tx, &caller_of(&caller), renewed.worker_id).await?;
    store::workers::touch_worker(&mut tx, renewed.worker_id, now).await?;
    tx.commit().await?;
    Metrics::inc(&state.metrics.heartbeats, 1);
    Ok(axum::Json(HeartbeatReply {
        command: command_for(renewed.sweep_state),
        lease_ttl_s: state.config.lease_ttl_s,
    }))
}

/// Store a batch of samples of the current attempt; samples already stored (same
/// output index) are counted as duplicates and left as they are. A batch with any
/// sample outside the run's schedule (index, time) or with impossible values is
/// refused whole (422, each sample named).
#[utoipa::path(
    post, path = "/api/v1/runs/{id}/samples", tag = "workers",
    params(("id" = i64, Path, description = "Run id")),
    request_body = SampleBatch,
    responses(
        (status = 200, body = SamplesAccepted),
        (status = 409, description = "Stale lease", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Not the lease's attempt", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn upload_samples(
    State(state): State<AppState>,
    caller: CallerExt,
    AppPath(run_id): AppPath<i64>,
    AppJson(batch): AppJson<SampleBatch>,
) -> Result<axum::Json<SamplesAccepted>, ApiError> {
    let mut tx = state.db.writer.begin().await?;
    let run = leased(
        &state,
        &mut tx,
        &caller,
        run_id,
        &batch.lease_token,
        "samples",
    )
    .await?;
    if batch.attempt as i64 != run.current_attempt {
        return Err(ApiError::field(
            "/attempt",
            format!(
                "the lease is for attempt {}, the batch says {}",
                run.current_attempt, batch.attempt
            ),
        ));
    }
    let schedule = schedule_of(&state, &mut tx, run.cell_id).await?;
    let problems: Vec<FieldError> = batch
        .samples
        .iter()
        .enumerate()
        .filter_map(|(k, rec)| check_sample(&schedule, rec, k))
        .collect();
    if !problems.is_empty() {
        tracing::warn!(
            run_id,
            attempt = run.current_attempt,
            refused = problems.len(),
            "samples outside the run's schedule refused"
        );
        return Err(ApiError::Validation(problems));
    }
    let (mut inserted, mut duplicates) = (0u64, 0u64);
    for rec in &batch.samples {
        if store::samples::insert_sample(&mut tx, run_id, run.current_attempt, rec).await? {
            inserted += 1;
        } else {
            duplicates += 1;
        }
    }
    tx.commit().await?;
    Metrics::inc(&state.metrics.samples_inserted, inserted);
    Metrics::inc(&state.metrics.samples_duplicate, duplicates);
    tracing::debug!(
        run_id,
        attempt = run.current_attempt,
        inserted,
        duplicates,
        "samples stored"
    );
    Ok(axum::Json(SamplesAccepted {
        inserted,
        duplicates,
    }))
}

/// Finish a run: succeeds only if the attempt has a stored sample at every output time
/// of the run's schedule.
#[utoipa::path(
    post, path = "/api/v1/runs/{id}/complete", tag = "workers",
    params(("id" = i64, Path, description = "Run id")),
    request_body = CompleteRun,
    responses(
        (status = 200, body = RunStateReply),
        (status = 409, description = "Stale lease", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Samples missing", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn complete(
    State(state): State<AppState>,
    caller: CallerExt,
    AppPath(run_id): AppPath<i64>,
    AppJson(req): AppJson<CompleteRun>,
) -> Result<axum::Json<RunStateReply>, ApiError> {
    let now = now_ms();
    let summary_json = to_json("run summary", &req.summary)?;
    let mut tx = state.db.writer.begin().await?;
    let run = leased(
        &state,
        &mut tx,
        &caller,
        run_id,
        &req.lease_token,
        "complete",
    )
    .await?;
    let attempt = run.current_attempt;
    let expected = schedule_of(&state, &mut tx, run.cell_id).await?.len();
    if req.outputs as usize != expected {
        return Err(ApiError::field(
            "/outputs",
            format!(
                "the run has {expected} output times, the worker reports {} outputs",
                req.outputs
            ),
        ));
    }
    // Stored samples are at distinct indices of the schedule, so the count says
    // whether every output is there.
    let stored = store::samples::count_samples(&mut tx, run_id, attempt).await?;
    if stored != expected as i64 {
        return Err(ApiError::field(
            "/outputs",
            format!(
                "attempt {attempt} has {stored} of the run's {expected} samples stored; \
                 upload the missing samples first"
            ),
        ));
    }
    let wall_s = store::samples::last_sample_wall_s(&mut tx, run_id, attempt).await?;
    let lease = ledger::Lease::of(run_id, &run, &req.lease_token);
    let outcome = ledger::Outcome::Succeeded {
        summary_json: &summary_json,
        wall_s,
    };
    if ledger::end_attempt(&mut tx, lease, &outcome, now).await? == ledger::Ended::Stale {
        return Err(refuse(&state, &mut tx, run_id, "complete").await);
    }
    tx.commit().await?;
    tracing::info!(run_id, attempt, outputs = req.outputs, "run succeeded");
    Ok(axum::Json(RunStateReply {
        run_id,
        state: RunState::Succeeded,
    }))
}

fn clip(s: &str) -> String {
    let s = s.trim();
    match s.char_indices().nth(MAX_ERROR_CHARS) {
        Some((i, _)) => format!("{}…", &s[..i]),
        None => s.to_string(),
    }
}

/// Report a failed attempt. Infrastructure failures are retried after a backoff while
/// attempts remain; divergence and invalid input fail the run.
#[utoipa::path(
    post, path = "/api/v1/runs/{id}/fail", tag = "workers",
    params(("id" = i64, Path, description = "Run id")),
    request_body = FailRun,
    responses(
        (status = 200, body = RunStateReply),
        (status = 409, description = "Stale lease", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn fail(
    State(state): State<AppState>,
    caller: CallerExt,
    AppPath(run_id): AppPath<i64>,
    AppJson(req): AppJson<FailRun>,
) -> Result<axum::Json<RunStateReply>, ApiError> {
    let now = now_ms();
    let error = clip(&req.error);
    let class = req.class;
    let mut tx = state.db.writer.begin().await?;
    let run = leased(&state, &mut tx, &caller, run_id, &req.lease_token, "fail").await?;
    let used = run.attempts_used.max(0) as u32;
    let failure = if class == FailureClass::Crashed {
        let earlier = store::attempts::count_class(&mut tx, run_id, class).await?;
        AttemptFailure::Crashed {
            crashes: u32::try_from(earlier).unwrap_or(u32::MAX).saturating_add(1),
        }
    } else {
        AttemptFailure::Reported(class)
    };
    let next = after_failure(
        failure,
        used,
        run.max_attempts.max(0) as u32,
        run.sweep_state,
    );
    let not_before = (next == RunState::RetryWait)
        .then(|| now + retry_backoff_ms(state.config.retry_backoff(), used));
    let run_error = match failure {
        AttemptFailure::Crashed { crashes } if next == RunState::Failed => format!(
            "attempt {} ({class}): {error}; {crashes} attempts crashed their worker, so it is not retried",
            run.current_attempt
        ),
        _ => format!("attempt {} ({class}): {error}", run.current_attempt),
    };
    let lease = ledger::Lease::of(run_id, &run, &req.lease_token);
    let outcome = ledger::Outcome::Ended {
        outcome: AttemptOutcome::Failed,
        error_class: Some(class),
        error: Some(&error),
        run: LeaseEnd {
            state: next,
            not_before_ms: not_before,
            error: Some(&run_error),
            refund_attempt: false,
            now_ms: now,
        },
    };
    if ledger::end_attempt(&mut tx, lease, &outcome, now).await? == ledger::Ended::Stale {
        return Err(refuse(&state, &mut tx, run_id, "fail").await);
    }
    tx.commit().await?;
    tracing::info!(
        run_id,
        attempt = run.current_attempt,
        class = class.as_str(),
        next = next.as_str(),
        error = %crate::text::for_log(&error),
        "run attempt failed"
    );
    Ok(axum::Json(RunStateReply {
        run_id,
        state: next,
    }))
}

/// Give the run back without spending an attempt (worker shutdown, pause, cancel): it
/// is queued again, or cancelled if its sweep was cancelled.
#[utoipa::path(
    post, path = "/api/v1/runs/{id}/release", tag = "workers",
    params(("id" = i64, Path, description = "Run id")),
    request_body = ReleaseRun,
    responses(
        (status = 200, body = RunStateReply),
        (status = 409, description = "Stale lease", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn release(
    State(state): State<AppState>,
    caller: CallerExt,
    AppPath(run_id): AppPath<i64>,
    AppJson(req): AppJson<ReleaseRun>,
) -> Result<axum::Json<RunStateReply>, ApiError> {
    let now = now_ms();
    let reason = clip(&req.reason);
    let mut tx = state.db.writer.begin().await?;
    let run = leased(
        &state,
        &mut tx,
        &caller,
        run_id,
        &req.lease_token,
        "release",
    )
    .await?;
    let next = after_release(run.sweep_state);
    let outcome = if next == RunState::Cancelled {
        AttemptOutcome::Cancelled
    } else {
        AttemptOutcome::Released
    };
    let lease = ledger::Lease::of(run_id, &run, &req.lease_token);
    let ending = ledger::Outcome::Ended {
        outcome,
        error_class: None,
        error: (!reason.is_empty()).then_some(reason.as_str()),
        run: LeaseEnd {
            state: next,
            not_before_ms: None,
            error: None,
            refund_attempt: true,
            now_ms: now,
        },
    };
    if ledger::end_attempt(&mut tx, lease, &ending, now).await? == ledger::Ended::Stale {
        return Err(refuse(&state, &mut tx, run_id, "release").await);
    }
    tx.commit().await?;
    if next == RunState::Queued {
        state.wake_claimers();
    }
    tracing::info!(
        run_id,
        attempt = run.current_attempt,
        next = next.as_str(),
        reason = %crate::text::for_log(&reason),
        "run released"
    );
    Ok(axum::Json(RunStateReply {
        run_id,
        state: next,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_may_be_ten_times_its_levels_measured_size() {
        let mib = 1u64 << 20;
        assert_eq!(checkpoint_limit(1), mib);
        assert_eq!(checkpoint_limit(3), 4 * mib);
        assert_eq!(checkpoint_limit(4), 16 * mib);
        assert_eq!(checkpoint_limit(5), 64 * mib);
        assert_eq!(checkpoint_limit(7), CHECKPOINT_BODY_LIMIT as u64);
        assert_eq!(checkpoint_limit(u32::MAX), CHECKPOINT_BODY_LIMIT as u64);
    }
}
