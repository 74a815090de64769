//! `plot`: the envelope figure of a sweep as SVG or PNG.

use super::{Ctx, emit};
use crate::error::CliError;
use crate::format::{self};
use crate::params::CellParams;
use std::io::Write;
use std::path::Path;

/// What `plot` draws.
pub struct PlotRequest {
    pub metric: String,
    pub std_band: bool,
    pub log_x: bool,
    pub cells: Vec<String>,
    pub observations: bool,
    pub title: Option<String>,
    /// Pixels per SVG pixel when the output is PNG.
    pub png_scale: f64,
    /// Whose runs each cell draws on.
    pub pool: raftsweep_api::types::Pool,
}

/// The figure formats `plot` writes, by file extension.
#[derive(Clone, Copy, Debug, PartialEq)]
enum FigureFormat {
    Svg,
    Png,
}

impl FigureFormat {
    fn of(path: &Path) -> Result<Self, CliError> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("svg") => Ok(Self::Svg),
            Some("png") => Ok(Self::Png),
            _ => Err(CliError::usage(format!(
                "--out {}: name the figure *.svg or *.png",
                path.display()
            ))),
        }
    }
}

/// The legend labels of `cells`: the parameters that differ between them (model,
/// level, k, η_lo, η_ld, σ_γ; `η_lo = 1e-8 Pa·s·m`), or η and σ_γ when none does,
/// then the seeds behind the statistics (`n = 10`).
pub fn cell_labels(cells: &[&raftsweep_api::types::CellStats]) -> Vec<String> {
    let params: Vec<CellParams> = cells.iter().map(|c| CellParams::from(*c)).collect();
    let shown = crate::params::shown(&params);
    cells
        .iter()
        .zip(&params)
        .map(|(c, p)| {
            let mut parts: Vec<String> = shown.iter().map(|s| s.label(p)).collect();
            parts.push(format!("n = {}", c.seeds_succeeded));
            parts.join(", ")
        })
        .collect()
}

/// `plot ID --out FILE.svg|FILE.png`: the envelope figure from `GET /stats?metric=` (and
/// the observations), drawn by `raftsweep_viz::envelope`.
pub async fn plot(
    ctx: &Ctx,
    id: i64,
    req: &PlotRequest,
    path: &Path,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    use raftsweep_viz::envelope::{CellBand, Figure, Markers, PointStats};
    let format = FigureFormat::of(path)?;
    if format == FigureFormat::Png && !(0.5..=8.0).contains(&req.png_scale) {
        return Err(CliError::usage(format!(
            "--scale: must lie in [0.5, 8], got {}",
            req.png_scale
        )));
    }
    let stats = ctx
        .client
        .stats_pooled(id, &[req.metric.as_str()], req.pool)
        .await
        .map_err(|e| ctx.err(&e))?;
    let chosen: Vec<&raftsweep_api::types::CellStats> = stats
        .cells
        .iter()
        .filter(|c| req.cells.is_empty() || req.cells.contains(&c.cell_id))
        .collect();
    if let Some(missing) = req
        .cells
        .iter()
        .find(|k| !stats.cells.iter().any(|c| &c.cell_id == *k))
    {
        let known: Vec<&str> = stats.cells.iter().map(|c| c.cell_id.as_str()).collect();
        return Err(CliError::usage(format!(
            "--cells: sweep {id} has no cell {missing}; its cells: {}",
            known.join(", ")
        )));
    }
    let labels = cell_labels(&chosen);
    let cells = chosen
        .iter()
        .zip(labels)
        .map(|(c, label)| {
            let points = c.points.iter().filter_map(|p| {
                p.metrics.get(&req.metric).map(|s| PointStats {
                    t_s: p.t_s,
                    mean: s.mean,
                    min: s.min,
                    max: s.max,
                    std: s.std,
                })
            });
            CellBand::from_stats(label, points, req.std_band)
        })
        .collect();
    let mut markers: Vec<Markers> = Vec::new();
    let mut inside_line = String::new();
    if req.observations {
        let list = ctx.client.observations(id).await.map_err(|e| ctx.err(&e))?;
        for o in list.observations.iter().filter(|o| o.metric == req.metric) {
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
        let env = ctx
            .client
            .envelope_pooled(id, &req.metric, None, req.pool)
            .await
            .map_err(|e| ctx.err(&e))?;
        if let Some(f) = env.overall.fraction {
            inside_line = format!(
                "{} of {} observation–cell pairs inside the cross-seed [min, max] ({})\n",
                env.overall.inside,
                env.overall.compared,
                format::percent(f)
            );
        }
    }
    let n_markers: usize = markers.iter().map(|m| m.points.len()).sum();
    let fig = Figure {
        metric: req.metric.clone(),
        band: if req.std_band {
            "mean ± std"
        } else {
            "min–max"
        }
        .into(),
        symlog_t: req.log_x,
        title: req.title.clone(),
        cells,
        markers,
    };
    let bytes = match format {
        FigureFormat::Svg => raftsweep_viz::envelope::svg(&fig).map(String::into_bytes),
        FigureFormat::Png => raftsweep_viz::envelope::png(&fig, req.png_scale),
    }
    .map_err(CliError::failure)?;
    std::fs::write(path, bytes)
        .map_err(|e| CliError::failure(format!("writing {}: {e}", path.display())))?;
    emit(
        out,
        &format!(
            "wrote {} ({} cell{}, {n_markers} observation{})\n{inside_line}",
            path.display(),
            fig.cells.len(),
            if fig.cells.len() == 1 { "" } else { "s" },
            if n_markers == 1 { "" } else { "s" },
        ),
    )
}
