//! A sweep's cells and its cross-seed statistics, as the stats, envelope, contrast and
//! CSV routes read them.

use super::{ensure_sweep, from_json};
use crate::csv_out::CellColumns;
use crate::domain::stats::StatsFold;
use crate::error::ApiError;
use crate::state::AppState;
use crate::store;
use crate::store::cells::CellRow;
use raftsweep_api::columns;
use raftsweep_api::spec::Cell;
use raftsweep_api::types::{CellStats, Pool, StatsPoint, SweepStats};
use sqlx::SqliteConnection;
use std::collections::HashMap;

/// The cells of sweep `id` by position, or 404.
pub async fn sweep_cells(conn: &mut SqliteConnection, id: i64) -> Result<Vec<CellRow>, ApiError> {
    ensure_sweep(conn, id).await?;
    Ok(store::cells::list_cells(conn, id).await?)
}

/// The CSV columns of each cell by cell id.
pub fn cell_columns(cells: &[CellRow]) -> Result<HashMap<i64, CellColumns>, ApiError> {
    cells
        .iter()
        .map(|c| {
            let cell: Cell = from_json("cell", &c.cell_json)?;
            Ok((c.id, CellColumns::new(c.cell_key.clone(), &cell)))
        })
        .collect()
}

/// Folds the statistics of sweep `id` in one read transaction, of the metrics `only`
/// (every metric when `None`), each cell drawing on the runs `pool` says.
pub async fn compute_stats(
    state: &AppState,
    id: i64,
    only: Option<Vec<&'static str>>,
    pool: Pool,
) -> Result<(SweepStats, Vec<CellRow>), ApiError> {
    let mut tx = state.db.reader.begin().await?;
    let cells = sweep_cells(&mut tx, id).await?;
    let counts = match pool {
        Pool::Sweep => store::cells::cell_run_counts(&mut tx, id).await?,
        Pool::Identity => store::cells::pooled_cell_run_counts(&mut tx, id).await?,
    };
    let counts: HashMap<i64, (i64, i64)> = counts
        .into_iter()
        .map(|(cell, total, succeeded)| (cell, (total, succeeded)))
        .collect();
    // The fold reads every sample of the sweep: a bulk scan on a blocking thread, in the
    // same read transaction as the cells and counts.
    let rt = tokio::runtime::Handle::current();
    let (tx, fold) = tokio::task::spawn_blocking(move || {
        let mut fold = only.map_or_else(StatsFold::<i64>::new, StatsFold::of);
        let scanned = rt.block_on(tx.lock_handle()).and_then(|mut handle| {
            store::samples::scan_stats_samples(&mut handle, id, pool, |row| {
                fold.push(row.cell_id, row.output_index, &row.sample)
            })
        });
        (tx, scanned.map(|()| fold))
    })
    .await
    .map_err(|e| ApiError::Internal(anyhow::Error::new(e).context("statistics scan")))?;
    let fold = fold?;
    tx.commit().await?;
    let mut points: HashMap<i64, Vec<StatsPoint>> = HashMap::new();
    for (cell, point) in fold.finish() {
        points.entry(cell).or_default().push(point);
    }
    let stats = SweepStats {
        sweep_id: id,
        pool,
        metrics: columns::metrics().into_iter().map(String::from).collect(),
        cells: cells
            .iter()
            .map(|c| {
                let (total, succeeded) = counts.get(&c.id).copied().unwrap_or((0, 0));
                let cell: Cell = from_json("cell", &c.cell_json)?;
                Ok(CellStats {
                    cell_id: c.cell_key.clone(),
                    identity: c.identity.clone(),
                    model: cell.solver.model,
                    level: cell.solver.level,
                    line_tension_scale: cell.solver.line_tension_k(),
                    potential_root: cell.solver.potential_root,
                    eta_lo_pa_s_m: c.eta_lo_pa_s_m,
                    eta_ld_pa_s_m: c.eta_ld_pa_s_m,
                    line_tension_pn: c.line_tension_pn,
                    seeds_total: total.max(0) as u64,
                    seeds_succeeded: succeeded.max(0) as u64,
                    points: points.remove(&c.id).unwrap_or_default(),
                })
            })
            .collect::<Result<_, ApiError>>()?,
    };
    Ok((stats, cells))
}

/// `?pool=` as a [`Pool`] (default: the sweep's own runs), or a 422 naming `pool`.
pub fn pool_param(pool: Option<&str>) -> Result<Pool, ApiError> {
    match pool.filter(|p| !p.is_empty()) {
        None => Ok(Pool::Sweep),
        Some(p) => p
            .parse()
            .map_err(|e: raftsweep_api::types::UnknownName| ApiError::field("pool", e.to_string())),
    }
}

/// `name` as one of [`columns::metrics`], or a 422 naming the `metric` parameter.
pub fn known_metric(name: &str) -> Result<&'static str, ApiError> {
    let all = columns::metrics();
    all.iter().copied().find(|a| *a == name).ok_or_else(|| {
        ApiError::field(
            "metric",
            format!("unknown metric {name:?}; one of: {}", all.join(", ")),
        )
    })
}

/// Folds `metric` of every sample of cell row `cell_row`'s runs (as
/// [`store::samples::scan_cell_seed_samples`] reads them, by output index then seed) into
/// a `T` with `push(acc, seed, t_s, value)`: a bulk scan on a blocking thread. The
/// contrast's per-seed series and the score's per-seed values are both built so.
pub async fn fold_cell_seeds<T: Default + Send + 'static>(
    state: &AppState,
    cell_row: i64,
    metric: &'static str,
    pool: Pool,
    push: fn(&mut T, u64, f64, f64),
) -> Result<T, ApiError> {
    let mut conn = state.db.reader.acquire().await?;
    let rt = tokio::runtime::Handle::current();
    let (conn, folded) = tokio::task::spawn_blocking(move || {
        let mut acc = T::default();
        let scanned = rt.block_on(conn.lock_handle()).and_then(|mut handle| {
            store::samples::scan_cell_seed_samples(&mut handle, cell_row, pool, |row| {
                if let Some(x) = columns::metric(&row.sample, metric) {
                    push(&mut acc, row.seed, row.sample.t_s, x);
                }
            })
        });
        (conn, scanned.map(|()| acc))
    })
    .await
    .map_err(|e| ApiError::Internal(anyhow::Error::new(e).context("per-seed scan")))?;
    drop(conn);
    Ok(folded?)
}
