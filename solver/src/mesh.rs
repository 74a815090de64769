//! Band-only Kuhn background mesh of the cube [−5/3, 5/3]³ (docs/numerics.md, “Quadrature and stabilization”).
//!
//! The background cube has 2 cells per side at level 0 and `n = 2^(level+1)` cells per
//! side at `level`, so h = (10/3)/n. Every cell is split into the 6 Kuhn tetrahedra
//! that share its main diagonal (vertex 000 → 111); uniform refinement of a Kuhn mesh is
//! again a Kuhn mesh, so generating the fine grid directly is the same as refining.
//!
//! Only cells whose closed box meets Γ are generated, and only tetrahedra on which the
//! interpolated level set changes sign are kept: memory is O(h⁻²), never O(h⁻³).

use crate::levelset::Sphere;
use nalgebra::Vector3;

/// Half the side of the background cube.
pub const HALF_WIDTH: f64 = 5.0 / 3.0;

/// The 6 Kuhn tetrahedra of the unit cell, as corner bit masks (x = 1, y = 2, z = 4):
/// each is a monotone lattice path 000 → eₐ → eₐ+e_b → 111 for a permutation (a, b, c).
const KUHN: [[usize; 4]; 6] = [
    [0, 1, 3, 7],
    [0, 1, 5, 7],
    [0, 2, 3, 7],
    [0, 2, 6, 7],
    [0, 4, 5, 7],
    [0, 4, 6, 7],
];

/// The active part of the background mesh: tetrahedra cut by Γ_h, compactly numbered
/// vertices in grid (lexicographic) order.
#[derive(Clone, Debug)]
pub struct BandMesh {
    pub level: u32,
    /// Cells per side of the background cube.
    pub cells_per_side: usize,
    /// Mesh size h = (10/3) / cells_per_side (the cell side).
    pub h: f64,
    /// Vertex coordinates.
    pub vertices: Vec<Vector3<f64>>,
    /// Level-set values φ at the vertices (the P1 interpolant defines Γ_h).
    pub phi: Vec<f64>,
    /// Tetrahedra as 4 vertex indices, ordered along the Kuhn path.
    pub tets: Vec<[u32; 4]>,
    /// Parity colour of each tet's cell, (i%2) + 2(j%2) + 4(k%2): tets of different cells
    /// with one colour share no vertex, which makes parallel assembly race-free.
    pub colour: Vec<u8>,
    /// Tets of background cell `c` are `cell_start[c]..cell_start[c+1]` (contiguous).
    pub cell_start: Vec<u32>,
}

/// Sign convention for cut detection: φ = 0 counts as positive, so a facet lying on a
/// face shared by two tetrahedra belongs to exactly one of them.
#[inline]
pub fn is_negative(phi: f64) -> bool {
    phi < 0.0
}

/// Whether the P1 zero set on a tet with vertex values `phi` has positive area.
///
/// With φ = 0 counted positive, the cut is degenerate exactly when every
/// non-negative vertex is a zero and there are at least two negative ones (the
/// "facet" collapses to a point or a segment, which the neighbour owns).
pub fn has_positive_area_cut(phi: [f64; 4]) -> bool {
    let neg = phi.iter().filter(|&&p| is_negative(p)).count();
    let strictly_pos = phi.iter().filter(|&&p| p > 0.0).count();
    match neg {
        1 => true,
        2 | 3 => strictly_pos >= 1,
        _ => false,
    }
}

impl BandMesh {
    /// Builds the band of tetrahedra cut by the P1 interpolant of `sphere`'s level set.
    pub fn new(level: u32, sphere: &Sphere) -> Self {
        let n = 1usize << (level + 1);
        let h = 2.0 * HALF_WIDTH / n as f64;
        let np = n + 1;
        let coord = |i: usize| -HALF_WIDTH + i as f64 * h;
        let c = sphere.centre();
        let r = sphere.radius;
        let grid_phi =
            |i: usize, j: usize, k: usize| sphere.phi(&Vector3::new(coord(i), coord(j), coord(k)));

        // Pass 1: cells whose box meets the sphere, then their cut tets (global ids).
        let mut tets_global: Vec<[usize; 4]> = Vec::new();
        let mut colour = Vec::new();
        let mut cell_start = Vec::new();
        let dist_range = |lo: f64, hi: f64, x: f64| {
            let near = if x < lo {
                lo - x
            } else if x > hi {
                x - hi
            } else {
                0.0
            };
            let far = (x - lo).abs().max((x - hi).abs());
            (near, far)
        };
        for k in 0..n {
            let (nz, fz) = dist_range(coord(k), coord(k + 1), c.z);
            for j in 0..n {
                let (ny, fy) = dist_range(coord(j), coord(j + 1), c.y);
                for i in 0..n {
                    let (nx, fx) = dist_range(coord(i), coord(i + 1), c.x);
                    let dmin = (nx * nx + ny * ny + nz * nz).sqrt();
                    let dmax = (fx * fx + fy * fy + fz * fz).sqrt();
                    if dmin > r || dmax < r {
                        continue;
                    }
                    let corner = |m: usize| (i + (m & 1), j + ((m >> 1) & 1), k + ((m >> 2) & 1));
                    let mut cphi = [0.0; 8];
                    for (m, p) in cphi.iter_mut().enumerate() {
                        let (a, b, cc) = corner(m);
                        *p = grid_phi(a, b, cc);
                    }
                    let before = tets_global.len();
                    for kt in KUHN {
                        if !has_positive_area_cut(kt.map(|m| cphi[m])) {
                            continue;
                        }
                        let ids = kt.map(|m| {
                            let (a, b, cc) = corner(m);
                            a + np * (b + np * cc)
                        });
                        tets_global.push(ids);
                        colour.push(((i % 2) + 2 * (j % 2) + 4 * (k % 2)) as u8);
                    }
                    if tets_global.len() > before {
                        cell_start.push(before as u32);
                    }
                }
            }
        }

        // Pass 2: compact vertex numbering in grid order.
        let mut ids: Vec<usize> = tets_global.iter().flatten().copied().collect();
        ids.sort_unstable();
        ids.dedup();
        let local = |g: usize| ids.binary_search(&g).expect("vertex of a band tet") as u32;
        let tets = tets_global.iter().map(|t| t.map(local)).collect();
        let vertices: Vec<Vector3<f64>> = ids
            .iter()
            .map(|&g| {
                let (i, j, k) = (g % np, (g / np) % np, g / (np * np));
                Vector3::new(coord(i), coord(j), coord(k))
            })
            .collect();
        let phi = vertices.iter().map(|x| sphere.phi(x)).collect();
        cell_start.push(tets_global.len() as u32);
        Self {
            level,
            cells_per_side: n,
            h,
            vertices,
            phi,
            tets,
            colour,
            cell_start,
        }
    }

    pub fn n_vertices(&self) -> usize {
        self.vertices.len()
    }

    pub fn n_tets(&self) -> usize {
        self.tets.len()
    }

    /// Background cells grouped by parity colour: cells of one colour share no vertex.
    pub fn cells_by_colour(&self) -> [Vec<u32>; 8] {
        let mut groups: [Vec<u32>; 8] = Default::default();
        for c in 0..self.cell_start.len() - 1 {
            let t = self.cell_start[c] as usize;
            groups[self.colour[t] as usize].push(c as u32);
        }
        groups
    }

    /// Corner coordinates of tet `t`.
    pub fn tet_points(&self, t: usize) -> [Vector3<f64>; 4] {
        self.tets[t].map(|v| self.vertices[v as usize])
    }
}
