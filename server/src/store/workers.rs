//! `workers`: registered workers and when they were last heard from.

use raftsweep_api::types::RegisterWorker;
use sqlx::SqliteConnection;

/// Registers a worker under the token `token_name` (which alone may act for it); its id.
pub async fn insert_worker(
    conn: &mut SqliteConnection,
    w: &RegisterWorker,
    token_name: Option<&str>,
    now_ms: i64,
) -> sqlx::Result<i64> {
    sqlx::query_scalar(
        "INSERT INTO workers (name, host, concurrency, version, registered_at_ms, last_seen_at_ms,
                              token_name)
         VALUES (?1, ?2, ?3, ?4, ?5, ?5, ?6)
         RETURNING id",
    )
    .bind(&w.name)
    .bind(&w.host)
    .bind(w.concurrency as i64)
    .bind(&w.version)
    .bind(now_ms)
    .bind(token_name)
    .fetch_one(conn)
    .await
}

/// Records that worker `id` was heard from; whether it exists.
pub async fn touch_worker(conn: &mut SqliteConnection, id: i64, now_ms: i64) -> sqlx::Result<bool> {
    let r = sqlx::query("UPDATE workers SET last_seen_at_ms = ?2 WHERE id = ?1")
        .bind(id)
        .bind(now_ms)
        .execute(conn)
        .await?;
    Ok(r.rows_affected() == 1)
}

/// Workers heard from since `since_ms`.
pub async fn count_workers_seen_since(
    conn: &mut SqliteConnection,
    since_ms: i64,
) -> sqlx::Result<i64> {
    sqlx::query_scalar("SELECT COUNT(*) FROM workers WHERE last_seen_at_ms >= ?1")
        .bind(since_ms)
        .fetch_one(conn)
        .await
}
