//! `cells`: the parameter combinations of a sweep, in Cartesian-product order.

use sqlx::SqliteConnection;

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
}

/// Inserts a cell; its id.
pub async fn insert_cell(conn: &mut SqliteConnection, c: &NewCell<'_>) -> sqlx::Result<i64> {
    sqlx::query_scalar(
        "INSERT INTO cells (sweep_id, cell_key, position, eta_lo_pa_s_m, eta_ld_pa_s_m,
                            line_tension_pn, cell_json)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)
         RETURNING id",
    )
    .bind(c.sweep_id)
    .bind(c.cell_key)
    .bind(c.position)
    .bind(c.eta_lo_pa_s_m)
    .bind(c.eta_ld_pa_s_m)
    .bind(c.line_tension_pn)
    .bind(c.cell_json)
    .fetch_one(conn)
    .await
}

/// The cells of a sweep by position.
pub async fn list_cells(conn: &mut SqliteConnection, sweep_id: i64) -> sqlx::Result<Vec<CellRow>> {
    sqlx::query_as(
        "SELECT id, cell_key, position, eta_lo_pa_s_m, eta_ld_pa_s_m, line_tension_pn, cell_json
         FROM cells WHERE sweep_id = ?1 ORDER BY position",
    )
    .bind(sweep_id)
    .fetch_all(conn)
    .await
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
