//! `raftsweep-sim render`: a PNG picture of one snapshot, for the README and for a
//! quick look at a run without ParaView.
//!
//! The picture is an orthographic view of the surface from a chosen direction. The
//! front-most triangle per sample comes from a z-buffer; the scalar field is
//! interpolated linearly inside it (it is P1 on Γ_h) and colour-mapped with viridis
//! (l_d, c = 0: dark blue-violet → l_o, c = 1: yellow) under Lambert shading; a
//! tangential vector field is drawn as white arrows with a dark outline, which stay
//! visible at both ends of the colour map. Everything is drawn at [`supersample`]×
//! and box-filtered down, which anti-aliases the silhouette and the arrows; the
//! background is transparent so the picture sits on light and dark pages. Over the
//! finished picture go a colour bar with its end values in the bottom margin and the
//! snapshot's time at the top left, in margins the framing keeps free of the surface.
//! Orthographic rather than perspective: the whole vesicle is in view either way, and
//! a parallel projection needs no camera distance option.

use crate::ToolError;
use crate::raster::{Arrow, Frame, Image, barycentric};
use crate::vtu::{self, Snapshot};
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
/// Arrow core and outline colours.
const ARROW_WHITE: [f32; 3] = [255.0, 255.0, 255.0];
const ARROW_OUTLINE: [f32; 3] = [25.0, 25.0, 30.0];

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
    /// The snapshot's time in s for the label at the top left; `None`: no label.
    pub time_s: Option<f64>,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            size: 800,
            view_from: Vector3::from(DEFAULT_VIEW_FROM),
            field: "c".into(),
            vectors: Some("u".into()),
            arrows: 400,
            time_s: None,
        }
    }
}

/// A picture and what the caller should tell the user about it.
#[derive(Clone, Debug)]
pub struct Rendered {
    pub image: crate::raster::Image,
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

/// Viridis at t ∈ [0, 1] (clamped), linear between the table's entries; grey for NaN.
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

/// Orthographic camera framing a point cloud: world point → (x, y, depth towards the
/// viewer) in a frame of `n` × `n` samples.
struct Camera {
    centre: Vector3<f64>,
    /// Radius of the points' bounding sphere about `centre`.
    radius: f64,
    right: Vector3<f64>,
    up: Vector3<f64>,
    toward: Vector3<f64>,
    /// Samples per world unit.
    scale: f64,
    /// The frame's centre in samples.
    half: f64,
}

impl Camera {
    /// Looks at the centre of the points' bounding box from direction `view_from`
    /// (non-zero), world z up (y when looking along z), the bounding sphere filling
    /// [`FILL`] of the frame's width.
    fn framing(points: &[Vector3<f64>], view_from: Vector3<f64>, n: usize) -> Self {
        let (lo, hi) = points.iter().fold(
            (
                Vector3::repeat(f64::INFINITY),
                Vector3::repeat(f64::NEG_INFINITY),
            ),
            |(lo, hi), p| (lo.inf(p), hi.sup(p)),
        );
        let centre = 0.5 * (lo + hi);
        let radius = points
            .iter()
            .map(|p| (p - centre).norm())
            .fold(0.0, f64::max);
        let radius = if radius > 0.0 { radius } else { 1.0 };
        let toward = view_from.normalize();
        let world_up = if toward.z.abs() > 0.99 {
            Vector3::y()
        } else {
            Vector3::z()
        };
        let right = world_up.cross(&toward).normalize();
        let up = toward.cross(&right);
        Self {
            centre,
            radius,
            right,
            up,
            toward,
            scale: FILL * n as f64 / radius,
            half: 0.5 * n as f64,
        }
    }

    fn project(&self, p: &Vector3<f64>) -> [f64; 3] {
        let d = p - self.centre;
        [
            self.half + d.dot(&self.right) * self.scale,
            self.half - d.dot(&self.up) * self.scale,
            d.dot(&self.toward),
        ]
    }

    /// A tangent vector in samples (screen y points down).
    fn project_vector(&self, v: &Vector3<f64>) -> [f64; 2] {
        [
            v.dot(&self.right) * self.scale,
            -v.dot(&self.up) * self.scale,
        ]
    }

    /// The light: from the upper left, in front.
    fn light(&self) -> Vector3<f64> {
        (-0.45 * self.right + 0.55 * self.up + 0.70 * self.toward).normalize()
    }
}

/// Unit normals per point. On a sphere (every point within 2 % of the mean distance
/// from `centre`: the vesicle) the exact radial normal, because Γ_h's cut triangles
/// include slivers whose averaged normals show up as facets in the shading. Otherwise
/// area-weighted facet normals, each turned away from the centre so the shading does
/// not depend on how the file orients its triangles.
fn vertex_normals(
    snap: &Snapshot,
    centre: Vector3<f64>,
    fallback: Vector3<f64>,
) -> Vec<Vector3<f64>> {
    let mean_radius = snap.points.iter().map(|p| (p - centre).norm()).sum::<f64>()
        / snap.points.len().max(1) as f64;
    let sphere_like = mean_radius > 0.0
        && snap
            .points
            .iter()
            .all(|p| ((p - centre).norm() - mean_radius).abs() <= 0.02 * mean_radius);
    let mut normals = vec![Vector3::zeros(); snap.points.len()];
    if !sphere_like {
        for t in &snap.triangles {
            let [a, b, c] = t.map(|i| snap.points[i as usize]);
            let mut nf = (b - a).cross(&(c - a));
            if nf.dot(&((a + b + c) / 3.0 - centre)) < 0.0 {
                nf = -nf;
            }
            for &i in t {
                normals[i as usize] += nf;
            }
        }
    }
    for (nv, p) in normals.iter_mut().zip(&snap.points) {
        *nv = nv
            .try_normalize(1e-300)
            .or_else(|| (p - centre).try_normalize(1e-300))
            .unwrap_or(fallback);
    }
    normals
}

/// The surface as seen through the camera after the depth pass: which triangle, and
/// where in it, lies under a point of the frame.
struct View<'a> {
    snap: &'a Snapshot,
    screen: Vec<[f64; 3]>,
    frame: Frame,
}

impl View<'_> {
    /// The front triangle at sample `k` and the clamped barycentric coordinates of
    /// (x, y) in it.
    fn locate(&self, k: usize, x: f64, y: f64) -> Option<([u32; 3], [f64; 3])> {
        let t = self.snap.triangles[self.frame.front_triangle(k)?];
        let s = t.map(|i| self.screen[i as usize]);
        let l = barycentric(&s, x, y)?.map(|v| v.clamp(0.0, 1.0));
        let sum = l[0] + l[1] + l[2];
        Some((t, l.map(|v| v / sum)))
    }

    /// Colours every visible sample by `field` within `range`, shaded by the light.
    fn shade(&mut self, cam: &Camera, field: &[f64], normals: &[Vector3<f64>], range: (f64, f64)) {
        let n = self.frame.n;
        let light = cam.light();
        for k in 0..n * n {
            let (x, y) = ((k % n) as f64 + 0.5, (k / n) as f64 + 0.5);
            let Some((t, l)) = self.locate(k, x, y) else {
                continue;
            };
            let value: f64 = (0..3).map(|a| l[a] * field[t[a] as usize]).sum();
            let nrm: Vector3<f64> = (0..3).map(|a| l[a] * normals[t[a] as usize]).sum();
            let mut nrm = nrm.try_normalize(1e-300).unwrap_or(cam.toward);
            if nrm.dot(&cam.toward) < 0.0 {
                nrm = -nrm;
            }
            let brightness = AMBIENT + (1.0 - AMBIENT) * nrm.dot(&light).max(0.0);
            let colour = viridis((value - range.0) / (range.1 - range.0));
            self.frame.set(k, colour.map(|ch| (ch * brightness) as f32));
        }
    }

    /// Samples the vector field at `count` points of a sunflower (Vogel) spiral over
    /// the visible disc — even spacing in the picture — wherever the surface is in
    /// front, and returns (position, vector) of the finite samples.
    fn sample_vectors(
        &self,
        cam: &Camera,
        field: &[Vector3<f64>],
        count: usize,
    ) -> Vec<([f64; 2], Vector3<f64>)> {
        let n = self.frame.n;
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let disc = 0.96 * cam.radius * cam.scale;
        let mut samples = Vec::new();
        for s in 0..count {
            let r = disc * ((s as f64 + 0.5) / count as f64).sqrt();
            let theta = s as f64 * golden;
            let (x, y) = (cam.half + r * theta.cos(), cam.half + r * theta.sin());
            let (i, j) = (x.floor(), y.floor());
            if !(i >= 0.0 && j >= 0.0 && i < n as f64 && j < n as f64) {
                continue;
            }
            let k = j as usize * n + i as usize;
            if let Some((t, l)) = self.locate(k, x, y) {
                let v: Vector3<f64> = (0..3).map(|a| l[a] * field[t[a] as usize]).sum();
                if v.iter().all(|c| c.is_finite()) {
                    samples.push(([x, y], v));
                }
            }
        }
        samples
    }
}

/// Arrows for the samples, the longest [`ARROW_LENGTH`] of the picture's width;
/// `px` is one output pixel (at 800 px or less) in samples.
fn arrows(cam: &Camera, samples: &[([f64; 2], Vector3<f64>)], n: usize, px: f64) -> Vec<Arrow> {
    let max = samples.iter().map(|(_, v)| v.norm()).fold(0.0, f64::max);
    let length = ARROW_LENGTH * n as f64 / max;
    samples
        .iter()
        .filter(|(_, v)| v.norm() >= ARROW_CUTOFF * max)
        .filter_map(|(p, v)| {
            let [dx, dy] = cam.project_vector(v);
            let (dx, dy) = (dx / cam.scale * length, dy / cam.scale * length);
            // Seen almost end-on near the limb: a dot, not an arrow.
            (dx.hypot(dy) >= 2.0 * px).then(|| Arrow::new(*p, [dx, dy], 4.0 * px))
        })
        .collect()
}

/// The arrays a picture draws.
struct Fields<'a> {
    /// Colours the surface.
    scalar: &'a [f64],
    /// Name and values of the field drawn as arrows, if any.
    vectors: Option<(&'a str, &'a [Vector3<f64>])>,
}

/// Checks the options against the snapshot: the field to colour by, and the vector
/// field to draw, if any, with a note when there is none to draw.
fn select_fields<'a>(
    snap: &'a Snapshot,
    opts: &'a RenderOptions,
    notes: &mut Vec<String>,
) -> Result<Fields<'a>, ToolError> {
    if !(16..=MAX_SIZE).contains(&opts.size) {
        return Err(ToolError::Usage(format!(
            "--size {} is out of range (16 to {MAX_SIZE} pixels)",
            opts.size
        )));
    }
    if let Some(t) = opts.time_s
        && !(t.is_finite() && t >= 0.0)
    {
        return Err(ToolError::Usage(format!(
            "--time {t}: expected a time in s, 0 or more"
        )));
    }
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
    Ok(Fields {
        scalar: field,
        vectors,
    })
}

/// Renders `snap` as described by `opts`.
pub fn render(snap: &Snapshot, opts: &RenderOptions) -> Result<Rendered, ToolError> {
    let mut notes = Vec::new();
    let Fields {
        scalar: field,
        vectors,
    } = select_fields(snap, opts, &mut notes)?;
    let ss = supersample(opts.size);
    let n = opts.size as usize * ss;
    let cam = Camera::framing(&snap.points, opts.view_from, n);
    let normals = vertex_normals(snap, cam.centre, cam.toward);

    let mut view = View {
        snap,
        screen: snap.points.iter().map(|p| cam.project(p)).collect(),
        frame: Frame::new(n),
    };
    view.frame.depth_pass(&view.screen, &snap.triangles);
    let range = colour_range(&opts.field, field);
    view.shade(&cam, field, &normals, range);

    let mut arrows_drawn = 0;
    if let Some((name, field_u)) = vectors {
        let largest = field_u
            .iter()
            .map(|v| v.norm())
            .filter(|m| m.is_finite())
            .fold(0.0, f64::max);
        if !(largest > 0.0) {
            notes.push(format!(
                "vector field '{name}' is zero everywhere: rendering without arrows"
            ));
        } else {
            let samples = view.sample_vectors(&cam, field_u, opts.arrows);
            let px = ss as f64 * (opts.size as f64 / 800.0).max(1.0);
            let arrows = arrows(&cam, &samples, n, px);
            if arrows.is_empty() {
                notes.push(format!(
                    "vector field '{name}' has no visible arrows from this view: rendering without arrows"
                ));
            }
            // All outlines first, then all cores, so an outline never cuts a neighbour.
            for a in &arrows {
                a.paint(&mut view.frame, px, 0.8 * px, ARROW_OUTLINE);
            }
            for a in &arrows {
                a.paint(&mut view.frame, px, 0.0, ARROW_WHITE);
            }
            arrows_drawn = arrows.len();
        }
    }
    let mut image = view.frame.downsample(ss);
    draw_colour_bar(&mut image, &bar_labels(&opts.field, range))?;
    if let Some(t) = opts.time_s {
        let s = f64::from(opts.size);
        let label = format!("t = {} s", significant(t, 6));
        draw_text(
            &mut image,
            &label,
            s / 32.0,
            0.03 * s,
            Align::Left,
            0.05 * s,
        )?;
    }
    Ok(Rendered {
        image,
        range,
        arrows_drawn,
        notes,
    })
}

/// Text colour: near white with a dark outline ([`ARROW_OUTLINE`]), like the arrows, so
/// it reads on light and dark pages.
const TEXT_WHITE: [f32; 3] = [250.0, 250.0, 250.0];
/// Text smaller than this many pixels is left out (pictures under 400 px get the bar
/// without its labels, under 320 px no time label): outlined text smaller reads as smudge.
const MIN_TEXT_PX: f64 = 10.0;

/// The colour bar's pixels [x0, x1) × [y0, y1) in a picture of `size` pixels: 40 % of
/// the width, centred, in the bottom 6 % that the framing ([`FILL`]) keeps free of the
/// surface.
pub fn colour_bar_box(size: u32) -> [i64; 4] {
    let s = f64::from(size);
    let half = (0.008 * s).max(1.0);
    let y1 = ((0.97 * s + half).round() as i64).min(i64::from(size) - 1);
    let y0 = ((0.97 * s - half).round() as i64).min(y1 - 1);
    [(0.3 * s).round() as i64, (0.7 * s).round() as i64, y0, y1]
}

/// The labels of the colour bar's ends: the phases for the phase field on its fixed
/// range (c = 0 is l_d, c = 1 is l_o), else the field's name and the range's values.
fn bar_labels(field: &str, range: (f64, f64)) -> [String; 2] {
    if field == "c" && range == (0.0, 1.0) {
        ["c = 0 (l_d)".into(), "c = 1 (l_o)".into()]
    } else {
        [
            format!("{field} = {}", significant(range.0, 3)),
            significant(range.1, 3),
        ]
    }
}

/// `v` to `digits` significant digits without trailing zeros, with a true minus sign;
/// in e-notation outside [10⁻³, 10⁶).
fn significant(v: f64, digits: usize) -> String {
    let trim = |t: &str| {
        if t.contains('.') {
            t.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            t.to_string()
        }
    };
    let a = v.abs();
    let text = if a == 0.0 || !a.is_finite() {
        format!("{}", if a == 0.0 { 0.0 } else { v })
    } else if (1e-3..1e6).contains(&a) {
        let decimals = (digits as i32 - 1 - a.log10().floor() as i32).max(0) as usize;
        trim(&format!("{v:.decimals$}"))
    } else {
        let t = format!("{v:.*e}", digits.saturating_sub(1));
        let (mantissa, exponent) = t.split_once('e').unwrap_or((&t, "0"));
        format!("{}e{exponent}", trim(mantissa))
    };
    text.replace('-', "−")
}

/// The colour bar: the colour map from the range's low end (left) to its high end,
/// unshaded, in a dark frame, and its end labels beside it.
fn draw_colour_bar(image: &mut Image, labels: &[String; 2]) -> Result<(), ToolError> {
    let [x0, x1, y0, y1] = colour_bar_box(image.width);
    let s = f64::from(image.width);
    let frame = ((s / 800.0).round() as i64).max(1);
    for y in y0 - frame..y1 + frame {
        for x in x0 - frame..x1 + frame {
            image.blend(x, y, ARROW_OUTLINE, 1.0);
        }
    }
    for x in x0..x1 {
        let colour = viridis((x - x0) as f64 / (x1 - x0 - 1).max(1) as f64).map(|c| c as f32);
        for y in y0..y1 {
            image.blend(x, y, colour, 1.0);
        }
    }
    let (gap, mid) = (0.015 * s, 0.5 * (y0 + y1) as f64);
    draw_text(
        image,
        &labels[0],
        s / 40.0,
        x0 as f64 - gap,
        Align::Right,
        mid,
    )?;
    draw_text(
        image,
        &labels[1],
        s / 40.0,
        x1 as f64 + gap,
        Align::Left,
        mid,
    )
}

/// Which end of a text's ink sits at the anchor.
#[derive(Clone, Copy)]
enum Align {
    Left,
    Right,
}

/// The coverage (x, y, 0 to 1) of `text` set in the embedded font at `px` pixels (the
/// size [`crate::plot::font`] means), baseline at y = 0. Laid out here with ab_glyph
/// because plotters' own drawing leaves out each glyph's side bearing (uneven spacing).
fn text_ink(text: &str, px: f64) -> Result<Vec<(i64, i64, f32)>, ToolError> {
    use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};
    let font = FontRef::try_from_slice(crate::plot::PNG_FONT)
        .map_err(|e| ToolError::Io(format!("the embedded font: {e}")))?;
    let font = font.as_scaled(PxScale::from((1.24 * px) as f32));
    let (mut pen, mut prev, mut out) = (0f32, None, Vec::new());
    for c in text.chars() {
        let id = font.glyph_id(c);
        if let Some(p) = prev {
            pen += font.kern(p, id);
        }
        let glyph = id.with_scale_and_position(font.scale(), point(pen, 0.0));
        if let Some(outline) = font.outline_glyph(glyph) {
            let min = outline.px_bounds().min;
            outline.draw(|x, y, a| {
                let (x, y) = (min.x as i64 + i64::from(x), min.y as i64 + i64::from(y));
                out.push((x, y, a.clamp(0.0, 1.0)));
            });
        }
        pen += font.h_advance(id);
        prev = Some(id);
    }
    Ok(out)
}

/// Draws `text` in the embedded font at `px` pixels: its ink starting (`Left`) or
/// ending (`Right`) at `x`, its capitals centred on `y`; in [`TEXT_WHITE`] with a dark
/// outline. Nothing below [`MIN_TEXT_PX`]. Rejected: drawing it with plotters' bitmap
/// backend, which has no alpha channel (the background is transparent).
fn draw_text(
    image: &mut Image,
    text: &str,
    px: f64,
    x: f64,
    align: Align,
    y: f64,
) -> Result<(), ToolError> {
    if px < MIN_TEXT_PX {
        return Ok(());
    }
    let glyphs = text_ink(text, px)?;
    let bounds = |points: &[(i64, i64, f32)], min_alpha: f32| {
        points.iter().filter(|p| p.2 > min_alpha).fold(
            (i64::MAX, i64::MIN, i64::MAX, i64::MIN),
            |(x0, x1, y0, y1), &(x, y, _)| (x0.min(x), x1.max(x), y0.min(y), y1.max(y)),
        )
    };
    let (gx0, gx1, gy0, gy1) = bounds(&glyphs, 0.0);
    let (_, _, cap_top, cap_bottom) = bounds(&text_ink("H", px)?, 0.5);
    if gx0 > gx1 || cap_top > cap_bottom {
        return Ok(());
    }
    let dx = match align {
        Align::Left => x - gx0 as f64,
        Align::Right => x - (gx1 + 1) as f64,
    }
    .round() as i64;
    let dy = (y - 0.5 * (cap_top + cap_bottom + 1) as f64).round() as i64;
    // Coverage on a local grid with room for the outline, then the outline as the
    // coverage's maximum over a disc of radius r.
    let r = ((px / 16.0).round() as i64).max(1);
    let (w, h) = (gx1 - gx0 + 1 + 2 * r, gy1 - gy0 + 1 + 2 * r);
    let at = |x: i64, y: i64| ((y - gy0 + r) * w + (x - gx0 + r)) as usize;
    let mut core = vec![0f32; (w * h) as usize];
    for &(x, y, a) in glyphs.iter().filter(|p| p.2 > 0.0) {
        let k = at(x, y);
        core[k] = core[k].max(a);
    }
    let disc: Vec<(i64, i64)> = (-r..=r)
        .flat_map(|oy| (-r..=r).map(move |ox| (ox, oy)))
        .filter(|(ox, oy)| ((ox * ox + oy * oy) as f64) <= (r as f64 + 0.5).powi(2))
        .collect();
    let mut halo = vec![0f32; core.len()];
    for j in 0..h {
        for i in 0..w {
            let mut m = 0f32;
            for &(ox, oy) in &disc {
                let (si, sj) = (i + ox, j + oy);
                if si >= 0 && sj >= 0 && si < w && sj < h {
                    m = m.max(core[(sj * w + si) as usize]);
                }
            }
            halo[(j * w + i) as usize] = m;
        }
    }
    let (ox, oy) = (gx0 - r + dx, gy0 - r + dy);
    for j in 0..h {
        for i in 0..w {
            let k = (j * w + i) as usize;
            image.blend(ox + i, oy + j, ARROW_OUTLINE, halo[k]);
            image.blend(ox + i, oy + j, TEXT_WHITE, core[k]);
        }
    }
    Ok(())
}

/// The time a snapshot's name holds, as `run` names them: `c_t<T>s.vtu` (T in s, as Rust
/// prints an f64, so it reads back exactly); `None` for any other name.
pub fn time_from_name(path: &Path) -> Option<f64> {
    let stem = path.file_stem()?.to_str()?;
    let (_, t) = stem.rsplit_once("_t")?;
    let t: f64 = t.strip_suffix('s')?.parse().ok()?;
    (t.is_finite() && t >= 0.0).then_some(t)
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
    let snap = vtu::read(snapshot)?;
    // The solver's .vtu holds no time (no FieldData); `run` puts it in the name.
    let mut opts = opts.clone();
    if opts.time_s.is_none() {
        opts.time_s = time_from_name(snapshot);
        if opts.time_s.is_none() {
            eprintln!(
                "note: {}: no time label: the name does not hold the time (c_t<T>s.vtu, as \
                 run writes it) and --time is not given",
                snapshot.display()
            );
        }
    }
    let opts = &opts;
    let rendered = render(&snap, opts).map_err(|e| match e {
        ToolError::Usage(m) => ToolError::Usage(format!("{}: {m}", snapshot.display())),
        other => other,
    })?;
    for note in &rendered.notes {
        eprintln!("note: {}: {note}", snapshot.display());
    }
    let bytes = rendered
        .image
        .encode_png()
        .map_err(|e| ToolError::Io(format!("encoding {}: {e}", out.display())))?;
    std::fs::write(out, bytes)
        .map_err(|e| ToolError::Io(format!("writing {}: {e}", out.display())))?;
    let time = opts
        .time_s
        .map(|t| format!("t = {} s, ", significant(t, 6)))
        .unwrap_or_default();
    eprintln!(
        "wrote {} ({}×{} px, {} = {:.3}…{:.3}, {time}{} arrows)",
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
    use crate::vtu::tests::synthetic;

    fn decode(bytes: &[u8]) -> (png::OutputInfo, Vec<u8>) {
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        buf.truncate(info.buffer_size());
        (info, buf)
    }

    #[test]
    fn a_rendered_sphere_has_colour_background_and_arrows() {
        let (_, text) = synthetic(true);
        let snap = vtu::parse(&text).unwrap();
        let opts = RenderOptions {
            size: 120,
            arrows: 80,
            ..Default::default()
        };
        let rendered = render(&snap, &opts).unwrap();
        assert!(rendered.notes.is_empty(), "{:?}", rendered.notes);
        assert!(rendered.arrows_drawn > 20, "{}", rendered.arrows_drawn);
        assert_eq!(rendered.range, (-1.0, 1.0));
        let (info, px) = decode(&rendered.image.encode_png().unwrap());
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
        // The colour bar runs from the map's low end to its high end, whatever the range.
        let [x0, x1, y0, y1] = colour_bar_box(120).map(|v| v as usize);
        let mid = (y0 + y1) / 2;
        assert_eq!(pixel(x0, mid), [68, 1, 84, 255]);
        assert_eq!(pixel(x1 - 1, mid), [253, 231, 37, 255]);
        assert!(
            y0 as f64 > (0.5 + FILL) * 120.0,
            "the bar is below the surface"
        );
    }

    #[test]
    fn a_snapshot_file_gets_a_colour_bar_with_phase_labels_and_its_time() {
        let dir = tempfile::tempdir().unwrap();
        let (fe, _) = synthetic(false);
        // c in [0, 1] (the phase field's fixed range), written as `run` names snapshots.
        let c: Vec<f64> = fe.mesh.vertices.iter().map(|x| 0.5 + 0.4 * x.z).collect();
        let snapshot = dir.path().join("c_t12.5s.vtu");
        let mut file = std::fs::File::create(&snapshot).unwrap();
        raftsweep_solver::io::vtk::write_surface(&mut file, &fe.cut, &[("c", &c)], &[]).unwrap();
        let size = 400;
        let out = dir.path().join("c.png");
        let opts = RenderOptions {
            size,
            vectors: None,
            ..Default::default()
        };
        cli(&snapshot, &out, &opts).unwrap();
        // To look at it: RAFTSWEEP_RENDER_PNG=c.png cargo test -p raftsweep-viz snapshot_file
        if let Ok(path) = std::env::var("RAFTSWEEP_RENDER_PNG") {
            std::fs::copy(&out, path).unwrap();
        }
        let (info, px) = decode(&std::fs::read(&out).unwrap());
        assert_eq!((info.width, info.height), (size, size));
        let n = size as usize;
        let pixel = |i: usize, j: usize| &px[4 * (j * n + i)..4 * (j * n + i) + 4];
        assert_eq!(pixel(n / 2, n / 2)[3], 255, "the surface");
        let [x0, x1, y0, y1] = colour_bar_box(size).map(|v| v as usize);
        let mid = (y0 + y1) / 2;
        // The ends are viridis at c = 0 (l_d) and c = 1 (l_o), the middle at c = ½,
        // in a dark frame.
        assert_eq!(pixel(x0, mid), [68, 1, 84, 255]);
        assert_eq!(pixel(x1 - 1, mid), [253, 231, 37, 255]);
        let half = viridis(0.5).map(|v| v.round() as i32);
        let centre = pixel((x0 + x1) / 2, mid);
        assert!(
            (0..3).all(|k| (i32::from(centre[k]) - half[k]).abs() <= 6),
            "{centre:?}"
        );
        assert_eq!(pixel(x0 - 1, mid), [25, 25, 30, 255]);
        // Text is near-white with a dark outline: count both in a region.
        let text = |xs: std::ops::Range<usize>, ys: std::ops::Range<usize>| {
            let (mut light, mut dark) = (0, 0);
            for j in ys {
                for i in xs.clone() {
                    let p = pixel(i, j);
                    if p[3] > 200 && p[..3].iter().all(|&c| c > 180) {
                        light += 1;
                    }
                    if p[3] > 200 && p[..3].iter().all(|&c| c < 60) {
                        dark += 1;
                    }
                }
            }
            (light, dark)
        };
        let (band, labels) = (y0 - 8..(y1 + 8).min(n), "c = 0 (l_d) and c = 1 (l_o)");
        let left = text(8..x0 - 2, band.clone());
        let right = text(x1 + 2..n - 4, band);
        assert!(left.0 > 10 && left.1 > 50, "{labels}: {left:?}");
        assert!(right.0 > 10 && right.1 > 50, "{labels}: {right:?}");
        let top_left = (0..n / 3, 0..n / 10);
        let time = text(top_left.0.clone(), top_left.1.clone());
        assert!(time.0 > 10 && time.1 > 50, "t = 12.5 s: {time:?}");

        // A name without the time: no label there, unless --time gives it.
        let plain = dir.path().join("snapshot.vtu");
        std::fs::copy(&snapshot, &plain).unwrap();
        cli(&plain, &out, &opts).unwrap();
        let (_, px) = decode(&std::fs::read(&out).unwrap());
        let empty = top_left
            .1
            .clone()
            .all(|j| top_left.0.clone().all(|i| px[4 * (j * n + i) + 3] == 0));
        assert!(empty, "no time label without a time");
        let timed = RenderOptions {
            time_s: Some(3.0),
            ..opts.clone()
        };
        let rendered = render(&vtu::read(&plain).unwrap(), &timed).unwrap();
        assert!(
            rendered
                .image
                .rgba
                .chunks(4)
                .take(n * n / 10)
                .any(|p| p[3] > 0)
        );
        assert!(matches!(
            render(&vtu::read(&plain).unwrap(), &RenderOptions { time_s: Some(-1.0), ..opts }),
            Err(ToolError::Usage(m)) if m.contains("--time -1")
        ));
    }

    #[test]
    fn times_come_from_run_s_snapshot_names_and_labels_are_rounded() {
        let t = |name: &str| time_from_name(Path::new(name));
        assert_eq!(t("RUN/snapshots/c_t12.5s.vtu"), Some(12.5));
        assert_eq!(t("c_t4000s.vtu"), Some(4000.0));
        assert_eq!(t("c_t0.00001s.vtu"), Some(1e-5));
        assert_eq!(t("c.vtu"), None);
        assert_eq!(t("c_tlast.vtu"), None);
        assert_eq!(significant(12.5, 6), "12.5");
        assert_eq!(significant(4000.0, 6), "4000");
        assert_eq!(significant(0.1 + 0.2, 6), "0.3");
        assert_eq!(significant(1e-5, 6), "1e−5");
        assert_eq!(significant(-0.022_63, 3), "−0.0226");
        assert_eq!(bar_labels("c", (0.0, 1.0)), ["c = 0 (l_d)", "c = 1 (l_o)"]);
        assert_eq!(bar_labels("mu", (-0.5, 2.0)), ["mu = −0.5", "2"]);
    }

    #[test]
    fn without_a_vector_field_there_are_no_arrows_and_a_note_says_why() {
        let (_, text) = synthetic(false);
        let snap = vtu::parse(&text).unwrap();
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
        let snap = vtu::parse(&text).unwrap();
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
