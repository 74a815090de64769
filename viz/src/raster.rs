//! Pixels for [`crate::render`]: a supersampled frame with a z-buffer for triangles
//! already projected to the screen, flat shapes (arrows) painted over it, and a box
//! filter down to an RGBA picture (the colour bar and text blended onto it), encoded
//! as PNG.
//!
//! Hand-written because no crate does this job: the 2-D drawing crates (tiny-skia,
//! plotters' bitmap backend) have no depth buffer, the 3-D ones are GPU pipelines.
//!
//! Coordinates are in supersampled pixels, x to the right and y down; sample (i, j)
//! sits at (i + ½, j + ½).

/// An 8-bit RGBA picture (straight alpha), rows top to bottom.
#[derive(Clone, Debug)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<u8>,
}

impl Image {
    /// Encodes the picture as an 8-bit RGBA PNG.
    pub fn encode_png(&self) -> Result<Vec<u8>, png::EncodingError> {
        let mut buf = Vec::new();
        {
            let mut encoder = png::Encoder::new(&mut buf, self.width, self.height);
            encoder.set_color(png::ColorType::Rgba);
            encoder.set_depth(png::BitDepth::Eight);
            let mut writer = encoder.write_header()?;
            writer.write_image_data(&self.rgba)?;
            writer.finish()?;
        }
        Ok(buf)
    }
}

impl Image {
    /// Paints `colour` with opacity `alpha` (clamped to 1) over pixel (x, y), "over" in
    /// straight alpha; pixels outside the picture are left alone.
    pub fn blend(&mut self, x: i64, y: i64, colour: [f32; 3], alpha: f32) {
        let (w, h) = (i64::from(self.width), i64::from(self.height));
        if x < 0 || y < 0 || x >= w || y >= h || !(alpha > 0.0) {
            return;
        }
        let a = alpha.min(1.0);
        let o = 4 * (y * w + x) as usize;
        let below = f32::from(self.rgba[o + 3]) / 255.0;
        let out = a + below * (1.0 - a);
        for ch in 0..3 {
            let c = (colour[ch] * a + f32::from(self.rgba[o + ch]) * below * (1.0 - a)) / out;
            self.rgba[o + ch] = c.round().clamp(0.0, 255.0) as u8;
        }
        self.rgba[o + 3] = (255.0 * out).round() as u8;
    }
}

/// A square supersampled frame: colour, coverage and, from the depth pass, the
/// front-most triangle per sample.
pub struct Frame {
    /// Samples per side.
    pub n: usize,
    rgb: Vec<[f32; 3]>,
    covered: Vec<bool>,
    depth: Vec<f32>,
    front: Vec<u32>,
}

impl Frame {
    /// An empty (transparent) frame of `n` × `n` samples.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            rgb: vec![[0.0; 3]; n * n],
            covered: vec![false; n * n],
            depth: vec![f32::NEG_INFINITY; n * n],
            front: vec![u32::MAX; n * n],
        }
    }

    /// The depth pass: for every sample inside a triangle, keeps the triangle nearest
    /// to the viewer. `screen` holds (x, y, depth towards the viewer) per point.
    pub fn depth_pass(&mut self, screen: &[[f64; 3]], triangles: &[[u32; 3]]) {
        let last = self.n as f64 - 1.0;
        for (ti, t) in triangles.iter().enumerate() {
            let s = t.map(|i| screen[i as usize]);
            let (lo, hi) = bounds(s.iter().map(|v| [v[0], v[1]]));
            // Samples whose centres lie in the bounding box.
            let (i0, i1) = (
                (lo[0] - 0.5).ceil().max(0.0),
                (hi[0] - 0.5).floor().min(last),
            );
            let (j0, j1) = (
                (lo[1] - 0.5).ceil().max(0.0),
                (hi[1] - 0.5).floor().min(last),
            );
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
                    let k = j * self.n + i;
                    if z > self.depth[k] {
                        self.depth[k] = z;
                        self.front[k] = ti as u32;
                    }
                }
            }
        }
    }

    /// The triangle seen at sample `k` (row-major), if any.
    pub fn front_triangle(&self, k: usize) -> Option<usize> {
        let t = self.front[k];
        (t != u32::MAX).then_some(t as usize)
    }

    /// Colours sample `k` (row-major) and marks it covered.
    pub fn set(&mut self, k: usize, colour: [f32; 3]) {
        self.rgb[k] = colour;
        self.covered[k] = true;
    }

    /// Paints every sample where the signed distance `dist` (≤ 0 inside) says the
    /// shape is, looking only inside `bbox` = [x0, y0, x1, y1].
    pub fn paint(&mut self, bbox: [f64; 4], colour: [f32; 3], dist: impl Fn(f64, f64) -> f64) {
        let n = self.n as f64;
        let x0 = bbox[0].floor().clamp(0.0, n) as usize;
        let x1 = bbox[2].ceil().clamp(0.0, n) as usize;
        let y0 = bbox[1].floor().clamp(0.0, n) as usize;
        let y1 = bbox[3].ceil().clamp(0.0, n) as usize;
        for j in y0..y1 {
            for i in x0..x1 {
                if dist(i as f64 + 0.5, j as f64 + 0.5) <= 0.0 {
                    self.set(j * self.n + i, colour);
                }
            }
        }
    }

    /// Box-filters `ss` × `ss` samples into one pixel: alpha is the covered share,
    /// the colour the mean over the covered samples (so edges do not darken).
    pub fn downsample(&self, ss: usize) -> Image {
        let size = self.n / ss;
        let mut rgba = vec![0u8; size * size * 4];
        for j in 0..size {
            for i in 0..size {
                let (mut sum, mut count) = ([0.0; 3], 0usize);
                for dj in 0..ss {
                    for di in 0..ss {
                        let k = (j * ss + dj) * self.n + i * ss + di;
                        if self.covered[k] {
                            for (s, c) in sum.iter_mut().zip(self.rgb[k]) {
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
        Image {
            width: size as u32,
            height: size as u32,
            rgba,
        }
    }
}

/// Lower-left and upper-right corners of a set of points.
fn bounds(points: impl Iterator<Item = [f64; 2]>) -> ([f64; 2], [f64; 2]) {
    points.fold(
        ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
        |(lo, hi), p| {
            (
                [lo[0].min(p[0]), lo[1].min(p[1])],
                [hi[0].max(p[0]), hi[1].max(p[1])],
            )
        },
    )
}

/// Barycentric coordinates of the point (x, y) in a projected triangle (only x and y
/// of each corner are used); `None` for a triangle seen edge-on.
#[inline]
pub fn barycentric(s: &[[f64; 3]; 3], x: f64, y: f64) -> Option<[f64; 3]> {
    let area =
        (s[1][0] - s[0][0]) * (s[2][1] - s[0][1]) - (s[2][0] - s[0][0]) * (s[1][1] - s[0][1]);
    if area.abs() < 1e-12 {
        return None;
    }
    let l0 = ((s[1][0] - x) * (s[2][1] - y) - (s[2][0] - x) * (s[1][1] - y)) / area;
    let l1 = ((s[2][0] - x) * (s[0][1] - y) - (s[0][0] - x) * (s[2][1] - y)) / area;
    Some([l0, l1, 1.0 - l0 - l1])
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

/// An arrow: a shaft from `tail` to `neck` and a triangular head whose base is at
/// the neck.
pub struct Arrow {
    tail: [f64; 2],
    neck: [f64; 2],
    head: [[f64; 2]; 3],
}

impl Arrow {
    /// The arrow for vector `v` centred on `centre`; the head is 35 % of the length,
    /// at least `min_head` but at most 70 % of the length, and half as wide as long.
    pub fn new(centre: [f64; 2], v: [f64; 2], min_head: f64) -> Self {
        let len = (v[0] * v[0] + v[1] * v[1]).sqrt();
        let dir = [v[0] / len, v[1] / len];
        let normal = [-dir[1], dir[0]];
        let tail = [centre[0] - 0.5 * v[0], centre[1] - 0.5 * v[1]];
        let tip = [centre[0] + 0.5 * v[0], centre[1] + 0.5 * v[1]];
        let head_len = (0.35 * len).max(min_head).min(0.7 * len);
        let half_width = 0.5 * head_len;
        let base = [tip[0] - head_len * dir[0], tip[1] - head_len * dir[1]];
        let side = |s: f64| [base[0] + s * normal[0], base[1] + s * normal[1]];
        Self {
            tail,
            neck: base,
            head: [tip, side(half_width), side(-half_width)],
        }
    }

    fn bbox(&self, pad: f64) -> [f64; 4] {
        let (lo, hi) = bounds([self.tail, self.head[0], self.head[1], self.head[2]].into_iter());
        [lo[0] - pad, lo[1] - pad, hi[0] + pad, hi[1] + pad]
    }

    /// Paints the arrow with a shaft of half-width `half_width`, the whole shape grown
    /// by `grow` (an outline is the same arrow grown and painted first).
    pub fn paint(&self, frame: &mut Frame, half_width: f64, grow: f64, colour: [f32; 3]) {
        let r = half_width + grow;
        frame.paint(self.bbox(r + 1.0), colour, |x, y| {
            let p = [x, y];
            let shaft = segment_distance(p, self.tail, self.neck) - r;
            let head = triangle_distance(p, &self.head) - grow;
            shaft.min(head)
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_depth_pass_keeps_the_nearer_of_two_overlapping_triangles() {
        let mut frame = Frame::new(8);
        // Two triangles covering the same samples, the second one nearer.
        let screen = [
            [0.0, 0.0, 0.0],
            [8.0, 0.0, 0.0],
            [0.0, 8.0, 0.0],
            [0.0, 0.0, 1.0],
            [8.0, 0.0, 1.0],
            [0.0, 8.0, 1.0],
        ];
        frame.depth_pass(&screen, &[[0, 1, 2], [3, 4, 5]]);
        assert_eq!(frame.front_triangle(0), Some(1));
        // Below the diagonal x + y = 8 nothing is drawn.
        assert_eq!(frame.front_triangle(8 * 8 - 1), None);
    }

    #[test]
    fn downsampling_averages_colour_over_covered_samples_and_alpha_over_all() {
        let mut frame = Frame::new(4);
        frame.set(0, [200.0, 100.0, 0.0]);
        frame.set(1, [100.0, 100.0, 50.0]);
        let image = frame.downsample(2);
        assert_eq!((image.width, image.height), (2, 2));
        assert_eq!(&image.rgba[..4], &[150, 100, 25, 128]);
        assert!(image.rgba[4..].iter().all(|&b| b == 0));
    }

    #[test]
    fn blending_lays_a_colour_over_what_is_there_in_straight_alpha() {
        let mut image = Image {
            width: 2,
            height: 1,
            rgba: vec![0, 0, 0, 0, 0, 0, 200, 255],
        };
        image.blend(0, 0, [100.0, 50.0, 0.0], 0.5);
        image.blend(1, 0, [100.0, 50.0, 0.0], 0.5);
        image.blend(2, 0, [255.0; 3], 1.0);
        assert_eq!(image.rgba, [100, 50, 0, 128, 50, 25, 100, 255]);
    }

    #[test]
    fn an_arrow_covers_its_shaft_and_head_but_not_the_space_beside_them() {
        let mut frame = Frame::new(40);
        Arrow::new([20.0, 20.0], [20.0, 0.0], 4.0).paint(&mut frame, 1.0, 0.0, [255.0; 3]);
        let at = |x: usize, y: usize| frame.covered[y * 40 + x];
        assert!(at(12, 20), "shaft");
        assert!(at(27, 20), "head");
        assert!(!at(12, 24), "beside the shaft");
        assert!(!at(32, 20), "beyond the tip");
    }
}
