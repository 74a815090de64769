//! The discrete surface Γ_h and its quadrature, cached per active tetrahedron
//! (docs/numerics.md, “Quadrature and stabilization”; docs/numerics.md, “Preconditioning and solves”: the surface never moves, so all of this is computed once).
//!
//! On each active tet T the P1 level set is linear, so Γ_h ∩ T is a triangle or a
//! planar quadrilateral (split into two triangles along a diagonal). Cut points live
//! on mesh edges; a cut point that coincides with a mesh vertex (φ = 0 there) is keyed
//! by that vertex, so facets of neighbouring tets share it exactly and facet adjacency
//! (used by the domain counts) is well defined.
//!
//! Per tet we keep:
//! - the gradients ∇λ_i of the barycentric coordinates (P1 gradients are constant),
//! - surface quadrature points on Γ_h ∩ T (Dunavant degree 5 per facet) with weights,
//!   barycentric coordinates and the exact normal n = ∇φ/|∇φ|,
//! - the two 3×3 moments that make every P1 surface form a 4×4 triple product:
//!   S_T = Σ_q w_q P(x_q) (P = I − n nᵀ) and N_T = ∫_T n nᵀ dx (band, degree 2).

use crate::levelset::Sphere;
use crate::mesh::{BandMesh, is_negative};
use crate::quadrature::{TET_DEGREE_2, TRI_DEGREE_5};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use std::collections::HashMap;

/// The tangential part P g = g − n (n·g) of `g` for a unit normal `n`: surface
/// gradients ∇_Γ = P∇ and tangential velocities.
#[inline]
pub fn tangential(n: &Vector3<f64>, g: &Vector3<f64>) -> Vector3<f64> {
    g - n * n.dot(g)
}

/// The tangential projector P = I − n nᵀ for a unit normal `n`.
#[inline]
pub fn tangential_projector(n: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::identity() - n * n.transpose()
}

/// A point of Γ_h on a mesh edge: x = (1 − t) x_a + t x_b (t = 0 when it sits on vertex a).
#[derive(Clone, Copy, Debug)]
pub struct CutPoint {
    pub x: Vector3<f64>,
    pub a: u32,
    pub b: u32,
    pub t: f64,
}

impl CutPoint {
    /// Value of a P1 nodal field at this point.
    #[inline]
    pub fn interpolate(&self, u: &[f64]) -> f64 {
        (1.0 - self.t) * u[self.a as usize] + self.t * u[self.b as usize]
    }
}

/// A triangle of Γ_h: three cut points (outward oriented) and its tet.
#[derive(Clone, Copy, Debug)]
pub struct Facet {
    pub tet: u32,
    pub points: [u32; 3],
    pub area: f64,
}

/// Surface quadrature points of all active tets, stored contiguously; tet t owns
/// `offsets[t]..offsets[t+1]`.
#[derive(Clone, Debug, Default)]
pub struct SurfaceQuadrature {
    pub offsets: Vec<u32>,
    pub x: Vec<Vector3<f64>>,
    pub weight: Vec<f64>,
    pub lambda: Vec<[f64; 4]>,
    pub normal: Vec<Vector3<f64>>,
}

impl SurfaceQuadrature {
    #[inline]
    pub fn range(&self, t: usize) -> std::ops::Range<usize> {
        self.offsets[t] as usize..self.offsets[t + 1] as usize
    }
}

/// Cut geometry of the whole band.
#[derive(Clone, Debug)]
pub struct CutMesh {
    pub sphere: Sphere,
    /// ∇λ_i per tet (constant on the tet).
    pub grad: Vec<[Vector3<f64>; 4]>,
    pub volume: Vec<f64>,
    /// |Γ_h ∩ T|.
    pub area: Vec<f64>,
    /// Discrete normal n_h = ∇φ_h/|∇φ_h| (Γ_h ∩ T is planar).
    pub normal_h: Vec<Vector3<f64>>,
    /// S_T = Σ_q w_q (I − n nᵀ)(x_q) over the surface quadrature of T.
    pub tangential_moment: Vec<Matrix3<f64>>,
    /// N_T = ∫_T n nᵀ dx (degree-2 rule in the band).
    pub normal_moment: Vec<Matrix3<f64>>,
    pub quad: SurfaceQuadrature,
    pub points: Vec<CutPoint>,
    pub facets: Vec<Facet>,
}

/// A surface quadrature point: position, weight, barycentric coordinates, exact normal.
type QuadPoint = (Vector3<f64>, f64, [f64; 4], Vector3<f64>);

/// What one tet contributes before cut points are shared.
struct LocalCut {
    grad: [Vector3<f64>; 4],
    normal_h: Vector3<f64>,
    volume: f64,
    area: f64,
    tangential: Matrix3<f64>,
    normal: Matrix3<f64>,
    qp: Vec<QuadPoint>,
    /// Triangles as ((a, b, t) cut points) in tet-local vertex numbering.
    tris: Vec<[(usize, usize, f64); 3]>,
}

impl CutMesh {
    pub fn new(mesh: &BandMesh, sphere: &Sphere) -> Self {
        let local: Vec<LocalCut> = (0..mesh.n_tets())
            .into_par_iter()
            .map(|t| cut_tet(mesh, sphere, t))
            .collect();

        let n = local.len();
        let mut grad = Vec::with_capacity(n);
        let mut volume = Vec::with_capacity(n);
        let mut area = Vec::with_capacity(n);
        let mut normal_h = Vec::with_capacity(n);
        let mut tangential_moment = Vec::with_capacity(n);
        let mut normal_moment = Vec::with_capacity(n);
        let mut quad = SurfaceQuadrature {
            offsets: vec![0],
            ..Default::default()
        };
        let mut points = Vec::new();
        let mut key_to_point: HashMap<(u32, u32), u32> = HashMap::new();
        let mut facets = Vec::new();
        for (t, lc) in local.into_iter().enumerate() {
            grad.push(lc.grad);
            normal_h.push(lc.normal_h);
            volume.push(lc.volume);
            area.push(lc.area);
            tangential_moment.push(lc.tangential);
            normal_moment.push(lc.normal);
            for (x, w, l, nrm) in lc.qp {
                quad.x.push(x);
                quad.weight.push(w);
                quad.lambda.push(l);
                quad.normal.push(nrm);
            }
            quad.offsets.push(quad.x.len() as u32);
            let verts = mesh.tets[t];
            for tri in lc.tris {
                let ids = tri.map(|(a, b, s)| {
                    let (ga, gb) = (verts[a], verts[b]);
                    // Key a vertex point by the vertex, an interior edge point by the edge.
                    let (key, cp) = if s == 0.0 {
                        (
                            (ga, ga),
                            CutPoint {
                                x: mesh.vertices[ga as usize],
                                a: ga,
                                b: ga,
                                t: 0.0,
                            },
                        )
                    } else if s == 1.0 {
                        (
                            (gb, gb),
                            CutPoint {
                                x: mesh.vertices[gb as usize],
                                a: gb,
                                b: gb,
                                t: 0.0,
                            },
                        )
                    } else {
                        let x =
                            mesh.vertices[ga as usize] * (1.0 - s) + mesh.vertices[gb as usize] * s;
                        let (lo, hi, ts) = if ga < gb {
                            (ga, gb, s)
                        } else {
                            (gb, ga, 1.0 - s)
                        };
                        (
                            (lo, hi),
                            CutPoint {
                                x,
                                a: lo,
                                b: hi,
                                t: ts,
                            },
                        )
                    };
                    *key_to_point.entry(key).or_insert_with(|| {
                        points.push(cp);
                        (points.len() - 1) as u32
                    })
                });
                if ids[0] == ids[1] || ids[1] == ids[2] || ids[0] == ids[2] {
                    continue; // a quad corner collapsed onto a zero vertex
                }
                let (p0, p1, p2) = (
                    points[ids[0] as usize].x,
                    points[ids[1] as usize].x,
                    points[ids[2] as usize].x,
                );
                let cross = (p1 - p0).cross(&(p2 - p0));
                let centroid = (p0 + p1 + p2) / 3.0;
                let outward = cross.dot(&sphere.normal(&centroid)) >= 0.0;
                let ids = if outward {
                    ids
                } else {
                    [ids[0], ids[2], ids[1]]
                };
                facets.push(Facet {
                    tet: t as u32,
                    points: ids,
                    area: 0.5 * cross.norm(),
                });
            }
        }
        Self {
            sphere: *sphere,
            grad,
            volume,
            area,
            normal_h,
            tangential_moment,
            normal_moment,
            quad,
            points,
            facets,
        }
    }

    pub fn n_tets(&self) -> usize {
        self.grad.len()
    }

    /// |Γ_h|.
    pub fn surface_area(&self) -> f64 {
        self.area.iter().sum()
    }
}

fn cut_tet(mesh: &BandMesh, sphere: &Sphere, t: usize) -> LocalCut {
    let x = mesh.tet_points(t);
    let phi = mesh.tets[t].map(|v| mesh.phi[v as usize]);
    let jac = Matrix3::from_columns(&[x[1] - x[0], x[2] - x[0], x[3] - x[0]]);
    let volume = jac.determinant().abs() / 6.0;
    let jinv = jac
        .try_inverse()
        .expect("Kuhn tetrahedra are non-degenerate");
    let g1 = jinv.row(0).transpose();
    let g2 = jinv.row(1).transpose();
    let g3 = jinv.row(2).transpose();
    let grad = [-(g1 + g2 + g3), g1, g2, g3];
    let grad_phi: Vector3<f64> = (0..4).map(|i| grad[i] * phi[i]).sum();
    let normal_h = grad_phi.normalize();

    // Cut points on the edges joining negative to non-negative vertices.
    let neg: Vec<usize> = (0..4).filter(|&i| is_negative(phi[i])).collect();
    let pos: Vec<usize> = (0..4).filter(|&i| !is_negative(phi[i])).collect();
    let edge_point = |a: usize, b: usize| (a, b, phi[a] / (phi[a] - phi[b]));
    let tris: Vec<[(usize, usize, f64); 3]> = match (neg.len(), pos.len()) {
        (1, 3) => vec![[
            edge_point(neg[0], pos[0]),
            edge_point(neg[0], pos[1]),
            edge_point(neg[0], pos[2]),
        ]],
        (3, 1) => vec![[
            edge_point(neg[0], pos[0]),
            edge_point(neg[1], pos[0]),
            edge_point(neg[2], pos[0]),
        ]],
        (2, 2) => {
            // Cycle a–c, a–d, b–d, b–c around the planar quad; split along its first diagonal.
            let q = [
                edge_point(neg[0], pos[0]),
                edge_point(neg[0], pos[1]),
                edge_point(neg[1], pos[1]),
                edge_point(neg[1], pos[0]),
            ];
            vec![[q[0], q[1], q[2]], [q[0], q[2], q[3]]]
        }
        _ => vec![],
    };
    let bary = |(a, b, s): (usize, usize, f64)| {
        let mut l = [0.0; 4];
        l[a] += 1.0 - s;
        l[b] += s;
        l
    };

    let mut qp = Vec::with_capacity(7 * tris.len());
    let mut tangential = Matrix3::zeros();
    let mut area = 0.0;
    // Drop degenerate slivers (a quad whose two cut points coincide at a zero vertex).
    for tri in &tris {
        let l = tri.map(bary);
        let p = l.map(|l| x[0] * l[0] + x[1] * l[1] + x[2] * l[2] + x[3] * l[3]);
        let a = 0.5 * (p[1] - p[0]).cross(&(p[2] - p[0])).norm();
        area += a;
        for (b, w) in TRI_DEGREE_5.points.iter().zip(TRI_DEGREE_5.weights) {
            let mut lq = [0.0; 4];
            for (k, lk) in l.iter().enumerate() {
                for i in 0..4 {
                    lq[i] += b[k] * lk[i];
                }
            }
            let xq = p[0] * b[0] + p[1] * b[1] + p[2] * b[2];
            let n = sphere.normal(&xq);
            let wq = w * a;
            tangential += wq * tangential_projector(&n);
            qp.push((xq, wq, lq, n));
        }
    }

    let mut normal = Matrix3::zeros();
    for (b, w) in TET_DEGREE_2.points.iter().zip(TET_DEGREE_2.weights) {
        let xq = x[0] * b[0] + x[1] * b[1] + x[2] * b[2] + x[3] * b[3];
        let n = sphere.normal(&xq);
        normal += (w * volume) * (n * n.transpose());
    }
    LocalCut {
        grad,
        normal_h,
        volume,
        area,
        tangential,
        normal,
        qp,
        tris,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn build(level: u32, sphere: Sphere) -> (BandMesh, CutMesh) {
        let mesh = BandMesh::new(level, &sphere);
        let cut = CutMesh::new(&mesh, &sphere);
        (mesh, cut)
    }

    #[test]
    fn active_node_counts_match_the_published_meshes() {
        for (level, expected) in [(3, 664), (4, 2764), (5, 10912), (6, 43864)] {
            let mesh = BandMesh::new(level, &Sphere::unit());
            assert_eq!(mesh.n_vertices(), expected, "level {level}");
        }
    }

    #[test]
    fn surface_area_converges_to_four_pi_at_rate_two() {
        let mut errs = vec![];
        for level in 2..=5 {
            let (mesh, cut) = build(level, Sphere::unit());
            errs.push((
                mesh.h,
                (cut.surface_area() - 4.0 * std::f64::consts::PI).abs(),
            ));
        }
        for w in errs.windows(2) {
            let rate = (w[0].1 / w[1].1).ln() / (w[0].0 / w[1].0).ln();
            assert!((1.8..2.3).contains(&rate), "rate {rate} from {errs:?}");
        }
        // docs/verification.md: relative error ≈ 0.26 h².
        let (h, e) = errs[3];
        let k = e / (4.0 * std::f64::consts::PI * h * h);
        assert!((0.2..0.3).contains(&k), "{k}");
    }

    #[test]
    fn facet_areas_and_quadrature_weights_agree() {
        let (_, cut) = build(3, Sphere::unit());
        let by_facets: f64 = cut.facets.iter().map(|f| f.area).sum();
        let by_weights: f64 = cut.quad.weight.iter().sum();
        assert!((by_facets - cut.surface_area()).abs() < 1e-12);
        assert!((by_weights - cut.surface_area()).abs() < 1e-12);
    }

    /// A sphere through grid vertices and along grid faces: with radius 1 centred at
    /// (−5/3 + 8h, ...) + (1, 0, 0) offsets some vertices have φ = 0 exactly. The area must
    /// still converge, each facet counted once.
    #[test]
    fn vertices_on_the_surface_are_not_double_counted() {
        let level = 3;
        let h = (10.0 / 3.0) / 16.0;
        // Centre on a grid vertex, radius an exact multiple of h: the six axis points
        // of the sphere are grid vertices with φ = 0.
        let c = -5.0 / 3.0 + 8.0 * h;
        let sphere = Sphere {
            centre: [c, c, c],
            radius: 5.0 * h,
        };
        let (mesh, cut) = build(level, sphere);
        let zeros = mesh.phi.iter().filter(|p| **p == 0.0).count();
        assert!(zeros >= 6, "test needs vertices on Γ, found {zeros}");
        let exact = sphere.area();
        let rel = (cut.surface_area() - exact).abs() / exact;
        assert!(rel < 0.05, "relative area error {rel}");
        // Every cut point on a vertex is shared by all facets touching it: no two
        // distinct cut points at the same position.
        let mut xs: Vec<_> = cut.points.iter().map(|p| [p.x.x, p.x.y, p.x.z]).collect();
        xs.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let n = xs.len();
        xs.dedup();
        assert_eq!(xs.len(), n, "duplicate cut points");
        // The surface is closed: every facet edge is shared by exactly two facets.
        let mut edges: HashMap<(u32, u32), usize> = HashMap::new();
        for f in &cut.facets {
            for k in 0..3 {
                let (a, b) = (f.points[k], f.points[(k + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        assert!(edges.values().all(|&m| m == 2), "open or doubled facets");
    }

    #[test]
    fn surface_is_closed_for_an_off_grid_centre() {
        let sphere = Sphere {
            centre: [0.0123, -0.0311, 0.0277],
            radius: 1.0,
        };
        let (_, cut) = build(3, sphere);
        let mut edges: HashMap<(u32, u32), usize> = HashMap::new();
        for f in &cut.facets {
            for k in 0..3 {
                let (a, b) = (f.points[k], f.points[(k + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        assert!(edges.values().all(|&m| m == 2));
    }
}
