//! The envelope comparison (`GET /sweeps/{id}/envelope`, `envelope.csv`, and the slice
//! figure's fraction inside): each observation of a metric against the cross-seed
//! [min, max] of its cell(s) at its time ([`crate::domain::envelope`]); and the proper
//! score of each cell's seeds against them ([`raftsweep_calibrate::score`]).

use crate::domain::envelope::{Band, INTERPOLATION, Tally};
use crate::error::ApiError;
use crate::queries::from_json;
use crate::queries::stats::{compute_stats, fold_cell_seeds};
use crate::state::AppState;
use crate::store;
use raftsweep_api::FieldError;
use raftsweep_api::spec::Cell;
use raftsweep_api::types::{CellScore, Envelope, EnvelopeRow, Pool, Scores, SweepStats};
use raftsweep_calibrate::score::{SeedValues, score};

/// The envelope of sweep `id` and the statistics it compared with (the slice figure
/// needs both; folding the statistics twice would double the scan).
pub async fn envelope_and_stats(
    state: &AppState,
    id: i64,
    metric: &'static str,
    cell_id: Option<&str>,
    pool: Pool,
) -> Result<(Envelope, SweepStats), ApiError> {
    let (stats, _) = compute_stats(state, id, Some(vec![metric]), pool).await?;
    if let Some(c) = cell_id
        && !stats.cells.iter().any(|s| s.cell_id == c)
    {
        return Err(ApiError::Validation(vec![FieldError::new(
            "cell_id",
            format!("no cell {c:?} in sweep {id}"),
        )]));
    }
    let bands: Vec<(&str, Band)> = stats
        .cells
        .iter()
        .map(|c| {
            let points = c
                .points
                .iter()
                .filter_map(|p| p.metrics.get(metric).map(|s| (p.t_s, p.n_seeds, *s)))
                .collect();
            (c.cell_id.as_str(), Band::new(points))
        })
        .collect();
    let mut tx = state.db.reader.begin().await?;
    let observed = store::observations::list_observations(&mut tx, id, Some(metric)).await?;
    tx.commit().await?;
    let (mut by_label, mut by_cell) = (Tally::default(), Tally::default());
    let mut rows = Vec::new();
    for o in &observed {
        let targets = bands.iter().filter(|(key, _)| {
            o.cell_key.as_deref().is_none_or(|k| k == *key) && cell_id.is_none_or(|k| k == *key)
        });
        for (key, band) in targets {
            let at = band.at(o.t_s);
            let inside = at.map(|a| a.contains(o.value));
            if let Some(inside) = inside {
                by_label.add(o.label.as_deref(), inside);
                by_cell.add(Some(key), inside);
            }
            rows.push(EnvelopeRow {
                observation_id: o.id,
                t_s: o.t_s,
                value: o.value,
                label: o.label.clone(),
                cell_id: key.to_string(),
                n_seeds: at.map_or(0, |a| a.n_seeds),
                min: at.map(|a| a.min),
                mean: at.map(|a| a.mean),
                max: at.map(|a| a.max),
                inside,
            });
        }
    }
    let envelope = Envelope {
        sweep_id: id,
        metric: metric.to_string(),
        interpolation: INTERPOLATION.to_string(),
        rows,
        overall: by_label.total(),
        by_label: by_label.fractions(),
        by_cell: by_cell.fractions(),
    };
    Ok((envelope, stats))
}

/// The rule of [`Scores::score`].
pub const SCORE_RULE: &str = "fair CRPS of the seeds' values (each held from its output \
     time to the next) against each observation, averaged over the observations compared; \
     lower is better; std_error by the jackknife over seeds";

/// The cells of sweep `id` ranked by the mean fair CRPS of their seeds' `metric`
/// against the sweep's observations of it (each compared with its own cell, or with
/// every cell when it names none).
pub async fn scores(
    state: &AppState,
    id: i64,
    metric: &'static str,
    pool: Pool,
) -> Result<Scores, ApiError> {
    let (cells, observed) = {
        let mut tx = state.db.reader.begin().await?;
        let cells = crate::queries::stats::sweep_cells(&mut tx, id).await?;
        let observed = store::observations::list_observations(&mut tx, id, Some(metric)).await?;
        tx.commit().await?;
        (cells, observed)
    };
    let mut scored = Vec::new();
    for c in &cells {
        let obs: Vec<(f64, f64)> = observed
            .iter()
            .filter(|o| o.cell_key.as_deref().is_none_or(|k| k == c.cell_key))
            .map(|o| (o.t_s, o.value))
            .collect();
        if obs.is_empty() {
            continue;
        }
        let values = fold_cell_seeds(
            state,
            c.id,
            metric,
            pool,
            |v: &mut SeedValues, seed, t, x| v.push(seed, t, x),
        )
        .await?;
        let Some(s) = score(&values, &obs) else {
            continue;
        };
        let cell: Cell = from_json("cell", &c.cell_json)?;
        scored.push(CellScore {
            rank: 0,
            cell_id: c.cell_key.clone(),
            model: cell.solver.model,
            level: cell.solver.level,
            line_tension_scale: cell.solver.line_tension_k(),
            potential_root: cell.solver.potential_root,
            eta_lo_pa_s_m: c.eta_lo_pa_s_m,
            eta_ld_pa_s_m: c.eta_ld_pa_s_m,
            line_tension_pn: c.line_tension_pn,
            compared: s.compared,
            seeds: s.seeds,
            crps: s.crps,
            std_error: s.std_error,
            inside: s.inside,
            fraction_inside: s.inside as f64 / s.compared as f64,
        });
    }
    scored.sort_by(|a, b| a.crps.total_cmp(&b.crps));
    for (i, c) in scored.iter_mut().enumerate() {
        c.rank = i as u32 + 1;
    }
    Ok(Scores {
        sweep_id: id,
        metric: metric.to_string(),
        pool,
        score: SCORE_RULE.to_string(),
        cells: scored,
    })
}
