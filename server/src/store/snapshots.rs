//! `snapshots`: per run and snapshot time, the rendered PNG and the VTU file (names in
//! the snapshot directory, [`super::Db::snapshots`]).

use sqlx::SqliteConnection;
use std::collections::HashSet;

/// The two files of a snapshot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SnapshotKind {
    /// The field rendered with its colour bar and time (`raftsweep-sim render`).
    Png,
    /// The VTK UnstructuredGrid file (ParaView).
    Vtu,
}

impl SnapshotKind {
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "png" => Some(Self::Png),
            "vtu" => Some(Self::Vtu),
            _ => None,
        }
    }

    /// The file extension and the path segment.
    pub fn ext(self) -> &'static str {
        match self {
            Self::Png => "png",
            Self::Vtu => "vtu",
        }
    }

    pub fn content_type(self) -> &'static str {
        match self {
            Self::Png => "image/png",
            Self::Vtu => "application/xml",
        }
    }
}

/// A stored snapshot.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct SnapshotRow {
    pub snapshot_index: i64,
    pub attempt: i64,
    pub t_s: f64,
    pub png_file: Option<String>,
    pub png_bytes: Option<i64>,
    pub vtu_file: Option<String>,
    pub vtu_bytes: Option<i64>,
}

/// Stores `file` (of `bytes` bytes) as the `kind` file of run `run_id`'s snapshot
/// `index` at `t_s`; the name of the file it replaces, if any (to remove).
#[allow(clippy::too_many_arguments)]
pub async fn put_file(
    conn: &mut SqliteConnection,
    run_id: i64,
    index: u32,
    attempt: i64,
    t_s: f64,
    kind: SnapshotKind,
    file: &str,
    bytes: u64,
    now_ms: i64,
) -> sqlx::Result<Option<String>> {
    let column = match kind {
        SnapshotKind::Png => "png",
        SnapshotKind::Vtu => "vtu",
    };
    let replaced: Option<Option<String>> = sqlx::query_scalar(sqlx::AssertSqlSafe(format!(
        "SELECT {column}_file FROM snapshots WHERE run_id = ?1 AND snapshot_index = ?2"
    )))
    .bind(run_id)
    .bind(i64::from(index))
    .fetch_optional(&mut *conn)
    .await?;
    sqlx::query(sqlx::AssertSqlSafe(format!(
        "INSERT INTO snapshots (run_id, snapshot_index, attempt, t_s, {column}_file,
                                {column}_bytes, updated_at_ms)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)
         ON CONFLICT (run_id, snapshot_index) DO UPDATE
         SET attempt = ?3, t_s = ?4, {column}_file = ?5, {column}_bytes = ?6,
             updated_at_ms = ?7"
    )))
    .bind(run_id)
    .bind(i64::from(index))
    .bind(attempt)
    .bind(t_s)
    .bind(file)
    .bind(bytes as i64)
    .bind(now_ms)
    .execute(conn)
    .await?;
    Ok(replaced.flatten())
}

/// The snapshots of run `run_id` (of its source, for a reused run) by index.
pub async fn list(conn: &mut SqliteConnection, run_id: i64) -> sqlx::Result<Vec<SnapshotRow>> {
    sqlx::query_as(
        "SELECT s.snapshot_index, s.attempt, s.t_s, s.png_file, s.png_bytes, s.vtu_file,
                s.vtu_bytes
         FROM runs r JOIN snapshots s ON s.run_id = COALESCE(r.reused_from, r.id)
         WHERE r.id = ?1
         ORDER BY s.snapshot_index",
    )
    .bind(run_id)
    .fetch_all(conn)
    .await
}

/// Every file name a row names (what the reaper keeps).
pub async fn referenced_files(conn: &mut SqliteConnection) -> sqlx::Result<HashSet<String>> {
    let rows: Vec<(Option<String>, Option<String>)> =
        sqlx::query_as("SELECT png_file, vtu_file FROM snapshots")
            .fetch_all(conn)
            .await?;
    Ok(rows
        .into_iter()
        .flat_map(|(a, b)| [a, b])
        .flatten()
        .collect())
}
