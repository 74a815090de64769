//! `plot`: the envelope figure of a sweep as SVG or PNG.

use super::{Ctx, emit};
use crate::error::CliError;
use crate::format;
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

/// `plot ID --out FILE.svg|FILE.png`: the envelope figure from `GET /stats?metric=` (and
/// the observations), drawn by `raftsweep_viz::envelope`.
pub async fn plot(
    ctx: &Ctx,
    id: i64,
    req: &PlotRequest,
    path: &Path,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    use raftsweep_viz::sweep::FigureOptions;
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
    let mut observations = Vec::new();
    let mut inside_line = String::new();
    if req.observations {
        observations = ctx
            .client
            .observations(id)
            .await
            .map_err(|e| ctx.err(&e))?
            .observations;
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
    let opts = FigureOptions {
        metric: req.metric.clone(),
        std_band: req.std_band,
        log_x: req.log_x,
        cells: req.cells.clone(),
        title: req.title.clone(),
    };
    let fig = raftsweep_viz::sweep::figure(&stats, &observations, &opts)
        .map_err(|e| CliError::usage(format!("--cells: {e}")))?;
    let n_markers: usize = fig.markers.iter().map(|m| m.points.len()).sum();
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
