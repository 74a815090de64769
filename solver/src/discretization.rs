//! Every numerical constant of the discretization in one documented struct
//! (solver.md §3), plus the P1 trace-FE setup shared by all models.

use crate::assembly::{Assembler, local};
use crate::cut::CutMesh;
use crate::levelset::Sphere;
use crate::linalg::SparseMatrix;
use crate::mesh::BandMesh;
use crate::space::P1;
use serde::{Deserialize, Serialize};

/// Numerical constants. Defaults and their sources:
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Discretization {
    /// Normal-gradient stabilization of the P1 fields c, μ: weight ρ = `stab_p1`·h on
    /// ∫_band (n·∇u)(n·∇v). Theory allows ρ ∈ [h, h⁻¹] (Grande, Lehrenfeld, Reusken 2018);
    /// ~h keeps the stabilized mass within O(h²) of the surface mass.
    pub stab_p1: f64,
    /// Linear stabilization β of the Cahn–Hilliard step, μ = f0'(c*) + β(c − c*) − ε²Δc.
    /// Energy stability needs β ≥ ¼ max|f0''| = 1/8 (solver.md §4); 1 is the spec value.
    pub beta: f64,
    /// Relative residual to which Krylov solves are converged.
    pub krylov_rtol: f64,
    /// Krylov iterations after which the stale preconditioner is refactorized.
    pub krylov_refactor_after: usize,
    /// Fill-reducing ordering of the factorizations (nested dissection: less fill on
    /// band matrices than AMD, see `raftsweep-sim bench`).
    pub ordering: crate::ordering::Ordering,
    /// Storage precision of the preconditioner factorization (single: half the memory
    /// traffic per triangular solve; GMRES keeps the solution in double precision).
    pub preconditioner: crate::linalg::Precision,
    /// Tangential penalty τ = c_τ h⁻² of the surface Stokes problem (see
    /// `model::stokes::StokesConstants`: results flat in c_τ from ~100 on).
    pub stokes_c_tau: f64,
    /// The flow is re-solved when c has changed by more than this since the last
    /// Stokes solve, ‖c − c_flow‖/‖c‖ in the Γ_h mass norm (0: every step), ...
    pub flow_update_tol: f64,
    /// ... or when the stale velocity has carried c further than this fraction of the
    /// interface width ε̂ from where the current one would have (estimated from how
    /// fast u changed between the last two solves). A stale velocity changes c only
    /// through transport, by about that displacement times |∇c| ~ 1/ε̂; see
    /// `model::flow` for the validation against solving every step.
    pub flow_displacement_tol: f64,
    /// ... and after every step of at least this multiple of the coupling time
    /// τ_B = ν h²/(Σ'ε̂²), ν the smaller viscosity (`model::flow::coupling_time`): a velocity held over such
    /// steps oscillates.
    pub flow_lag_step_limit: f64,
    /// Multiple A of the semi-implicit flow coupling γ = A·Σ'/(4ν_min) in the
    /// Cahn–Hilliard step (`model::ch`, "Flow coupling"): A ≥ 1 bounds the flow's
    /// transport operator, which makes the lagged-velocity step energy-stable at any
    /// Δt; 0 is the plain explicit coupling, stable only for steps ≲ 8 τ_B. Steps
    /// below 4 τ_B, where that coupling is stable alone, get it scaled by τ/(4 τ_B).
    pub flow_stabilization: f64,
    /// Relative residual of the Stokes GMRES solves. 1e-4 is two orders below the
    /// velocity change the lagging above tolerates. Rejected: 1e-6, which gives the same
    /// steps and energies for more iterations. See docs/numerics.md, section
    /// “Preconditioning and solves”.
    pub stokes_rtol: f64,
    /// A Stokes solve needing more GMRES iterations than this renews the factorization
    /// before the next solve. Between such solves the factor is renewed once the
    /// iterations it cost beyond a fresh factor's pay for one factorization (priced from
    /// its flops, `linalg::renewal::factorization_price`). 10 keeps the solves that
    /// exceed the count rare at level 5, where a factorization is expensive. Rejected:
    /// 20 (slower at level 4) and 6 (about four times as many renewals at level 5). See
    /// docs/numerics.md, section “Stokes factor renewal”.
    pub stokes_refactor_after: usize,
}

impl Default for Discretization {
    fn default() -> Self {
        Self {
            stab_p1: 1.0,
            beta: 1.0,
            krylov_rtol: 1e-8,
            krylov_refactor_after: 8,
            ordering: crate::ordering::Ordering::NestedDissection,
            preconditioner: crate::linalg::Precision::Single,
            stokes_c_tau: 100.0,
            flow_update_tol: 0.1,
            flow_displacement_tol: 0.05,
            flow_lag_step_limit: 0.5,
            flow_stabilization: 1.0,
            stokes_rtol: 1e-4,
            stokes_refactor_after: 10,
        }
    }
}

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
