//! The slice figure of a sweep: an outcome against one parameter (η_lo, η_ld, σ_γ, k or
//! the level), to see which physics changes the coarsening. Per cell one point at the
//! parameter's value: the cross-seed mean of a metric at one time with a bar from the
//! seeds' min to max and its n, or the fraction of the observations inside the cell's
//! cross-seed envelope with its count. One line (colour, legend entry) per combination
//! of the other parameters that vary. `raftsweep slice` and the server's `slice.svg` /
//! `slice.png` draw it here, so both give one figure.
//!
//! The x axis is logarithmic when the values span 10× or more, linear otherwise, and
//! ends a margin beyond the data, so no point sits on the frame. Rejected: the charts'
//! log axis of whole decades, which for η_lo = 1e-8 … 1e-7 either puts both end cells
//! on the frame or, with a margin, adds a decade without a cell at each end.

use crate::ToolError;
use crate::envelope::{steps_125, steps_minor};
use crate::plot::{
    Axis, COLOURS, GRID, HEIGHT, INK, MINOR_GRID, Ticked, WIDTH, Y_MARGIN, axis_title, font,
    is_count,
};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use raftsweep_api::params::{self, CellParams, Param};
use raftsweep_api::types::{CellStats, Envelope, SweepStats};

/// What the y axis shows.
#[derive(Clone, Debug, PartialEq)]
pub enum SliceY {
    /// The cross-seed statistics of metric `name` at each cell's last output at or before
    /// `at` (s); without `at`, the last output time every cell has (so the cells are
    /// compared at one time, not each at its own end).
    Metric { name: String, at: Option<f64> },
    /// The fraction of the observations (of the envelope's metric) inside each cell's
    /// cross-seed [min, max].
    Inside,
}

/// The `raftsweep slice` flags, the `slice.svg` query.
#[derive(Clone, Debug, PartialEq)]
pub struct SliceOptions {
    /// The x axis: a numeric parameter that varies between the cells.
    pub param: Param,
    pub y: SliceY,
    pub title: Option<String>,
}

/// One cell's point.
#[derive(Clone, Debug, PartialEq)]
pub struct SlicePoint {
    pub cell_id: String,
    pub params: CellParams,
    /// The parameter's value.
    pub x: f64,
    /// The output time of the statistics (none for the fraction inside).
    pub t_s: Option<f64>,
    /// Seeds behind the statistics, or observations compared.
    pub n: u64,
    /// The cross-seed mean (or the fraction inside) and the bar: the seeds' min and max
    /// (both the fraction for the fraction inside).
    pub mean: f64,
    pub min: f64,
    pub max: f64,
    /// For the fraction inside: the observations inside.
    pub inside: Option<u64>,
}

impl SlicePoint {
    /// The text beside the point: `n = 3`, or `2 of 4` inside.
    pub fn note(&self) -> String {
        match self.inside {
            Some(k) => format!("{k} of {}", self.n),
            None => format!("n = {}", self.n),
        }
    }
}

/// The cells that share the values of the other varying parameters, sorted by x.
#[derive(Clone, Debug, PartialEq)]
pub struct SliceSeries {
    /// Those values (`σ_γ = 2 pN, level 3`); empty when no other parameter varies.
    pub label: String,
    pub points: Vec<SlicePoint>,
}

/// What to draw.
#[derive(Clone, Debug, PartialEq)]
pub struct SliceFigure {
    pub param: Param,
    /// The metric: drawn, or whose observations are counted.
    pub metric: String,
    /// The fraction inside ([`SliceY::Inside`]) rather than the metric.
    pub inside: bool,
    /// The time asked for, or the one chosen; none for the fraction inside.
    pub at_s: Option<f64>,
    /// The other parameters that vary, which tell the series apart.
    pub others: Vec<Param>,
    pub log_x: bool,
    pub title: Option<String>,
    /// What every cell shares (as the envelope figure's caption).
    pub caption: Option<String>,
    pub series: Vec<SliceSeries>,
}

impl SliceFigure {
    /// Every point, series by series.
    pub fn points(&self) -> impl Iterator<Item = &SlicePoint> {
        self.series.iter().flat_map(|s| s.points.iter())
    }

    /// The x axis title: `η_lo (Pa·s·m)`, and the scale when logarithmic.
    fn x_title(&self) -> String {
        let header = self.param.header();
        if self.log_x {
            format!("{header}, logarithmic")
        } else {
            header.to_string()
        }
    }

    /// The y axis title, with the time the statistics are of: `domain_count at t = 1 s`.
    pub fn y_title(&self) -> String {
        if self.inside {
            return format!("fraction of {} observations inside", self.metric);
        }
        let title = axis_title(&self.metric);
        let times: Vec<f64> = self.points().filter_map(|p| p.t_s).collect();
        match (times.first(), self.at_s) {
            (Some(&t), _) if times.iter().all(|&u| u == t) => {
                format!("{title} at t = {} s", params::number(t))
            }
            (_, Some(at)) => format!(
                "{title} at the last output at or before t = {} s",
                params::number(at)
            ),
            _ => title,
        }
    }

    /// A series' legend entry.
    fn legend(&self, label: &str) -> String {
        let what = if self.inside {
            "fraction inside the cross-seed min–max, k of n observations"
        } else {
            "mean, bar: min–max across seeds"
        };
        if label.is_empty() {
            what.to_string()
        } else {
            format!("{label} ({what})")
        }
    }
}

/// Why a slice cannot be drawn.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SliceError {
    /// The parameter is not a number (the model): usage.
    #[error("{key} is not numeric; {}", numeric_hint(.varying))]
    NotNumeric {
        key: &'static str,
        varying: Vec<&'static str>,
    },
    /// Every cell has the same value of the parameter: usage.
    #[error("{key} does not vary in sweep {sweep_id} (every cell has {value}); {}", numeric_hint(.varying))]
    NotVarying {
        key: &'static str,
        sweep_id: i64,
        value: String,
        varying: Vec<&'static str>,
    },
    /// No cell has a point yet (no output, no observation compared).
    #[error("{0}")]
    Nothing(String),
}

fn numeric_hint(varying: &[&str]) -> String {
    if varying.is_empty() {
        "no numeric parameter varies between the cells".to_string()
    } else {
        format!("the numeric parameters that vary: {}", varying.join(", "))
    }
}

/// The slice of `stats` (of one metric) along `opts.param`; with [`SliceY::Inside`],
/// of `envelope`'s fractions inside per cell.
pub fn figure(
    stats: &SweepStats,
    envelope: Option<&Envelope>,
    opts: &SliceOptions,
) -> Result<SliceFigure, SliceError> {
    let all: Vec<CellParams> = stats.cells.iter().map(CellParams::from).collect();
    let varying = params::varying(&all);
    let numeric: Vec<&'static str> = varying
        .iter()
        .filter(|p| **p != Param::Model)
        .map(|p| p.key())
        .collect();
    let param = opts.param;
    if param == Param::Model {
        return Err(SliceError::NotNumeric {
            key: param.key(),
            varying: numeric,
        });
    }
    if !varying.contains(&param) {
        return Err(SliceError::NotVarying {
            key: param.key(),
            sweep_id: stats.sweep_id,
            value: all.first().map_or("-".into(), |c| param.value(c)),
            varying: numeric,
        });
    }
    let others: Vec<Param> = varying.iter().copied().filter(|p| *p != param).collect();
    let (metric, at_s, points) = match &opts.y {
        SliceY::Metric { name, at } => {
            let (at, points) = metric_points(stats, param, name, *at)?;
            (name.clone(), Some(at), points)
        }
        SliceY::Inside => {
            let env = envelope.ok_or_else(|| {
                SliceError::Nothing("the fraction inside needs the envelope".into())
            })?;
            (env.metric.clone(), None, inside_points(stats, param, env)?)
        }
    };
    let mut series: Vec<(Vec<String>, SliceSeries)> = Vec::new();
    for p in points {
        let key: Vec<String> = others.iter().map(|o| o.value(&p.params)).collect();
        match series.iter_mut().find(|(k, _)| *k == key) {
            Some((_, s)) => s.points.push(p),
            None => {
                let label: Vec<String> = others.iter().map(|o| o.label(&p.params)).collect();
                series.push((
                    key,
                    SliceSeries {
                        label: label.join(", "),
                        points: vec![p],
                    },
                ));
            }
        }
    }
    let mut series: Vec<SliceSeries> = series.into_iter().map(|(_, s)| s).collect();
    for s in &mut series {
        s.points.sort_by(|a, b| a.x.total_cmp(&b.x));
    }
    let xs = series.iter().flat_map(|s| s.points.iter().map(|p| p.x));
    let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    let cells: Vec<&CellStats> = stats.cells.iter().collect();
    Ok(SliceFigure {
        param,
        metric,
        inside: matches!(opts.y, SliceY::Inside),
        at_s,
        others,
        log_x: is_log(x0, x1),
        title: opts.title.clone(),
        caption: crate::sweep::caption(&cells),
        series,
    })
}

/// A log axis when every value is positive and they span 10× or more.
fn is_log(min: f64, max: f64) -> bool {
    min > 0.0 && max >= 10.0 * min * (1.0 - 1e-9)
}

/// The statistics of `metric` per cell at its last output at or before `at` (default:
/// the last output time every cell with outputs has), and that time.
fn metric_points(
    stats: &SweepStats,
    param: Param,
    metric: &str,
    at: Option<f64>,
) -> Result<(f64, Vec<SlicePoint>), SliceError> {
    let times = |c: &CellStats| -> Vec<f64> {
        c.points
            .iter()
            .filter(|p| p.metrics.contains_key(metric))
            .map(|p| p.t_s)
            .collect()
    };
    let last_common = stats
        .cells
        .iter()
        .filter_map(|c| times(c).into_iter().reduce(f64::max))
        .reduce(f64::min);
    let Some(last_common) = last_common else {
        return Err(SliceError::Nothing(format!(
            "no statistics of {metric} to plot yet (no run has reported an output)"
        )));
    };
    let at = at.unwrap_or(last_common);
    // A time typed by hand (0.3) meets the stored one (0.30000000000000004).
    let limit = at + 1e-9 * at.abs();
    let points: Vec<SlicePoint> = stats
        .cells
        .iter()
        .filter_map(|c| {
            let p = c
                .points
                .iter()
                .filter(|p| p.t_s <= limit)
                .filter_map(|p| p.metrics.get(metric).map(|s| (p, s)))
                .max_by(|a, b| a.0.t_s.total_cmp(&b.0.t_s))?;
            Some(point(
                c,
                param,
                Some(p.0.t_s),
                p.0.n_seeds,
                (p.1.mean, p.1.min, p.1.max),
            ))
        })
        .collect();
    if points.is_empty() {
        let first = stats
            .cells
            .iter()
            .filter_map(|c| times(c).into_iter().reduce(f64::min))
            .reduce(f64::min)
            .unwrap_or(f64::NAN);
        return Err(SliceError::Nothing(format!(
            "no statistics of {metric} at or before t = {} s (the first output is at t = {} s)",
            params::number(at),
            params::number(first)
        )));
    }
    Ok((at, points))
}

/// The fraction of the observations inside per cell with observations compared.
fn inside_points(
    stats: &SweepStats,
    param: Param,
    env: &Envelope,
) -> Result<Vec<SlicePoint>, SliceError> {
    if env.rows.is_empty() {
        return Err(SliceError::Nothing(format!(
            "sweep {} has no observations of {}",
            env.sweep_id, env.metric
        )));
    }
    let points: Vec<SlicePoint> = stats
        .cells
        .iter()
        .filter_map(|c| {
            let f = env
                .by_cell
                .iter()
                .find(|f| f.key.as_deref() == Some(c.cell_id.as_str()) && f.compared > 0)?;
            let share = f.inside as f64 / f.compared as f64;
            let mut p = point(c, param, None, f.compared, (share, share, share));
            p.inside = Some(f.inside);
            Some(p)
        })
        .collect();
    if points.is_empty() {
        return Err(SliceError::Nothing(format!(
            "none of the {} observations of {} lies within a cell's computed output times",
            env.rows.len(),
            env.metric
        )));
    }
    Ok(points)
}

/// The point of cell `c` at its value of `param`.
fn point(
    c: &CellStats,
    param: Param,
    t_s: Option<f64>,
    n: u64,
    (mean, min, max): (f64, f64, f64),
) -> SlicePoint {
    let params = CellParams::from(c);
    SlicePoint {
        cell_id: c.cell_id.clone(),
        params,
        x: param.number(&params).unwrap_or(f64::NAN),
        t_s,
        n,
        mean,
        min,
        max,
        inside: None,
    }
}

/// The figure as an SVG document (720 × 440).
pub fn svg(fig: &SliceFigure) -> Result<String, ToolError> {
    let layout = Layout::of(fig)?;
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (WIDTH, HEIGHT)).into_drawing_area();
        layout.draw(&root, fig, 1.0)?;
    }
    Ok(text)
}

/// The figure as a PNG image `scale` times the SVG's 720 × 440 pixels.
#[cfg(feature = "png")]
pub fn png(fig: &SliceFigure, scale: f64) -> Result<Vec<u8>, ToolError> {
    let layout = Layout::of(fig)?;
    crate::plot::bitmap(scale, |root| layout.draw(root, fig, scale))
}

/// Share of the data's span left free left and right of it on the x axis.
const X_MARGIN: f64 = 0.12;

/// The x axis in u = log₁₀ x (log) or x: ticks at the 1-2-5 steps inside the data's
/// range plus [`X_MARGIN`] (whole decades past ten ticks), the axis ending there; a
/// linear axis widened to whole 1-2-5 steps.
fn x_axis(min: f64, max: f64, log: bool, integer: bool) -> Axis {
    if !log {
        return Axis::with_steps(min, max, false, X_MARGIN, integer);
    }
    let (l0, l1) = (min.log10(), max.log10());
    let pad = X_MARGIN * (l1 - l0);
    let (lo, hi) = (l0 - pad, l1 + pad);
    let (from, to) = (10f64.powf(lo), 10f64.powf(hi));
    let mut ticks = steps_125(from, to);
    if ticks.len() > 10 {
        ticks.retain(|t| (t.log10() - t.log10().round()).abs() < 1e-9);
    }
    let minor = steps_minor(from, to)
        .into_iter()
        .filter(|t| !ticks.iter().any(|m| (m - t).abs() <= 1e-9 * t))
        .map(f64::log10)
        .collect();
    Axis {
        lo,
        hi,
        log: false,
        major: ticks.into_iter().map(f64::log10).collect(),
        minor,
    }
}

/// The axes of a figure, from its points.
struct Layout {
    ax: Axis,
    ay: Axis,
    log_x: bool,
}

impl Layout {
    fn of(fig: &SliceFigure) -> Result<Self, ToolError> {
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for p in fig.points().filter(|p| p.x.is_finite()) {
            (x0, x1) = (x0.min(p.x), x1.max(p.x));
            for y in [p.min, p.mean, p.max].into_iter().filter(|y| y.is_finite()) {
                (y0, y1) = (y0.min(y), y1.max(y));
            }
        }
        if !x0.is_finite() || !y0.is_finite() {
            return Err(ToolError::Io(format!("no point of {} to plot", fig.metric)));
        }
        let log_x = fig.log_x && x0 > 0.0;
        let ax = x_axis(x0, x1, log_x, fig.param == Param::Level);
        let ay = if fig.inside {
            Axis {
                lo: -Y_MARGIN,
                hi: 1.0 + Y_MARGIN,
                log: false,
                major: (0..=5).map(|k| f64::from(k) / 5.0).collect(),
                minor: vec![],
            }
        } else {
            let integer = is_count(&fig.metric);
            let mut ay = Axis::with_steps(
                if integer { y0.min(0.0) } else { y0 },
                y1,
                false,
                Y_MARGIN,
                integer,
            );
            if integer && y0 >= 0.0 {
                ay.start_at_zero();
            }
            ay
        };
        Ok(Layout { ax, ay, log_x })
    }

    fn xu(&self, x: f64) -> f64 {
        if self.log_x { x.log10() } else { x }
    }

    /// A tick label of the x axis: the parameter's value as legends show it (`1e-8`,
    /// `0.5`, `20`).
    fn x_label(&self, u: f64) -> String {
        let x = if self.log_x { 10f64.powf(u) } else { u };
        if !self.log_x && x.abs() < 1e-9 * (self.ax.hi - self.ax.lo) {
            return "0".into();
        }
        params::number(x)
    }

    /// Draws the figure on `root`, every length in pixels times `scale`.
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        fig: &SliceFigure,
        scale: f64,
    ) -> Result<(), ToolError> {
        let err = |e: DrawingAreaErrorKind<DB::ErrorType>| {
            ToolError::Io(format!("drawing the slice figure: {e}"))
        };
        let px = |n: f64| (n * scale).round().max(1.0) as u32;
        let pxi = |n: f64| (n * scale).round() as i32;
        let (ax, ay) = (&self.ax, &self.ay);
        let x_label = |u: &f64| self.x_label(*u);
        let y_label = |v: &f64| {
            if fig.inside {
                params::number((v * 1e6).round() / 1e6)
            } else {
                ay.label(*v)
            }
        };
        root.fill(&WHITE).map_err(err)?;
        let mut builder = ChartBuilder::on(root);
        builder
            .margin_top(px(if fig.title.is_some() { 8.0 } else { 22.0 }))
            .margin_right(px(36.0))
            .margin_left(px(12.0))
            .margin_bottom(px(if fig.caption.is_some() { 24.0 } else { 8.0 }))
            .x_label_area_size(px(48.0))
            .y_label_area_size(px(68.0));
        if let Some(title) = &fig.title {
            builder.caption(title, font(16.0 * scale).style(FontStyle::Bold));
        }
        let mut chart = builder
            .build_cartesian_2d(
                Ticked::new(RangedCoordf64::from(ax.lo..ax.hi), ax),
                Ticked::new(RangedCoordf64::from(ay.lo..ay.hi), ay),
            )
            .map_err(err)?;
        chart
            .configure_mesh()
            .bold_line_style(GRID.stroke_width(px(1.0)))
            .light_line_style(MINOR_GRID.stroke_width(px(1.0)))
            .axis_style(INK.stroke_width(px(1.0)))
            .label_style(font(13.0 * scale).color(&INK))
            .axis_desc_style(font(14.0 * scale).color(&INK))
            .x_desc(fig.x_title())
            .y_desc(fig.y_title())
            .x_label_formatter(&x_label)
            .y_label_formatter(&y_label)
            .draw()
            .map_err(err)?;
        // The legend entries (the points go on the whole picture below, so a point on
        // the frame shows whole).
        let (line, radius, wide) = (px(2.0), px(4.0), pxi(22.0));
        for (k, s) in fig.series.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            chart
                .draw_series(std::iter::empty::<Circle<(f64, f64), u32>>())
                .map_err(err)?
                .label(fig.legend(&s.label))
                .legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + PathElement::new(vec![(0, 0), (wide, 0)], colour.stroke_width(line))
                        + Circle::new((wide / 2, 0), radius, colour.filled())
                });
        }
        // Series side by side at a shared x, a few pixels apart, so bars do not cover
        // each other.
        let n = fig.series.len();
        let dodge = if n > 1 {
            (24.0 / n as f64).clamp(3.0, 6.0)
        } else {
            0.0
        };
        let (bar, cap) = (px(1.5), pxi(4.0));
        // Half the width of the points side by side: the notes go beyond it.
        let edge = pxi(dodge * (n as f64 - 1.0) / 2.0) + cap;
        let frame = chart.plotting_area().get_pixel_range().0;
        for (k, s) in fig.series.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            let dx = pxi(dodge * (k as f64 - (n as f64 - 1.0) / 2.0));
            let at = |x: f64, y: f64| {
                let (a, b) = chart.backend_coord(&(self.xu(x), y));
                (a + dx, b)
            };
            // The notes of every other series to the left of its points, so those of
            // two series with close values do not cover each other; to the other side
            // where the frame is too close.
            let preferred = if k % 2 == 0 { 1 } else { -1 };
            let note = |side: i32| {
                let anchor = if side > 0 { HPos::Left } else { HPos::Right };
                font(11.0 * scale)
                    .color(&INK)
                    .pos(Pos::new(anchor, VPos::Bottom))
            };
            let centres: Vec<(i32, i32)> = s.points.iter().map(|p| at(p.x, p.mean)).collect();
            if centres.len() > 1 {
                root.draw(&PathElement::new(
                    centres.clone(),
                    colour.stroke_width(line),
                ))
                .map_err(err)?;
            }
            for (p, &(cx, cy)) in s.points.iter().zip(&centres) {
                if p.max > p.min {
                    let ((_, top), (_, bottom)) = (at(p.x, p.max), at(p.x, p.min));
                    let style = colour.stroke_width(bar);
                    root.draw(&PathElement::new(vec![(cx, top), (cx, bottom)], style))
                        .map_err(err)?;
                    for y in [top, bottom] {
                        root.draw(&PathElement::new(vec![(cx - cap, y), (cx + cap, y)], style))
                            .map_err(err)?;
                    }
                }
                root.draw(&Circle::new((cx, cy), radius, colour.filled()))
                    .map_err(err)?;
                let text = p.note();
                let (w, _) = root
                    .estimate_text_size(&text, &note(preferred))
                    .map_err(err)?;
                let gap = edge + pxi(7.0);
                let (centre, w) = (cx - dx, w as i32);
                let side = match preferred {
                    -1 if centre - gap - w < frame.start => 1,
                    1 if centre + gap + w > frame.end => -1,
                    s => s,
                };
                root.draw_text(&text, &note(side), (centre + side * gap, cy - pxi(3.0)))
                    .map_err(err)?;
            }
        }
        crate::envelope::finish(root, &mut chart, fig.caption.as_deref(), scale)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use raftsweep_api::Model;
    use raftsweep_api::types::{EnvelopeRow, InsideFraction, Pool, StatsPoint, Summary};

    /// A cell with outputs at `times`, the mean at t being `base + t`, the seeds' min and
    /// max one below and above.
    fn cell(id: &str, eta_lo: f64, sigma: f64, base: f64, times: &[f64]) -> CellStats {
        CellStats {
            cell_id: id.into(),
            identity: format!("i-{id}"),
            model: Model::Nsch,
            level: 3,
            line_tension_scale: 1.0,
            potential_root: 0.5,
            eta_lo_pa_s_m: eta_lo,
            eta_ld_pa_s_m: 3e-9,
            line_tension_pn: sigma,
            seeds_total: 3,
            seeds_succeeded: 3,
            points: times
                .iter()
                .enumerate()
                .map(|(i, &t)| StatsPoint {
                    output_index: i as u32,
                    t_s: t,
                    n_seeds: 3,
                    metrics: [(
                        "domain_count".to_string(),
                        Summary {
                            mean: base + t,
                            min: base + t - 1.0,
                            max: base + t + 1.0,
                            std: Some(1.0),
                        },
                    )]
                    .into(),
                })
                .collect(),
        }
    }

    fn stats(cells: Vec<CellStats>) -> SweepStats {
        SweepStats {
            sweep_id: 4,
            pool: Pool::Sweep,
            metrics: vec!["domain_count".into()],
            cells,
        }
    }

    fn opts(param: Param, at: Option<f64>) -> SliceOptions {
        SliceOptions {
            param,
            y: SliceY::Metric {
                name: "domain_count".into(),
                at,
            },
            title: None,
        }
    }

    const T: [f64; 3] = [0.0, 1.0, 2.0];

    #[test]
    fn one_series_per_combination_of_the_other_varying_parameters_sorted_by_x() {
        // η_lo × σ_γ, listed with the larger η_lo first.
        let s = stats(vec![
            cell("a", 5e-8, 1.4, 10.0, &T),
            cell("b", 1e-8, 1.4, 20.0, &T),
            cell("c", 5e-8, 2.0, 30.0, &T),
            cell("d", 1e-8, 2.0, 40.0, &T),
        ]);
        let f = figure(&s, None, &opts(Param::EtaLo, None)).unwrap();
        assert_eq!(f.others, [Param::Sigma]);
        let series: Vec<(&str, Vec<&str>)> = f
            .series
            .iter()
            .map(|s| {
                (
                    s.label.as_str(),
                    s.points.iter().map(|p| p.cell_id.as_str()).collect(),
                )
            })
            .collect();
        assert_eq!(
            series,
            [
                ("σ_γ = 1.4 pN", vec!["b", "a"]),
                ("σ_γ = 2 pN", vec!["d", "c"])
            ]
        );
        assert_eq!(f.series[0].points[0].x, 1e-8);
        assert_eq!(
            f.caption.as_deref(),
            Some("all cells: nsch, level 3, k = 1, η_ld = 3e-9 Pa·s·m")
        );
        assert_eq!(
            f.legend(&f.series[1].label),
            "σ_γ = 2 pN (mean, bar: min–max across seeds)"
        );
        // Along σ_γ instead: one series per η_lo.
        let f = figure(&s, None, &opts(Param::Sigma, None)).unwrap();
        let labels: Vec<&str> = f.series.iter().map(|s| s.label.as_str()).collect();
        assert_eq!(labels, ["η_lo = 5e-8 Pa·s·m", "η_lo = 1e-8 Pa·s·m"]);
        // Nothing else varies: one series without a label.
        let two = stats(vec![
            cell("a", 1e-8, 1.4, 10.0, &T),
            cell("b", 2e-8, 1.4, 20.0, &T),
        ]);
        let f = figure(&two, None, &opts(Param::EtaLo, None)).unwrap();
        assert_eq!(f.series.len(), 1);
        assert_eq!(f.series[0].label, "");
        assert_eq!(f.legend(""), "mean, bar: min–max across seeds");
    }

    #[test]
    fn the_time_is_the_last_output_every_cell_has_or_the_last_at_or_before_at() {
        // Cell b has reached t = 1 only (a sweep still running).
        let s = stats(vec![
            cell("a", 1e-8, 1.4, 10.0, &T),
            cell("b", 2e-8, 1.4, 20.0, &[0.0, 1.0]),
        ]);
        let f = figure(&s, None, &opts(Param::EtaLo, None)).unwrap();
        assert_eq!(f.at_s, Some(1.0));
        let p: Vec<(Option<f64>, f64, f64, f64, u64)> = f
            .points()
            .map(|p| (p.t_s, p.mean, p.min, p.max, p.n))
            .collect();
        assert_eq!(
            p,
            [
                (Some(1.0), 11.0, 10.0, 12.0, 3),
                (Some(1.0), 21.0, 20.0, 22.0, 3)
            ]
        );
        assert_eq!(f.y_title(), "domain_count at t = 1 s");
        assert_eq!(f.points().next().unwrap().note(), "n = 3");
        // At or before 1.5 s: t = 1 for both; at 5 s, each cell's last output.
        let f = figure(&s, None, &opts(Param::EtaLo, Some(1.5))).unwrap();
        assert!(f.points().all(|p| p.t_s == Some(1.0)));
        let f = figure(&s, None, &opts(Param::EtaLo, Some(5.0))).unwrap();
        let t: Vec<Option<f64>> = f.points().map(|p| p.t_s).collect();
        assert_eq!(t, [Some(2.0), Some(1.0)]);
        assert_eq!(
            f.y_title(),
            "domain_count at the last output at or before t = 5 s"
        );
        // A typed time meets the stored one despite float noise.
        let f = figure(&s, None, &opts(Param::EtaLo, Some(0.1 + 0.9))).unwrap();
        assert!(f.points().all(|p| p.t_s == Some(1.0)));
        // Before the first output: nothing to draw.
        let late = stats(vec![
            cell("a", 1e-8, 1.4, 10.0, &[0.5, 1.0]),
            cell("b", 2e-8, 1.4, 20.0, &[0.5, 1.0]),
        ]);
        let e = figure(&late, None, &opts(Param::EtaLo, Some(0.25))).unwrap_err();
        assert_eq!(
            e.to_string(),
            "no statistics of domain_count at or before t = 0.25 s (the first output is at t = 0.5 s)"
        );
        let empty = stats(vec![
            cell("a", 1e-8, 1.4, 10.0, &[]),
            cell("b", 2e-8, 1.4, 20.0, &[]),
        ]);
        assert!(matches!(
            figure(&empty, None, &opts(Param::EtaLo, None)),
            Err(SliceError::Nothing(_))
        ));
    }

    #[test]
    fn the_x_axis_is_logarithmic_from_ten_times_with_ticks_on_the_data_and_no_empty_decade() {
        let pair = |a: f64, b: f64| {
            let s = stats(vec![
                cell("a", a, 1.4, 10.0, &T),
                cell("b", b, 1.4, 20.0, &T),
            ]);
            figure(&s, None, &opts(Param::EtaLo, None)).unwrap()
        };
        assert!(!pair(1e-8, 5e-8).log_x);
        assert!(pair(1e-8, 1e-7).log_x, "exactly 10×");
        assert!(pair(1e-9, 5e-8).log_x);

        // Three decades: the 1-2-5 steps inside the data's range, the axis ending a
        // margin past 1e-7 (not at 1e-6).
        let f = pair(1e-9, 1e-7);
        let layout = Layout::of(&f).unwrap();
        let labels: Vec<String> = layout.ax.major.iter().map(|u| layout.x_label(*u)).collect();
        assert_eq!(
            labels,
            ["1e-9", "2e-9", "5e-9", "1e-8", "2e-8", "5e-8", "1e-7"]
        );
        assert!(
            layout.ax.lo < -9.0 && layout.ax.lo > -9.3,
            "{}",
            layout.ax.lo
        );
        assert!(
            layout.ax.hi > -7.0 && layout.ax.hi < -6.7,
            "{}",
            layout.ax.hi
        );
        assert_eq!(f.x_title(), "η_lo (Pa·s·m), logarithmic");
        // Six decades: whole decades only.
        let f = pair(1e-12, 1e-6);
        let layout = Layout::of(&f).unwrap();
        let labels: Vec<String> = layout.ax.major.iter().map(|u| layout.x_label(*u)).collect();
        assert_eq!(
            labels,
            ["1e-12", "1e-11", "1e-10", "1e-9", "1e-8", "1e-7", "1e-6"]
        );
        // Linear: round steps beyond the data, labelled without float noise.
        let f = pair(1e-8, 3e-8);
        let layout = Layout::of(&f).unwrap();
        assert!(!layout.ax.log);
        let labels: Vec<String> = layout.ax.major.iter().map(|u| layout.x_label(*u)).collect();
        assert_eq!(
            labels,
            ["5e-9", "1e-8", "1.5e-8", "2e-8", "2.5e-8", "3e-8", "3.5e-8"]
        );
        assert!(layout.ax.lo < 1e-8 && layout.ax.hi > 3e-8);
    }

    #[test]
    fn a_parameter_that_does_not_vary_or_is_not_numeric_is_refused_naming_those_that_vary() {
        let mut ch = cell("c", 1e-8, 2.0, 10.0, &T);
        ch.model = Model::Ch;
        let s = stats(vec![
            cell("a", 1e-8, 1.4, 10.0, &T),
            cell("b", 2e-8, 1.4, 20.0, &T),
            ch,
        ]);
        let e = figure(&s, None, &opts(Param::EtaLd, None)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "eta_ld does not vary in sweep 4 (every cell has 3e-9); the numeric parameters \
             that vary: eta_lo, sigma"
        );
        let e = figure(&s, None, &opts(Param::Model, None)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "model is not numeric; the numeric parameters that vary: eta_lo, sigma"
        );
        let one = stats(vec![cell("a", 1e-8, 1.4, 10.0, &T)]);
        let e = figure(&one, None, &opts(Param::EtaLo, None)).unwrap_err();
        assert!(matches!(e, SliceError::NotVarying { .. }));
        assert!(
            e.to_string()
                .ends_with("no numeric parameter varies between the cells"),
            "{e}"
        );
    }

    fn envelope(by_cell: Vec<(&str, u64, u64)>, rows: usize) -> Envelope {
        let row = EnvelopeRow {
            observation_id: 1,
            t_s: 1.0,
            value: 10.0,
            label: None,
            cell_id: "a".into(),
            n_seeds: 3,
            min: None,
            mean: None,
            max: None,
            inside: None,
        };
        let frac = |key: Option<&str>, compared: u64, inside: u64| InsideFraction {
            key: key.map(String::from),
            compared,
            inside,
            fraction: (compared > 0).then(|| inside as f64 / compared as f64),
        };
        Envelope {
            sweep_id: 4,
            metric: "domain_count".into(),
            interpolation: "step-wise".into(),
            rows: vec![row; rows],
            overall: frac(None, 0, 0),
            by_label: vec![],
            by_cell: by_cell
                .into_iter()
                .map(|(k, c, i)| frac(Some(k), c, i))
                .collect(),
        }
    }

    #[test]
    fn the_fraction_inside_is_one_point_per_cell_with_observations_compared() {
        let s = stats(vec![
            cell("a", 1e-8, 1.4, 10.0, &T),
            cell("b", 2e-8, 1.4, 20.0, &T),
            cell("c", 4e-8, 1.4, 20.0, &T),
        ]);
        let inside = SliceOptions {
            param: Param::EtaLo,
            y: SliceY::Inside,
            title: None,
        };
        let env = envelope(vec![("b", 4, 3), ("a", 2, 1)], 6);
        let f = figure(&s, Some(&env), &inside).unwrap();
        assert!(f.inside && f.at_s.is_none());
        let p: Vec<(&str, f64, String)> = f
            .points()
            .map(|p| (p.cell_id.as_str(), p.mean, p.note()))
            .collect();
        assert_eq!(
            p,
            [("a", 0.5, "1 of 2".into()), ("b", 0.75, "3 of 4".into())]
        );
        assert_eq!(f.y_title(), "fraction of domain_count observations inside");
        let e = figure(&s, Some(&envelope(vec![], 0)), &inside).unwrap_err();
        assert_eq!(e.to_string(), "sweep 4 has no observations of domain_count");
        let e = figure(&s, Some(&envelope(vec![], 2)), &inside).unwrap_err();
        assert!(
            e.to_string().starts_with("none of the 2 observations"),
            "{e}"
        );
    }

    #[test]
    fn the_svg_has_the_ticks_the_legend_a_bar_and_n_per_point() {
        let s = stats(vec![
            cell("a", 1e-8, 1.4, 10.0, &T),
            cell("b", 2e-8, 1.4, 20.0, &T),
            cell("c", 1e-8, 2.0, 30.0, &T),
            cell("d", 2e-8, 2.0, 40.0, &T),
        ]);
        let mut o = opts(Param::EtaLo, Some(1.0));
        o.title = Some("Coarsening against η_lo".into());
        let text = svg(&figure(&s, None, &o).unwrap()).unwrap();
        let flat = text.replace('\n', "");
        for label in [
            ">1e-8<",
            ">2e-8<",
            "σ_γ = 1.4 pN (mean, bar: min–max across seeds)",
            "σ_γ = 2 pN (mean",
            ">n = 3<",
            "domain_count at t = 1 s",
            "η_lo (Pa·s·m)",
            "all cells: nsch, level 3, k = 1, η_ld = 3e-9 Pa·s·m",
            "Coarsening against η_lo",
        ] {
            assert!(flat.contains(label), "missing {label}");
        }
        assert_eq!(flat.matches(">n = 3<").count(), 4);
    }

    #[cfg(feature = "png")]
    #[test]
    fn the_png_is_the_slice_at_its_scale() {
        let s = stats(vec![
            cell("a", 1e-9, 1.4, 10.0, &T),
            cell("b", 1e-8, 1.4, 14.0, &T),
            cell("c", 1e-7, 1.4, 20.0, &T),
            cell("d", 1e-9, 2.0, 11.0, &T),
            cell("e", 1e-8, 2.0, 16.0, &T),
            cell("f", 1e-7, 2.0, 17.0, &T),
        ]);
        let bytes = png(&figure(&s, None, &opts(Param::EtaLo, None)).unwrap(), 1.5).unwrap();
        // To look at it: RAFTSWEEP_SLICE_PNG=slice.png cargo test -p raftsweep-viz --features api,png
        if let Ok(path) = std::env::var("RAFTSWEEP_SLICE_PNG") {
            std::fs::write(path, &bytes).unwrap();
        }
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let reader = decoder.read_info().unwrap();
        let info = reader.info();
        assert_eq!((info.width, info.height), (1080, 660));
    }
}
