//! Finite element spaces on the active tetrahedra (docs/numerics.md, “Quadrature and stabilization”).
//!
//! The P1 trace space is the restriction of continuous piecewise linears on the active
//! tets; its degrees of freedom are exactly the band mesh's vertices, which are already
//! numbered compactly in grid order. The P2 space adds one DOF per active edge on top
//! of these and reuses the same tets, colours and quadrature; the Taylor–Hood space of
//! the flow solver takes it once per Cartesian velocity component, with P1 pressure.

use crate::mesh::BandMesh;

/// Degree-of-freedom map of a scalar space: `N` DOFs per tet.
pub trait DofMap<const N: usize>: Sync {
    fn n_dofs(&self) -> usize;
    fn tet_dofs(&self, t: usize) -> [u32; N];
}

/// Continuous P1 on the active tets.
#[derive(Clone, Debug)]
pub struct P1 {
    tets: Vec<[u32; 4]>,
    n_dofs: usize,
}

impl P1 {
    pub fn new(mesh: &BandMesh) -> Self {
        Self {
            tets: mesh.tets.clone(),
            n_dofs: mesh.n_vertices(),
        }
    }
}

impl DofMap<4> for P1 {
    fn n_dofs(&self) -> usize {
        self.n_dofs
    }
    #[inline]
    fn tet_dofs(&self, t: usize) -> [u32; 4] {
        self.tets[t]
    }
}

/// Local edges of a tet in the P2 DOF order (after the 4 vertices).
pub const TET_EDGES: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];

/// Continuous P2 on the active tets: the P1 DOFs (vertices) first, then one DOF per
/// active edge, numbered in sorted (vertex, vertex) order. The velocity space of the
/// flow solver uses it once per Cartesian component (docs/numerics.md, “Quadrature and stabilization”).
#[derive(Clone, Debug)]
pub struct P2 {
    tets: Vec<[u32; 10]>,
    n_vertices: usize,
    /// Vertex pairs (a < b) of the edge DOFs, in DOF order.
    pub edges: Vec<(u32, u32)>,
}

impl P2 {
    pub fn new(mesh: &BandMesh) -> Self {
        let key = |a: u32, b: u32| ((a.min(b) as u64) << 32) | a.max(b) as u64;
        let mut keys: Vec<u64> = mesh
            .tets
            .iter()
            .flat_map(|t| TET_EDGES.iter().map(move |&(i, j)| key(t[i], t[j])))
            .collect();
        keys.sort_unstable();
        keys.dedup();
        let n_vertices = mesh.n_vertices();
        let tets = mesh
            .tets
            .iter()
            .map(|t| {
                let mut d = [0u32; 10];
                d[..4].copy_from_slice(t);
                for (e, &(i, j)) in TET_EDGES.iter().enumerate() {
                    let k = keys
                        .binary_search(&key(t[i], t[j]))
                        .expect("edge of an active tet");
                    d[4 + e] = (n_vertices + k) as u32;
                }
                d
            })
            .collect();
        let edges = keys.iter().map(|k| ((k >> 32) as u32, *k as u32)).collect();
        Self {
            tets,
            n_vertices,
            edges,
        }
    }

    pub fn n_vertices(&self) -> usize {
        self.n_vertices
    }

    /// Nodal points: the mesh vertices, then edge midpoints.
    pub fn nodes(&self, mesh: &BandMesh) -> Vec<nalgebra::Vector3<f64>> {
        let mut x = mesh.vertices.clone();
        x.extend(
            self.edges
                .iter()
                .map(|&(a, b)| 0.5 * (mesh.vertices[a as usize] + mesh.vertices[b as usize])),
        );
        x
    }
}

impl DofMap<10> for P2 {
    fn n_dofs(&self) -> usize {
        self.n_vertices + self.edges.len()
    }
    #[inline]
    fn tet_dofs(&self, t: usize) -> [u32; 10] {
        self.tets[t]
    }
}

/// Taylor–Hood DOFs of a tet for the surface Stokes problem: 3 velocity components per
/// P2 DOF (local index 3a + k, global 3·dof + k), then the 4 P1 pressure DOFs (local
/// 30 + i), numbered after all velocity DOFs.
pub struct TaylorHood {
    pub p2: P2,
    tets: Vec<[u32; 4]>,
}

impl TaylorHood {
    pub fn new(mesh: &BandMesh) -> Self {
        Self {
            p2: P2::new(mesh),
            tets: mesh.tets.clone(),
        }
    }

    /// Velocity unknowns, 3 per P2 DOF.
    pub fn n_velocity(&self) -> usize {
        3 * self.p2.n_dofs()
    }

    /// Pressure unknowns, one per vertex.
    pub fn n_pressure(&self) -> usize {
        self.p2.n_vertices()
    }
}

impl DofMap<34> for TaylorHood {
    fn n_dofs(&self) -> usize {
        3 * self.p2.n_dofs() + self.p2.n_vertices()
    }
    fn tet_dofs(&self, t: usize) -> [u32; 34] {
        let v = self.p2.tet_dofs(t);
        let offset = 3 * self.p2.n_dofs() as u32;
        let mut d = [0u32; 34];
        for a in 0..10 {
            for k in 0..3 {
                d[3 * a + k] = 3 * v[a] + k as u32;
            }
        }
        for i in 0..4 {
            d[30 + i] = offset + self.tets[t][i];
        }
        d
    }
}

/// The P2 basis in barycentric coordinates: vertex i: λ_i(2λ_i − 1), edge (i, j): 4λ_iλ_j.
pub mod p2 {
    use super::TET_EDGES;
    use nalgebra::Vector3;

    #[inline]
    pub fn values(l: &[f64; 4]) -> [f64; 10] {
        let mut v = [0.0; 10];
        for i in 0..4 {
            v[i] = l[i] * (2.0 * l[i] - 1.0);
        }
        for (e, &(i, j)) in TET_EDGES.iter().enumerate() {
            v[4 + e] = 4.0 * l[i] * l[j];
        }
        v
    }

    /// Gradients from the barycentric gradients `g` of the tet.
    #[inline]
    pub fn gradients(l: &[f64; 4], g: &[Vector3<f64>; 4]) -> [Vector3<f64>; 10] {
        let mut d = [Vector3::zeros(); 10];
        for i in 0..4 {
            d[i] = g[i] * (4.0 * l[i] - 1.0);
        }
        for (e, &(i, j)) in TET_EDGES.iter().enumerate() {
            d[4 + e] = (g[i] * l[j] + g[j] * l[i]) * 4.0;
        }
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::levelset::Sphere;
    use nalgebra::Vector3;

    #[test]
    fn p2_numbers_vertices_then_shared_edges_once() {
        let mesh = BandMesh::new(3, &Sphere::unit());
        let p2 = P2::new(&mesh);
        assert_eq!(p2.n_vertices(), 664);
        // Every edge DOF is shared by all tets around that edge with the same number.
        let mut seen = std::collections::HashMap::new();
        for t in 0..mesh.n_tets() {
            let d = p2.tet_dofs(t);
            for (e, &(i, j)) in TET_EDGES.iter().enumerate() {
                let k = (d[i].min(d[j]), d[i].max(d[j]));
                assert_eq!(*seen.entry(k).or_insert(d[4 + e]), d[4 + e]);
            }
        }
        assert_eq!(seen.len(), p2.edges.len());
    }

    #[test]
    fn p2_basis_is_a_partition_of_unity_and_reproduces_quadratics() {
        let l = [0.1, 0.2, 0.3, 0.4];
        let v = p2::values(&l);
        assert!((v.iter().sum::<f64>() - 1.0).abs() < 1e-14);
        // Reference tet (0,0,0),(1,0,0),(0,1,0),(0,0,1): λ = (1−x−y−z, x, y, z).
        let nodes = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ];
        let mut pts: Vec<[f64; 3]> = nodes.to_vec();
        for &(i, j) in &TET_EDGES {
            pts.push([
                0.5 * (nodes[i][0] + nodes[j][0]),
                0.5 * (nodes[i][1] + nodes[j][1]),
                0.5 * (nodes[i][2] + nodes[j][2]),
            ]);
        }
        let f = |p: &[f64; 3]| p[0] * p[1] + 3.0 * p[2] * p[2] - p[0] + 2.0;
        let x = [l[1], l[2], l[3]];
        let interp: f64 = pts.iter().zip(v).map(|(p, vi)| f(p) * vi).sum();
        assert!((interp - f(&x)).abs() < 1e-14);
        let g = [
            Vector3::new(-1.0, -1.0, -1.0),
            Vector3::x(),
            Vector3::y(),
            Vector3::z(),
        ];
        let grad: Vector3<f64> = pts
            .iter()
            .zip(p2::gradients(&l, &g))
            .map(|(p, gi)| gi * f(p))
            .sum();
        let exact = Vector3::new(x[1] - 1.0, x[0], 6.0 * x[2]);
        assert!((grad - exact).norm() < 1e-13);
    }
}
