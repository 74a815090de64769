//! `attempts`: one row per lease of a run, kept with its outcome and error.

use raftsweep_api::types::{AttemptOutcome, FailureClass};
use sqlx::SqliteConnection;

pub async fn insert_attempt(
    conn: &mut SqliteConnection,
    run_id: i64,
    attempt: i64,
    worker_id: i64,
    now_ms: i64,
) -> sqlx::Result<()> {
    sqlx::query(
        "INSERT INTO attempts (run_id, attempt, worker_id, started_at_ms, outcome)
         VALUES (?1, ?2, ?3, ?4, 'running')",
    )
    .bind(run_id)
    .bind(attempt)
    .bind(worker_id)
    .bind(now_ms)
    .execute(conn)
    .await?;
    Ok(())
}

/// How an attempt ended.
#[derive(Clone, Debug)]
pub struct AttemptEnd<'a> {
    /// Any outcome but `running`.
    pub outcome: AttemptOutcome,
    pub error_class: Option<FailureClass>,
    pub error: Option<&'a str>,
    pub now_ms: i64,
}

/// Closes a running attempt; whether it was running.
pub async fn end_attempt(
    conn: &mut SqliteConnection,
    run_id: i64,
    attempt: i64,
    end: &AttemptEnd<'_>,
) -> sqlx::Result<bool> {
    let r = sqlx::query(
        "UPDATE attempts SET outcome = ?3, error_class = ?4, error = ?5, ended_at_ms = ?6
         WHERE run_id = ?1 AND attempt = ?2 AND outcome = 'running'",
    )
    .bind(run_id)
    .bind(attempt)
    .bind(end.outcome.as_str())
    .bind(end.error_class.map(FailureClass::as_str))
    .bind(end.error)
    .bind(end.now_ms)
    .execute(conn)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// An attempt as `GET /runs/{id}` shows it.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct AttemptRow {
    pub attempt: i64,
    pub worker_id: i64,
    pub worker_name: String,
    pub worker_token: Option<String>,
    pub started_at_ms: i64,
    pub ended_at_ms: Option<i64>,
    #[sqlx(try_from = "String")]
    pub outcome: AttemptOutcome,
    /// Decode with [`super::decode_name`].
    pub error_class: Option<String>,
    pub error: Option<String>,
    pub samples: i64,
    pub resumed_from_t_s: Option<f64>,
}

/// The attempts of a run in order, each with its sample count.
pub async fn list_attempts(
    conn: &mut SqliteConnection,
    run_id: i64,
) -> sqlx::Result<Vec<AttemptRow>> {
    sqlx::query_as(
        "SELECT a.attempt, a.worker_id, w.name AS worker_name, w.token_name AS worker_token,
                a.started_at_ms, a.ended_at_ms,
                a.outcome, a.error_class, a.error, a.resumed_from_t_s,
                (SELECT COUNT(*) FROM samples s
                 WHERE s.run_id = a.run_id AND s.attempt = a.attempt) AS samples
         FROM attempts a JOIN workers w ON w.id = a.worker_id
         WHERE a.run_id = ?1 ORDER BY a.attempt",
    )
    .bind(run_id)
    .fetch_all(conn)
    .await
}

/// The numbers of the attempts of a run that ended by lease expiry.
pub async fn expired_attempts(conn: &mut SqliteConnection, run_id: i64) -> sqlx::Result<Vec<i64>> {
    sqlx::query_scalar(
        "SELECT attempt FROM attempts WHERE run_id = ?1 AND outcome = 'expired' ORDER BY attempt",
    )
    .bind(run_id)
    .fetch_all(conn)
    .await
}

/// How many attempts of a run failed with `class`.
pub async fn count_class(
    conn: &mut SqliteConnection,
    run_id: i64,
    class: FailureClass,
) -> sqlx::Result<i64> {
    sqlx::query_scalar(
        "SELECT COUNT(*) FROM attempts
         WHERE run_id = ?1 AND outcome = 'failed' AND error_class = ?2",
    )
    .bind(run_id)
    .bind(class.as_str())
    .fetch_one(conn)
    .await
}
