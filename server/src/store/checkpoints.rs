//! `checkpoints`: the latest checkpoint of each run (its file, hash, where it stands).

use raftsweep_api::types::CheckpointInfo;
use sqlx::{Row, SqliteConnection};
use std::collections::HashSet;

/// A checkpoint to store for the attempt that made it; its bytes are in `file`
/// (`store::checkpoint_files`), written and synced before this row commits.
pub struct NewCheckpoint<'a> {
    pub run_id: i64,
    pub attempt: i64,
    pub t_s: f64,
    pub outputs: u32,
    pub sha256: &'a str,
    pub size_bytes: u64,
    pub file: &'a str,
    pub now_ms: i64,
}

/// Stores `cp` as the run's latest checkpoint, replacing the one before; the file the
/// replaced row named, to remove once this commits.
pub async fn put_checkpoint(
    conn: &mut SqliteConnection,
    cp: &NewCheckpoint<'_>,
) -> sqlx::Result<Option<String>> {
    let replaced: Option<Option<String>> =
        sqlx::query_scalar("SELECT file FROM checkpoints WHERE run_id = ?1")
            .bind(cp.run_id)
            .fetch_optional(&mut *conn)
            .await?;
    sqlx::query(
        "INSERT INTO checkpoints (run_id, attempt, t_s, outputs, sha256, size_bytes, file, data,
                                  created_at_ms)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, NULL, ?8)
         ON CONFLICT (run_id) DO UPDATE SET
             attempt = excluded.attempt, t_s = excluded.t_s, outputs = excluded.outputs,
             sha256 = excluded.sha256, size_bytes = excluded.size_bytes, file = excluded.file,
             data = NULL, created_at_ms = excluded.created_at_ms",
    )
    .bind(cp.run_id)
    .bind(cp.attempt)
    .bind(cp.t_s)
    .bind(i64::from(cp.outputs))
    .bind(cp.sha256)
    .bind(i64::try_from(cp.size_bytes).unwrap_or(i64::MAX))
    .bind(cp.file)
    .bind(cp.now_ms)
    .execute(conn)
    .await?;
    Ok(replaced.flatten())
}

/// The run's latest checkpoint, without its bytes.
pub async fn checkpoint_info(
    conn: &mut SqliteConnection,
    run_id: i64,
) -> sqlx::Result<Option<CheckpointInfo>> {
    let row = sqlx::query(
        "SELECT attempt, t_s, outputs, sha256, size_bytes FROM checkpoints WHERE run_id = ?1",
    )
    .bind(run_id)
    .fetch_optional(conn)
    .await?;
    row.map(|r| {
        Ok(CheckpointInfo {
            attempt: u32::try_from(r.try_get::<i64, _>(0)?).unwrap_or(0),
            t_s: r.try_get(1)?,
            outputs: u32::try_from(r.try_get::<i64, _>(2)?).unwrap_or(0),
            sha256: r.try_get(3)?,
            size_bytes: u64::try_from(r.try_get::<i64, _>(4)?).unwrap_or(0),
        })
    })
    .transpose()
}

/// Where a stored checkpoint's bytes are.
#[derive(Debug)]
pub enum Stored {
    /// In this file of the checkpoint directory.
    File(String),
    /// In the row itself (checkpoints stored before they moved to files).
    Inline(Vec<u8>),
}

/// Where the bytes of the run's latest checkpoint are, and their hash.
pub async fn checkpoint_data(
    conn: &mut SqliteConnection,
    run_id: i64,
) -> sqlx::Result<Option<(Stored, String)>> {
    let row = sqlx::query("SELECT file, data, sha256 FROM checkpoints WHERE run_id = ?1")
        .bind(run_id)
        .fetch_optional(conn)
        .await?;
    row.map(|r| {
        let stored = match r.try_get::<Option<String>, _>(0)? {
            Some(file) => Stored::File(file),
            None => Stored::Inline(r.try_get::<Option<Vec<u8>>, _>(1)?.unwrap_or_default()),
        };
        Ok((stored, r.try_get(2)?))
    })
    .transpose()
}

/// Drops the checkpoint of a run that no longer needs one (succeeded); its file becomes
/// an orphan the reaper removes.
pub async fn delete_checkpoint(conn: &mut SqliteConnection, run_id: i64) -> sqlx::Result<()> {
    sqlx::query("DELETE FROM checkpoints WHERE run_id = ?1")
        .bind(run_id)
        .execute(conn)
        .await?;
    Ok(())
}

/// Drops the checkpoints of runs that ended for good (succeeded or cancelled; a failed
/// run keeps its checkpoint, since a requeue resumes from it); the files they named,
/// to remove once this commits.
pub async fn collect_garbage(conn: &mut SqliteConnection) -> sqlx::Result<Vec<String>> {
    let files: Vec<Option<String>> = sqlx::query_scalar(
        "DELETE FROM checkpoints WHERE run_id IN
             (SELECT c.run_id FROM checkpoints c JOIN runs r ON r.id = c.run_id
              WHERE r.state IN ('succeeded', 'cancelled'))
         RETURNING file",
    )
    .fetch_all(conn)
    .await?;
    Ok(files.into_iter().flatten().collect())
}

/// Every file a checkpoint row names.
pub async fn referenced_files(conn: &mut SqliteConnection) -> sqlx::Result<HashSet<String>> {
    let files: Vec<String> =
        sqlx::query_scalar("SELECT file FROM checkpoints WHERE file IS NOT NULL")
            .fetch_all(conn)
            .await?;
    Ok(files.into_iter().collect())
}

/// Copies the samples before a checkpoint (output index < `outputs`) from the attempt
/// that made it to the attempt that resumes from it, so each attempt's series is whole.
pub async fn carry_samples(
    conn: &mut SqliteConnection,
    run_id: i64,
    from_attempt: i64,
    to_attempt: i64,
    outputs: u32,
) -> sqlx::Result<u64> {
    let r = sqlx::query(
        "INSERT INTO samples (run_id, attempt, output_index, t_s, dt_s, step, rejected_steps, area_fraction,
                              perimeter_r, isoline_length_r, domains_lo, domains_ld, domain_count,
                              energy_ch, krylov_iters, wall_s, max_speed_um_s, kinetic_energy,
                              energy_total, normal_velocity_l2, divergence_l2, stokes_solves, stokes_iters)
         SELECT run_id, ?3, output_index, t_s, dt_s, step, rejected_steps, area_fraction,
                perimeter_r, isoline_length_r, domains_lo, domains_ld, domain_count,
                energy_ch, krylov_iters, wall_s, max_speed_um_s, kinetic_energy,
                energy_total, normal_velocity_l2, divergence_l2, stokes_solves, stokes_iters
         FROM samples WHERE run_id = ?1 AND attempt = ?2 AND output_index < ?4
         ON CONFLICT (run_id, attempt, output_index) DO NOTHING",
    )
    .bind(run_id)
    .bind(from_attempt)
    .bind(to_attempt)
    .bind(i64::from(outputs))
    .execute(conn)
    .await?;
    Ok(r.rows_affected())
}

/// Samples stored for `attempt` with output index below `outputs`.
pub async fn samples_before(
    conn: &mut SqliteConnection,
    run_id: i64,
    attempt: i64,
    outputs: u32,
) -> sqlx::Result<i64> {
    sqlx::query_scalar(
        "SELECT COUNT(*) FROM samples WHERE run_id = ?1 AND attempt = ?2 AND output_index < ?3",
    )
    .bind(run_id)
    .bind(attempt)
    .bind(i64::from(outputs))
    .fetch_one(conn)
    .await
}

/// Marks attempt `attempt` as resumed from `t_s`.
pub async fn mark_resumed(
    conn: &mut SqliteConnection,
    run_id: i64,
    attempt: i64,
    t_s: f64,
) -> sqlx::Result<()> {
    sqlx::query("UPDATE attempts SET resumed_from_t_s = ?3 WHERE run_id = ?1 AND attempt = ?2")
        .bind(run_id)
        .bind(attempt)
        .bind(t_s)
        .execute(conn)
        .await?;
    Ok(())
}
