//! `samples`: one row per run, attempt and output index (the time series).
//!
//! Keyed by (run, attempt, output index), so a retried upload inserts nothing twice and
//! a new attempt's samples never mix with an old one's.

use super::raw::{RawQuery, RawRow};
use futures_util::stream::BoxStream;
use raftsweep_api::Sample;
use raftsweep_api::types::{Pool, RunState, SampleRecord};
use sqlx::sqlite::{LockedSqliteHandle, SqliteRow};
use sqlx::{FromRow, Row, SqliteConnection};
use std::ffi::{CStr, c_int};

/// The sample columns of `samples s`, in [`Sample::COLUMNS`] order.
macro_rules! sample_columns {
    () => {
        "s.t_s, s.dt_s, s.step, s.rejected_steps, s.area_fraction, s.perimeter_r, \
         s.isoline_length_r, s.domains_lo, s.domains_ld, s.domain_count, s.energy_ch, \
         s.krylov_iters, s.wall_s, s.max_speed_um_s, s.kinetic_energy, s.energy_total, \
         s.normal_velocity_l2, s.divergence_l2, s.stokes_solves, s.stokes_iters"
    };
}

/// Number of sample columns [`sample_columns`] selects.
const SAMPLE_COLUMNS: usize = 20;

fn small(x: i64) -> u32 {
    u32::try_from(x).unwrap_or(u32::MAX)
}

/// `s` (a SQL text ending in one NUL) as a C string, checked at compile time.
const fn nul_terminated(s: &'static str) -> &'static CStr {
    match CStr::from_bytes_with_nul(s.as_bytes()) {
        Ok(c) => c,
        Err(_) => panic!("SQL text must end in its only NUL"),
    }
}

/// Reads the 20 sample columns starting at column `i` of a raw row.
fn raw_sample(row: &RawRow<'_>, i: c_int) -> Sample {
    Sample {
        t_s: row.f64(i),
        dt_s: row.f64(i + 1),
        step: super::from_db(row.i64(i + 2)),
        rejected_steps: super::from_db(row.i64(i + 3)),
        area_fraction: row.f64(i + 4),
        perimeter_r: row.f64(i + 5),
        isoline_length_r: row.f64(i + 6),
        domains_lo: small(row.i64(i + 7)),
        domains_ld: small(row.i64(i + 8)),
        domain_count: small(row.i64(i + 9)),
        energy_ch: row.f64(i + 10),
        krylov_iters: super::from_db(row.i64(i + 11)),
        wall_s: row.f64(i + 12),
        max_speed_um_s: row.f64(i + 13),
        kinetic_energy: row.f64(i + 14),
        energy_total: row.f64(i + 15),
        normal_velocity_l2: row.f64(i + 16),
        divergence_l2: row.f64(i + 17),
        stokes_solves: super::from_db(row.i64(i + 18)),
        stokes_iters: super::from_db(row.i64(i + 19)),
    }
}

/// Decodes the 20 sample columns starting at column `i`.
fn sample_at(row: &SqliteRow, i: usize) -> sqlx::Result<Sample> {
    Ok(Sample {
        t_s: row.try_get(i)?,
        dt_s: row.try_get(i + 1)?,
        step: super::from_db(row.try_get(i + 2)?),
        rejected_steps: super::from_db(row.try_get(i + 3)?),
        area_fraction: row.try_get(i + 4)?,
        perimeter_r: row.try_get(i + 5)?,
        isoline_length_r: row.try_get(i + 6)?,
        domains_lo: small(row.try_get(i + 7)?),
        domains_ld: small(row.try_get(i + 8)?),
        domain_count: small(row.try_get(i + 9)?),
        energy_ch: row.try_get(i + 10)?,
        krylov_iters: super::from_db(row.try_get(i + 11)?),
        wall_s: row.try_get(i + 12)?,
        max_speed_um_s: row.try_get(i + 13)?,
        kinetic_energy: row.try_get(i + 14)?,
        energy_total: row.try_get(i + 15)?,
        normal_velocity_l2: row.try_get(i + 16)?,
        divergence_l2: row.try_get(i + 17)?,
        stokes_solves: super::from_db(row.try_get(i + 18)?),
        stokes_iters: super::from_db(row.try_get(i + 19)?),
    })
}

/// Stores one sample unless (run, attempt, output index) is already there; whether it
/// was new.
pub async fn insert_sample(
    conn: &mut SqliteConnection,
    run_id: i64,
    attempt: i64,
    rec: &SampleRecord,
) -> sqlx::Result<bool> {
    let s = &rec.sample;
    let r = sqlx::query(
        "INSERT INTO samples (run_id, attempt, output_index, t_s, dt_s, step, rejected_steps,
                              area_fraction, perimeter_r, isoline_length_r, domains_lo,
                              domains_ld, domain_count, energy_ch, krylov_iters, wall_s,
                              max_speed_um_s, kinetic_energy, energy_total,
                              normal_velocity_l2, divergence_l2, stokes_solves, stokes_iters)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16,
                 ?17, ?18, ?19, ?20, ?21, ?22, ?23)
         ON CONFLICT (run_id, attempt, output_index) DO NOTHING",
    )
    .bind(run_id)
    .bind(attempt)
    .bind(rec.output_index as i64)
    .bind(s.t_s)
    .bind(s.dt_s)
    .bind(super::to_db(s.step))
    .bind(super::to_db(s.rejected_steps))
    .bind(s.area_fraction)
    .bind(s.perimeter_r)
    .bind(s.isoline_length_r)
    .bind(s.domains_lo as i64)
    .bind(s.domains_ld as i64)
    .bind(s.domain_count as i64)
    .bind(s.energy_ch)
    .bind(super::to_db(s.krylov_iters))
    .bind(s.wall_s)
    .bind(s.max_speed_um_s)
    .bind(s.kinetic_energy)
    .bind(s.energy_total)
    .bind(s.normal_velocity_l2)
    .bind(s.divergence_l2)
    .bind(super::to_db(s.stokes_solves))
    .bind(super::to_db(s.stokes_iters))
    .execute(conn)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// Samples stored for one attempt of a run.
pub async fn count_samples(
    conn: &mut SqliteConnection,
    run_id: i64,
    attempt: i64,
) -> sqlx::Result<i64> {
    sqlx::query_scalar("SELECT COUNT(*) FROM samples WHERE run_id = ?1 AND attempt = ?2")
        .bind(run_id)
        .bind(attempt)
        .fetch_one(conn)
        .await
}

/// The solver wall time of the last sample of one attempt.
pub async fn last_sample_wall_s(
    conn: &mut SqliteConnection,
    run_id: i64,
    attempt: i64,
) -> sqlx::Result<Option<f64>> {
    sqlx::query_scalar(
        "SELECT wall_s FROM samples WHERE run_id = ?1 AND attempt = ?2
         ORDER BY output_index DESC LIMIT 1",
    )
    .bind(run_id)
    .bind(attempt)
    .fetch_optional(conn)
    .await
}

/// The samples of one attempt of a run, by output index (`?1` run, `?2` attempt).
const RUN_SAMPLES_SQL: &CStr = nul_terminated(concat!(
    "SELECT s.output_index, ",
    sample_columns!(),
    " FROM samples s WHERE s.run_id = ?1 AND s.attempt = ?2 ORDER BY s.output_index\0"
));

/// Calls `f` with each sample of one attempt of a run, by output index, until it
/// returns `false`. A bulk scan on the locked handle ([`super::raw`]): call from a
/// blocking thread.
pub fn scan_run_samples(
    handle: &mut LockedSqliteHandle<'_>,
    run_id: i64,
    attempt: i64,
    mut f: impl FnMut(&SampleRecord) -> bool,
) -> sqlx::Result<()> {
    let mut q = RawQuery::prepare(handle, RUN_SAMPLES_SQL)?;
    q.bind_i64(1, run_id)?;
    q.bind_i64(2, attempt)?;
    while let Some(row) = q.next_row()? {
        let rec = SampleRecord {
            output_index: small(row.i64(0)),
            sample: raw_sample(&row, 1),
        };
        if !f(&rec) {
            break;
        }
    }
    Ok(())
}

/// One row of `timeseries.csv` before formatting.
#[derive(Clone, Debug)]
pub struct TimeseriesRow {
    pub run_id: i64,
    pub cell_id: i64,
    pub seed: u64,
    pub output_index: u32,
    pub sample: Sample,
}

/// The current attempt's samples of every run of a sweep, by run id then output index.
const TIMESERIES_SQL: &CStr = nul_terminated(concat!(
    "SELECT r.id, r.cell_id, r.seed, s.output_index, ",
    sample_columns!(),
    " FROM runs r JOIN samples s ON s.run_id = COALESCE(r.reused_from, r.id) AND s.attempt = r.current_attempt
      WHERE r.sweep_id = ?1
      ORDER BY r.id, s.output_index\0"
));

/// Calls `f` with each row of the sweep's time series (the current attempt's samples of
/// every run, by run id then output index) until it returns `false`. A bulk scan on the
/// locked handle ([`super::raw`]): call from a blocking thread.
pub fn scan_sweep_timeseries(
    handle: &mut LockedSqliteHandle<'_>,
    sweep_id: i64,
    mut f: impl FnMut(&TimeseriesRow) -> bool,
) -> sqlx::Result<()> {
    let mut q = RawQuery::prepare(handle, TIMESERIES_SQL)?;
    q.bind_i64(1, sweep_id)?;
    while let Some(row) = q.next_row()? {
        let r = TimeseriesRow {
            run_id: row.i64(0),
            cell_id: row.i64(1),
            seed: super::from_db(row.i64(2)),
            output_index: small(row.i64(3)),
            sample: raw_sample(&row, 4),
        };
        if !f(&r) {
            break;
        }
    }
    Ok(())
}

/// A sample of the statistics query: its cell and output index.
#[derive(Clone, Debug)]
pub struct CellSampleRow {
    pub cell_id: i64,
    pub output_index: u32,
    pub sample: Sample,
}

/// The current attempt's samples of a sweep's runs that are not failed or cancelled
/// (running, succeeded, and queued or waiting with samples of the attempt that was
/// released or cut off: a paused sweep keeps showing what it computed), by cell position
/// then output index.
const STATS_SQL: &CStr = nul_terminated(concat!(
    "SELECT c.id, s.output_index, ",
    sample_columns!(),
    " FROM cells c
      JOIN runs r ON r.cell_id = c.id
      JOIN samples s ON s.run_id = COALESCE(r.reused_from, r.id) AND s.attempt = r.current_attempt
      WHERE c.sweep_id = ?1 AND r.state IN ('running', 'succeeded', 'queued', 'retry_wait')
      ORDER BY c.position, s.output_index\0"
));

/// [`STATS_SQL`] with each cell pooled across sweeps ([`Pool::Identity`]): every run of a
/// cell with the same identity, one per seed (the first computed one: a reused run and
/// a run computed twice are the same result, counted once).
const POOLED_STATS_SQL: &CStr = nul_terminated(concat!(
    "WITH pooled AS (
        SELECT c.id AS cell_id, c.position AS position, MIN(r.id) AS run_id
        FROM cells c
        JOIN cells p ON p.identity = c.identity
        JOIN runs r ON r.cell_id = p.id
        WHERE c.sweep_id = ?1 AND r.reused_from IS NULL
          AND r.state IN ('running', 'succeeded', 'queued', 'retry_wait')
        GROUP BY c.id, r.seed
     )
     SELECT pooled.cell_id, s.output_index, ",
    sample_columns!(),
    " FROM pooled
      JOIN runs r ON r.id = pooled.run_id
      JOIN samples s ON s.run_id = r.id AND s.attempt = r.current_attempt
      ORDER BY pooled.position, s.output_index\0"
));

/// Calls `f` with the input of the statistics fold: the current attempt's samples of a
/// sweep's runs but the failed and cancelled ones (or, pooled, of every sweep's runs of
/// the same cell identities), ordered by cell position then output index. A bulk scan on
/// the locked handle ([`super::raw`]): call from a blocking thread.
pub fn scan_stats_samples(
    handle: &mut LockedSqliteHandle<'_>,
    sweep_id: i64,
    pool: Pool,
    mut f: impl FnMut(&CellSampleRow),
) -> sqlx::Result<()> {
    let sql = match pool {
        Pool::Sweep => STATS_SQL,
        Pool::Identity => POOLED_STATS_SQL,
    };
    let mut q = RawQuery::prepare(handle, sql)?;
    q.bind_i64(1, sweep_id)?;
    while let Some(row) = q.next_row()? {
        f(&CellSampleRow {
            cell_id: row.i64(0),
            output_index: small(row.i64(1)),
            sample: raw_sample(&row, 2),
        });
    }
    Ok(())
}

/// A sample of one cell's seed.
#[derive(Clone, Debug)]
pub struct SeedSampleRow {
    pub seed: u64,
    pub output_index: u32,
    pub sample: Sample,
}

/// The current attempt's samples of a cell's runs but the failed and cancelled ones
/// (as [`STATS_SQL`]), by output index then seed (the input of a contrast).
const CELL_SEEDS_SQL: &CStr = nul_terminated(concat!(
    "SELECT r.seed, s.output_index, ",
    sample_columns!(),
    " FROM runs r
      JOIN samples s ON s.run_id = COALESCE(r.reused_from, r.id) AND s.attempt = r.current_attempt
      WHERE r.cell_id = ?1 AND r.state IN ('running', 'succeeded', 'queued', 'retry_wait')
      ORDER BY s.output_index, r.seed\0"
));

/// [`CELL_SEEDS_SQL`] pooled across sweeps, as [`POOLED_STATS_SQL`]: one run per seed of
/// every cell with the identity of cell `?1`.
const POOLED_CELL_SEEDS_SQL: &CStr = nul_terminated(concat!(
    "WITH pooled AS (
        SELECT MIN(r.id) AS run_id
        FROM cells p JOIN runs r ON r.cell_id = p.id
        WHERE p.identity = (SELECT identity FROM cells WHERE id = ?1)
          AND r.reused_from IS NULL
          AND r.state IN ('running', 'succeeded', 'queued', 'retry_wait')
        GROUP BY r.seed
     )
     SELECT r.seed, s.output_index, ",
    sample_columns!(),
    " FROM pooled
      JOIN runs r ON r.id = pooled.run_id
      JOIN samples s ON s.run_id = r.id AND s.attempt = r.current_attempt
      ORDER BY s.output_index, r.seed\0"
));

/// Calls `f` with every sample of the cell with row id `cell_id` (see
/// [`CELL_SEEDS_SQL`], pooled: [`POOLED_CELL_SEEDS_SQL`]). A bulk scan on the locked
/// handle: call from a blocking thread.
pub fn scan_cell_seed_samples(
    handle: &mut LockedSqliteHandle<'_>,
    cell_id: i64,
    pool: Pool,
    mut f: impl FnMut(&SeedSampleRow),
) -> sqlx::Result<()> {
    let sql = match pool {
        Pool::Sweep => CELL_SEEDS_SQL,
        Pool::Identity => POOLED_CELL_SEEDS_SQL,
    };
    let mut q = RawQuery::prepare(handle, sql)?;
    q.bind_i64(1, cell_id)?;
    while let Some(row) = q.next_row()? {
        f(&SeedSampleRow {
            seed: super::from_db(row.i64(0)),
            output_index: small(row.i64(1)),
            sample: raw_sample(&row, 2),
        });
    }
    Ok(())
}

/// One row of `results.csv` before formatting.
#[derive(Clone, Debug)]
pub struct ResultRow {
    pub run_id: i64,
    pub cell_id: i64,
    pub seed: u64,
    pub state: RunState,
    pub attempts_used: i64,
    pub wall_s: f64,
    pub error: Option<String>,
    /// The run that computed this one's result (state `reused`).
    pub reused_from: Option<i64>,
    /// Samples of the current attempt.
    pub outputs: i64,
    /// The last of them.
    pub last: Option<Sample>,
}

impl<'r> FromRow<'r, SqliteRow> for ResultRow {
    fn from_row(row: &'r SqliteRow) -> sqlx::Result<Self> {
        let has_last: bool = row.try_get(9)?;
        Ok(Self {
            run_id: row.try_get(0)?,
            cell_id: row.try_get(1)?,
            seed: super::from_db(row.try_get(2)?),
            state: super::decode_name(row.try_get(3)?)?,
            attempts_used: row.try_get(4)?,
            wall_s: row.try_get(5)?,
            error: row.try_get(6)?,
            reused_from: row.try_get(7)?,
            outputs: row.try_get(8)?,
            last: if has_last {
                Some(sample_at(row, 10)?)
            } else {
                None
            },
        })
    }
}

/// Every run of a sweep by id with its sample count and last sample.
pub fn stream_sweep_results(
    conn: &mut SqliteConnection,
    sweep_id: i64,
) -> BoxStream<'_, sqlx::Result<ResultRow>> {
    sqlx::query_as(concat!(
        "SELECT r.id, r.cell_id, r.seed, CASE WHEN r.reused_from IS NULL THEN r.state ELSE 'reused' END, r.attempts_used, r.wall_s, r.error,
                r.reused_from,
                (SELECT COUNT(*) FROM samples x
                 WHERE x.run_id = COALESCE(r.reused_from, r.id) AND x.attempt = r.current_attempt),
                s.output_index IS NOT NULL, ",
        sample_columns!(),
        " FROM runs r
          LEFT JOIN samples s
            ON s.run_id = COALESCE(r.reused_from, r.id) AND s.attempt = r.current_attempt
           AND s.output_index = (SELECT MAX(x.output_index) FROM samples x
                                 WHERE x.run_id = COALESCE(r.reused_from, r.id) AND x.attempt = r.current_attempt)
          WHERE r.sweep_id = ?1
          ORDER BY r.id"
    ))
    .bind(sweep_id)
    .fetch(conn)
}

/// Columns in a comma-separated SQL list.
const fn count_columns(list: &str) -> usize {
    let bytes = list.as_bytes();
    let (mut i, mut n) = (0, 1);
    while i < bytes.len() {
        if bytes[i] == b',' {
            n += 1;
        }
        i += 1;
    }
    n
}

/// The decoders read as many columns as `Sample` has fields, and the select list names
/// that many.
const _: () = assert!(SAMPLE_COLUMNS == Sample::COLUMNS.len());
const _: () = assert!(count_columns(sample_columns!()) == SAMPLE_COLUMNS);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_select_list_names_the_sample_columns_in_order() {
        let selected: Vec<String> = sample_columns!()
            .split(',')
            .map(|c| c.trim().trim_start_matches("s.").to_string())
            .collect();
        let expected: Vec<String> = Sample::COLUMNS
            .iter()
            .map(|c| c.to_ascii_lowercase())
            .collect();
        assert_eq!(selected, expected);
    }
}
