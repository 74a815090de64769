//! Every numerical constant of the discretization in one documented struct
//! (docs/numerics.md, “Quadrature and stabilization”), plus the P1 trace-FE setup shared by all models.

use crate::assembly::{Assembler, local};
use crate::cut::CutMesh;
use crate::levelset::Sphere;
use crate::linalg::SparseMatrix;
use crate::mesh::BandMesh;
use crate::space::P1;

pub use raftsweep_contract::discretization::Discretization;

/// The band mesh, cut geometry, P1 space, assembler and the P1 matrices that never
/// change during a run: surface mass M, stiffness K and normal-gradient form S.
pub struct SurfaceP1 {
    pub sphere: Sphere,
    pub mesh: BandMesh,
    pub cut: CutMesh,
    pub space: P1,
    pub assembler: Assembler,
    pub mass: SparseMatrix,
    pub stiffness: SparseMatrix,
    pub normal_stab: SparseMatrix,
}

impl SurfaceP1 {
    pub fn new(level: u32, sphere: Sphere) -> Self {
        let mesh = BandMesh::new(level, &sphere);
        let cut = CutMesh::new(&mesh, &sphere);
        let space = P1::new(&mesh);
        let assembler = Assembler::new(&mesh, &space);
        let mut mass = assembler.new_matrix();
        let mut stiffness = assembler.new_matrix();
        let mut normal_stab = assembler.new_matrix();
        assembler.assemble_matrix(&mut mass, |t, l| local::mass(&cut, t, l));
        assembler.assemble_matrix(&mut stiffness, |t, l| local::stiffness(&cut, t, l));
        assembler.assemble_matrix(&mut normal_stab, |t, l| local::normal_gradient(&cut, t, l));
        Self {
            sphere,
            mesh,
            cut,
            space,
            assembler,
            mass,
            stiffness,
            normal_stab,
        }
    }

    pub fn n_dofs(&self) -> usize {
        self.mesh.n_vertices()
    }

    pub fn h(&self) -> f64 {
        self.mesh.h
    }

    /// `a`·M + `b`·K + `c`·S as a new matrix on the shared pattern.
    pub fn combine(&self, a: f64, b: f64, c: f64) -> SparseMatrix {
        let mut m = self.mass.clone();
        m.values
            .iter_mut()
            .zip(&self.stiffness.values)
            .zip(&self.normal_stab.values)
            .for_each(|((m, k), s)| *m = a * *m + b * k + c * s);
        m
    }

    /// L2(Γ_h) norm of a P1 field, ‖u‖ = (uᵀ M u)^½.
    pub fn l2_norm(&self, u: &[f64]) -> f64 {
        self.mass.quadratic_form(u).max(0.0).sqrt()
    }

    /// ∫_{Γ_h} u.
    pub fn integral(&self, u: &[f64]) -> f64 {
        let a = &self.assembler;
        a.integrate(|t| {
            let d = a.tet_dofs(t);
            self.cut
                .quad
                .range(t)
                .map(|q| self.cut.quad.weight[q] * local::interpolate(&self.cut, &d, q, u))
                .sum()
        })
    }
}
