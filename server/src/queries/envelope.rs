//! The envelope comparison (`GET /sweeps/{id}/envelope`, `envelope.csv`, and the slice
//! figure's fraction inside): each observation of a metric against the cross-seed
//! [min, max] of its cell(s) at its time ([`crate::domain::envelope`]).

use crate::domain::envelope::{Band, INTERPOLATION, Tally};
use crate::error::ApiError;
use crate::queries::stats::compute_stats;
use crate::state::AppState;
use crate::store;
use raftsweep_api::FieldError;
use raftsweep_api::types::{Envelope, EnvelopeRow, Pool, SweepStats};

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
