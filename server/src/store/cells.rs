//! `cells`: the parameter combinations of a sweep, in Cartesian-product order.

use raftsweep_api::spec::Cell;
use sqlx::{SqliteConnection, SqlitePool};

/// A stored cell.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct CellRow {
    pub id: i64,
    pub cell_key: String,
    pub position: i64,
    pub eta_lo_pa_s_m: f64,
    pub eta_ld_pa_s_m: f64,
    pub line_tension_pn: f64,
    pub cell_json: String,
    /// [`Cell::identity`]: equal for cells of any sweep whose runs give the same result
    /// per seed.
    pub identity: String,
}

/// A cell to insert.
#[derive(Debug)]
pub struct NewCell<'a> {
    pub sweep_id: i64,
    pub cell_key: &'a str,
    pub position: i64,
    pub eta_lo_pa_s_m: f64,
    pub eta_ld_pa_s_m: f64,
    pub line_tension_pn: f64,
    pub cell_json: &'a str,
    pub identity: &'a str,
}

/// Inserts a cell; its id.
pub async fn insert_cell(conn: &mut SqliteConnection, c: &NewCell<'_>) -> sqlx::Result<i64> {
    sqlx::query_scalar(
        "INSERT INTO cells (sweep_id, cell_key, position, eta_lo_pa_s_m, eta_ld_pa_s_m,
                            line_tension_pn, cell_json, identity)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)
         RETURNING id",
    )
    .bind(c.sweep_id)
    .bind(c.cell_key)
    .bind(c.position)
    .bind(c.eta_lo_pa_s_m)
    .bind(c.eta_ld_pa_s_m)
    .bind(c.line_tension_pn)
    .bind(c.cell_json)
    .bind(c.identity)
    .fetch_one(conn)
    .await
}

/// The cells of a sweep by position.
pub async fn list_cells(conn: &mut SqliteConnection, sweep_id: i64) -> sqlx::Result<Vec<CellRow>> {
    sqlx::query_as(
        "SELECT id, cell_key, position, eta_lo_pa_s_m, eta_ld_pa_s_m, line_tension_pn, cell_json,
                identity
         FROM cells WHERE sweep_id = ?1 ORDER BY position",
    )
    .bind(sweep_id)
    .fetch_all(conn)
    .await
}

/// Gives every cell stored before identities existed its [`Cell::identity`], with the
/// solver version its runs report in their summaries (the version of this build when
/// none has finished): run once at start-up, after the migrations.
pub async fn fill_identities(writer: &SqlitePool) -> anyhow::Result<u64> {
    let rows: Vec<(i64, String, Option<String>)> = sqlx::query_as(
        "SELECT c.id, c.cell_json,
                (SELECT json_extract(r.summary_json, '$.solver_version') FROM runs r
                 WHERE r.cell_id = c.id AND r.summary_json IS NOT NULL LIMIT 1)
         FROM cells c WHERE c.identity IS NULL",
    )
    .fetch_all(writer)
    .await?;
    if rows.is_empty() {
        return Ok(0);
    }
    let mut tx = writer.begin().await?;
    for (id, json, version) in &rows {
        let cell: Cell = serde_json::from_str(json)?;
        let version = version.as_deref().unwrap_or(raftsweep_api::SOLVER_VERSION);
        sqlx::query("UPDATE cells SET identity = ?2 WHERE id = ?1")
            .bind(id)
            .bind(cell.identity(version))
            .execute(&mut *tx)
            .await?;
    }
    tx.commit().await?;
    tracing::info!(
        cells = rows.len(),
        "cell identities computed for stored cells"
    );
    Ok(rows.len() as u64)
}

/// The stored cell (`api::spec::Cell` as JSON) of cell row `id`: its solver
/// configuration is every run's but for the seed.
pub async fn cell_json(conn: &mut SqliteConnection, id: i64) -> sqlx::Result<Option<String>> {
    sqlx::query_scalar("SELECT cell_json FROM cells WHERE id = ?1")
        .bind(id)
        .fetch_optional(conn)
        .await
}

pub async fn count_cells(conn: &mut SqliteConnection, sweep_id: i64) -> sqlx::Result<i64> {
    sqlx::query_scalar("SELECT COUNT(*) FROM cells WHERE sweep_id = ?1")
        .bind(sweep_id)
        .fetch_one(conn)
        .await
}

/// Per cell of sweep `sweep_id`, pooled across sweeps by identity: the distinct seeds of
/// its identity's runs, and those with a result.
pub async fn pooled_cell_run_counts(
    conn: &mut SqliteConnection,
    sweep_id: i64,
) -> sqlx::Result<Vec<(i64, i64, i64)>> {
    sqlx::query_as(
        "SELECT c.id, COUNT(DISTINCT r.seed),
                COUNT(DISTINCT CASE WHEN r.state = 'succeeded' THEN r.seed END)
         FROM cells c
         JOIN cells p ON p.identity = c.identity
         JOIN runs r ON r.cell_id = p.id
         WHERE c.sweep_id = ?1
         GROUP BY c.id",
    )
    .bind(sweep_id)
    .fetch_all(conn)
    .await
}

/// Per cell: runs in total and runs succeeded.
pub async fn cell_run_counts(
    conn: &mut SqliteConnection,
    sweep_id: i64,
) -> sqlx::Result<Vec<(i64, i64, i64)>> {
    sqlx::query_as(
        "SELECT cell_id, COUNT(*), SUM(CASE WHEN state = 'succeeded' THEN 1 ELSE 0 END)
         FROM runs WHERE sweep_id = ?1 GROUP BY cell_id",
    )
    .bind(sweep_id)
    .fetch_all(conn)
    .await
}

#[cfg(test)]
mod tests {
    use sqlx::{Connection, Row};

    /// The migration that turned the line-tension convention into its scale keeps the
    /// meaning of stored cells: `paper` → 1, `physical` → 6√2/ε̂, a scale stays.
    #[tokio::test]
    async fn stored_conventions_become_their_scales() {
        let mut db = sqlx::SqliteConnection::connect("sqlite::memory:")
            .await
            .unwrap();
        sqlx::query("CREATE TABLE cells (id INTEGER PRIMARY KEY, cell_json TEXT NOT NULL)")
            .execute(&mut db)
            .await
            .unwrap();
        for json in [
            r#"{"solver": {"line_tension_convention": "paper", "diameter_um": 10, "epsilon_um": 0.1}}"#,
            r#"{"solver": {"line_tension_convention": "physical", "diameter_um": 10, "epsilon_um": 0.1}}"#,
            r#"{"solver": {"line_tension_scale": 50.0, "diameter_um": 10, "epsilon_um": 0.1}}"#,
            r#"{"solver": {"diameter_um": 10, "epsilon_um": 0.1}}"#,
        ] {
            sqlx::query("INSERT INTO cells (cell_json) VALUES (?1)")
                .bind(json)
                .execute(&mut db)
                .await
                .unwrap();
        }
        sqlx::raw_sql(include_str!(
            "../../../migrations/0009_line_tension_scale.sql"
        ))
        .execute(&mut db)
        .await
        .unwrap();
        let rows = sqlx::query(
            "SELECT json_extract(cell_json, '$.solver.line_tension_scale'),
                    json_extract(cell_json, '$.solver.line_tension_convention') FROM cells ORDER BY id",
        )
        .fetch_all(&mut db)
        .await
        .unwrap();
        let k: Vec<f64> = rows.iter().map(|r| r.get(0)).collect();
        let physical = 6.0 * 2f64.sqrt() / 0.02;
        assert_eq!(k[0], 1.0);
        assert!((k[1] - physical).abs() < 1e-9 * physical, "{}", k[1]);
        assert_eq!(&k[2..], [50.0, 1.0]);
        assert!(rows.iter().all(|r| r.get::<Option<String>, _>(1).is_none()));
    }
}
