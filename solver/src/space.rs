//! Finite element spaces on the active tetrahedra (solver.md §3).
//!
//! The P1 trace space is the restriction of continuous piecewise linears on the active
//! tets; its degrees of freedom are exactly the band mesh's vertices, which are already
//! numbered compactly in grid order. The P2 velocity space (issue: flow) adds one DOF per
//! active edge on top of these and reuses the same tets, colours and quadrature.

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
