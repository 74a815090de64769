//! `raftsweep-sim plot`: an SVG line chart of one column of `timeseries.csv` against
//! another, one line per file, for the README and for comparing runs.
//!
//! SVG rather than PNG because the chart is mostly text and thin lines: it stays sharp
//! at any zoom, diffs as text and needs no font rasteriser. The chart has a white
//! background so it reads on dark pages too.

use super::ToolError;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What to plot.
#[derive(Clone, Debug)]
pub struct PlotOptions {
    pub x: String,
    pub y: String,
    pub log_x: bool,
    pub log_y: bool,
    pub title: Option<String>,
}

impl Default for PlotOptions {
    fn default() -> Self {
        Self {
            x: "t_s".into(),
            y: "domain_count".into(),
            log_x: false,
            log_y: false,
            title: None,
        }
    }
}

/// One line of the chart.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

const WIDTH: f64 = 720.0;
const HEIGHT: f64 = 440.0;
/// Colour-blind-safe line colours (Okabe–Ito), cycled.
const COLOURS: [&str; 7] = [
    "#0072b2", "#d55e00", "#009e73", "#cc79a7", "#e69f00", "#56b4e9", "#000000",
];
/// Series with at most this many points also get a marker per point: a coarse output
/// schedule (one row per decade) otherwise hides where the samples are.
const MARKERS_UP_TO: usize = 60;

/// Reads columns `x` and `y` of a CSV file with a header row. Rows where either cell is
/// not a finite number are skipped, and so are rows with x ≤ 0 (y ≤ 0) on a log axis.
pub fn read_series(path: &Path, opts: &PlotOptions) -> Result<Vec<(f64, f64)>, ToolError> {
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
    let mut points = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| io(&e))?;
        let cell = |i: usize| {
            record
                .get(i)
                .and_then(|s| s.parse::<f64>().ok())
                .filter(|v| v.is_finite())
        };
        let (Some(x), Some(y)) = (cell(ix), cell(iy)) else {
            continue;
        };
        if (opts.log_x && x <= 0.0) || (opts.log_y && y <= 0.0) {
            continue;
        }
        points.push((x, y));
    }
    Ok(points)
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

/// An axis: the data-to-[0, 1] map and its ticks.
struct Axis {
    lo: f64,
    hi: f64,
    log: bool,
    /// (value, label) of the labelled ticks.
    major: Vec<(f64, Label)>,
    minor: Vec<f64>,
}

/// A tick label: plain text, or a power of ten drawn with a superscript.
enum Label {
    Text(String),
    Power(i32),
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

fn format_tick(v: f64, step: f64) -> String {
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

impl Axis {
    fn new(min: f64, max: f64, log: bool) -> Self {
        if log {
            // The tolerance keeps 10^k itself from opening a decade of its own.
            let e0 = (min.log10() + 1e-9).floor() as i32;
            let e1 = ((max.log10() - 1e-9).ceil() as i32).max(e0 + 1);
            let decades = (e1 - e0) as usize;
            let stride = decades.div_ceil(8).max(1);
            let major = (e0..=e1)
                .filter(|e| (e - e0) as usize % stride == 0)
                .map(|e| (10f64.powi(e), Label::Power(e)))
                .collect();
            let minor = if decades <= 8 {
                (e0..e1)
                    .flat_map(|e| (2..10).map(move |m| f64::from(m) * 10f64.powi(e)))
                    .collect()
            } else {
                (e0..e1)
                    .filter(|e| (e - e0) as usize % stride != 0)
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
            (min, max)
        } else {
            let pad = if min == 0.0 { 1.0 } else { 0.1 * min.abs() };
            (min - pad, max + pad)
        };
        let step = nice_step((max - min) / 5.0);
        let k0 = (min / step - 1e-9).floor() as i64;
        let k1 = (max / step + 1e-9).ceil() as i64;
        let major = (k0..=k1)
            .map(|k| {
                let v = k as f64 * step;
                (v, Label::Text(format_tick(v, step)))
            })
            .collect();
        Self {
            lo: k0 as f64 * step,
            hi: k1 as f64 * step,
            log,
            major,
            minor: vec![],
        }
    }

    fn frac(&self, v: f64) -> f64 {
        if self.log {
            (v.log10() - self.lo.log10()) / (self.hi.log10() - self.lo.log10())
        } else {
            (v - self.lo) / (self.hi - self.lo)
        }
    }
}

/// Escapes text for SVG content and attribute values.
fn xml(text: &str) -> String {
    let mut s = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => s.push_str("&amp;"),
            '<' => s.push_str("&lt;"),
            '>' => s.push_str("&gt;"),
            '"' => s.push_str("&quot;"),
            '\'' => s.push_str("&apos;"),
            c if c.is_control() => s.push(' '),
            c => s.push(c),
        }
    }
    s
}

fn label_svg(label: &Label) -> String {
    match label {
        Label::Text(t) => xml(t),
        Label::Power(e) => format!(
            "10<tspan dy=\"-0.55em\" font-size=\"75%\">{}</tspan>",
            e.to_string().replace('-', "−")
        ),
    }
}

/// The chart as an SVG document. Fails when no series has a point to draw.
pub fn svg(series: &[Series], opts: &PlotOptions) -> Result<String, ToolError> {
    let all = series.iter().flat_map(|s| s.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in all {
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
    let (ax, ay) = (Axis::new(x0, x1, opts.log_x), Axis::new(y0, y1, opts.log_y));
    let top = if opts.title.is_some() { 46.0 } else { 22.0 };
    // The right margin leaves room for a last tick label such as 10¹ centred on the edge.
    let (left, right, bottom) = (80.0, WIDTH - 36.0, HEIGHT - 56.0);
    let px = |x: f64| left + ax.frac(x) * (right - left);
    let py = |y: f64| bottom - ay.frac(y) * (bottom - top);

    let mut s = String::new();
    let _ = writeln!(
        s,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{WIDTH}\" height=\"{HEIGHT}\" viewBox=\"0 0 {WIDTH} {HEIGHT}\" font-family=\"Helvetica, Arial, sans-serif\" font-size=\"13\">"
    );
    let _ = writeln!(
        s,
        "<rect width=\"{WIDTH}\" height=\"{HEIGHT}\" fill=\"white\"/>"
    );
    if let Some(title) = &opts.title {
        let _ = writeln!(
            s,
            "<text x=\"{:.1}\" y=\"28\" text-anchor=\"middle\" font-size=\"16\" font-weight=\"bold\">{}</text>",
            0.5 * (left + right),
            xml(title)
        );
    }
    // Grid and ticks.
    s.push_str("<g stroke=\"#e5e5e5\" stroke-width=\"1\">\n");
    for (v, _) in &ax.major {
        let _ = writeln!(
            s,
            "<line x1=\"{0:.2}\" y1=\"{top:.2}\" x2=\"{0:.2}\" y2=\"{bottom:.2}\"/>",
            px(*v)
        );
    }
    for (v, _) in &ay.major {
        let _ = writeln!(
            s,
            "<line x1=\"{left:.2}\" y1=\"{0:.2}\" x2=\"{right:.2}\" y2=\"{0:.2}\"/>",
            py(*v)
        );
    }
    s.push_str("</g>\n<g stroke=\"#333\" stroke-width=\"1\">\n");
    for (v, _) in &ax.major {
        let _ = writeln!(
            s,
            "<line x1=\"{0:.2}\" y1=\"{bottom:.2}\" x2=\"{0:.2}\" y2=\"{1:.2}\"/>",
            px(*v),
            bottom + 6.0
        );
    }
    for v in &ax.minor {
        let _ = writeln!(
            s,
            "<line x1=\"{0:.2}\" y1=\"{bottom:.2}\" x2=\"{0:.2}\" y2=\"{1:.2}\"/>",
            px(*v),
            bottom + 3.0
        );
    }
    for (v, _) in &ay.major {
        let _ = writeln!(
            s,
            "<line x1=\"{0:.2}\" y1=\"{1:.2}\" x2=\"{left:.2}\" y2=\"{1:.2}\"/>",
            left - 6.0,
            py(*v)
        );
    }
    for v in &ay.minor {
        let _ = writeln!(
            s,
            "<line x1=\"{0:.2}\" y1=\"{1:.2}\" x2=\"{left:.2}\" y2=\"{1:.2}\"/>",
            left - 3.0,
            py(*v)
        );
    }
    let _ = writeln!(
        s,
        "<polyline fill=\"none\" points=\"{left:.2},{top:.2} {left:.2},{bottom:.2} {right:.2},{bottom:.2}\"/>"
    );
    s.push_str("</g>\n<g fill=\"#333\">\n");
    for (v, label) in &ax.major {
        let _ = writeln!(
            s,
            "<text x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"middle\">{}</text>",
            px(*v),
            bottom + 21.0,
            label_svg(label)
        );
    }
    for (v, label) in &ay.major {
        let _ = writeln!(
            s,
            "<text x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"end\">{}</text>",
            left - 9.0,
            py(*v) + 4.5,
            label_svg(label)
        );
    }
    let _ = writeln!(
        s,
        "<text x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"middle\" font-size=\"14\">{}</text>",
        0.5 * (left + right),
        HEIGHT - 14.0,
        xml(&opts.x)
    );
    let _ = writeln!(
        s,
        "<text transform=\"translate(20 {:.2}) rotate(-90)\" text-anchor=\"middle\" font-size=\"14\">{}</text>",
        0.5 * (top + bottom),
        xml(&opts.y)
    );
    s.push_str("</g>\n");
    // The data.
    for (k, series) in series.iter().enumerate() {
        if series.points.is_empty() {
            continue;
        }
        let colour = COLOURS[k % COLOURS.len()];
        let pts: Vec<String> = series
            .points
            .iter()
            .map(|&(x, y)| format!("{:.2},{:.2}", px(x), py(y)))
            .collect();
        let _ = writeln!(
            s,
            "<polyline fill=\"none\" stroke=\"{colour}\" stroke-width=\"2\" stroke-linejoin=\"round\" points=\"{}\"><title>{}</title></polyline>",
            pts.join(" "),
            xml(&series.label)
        );
        if series.points.len() <= MARKERS_UP_TO {
            let _ = writeln!(s, "<g fill=\"{colour}\">");
            for &(x, y) in &series.points {
                let _ = writeln!(
                    s,
                    "<circle cx=\"{:.2}\" cy=\"{:.2}\" r=\"3\"/>",
                    px(x),
                    py(y)
                );
            }
            s.push_str("</g>\n");
        }
    }
    // Legend (top right) when there is more than one line to tell apart.
    if series.len() > 1 {
        let width = 44.0
            + 7.2
                * series
                    .iter()
                    .map(|s| s.label.chars().count())
                    .max()
                    .unwrap_or(0) as f64;
        let (lx, ly) = (right - width - 10.0, top + 10.0);
        let _ = writeln!(
            s,
            "<rect x=\"{lx:.2}\" y=\"{ly:.2}\" width=\"{width:.2}\" height=\"{:.2}\" fill=\"white\" fill-opacity=\"0.85\" stroke=\"#ccc\"/>",
            8.0 + 20.0 * series.len() as f64
        );
        for (k, series) in series.iter().enumerate() {
            let y = ly + 16.0 + 20.0 * k as f64;
            let _ = writeln!(
                s,
                "<line x1=\"{:.2}\" y1=\"{y:.2}\" x2=\"{:.2}\" y2=\"{y:.2}\" stroke=\"{}\" stroke-width=\"2\"/>",
                lx + 8.0,
                lx + 30.0,
                COLOURS[k % COLOURS.len()]
            );
            let _ = writeln!(
                s,
                "<text x=\"{:.2}\" y=\"{:.2}\" fill=\"#333\">{}</text>",
                lx + 36.0,
                y + 4.5,
                xml(&series.label)
            );
        }
    }
    s.push_str("</svg>\n");
    Ok(s)
}

/// `raftsweep-sim plot`: reads every file, writes the chart, and warns about files
/// that contribute no line.
pub fn cli(files: &[PathBuf], out: &Path, opts: &PlotOptions) -> Result<(), ToolError> {
    let mut series = Vec::new();
    for (path, label) in files.iter().zip(labels(files)) {
        let points = read_series(path, opts)?;
        if points.is_empty() {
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
        series.push(Series { label, points });
    }
    let text = svg(&series, opts)?;
    std::fs::write(out, text)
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

    /// Checks that tags nest and close, attributes are quoted, and `&` starts an entity:
    /// enough to catch what a string-built SVG gets wrong.
    fn assert_well_formed(svg: &str) {
        let mut stack: Vec<&str> = vec![];
        let mut rest = svg;
        while let Some(start) = rest.find('<') {
            let text = &rest[..start];
            for (i, _) in text.match_indices('&') {
                let entity = &text[i..];
                assert!(
                    ["&amp;", "&lt;", "&gt;", "&quot;", "&apos;"]
                        .iter()
                        .any(|e| entity.starts_with(e)),
                    "bare & in {text:?}"
                );
            }
            let end = start + rest[start..].find('>').expect("unclosed tag");
            let tag = &rest[start + 1..end];
            assert!(!tag.contains('<'), "< inside tag {tag:?}");
            assert_eq!(
                tag.matches('"').count() % 2,
                0,
                "unbalanced quotes in {tag:?}"
            );
            if let Some(name) = tag.strip_prefix('/') {
                assert_eq!(stack.pop(), Some(name.trim()), "mismatched </{name}>");
            } else if !tag.ends_with('/') {
                stack.push(tag.split_whitespace().next().unwrap());
            }
            rest = &rest[end + 1..];
        }
        assert!(stack.is_empty(), "unclosed {stack:?}");
        assert!(svg.starts_with("<svg xmlns=\"http://www.w3.org/2000/svg\""));
    }

    /// The `points` attribute of every data polyline (the axis frame has no stroke colour).
    fn data_polylines(svg: &str) -> Vec<usize> {
        svg.lines()
            .filter(|l| l.starts_with("<polyline fill=\"none\" stroke="))
            .map(|l| {
                let pts = l
                    .split("points=\"")
                    .nth(1)
                    .unwrap()
                    .split('"')
                    .next()
                    .unwrap();
                pts.split(' ').filter(|p| p.contains(',')).count()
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
        assert_well_formed(&text);
        assert_eq!(data_polylines(&text), vec![6, 3]);
        assert!(text.contains("Coarsening &lt;1:1:15&gt;"));
        assert!(text.contains(">a</text>") && text.contains(">b &amp; c</text>"));
        assert!(text.contains(">t_s</text>") && text.contains(">domain_count</text>"));

        opts.log_x = true;
        cli(&[a, b], &out, &opts).unwrap();
        let text = std::fs::read_to_string(&out).unwrap();
        assert_well_formed(&text);
        assert_eq!(data_polylines(&text), vec![5, 2]);
        // Decade ticks 10^-3 … 10^1 with superscript exponents.
        for e in ["−3", "−2", "−1", "0", "1"] {
            assert!(
                text.contains(&format!(
                    "10<tspan dy=\"-0.55em\" font-size=\"75%\">{e}</tspan>"
                )),
                "missing decade 10^{e}"
            );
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
            points: read_series(&a, &PlotOptions::default()).unwrap(),
        }];
        let text = svg(&series, &PlotOptions::default()).unwrap();
        assert_well_formed(&text);
        assert_eq!(data_polylines(&text), vec![3]);
        assert!(!text.contains(">timeseries</text>"));
        for tick in [">0</text>", ">5</text>", ">10</text>", ">20</text>"] {
            assert!(text.contains(tick), "missing tick {tick}");
        }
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
