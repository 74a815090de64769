//! `plot`: the envelope figure of a sweep as SVG or PNG; `slice`: an outcome against
//! one parameter.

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
    /// The format of `path`, with the PNG's `scale` checked (0.5 to 8): the flags of
    /// `plot` and `slice` alike.
    fn checked(path: &Path, scale: f64) -> Result<Self, CliError> {
        let format = Self::of(path)?;
        if format == FigureFormat::Png && !(0.5..=8.0).contains(&scale) {
            return Err(CliError::usage(format!(
                "--scale: must lie in [0.5, 8], got {scale}"
            )));
        }
        Ok(format)
    }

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
    let format = FigureFormat::checked(path, req.png_scale)?;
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
    write_figure(path, &bytes)?;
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

/// What `slice` draws.
pub struct SliceRequest {
    /// The x axis, as `--param` names it (`eta_lo`, `k`, …).
    pub param: String,
    pub metric: String,
    /// The time in s (the statistics of each cell's last output at or before it).
    pub at: Option<f64>,
    /// The fraction of the observations inside instead of the metric.
    pub inside: bool,
    pub title: Option<String>,
    /// Pixels per SVG pixel when the output is PNG.
    pub png_scale: f64,
    pub pool: raftsweep_api::types::Pool,
}

/// `slice ID --param P --out FILE.svg|FILE.png`: the outcome against one parameter from
/// `GET /stats?metric=` (or `/envelope`), drawn by `raftsweep_viz::slice`; prints the
/// points as a table.
pub async fn slice(
    ctx: &Ctx,
    id: i64,
    req: &SliceRequest,
    path: &Path,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    use raftsweep_api::params::Param;
    use raftsweep_viz::slice::{SliceError, SliceOptions, SliceY};
    let format = FigureFormat::checked(path, req.png_scale)?;
    let param = Param::from_key(&req.param).ok_or_else(|| {
        CliError::usage(format!(
            "--param: unknown parameter {:?}; one of eta_lo, eta_ld, sigma, k, a, level",
            req.param
        ))
    })?;
    if let Some(at) = req.at
        && !(at.is_finite() && at >= 0.0)
    {
        return Err(CliError::usage(format!(
            "--at: must be a time ≥ 0 s, got {at}"
        )));
    }
    if req.inside && req.at.is_some() {
        return Err(CliError::usage(
            "--at: the fraction inside counts every observation; leave out --at",
        ));
    }
    let stats = ctx
        .client
        .stats_pooled(id, &[req.metric.as_str()], req.pool)
        .await
        .map_err(|e| ctx.err(&e))?;
    let envelope = if req.inside {
        let env = ctx
            .client
            .envelope_pooled(id, &req.metric, None, req.pool)
            .await
            .map_err(|e| ctx.err(&e))?;
        Some(env)
    } else {
        None
    };
    let opts = SliceOptions {
        param,
        y: if req.inside {
            SliceY::Inside
        } else {
            SliceY::Metric {
                name: req.metric.clone(),
                at: req.at,
            }
        },
        title: req.title.clone(),
    };
    let fig =
        raftsweep_viz::slice::figure(&stats, envelope.as_ref(), &opts).map_err(|e| match e {
            SliceError::Nothing(m) => CliError::failure(m),
            e => CliError::usage(format!("--param: {e}")),
        })?;
    let bytes = match format {
        FigureFormat::Svg => raftsweep_viz::slice::svg(&fig).map(String::into_bytes),
        FigureFormat::Png => raftsweep_viz::slice::png(&fig, req.png_scale),
    }
    .map_err(CliError::failure)?;
    write_figure(path, &bytes)?;
    let points = fig.points().count();
    let mut text = slice_table(&fig);
    text.push_str(&format!(
        "wrote {} ({points} point{} in {} series)\n",
        path.display(),
        if points == 1 { "" } else { "s" },
        fig.series.len(),
    ));
    emit(out, &text)
}

/// The points of a slice as `slice` prints them: a heading, then per cell the
/// parameter, the other parameters that vary and the statistics drawn.
pub fn slice_table(fig: &raftsweep_viz::slice::SliceFigure) -> String {
    use format::{Align, Table};
    let mut columns = vec![("cell", Align::Left), (fig.param.header(), Align::Right)];
    columns.extend(fig.others.iter().map(|p| (p.header(), Align::Right)));
    if fig.inside {
        columns.extend([
            ("inside", Align::Right),
            ("compared", Align::Right),
            ("fraction", Align::Right),
        ]);
    } else {
        columns.extend([
            ("t_s", Align::Right),
            ("n_seeds", Align::Right),
            ("mean", Align::Right),
            ("min", Align::Right),
            ("max", Align::Right),
        ]);
    }
    let mut t = Table::new(&columns);
    for p in fig.points() {
        let mut row = vec![p.cell_id.clone(), fig.param.value(&p.params)];
        row.extend(fig.others.iter().map(|o| o.value(&p.params)));
        if fig.inside {
            row.extend([
                p.inside.unwrap_or(0).to_string(),
                p.n.to_string(),
                format::percent(p.mean),
            ]);
        } else {
            row.extend([
                p.t_s.map_or("-".into(), format::time_s),
                p.n.to_string(),
                format::number(p.mean),
                format::number(p.min),
                format::number(p.max),
            ]);
        }
        t.row(row);
    }
    let mut text = format!("{} against {}\n", fig.y_title(), fig.param.key());
    text.push_str(&t.render());
    if let Some(c) = &fig.caption {
        text.push_str(c);
        text.push('\n');
    }
    text
}

/// Writes a figure's bytes to `path`, naming it when that fails.
fn write_figure(path: &Path, bytes: &[u8]) -> Result<(), CliError> {
    std::fs::write(path, bytes)
        .map_err(|e| CliError::failure(format!("writing {}: {e}", path.display())))
}
