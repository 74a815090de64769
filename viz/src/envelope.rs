//! The envelope figure of a sweep as an SVG file (`raftsweep plot`), the dashboard's
//! figure for papers: per cell the mean of a metric across seeds with a shaded band
//! (min–max, or mean ± std) over time, and measured values as markers.
//!
//! The time axis is linear or "symlog": u = asinh(t / t₁) with t₁ the first positive
//! time, linear below t₁ and logarithmic above, so t = 0 stays on the axis (a log axis
//! would drop it). Ticks at 0 and whole decades. Rejected: a plain log axis with t = 0
//! moved to the first output time, which draws a point where nothing was computed.

use crate::ToolError;
use crate::plot::{
    Axis, COLOURS, GRID, HEIGHT, INK, MINOR_GRID, Ticked, WIDTH, Y_MARGIN, axis_title, font,
    is_count, superscript,
};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

/// One cell: its legend label and, per output time, the mean and the band.
#[derive(Clone, Debug, PartialEq)]
pub struct CellBand {
    pub label: String,
    pub t_s: Vec<f64>,
    pub mean: Vec<f64>,
    pub low: Vec<f64>,
    pub high: Vec<f64>,
}

/// The points of a line that holds each value from its time to the next one's: (x₀, y₀),
/// (x₁, y₀), (x₁, y₁), …, (x_{n−1}, y_{n−1}). Output times are samples of a run; between
/// two of them the figure shows the earlier, as the envelope check compares (rejected: a
/// straight line between outputs, which drew observations inside that were counted
/// outside).
pub fn hold_last(x: &[f64], y: &[f64]) -> Vec<(f64, f64)> {
    let mut points = Vec::with_capacity(2 * x.len());
    for (i, (&xi, &yi)) in x.iter().zip(y).enumerate() {
        if i > 0 {
            points.push((xi, y[i - 1]));
        }
        points.push((xi, yi));
    }
    points
}

/// One output time's cross-seed statistics of a cell: t, mean, min, max and the
/// standard deviation (none for one seed).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointStats {
    pub t_s: f64,
    pub mean: f64,
    pub min: f64,
    pub max: f64,
    pub std: Option<f64>,
}

impl CellBand {
    /// The band of a cell from its statistics per output time: min–max, or mean ± std
    /// when `std_band` (a single seed's missing std counts as 0).
    pub fn from_stats(
        label: String,
        points: impl IntoIterator<Item = PointStats>,
        std_band: bool,
    ) -> Self {
        let mut band = CellBand {
            label,
            t_s: vec![],
            mean: vec![],
            low: vec![],
            high: vec![],
        };
        for p in points {
            let (lo, hi) = if std_band {
                let sd = p.std.unwrap_or(0.0);
                (p.mean - sd, p.mean + sd)
            } else {
                (p.min, p.max)
            };
            band.t_s.push(p.t_s);
            band.mean.push(p.mean);
            band.low.push(lo);
            band.high.push(hi);
        }
        band
    }
}

/// Measured values with one legend entry.
#[derive(Clone, Debug, PartialEq)]
pub struct Markers {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// What to draw.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// The metric (a time-series column): the y axis's title and unit, and whether its
    /// ticks are whole numbers.
    pub metric: String,
    /// What the band is, for the legend: `min–max` or `mean ± std`.
    pub band: String,
    pub symlog_t: bool,
    pub title: Option<String>,
    /// A line under the chart: what every cell shares (the legend names only what
    /// varies).
    pub caption: Option<String>,
    pub cells: Vec<CellBand>,
    pub markers: Vec<Markers>,
}

/// The symlog time axis: u = asinh(t / t₁).
#[derive(Clone, Copy, Debug)]
struct Symlog {
    t1: f64,
    /// The ticks are whole decades only (labelled 10ⁿ), not the 1-2-5 steps (labelled
    /// as decimals).
    decades: bool,
}

/// The 1-2-5 steps (1, 2, 5, 10, 20, …) in [lo, hi].
pub(crate) fn steps_125(lo: f64, hi: f64) -> Vec<f64> {
    let (e0, e1) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    (e0..=e1)
        .flat_map(|e| [1.0, 2.0, 5.0].map(|m| m * 10f64.powi(e)))
        .filter(|t| *t >= lo * (1.0 - 1e-12) && *t <= hi * (1.0 + 1e-12))
        .collect()
}

impl Symlog {
    fn new(t1: f64) -> Self {
        Self { t1, decades: false }
    }

    fn fwd(self, t: f64) -> f64 {
        (t / self.t1).asinh()
    }

    fn inv(self, u: f64) -> f64 {
        self.t1 * u.sinh()
    }

    /// The axis over [0 or t_min, t_max] in u, and the labelling it chose. Ticks at 0
    /// and at the 1-2-5 steps from t₁/2 up to the first step at or above t_max, where
    /// the axis ends; past ten ticks, at the whole decades only, ending at the first
    /// decade at or above t_max. So every decade on the axis holds data and has a tick.
    /// (Below t₁/2 a tick would sit on the linear part, next to 0.) Rejected: whole
    /// decades always, which drew a run to t = 2 s on an axis to 10 s with the ticks 0,
    /// 1 and 10.
    fn axis(self, t_min: f64, t_max: f64) -> (Axis, Symlog) {
        let from = (self.t1 / 2.0).max(t_min);
        let to = t_max.max(self.t1);
        let all = steps_125(from, 10.0 * to);
        let top = all
            .iter()
            .copied()
            .find(|t| *t >= to * (1.0 - 1e-12))
            .unwrap_or(to);
        let mut ticks: Vec<f64> = all.iter().copied().filter(|t| *t <= top).collect();
        let decades = ticks.len() > 10;
        let mut hi = top;
        if decades {
            let (e0, e1) = (
                (from.log10() - 1e-9).ceil() as i32,
                (to.log10() - 1e-9).ceil() as i32,
            );
            ticks = (e0..=e1).map(|e| 10f64.powi(e)).collect();
            hi = 10f64.powi(e1);
        }
        let minor: Vec<f64> = steps_minor(from, hi)
            .into_iter()
            .filter(|t| !ticks.iter().any(|m| (m - t).abs() <= 1e-9 * t))
            .map(|t| self.fwd(t))
            .collect();
        let mut major: Vec<f64> = Vec::new();
        if t_min <= 0.0 {
            major.push(0.0);
        }
        major.extend(ticks.into_iter().map(|t| self.fwd(t)));
        let axis = Axis {
            lo: self.fwd(t_min.min(0.0)),
            hi: self.fwd(hi),
            log: false,
            major,
            minor,
        };
        (axis, Symlog { decades, ..self })
    }

    fn label(self, u: f64) -> String {
        let t = self.inv(u);
        if t.abs() < self.t1 * 1e-6 {
            "0".into()
        } else if self.decades {
            format!("10{}", superscript(t.log10().round() as i32))
        } else {
            // A 1-2-5 step, to three significant digits (0.2, 5, 50, 2000).
            let digits = (2 - t.abs().log10().floor() as i32).max(0) as usize;
            let text = format!("{t:.digits$}");
            if text.contains('.') {
                text.trim_end_matches('0').trim_end_matches('.').to_string()
            } else {
                text
            }
        }
    }
}

/// The minor ticks: every whole multiple 1…9 of each decade in [lo, hi].
pub(crate) fn steps_minor(lo: f64, hi: f64) -> Vec<f64> {
    let (e0, e1) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    (e0..=e1)
        .flat_map(|e| (1..10).map(move |m| f64::from(m) * 10f64.powi(e)))
        .filter(|t| *t >= lo && *t <= hi)
        .collect()
}

/// The figure as an SVG document. Fails when no cell has a point to draw.
pub fn svg(fig: &Figure) -> Result<String, ToolError> {
    let layout = Layout::of(fig)?;
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (WIDTH, HEIGHT)).into_drawing_area();
        layout.draw(&root, fig, 1.0)?;
    }
    Ok(text)
}

/// The figure as a PNG image `scale` times the SVG's 720 × 440 pixels (2 gives
/// 1440 × 880, about 300 dpi at a journal's 12-cm column), text in the embedded DejaVu
/// Sans. Rejected: rasterizing the SVG (resvg), which needs the same font plus a
/// second drawing stack for one output format.
#[cfg(feature = "png")]
pub fn png(fig: &Figure, scale: f64) -> Result<Vec<u8>, ToolError> {
    let layout = Layout::of(fig)?;
    crate::plot::bitmap(scale, |root| layout.draw(root, fig, scale))
}

/// The axes of a figure, found from its data before anything is drawn.
struct Layout {
    ax: Axis,
    ay: Axis,
    symlog: Option<Symlog>,
}

impl Layout {
    fn of(fig: &Figure) -> Result<Self, ToolError> {
        let all_t = fig.cells.iter().flat_map(|c| c.t_s.iter().copied()).chain(
            fig.markers
                .iter()
                .flat_map(|m| m.points.iter().map(|p| p.0)),
        );
        let (t0, t1) = all_t.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
            (a.min(t), b.max(t))
        });
        if !t0.is_finite() {
            return Err(ToolError::Io(format!(
                "no statistics of {} to plot yet (no run has reported an output)",
                fig.metric
            )));
        }
        let ys = fig
            .cells
            .iter()
            .flat_map(|c| c.low.iter().chain(&c.high).chain(&c.mean).copied())
            .chain(
                fig.markers
                    .iter()
                    .flat_map(|m| m.points.iter().map(|p| p.1)),
            )
            .filter(|y| y.is_finite());
        let (y0, y1) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
            (a.min(y), b.max(y))
        });
        let integer = is_count(&fig.metric);
        let mut ay = Axis::with_steps(
            y0.min(if integer { 0.0 } else { y0 }),
            y1,
            false,
            Y_MARGIN,
            integer,
        );
        if integer && y0 >= 0.0 {
            ay.start_at_zero();
        }
        let first_positive = fig
            .cells
            .iter()
            .flat_map(|c| c.t_s.iter().copied())
            .filter(|t| *t > 0.0)
            .fold(f64::INFINITY, f64::min);
        let symlog =
            (fig.symlog_t && first_positive.is_finite()).then_some(Symlog::new(first_positive));
        let (ax, symlog) = match symlog {
            Some(s) => {
                let (ax, s) = s.axis(t0, t1);
                (ax, Some(s))
            }
            None => (Axis::with_steps(t0, t1, false, 0.0, false), None),
        };
        Ok(Layout { ax, ay, symlog })
    }

    fn xt(&self, t: f64) -> f64 {
        self.symlog.map_or(t, |s| s.fwd(t))
    }

    /// Draws the figure on `root`, every length in pixels times `scale`.
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        fig: &Figure,
        scale: f64,
    ) -> Result<(), ToolError> {
        let err = |e: DrawingAreaErrorKind<DB::ErrorType>| {
            ToolError::Io(format!("drawing the figure: {e}"))
        };
        let px = |n: u32| (f64::from(n) * scale).round().max(1.0) as u32;
        let pxi = |n: i32| (f64::from(n) * scale).round() as i32;
        let (ax, ay, symlog) = (&self.ax, &self.ay, self.symlog);
        let x_label = |u: &f64| match symlog {
            Some(s) => s.label(*u),
            None => ax.label(*u),
        };
        let y_label = |v: &f64| ay.label(*v);
        root.fill(&WHITE).map_err(err)?;
        let mut builder = ChartBuilder::on(root);
        builder
            .margin_top(px(if fig.title.is_some() { 8 } else { 22 }))
            .margin_right(px(36))
            .margin_left(px(12))
            .margin_bottom(px(if fig.caption.is_some() { 24 } else { 8 }))
            .x_label_area_size(px(48))
            .y_label_area_size(px(68));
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
            .bold_line_style(GRID.stroke_width(px(1)))
            .light_line_style(MINOR_GRID.stroke_width(px(1)))
            .axis_style(INK.stroke_width(px(1)))
            .label_style(font(13.0 * scale).color(&INK))
            .axis_desc_style(font(14.0 * scale).color(&INK))
            .x_desc(if symlog.is_some() {
                "t (s), linear below the first output time, logarithmic above"
            } else {
                "t (s)"
            })
            .y_desc(axis_title(&fig.metric))
            .x_label_formatter(&x_label)
            .y_label_formatter(&y_label)
            .draw()
            .map_err(err)?;
        for (k, cell) in fig.cells.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            let n = cell.t_s.len();
            if n == 0 {
                continue;
            }
            // Held from each output time to the next (`hold_last`), the envelope
            // check's rule: what is drawn outside the band is counted outside.
            let x: Vec<f64> = cell.t_s.iter().map(|&t| self.xt(t)).collect();
            let high = hold_last(&x, &cell.high);
            let mut low = hold_last(&x, &cell.low);
            low.reverse();
            let outline: Vec<(f64, f64)> = high.into_iter().chain(low).collect();
            chart
                .draw_series(std::iter::once(Polygon::new(
                    outline,
                    colour.mix(0.18).filled(),
                )))
                .map_err(err)?;
            let line = chart
                .draw_series(LineSeries::new(
                    hold_last(&x, &cell.mean),
                    colour.stroke_width(px(2)),
                ))
                .map_err(err)?;
            let label = format!(
                "{} (mean, {} band, each held to the next output)",
                cell.label, fig.band
            );
            let (half, wide) = (pxi(5), pxi(22));
            line.label(label).legend(move |(x, y)| {
                Rectangle::new(
                    [(x, y - half), (x + wide, y + half)],
                    colour.mix(0.18).filled(),
                )
            });
        }
        for (k, m) in fig.markers.iter().enumerate() {
            let colour = [
                BLACK,
                RGBColor(0x6a, 0x1b, 0x9a),
                RGBColor(0x00, 0x69, 0x5c),
            ][k % 3];
            let (r, w, mid) = (px(4), px(2), pxi(11));
            let points = chart
                .draw_series(
                    m.points
                        .iter()
                        .map(|&(t, v)| Circle::new((self.xt(t), v), r, colour.stroke_width(w))),
                )
                .map_err(err)?;
            points
                .label(m.label.as_str())
                .legend(move |(x, y)| Circle::new((x + mid, y), r, colour.stroke_width(w)));
        }
        finish(root, &mut chart, fig.caption.as_deref(), scale)
    }
}

/// Ends a figure of this crate: the legend in the upper right, the caption line under
/// the chart, and the drawing presented (the envelope and the slice figures alike).
pub(crate) fn finish<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    root: &DrawingArea<DB, Shift>,
    chart: &mut ChartContext<'a, DB, CT>,
    caption: Option<&str>,
    scale: f64,
) -> Result<(), ToolError> {
    let err =
        |e: DrawingAreaErrorKind<DB::ErrorType>| ToolError::Io(format!("drawing the figure: {e}"));
    let px = |n: f64| (n * scale).round().max(1.0) as u32;
    let pxi = |n: f64| (n * scale).round() as i32;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .margin(px(10.0))
        .legend_area_size(px(30.0))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(0xcc, 0xcc, 0xcc).stroke_width(px(1.0)))
        .label_font(font(13.0 * scale).color(&INK))
        .draw()
        .map_err(err)?;
    if let Some(caption) = caption {
        let (_, h) = root.dim_in_pixel();
        root.draw_text(
            caption,
            &font(12.0 * scale).color(&INK),
            (pxi(14.0), h as i32 - pxi(20.0)),
        )
        .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn figure(symlog: bool) -> Figure {
        Figure {
            caption: None,
            metric: "domain_count".into(),
            band: "min–max".into(),
            symlog_t: symlog,
            title: None,
            cells: vec![
                CellBand {
                    label: "η_lo = 1e-8 Pa·s·m".into(),
                    t_s: vec![0.0, 0.001, 0.01, 0.1, 1.0],
                    mean: vec![40.0, 30.0, 20.5, 10.0, 6.5],
                    low: vec![38.0, 28.0, 19.0, 9.0, 5.0],
                    high: vec![42.0, 33.0, 22.0, 11.0, 8.0],
                },
                CellBand {
                    label: "η_lo = 5e-8 Pa·s·m".into(),
                    t_s: vec![0.0, 0.001, 0.01, 0.1, 1.0],
                    mean: vec![41.0, 29.0, 18.0, 9.0, 5.5],
                    low: vec![40.0, 27.0, 17.0, 8.0, 5.0],
                    high: vec![43.0, 31.0, 20.0, 10.0, 6.0],
                },
            ],
            markers: vec![Markers {
                label: "observed: vesicle 1".into(),
                points: vec![(0.01, 21.0), (1.0, 9.0)],
            }],
        }
    }

    #[test]
    fn a_band_and_a_mean_per_cell_markers_per_label_and_t_zero_on_the_symlog_axis() {
        let text = svg(&figure(true)).unwrap();
        assert!(text.starts_with("<svg"));
        // One filled polygon per cell (the band) and the legend's entries.
        assert_eq!(text.matches("<polygon").count(), 2, "bands");
        assert!(
            text.contains("η_lo = 5e-8 Pa·s·m (mean, min–max band, each held to the next output)")
        );
        assert!(text.contains("observed: vesicle 1"));
        // t = 0 is labelled, and decades 10⁻³ … 10⁰.
        for label in [">0<", "10⁻³", "10⁻²", "10⁻¹", "10⁰"] {
            assert!(text.replace('\n', "").contains(label), "missing {label}");
        }
        // Counts get whole-number ticks only.
        assert!(!text.contains(">2.5<") && !text.contains(">7.5<"));
    }

    #[test]
    fn a_held_line_keeps_each_value_until_the_next_time() {
        let line = hold_last(&[0.0, 1.0, 3.0], &[10.0, 5.0, 2.0]);
        assert_eq!(
            line,
            [(0.0, 10.0), (1.0, 10.0), (1.0, 5.0), (3.0, 5.0), (3.0, 2.0)]
        );
        assert_eq!(hold_last(&[2.0], &[7.0]), [(2.0, 7.0)]);
        assert!(hold_last(&[], &[]).is_empty());
    }

    #[test]
    fn the_symlog_axis_is_linear_below_the_first_time_and_logarithmic_above() {
        let s = Symlog::new(1e-3);
        assert_eq!(s.fwd(0.0), 0.0);
        assert!((s.inv(s.fwd(0.37)) - 0.37).abs() < 1e-12);
        // Above t₁ a decade is a fixed step of u (ln 10), below it u is about t/t₁.
        let step = s.fwd(1.0) - s.fwd(0.1);
        assert!((step - 10f64.ln()).abs() < 1e-3, "{step}");
        assert!((s.fwd(1e-5) - 1e-2).abs() < 1e-6);
        // Seven decades: whole decades only, the axis ending at the first above t_max.
        let (axis, d) = s.axis(0.0, 4000.0);
        assert!(d.decades);
        assert_eq!(axis.major[0], 0.0);
        assert_eq!(d.label(axis.major[0]), "0");
        let labels: Vec<String> = axis.major.iter().map(|u| d.label(*u)).collect();
        assert_eq!(
            labels,
            [
                "0", "10⁻³", "10⁻²", "10⁻¹", "10⁰", "10¹", "10²", "10³", "10⁴"
            ]
        );
        assert!((d.inv(axis.hi) - 1e4).abs() < 1e-6);
        // Outputs every 0.25 s to 2 s: the 1-2-5 steps, the axis ending at 2 s (not an
        // empty decade to 10 s).
        let s = Symlog::new(0.25);
        let (axis, d) = s.axis(0.0, 2.0);
        assert!(!d.decades);
        let labels: Vec<String> = axis.major.iter().map(|u| d.label(*u)).collect();
        assert_eq!(labels, ["0", "0.2", "0.5", "1", "2"]);
        assert!((d.inv(axis.hi) - 2.0).abs() < 1e-12);
        // To 3.7 s: ends at the next step, 5 s.
        let (axis, _) = s.axis(0.0, 3.7);
        assert!((s.inv(axis.hi) - 5.0).abs() < 1e-12);
    }

    #[cfg(feature = "png")]
    #[test]
    fn the_png_is_the_figure_at_its_scale_with_text_lines_and_bands() {
        let bytes = png(&figure(true), 2.0).unwrap();
        // To look at it: RAFTSWEEP_FIGURE_PNG=fig.png cargo test -p raftsweep-viz --features png
        if let Ok(path) = std::env::var("RAFTSWEEP_FIGURE_PNG") {
            std::fs::write(path, &bytes).unwrap();
        }
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (1440, 880));
        assert_eq!(info.color_type, png::ColorType::Rgb);
        let px: Vec<&[u8]> = buf.chunks(3).collect();
        // Ink (text, axes, markers) is dark grey; the bands are light tints of the
        // cell colours; the rest is white.
        let dark = px.iter().filter(|p| p.iter().all(|&c| c < 0x60)).count();
        let tinted = px
            .iter()
            .filter(|p| {
                let (lo, hi) = (p.iter().min().unwrap(), p.iter().max().unwrap());
                *lo > 0xa0 && hi - lo > 0x18
            })
            .count();
        assert!(dark > 5_000, "{dark} dark pixels");
        assert!(tinted > 20_000, "{tinted} tinted pixels");
        assert!(matches!(
            png(&figure(true), 100.0),
            Err(ToolError::Usage(_))
        ));
    }

    #[test]
    fn nothing_to_draw_is_an_error_naming_the_metric() {
        let mut f = figure(false);
        f.cells.clear();
        f.markers.clear();
        match svg(&f) {
            Err(ToolError::Io(m)) => assert!(m.contains("domain_count"), "{m}"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_band_is_min_max_or_mean_plus_minus_std() {
        let points = [
            PointStats {
                t_s: 0.0,
                mean: 10.0,
                min: 8.0,
                max: 13.0,
                std: Some(2.0),
            },
            PointStats {
                t_s: 1.0,
                mean: 5.0,
                min: 5.0,
                max: 5.0,
                std: None,
            },
        ];
        let b = CellBand::from_stats("a".into(), points, false);
        assert_eq!((b.low, b.high), (vec![8.0, 5.0], vec![13.0, 5.0]));
        let b = CellBand::from_stats("a".into(), points, true);
        assert_eq!((b.low, b.high), (vec![8.0, 5.0], vec![12.0, 5.0]));
        assert_eq!((b.t_s, b.mean), (vec![0.0, 1.0], vec![10.0, 5.0]));
    }
}
