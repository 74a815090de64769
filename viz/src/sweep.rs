//! The envelope figure of a sweep from what the service serves: its cross-seed
//! statistics of one metric and its observations. `raftsweep plot` and the server's
//! `figure.svg` / `figure.png` (the dashboard's download) build it here, so the figure
//! a user downloads and the one the CLI writes are one figure.
//!
//! The legend names each cell by the parameters that differ between the cells shown
//! (model, level, k, η_lo, η_ld, σ_γ) and its seeds (`n = 10`); the caption line says
//! what they share. Rejected: the full parameter list in every legend entry, where the
//! one parameter that varies is lost among the five that do not.

use crate::envelope::{CellBand, Figure, Markers, PointStats};
use raftsweep_api::params::{self, CellParams};
use raftsweep_api::types::{CellStats, Observation, SweepStats};

/// What the figure shows: the `raftsweep plot` flags, the `figure.svg` query.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FigureOptions {
    /// The metric (a time-series column).
    pub metric: String,
    /// mean ± std instead of min–max.
    pub std_band: bool,
    /// The symlog time axis.
    pub log_x: bool,
    /// Only these cells (cell ids); all when empty.
    pub cells: Vec<String>,
    pub title: Option<String>,
}

/// A cell asked for that the sweep does not have.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("sweep {sweep_id} has no cell {cell}; its cells: {}", .known.join(", "))]
pub struct UnknownCell {
    pub sweep_id: i64,
    pub cell: String,
    pub known: Vec<String>,
}

/// The figure of `stats` with `observations` of the metric as markers (one legend
/// entry per label).
pub fn figure(
    stats: &SweepStats,
    observations: &[Observation],
    opts: &FigureOptions,
) -> Result<Figure, UnknownCell> {
    if let Some(missing) = opts
        .cells
        .iter()
        .find(|k| !stats.cells.iter().any(|c| &c.cell_id == *k))
    {
        return Err(UnknownCell {
            sweep_id: stats.sweep_id,
            cell: missing.clone(),
            known: stats.cells.iter().map(|c| c.cell_id.clone()).collect(),
        });
    }
    let chosen: Vec<&CellStats> = stats
        .cells
        .iter()
        .filter(|c| opts.cells.is_empty() || opts.cells.contains(&c.cell_id))
        .collect();
    let labels = params::cell_labels(&chosen);
    let cells = chosen
        .iter()
        .zip(labels)
        .map(|(c, label)| {
            let points = c.points.iter().filter_map(|p| {
                p.metrics.get(&opts.metric).map(|s| PointStats {
                    t_s: p.t_s,
                    mean: s.mean,
                    min: s.min,
                    max: s.max,
                    std: s.std,
                })
            });
            CellBand::from_stats(label, points, opts.std_band)
        })
        .collect();
    let mut markers: Vec<Markers> = Vec::new();
    for o in observations.iter().filter(|o| o.metric == opts.metric) {
        let label = o
            .label
            .as_ref()
            .map_or("observed".to_string(), |l| format!("observed: {l}"));
        match markers.iter_mut().find(|m| m.label == label) {
            Some(m) => m.points.push((o.t_s, o.value)),
            None => markers.push(Markers {
                label,
                points: vec![(o.t_s, o.value)],
            }),
        }
    }
    Ok(Figure {
        metric: opts.metric.clone(),
        band: if opts.std_band {
            "mean ± std"
        } else {
            "min–max"
        }
        .into(),
        symlog_t: opts.log_x,
        title: opts.title.clone(),
        caption: caption(&chosen),
        cells,
        markers,
    })
}

/// What every cell shown shares, for the caption line: `all cells: nsch, level 4,
/// k = 1, η_ld = 3e-9 Pa·s·m, σ_γ = 1.4 pN`; none when nothing varies (the legend then
/// names the cell's η and σ_γ itself) or nothing is shared.
pub(crate) fn caption(cells: &[&CellStats]) -> Option<String> {
    let params: Vec<CellParams> = cells.iter().map(|c| CellParams::from(*c)).collect();
    let varying = params::varying(&params);
    let first = params.first()?;
    if varying.is_empty() {
        return None;
    }
    let fixed: Vec<String> = params::fixed(&params, &varying)
        .into_iter()
        .map(|p| p.label(first))
        .collect();
    (!fixed.is_empty()).then(|| format!("all cells: {}", fixed.join(", ")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use raftsweep_api::Model;
    use raftsweep_api::types::{Pool, StatsPoint, Summary};

    fn cell(id: &str, eta_lo: f64, mean: f64) -> CellStats {
        let summary = Summary {
            mean,
            min: mean - 1.0,
            max: mean + 1.0,
            std: Some(0.5),
        };
        CellStats {
            cell_id: id.into(),
            identity: format!("i-{id}"),
            model: Model::Nsch,
            level: 3,
            line_tension_scale: 1.0,
            potential_root: 0.5,
            eta_lo_pa_s_m: eta_lo,
            eta_ld_pa_s_m: 3e-9,
            line_tension_pn: 1.4,
            seeds_total: 3,
            seeds_succeeded: 3,
            points: [0.0, 1.0]
                .iter()
                .enumerate()
                .map(|(i, &t)| StatsPoint {
                    output_index: i as u32,
                    t_s: t,
                    n_seeds: 3,
                    metrics: [("domain_count".to_string(), summary)].into(),
                })
                .collect(),
        }
    }

    fn stats() -> SweepStats {
        SweepStats {
            sweep_id: 4,
            pool: Pool::Sweep,
            metrics: vec!["domain_count".into()],
            cells: vec![cell("a", 1e-8, 10.0), cell("b", 2e-8, 20.0)],
        }
    }

    fn observed(t_s: f64, value: f64, label: Option<&str>) -> Observation {
        Observation {
            id: 1,
            t_s,
            metric: "domain_count".into(),
            value,
            cell_id: None,
            label: label.map(String::from),
        }
    }

    #[test]
    fn the_legend_names_what_varies_and_the_caption_what_is_shared() {
        let opts = FigureOptions {
            metric: "domain_count".into(),
            ..FigureOptions::default()
        };
        let obs = [
            observed(0.5, 12.0, Some("v1")),
            observed(1.0, 11.0, Some("v1")),
            observed(1.0, 9.0, None),
        ];
        let f = figure(&stats(), &obs, &opts).unwrap();
        let labels: Vec<&str> = f.cells.iter().map(|c| c.label.as_str()).collect();
        assert_eq!(
            labels,
            ["η_lo = 1e-8 Pa·s·m, n = 3", "η_lo = 2e-8 Pa·s·m, n = 3"]
        );
        assert_eq!(
            f.caption.as_deref(),
            Some("all cells: nsch, level 3, k = 1, η_ld = 3e-9 Pa·s·m, σ_γ = 1.4 pN")
        );
        assert_eq!((f.cells[1].low[0], f.cells[1].high[0]), (19.0, 21.0));
        let marks: Vec<(&str, usize)> = f
            .markers
            .iter()
            .map(|m| (m.label.as_str(), m.points.len()))
            .collect();
        assert_eq!(marks, [("observed: v1", 2), ("observed", 1)]);

        // One cell: nothing varies, the legend names its η and σ_γ, no caption.
        let one = FigureOptions {
            cells: vec!["b".into()],
            std_band: true,
            ..opts.clone()
        };
        let f = figure(&stats(), &[], &one).unwrap();
        assert_eq!(f.cells.len(), 1);
        assert!(f.cells[0].label.starts_with("η_lo = 2e-8 Pa·s·m, η_ld"));
        assert_eq!(f.caption, None);
        assert_eq!((f.cells[0].low[0], f.band.as_str()), (19.5, "mean ± std"));

        let bad = FigureOptions {
            cells: vec!["zz".into()],
            ..opts
        };
        let e = figure(&stats(), &[], &bad).unwrap_err();
        assert_eq!(e.to_string(), "sweep 4 has no cell zz; its cells: a, b");
    }
}
