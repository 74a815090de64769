//! `runs`: cell × seed, the unit of work, with its lease.
//!
//! Every statement a worker's write leads to is conditional on
//! `state = 'running' AND lease_token = ?` (fencing): a stale token matches no row.

use raftsweep_api::types::{RunState, SweepState};
use sqlx::SqliteConnection;

/// A run to insert (queued). What it executes is its cell's configuration with its
/// seed (`api::spec::Cell::run_config`), stored once per cell.
#[derive(Debug)]
pub struct NewRun {
    pub sweep_id: i64,
    pub cell_id: i64,
    pub seed: u64,
    pub priority: i32,
    pub max_attempts: u32,
    pub t_final_s: f64,
    pub now_ms: i64,
}

pub async fn insert_run(conn: &mut SqliteConnection, r: &NewRun) -> sqlx::Result<()> {
    sqlx::query(
        "INSERT INTO runs (sweep_id, cell_id, seed, state, priority, max_attempts, t_final_s,
                           created_at_ms)
         VALUES (?1, ?2, ?3, 'queued', ?4, ?5, ?6, ?7)",
    )
    .bind(r.sweep_id)
    .bind(r.cell_id)
    .bind(super::to_db(r.seed))
    .bind(r.priority)
    .bind(r.max_attempts as i64)
    .bind(r.t_final_s)
    .bind(r.now_ms)
    .execute(conn)
    .await?;
    Ok(())
}

/// The run a new run of a cell with `identity` and `seed` can be served from: the first
/// succeeded run computed (not itself reused) for a cell of that identity and seed by
/// solver `version`, as its summary says.
pub async fn find_result(
    conn: &mut SqliteConnection,
    identity: &str,
    seed: u64,
    version: &str,
) -> sqlx::Result<Option<i64>> {
    sqlx::query_scalar(
        "SELECT r.id FROM cells c JOIN runs r ON r.cell_id = c.id
         WHERE c.identity = ?1 AND r.seed = ?2 AND r.state = 'succeeded'
           AND r.reused_from IS NULL
           AND json_extract(r.summary_json, '$.solver_version') = ?3
         ORDER BY r.id LIMIT 1",
    )
    .bind(identity)
    .bind(super::to_db(seed))
    .bind(version)
    .fetch_optional(conn)
    .await
}

/// Inserts `r` as succeeded with the result of run `source`: its attempt, time, steps
/// and summary (its samples are read through `reused_from`). It spent no wall time and
/// no attempt.
pub async fn insert_reused_run(
    conn: &mut SqliteConnection,
    r: &NewRun,
    source: i64,
) -> sqlx::Result<()> {
    sqlx::query(
        "INSERT INTO runs (sweep_id, cell_id, seed, state, priority, max_attempts, t_final_s,
                           created_at_ms, reused_from, current_attempt, t_s, steps,
                           summary_json, started_at_ms, finished_at_ms)
         SELECT ?1, ?2, ?3, 'succeeded', ?4, ?5, ?6, ?7, s.id, s.current_attempt, s.t_s,
                s.steps, s.summary_json, ?7, ?7
         FROM runs s WHERE s.id = ?8",
    )
    .bind(r.sweep_id)
    .bind(r.cell_id)
    .bind(super::to_db(r.seed))
    .bind(r.priority)
    .bind(r.max_attempts as i64)
    .bind(r.t_final_s)
    .bind(r.now_ms)
    .bind(source)
    .execute(conn)
    .await?;
    Ok(())
}

/// Runs per state of a sweep.
pub async fn tally_runs(
    conn: &mut SqliteConnection,
    sweep_id: i64,
) -> sqlx::Result<Vec<(RunState, i64)>> {
    let rows: Vec<(String, i64)> =
        sqlx::query_as(
            "SELECT CASE WHEN reused_from IS NULL THEN state ELSE 'reused' END AS api_state, COUNT(*) FROM runs WHERE sweep_id = ?1
             GROUP BY api_state",
        )
            .bind(sweep_id)
            .fetch_all(conn)
            .await?;
    decode_counts(rows)
}

fn decode_counts(rows: Vec<(String, i64)>) -> sqlx::Result<Vec<(RunState, i64)>> {
    rows.into_iter()
        .map(|(state, n)| Ok((super::decode_name(&state)?, n)))
        .collect()
}

/// (running, t_s, t_final_s) of a sweep's running runs (few: at most one per worker
/// slot) and cancelled runs (how far each got).
pub async fn partial_progress(
    conn: &mut SqliteConnection,
    sweep_id: i64,
) -> sqlx::Result<Vec<(bool, f64, f64)>> {
    sqlx::query_as(
        "SELECT state = 'running', t_s, t_final_s FROM runs
         WHERE sweep_id = ?1 AND state IN ('running', 'cancelled')",
    )
    .bind(sweep_id)
    .fetch_all(conn)
    .await
}

/// Mean wall time in s of a sweep's succeeded runs (the solver's, else the lease's).
pub async fn mean_succeeded_wall_s(
    conn: &mut SqliteConnection,
    sweep_id: i64,
) -> sqlx::Result<Option<f64>> {
    sqlx::query_scalar(
        "SELECT AVG(CASE WHEN wall_s > 0 THEN wall_s
                         ELSE (finished_at_ms - started_at_ms) / 1000.0 END)
         FROM runs WHERE sweep_id = ?1 AND state = 'succeeded' AND reused_from IS NULL",
    )
    .bind(sweep_id)
    .fetch_one(conn)
    .await
}

/// Runs per state over all sweeps (for `/metrics`).
pub async fn count_runs_by_state(
    conn: &mut SqliteConnection,
) -> sqlx::Result<Vec<(RunState, i64)>> {
    let rows: Vec<(String, i64)> =
        sqlx::query_as(
            "SELECT CASE WHEN reused_from IS NULL THEN state ELSE 'reused' END AS api_state, COUNT(*) FROM runs GROUP BY api_state",
        )
            .fetch_all(conn)
            .await?;
    decode_counts(rows)
}

/// A run just leased.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct ClaimedRun {
    pub id: i64,
    pub sweep_id: i64,
    pub current_attempt: i64,
    /// The cell row and seed that make its configuration.
    pub cell_id: i64,
    pub seed: i64,
}

/// Leases the next claimable run to `worker_id`, in one statement: the highest
/// priority, then lowest id, among queued runs and waiting runs whose backoff is over,
/// of active sweeps. The attempt number goes up by one and one attempt is spent.
///
/// `INDEXED BY runs_claimable` walks the claimable runs in (priority, id) order and
/// stops at the first of an active sweep; left to itself (no ANALYZE statistics) the
/// planner would gather every queued run of the active sweeps and sort them.
pub async fn claim_next_run(
    conn: &mut SqliteConnection,
    worker_id: i64,
    token: &str,
    now_ms: i64,
    expires_at_ms: i64,
) -> sqlx::Result<Option<ClaimedRun>> {
    sqlx::query_as(
        "UPDATE runs
         SET state = 'running', lease_token = ?2, lease_expires_at_ms = ?4, worker_id = ?1,
             current_attempt = COALESCE(current_attempt, 0) + 1,
             attempts_used = attempts_used + 1, started_at_ms = ?3, not_before_ms = NULL,
             t_s = 0, steps = 0, wall_s = 0, error = NULL
         WHERE id = (SELECT r.id FROM runs r INDEXED BY runs_claimable
                     WHERE r.state IN ('queued', 'retry_wait')
                       AND (r.state = 'queued' OR r.not_before_ms <= ?3)
                       AND r.sweep_id IN (SELECT s.id FROM sweeps s WHERE s.state = 'active')
                     ORDER BY r.priority DESC, r.id
                     LIMIT 1)
         RETURNING id, sweep_id, current_attempt, cell_id, seed",
    )
    .bind(worker_id)
    .bind(token)
    .bind(now_ms)
    .bind(expires_at_ms)
    .fetch_optional(conn)
    .await
}

/// Queued, running and retry_wait runs of each sweep that has work left (active or
/// paused), by sweep id; at most 1,000 sweeps (the oldest), so a scrape stays bounded.
pub async fn unfinished_runs_by_sweep(
    conn: &mut SqliteConnection,
) -> sqlx::Result<Vec<crate::metrics::SweepRuns>> {
    let rows: Vec<(i64, i64, i64, i64)> = sqlx::query_as(
        "SELECT r.sweep_id,
                SUM(r.state = 'queued'), SUM(r.state = 'running'), SUM(r.state = 'retry_wait')
         FROM runs r JOIN sweeps s ON s.id = r.sweep_id
         WHERE s.state IN ('active', 'paused')
           AND r.state IN ('queued', 'running', 'retry_wait')
         GROUP BY r.sweep_id ORDER BY r.sweep_id LIMIT 1000",
    )
    .fetch_all(conn)
    .await?;
    Ok(rows
        .into_iter()
        .map(|(sweep_id, q, r, w)| crate::metrics::SweepRuns {
            sweep_id,
            queued: q.max(0) as u64,
            running: r.max(0) as u64,
            retry_wait: w.max(0) as u64,
        })
        .collect())
}

/// How long (ms) the longest-waiting claimable run of an active sweep has been
/// claimable: since it was created, or since its backoff ended (a requeued run counts
/// from its creation, so this is an upper bound for it).
pub async fn oldest_claimable_ms(
    conn: &mut SqliteConnection,
    now_ms: i64,
) -> sqlx::Result<Option<i64>> {
    sqlx::query_scalar(
        "SELECT ?1 - MIN(CASE WHEN r.state = 'retry_wait' THEN r.not_before_ms
                              ELSE r.created_at_ms END)
         FROM runs r JOIN sweeps s ON s.id = r.sweep_id
         WHERE s.state = 'active'
           AND (r.state = 'queued' OR (r.state = 'retry_wait' AND r.not_before_ms <= ?1))",
    )
    .bind(now_ms)
    .fetch_one(conn)
    .await
}

/// The progress of a run that resumes from a checkpoint at `t_s`.
pub async fn set_progress_from(conn: &mut SqliteConnection, id: i64, t_s: f64) -> sqlx::Result<()> {
    sqlx::query("UPDATE runs SET t_s = ?2 WHERE id = ?1")
        .bind(id)
        .bind(t_s)
        .execute(conn)
        .await?;
    Ok(())
}

/// A run whose lease `token` is current, with what a worker's write needs to decide.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct LeasedRun {
    pub sweep_id: i64,
    #[sqlx(try_from = "String")]
    pub sweep_state: SweepState,
    pub current_attempt: i64,
    pub attempts_used: i64,
    pub max_attempts: i64,
    pub worker_id: i64,
    /// The run's cell row: its configuration's output schedule decides which samples
    /// exist.
    pub cell_id: i64,
}

/// Run `id` if it is running under lease `token`.
pub async fn find_leased_run(
    conn: &mut SqliteConnection,
    id: i64,
    token: &str,
) -> sqlx::Result<Option<LeasedRun>> {
    sqlx::query_as(
        "SELECT r.sweep_id, s.state AS sweep_state, r.current_attempt, r.attempts_used,
                r.max_attempts, r.worker_id, r.cell_id
         FROM runs r JOIN sweeps s ON s.id = r.sweep_id
         WHERE r.id = ?1 AND r.state = 'running' AND r.lease_token = ?2",
    )
    .bind(id)
    .bind(token)
    .fetch_optional(conn)
    .await
}

pub async fn run_exists(conn: &mut SqliteConnection, id: i64) -> sqlx::Result<bool> {
    let n: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM runs WHERE id = ?1")
        .bind(id)
        .fetch_one(conn)
        .await?;
    Ok(n > 0)
}

/// Progress reported by a heartbeat.
#[derive(Clone, Copy, Debug)]
pub struct ProgressUpdate {
    pub t_s: f64,
    pub steps: u64,
    pub wall_s: f64,
}

/// The run a heartbeat renewed.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct RenewedLease {
    pub sweep_id: i64,
    pub worker_id: i64,
    #[sqlx(try_from = "String")]
    pub sweep_state: SweepState,
}

/// Extends the lease of run `id` to `expires_at_ms` and stores its progress, if `token`
/// is current. The run's t_final_s is its configuration's: a heartbeat cannot change
/// it, and the reported t is clipped to it.
pub async fn heartbeat_run(
    conn: &mut SqliteConnection,
    id: i64,
    token: &str,
    expires_at_ms: i64,
    p: ProgressUpdate,
) -> sqlx::Result<Option<RenewedLease>> {
    sqlx::query_as(
        "UPDATE runs
         SET lease_expires_at_ms = ?3, t_s = MIN(?4, t_final_s), steps = ?5, wall_s = ?6
         WHERE id = ?1 AND state = 'running' AND lease_token = ?2
         RETURNING sweep_id, worker_id,
                   (SELECT s.state FROM sweeps s WHERE s.id = runs.sweep_id) AS sweep_state",
    )
    .bind(id)
    .bind(token)
    .bind(expires_at_ms)
    .bind(p.t_s)
    .bind(super::to_db(p.steps))
    .bind(p.wall_s)
    .fetch_optional(conn)
    .await
}

/// Marks run `id` succeeded under lease `token`; whether it matched.
pub async fn succeed_run(
    conn: &mut SqliteConnection,
    id: i64,
    token: &str,
    summary_json: &str,
    wall_s: Option<f64>,
    now_ms: i64,
) -> sqlx::Result<bool> {
    let r = sqlx::query(
        "UPDATE runs
         SET state = 'succeeded', lease_token = NULL, lease_expires_at_ms = NULL,
             summary_json = ?3, finished_at_ms = ?5, error = NULL,
             t_s = CASE WHEN t_final_s > 0 THEN t_final_s ELSE t_s END,
             wall_s = COALESCE(?4, wall_s)
         WHERE id = ?1 AND state = 'running' AND lease_token = ?2",
    )
    .bind(id)
    .bind(token)
    .bind(summary_json)
    .bind(wall_s)
    .bind(now_ms)
    .execute(conn)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// Where a lease that did not succeed leaves its run.
#[derive(Clone, Debug)]
pub struct LeaseEnd<'a> {
    /// `queued`, `retry_wait`, `failed` or `cancelled`.
    pub state: RunState,
    pub not_before_ms: Option<i64>,
    pub error: Option<&'a str>,
    /// Give the attempt back (a release).
    pub refund_attempt: bool,
    pub now_ms: i64,
}

/// Ends the lease `token` of run `id` without success; whether it matched.
pub async fn end_lease(
    conn: &mut SqliteConnection,
    id: i64,
    token: &str,
    end: &LeaseEnd<'_>,
) -> sqlx::Result<bool> {
    let r = sqlx::query(
        "UPDATE runs
         SET state = ?3, lease_token = NULL, lease_expires_at_ms = NULL, not_before_ms = ?4,
             error = COALESCE(?5, error),
             attempts_used = attempts_used - ?6,
             finished_at_ms = CASE WHEN ?3 IN ('failed', 'cancelled') THEN ?7 ELSE NULL END
         WHERE id = ?1 AND state = 'running' AND lease_token = ?2",
    )
    .bind(id)
    .bind(token)
    .bind(end.state.as_str())
    .bind(end.not_before_ms)
    .bind(end.error)
    .bind(if end.refund_attempt { 1i64 } else { 0 })
    .bind(end.now_ms)
    .execute(conn)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// Cancels the queued and waiting runs of a sweep; how many.
pub async fn cancel_pending_runs(
    conn: &mut SqliteConnection,
    sweep_id: i64,
    now_ms: i64,
) -> sqlx::Result<u64> {
    let r = sqlx::query(
        "UPDATE runs SET state = 'cancelled', not_before_ms = NULL, finished_at_ms = ?2
         WHERE sweep_id = ?1 AND state IN ('queued', 'retry_wait')",
    )
    .bind(sweep_id)
    .bind(now_ms)
    .execute(conn)
    .await?;
    Ok(r.rows_affected())
}

/// Puts the failed runs of a sweep back in the queue with a fresh attempt budget
/// (their attempts stay in the history); how many.
pub async fn requeue_failed_runs(conn: &mut SqliteConnection, sweep_id: i64) -> sqlx::Result<u64> {
    let r = sqlx::query(
        "UPDATE runs SET state = 'queued', attempts_used = 0, error = NULL,
                         finished_at_ms = NULL, not_before_ms = NULL
         WHERE sweep_id = ?1 AND state = 'failed'",
    )
    .bind(sweep_id)
    .execute(conn)
    .await?;
    Ok(r.rows_affected())
}

/// A running run whose lease ran out.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct ExpiredRun {
    pub id: i64,
    pub sweep_id: i64,
    #[sqlx(try_from = "String")]
    pub sweep_state: SweepState,
    pub lease_token: String,
    pub current_attempt: i64,
    pub attempts_used: i64,
    pub max_attempts: i64,
    pub worker_id: Option<i64>,
}

/// Running runs whose lease expired before `now_ms` (through the partial index of
/// leases, not a scan of all runs).
pub async fn find_expired_runs(
    conn: &mut SqliteConnection,
    now_ms: i64,
) -> sqlx::Result<Vec<ExpiredRun>> {
    sqlx::query_as(
        "SELECT r.id, r.sweep_id, s.state AS sweep_state, r.lease_token, r.current_attempt,
                r.attempts_used, r.max_attempts, r.worker_id
         FROM runs r INDEXED BY runs_leased JOIN sweeps s ON s.id = r.sweep_id
         WHERE r.state = 'running' AND r.lease_expires_at_ms < ?1
         ORDER BY r.id",
    )
    .bind(now_ms)
    .fetch_all(conn)
    .await
}

/// The columns of a run a listing shows.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct RunListRow {
    pub id: i64,
    pub cell_key: String,
    pub seed: i64,
    #[sqlx(try_from = "String")]
    pub state: RunState,
    /// The run whose result this one is (state `reused`).
    pub reused_from: Option<i64>,
    /// The cell's solver model, level, line-tension scale and potential root (from its
    /// stored JSON; the symmetric ½ for cells stored before the root existed).
    pub model: String,
    pub level: i64,
    pub line_tension_scale: f64,
    pub potential_root: f64,
    pub eta_lo_pa_s_m: f64,
    pub eta_ld_pa_s_m: f64,
    pub line_tension_pn: f64,
    pub t_s: f64,
    pub t_final_s: f64,
    pub steps: i64,
    pub wall_s: f64,
    pub attempts_used: i64,
    pub domain_count: Option<i64>,
    pub error: Option<String>,
}

/// Runs of a sweep by id after `after`, optionally of one state, each with the domain
/// count of its current attempt's latest output.
pub async fn list_runs(
    conn: &mut SqliteConnection,
    sweep_id: i64,
    state: Option<RunState>,
    after: Option<i64>,
    limit: u32,
) -> sqlx::Result<Vec<RunListRow>> {
    sqlx::query_as(
        "SELECT r.id, c.cell_key, r.seed,
                CASE WHEN r.reused_from IS NULL THEN r.state ELSE 'reused' END AS state,
                r.reused_from,
                json_extract(c.cell_json, '$.solver.model') AS model,
                json_extract(c.cell_json, '$.solver.level') AS level,
                json_extract(c.cell_json, '$.solver.line_tension_scale')
                    AS line_tension_scale,
                COALESCE(json_extract(c.cell_json, '$.solver.potential_root'), ?5)
                    AS potential_root,
                c.eta_lo_pa_s_m, c.eta_ld_pa_s_m, c.line_tension_pn, r.t_s, r.t_final_s, r.steps, r.wall_s, r.attempts_used,
                (SELECT s.domain_count FROM samples s
                 WHERE s.run_id = COALESCE(r.reused_from, r.id) AND s.attempt = r.current_attempt
                 ORDER BY s.output_index DESC LIMIT 1) AS domain_count,
                r.error
         FROM runs r JOIN cells c ON c.id = r.cell_id
         WHERE r.sweep_id = ?1 AND r.id > ?3
           AND (?2 IS NULL OR CASE WHEN r.reused_from IS NULL THEN r.state ELSE 'reused' END = ?2)
         ORDER BY r.id LIMIT ?4",
    )
    .bind(sweep_id)
    .bind(state.map(RunState::as_str))
    .bind(after.unwrap_or(0))
    .bind(limit as i64)
    .bind(raftsweep_api::SYMMETRIC_POTENTIAL_ROOT)
    .fetch_all(conn)
    .await
}

/// A stored run with its cell.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct RunRow {
    pub id: i64,
    pub sweep_id: i64,
    pub cell_key: String,
    pub cell_json: String,
    pub seed: i64,
    #[sqlx(try_from = "String")]
    pub state: RunState,
    pub attempts_used: i64,
    pub max_attempts: i64,
    pub current_attempt: Option<i64>,
    pub t_s: f64,
    pub t_final_s: f64,
    pub steps: i64,
    pub wall_s: f64,
    pub error: Option<String>,
    pub summary_json: Option<String>,
    /// The run whose result this one is (state `reused`).
    pub reused_from: Option<i64>,
    pub created_at_ms: i64,
    pub finished_at_ms: Option<i64>,
}

pub async fn get_run(conn: &mut SqliteConnection, id: i64) -> sqlx::Result<Option<RunRow>> {
    sqlx::query_as(
        "SELECT r.id, r.sweep_id, c.cell_key, c.cell_json, r.seed,
                CASE WHEN r.reused_from IS NULL THEN r.state ELSE 'reused' END AS state,
                r.reused_from, r.attempts_used, r.max_attempts, r.current_attempt, r.t_s, r.t_final_s,
                r.steps, r.wall_s, r.error, r.summary_json, r.created_at_ms, r.finished_at_ms
         FROM runs r JOIN cells c ON c.id = r.cell_id
         WHERE r.id = ?1",
    )
    .bind(id)
    .fetch_optional(conn)
    .await
}
