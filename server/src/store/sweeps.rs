//! `sweeps`: one row per submitted sweep.

use raftsweep_api::types::SweepState;
use sqlx::SqliteConnection;

/// A sweep to insert.
#[derive(Debug)]
pub struct NewSweep<'a> {
    pub name: &'a str,
    pub spec_json: &'a str,
    pub normalized_json: &'a str,
    pub idempotency_key: Option<&'a str>,
    pub request_hash: &'a str,
    pub priority: i32,
    pub max_attempts: u32,
    /// The name of the token that created it (`None` without tokens).
    pub created_by: Option<&'a str>,
    pub now_ms: i64,
}

/// A stored sweep.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct SweepRow {
    pub id: i64,
    pub name: String,
    #[sqlx(try_from = "String")]
    pub state: SweepState,
    pub spec_json: String,
    pub normalized_json: String,
    pub created_by: Option<String>,
    pub created_at_ms: i64,
    pub updated_at_ms: i64,
}

/// The columns of a sweep a listing shows.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct SweepHead {
    pub id: i64,
    pub name: String,
    #[sqlx(try_from = "String")]
    pub state: SweepState,
    pub created_at_ms: i64,
    pub normalized_json: String,
}

/// Inserts an active sweep; its id.
pub async fn insert_sweep(conn: &mut SqliteConnection, s: &NewSweep<'_>) -> sqlx::Result<i64> {
    sqlx::query_scalar(
        "INSERT INTO sweeps (name, state, spec_json, normalized_json, idempotency_key,
                             request_hash, priority, max_attempts, created_by, created_at_ms,
                             updated_at_ms)
         VALUES (?1, 'active', ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?9)
         RETURNING id",
    )
    .bind(s.name)
    .bind(s.spec_json)
    .bind(s.normalized_json)
    .bind(s.idempotency_key)
    .bind(s.request_hash)
    .bind(s.priority)
    .bind(s.max_attempts as i64)
    .bind(s.created_by)
    .bind(s.now_ms)
    .fetch_one(conn)
    .await
}

/// The id and request hash of the sweep created with `key`.
pub async fn find_sweep_by_idempotency_key(
    conn: &mut SqliteConnection,
    key: &str,
) -> sqlx::Result<Option<(i64, String)>> {
    sqlx::query_as("SELECT id, request_hash FROM sweeps WHERE idempotency_key = ?1")
        .bind(key)
        .fetch_optional(conn)
        .await
}

pub async fn get_sweep(conn: &mut SqliteConnection, id: i64) -> sqlx::Result<Option<SweepRow>> {
    sqlx::query_as(
        "SELECT id, name, state, spec_json, normalized_json, created_by, created_at_ms,
                updated_at_ms
         FROM sweeps WHERE id = ?1",
    )
    .bind(id)
    .fetch_optional(conn)
    .await
}

/// The state of sweep `id`.
pub async fn get_sweep_state(
    conn: &mut SqliteConnection,
    id: i64,
) -> sqlx::Result<Option<SweepState>> {
    let state: Option<String> = sqlx::query_scalar("SELECT state FROM sweeps WHERE id = ?1")
        .bind(id)
        .fetch_optional(conn)
        .await?;
    state.as_deref().map(super::decode_name).transpose()
}

/// The name of sweep `id`'s composition (a preset's, or `explicit`); `None` when there
/// is no such sweep.
pub async fn composition_name(
    conn: &mut SqliteConnection,
    id: i64,
) -> sqlx::Result<Option<String>> {
    let row: Option<Option<String>> = sqlx::query_scalar(
        "SELECT json_extract(normalized_json, '$.composition.name') FROM sweeps WHERE id = ?1",
    )
    .bind(id)
    .fetch_optional(conn)
    .await?;
    Ok(row.map(|name| name.unwrap_or_else(|| "explicit".into())))
}

/// Which sweeps a listing shows.
#[derive(Clone, Copy, Debug, Default)]
pub struct SweepFilter<'a> {
    pub state: Option<SweepState>,
    /// Text the name contains, compared case-insensitively (ASCII).
    pub name: Option<&'a str>,
}

pub async fn list_sweeps(
    conn: &mut SqliteConnection,
    before: Option<i64>,
    limit: u32,
    filter: &SweepFilter<'_>,
) -> sqlx::Result<Vec<SweepHead>> {
    sqlx::query_as(
        "SELECT id, name, state, created_at_ms, normalized_json FROM sweeps
         WHERE (?1 IS NULL OR id < ?1)
           AND (?3 IS NULL OR state = ?3)
           AND (?4 IS NULL OR instr(lower(name), lower(?4)) > 0)
         ORDER BY id DESC LIMIT ?2",
    )
    .bind(before)
    .bind(limit as i64)
    .bind(filter.state.map(|s| s.as_str()))
    .bind(filter.name)
    .fetch_all(conn)
    .await
}

/// Replaces the normalized form of sweep `id` (its seeds grew).
pub async fn set_normalized_json(
    conn: &mut SqliteConnection,
    id: i64,
    normalized_json: &str,
    now_ms: i64,
) -> sqlx::Result<()> {
    sqlx::query("UPDATE sweeps SET normalized_json = ?2, updated_at_ms = ?3 WHERE id = ?1")
        .bind(id)
        .bind(normalized_json)
        .bind(now_ms)
        .execute(conn)
        .await?;
    Ok(())
}

/// Sets the state of sweep `id` (no check of the old state: the caller decided).
pub async fn set_sweep_state(
    conn: &mut SqliteConnection,
    id: i64,
    state: SweepState,
    now_ms: i64,
) -> sqlx::Result<u64> {
    let r = sqlx::query(
        "UPDATE sweeps SET state = ?2, updated_at_ms = ?3 WHERE id = ?1 AND state <> ?2",
    )
    .bind(id)
    .bind(state.as_str())
    .bind(now_ms)
    .execute(conn)
    .await?;
    Ok(r.rows_affected())
}

/// Marks sweep `id` completed if it is active or paused and every run is terminal;
/// whether it did.
pub async fn complete_sweep_if_done(
    conn: &mut SqliteConnection,
    id: i64,
    now_ms: i64,
) -> sqlx::Result<bool> {
    let r = sqlx::query(
        "UPDATE sweeps SET state = 'completed', updated_at_ms = ?2
         WHERE id = ?1 AND state IN ('active', 'paused')
           AND NOT EXISTS (SELECT 1 FROM runs
                           WHERE sweep_id = ?1
                             AND state IN ('queued', 'running', 'retry_wait'))",
    )
    .bind(id)
    .bind(now_ms)
    .execute(conn)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// Sweeps stored.
pub async fn count_sweeps(conn: &mut SqliteConnection) -> sqlx::Result<i64> {
    sqlx::query_scalar("SELECT COUNT(*) FROM sweeps")
        .fetch_one(conn)
        .await
}
