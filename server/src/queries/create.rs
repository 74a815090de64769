//! Creating a sweep from a checked document: shared by `POST /sweeps`, the seeds a
//! sweep gains, and the points a calibration proposes (each an ordinary sweep).

use crate::domain::sweep::{MAX_STORED_SWEEP_BYTES, ValidSweep, validate_sweep};
use crate::error::ApiError;
use crate::queries::to_json;
use crate::store;
use raftsweep_api::spec::{Cell, Limits, Sweep, SweepEstimate};
use serde_json::Value;
use sqlx::SqliteConnection;

/// A sweep checked and encoded, ready to be written: the encoding happens before the
/// writer is taken, so the write transaction only writes.
#[derive(Debug)]
pub struct Prepared {
    pub sweep: Sweep,
    /// Cell key, cell, the cell's JSON.
    pub cells: Vec<(String, Cell, String)>,
    pub spec_json: String,
    pub normalized_json: String,
}

/// Checks `doc` as `POST /sweeps` does (every field error, distinct cells, the stored
/// size) and encodes it.
pub fn prepare(doc: &Value, limits: &Limits) -> Result<Prepared, ApiError> {
    let ValidSweep { sweep, cells } = validate_sweep(doc, limits).map_err(ApiError::Validation)?;
    let spec_json = to_json("spec", doc)?;
    let normalized_json = to_json("normalized sweep", &sweep)?;
    let mut prepared = Vec::with_capacity(cells.len());
    for (cell_key, cell) in cells {
        let json = to_json("cell", &cell)?;
        prepared.push((cell_key, cell, json));
    }
    let stored = spec_json.len()
        + normalized_json.len()
        + prepared
            .iter()
            .map(|(_, _, json)| json.len())
            .sum::<usize>();
    if stored > MAX_STORED_SWEEP_BYTES {
        return Err(too_big_to_store(doc, stored, prepared.len()));
    }
    Ok(Prepared {
        sweep,
        cells: prepared,
        spec_json,
        normalized_json,
    })
}

/// Inserts the sweep `p`, its cells and their runs (served from stored results where
/// the sweep reuses them), in the caller's transaction.
pub async fn insert_sweep(
    tx: &mut SqliteConnection,
    p: &Prepared,
    idempotency_key: Option<&str>,
    request_hash: &str,
    created_by: Option<&str>,
    now: i64,
) -> Result<Inserted, ApiError> {
    let sweep_id = store::sweeps::insert_sweep(
        &mut *tx,
        &store::sweeps::NewSweep {
            name: &p.sweep.name,
            spec_json: &p.spec_json,
            normalized_json: &p.normalized_json,
            idempotency_key,
            request_hash,
            priority: p.sweep.priority,
            max_attempts: p.sweep.max_attempts,
            created_by,
            now_ms: now,
        },
    )
    .await?;
    let mut cells = Vec::with_capacity(p.cells.len());
    for (position, (cell_key, cell, cell_json)) in p.cells.iter().enumerate() {
        let identity = cell.identity(raftsweep_api::SOLVER_VERSION);
        let cell_id = store::cells::insert_cell(
            &mut *tx,
            &store::cells::NewCell {
                sweep_id,
                cell_key,
                position: position as i64,
                eta_lo_pa_s_m: cell.eta_lo_pa_s_m,
                eta_ld_pa_s_m: cell.eta_ld_pa_s_m,
                line_tension_pn: cell.line_tension_pn,
                cell_json,
                identity: &identity,
            },
        )
        .await?;
        cells.push(QueuedCell {
            id: cell_id,
            identity,
            cell,
        });
    }
    let per_cell = queue_seeds(&mut *tx, &p.sweep, sweep_id, &cells, &p.sweep.seeds, now).await?;
    let mut queued = Queued::default();
    let mut estimate = p.sweep.estimate;
    for (c, q) in cells.iter().zip(&per_cell) {
        if let Some(e) = &mut estimate {
            e.add_reused(c.cell, q.reused);
        }
        queued.computed += q.computed;
        queued.reused += q.reused;
    }
    if queued.reused > 0 {
        // The estimate says what was reused; a sweep served whole is completed at once.
        let mut stored = p.sweep.clone();
        stored.estimate = estimate;
        let json = to_json("normalized sweep", &stored)?;
        store::sweeps::set_normalized_json(&mut *tx, sweep_id, &json, now).await?;
        store::sweeps::complete_sweep_if_done(&mut *tx, sweep_id, now).await?;
    }
    Ok(Inserted {
        sweep_id,
        queued,
        estimate,
    })
}

/// What [`insert_sweep`] wrote: the sweep's id, its runs, and its estimate as stored
/// (with the runs served from stored results counted in it).
#[derive(Clone, Copy, Debug)]
pub struct Inserted {
    pub sweep_id: i64,
    pub queued: Queued,
    pub estimate: Option<SweepEstimate>,
}

/// A cell row of a sweep, as [`queue_seeds`] queues its runs.
pub struct QueuedCell<'a> {
    pub id: i64,
    pub identity: String,
    pub cell: &'a Cell,
}

/// Queues one run per seed of every cell of `cells` (rows of sweep `sweep_id`), with
/// the sweep's priority and attempt budget, seed by seed across the cells: runs are
/// claimed in id order, so every cell's first seed runs before any cell's second, and a
/// sweep cut short (or still running) holds whole replicates, each with its paired
/// contrasts. When the sweep reuses results, a seed whose result is stored
/// ([`store::runs::find_result`]) is inserted as succeeded from it instead. What was
/// queued, per cell in the order of `cells`. Shared by creating a sweep and adding seeds
/// to it. Rejected: cell by cell, which left a scan's last cells (its `ch` runs, its
/// largest k) for the end.
pub async fn queue_seeds(
    tx: &mut SqliteConnection,
    sweep: &Sweep,
    sweep_id: i64,
    cells: &[QueuedCell<'_>],
    seeds: &[u64],
    now_ms: i64,
) -> Result<Vec<Queued>, ApiError> {
    let mut queued = vec![Queued::default(); cells.len()];
    for &seed in seeds {
        for (c, q) in cells.iter().zip(queued.iter_mut()) {
            let run = store::runs::NewRun {
                sweep_id,
                cell_id: c.id,
                seed,
                priority: sweep.priority,
                max_attempts: sweep.max_attempts,
                t_final_s: c.cell.solver.t_final_s,
                now_ms,
            };
            let source = if sweep.reuse {
                store::runs::find_result(tx, &c.identity, seed, raftsweep_api::SOLVER_VERSION)
                    .await?
            } else {
                None
            };
            match source {
                Some(source) => {
                    store::runs::insert_reused_run(tx, &run, source).await?;
                    q.reused += 1;
                }
                None => {
                    store::runs::insert_run(tx, &run).await?;
                    q.computed += 1;
                }
            }
        }
    }
    Ok(queued)
}

/// What [`queue_seeds`] inserted for a cell, or [`insert_sweep`] for a sweep.
#[derive(Clone, Copy, Debug, Default)]
pub struct Queued {
    /// Runs queued for the workers.
    pub computed: u64,
    /// Runs served from stored results.
    pub reused: u64,
}

/// The 422 of a sweep whose stored form (the document, the normalized sweep and one
/// configuration per cell) would pass [`MAX_STORED_SWEEP_BYTES`]: it names the output
/// grid when the spec lists one (what makes a cell's configuration long).
fn too_big_to_store(doc: &Value, stored: usize, cells: usize) -> ApiError {
    let field = if doc.pointer("/solver/output_times_s").is_some() {
        "/solver/output_times_s"
    } else {
        ""
    };
    let mb = |b: usize| b as f64 / 1e6;
    ApiError::field(
        field,
        format!(
            "the sweep would store {:.1} MB ({cells} cells, each with its solver configuration); at most {:.1} MB: use fewer cells or a shorter output grid",
            mb(stored),
            mb(MAX_STORED_SWEEP_BYTES)
        ),
    )
}
