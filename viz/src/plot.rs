//! `raftsweep-sim plot`: an SVG (or PNG) line chart of one column of `timeseries.csv` against
//! another, one line per file, for the README and for comparing runs.
//!
//! SVG first because the chart is mostly text and thin lines: it stays sharp at any
//! zoom and diffs as text. A `.png` name gets the same chart drawn on plotters' bitmap
//! backend (feature `png`), for places that take no SVG. This module chooses the
//! colours and the ticks: round 1-2-5 steps with the range widened to whole steps,
//! whole decades labelled 10ⁿ on a log axis. The ticks stay here because plotters
//! places its own inside the data range without widening it, and labels decades in
//! decimals (0.001). The chart has a white background so it reads on dark pages too.
//!
//! A file that holds several series (a sweep's `timeseries.csv` with many `run_id`s, a
//! `stats.csv` with many `cell_id`s) is refused unless `--group-by` names the column
//! that tells them apart: one line through all of them would jump from the last time
//! back to t = 0. Count columns get whole-number ticks.

use crate::ToolError;
use plotters::coord::Shift;
use plotters::coord::combinators::LogCoord;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// What to plot.
#[derive(Clone, Debug)]
pub struct PlotOptions {
    pub x: String,
    pub y: String,
    pub log_x: bool,
    pub log_y: bool,
    pub title: Option<String>,
    /// One line per value of this column (`run_id`, `cell_id`).
    pub group_by: Option<String>,
    /// Pixels per SVG pixel when the chart is written as PNG (2: 1440 × 880).
    pub png_scale: f64,
}

impl Default for PlotOptions {
    fn default() -> Self {
        Self {
            x: "t_s".into(),
            y: "domain_count".into(),
            log_x: false,
            log_y: false,
            title: None,
            group_by: None,
            png_scale: 2.0,
        }
    }
}

/// Columns whose values are counts (and the statistics of counts, `domain_count_max`):
/// their axis gets whole-number ticks.
const COUNT_COLUMNS: [&str; 8] = [
    "step",
    "rejected_steps",
    "domains_lo",
    "domains_ld",
    "domain_count",
    "krylov_iters",
    "stokes_solves",
    "stokes_iters",
];

/// The column a statistic is of: `domain_count_mean` → `domain_count`.
fn base_column(name: &str) -> &str {
    ["_mean", "_min", "_max", "_std"]
        .iter()
        .find_map(|s| name.strip_suffix(s))
        .unwrap_or(name)
}

pub(crate) fn is_count(name: &str) -> bool {
    COUNT_COLUMNS.contains(&base_column(name))
}

/// An axis title with the unit of the column: `t_s` → `t (s)`.
pub fn axis_title(name: &str) -> String {
    let unit = match base_column(name) {
        "t_s" | "dt_s" | "wall_s" => Some("s"),
        "perimeter_R" | "isoline_length_R" => Some("R"),
        "max_speed_um_s" => Some("µm/s"),
        "eta_lo_pa_s_m" | "eta_ld_pa_s_m" => Some("Pa·s·m"),
        "line_tension_pn" => Some("pN"),
        _ => None,
    };
    let stem = match name {
        "t_s" => "t",
        "dt_s" => "Δt",
        _ => name,
    };
    match unit {
        Some(u) => format!("{stem} ({u})"),
        None => stem.to_string(),
    }
}

/// Columns that tell series apart in the service's CSV files.
const SERIES_KEYS: [&str; 2] = ["run_id", "cell_id"];

/// What [`read_series`] found: the lines, and the rows a log axis left out.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Read {
    /// `(group value, points)`; one entry with an empty group without `--group-by`.
    pub groups: Vec<(String, Vec<(f64, f64)>)>,
    pub skipped_nonpositive: usize,
}

/// One line of the chart.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

pub(crate) const WIDTH: u32 = 720;
pub(crate) const HEIGHT: u32 = 440;
const FONT: &str = "sans-serif";
/// A font of `px` pixels: plotters' SVG backend writes `font-size` as the requested
/// size divided by 1.24 (its em-to-line-height factor). With the `png` feature every
/// backend measures text with the embedded font, so it is registered first.
pub(crate) fn font(px: f64) -> FontDesc<'static> {
    #[cfg(feature = "png")]
    register_png_font();
    (FONT, 1.24 * px).into_font()
}
/// DejaVu Sans (Bitstream Vera licence, `assets/fonts/LICENSE`): the PNG figures'
/// text. Embedded so a figure looks the same on a machine without fonts; it covers the
/// Greek letters, super- and subscripts and symbols of the axis titles and legends.
#[cfg(feature = "png")]
pub(crate) const PNG_FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

/// Registers [`PNG_FONT`] as plotters' `sans-serif` (bold falls back to it), once. The
/// font is embedded and parses (tested), so a failure here would surface as plotters'
/// "font unavailable" when drawing.
#[cfg(feature = "png")]
pub(crate) fn register_png_font() {
    static REGISTERED: std::sync::Once = std::sync::Once::new();
    REGISTERED.call_once(|| {
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, PNG_FONT);
    });
}

/// Encodes an 8-bit RGB buffer (plotters' bitmap layout) as PNG.
#[cfg(feature = "png")]
pub(crate) fn encode_png(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>, ToolError> {
    let io = |e: png::EncodingError| ToolError::Io(format!("encoding the PNG: {e}"));
    let mut buf = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut buf, width, height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header().map_err(io)?;
        writer.write_image_data(rgb).map_err(io)?;
        writer.finish().map_err(io)?;
    }
    Ok(buf)
}
/// Colour-blind-safe line colours (Okabe–Ito), cycled.
pub(crate) const COLOURS: [RGBColor; 7] = [
    RGBColor(0x00, 0x72, 0xb2),
    RGBColor(0xd5, 0x5e, 0x00),
    RGBColor(0x00, 0x9e, 0x73),
    RGBColor(0xcc, 0x79, 0xa7),
    RGBColor(0xe6, 0x9f, 0x00),
    RGBColor(0x56, 0xb4, 0xe9),
    RGBColor(0x00, 0x00, 0x00),
];
pub(crate) const INK: RGBColor = RGBColor(0x33, 0x33, 0x33);
pub(crate) const GRID: RGBColor = RGBColor(0xe5, 0xe5, 0xe5);
pub(crate) const MINOR_GRID: RGBColor = RGBColor(0xf2, 0xf2, 0xf2);
/// Share of the data's span left free above and below it on the y axis.
pub(crate) const Y_MARGIN: f64 = 0.05;
/// Series with at most this many points also get a marker per point: a coarse output
/// schedule (one row per decade) otherwise hides where the samples are.
const MARKERS_UP_TO: usize = 60;

/// Reads columns `x` and `y` of a CSV file with a header row, one line per value of
/// `opts.group_by` when given. Rows where either cell is not a finite number are skipped,
/// and so are rows with x ≤ 0 (y ≤ 0) on a log axis (counted in
/// [`Read::skipped_nonpositive`]). Without `group_by`, a file whose `run_id` or
/// `cell_id` column holds several values, or whose x goes backwards, is a usage error.
pub fn read_series(path: &Path, opts: &PlotOptions) -> Result<Read, ToolError> {
    let io = |e: &dyn std::fmt::Display| ToolError::Io(format!("{}: {e}", path.display()));
    let file = std::fs::File::open(path)
        .map_err(|e| ToolError::Io(format!("reading {}: {e}", path.display())))?;
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(std::io::BufReader::new(file));
    let headers = reader.headers().map_err(|e| io(&e))?.clone();
    let column = |name: &str| {
        headers.iter().position(|h| h == name).ok_or_else(|| {
            let available: Vec<&str> = headers.iter().collect();
            ToolError::Usage(format!(
                "{} has no column '{name}'; available: {}",
                path.display(),
                available.join(", ")
            ))
        })
    };
    let (ix, iy) = (column(&opts.x)?, column(&opts.y)?);
    let group = opts.group_by.as_deref().map(column).transpose()?;
    let keys: Vec<(usize, &str)> = SERIES_KEYS
        .iter()
        .filter_map(|k| headers.iter().position(|h| h == *k).map(|i| (i, *k)))
        .collect();
    let mut out = Read::default();
    let mut first_key: Vec<Option<String>> = vec![None; keys.len()];
    let mut last_x: Option<(f64, u64)> = None;
    for record in reader.records() {
        let record = record.map_err(|e| io(&e))?;
        let line = record.position().map_or(0, |p| p.line());
        if group.is_none() {
            for (k, &(i, name)) in keys.iter().enumerate() {
                let v = record.get(i).unwrap_or_default();
                match &first_key[k] {
                    None => first_key[k] = Some(v.to_string()),
                    Some(first) if first != v => {
                        return Err(ToolError::Usage(format!(
                            "{} holds several series ({name} {first} and {v}, line {line}); \
                             add --group-by {name} for one line each",
                            path.display()
                        )));
                    }
                    Some(_) => {}
                }
            }
        }
        let cell = |i: usize| {
            record
                .get(i)
                .and_then(|s| s.parse::<f64>().ok())
                .filter(|v| v.is_finite())
        };
        let (Some(x), Some(y)) = (cell(ix), cell(iy)) else {
            continue;
        };
        if group.is_none() {
            if let Some((px, pline)) = last_x
                && x < px
            {
                return Err(ToolError::Usage(format!(
                    "{}: {} goes backwards ({px} on line {pline}, {x} on line {line}), so the \
                     file holds several series; add --group-by COLUMN for one line each",
                    path.display(),
                    opts.x
                )));
            }
            last_x = Some((x, line));
        }
        if (opts.log_x && x <= 0.0) || (opts.log_y && y <= 0.0) {
            out.skipped_nonpositive += 1;
            continue;
        }
        let key = group
            .and_then(|g| record.get(g))
            .unwrap_or_default()
            .to_string();
        match out.groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, points)) => {
                // One group, several series (a cell's seeds): drawn as one line it would
                // zig-zag between them.
                if let (Some(g), Some(&(px, _))) = (opts.group_by.as_deref(), points.last())
                    && x < px
                {
                    return Err(ToolError::Usage(format!(
                        "{}: {} goes backwards within {g} {key} (line {line}), so that group \
                         holds several series; group by a column that tells them apart \
                         (run_id)",
                        path.display(),
                        opts.x
                    )));
                }
                points.push((x, y));
            }
            None => out.groups.push((key, vec![(x, y)])),
        }
    }
    if out.groups.is_empty() {
        out.groups.push((String::new(), Vec::new()));
    }
    Ok(out)
}

/// Legend labels: the file stems, or `parent/stem` where stems collide (every run
/// directory holds a `timeseries.csv`).
pub fn labels(paths: &[PathBuf]) -> Vec<String> {
    let stem = |p: &Path| {
        p.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| p.display().to_string())
    };
    let stems: Vec<String> = paths.iter().map(|p| stem(p)).collect();
    paths
        .iter()
        .zip(&stems)
        .map(|(p, s)| {
            if stems.iter().filter(|t| *t == s).count() > 1 {
                let parent = p
                    .parent()
                    .and_then(|d| d.file_name())
                    .map(|d| d.to_string_lossy().into_owned());
                match parent {
                    Some(d) => format!("{d}/{s}"),
                    None => s.clone(),
                }
            } else {
                s.clone()
            }
        })
        .collect()
}

/// An axis's range and ticks.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Axis {
    pub(crate) lo: f64,
    pub(crate) hi: f64,
    pub(crate) log: bool,
    /// Labelled ticks with grid lines.
    pub(crate) major: Vec<f64>,
    /// Grid lines without labels (2, …, 9 × 10^k on a log axis).
    pub(crate) minor: Vec<f64>,
}

impl Axis {
    /// Counts start at 0: no margin (and no ticks) below it.
    pub(crate) fn start_at_zero(&mut self) {
        self.lo = self.lo.max(0.0);
        self.major.retain(|v| *v >= 0.0);
        self.minor.retain(|v| *v >= 0.0);
    }
}

/// 1, 2 or 5 × 10^k nearest above `x`.
fn nice_step(x: f64) -> f64 {
    let e = x.log10().floor();
    let f = x / 10f64.powf(e);
    let m = if f <= 1.0 {
        1.0
    } else if f <= 2.0 {
        2.0
    } else if f <= 5.0 {
        5.0
    } else {
        10.0
    };
    m * 10f64.powf(e)
}

impl Axis {
    /// Ticks for data in [min, max]: on a log axis whole decades (at most 8 labelled,
    /// the rest minor); otherwise the range widened by `margin` × the span at each end,
    /// then to whole 1-2-5 steps, about five of them. The y axis takes a margin so that
    /// a line along its extreme value stays off the frame; the x axis none, so a run
    /// starting at t = 0 starts at the frame. A log axis takes none either: a margin
    /// there would add a whole decade. Steps are whole numbers when `integer` (a count
    /// axis), so a count never gets a tick at 6.5.
    pub(crate) fn with_steps(min: f64, max: f64, log: bool, margin: f64, integer: bool) -> Self {
        if log {
            // The tolerance keeps 10^k itself from opening a decade of its own.
            let e0 = (min.log10() + 1e-9).floor() as i32;
            let e1 = ((max.log10() - 1e-9).ceil() as i32).max(e0 + 1);
            let decades = (e1 - e0) as usize;
            let stride = decades.div_ceil(8).max(1);
            let labelled = |e: &i32| (e - e0) as usize % stride == 0;
            let major = (e0..=e1).filter(labelled).map(|e| 10f64.powi(e)).collect();
            let minor = if decades <= 8 {
                (e0..e1)
                    .flat_map(|e| (2..10).map(move |m| f64::from(m) * 10f64.powi(e)))
                    .collect()
            } else {
                (e0..e1)
                    .filter(|e| !labelled(e))
                    .map(|e| 10f64.powi(e))
                    .collect()
            };
            return Self {
                lo: 10f64.powi(e0),
                hi: 10f64.powi(e1),
                log,
                major,
                minor,
            };
        }
        let (min, max) = if max > min {
            let pad = margin * (max - min);
            (min - pad, max + pad)
        } else {
            let pad = if min == 0.0 { 1.0 } else { 0.1 * min.abs() };
            (min - pad, max + pad)
        };
        let step = nice_step((max - min) / 5.0);
        let step = if integer { step.max(1.0) } else { step };
        // The tolerance keeps a minimum or maximum on a tick from opening a step of its own.
        let k0 = (min / step + 1e-9).floor() as i64;
        let k1 = (max / step - 1e-9).ceil() as i64;
        Self {
            lo: k0 as f64 * step,
            hi: k1 as f64 * step,
            log,
            major: (k0..=k1).map(|k| k as f64 * step).collect(),
            minor: vec![],
        }
    }

    /// The label of tick `v`: 10 with a superscript exponent on a log axis, otherwise
    /// as many decimals as the step needs, with a true minus sign.
    pub(crate) fn label(&self, v: f64) -> String {
        if self.log {
            let e = v.log10().round() as i32;
            return format!("10{}", superscript(e));
        }
        let step = if self.major.len() > 1 {
            self.major[1] - self.major[0]
        } else {
            1.0
        };
        let decimals = (-(step.log10() + 1e-9).floor()).max(0.0) as usize;
        if v.abs() >= 1e6 || decimals > 6 {
            return format!("{v:e}");
        }
        let s = format!("{v:.decimals$}");
        if s.trim_start_matches('-')
            .chars()
            .all(|c| c == '0' || c == '.')
        {
            "0".to_string()
        } else {
            s.replace('-', "−")
        }
    }
}

/// An integer in Unicode superscript digits, e.g. −3 → "⁻³".
pub(crate) fn superscript(e: i32) -> String {
    const DIGITS: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    let digits = e.unsigned_abs().to_string();
    let mut s = String::from(if e < 0 { "⁻" } else { "" });
    s.extend(digits.bytes().map(|b| DIGITS[usize::from(b - b'0')]));
    s
}

/// The axes of the chart of `series`. Fails when no series has a point to draw.
fn axes(series: &[Series], opts: &PlotOptions) -> Result<(Axis, Axis), ToolError> {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in series.iter().flat_map(|s| s.points.iter()) {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if !x0.is_finite() {
        let log = if opts.log_x || opts.log_y {
            " (a log axis skips values ≤ 0)"
        } else {
            ""
        };
        return Err(ToolError::Io(format!(
            "no rows with numeric {} and {} to plot{log}",
            opts.x, opts.y
        )));
    }
    let ax = Axis::with_steps(x0, x1, opts.log_x, 0.0, is_count(&opts.x));
    let mut ay = Axis::with_steps(y0, y1, opts.log_y, Y_MARGIN, is_count(&opts.y));
    if is_count(&opts.y) && !opts.log_y && y0 >= 0.0 {
        ay.start_at_zero();
    }
    Ok((ax, ay))
}

/// The chart as an SVG document. Fails when no series has a point to draw.
pub fn svg(series: &[Series], opts: &PlotOptions) -> Result<String, ToolError> {
    let (ax, ay) = axes(series, opts)?;
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (WIDTH, HEIGHT)).into_drawing_area();
        Chart {
            series,
            opts,
            ax: &ax,
            ay: &ay,
            scale: 1.0,
        }
        .draw_on(&root)?;
    }
    Ok(text)
}

/// The same chart as a PNG image `scale` times the SVG's 720 × 440 pixels, text in the
/// embedded DejaVu Sans.
#[cfg(feature = "png")]
pub fn png(series: &[Series], opts: &PlotOptions, scale: f64) -> Result<Vec<u8>, ToolError> {
    let (ax, ay) = axes(series, opts)?;
    bitmap(scale, |root| {
        Chart {
            series,
            opts,
            ax: &ax,
            ay: &ay,
            scale,
        }
        .draw_on(root)
    })
}

/// A figure drawn by `draw` on plotters' bitmap backend at `scale` times
/// [`WIDTH`] × [`HEIGHT`], encoded as PNG; `scale` must lie in [0.5, 8].
#[cfg(feature = "png")]
pub(crate) fn bitmap(
    scale: f64,
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), ToolError>,
) -> Result<Vec<u8>, ToolError> {
    if !(scale.is_finite() && (0.5..=8.0).contains(&scale)) {
        return Err(ToolError::Usage(format!(
            "the PNG scale must lie in [0.5, 8], got {scale}"
        )));
    }
    let (w, h) = (
        (f64::from(WIDTH) * scale).round() as u32,
        (f64::from(HEIGHT) * scale).round() as u32,
    );
    let mut rgb = vec![0u8; 3 * w as usize * h as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        draw(&root)?;
    }
    encode_png(&rgb, w, h)
}

/// A plotters coordinate (linear or logarithmic) with the ticks of an [`Axis`]: major
/// ticks are labelled and get grid lines, minor ones only light grid lines. (plotters'
/// own `WithKeyPoints` does the same but drops the label formatting of a linear f64
/// axis.)
pub(crate) struct Ticked<R> {
    inner: R,
    major: Vec<f64>,
    minor: Vec<f64>,
}

impl<R> Ticked<R> {
    pub(crate) fn new(inner: R, axis: &Axis) -> Self {
        Self {
            inner,
            major: axis.major.clone(),
            minor: axis.minor.clone(),
        }
    }
}

impl<R: Ranged<ValueType = f64>> Ranged for Ticked<R> {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(value, limit)
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            self.minor.clone()
        } else {
            self.major.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.inner.range()
    }
}

/// Everything the drawing needs besides the coordinate system.
struct Chart<'a> {
    series: &'a [Series],
    opts: &'a PlotOptions,
    ax: &'a Axis,
    ay: &'a Axis,
    /// Every length in pixels is multiplied by this (1 for the SVG).
    scale: f64,
}

impl Chart<'_> {
    /// Draws the chart on `root` in the coordinate types of its axes: each is linear or
    /// logarithmic, four types, one drawing routine.
    fn draw_on<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), ToolError> {
        let linear = |a: &Axis| Ticked::new(RangedCoordf64::from(a.lo..a.hi), a);
        let log = |a: &Axis| Ticked::new(LogCoord::from((a.lo..a.hi).log_scale()), a);
        let (ax, ay) = (self.ax, self.ay);
        let drawn = match (ax.log, ay.log) {
            (false, false) => self.draw(root, linear(ax), linear(ay)),
            (true, false) => self.draw(root, log(ax), linear(ay)),
            (false, true) => self.draw(root, linear(ax), log(ay)),
            (true, true) => self.draw(root, log(ax), log(ay)),
        };
        drawn.map_err(|e| ToolError::Io(format!("drawing the chart: {e}")))
    }

    fn draw<DB: DrawingBackend, X, Y>(
        &self,
        root: &DrawingArea<DB, Shift>,
        x: X,
        y: Y,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
    where
        X: Ranged<ValueType = f64, FormatOption = DefaultFormatting>,
        Y: Ranged<ValueType = f64, FormatOption = DefaultFormatting>,
    {
        let scale = self.scale;
        let px = |n: u32| (f64::from(n) * scale).round().max(1.0) as u32;
        let pxi = |n: i32| (f64::from(n) * scale).round() as i32;
        root.fill(&WHITE)?;
        let mut builder = ChartBuilder::on(root);
        builder
            .margin_top(px(if self.opts.title.is_some() { 8 } else { 22 }))
            .margin_right(px(36))
            .margin_left(px(12))
            .margin_bottom(px(8))
            .x_label_area_size(px(48))
            .y_label_area_size(px(68));
        if let Some(title) = &self.opts.title {
            builder.caption(title, font(16.0 * scale).style(FontStyle::Bold));
        }
        let mut chart = builder.build_cartesian_2d(x, y)?;
        let x_label = |v: &f64| self.ax.label(*v);
        let y_label = |v: &f64| self.ay.label(*v);
        chart
            .configure_mesh()
            .bold_line_style(GRID.stroke_width(px(1)))
            .light_line_style(MINOR_GRID.stroke_width(px(1)))
            .axis_style(INK.stroke_width(px(1)))
            .label_style(font(13.0 * scale).color(&INK))
            .axis_desc_style(font(14.0 * scale).color(&INK))
            .x_desc(axis_title(&self.opts.x))
            .y_desc(axis_title(&self.opts.y))
            .x_label_formatter(&x_label)
            .y_label_formatter(&y_label)
            .draw()?;
        let (width, radius, sample) = (px(2), px(3), pxi(22));
        for (k, series) in self.series.iter().enumerate() {
            if series.points.is_empty() {
                continue;
            }
            let colour = COLOURS[k % COLOURS.len()];
            let line = chart.draw_series(LineSeries::new(
                series.points.iter().copied(),
                colour.stroke_width(width),
            ))?;
            line.label(series.label.as_str()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + sample, y)], colour.stroke_width(width))
            });
            // Markers go on the whole picture, not the clipped plotting area, so a
            // point on the frame shows whole.
            if series.points.len() <= MARKERS_UP_TO {
                for p in &series.points {
                    root.draw(&Circle::new(
                        chart.backend_coord(p),
                        radius,
                        colour.filled(),
                    ))?;
                }
            }
        }
        // A legend when there is more than one line to tell apart.
        if self.series.len() > 1 {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .margin(px(10))
                .legend_area_size(px(30))
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(0xcc, 0xcc, 0xcc).stroke_width(px(1)))
                .label_font(font(13.0 * scale).color(&INK))
                .draw()?;
        }
        root.present()
    }
}

/// The formats `raftsweep-sim plot` writes, by the extension of `--out` (any case).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Format {
    Svg,
    #[cfg(feature = "png")]
    Png,
}

impl Format {
    /// `.svg` or `.png`; anything else is a usage error naming `--out`. (A build
    /// without the `png` feature refuses `.png` too.)
    pub fn of(out: &Path) -> Result<Self, ToolError> {
        let ext = out
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("svg") => Ok(Self::Svg),
            #[cfg(feature = "png")]
            Some("png") => Ok(Self::Png),
            #[cfg(not(feature = "png"))]
            Some("png") => Err(ToolError::Usage(format!(
                "--out {}: this build writes SVG only (raftsweep-viz without the png feature)",
                out.display()
            ))),
            _ => Err(ToolError::Usage(format!(
                "--out {}: name the chart *.svg or *.png",
                out.display()
            ))),
        }
    }
}

/// `raftsweep-sim plot`: reads every file, writes the chart (SVG or PNG by the name of
/// `out`), and says what it left out (files that contribute no line, rows a log axis
/// cannot show).
pub fn cli(files: &[PathBuf], out: &Path, opts: &PlotOptions) -> Result<(), ToolError> {
    let format = Format::of(out)?;
    #[cfg(feature = "png")]
    let scale = opts.png_scale;
    #[cfg(feature = "png")]
    if format == Format::Png && !(scale.is_finite() && (0.5..=8.0).contains(&scale)) {
        return Err(ToolError::Usage(format!(
            "--scale {scale}: the PNG scale must lie in [0.5, 8]"
        )));
    }
    let mut series = Vec::new();
    let mut skipped = 0;
    for (path, label) in files.iter().zip(labels(files)) {
        let read = read_series(path, opts)?;
        skipped += read.skipped_nonpositive;
        if read.groups.iter().all(|(_, p)| p.is_empty()) {
            eprintln!(
                "note: {}: no rows with numeric {} and {}{}",
                path.display(),
                opts.x,
                opts.y,
                if opts.log_x || opts.log_y {
                    " (a log axis skips values ≤ 0)"
                } else {
                    ""
                }
            );
        }
        let grouped = opts.group_by.as_deref();
        for (key, points) in read.groups {
            let label = match grouped {
                Some(col) if files.len() > 1 => format!("{label} {col} {key}"),
                Some(col) => format!("{col} {key}"),
                None => label.clone(),
            };
            series.push(Series { label, points });
        }
    }
    if skipped > 0 {
        eprintln!(
            "note: the log axis leaves out {skipped} row{} with a value ≤ 0 (t = 0 among them)",
            if skipped == 1 { "" } else { "s" }
        );
    }
    let bytes = match format {
        Format::Svg => svg(&series, opts)?.into_bytes(),
        #[cfg(feature = "png")]
        Format::Png => png(&series, opts, scale)?,
    };
    std::fs::write(out, bytes)
        .map_err(|e| ToolError::Io(format!("writing {}: {e}", out.display())))?;
    let rows: usize = series.iter().map(|s| s.points.len()).sum();
    eprintln!(
        "wrote {} ({} line{}, {rows} points)",
        out.display(),
        series.len(),
        if series.len() == 1 { "" } else { "s" }
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Vertex counts of the first `n` data lines: plotters draws a line series as one
    /// `<polyline>` with a stroke width of 2 (axes and ticks are 1 wide), in series
    /// order and before the legend's two-point samples.
    fn data_polylines(svg: &str, n: usize) -> Vec<usize> {
        svg.split("<polyline")
            .skip(1)
            .filter(|l| l.contains("stroke-width=\"2\""))
            .take(n)
            .map(|l| {
                let pts = l
                    .split("points=\"")
                    .nth(1)
                    .unwrap()
                    .split('"')
                    .next()
                    .unwrap();
                pts.split_whitespace().filter(|p| p.contains(',')).count()
            })
            .collect()
    }

    fn write_csv(dir: &Path, name: &str, rows: &[(f64, u32)]) -> PathBuf {
        let mut text = String::from("t_s,dt_s,domain_count\n");
        for (t, n) in rows {
            text.push_str(&format!("{t},0.001,{n}\n"));
        }
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn one_polyline_vertex_per_valid_row_and_log_x_skips_t_zero() {
        let dir = tempfile::tempdir().unwrap();
        let rows = [
            (0.0, 40),
            (0.001, 38),
            (0.01, 30),
            (0.1, 21),
            (1.0, 12),
            (10.0, 7),
        ];
        let a = write_csv(dir.path(), "a.csv", &rows);
        // A second file with an unparsable cell: that row is skipped.
        let b = dir.path().join("b & c.csv");
        std::fs::write(&b, "t_s,domain_count\n0,10\n0.5,\n1,8\n2,5\n").unwrap();
        let out = dir.path().join("curve.svg");
        let mut opts = PlotOptions {
            title: Some("Coarsening <1:1:15>".into()),
            ..Default::default()
        };
        cli(&[a.clone(), b.clone()], &out, &opts).unwrap();
        let text = std::fs::read_to_string(&out).unwrap();
        assert!(text.starts_with("<svg"), "{}", &text[..100]);
        assert_eq!(data_polylines(&text, 2), vec![6, 3]);
        assert!(text.contains("Coarsening &lt;1:1:15&gt;"));
        assert!(text.contains(">\na\n</text>"), "legend entry a");
        assert!(text.contains("b &amp; c"));
        assert!(text.contains("t (s)") && text.contains("domain_count"));

        opts.log_x = true;
        cli(&[a, b], &out, &opts).unwrap();
        let text = std::fs::read_to_string(&out).unwrap();
        assert_eq!(data_polylines(&text, 2), vec![5, 2]);
        // Decade ticks 10^-3 … 10^1 with superscript exponents.
        for label in ["10⁻³", "10⁻²", "10⁻¹", "10⁰", "10¹"] {
            assert!(text.contains(label), "missing decade {label}");
        }
    }

    #[test]
    fn a_single_file_has_no_legend_and_linear_ticks_are_round_numbers() {
        let dir = tempfile::tempdir().unwrap();
        let a = write_csv(
            dir.path(),
            "timeseries.csv",
            &[(0.0, 3), (5.0, 17), (10.0, 9)],
        );
        let series = vec![Series {
            label: "timeseries".into(),
            points: read_series(&a, &PlotOptions::default()).unwrap().groups[0]
                .1
                .clone(),
        }];
        let text = svg(&series, &PlotOptions::default()).unwrap();
        assert_eq!(data_polylines(&text, 2), vec![3]);
        assert!(!text.contains("timeseries"));
        let axis = Axis::with_steps(3.0, 17.0, false, Y_MARGIN, false);
        assert_eq!((axis.lo, axis.hi), (0.0, 20.0));
        assert_eq!(axis.major, [0.0, 5.0, 10.0, 15.0, 20.0]);
        for tick in [">0<", ">5<", ">10<", ">20<"] {
            assert!(text.replace('\n', "").contains(tick), "missing tick {tick}");
        }
    }

    #[cfg(feature = "png")]
    #[test]
    fn a_png_name_gets_the_same_chart_as_a_bitmap_at_its_scale() {
        let dir = tempfile::tempdir().unwrap();
        let a = write_csv(dir.path(), "a.csv", &[(0.0, 40), (1.0, 12), (10.0, 7)]);
        let b = write_csv(dir.path(), "b.csv", &[(0.0, 30), (1.0, 20), (10.0, 9)]);
        let out = dir.path().join("chart.PNG");
        let opts = PlotOptions {
            png_scale: 1.5,
            ..Default::default()
        };
        assert_eq!(Format::of(&out).unwrap(), Format::Png);
        cli(&[a.clone(), b], &out, &opts).unwrap();
        let bytes = std::fs::read(&out).unwrap();
        let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
            .read_info()
            .unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (1080, 660));
        let px: Vec<&[u8]> = buf[..info.buffer_size()].chunks(3).collect();
        // White background, dark text and axes, the first two line colours.
        let count = |c: [u8; 3]| px.iter().filter(|p| **p == c).count();
        assert!(count([255, 255, 255]) > px.len() / 2);
        assert!(px.iter().filter(|p| p.iter().all(|&c| c < 0x60)).count() > 1_000);
        assert!(count([0x00, 0x72, 0xb2]) > 200 && count([0xd5, 0x5e, 0x00]) > 200);
        let bad = PlotOptions {
            png_scale: 100.0,
            ..Default::default()
        };
        match cli(&[a], &out, &bad) {
            Err(ToolError::Usage(m)) => assert!(m.contains("--scale 100"), "{m}"),
            other => panic!("{other:?}"),
        }
    }

    #[cfg(feature = "png")]
    #[test]
    fn the_embedded_font_parses() {
        assert!(plotters::style::register_font("embedded", FontStyle::Normal, PNG_FONT).is_ok());
    }

    #[test]
    fn tick_labels_are_round_signed_and_superscripted() {
        let axis = Axis::with_steps(-0.3, 0.25, false, 0.0, false);
        let labels: Vec<String> = axis.major.iter().map(|&v| axis.label(v)).collect();
        assert_eq!(labels, ["−0.4", "−0.2", "0", "0.2", "0.4"]);
        let axis = Axis::with_steps(2e-4, 3e3, true, 0.0, false);
        assert_eq!((axis.lo, axis.hi), (1e-4, 1e4));
        assert_eq!(axis.major.len(), 9);
        assert_eq!(axis.minor.len(), 8 * 8);
        assert_eq!(axis.label(1e-4), "10⁻⁴");
        assert_eq!(axis.label(1e3), "10³");
        // Over 18 decades every third is labelled and the others are minor.
        let axis = Axis::with_steps(1e-9, 1e9, true, 0.0, false);
        assert_eq!((axis.major.len(), axis.minor.len()), (7, 12));
    }

    #[test]
    fn the_y_margin_keeps_extreme_values_off_the_frame_and_x_starts_at_the_data() {
        let y = Axis::with_steps(7.0, 9.0, false, Y_MARGIN, false);
        assert_eq!((y.lo, y.hi), (6.5, 9.5));
        let x = Axis::with_steps(0.0, 5.0, false, 0.0, false);
        assert_eq!((x.lo, x.hi), (0.0, 5.0));
        // A log axis spans the data's decades, no more.
        let y = Axis::with_steps(1.0, 40.0, true, Y_MARGIN, false);
        assert_eq!((y.lo, y.hi), (1.0, 100.0));
        // A constant series gets a range around it.
        let y = Axis::with_steps(3.0, 3.0, false, Y_MARGIN, false);
        assert!(y.lo < 3.0 && y.hi > 3.0, "{y:?}");
    }

    #[test]
    fn a_file_of_several_runs_is_refused_unless_grouped_and_counts_get_whole_ticks() {
        let dir = tempfile::tempdir().unwrap();
        let ts = dir.path().join("timeseries.csv");
        std::fs::write(
            &ts,
            "run_id,t_s,domain_count\n1,0,9\n1,1,7\n1,2,6\n2,0,8\n2,1,7\n2,2,5\n",
        )
        .unwrap();
        let out = dir.path().join("x.svg");
        match cli(std::slice::from_ref(&ts), &out, &PlotOptions::default()) {
            Err(ToolError::Usage(m)) => {
                assert!(
                    m.contains("--group-by run_id") && m.contains("line 5"),
                    "{m}"
                )
            }
            other => panic!("{other:?}"),
        }
        // Without an id column, x going backwards gives it away.
        let mixed = dir.path().join("mixed.csv");
        std::fs::write(&mixed, "t_s,domain_count\n0,9\n1,7\n0,8\n").unwrap();
        match cli(std::slice::from_ref(&mixed), &out, &PlotOptions::default()) {
            Err(ToolError::Usage(m)) => assert!(m.contains("goes backwards"), "{m}"),
            other => panic!("{other:?}"),
        }
        let opts = PlotOptions {
            group_by: Some("run_id".into()),
            ..Default::default()
        };
        let read = read_series(&ts, &opts).unwrap();
        assert_eq!(read.groups.len(), 2);
        assert_eq!(
            read.groups[1],
            ("2".to_string(), vec![(0.0, 8.0), (1.0, 7.0), (2.0, 5.0)])
        );
        cli(std::slice::from_ref(&ts), &out, &opts).unwrap();
        let text = std::fs::read_to_string(&out).unwrap();
        assert_eq!(data_polylines(&text, 2), vec![3, 3]);
        assert!(text.contains("run_id 2"), "legend");
        // Grouped by a column the runs share, a group holds two series: refused, never
        // one zig-zag line.
        let cells = dir.path().join("cells.csv");
        std::fs::write(
            &cells,
            "cell_id,run_id,t_s,domain_count\na,1,0,9\na,1,1,7\na,2,0,8\na,2,1,6\n",
        )
        .unwrap();
        let by_cell = PlotOptions {
            group_by: Some("cell_id".into()),
            ..Default::default()
        };
        match cli(std::slice::from_ref(&cells), &out, &by_cell) {
            Err(ToolError::Usage(m)) => {
                assert!(
                    m.contains("within cell_id a (line 4)") && m.contains("run_id"),
                    "{m}"
                )
            }
            other => panic!("{other:?}"),
        }
        // Only .svg and .png names are written (any case).
        match cli(std::slice::from_ref(&ts), &dir.path().join("x.jpg"), &opts) {
            Err(ToolError::Usage(m)) => {
                assert!(m.contains("--out") && m.contains("*.svg or *.png"), "{m}")
            }
            other => panic!("{other:?}"),
        }
        assert!(!dir.path().join("x.jpg").exists());
        cli(std::slice::from_ref(&ts), &dir.path().join("x.SVG"), &opts).unwrap();
        assert!(
            std::fs::read_to_string(dir.path().join("x.SVG"))
                .unwrap()
                .starts_with("<svg")
        );
        // Counts from 6 to 7: whole-number ticks 5 … 8, where a plain axis has 0.5 steps.
        let axis = Axis::with_steps(6.0, 7.0, false, Y_MARGIN, is_count("domain_count_mean"));
        assert_eq!(axis.major, [5.0, 6.0, 7.0, 8.0]);
        let plain = Axis::with_steps(6.0, 7.0, false, Y_MARGIN, false);
        assert!(plain.major.contains(&6.5), "{:?}", plain.major);
        assert_eq!(axis_title("t_s"), "t (s)");
        assert_eq!(axis_title("perimeter_R_mean"), "perimeter_R_mean (R)");
    }

    #[test]
    fn colliding_stems_are_labelled_by_their_directory() {
        let paths = [
            PathBuf::from("runs/ch-1-1-15/timeseries.csv"),
            PathBuf::from("runs/ch-1-2-25/timeseries.csv"),
            PathBuf::from("other.csv"),
        ];
        assert_eq!(
            labels(&paths),
            ["ch-1-1-15/timeseries", "ch-1-2-25/timeseries", "other"]
        );
    }

    #[test]
    fn missing_files_unknown_columns_and_empty_data_are_reported() {
        let dir = tempfile::tempdir().unwrap();
        let a = write_csv(dir.path(), "a.csv", &[(0.0, 3)]);
        let out = dir.path().join("x.svg");
        let missing = dir.path().join("nope.csv");
        match cli(&[missing], &out, &PlotOptions::default()) {
            Err(ToolError::Io(m)) => assert!(m.contains("nope.csv"), "{m}"),
            other => panic!("{other:?}"),
        }
        let opts = PlotOptions {
            y: "domains".into(),
            ..Default::default()
        };
        match cli(std::slice::from_ref(&a), &out, &opts) {
            Err(ToolError::Usage(m)) => {
                assert!(
                    m.contains("'domains'") && m.contains("t_s, dt_s, domain_count"),
                    "{m}"
                )
            }
            other => panic!("{other:?}"),
        }
        let opts = PlotOptions {
            log_x: true,
            ..Default::default()
        };
        match cli(&[a], &out, &opts) {
            Err(ToolError::Io(m)) => assert!(m.contains("log axis"), "{m}"),
            other => panic!("{other:?}"),
        }
        assert!(!out.exists());
    }
}
