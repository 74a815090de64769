//! `calibrations`, `calibration_points` and `calibration_point_sweeps`: a calibration,
//! the points it proposed, and the ordinary sweeps that evaluate each point (one per
//! composition).

use raftsweep_api::calibration::CalibrationState;
use sqlx::SqliteConnection;

/// A stored calibration.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct CalibrationRow {
    pub id: i64,
    pub name: String,
    #[sqlx(try_from = "String")]
    pub state: CalibrationState,
    pub normalized_json: String,
    pub note: Option<String>,
    pub created_by: Option<String>,
    pub created_at_ms: i64,
    pub updated_at_ms: i64,
}

/// A stored point, with its sweeps and how many of them are still running.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct PointRow {
    pub point_index: i64,
    /// Its first composition's sweep.
    pub sweep_id: i64,
    /// Every sweep of the point, in the order of the compositions (a JSON array).
    pub sweep_ids_json: String,
    /// Its sweeps neither completed nor cancelled.
    pub unfinished: i64,
    /// Its cancelled sweeps.
    pub cancelled: i64,
    pub x_json: String,
    pub core_hours: f64,
    pub outcome: Option<String>,
    pub objective: Option<f64>,
    pub std_error: Option<f64>,
    pub crps: Option<f64>,
    pub speed_term: Option<f64>,
    pub ordering_term: Option<f64>,
    pub compared: Option<i64>,
    pub observations_compared: Option<i64>,
    pub inside: Option<i64>,
    pub seeds: Option<i64>,
}

/// A point's score, written once its sweep is done.
#[derive(Clone, Copy, Debug, Default)]
pub struct Outcome {
    pub objective: Option<f64>,
    pub std_error: Option<f64>,
    pub crps: Option<f64>,
    pub speed_term: Option<f64>,
    pub ordering_term: Option<f64>,
    pub compared: Option<u64>,
    pub observations_compared: Option<u64>,
    pub inside: Option<u64>,
    pub seeds: Option<u64>,
}

/// Inserts a running calibration; its id.
pub async fn insert_calibration(
    conn: &mut SqliteConnection,
    name: &str,
    spec_json: &str,
    normalized_json: &str,
    created_by: Option<&str>,
    now_ms: i64,
) -> sqlx::Result<i64> {
    sqlx::query_scalar(
        "INSERT INTO calibrations (name, state, spec_json, normalized_json, created_by,
                                   created_at_ms, updated_at_ms)
         VALUES (?1, 'running', ?2, ?3, ?4, ?5, ?5) RETURNING id",
    )
    .bind(name)
    .bind(spec_json)
    .bind(normalized_json)
    .bind(created_by)
    .bind(now_ms)
    .fetch_one(conn)
    .await
}

const COLUMNS: &str =
    "id, name, state, normalized_json, note, created_by, created_at_ms, updated_at_ms";

pub async fn get_calibration(
    conn: &mut SqliteConnection,
    id: i64,
) -> sqlx::Result<Option<CalibrationRow>> {
    sqlx::query_as(sqlx::AssertSqlSafe(format!(
        "SELECT {COLUMNS} FROM calibrations WHERE id = ?1"
    )))
    .bind(id)
    .fetch_optional(conn)
    .await
}

/// Calibrations newest first, at most `limit`.
pub async fn list_calibrations(
    conn: &mut SqliteConnection,
    limit: u32,
) -> sqlx::Result<Vec<CalibrationRow>> {
    sqlx::query_as(sqlx::AssertSqlSafe(format!(
        "SELECT {COLUMNS} FROM calibrations ORDER BY id DESC LIMIT ?1"
    )))
    .bind(limit as i64)
    .fetch_all(conn)
    .await
}

/// The calibrations with a step to take: the running ones, and any with a point whose
/// sweep is done but which is not scored yet (a calibration paused or cancelled after
/// its point's last run finished is still scored).
pub async fn to_step(conn: &mut SqliteConnection) -> sqlx::Result<Vec<i64>> {
    sqlx::query_scalar(
        "SELECT c.id FROM calibrations c
         WHERE c.state = 'running'
            OR EXISTS (SELECT 1 FROM calibration_points p
                       WHERE p.calibration_id = c.id AND p.outcome IS NULL
                         AND NOT EXISTS (
                             SELECT 1 FROM calibration_point_sweeps ps
                             JOIN sweeps s ON s.id = ps.sweep_id
                             WHERE ps.calibration_id = p.calibration_id
                               AND ps.point_index = p.point_index
                               AND s.state NOT IN ('completed', 'cancelled')))
         ORDER BY c.id",
    )
    .fetch_all(conn)
    .await
}

/// Sets the state (no check of the old one: the caller decided); rows changed.
pub async fn set_state(
    conn: &mut SqliteConnection,
    id: i64,
    state: CalibrationState,
    now_ms: i64,
) -> sqlx::Result<u64> {
    let r = sqlx::query(
        "UPDATE calibrations SET state = ?2, updated_at_ms = ?3 WHERE id = ?1 AND state <> ?2",
    )
    .bind(id)
    .bind(state.as_str())
    .bind(now_ms)
    .execute(conn)
    .await?;
    Ok(r.rows_affected())
}

/// Marks a running calibration completed; whether it did.
pub async fn complete_if_running(
    conn: &mut SqliteConnection,
    id: i64,
    now_ms: i64,
) -> sqlx::Result<bool> {
    let r = sqlx::query(
        "UPDATE calibrations SET state = 'completed', updated_at_ms = ?2
         WHERE id = ?1 AND state = 'running'",
    )
    .bind(id)
    .bind(now_ms)
    .execute(conn)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// Sets or clears the note (why proposing fails); only writes when it changes.
pub async fn set_note(
    conn: &mut SqliteConnection,
    id: i64,
    note: Option<&str>,
    now_ms: i64,
) -> sqlx::Result<()> {
    sqlx::query(
        "UPDATE calibrations SET note = ?2, updated_at_ms = ?3
         WHERE id = ?1 AND note IS NOT ?2",
    )
    .bind(id)
    .bind(note)
    .bind(now_ms)
    .execute(conn)
    .await?;
    Ok(())
}

/// Replaces the normalized form (its budget grew).
pub async fn set_normalized_json(
    conn: &mut SqliteConnection,
    id: i64,
    normalized_json: &str,
    now_ms: i64,
) -> sqlx::Result<()> {
    sqlx::query("UPDATE calibrations SET normalized_json = ?2, updated_at_ms = ?3 WHERE id = ?1")
        .bind(id)
        .bind(normalized_json)
        .bind(now_ms)
        .execute(conn)
        .await?;
    Ok(())
}

/// The calibration and 0-based point index sweep `sweep_id` evaluates, if any.
pub async fn point_of_sweep(
    conn: &mut SqliteConnection,
    sweep_id: i64,
) -> sqlx::Result<Option<(i64, i64)>> {
    sqlx::query_as(
        "SELECT calibration_id, point_index FROM calibration_point_sweeps WHERE sweep_id = ?1",
    )
    .bind(sweep_id)
    .fetch_optional(conn)
    .await
}

/// Inserts a point with its sweeps (`sweep_ids`, at least one, in the order of the
/// compositions; the first is also the point row's `sweep_id`).
pub async fn insert_point(
    conn: &mut SqliteConnection,
    calibration_id: i64,
    point_index: u32,
    sweep_ids: &[i64],
    x_json: &str,
    core_hours: f64,
) -> sqlx::Result<()> {
    let Some(&first) = sweep_ids.first() else {
        return Err(sqlx::Error::Protocol("a point needs a sweep".into()));
    };
    sqlx::query(
        "INSERT INTO calibration_points (calibration_id, point_index, sweep_id, x_json,
                                         core_hours)
         VALUES (?1, ?2, ?3, ?4, ?5)",
    )
    .bind(calibration_id)
    .bind(point_index as i64)
    .bind(first)
    .bind(x_json)
    .bind(core_hours)
    .execute(&mut *conn)
    .await?;
    for (part, sweep_id) in sweep_ids.iter().enumerate() {
        sqlx::query(
            "INSERT INTO calibration_point_sweeps (calibration_id, point_index, part, sweep_id)
             VALUES (?1, ?2, ?3, ?4)",
        )
        .bind(calibration_id)
        .bind(point_index as i64)
        .bind(part as i64)
        .bind(sweep_id)
        .execute(&mut *conn)
        .await?;
    }
    Ok(())
}

/// The points of a calibration in the order proposed, with their sweeps and how many
/// of those are unfinished or cancelled.
pub async fn list_points(
    conn: &mut SqliteConnection,
    calibration_id: i64,
) -> sqlx::Result<Vec<PointRow>> {
    sqlx::query_as(
        "SELECT p.point_index, p.sweep_id,
                (SELECT json_group_array(sweep_id) FROM
                    (SELECT ps.sweep_id FROM calibration_point_sweeps ps
                     WHERE ps.calibration_id = p.calibration_id
                       AND ps.point_index = p.point_index
                     ORDER BY ps.part)) AS sweep_ids_json,
                (SELECT COUNT(*) FROM calibration_point_sweeps ps
                 JOIN sweeps s ON s.id = ps.sweep_id
                 WHERE ps.calibration_id = p.calibration_id AND ps.point_index = p.point_index
                   AND s.state NOT IN ('completed', 'cancelled')) AS unfinished,
                (SELECT COUNT(*) FROM calibration_point_sweeps ps
                 JOIN sweeps s ON s.id = ps.sweep_id
                 WHERE ps.calibration_id = p.calibration_id AND ps.point_index = p.point_index
                   AND s.state = 'cancelled') AS cancelled,
                p.x_json, p.core_hours,
                p.outcome, p.objective, p.std_error, p.crps, p.speed_term, p.ordering_term,
                p.compared, p.observations_compared, p.inside, p.seeds
         FROM calibration_points p
         WHERE p.calibration_id = ?1 ORDER BY p.point_index",
    )
    .bind(calibration_id)
    .fetch_all(conn)
    .await
}

/// Writes a point's outcome (once: a point already scored is left as it is).
pub async fn set_outcome(
    conn: &mut SqliteConnection,
    calibration_id: i64,
    point_index: i64,
    o: &Outcome,
    now_ms: i64,
) -> sqlx::Result<()> {
    let outcome = if o.objective.is_some() {
        "evaluated"
    } else {
        "failed"
    };
    sqlx::query(
        "UPDATE calibration_points
         SET outcome = ?3, objective = ?4, std_error = ?5, crps = ?6, speed_term = ?7,
             compared = ?8, inside = ?9, seeds = ?10, evaluated_at_ms = ?11,
             ordering_term = ?12, observations_compared = ?13
         WHERE calibration_id = ?1 AND point_index = ?2 AND outcome IS NULL",
    )
    .bind(calibration_id)
    .bind(point_index)
    .bind(outcome)
    .bind(o.objective)
    .bind(o.std_error)
    .bind(o.crps)
    .bind(o.speed_term)
    .bind(o.compared.map(|v| v as i64))
    .bind(o.inside.map(|v| v as i64))
    .bind(o.seeds.map(|v| v as i64))
    .bind(now_ms)
    .bind(o.ordering_term)
    .bind(o.observations_compared.map(|v| v as i64))
    .execute(conn)
    .await?;
    Ok(())
}
