//! `raftsweep-sim render`: a PNG picture of one snapshot, for the README and for a
//! quick look at a run without ParaView.
//!
//! Input is the ASCII .vtu that [`super::vtk::write_surface`] writes (points, triangle
//! cells, named point arrays); anything else is rejected with a message naming what is
//! missing rather than rendered wrongly. The picture is an orthographic view of the
//! surface from a chosen direction: a z-buffer keeps the front-most triangle per pixel,
//! the scalar field is interpolated linearly inside each triangle (it is P1 on Γ_h) and
//! colour-mapped with viridis (l_d, c = 0: dark blue-violet → l_o, c = 1: yellow) under
//! Lambert shading, and a tangential vector field is drawn as white arrows with a dark
//! outline, which stay visible on both ends of the colour map. Everything is drawn at
//! [`supersample`]× and box-filtered down, which anti-aliases the silhouette and the
//! arrows; the background is transparent so the picture sits on light and dark pages.

use super::ToolError;
use nalgebra::Vector3;
use std::path::Path;

/// Largest picture side: the supersampled frame of a 4096² picture is about 1.5 GB.
pub const MAX_SIZE: u32 = 4096;

/// Linear supersampling factor: 3×3 samples per output pixel, 2×2 for large pictures
/// (whose pixels are small anyway) to bound the frame's memory.
pub fn supersample(size: u32) -> usize {
    if size > 2048 { 2 } else { 3 }
}

/// Default view direction (from the centre towards the viewer): a three-quarter view
/// from slightly above, which shows the pole and the equator at once.
pub const DEFAULT_VIEW_FROM: [f64; 3] = [1.0, 0.6, 0.8];

/// Largest drawn arrow, as a fraction of the image width.
const ARROW_LENGTH: f64 = 0.06;
/// Arrows shorter than this fraction of the largest one are noise at picture scale.
const ARROW_CUTOFF: f64 = 0.02;
/// The surface's bounding radius, as a fraction of the image width (leaves a margin).
const FILL: f64 = 0.44;
/// Ambient share of the Lambert shading: the dark side stays readable.
const AMBIENT: f64 = 0.35;

/// A triangulated surface with named point data, as read from a snapshot.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Snapshot {
    pub points: Vec<Vector3<f64>>,
    pub triangles: Vec<[u32; 3]>,
    pub scalars: Vec<(String, Vec<f64>)>,
    pub vectors: Vec<(String, Vec<Vector3<f64>>)>,
}

impl Snapshot {
    pub fn scalar(&self, name: &str) -> Option<&[f64]> {
        self.scalars
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_slice())
    }

    pub fn vector(&self, name: &str) -> Option<&[Vector3<f64>]> {
        self.vectors
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_slice())
    }

    /// "c, mu (scalars); u (vectors)" for error messages.
    pub fn array_names(&self) -> String {
        let join = |names: Vec<&str>| {
            if names.is_empty() {
                "none".to_string()
            } else {
                names.join(", ")
            }
        };
        format!(
            "{} (scalars); {} (vectors)",
            join(self.scalars.iter().map(|(n, _)| n.as_str()).collect()),
            join(self.vectors.iter().map(|(n, _)| n.as_str()).collect())
        )
    }
}

/// Reads a snapshot file; errors name the file.
pub fn read_vtu(path: &Path) -> Result<Snapshot, ToolError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| ToolError::Io(format!("reading {}: {e}", path.display())))?;
    parse_vtu(&text).map_err(|e| ToolError::Io(format!("{}: {e}", path.display())))
}

/// One XML tag of the file: `<name attrs>`, `</name>` or `<name attrs/>`.
struct Tag<'a> {
    name: &'a str,
    attrs: Vec<(&'a str, &'a str)>,
    close: bool,
    empty: bool,
}

impl Tag<'_> {
    fn attr(&self, key: &str) -> Option<&str> {
        self.attrs.iter().find(|(k, _)| *k == key).map(|(_, v)| *v)
    }
}

fn parse_tag(inner: &str) -> Result<Tag<'_>, String> {
    let close = inner.starts_with('/');
    let empty = inner.ends_with('/');
    let body = inner.trim_start_matches('/').trim_end_matches('/').trim();
    let (name, mut rest) = body
        .split_once(|c: char| c.is_ascii_whitespace())
        .unwrap_or((body, ""));
    let mut attrs = Vec::new();
    loop {
        rest = rest.trim_start();
        if rest.is_empty() {
            break;
        }
        let (key, after) = rest
            .split_once('=')
            .ok_or_else(|| format!("malformed attributes in <{name}>"))?;
        let after = after.trim_start();
        let quote = after
            .chars()
            .next()
            .filter(|q| *q == '"' || *q == '\'')
            .ok_or_else(|| format!("unquoted attribute {} in <{name}>", key.trim()))?;
        let (value, tail) = after[1..]
            .split_once(quote)
            .ok_or_else(|| format!("unterminated attribute {} in <{name}>", key.trim()))?;
        attrs.push((key.trim(), value));
        rest = tail;
    }
    Ok(Tag {
        name,
        attrs,
        close,
        empty,
    })
}

fn numbers(content: &str, what: &str) -> Result<Vec<f64>, String> {
    content
        .split_ascii_whitespace()
        .map(|tok| {
            tok.parse::<f64>()
                .map_err(|_| format!("{what}: '{tok}' is not a number"))
        })
        .collect()
}

fn indices(content: &str, what: &str) -> Result<Vec<u64>, String> {
    content
        .split_ascii_whitespace()
        .map(|tok| {
            tok.parse::<u64>()
                .map_err(|_| format!("{what}: '{tok}' is not a non-negative integer"))
        })
        .collect()
}

/// Parses the ASCII .vtu layout written by [`super::vtk::write_surface`]: one Piece,
/// Points with 3 components, triangle cells (connectivity, offsets, types = 5) and
/// point arrays with 1 or 3 components. The error says what is missing or unsupported.
pub fn parse_vtu(text: &str) -> Result<Snapshot, String> {
    let mut pos = 0;
    let mut section: Option<&str> = None;
    let mut grid_seen = false;
    let mut piece: Option<(usize, usize)> = None;
    let mut coords: Option<Vec<f64>> = None;
    let (mut connectivity, mut offsets, mut types) = (None, None, None);
    let mut point_arrays: Vec<(String, usize, Vec<f64>)> = Vec::new();
    while let Some(off) = text[pos..].find('<') {
        let start = pos + off;
        let rest = &text[start..];
        if rest.starts_with("<?") || rest.starts_with("<!--") {
            let close = if rest.starts_with("<?") { "?>" } else { "-->" };
            let len = rest.find(close).ok_or("unterminated <? or <!-- block")?;
            pos = start + len + close.len();
            continue;
        }
        let end = start + rest.find('>').ok_or("unterminated tag")?;
        let tag = parse_tag(&text[start + 1..end])?;
        pos = end + 1;
        if tag.close {
            if matches!(tag.name, "PointData" | "Points" | "Cells" | "CellData") {
                section = None;
            }
            continue;
        }
        match tag.name {
            "VTKFile" => {
                let kind = tag.attr("type").unwrap_or("(none)");
                if kind != "UnstructuredGrid" {
                    return Err(format!(
                        "VTK file type is {kind}, expected UnstructuredGrid (.vtu)"
                    ));
                }
                if tag.attr("compressor").is_some() {
                    return Err("compressed .vtu is not supported (expected ASCII)".into());
                }
                grid_seen = true;
            }
            "AppendedData" => {
                return Err(
                    "holds appended (binary) data; only ASCII .vtu as written by raftsweep-sim is supported"
                        .into(),
                );
            }
            "Piece" => {
                if piece.is_some() {
                    return Err("has several Pieces; only one is supported".into());
                }
                let count = |key: &str| {
                    tag.attr(key)
                        .and_then(|v| v.trim().parse::<usize>().ok())
                        .ok_or_else(|| format!("<Piece> lacks a valid {key}"))
                };
                piece = Some((count("NumberOfPoints")?, count("NumberOfCells")?));
            }
            "PointData" | "Points" | "Cells" | "CellData" if !tag.empty => {
                section = Some(tag.name);
            }
            "DataArray" => {
                let name = tag.attr("Name").unwrap_or("");
                let label = if name.is_empty() {
                    format!("unnamed DataArray in <{}>", section.unwrap_or("?"))
                } else {
                    format!("DataArray '{name}'")
                };
                let format = tag.attr("format").unwrap_or("(none)");
                if format != "ascii" {
                    return Err(format!(
                        "{label} has format=\"{format}\"; only ASCII .vtu as written by raftsweep-sim is supported"
                    ));
                }
                let components = match tag.attr("NumberOfComponents") {
                    None => 1,
                    Some(v) => v
                        .trim()
                        .parse::<usize>()
                        .map_err(|_| format!("{label}: bad NumberOfComponents '{v}'"))?,
                };
                let content = if tag.empty {
                    ""
                } else {
                    let len = text[pos..]
                        .find("</DataArray>")
                        .ok_or_else(|| format!("{label} is not closed by </DataArray>"))?;
                    let content = &text[pos..pos + len];
                    pos += len + "</DataArray>".len();
                    content
                };
                match section {
                    Some("Points") => {
                        if components != 3 {
                            return Err(format!("Points have {components} components, expected 3"));
                        }
                        coords = Some(numbers(content, "Points")?);
                    }
                    Some("Cells") => match name {
                        "connectivity" => connectivity = Some(indices(content, &label)?),
                        "offsets" => offsets = Some(indices(content, &label)?),
                        "types" => types = Some(indices(content, &label)?),
                        _ => {}
                    },
                    Some("PointData") => {
                        if name.is_empty() {
                            return Err("a point DataArray has no Name".into());
                        }
                        if components != 1 && components != 3 {
                            return Err(format!(
                                "{label} has {components} components; only scalars (1) and vectors (3) are supported"
                            ));
                        }
                        point_arrays.push((
                            name.to_string(),
                            components,
                            numbers(content, &label)?,
                        ));
                    }
                    // Cell data and stray arrays carry nothing the picture uses.
                    _ => {}
                }
            }
            _ => {}
        }
    }
    if !grid_seen {
        return Err("no <VTKFile type=\"UnstructuredGrid\"> (not a .vtu file)".into());
    }
    let (np, nc) = piece.ok_or("no <Piece> in the UnstructuredGrid")?;
    let coords = coords.ok_or("no <Points> array")?;
    if coords.len() != 3 * np {
        return Err(format!(
            "<Points> holds {} numbers, expected 3 × NumberOfPoints = {}",
            coords.len(),
            3 * np
        ));
    }
    let points: Vec<Vector3<f64>> = coords
        .chunks_exact(3)
        .map(|c| Vector3::new(c[0], c[1], c[2]))
        .collect();
    if let Some(k) = points.iter().position(|p| !p.iter().all(|x| x.is_finite())) {
        return Err(format!("point {k} has a non-finite coordinate"));
    }
    let connectivity = connectivity.ok_or("no Cells 'connectivity' array")?;
    let offsets = offsets.ok_or("no Cells 'offsets' array")?;
    if offsets.len() != nc {
        return Err(format!(
            "Cells 'offsets' holds {} values, expected NumberOfCells = {nc}",
            offsets.len()
        ));
    }
    if let Some(types) = &types {
        if types.len() != nc {
            return Err(format!(
                "Cells 'types' holds {} values, expected NumberOfCells = {nc}",
                types.len()
            ));
        }
        if let Some(k) = types.iter().position(|&t| t != 5) {
            return Err(format!(
                "cell {k} has VTK type {}; only triangles (type 5) are supported",
                types[k]
            ));
        }
    }
    if let Some(k) = (0..nc).find(|&k| offsets[k] != 3 * (k as u64 + 1)) {
        return Err(format!(
            "cell {k} is not a triangle (offsets must be 3, 6, 9, …); only triangles are supported"
        ));
    }
    if connectivity.len() != 3 * nc {
        return Err(format!(
            "Cells 'connectivity' holds {} indices, expected 3 × NumberOfCells = {}",
            connectivity.len(),
            3 * nc
        ));
    }
    if let Some(i) = connectivity.iter().find(|&&i| i >= np as u64) {
        return Err(format!(
            "Cells 'connectivity' refers to point {i}, but there are only {np} points"
        ));
    }
    if nc == 0 {
        return Err("has no triangles".into());
    }
    let triangles = connectivity
        .chunks_exact(3)
        .map(|t| [t[0] as u32, t[1] as u32, t[2] as u32])
        .collect();
    let mut snap = Snapshot {
        points,
        triangles,
        ..Default::default()
    };
    for (name, components, values) in point_arrays {
        if values.len() != components * np {
            return Err(format!(
                "DataArray '{name}' holds {} numbers, expected {components} × NumberOfPoints = {}",
                values.len(),
                components * np
            ));
        }
        if components == 1 {
            snap.scalars.push((name, values));
        } else {
            let v = values
                .chunks_exact(3)
                .map(|c| Vector3::new(c[0], c[1], c[2]))
                .collect();
            snap.vectors.push((name, v));
        }
    }
    Ok(snap)
}

/// What to draw.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    /// Width and height of the picture in pixels.
    pub size: u32,
    /// Direction from the surface's centre towards the viewer (any length but zero).
    pub view_from: Vector3<f64>,
    /// Point array to colour by.
    pub field: String,
    /// Point array (3 components) to draw as arrows; `None` for no arrows.
    pub vectors: Option<String>,
    /// About how many arrows to spread over the visible disc.
    pub arrows: usize,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            size: 800,
            view_from: Vector3::from(DEFAULT_VIEW_FROM),
            field: "c".into(),
            vectors: Some("u".into()),
            arrows: 400,
        }
    }
}

/// An 8-bit RGBA picture (straight alpha), rows top to bottom.
#[derive(Clone, Debug)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<u8>,
}

/// A picture and what the caller should tell the user about it.
#[derive(Clone, Debug)]
pub struct Rendered {
    pub image: Image,
    /// The colour map's range: [0, 1] for the phase field c, else the data range.
    pub range: (f64, f64),
    pub arrows_drawn: usize,
    /// Why no arrows were drawn, when none were.
    pub notes: Vec<String>,
}

/// Viridis at k/9, k = 0..9 (matplotlib's, perceptually uniform and colour-blind safe).
const VIRIDIS: [[f64; 3]; 10] = [
    [68.0, 1.0, 84.0],
    [72.0, 40.0, 120.0],
    [62.0, 74.0, 137.0],
    [49.0, 104.0, 142.0],
    [38.0, 130.0, 142.0],
    [31.0, 158.0, 137.0],
    [53.0, 183.0, 121.0],
    [110.0, 206.0, 88.0],
    [181.0, 222.0, 43.0],
    [253.0, 231.0, 37.0],
];

fn viridis(t: f64) -> [f64; 3] {
    if !t.is_finite() {
        return [128.0; 3];
    }
    let s = t.clamp(0.0, 1.0) * 9.0;
    let k = (s.floor() as usize).min(8);
    let f = s - k as f64;
    let (a, b) = (VIRIDIS[k], VIRIDIS[k + 1]);
    [0, 1, 2].map(|i| a[i] + f * (b[i] - a[i]))
}

/// [0, 1] for the phase field `c` (a CH solution overshoots [0, 1] a little; a fixed
/// range keeps pictures of different times comparable and c = ½ at mid-colour), the
/// data range for anything else (μ, a test field).
fn colour_range(name: &str, values: &[f64]) -> (f64, f64) {
    let finite = values.iter().copied().filter(|v| v.is_finite());
    let lo = finite.clone().fold(f64::INFINITY, f64::min);
    let hi = finite.fold(f64::NEG_INFINITY, f64::max);
    if !lo.is_finite() || (name == "c" && lo >= -0.25 && hi <= 1.25) {
        (0.0, 1.0)
    } else if hi - lo < 1e-12 * hi.abs().max(1.0) {
        (lo - 0.5, hi + 0.5)
    } else {
        (lo, hi)
    }
}

/// Orthographic camera: world point → (pixel x, pixel y, depth towards the viewer) in
/// the supersampled frame.
struct Camera {
    centre: Vector3<f64>,
    right: Vector3<f64>,
    up: Vector3<f64>,
    toward: Vector3<f64>,
    scale: f64,
    half: f64,
}

impl Camera {
    fn project(&self, p: &Vector3<f64>) -> [f64; 3] {
        let d = p - self.centre;
        [
            self.half + d.dot(&self.right) * self.scale,
            self.half - d.dot(&self.up) * self.scale,
            d.dot(&self.toward),
        ]
    }

    /// A tangent vector in pixels (screen y points down).
    fn project_vector(&self, v: &Vector3<f64>) -> [f64; 2] {
        [
            v.dot(&self.right) * self.scale,
            -v.dot(&self.up) * self.scale,
        ]
    }
}

/// Barycentric coordinates of pixel point (x, y) in a projected triangle.
#[inline]
fn barycentric(s: &[[f64; 3]; 3], x: f64, y: f64) -> Option<[f64; 3]> {
    let area =
        (s[1][0] - s[0][0]) * (s[2][1] - s[0][1]) - (s[2][0] - s[0][0]) * (s[1][1] - s[0][1]);
    if area.abs() < 1e-12 {
        return None;
    }
    let l0 = ((s[1][0] - x) * (s[2][1] - y) - (s[2][0] - x) * (s[1][1] - y)) / area;
    let l1 = ((s[2][0] - x) * (s[0][1] - y) - (s[0][0] - x) * (s[2][1] - y)) / area;
    Some([l0, l1, 1.0 - l0 - l1])
}

/// The supersampled frame: colour, coverage and the front-most triangle per sample.
struct Frame {
    n: usize,
    rgb: Vec<[f32; 3]>,
    covered: Vec<bool>,
    depth: Vec<f32>,
    tri: Vec<u32>,
}

impl Frame {
    /// Paints every sample within `radius` of the shape described by `dist` (a signed
    /// distance, ≤ 0 inside), looking only inside the bounding box.
    fn paint(&mut self, bbox: [f64; 4], colour: [f32; 3], dist: impl Fn(f64, f64) -> f64) {
        let n = self.n as f64;
        let x0 = bbox[0].floor().clamp(0.0, n) as usize;
        let x1 = bbox[2].ceil().clamp(0.0, n) as usize;
        let y0 = bbox[1].floor().clamp(0.0, n) as usize;
        let y1 = bbox[3].ceil().clamp(0.0, n) as usize;
        for j in y0..y1 {
            for i in x0..x1 {
                if dist(i as f64 + 0.5, j as f64 + 0.5) <= 0.0 {
                    let k = j * self.n + i;
                    self.rgb[k] = colour;
                    self.covered[k] = true;
                }
            }
        }
    }
}

/// Distance from p to the segment a–b.
fn segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((p[0] - a[0] - t * dx).powi(2) + (p[1] - a[1] - t * dy).powi(2)).sqrt()
}

/// Signed distance to a triangle (negative inside), exact enough for strokes.
fn triangle_distance(p: [f64; 2], t: &[[f64; 2]; 3]) -> f64 {
    let edge = (0..3)
        .map(|k| segment_distance(p, t[k], t[(k + 1) % 3]))
        .fold(f64::INFINITY, f64::min);
    let cross =
        |a: [f64; 2], b: [f64; 2]| (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]);
    let s = [cross(t[0], t[1]), cross(t[1], t[2]), cross(t[2], t[0])];
    let inside = s.iter().all(|&v| v >= 0.0) || s.iter().all(|&v| v <= 0.0);
    if inside { -edge } else { edge }
}

/// One arrow in supersampled pixels: centred on its sample point.
struct Arrow {
    tail: [f64; 2],
    neck: [f64; 2],
    head: [[f64; 2]; 3],
}

impl Arrow {
    fn new(centre: [f64; 2], v: [f64; 2], min_head: f64) -> Self {
        let len = (v[0] * v[0] + v[1] * v[1]).sqrt();
        let dir = [v[0] / len, v[1] / len];
        let normal = [-dir[1], dir[0]];
        let tail = [centre[0] - 0.5 * v[0], centre[1] - 0.5 * v[1]];
        let tip = [centre[0] + 0.5 * v[0], centre[1] + 0.5 * v[1]];
        let head_len = (0.35 * len).max(min_head).min(0.7 * len);
        let half_width = 0.5 * head_len;
        let base = [tip[0] - head_len * dir[0], tip[1] - head_len * dir[1]];
        Self {
            tail,
            neck: base,
            head: [
                tip,
                [
                    base[0] + half_width * normal[0],
                    base[1] + half_width * normal[1],
                ],
                [
                    base[0] - half_width * normal[0],
                    base[1] - half_width * normal[1],
                ],
            ],
        }
    }

    fn bbox(&self, pad: f64) -> [f64; 4] {
        let pts = [self.tail, self.head[0], self.head[1], self.head[2]];
        let min = |k: usize| pts.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min) - pad;
        let max = |k: usize| pts.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max) + pad;
        [min(0), min(1), max(0), max(1)]
    }

    /// Paints the arrow grown by `half_width` (the shaft is a stroke of that half-width).
    fn paint(&self, frame: &mut Frame, half_width: f64, grow: f64, colour: [f32; 3]) {
        let r = half_width + grow;
        frame.paint(self.bbox(r + 1.0), colour, |x, y| {
            let p = [x, y];
            let shaft = segment_distance(p, self.tail, self.neck) - r;
            let head = triangle_distance(p, &self.head) - grow;
            shaft.min(head)
        });
    }
}

/// Renders `snap` as described by `opts`.
pub fn render(snap: &Snapshot, opts: &RenderOptions) -> Result<Rendered, ToolError> {
    if !(16..=MAX_SIZE).contains(&opts.size) {
        return Err(ToolError::Usage(format!(
            "--size {} is out of range (16 to {MAX_SIZE} pixels)",
            opts.size
        )));
    }
    let ss = supersample(opts.size);
    let norm = opts.view_from.norm();
    if !(norm > 0.0) || !norm.is_finite() {
        return Err(ToolError::Usage(
            "--view-from must be a non-zero direction x,y,z".into(),
        ));
    }
    let field = snap.scalar(&opts.field).ok_or_else(|| {
        ToolError::Usage(format!(
            "no scalar point array '{}'; available: {}",
            opts.field,
            snap.array_names()
        ))
    })?;
    let mut notes = Vec::new();
    let vectors = match &opts.vectors {
        None => None,
        Some(_) if opts.arrows == 0 => None,
        Some(name) => match snap.vector(name) {
            Some(v) => Some((name.as_str(), v)),
            None if snap.scalar(name).is_some() => {
                return Err(ToolError::Usage(format!(
                    "--vectors {name}: '{name}' is a scalar array; vector arrays: {}",
                    snap.array_names()
                )));
            }
            None => {
                notes.push(format!(
                    "no vector point array '{name}': rendering without arrows"
                ));
                None
            }
        },
    };

    // Camera: centre and radius of the bounding sphere of the points.
    let (lo, hi) = snap.points.iter().fold(
        (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        ),
        |(lo, hi), p| (lo.inf(p), hi.sup(p)),
    );
    let centre = 0.5 * (lo + hi);
    let radius = snap
        .points
        .iter()
        .map(|p| (p - centre).norm())
        .fold(0.0, f64::max);
    let radius = if radius > 0.0 { radius } else { 1.0 };
    let toward = opts.view_from / norm;
    let world_up = if toward.z.abs() > 0.99 {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let right = world_up.cross(&toward).normalize();
    let up = toward.cross(&right);
    let n = opts.size as usize * ss;
    let cam = Camera {
        centre,
        right,
        up,
        toward,
        scale: FILL * n as f64 / radius,
        half: 0.5 * n as f64,
    };
    let light = (-0.45 * right + 0.55 * up + 0.70 * toward).normalize();

    // Vertex normals. On a sphere (every point within 2 % of the mean radius: the
    // vesicle) the exact radial normal, because Γ_h's cut triangles include slivers
    // whose averaged normals show up as facets in the shading. Otherwise area-weighted
    // facet normals, each turned away from the centre so the shading does not depend
    // on how the file orients its triangles.
    let mean_radius = snap.points.iter().map(|p| (p - centre).norm()).sum::<f64>()
        / snap.points.len().max(1) as f64;
    let sphere_like = mean_radius > 0.0
        && snap
            .points
            .iter()
            .all(|p| ((p - centre).norm() - mean_radius).abs() <= 0.02 * mean_radius);
    let mut normals = vec![Vector3::zeros(); snap.points.len()];
    for t in snap.triangles.iter().filter(|_| !sphere_like) {
        let [a, b, c] = t.map(|i| snap.points[i as usize]);
        let mut nf = (b - a).cross(&(c - a));
        if nf.dot(&((a + b + c) / 3.0 - centre)) < 0.0 {
            nf = -nf;
        }
        for &i in t {
            normals[i as usize] += nf;
        }
    }
    for (nv, p) in normals.iter_mut().zip(&snap.points) {
        *nv = nv
            .try_normalize(1e-300)
            .or_else(|| (p - centre).try_normalize(1e-300))
            .unwrap_or(toward);
    }

    // Pass 1: z-buffer, keeping the front-most triangle per sample.
    let screen: Vec<[f64; 3]> = snap.points.iter().map(|p| cam.project(p)).collect();
    let mut frame = Frame {
        n,
        rgb: vec![[0.0; 3]; n * n],
        covered: vec![false; n * n],
        depth: vec![f32::NEG_INFINITY; n * n],
        tri: vec![u32::MAX; n * n],
    };
    let nf = n as f64;
    for (ti, t) in snap.triangles.iter().enumerate() {
        let s = t.map(|i| screen[i as usize]);
        let x0 = s.iter().map(|v| v[0]).fold(f64::INFINITY, f64::min);
        let x1 = s.iter().map(|v| v[0]).fold(f64::NEG_INFINITY, f64::max);
        let y0 = s.iter().map(|v| v[1]).fold(f64::INFINITY, f64::min);
        let y1 = s.iter().map(|v| v[1]).fold(f64::NEG_INFINITY, f64::max);
        let (i0, i1) = ((x0 - 0.5).ceil().max(0.0), (x1 - 0.5).floor().min(nf - 1.0));
        let (j0, j1) = ((y0 - 0.5).ceil().max(0.0), (y1 - 0.5).floor().min(nf - 1.0));
        if i0 > i1 || j0 > j1 {
            continue;
        }
        for j in j0 as usize..=j1 as usize {
            for i in i0 as usize..=i1 as usize {
                let Some(l) = barycentric(&s, i as f64 + 0.5, j as f64 + 0.5) else {
                    continue;
                };
                // A hair of tolerance closes cracks along shared edges.
                if l.iter().any(|&v| v < -1e-9) {
                    continue;
                }
                let z = (l[0] * s[0][2] + l[1] * s[1][2] + l[2] * s[2][2]) as f32;
                let k = j * n + i;
                if z > frame.depth[k] {
                    frame.depth[k] = z;
                    frame.tri[k] = ti as u32;
                }
            }
        }
    }
    let interpolate = |k: usize, x: f64, y: f64| -> Option<([u32; 3], [f64; 3])> {
        let t = *snap.triangles.get(frame.tri[k] as usize)?;
        let s = t.map(|i| screen[i as usize]);
        let l = barycentric(&s, x, y)?.map(|v| v.clamp(0.0, 1.0));
        let sum = l[0] + l[1] + l[2];
        Some((t, l.map(|v| v / sum)))
    };

    // Pass 2: shade the visible samples.
    let range = colour_range(&opts.field, field);
    for k in 0..n * n {
        let (x, y) = ((k % n) as f64 + 0.5, (k / n) as f64 + 0.5);
        let Some((t, l)) = interpolate(k, x, y) else {
            continue;
        };
        let value: f64 = (0..3).map(|a| l[a] * field[t[a] as usize]).sum();
        let mut nrm: Vector3<f64> = (0..3).map(|a| l[a] * normals[t[a] as usize]).sum();
        nrm = nrm.try_normalize(1e-300).unwrap_or(toward);
        if nrm.dot(&toward) < 0.0 {
            nrm = -nrm;
        }
        let shade = AMBIENT + (1.0 - AMBIENT) * nrm.dot(&light).max(0.0);
        frame.rgb[k] =
            viridis((value - range.0) / (range.1 - range.0)).map(|ch| (ch * shade) as f32);
        frame.covered[k] = true;
    }

    // Arrows at a sunflower (Vogel) spiral over the visible disc: even spacing in the
    // picture, sampled where the z-buffer says the surface is in front.
    let mut arrows_drawn = 0;
    if let Some((name, field_u)) = vectors {
        let global_max = field_u
            .iter()
            .map(|v| v.norm())
            .filter(|m| m.is_finite())
            .fold(0.0, f64::max);
        if !(global_max > 0.0) {
            notes.push(format!(
                "vector field '{name}' is zero everywhere: rendering without arrows"
            ));
        } else {
            let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
            let disc = 0.96 * radius * cam.scale;
            let mut samples = Vec::new();
            for s in 0..opts.arrows {
                let r = disc * ((s as f64 + 0.5) / opts.arrows as f64).sqrt();
                let theta = s as f64 * golden;
                let (x, y) = (cam.half + r * theta.cos(), cam.half + r * theta.sin());
                let (i, j) = (x.floor(), y.floor());
                if !(i >= 0.0 && j >= 0.0 && i < nf && j < nf) {
                    continue;
                }
                let k = j as usize * n + i as usize;
                if let Some((t, l)) = interpolate(k, x, y) {
                    let v: Vector3<f64> = (0..3).map(|a| l[a] * field_u[t[a] as usize]).sum();
                    if v.iter().all(|c| c.is_finite()) {
                        samples.push(([x, y], v));
                    }
                }
            }
            let max = samples.iter().map(|(_, v)| v.norm()).fold(0.0, f64::max);
            let px = ss as f64 * (opts.size as f64 / 800.0).max(1.0);
            let length = ARROW_LENGTH * nf / max;
            let arrows: Vec<Arrow> = samples
                .iter()
                .filter(|(_, v)| v.norm() >= ARROW_CUTOFF * max)
                .filter_map(|(p, v)| {
                    let [dx, dy] = cam.project_vector(v);
                    let (dx, dy) = (dx / cam.scale * length, dy / cam.scale * length);
                    // Seen almost end-on near the limb: a dot, not an arrow.
                    (dx.hypot(dy) >= 2.0 * px).then(|| Arrow::new(*p, [dx, dy], 4.0 * px))
                })
                .collect();
            if arrows.is_empty() {
                notes.push(format!(
                    "vector field '{name}' has no visible arrows from this view: rendering without arrows"
                ));
            }
            // All outlines first, then all cores, so an outline never cuts a neighbour.
            for a in &arrows {
                a.paint(&mut frame, 1.0 * px, 0.8 * px, [25.0, 25.0, 30.0]);
            }
            for a in &arrows {
                a.paint(&mut frame, 1.0 * px, 0.0, [255.0, 255.0, 255.0]);
            }
            arrows_drawn = arrows.len();
        }
    }

    // Box-filter down; alpha is the covered share, colour the mean over covered samples.
    let size = opts.size as usize;
    let mut rgba = vec![0u8; size * size * 4];
    for j in 0..size {
        for i in 0..size {
            let (mut sum, mut count) = ([0.0; 3], 0usize);
            for dj in 0..ss {
                for di in 0..ss {
                    let k = (j * ss + dj) * n + i * ss + di;
                    if frame.covered[k] {
                        for (s, c) in sum.iter_mut().zip(frame.rgb[k]) {
                            *s += f64::from(c);
                        }
                        count += 1;
                    }
                }
            }
            let o = 4 * (j * size + i);
            if count > 0 {
                for ch in 0..3 {
                    rgba[o + ch] = (sum[ch] / count as f64).round().clamp(0.0, 255.0) as u8;
                }
                rgba[o + 3] = (255.0 * count as f64 / (ss * ss) as f64).round() as u8;
            }
        }
    }
    Ok(Rendered {
        image: Image {
            width: opts.size,
            height: opts.size,
            rgba,
        },
        range,
        arrows_drawn,
        notes,
    })
}

/// Encodes the picture as an 8-bit RGBA PNG.
pub fn encode_png(image: &Image) -> Result<Vec<u8>, png::EncodingError> {
    let mut buf = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut buf, image.width, image.height);
        encoder.set_color(png::ColorType::Rgba);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(&image.rgba)?;
        writer.finish()?;
    }
    Ok(buf)
}

/// Parses `x,y,z`.
pub fn parse_direction(text: &str) -> Result<Vector3<f64>, ToolError> {
    let parts: Vec<Option<f64>> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect();
    match parts.as_slice() {
        [Some(x), Some(y), Some(z)] => Ok(Vector3::new(*x, *y, *z)),
        _ => Err(ToolError::Usage(format!(
            "--view-from '{text}': expected three numbers x,y,z"
        ))),
    }
}

/// `raftsweep-sim render`: reads the snapshot, renders it, writes the PNG and reports
/// on stderr what was drawn.
pub fn cli(snapshot: &Path, out: &Path, opts: &RenderOptions) -> Result<(), ToolError> {
    let snap = read_vtu(snapshot)?;
    let rendered = render(&snap, opts).map_err(|e| match e {
        ToolError::Usage(m) => ToolError::Usage(format!("{}: {m}", snapshot.display())),
        other => other,
    })?;
    for note in &rendered.notes {
        eprintln!("note: {}: {note}", snapshot.display());
    }
    let bytes = encode_png(&rendered.image)
        .map_err(|e| ToolError::Io(format!("encoding {}: {e}", out.display())))?;
    std::fs::write(out, bytes)
        .map_err(|e| ToolError::Io(format!("writing {}: {e}", out.display())))?;
    eprintln!(
        "wrote {} ({}×{} px, {} = {:.3}…{:.3}, {} arrows)",
        out.display(),
        opts.size,
        opts.size,
        opts.field,
        rendered.range.0,
        rendered.range.1,
        rendered.arrows_drawn
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::discretization::SurfaceP1;
    use crate::io::vtk::write_surface;
    use crate::levelset::Sphere;

    /// A level-2 sphere with c = z and, optionally, the rigid rotation u = e_z × x.
    fn synthetic(with_u: bool) -> (SurfaceP1, String) {
        let fe = SurfaceP1::new(2, Sphere::unit());
        let c: Vec<f64> = fe.mesh.vertices.iter().map(|x| x.z).collect();
        let u: Vec<Vector3<f64>> = fe
            .cut
            .points
            .iter()
            .map(|p| Vector3::z().cross(&p.x))
            .collect();
        let vectors: &[(&str, &[Vector3<f64>])] = if with_u { &[("u", &u)] } else { &[] };
        let mut buf = vec![];
        write_surface(&mut buf, &fe.cut, &[("c", &c), ("mu", &c)], vectors).unwrap();
        (fe, String::from_utf8(buf).unwrap())
    }

    fn decode(bytes: &[u8]) -> (png::OutputInfo, Vec<u8>) {
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        buf.truncate(info.buffer_size());
        (info, buf)
    }

    #[test]
    fn the_parser_reads_back_what_the_writer_wrote() {
        let (fe, text) = synthetic(true);
        let snap = parse_vtu(&text).unwrap();
        assert_eq!(snap.points.len(), fe.cut.points.len());
        for (p, q) in snap.points.iter().zip(&fe.cut.points) {
            assert_eq!(*p, q.x);
        }
        let tris: Vec<[u32; 3]> = fe.cut.facets.iter().map(|f| f.points).collect();
        assert_eq!(snap.triangles, tris);
        let c: Vec<f64> = fe.mesh.vertices.iter().map(|x| x.z).collect();
        let expect: Vec<f64> = fe.cut.points.iter().map(|p| p.interpolate(&c)).collect();
        assert_eq!(snap.scalar("c").unwrap(), expect.as_slice());
        assert_eq!(snap.scalars.len(), 2);
        let u = snap.vector("u").unwrap();
        for (v, p) in u.iter().zip(&fe.cut.points) {
            assert_eq!(*v, Vector3::z().cross(&p.x));
        }
    }

    #[test]
    fn broken_or_foreign_files_are_rejected_with_a_reason() {
        let (_, text) = synthetic(false);
        let cases = [
            (
                text.replace("UnstructuredGrid\" version", "PolyData\" version"),
                "PolyData",
            ),
            (
                text.replace("format=\"ascii\"", "format=\"binary\""),
                "format=\"binary\"",
            ),
            (text.replace("Name=\"offsets\"", "Name=\"offs\""), "offsets"),
            (text.replacen("\n5\n", "\n9\n", 1), "type 9"),
            (
                text.replace("NumberOfCells=\"", "NumberOfCells=\"1"),
                "NumberOfCells",
            ),
            (text[..text.len() / 2].to_string(), ""),
            ("hello".to_string(), "not a .vtu"),
            (String::new(), "not a .vtu"),
        ];
        for (bad, needle) in cases {
            let err = parse_vtu(&bad).unwrap_err();
            assert!(err.contains(needle), "{err:?} should mention {needle:?}");
            assert!(!err.contains('\n'));
        }
    }

    #[test]
    fn a_rendered_sphere_has_colour_background_and_arrows() {
        let (_, text) = synthetic(true);
        let snap = parse_vtu(&text).unwrap();
        let opts = RenderOptions {
            size: 120,
            arrows: 80,
            ..Default::default()
        };
        let rendered = render(&snap, &opts).unwrap();
        assert!(rendered.notes.is_empty(), "{:?}", rendered.notes);
        assert!(rendered.arrows_drawn > 20, "{}", rendered.arrows_drawn);
        assert_eq!(rendered.range, (-1.0, 1.0));
        let (info, px) = decode(&encode_png(&rendered.image).unwrap());
        assert_eq!((info.width, info.height), (120, 120));
        assert_eq!(info.color_type, png::ColorType::Rgba);
        let pixel = |i: usize, j: usize| &px[4 * (j * 120 + i)..4 * (j * 120 + i) + 4];
        // Corners are transparent background, the centre is opaque surface.
        assert_eq!(pixel(0, 0)[3], 0);
        assert_eq!(pixel(119, 119)[3], 0);
        assert_eq!(pixel(60, 60)[3], 255);
        let inside = |i: usize, j: usize| {
            let (x, y) = (i as f64 - 59.5, j as f64 - 59.5);
            x.hypot(y) < 0.8 * FILL * 120.0
        };
        let disc: Vec<&[u8]> = (0..120 * 120)
            .filter(|k| inside(k % 120, k / 120))
            .map(|k| pixel(k % 120, k / 120))
            .collect();
        // The phase field keeps the fixed range; c = z overshoots it, so the data range.
        assert_eq!(colour_range("c", &[0.2, 0.9]), (0.0, 1.0));
        assert_eq!(colour_range("mu", &[0.01, 0.03]), (0.01, 0.03));
        // c = z spans the colour map: both a violet-ish and a yellow-green-ish pixel.
        assert!(disc.iter().any(|p| p[2] > p[1] && p[2] > 60 && p[3] == 255));
        assert!(disc.iter().any(|p| p[1] > 150 && p[2] < 100 && p[3] == 255));
        // Viridis never comes near white: white pixels on the disc are arrows.
        let white = disc
            .iter()
            .filter(|p| p[..3].iter().all(|&c| c > 220))
            .count();
        assert!(white > 30, "{white} arrow pixels");
    }

    #[test]
    fn without_a_vector_field_there_are_no_arrows_and_a_note_says_why() {
        let (_, text) = synthetic(false);
        let snap = parse_vtu(&text).unwrap();
        let opts = RenderOptions {
            size: 64,
            ..Default::default()
        };
        let rendered = render(&snap, &opts).unwrap();
        assert_eq!(rendered.arrows_drawn, 0);
        assert!(rendered.notes[0].contains("no vector point array 'u'"));
        assert!(
            !rendered
                .image
                .rgba
                .chunks(4)
                .any(|p| p[3] > 0 && p[..3].iter().all(|&c| c > 220))
        );
        // A zero field is treated the same way.
        let mut snap = snap;
        snap.vectors
            .push(("u".into(), vec![Vector3::zeros(); snap.points.len()]));
        let rendered = render(&snap, &opts).unwrap();
        assert_eq!(rendered.arrows_drawn, 0);
        assert!(rendered.notes[0].contains("zero everywhere"));
    }

    #[test]
    fn unknown_fields_and_bad_options_are_usage_errors() {
        let (_, text) = synthetic(false);
        let snap = parse_vtu(&text).unwrap();
        let bad = |opts: RenderOptions| match render(&snap, &opts) {
            Err(ToolError::Usage(m)) => m,
            other => panic!("expected a usage error, got {other:?}"),
        };
        let m = bad(RenderOptions {
            field: "phi".into(),
            ..Default::default()
        });
        assert!(m.contains("'phi'") && m.contains("c, mu"), "{m}");
        bad(RenderOptions {
            vectors: Some("mu".into()),
            ..Default::default()
        });
        bad(RenderOptions {
            size: 3,
            ..Default::default()
        });
        bad(RenderOptions {
            view_from: Vector3::zeros(),
            ..Default::default()
        });
        assert!(parse_direction("1,2").is_err());
        assert_eq!(
            parse_direction("-1, 0,2").unwrap(),
            Vector3::new(-1.0, 0.0, 2.0)
        );
    }
}
