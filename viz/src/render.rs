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
//! background is transparent so the picture sits on light and dark pages.
//! Orthographic rather than perspective: the whole vesicle is in view either way, and
//! a parallel projection needs no camera distance option.

use crate::ToolError;
use crate::raster::{Arrow, Frame, barycentric};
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
    Ok(Rendered {
        image: view.frame.downsample(ss),
        range,
        arrows_drawn,
        notes,
    })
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
