//! `observations`: measured values posted beside a sweep (migration 0003).

use sqlx::SqliteConnection;

/// A stored observation with its cell's key.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct ObservationRow {
    pub id: i64,
    pub cell_key: Option<String>,
    pub label: Option<String>,
    pub metric: String,
    pub t_s: f64,
    pub value: f64,
}

impl From<ObservationRow> for raftsweep_api::types::Observation {
    fn from(r: ObservationRow) -> Self {
        Self {
            id: r.id,
            t_s: r.t_s,
            metric: r.metric,
            value: r.value,
            cell_id: r.cell_key,
            label: r.label,
        }
    }
}

/// An observation to insert (`cell_id` is the cells table's id).
#[derive(Debug)]
pub struct NewObservationRow<'a> {
    pub sweep_id: i64,
    pub cell_id: Option<i64>,
    pub label: Option<&'a str>,
    pub metric: &'a str,
    pub t_s: f64,
    pub value: f64,
    pub created_at_ms: i64,
}

pub async fn insert_observation(
    conn: &mut SqliteConnection,
    o: &NewObservationRow<'_>,
) -> sqlx::Result<()> {
    sqlx::query(
        "INSERT INTO observations (sweep_id, cell_id, label, metric, t_s, value, created_at_ms)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
    )
    .bind(o.sweep_id)
    .bind(o.cell_id)
    .bind(o.label)
    .bind(o.metric)
    .bind(o.t_s)
    .bind(o.value)
    .bind(o.created_at_ms)
    .execute(conn)
    .await?;
    Ok(())
}

/// The observations of a sweep, optionally of one metric, by metric, time and id.
pub async fn list_observations(
    conn: &mut SqliteConnection,
    sweep_id: i64,
    metric: Option<&str>,
) -> sqlx::Result<Vec<ObservationRow>> {
    sqlx::query_as(
        "SELECT o.id, c.cell_key, o.label, o.metric, o.t_s, o.value
         FROM observations o LEFT JOIN cells c ON c.id = o.cell_id
         WHERE o.sweep_id = ?1 AND (?2 IS NULL OR o.metric = ?2)
         ORDER BY o.metric, o.t_s, o.id",
    )
    .bind(sweep_id)
    .bind(metric)
    .fetch_all(conn)
    .await
}

/// Deletes the observations of a sweep (only those with `label`, if given); how many.
pub async fn delete_observations(
    conn: &mut SqliteConnection,
    sweep_id: i64,
    label: Option<&str>,
) -> sqlx::Result<u64> {
    let r =
        sqlx::query("DELETE FROM observations WHERE sweep_id = ?1 AND (?2 IS NULL OR label = ?2)")
            .bind(sweep_id)
            .bind(label)
            .execute(conn)
            .await?;
    Ok(r.rows_affected())
}
