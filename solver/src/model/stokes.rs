//! Quasi-static surface Stokes, P2–P1 TraceFEM (solver.md §3):
//!
//!   −P div_Γ(2ν E_s(u)) + α u + ∇_Γ p = f,   div_Γ u = g   on Γ,
//!
//! discretized with u_h ∈ (P2)³ on the active tets (no tangency built in), p_h ∈ P1:
//!
//!   a(u, v) = (2ν E_h(u), E_h(v)) + α(u, v) + τ(u·n, v·n) + ρ_u Σ_i s(u_i, v_i),
//!   b(v, q) = (v, ∇_{Γ_h} q),
//!   a(u, v) + b(v, p) = (f, v),   b(u, q) − ρ_p s(p, q) = −(g, q),
//!
//! E_h(u) = P_h sym(∇u) P_h with the discrete facet normal (forms then depend on traces
//! only; see `assembly::p2::stiffness`), the tangential penalty with the exact normal
//! (the exact solution has u·n_h = O(h), so penalizing that would be inconsistent),
//! τ = c_τ h⁻², ρ_u = h⁻¹, ρ_p = h (s = normal-gradient band form).
//!
//! Null modes (solver.md §3): with α = 0 the constant pressure and the three rigid
//! rotations e_i × x (Killing fields, E_s = 0, tangential) are in the kernel. They are
//! fixed by four Lagrange multipliers: ∫_{Γ_h} u·(e_i × n) = 0 and ∫_{Γ_h} p = 0. The
//! multiplier rows are dense; ordered after the METIS-ordered FE unknowns they add four
//! dense rows to the LDLᵀ factor and keep the matrix symmetric quasi-definite. The
//! rotation constraints may prescribe a rigid rotation ω × x instead of none
//! ([`StokesSystem::set_rotation`]; the exact coupled verification case uses it).
//!
//! Two solution paths (solver.md §7): [`StokesSystem::solve`] factorizes and applies
//! three steps of iterative refinement (verification); [`StokesSystem::solve_iterative`]
//! runs GMRES from the previous solution, preconditioned by the latest factorization,
//! and refactorizes (before the next solve) only when GMRES needed more than a given
//! number of iterations — the per-time-step path, where ν(c) and the force change
//! slowly. Its assembly ([`StokesSystem::assemble_nodal`]) keeps the data-independent
//! forms and the viscous moments of every tet, so that a new ν(c) costs a weighted sum
//! of four element matrices instead of a quadrature.

use crate::assembly::{Assembler, Pattern, SparseMatrix, p2 as k2};
use crate::cut::CutMesh;
use crate::linalg::{Gmres, Precision, SolveScratch, SolveStats, SymmetricFactor};
use crate::mesh::BandMesh;
use crate::space::{DofMap, P2, p2};
use faer::Par;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use std::sync::Arc;
use std::time::Instant;

/// Constants of the Stokes discretization.
#[derive(Clone, Copy, Debug)]
pub struct StokesConstants {
    /// τ = c_τ h⁻². Scanned at levels 3–4 over c_τ = 10…2560 (verification case): the
    /// velocity error is flat, the pressure error falls until c_τ ≈ 100 and is flat
    /// (±10 %) beyond, while ‖u·n‖ keeps falling like 1/c_τ; 100 is the top of the range
    /// solver.md gives.
    pub c_tau: f64,
    /// Zeroth-order coefficient α (0 for the model; the verification case may use 1).
    pub alpha: f64,
    /// Storage precision of the factorization's solves (single for a preconditioner:
    /// half the memory traffic; double for the direct verification solve).
    pub precision: Precision,
}

impl Default for StokesConstants {
    fn default() -> Self {
        Self {
            c_tau: 100.0,
            alpha: 0.0,
            precision: Precision::Double,
        }
    }
}

/// Taylor–Hood DOFs of a tet: 3 velocity components per P2 DOF (index 3a + k), then the
/// P1 pressure DOFs after all velocity DOFs.
pub struct TaylorHood {
    pub p2: P2,
    tets: Vec<[u32; 4]>,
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

/// Upper-triangle entries of the 30×30 velocity block, times the four vertex weights.
const MOMENTS: usize = 4 * 465;

/// The data-independent element forms and the viscous moments, computed at the first
/// [`StokesSystem::assemble_nodal`].
struct FormCache {
    /// Extended-matrix values of penalty, α-mass, divergence coupling, the band
    /// stabilizations and the multiplier rows.
    fixed: Vec<f64>,
    /// Per tet, the extended-matrix position of each local (i, j) entry.
    scatter: Vec<u32>,
    /// Per tet, for r ≤ s < 30 (row-major) and vertex i: W_i[r][s] at `4k + i`.
    moments: Vec<f64>,
}

/// The element forms of the module docs on one tet (row = test, column = trial).
#[derive(Clone, Copy)]
struct Forms<'a> {
    mesh: &'a BandMesh,
    cut: &'a CutMesh,
    tau: f64,
    rho_u: f64,
    rho_p: f64,
    alpha: f64,
}

impl Forms<'_> {
    /// P_h = I − n_h n_hᵀ with the tet's discrete facet normal.
    fn projector(&self, t: usize) -> Matrix3<f64> {
        let nh = self.cut.normal_h[t];
        Matrix3::identity() - nh * nh.transpose()
    }

    /// τ(u·n, v·n) + α(u, v) + b(v, p) + b(u, q) and the velocity and pressure band
    /// stabilizations: everything that does not depend on c.
    fn fixed(&self, t: usize, l: &mut [[f64; 34]; 34]) {
        let cut = self.cut;
        let ph = self.projector(t);
        let g1 = &cut.grad[t];
        let grad_q: [Vector3<f64>; 4] = g1.map(|g| ph * g);
        for q in cut.quad.range(t) {
            let w = cut.quad.weight[q];
            let n = cut.quad.normal[q];
            let nv = p2::values(&cut.quad.lambda[q]);
            for ai in 0..10 {
                for k in 0..3 {
                    let r = 3 * ai + k;
                    for bi in 0..10 {
                        let vv = w * nv[ai] * nv[bi];
                        for m in 0..3 {
                            let mass = if k == m { self.alpha } else { 0.0 };
                            l[r][3 * bi + m] += vv * (mass + self.tau * n[k] * n[m]);
                        }
                    }
                    // b(v, p) = (v, ∇_{Γ_h} p)
                    for i in 0..4 {
                        let bval = w * nv[ai] * grad_q[i][k];
                        l[r][30 + i] += bval;
                        l[30 + i][r] += bval;
                    }
                }
            }
        }
        // Velocity band stabilization, componentwise.
        let mut s2 = [[0.0; 10]; 10];
        k2::normal_gradient(self.mesh, cut, t, &mut s2);
        for ai in 0..10 {
            for bi in 0..10 {
                for k in 0..3 {
                    l[3 * ai + k][3 * bi + k] += self.rho_u * s2[ai][bi];
                }
            }
        }
        // Pressure band stabilization −ρ_p ∫_T (n·∇p)(n·∇q).
        let nt = &cut.normal_moment[t];
        for i in 0..4 {
            for j in 0..4 {
                l[30 + i][30 + j] -= self.rho_p * g1[i].dot(&(nt * g1[j]));
            }
        }
    }

    /// 2(E_h φ_a e_k, E_h φ_b e_m) = (P_h)_km (q_a·q_b) + (q_b)_k (q_a)_m at point q,
    /// q_a = P_h ∇φ_a, for the 30 velocity functions, passed to `visit(r, s, value)`.
    fn strain_products(&self, t: usize, q: usize, mut visit: impl FnMut(usize, usize, f64)) {
        let ph = self.projector(t);
        let qa: [Vector3<f64>; 10] =
            p2::gradients(&self.cut.quad.lambda[q], &self.cut.grad[t]).map(|g| ph * g);
        for ai in 0..10 {
            for k in 0..3 {
                for bi in 0..10 {
                    let qq = qa[ai].dot(&qa[bi]);
                    for m in 0..3 {
                        visit(
                            3 * ai + k,
                            3 * bi + m,
                            ph[(k, m)] * qq + qa[bi][k] * qa[ai][m],
                        );
                    }
                }
            }
        }
    }

    /// (2ν E_h(u), E_h(v)) + (m u, v) with ν and m given at the quadrature points.
    fn viscous(
        &self,
        t: usize,
        viscosity: &impl Fn(usize) -> f64,
        mass: &impl Fn(usize) -> f64,
        l: &mut [[f64; 34]; 34],
    ) {
        for q in self.cut.quad.range(t) {
            let w = self.cut.quad.weight[q];
            let wn = w * viscosity(q);
            self.strain_products(t, q, |r, s, v| l[r][s] += wn * v);
            let m = mass(q);
            if m != 0.0 {
                let nv = p2::values(&self.cut.quad.lambda[q]);
                for ai in 0..10 {
                    for bi in 0..10 {
                        for k in 0..3 {
                            l[3 * ai + k][3 * bi + k] += w * m * nv[ai] * nv[bi];
                        }
                    }
                }
            }
        }
    }

    /// The moments W_i of [`StokesSystem::assemble_nodal`] (layout of [`FormCache`]).
    fn viscous_moments(&self, t: usize, moments: &mut [f64]) {
        for q in self.cut.quad.range(t) {
            let w = self.cut.quad.weight[q];
            let lam = self.cut.quad.lambda[q];
            self.strain_products(t, q, |r, s, v| {
                if s >= r {
                    let k = r * 30 - r * (r + 1) / 2 + s;
                    for i in 0..4 {
                        moments[4 * k + i] += w * lam[i] * v;
                    }
                }
            });
        }
    }

    /// (f, v) − (g, q).
    fn load(
        &self,
        t: usize,
        force: &impl Fn(usize) -> Vector3<f64>,
        divergence: &impl Fn(usize) -> f64,
        rhs: &mut [f64; 34],
    ) {
        for q in self.cut.quad.range(t) {
            let w = self.cut.quad.weight[q];
            let lam = &self.cut.quad.lambda[q];
            let nv = p2::values(lam);
            let f = force(q);
            let g = divergence(q);
            for ai in 0..10 {
                for k in 0..3 {
                    rhs[3 * ai + k] += w * nv[ai] * f[k];
                }
            }
            for i in 0..4 {
                rhs[30 + i] -= w * g * lam[i];
            }
        }
    }
}

/// The assembled Stokes system with its null-mode multipliers and factorization.
pub struct StokesSystem<'a> {
    mesh: &'a BandMesh,
    cut: &'a CutMesh,
    pub space: TaylorHood,
    asm: Assembler<34>,
    pub constants: StokesConstants,
    /// Element-pattern matrix (FE unknowns only), made by the first [`Self::assemble`].
    element: Option<SparseMatrix>,
    /// Extended matrix: FE unknowns, then 3 rotation and 1 pressure-mean multiplier.
    matrix: SparseMatrix,
    /// Position in `matrix` of every entry of `element`.
    element_to_matrix: Vec<u32>,
    /// Constraint rows: ∫ φ_j e_k · (e_i × n) over Γ_h (velocity) and ∫ ψ_j (pressure).
    constraints: [Vec<f64>; 4],
    rhs: Vec<f64>,
    /// Prescribed ∫_{Γ_h} u·(e_i × n) (0: no rigid rotation).
    rotation_target: [f64; 3],
    factor: SymmetricFactor,
    factor_ready: bool,
    /// Renew the factorization before the next solve (see [`Self::solve_iterative`]).
    factor_stale: bool,
    renewal: Renewal,
    /// The price of a factorization in GMRES iterations ([`factorization_price`]).
    renewal_price: f64,
    cache: Option<FormCache>,
    /// The latest solution (FE unknowns and multipliers): the next GMRES guess.
    x: Vec<f64>,
    /// The solution before `x` and the extrapolated initial guess from both.
    x_prev: Vec<f64>,
    guess: Vec<f64>,
    /// b − A x for the previous solution and for the extrapolated guess.
    residual_keep: Vec<f64>,
    residual_guess: Vec<f64>,
    gmres: Option<Gmres>,
    scratch: SolveScratch,
    pub counters: StokesCounters,
    /// Factorization + solve time of the direct path ([`Self::solve`]), ms.
    pub factor_ms: f64,
}

/// Work done by a Stokes system so far.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct StokesCounters {
    pub assemblies: u64,
    pub solves: u64,
    pub iterations: u64,
    pub factorizations: u64,
    /// Wall time of all assemblies, including `assemble_setup_s`.
    pub assemble_s: f64,
    /// One-time part of it: the cached forms and moments of [`StokesSystem::assemble_nodal`].
    pub assemble_setup_s: f64,
    pub factor_s: f64,
    pub solve_s: f64,
}

/// A solution: velocity (3 components per P2 DOF, interleaved) and pressure.
pub struct StokesSolution {
    pub velocity: Vec<f64>,
    pub pressure: Vec<f64>,
    /// ∫_{Γ_h} u·(e_i × n), i = 1..3 (zero up to round-off when the constraint holds).
    pub rotation_moments: [f64; 3],
    /// ‖A x − b‖/‖b‖ after refinement.
    pub relative_residual: f64,
}

/// Time per flop of the numeric factorization relative to that of a GMRES iteration:
/// the factorization works on dense supernodal blocks and runs about 9× faster per flop
/// than the memory-bound single-precision triangular solves and matrix products of an
/// iteration. Measured on this machine kind from the timers of the published runs:
/// prices of 16–19 iterations at level 4 (flop ratio 146) and 25–28 at level 5 (273).
const FACTOR_FLOP_TIME: f64 = 0.11;

/// The cost of one factorization of `factor` in GMRES iterations on a matrix of `nnz`
/// stored entries (lower half): flops of the factorization over those of one iteration
/// (a solve with the factor and a symmetric product, 4 flops per stored entry), scaled
/// by [`FACTOR_FLOP_TIME`]. From the symbolic structure, not from timers, so the renewal
/// schedule, and with it every result, does not depend on the machine's load.
pub fn factorization_price(factor: &SymmetricFactor, nnz: usize) -> f64 {
    let (factorization, solve) = factor.flops();
    FACTOR_FLOP_TIME * factorization / (solve + 4.0 * nnz as f64)
}

/// Rent-or-buy bookkeeping for one factorization: keeping it costs, per solve, the
/// iterations beyond a fresh factor's; renewing it costs one factorization.
///
/// The first solve after a factorization is not booked: it is made from that solve's
/// own matrix, so its 1–2 iterations are no factor's cost on the next system. In the
/// spinodal phase (level 4, t < 10 s) a factor from the previous solve already needs
/// ~7 iterations however fresh it is. Counted against the exact solve, that reads as
/// staleness: level 4, 0 → 10 s then made 15 factorizations instead of 13 for the
/// same iterations (386 against 387).
#[derive(Clone, Copy, Debug, Default)]
struct Renewal {
    /// The exact first solve has been booked.
    exact_done: bool,
    /// The fewest iterations of a later solve (a fresh factor's cost).
    fresh: Option<usize>,
    /// Iterations spent above `fresh` by the later solves.
    excess: usize,
}

impl Renewal {
    /// Books one solve; true once the excess has reached `price`, the cost of a
    /// factorization in iterations.
    fn book(&mut self, iterations: usize, price: f64) -> bool {
        if !self.exact_done {
            self.exact_done = true;
            return false;
        }
        let fresh = self.fresh.map_or(iterations, |f| f.min(iterations));
        self.fresh = Some(fresh);
        self.excess += iterations - fresh;
        self.excess as f64 >= price
    }
}

impl<'a> StokesSystem<'a> {
    /// Builds the space, patterns, constraint rows and the symbolic factorization.
    pub fn new(mesh: &'a BandMesh, cut: &'a CutMesh, constants: StokesConstants) -> Self {
        let space = TaylorHood {
            p2: P2::new(mesh),
            tets: mesh.tets.clone(),
        };
        let asm: Assembler<34> = Assembler::new(mesh, &space);
        let n_vel = 3 * space.p2.n_dofs();
        let n_fe = space.n_dofs();

        // Constraint rows.
        let mut constraints: [Vec<f64>; 4] = std::array::from_fn(|_| vec![0.0; n_fe]);
        for t in 0..mesh.n_tets() {
            let d = space.tet_dofs(t);
            for q in cut.quad.range(t) {
                let w = cut.quad.weight[q];
                let n = cut.quad.normal[q];
                let v = p2::values(&cut.quad.lambda[q]);
                for m in 0..3 {
                    let k = Vector3::ith(m, 1.0).cross(&n);
                    for a in 0..10 {
                        for c in 0..3 {
                            constraints[m][d[3 * a + c] as usize] += w * v[a] * k[c];
                        }
                    }
                }
                for i in 0..4 {
                    constraints[3][d[30 + i] as usize] += w * cut.quad.lambda[q][i];
                }
            }
        }

        // Extended pattern: element columns get the multiplier rows appended (dense in
        // the velocity or pressure block), multiplier columns are dense with a diagonal.
        let ep = &asm.pattern;
        let n = n_fe + 4;
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::with_capacity(ep.nnz() + 8 * n_fe);
        let mut element_to_matrix = vec![0u32; ep.nnz()];
        col_ptr.push(0u32);
        for j in 0..n_fe {
            for k in ep.col_ptr[j] as usize..ep.col_ptr[j + 1] as usize {
                element_to_matrix[k] = row_idx.len() as u32;
                row_idx.push(ep.row_idx[k]);
            }
            if j < n_vel {
                row_idx.extend((0..3).map(|m| (n_fe + m) as u32));
            } else {
                row_idx.push((n_fe + 3) as u32);
            }
            col_ptr.push(row_idx.len() as u32);
        }
        for m in 0..4 {
            let range = if m < 3 { 0..n_vel } else { n_vel..n_fe };
            row_idx.extend(range.map(|i| i as u32));
            row_idx.push((n_fe + m) as u32);
            col_ptr.push(row_idx.len() as u32);
        }
        let pattern = Arc::new(Pattern::from_csc(n, col_ptr, row_idx));
        let matrix = SparseMatrix::zeros(pattern.clone());
        let mut perm = crate::ordering::nested_dissection(ep);
        perm.extend((n_fe..n).map(|i| i as u32));
        let factor = SymmetricFactor::with_precision(
            pattern.symbolic(),
            Some(&perm),
            Par::Seq,
            constants.precision,
        )
        .expect("symbolic analysis of the Stokes system");
        let scratch = factor.new_scratch();
        let renewal_price = factorization_price(&factor, matrix.values.len());
        Self {
            mesh,
            cut,
            space,
            asm,
            constants,
            element: None,
            matrix,
            element_to_matrix,
            constraints,
            rhs: vec![0.0; n],
            rotation_target: [0.0; 3],
            factor,
            factor_ready: false,
            factor_stale: false,
            renewal: Renewal::default(),
            renewal_price,
            cache: None,
            x: vec![0.0; n],
            x_prev: vec![0.0; n],
            guess: vec![0.0; n],
            residual_keep: vec![0.0; n],
            residual_guess: vec![0.0; n],
            gmres: None,
            scratch,
            counters: StokesCounters::default(),
            factor_ms: 0.0,
        }
    }

    /// Prescribes the rigid rotation ω × x through the constraint values
    /// ∫_{Γ_h} (ω × x)·(e_i × n) (quadrature of the exact field). Takes effect at the
    /// next `assemble`.
    pub fn set_rotation(&mut self, omega: Vector3<f64>) {
        let cut = self.cut;
        self.rotation_target = std::array::from_fn(|m| {
            let e = Vector3::ith(m, 1.0);
            (0..cut.quad.x.len())
                .map(|q| {
                    let x = cut.quad.x[q].normalize();
                    cut.quad.weight[q] * omega.cross(&x).dot(&e.cross(&cut.quad.normal[q]))
                })
                .sum()
        });
    }

    pub fn n_velocity(&self) -> usize {
        3 * self.space.p2.n_dofs()
    }

    pub fn n_pressure(&self) -> usize {
        self.space.p2.n_vertices()
    }

    fn forms(&self) -> Forms<'a> {
        let h = self.mesh.h;
        Forms {
            mesh: self.mesh,
            cut: self.cut,
            tau: self.constants.c_tau / (h * h),
            rho_u: 1.0 / h,
            rho_p: h,
            alpha: self.constants.alpha,
        }
    }

    /// Assembles matrix and right-hand side with viscosity ν, zeroth-order coefficient
    /// m (added to `constants.alpha`; ρ'/Δt with inertia), force f and divergence g
    /// given at the surface quadrature points (by index).
    pub fn assemble(
        &mut self,
        viscosity: impl Fn(usize) -> f64 + Sync,
        mass: impl Fn(usize) -> f64 + Sync,
        force: impl Fn(usize) -> Vector3<f64> + Sync,
        divergence: impl Fn(usize) -> f64 + Sync,
    ) {
        let t0 = Instant::now();
        let forms = self.forms();
        let n_fe = self.space.n_dofs();
        let element = self.element.get_or_insert_with(|| self.asm.new_matrix());
        self.asm
            .assemble_matrix_and_vector(element, &mut self.rhs[..n_fe], |t, l, rhs| {
                *l = [[0.0; 34]; 34];
                *rhs = [0.0; 34];
                forms.fixed(t, l);
                forms.viscous(t, &viscosity, &mass, l);
                forms.load(t, &force, &divergence, rhs);
            });
        let m = &mut self.matrix.values;
        for (k, &e) in self.element_to_matrix.iter().enumerate() {
            m[e as usize] = element.values[k];
        }
        self.fill_constraints_and_targets();
        self.counters.assemblies += 1;
        self.counters.assemble_s += t0.elapsed().as_secs_f64();
    }

    /// As [`Self::assemble`] without a mass coefficient, for a viscosity that is linear
    /// on most tets: where `nodal_viscosity(t)` gives the values ν_i at the tet's four
    /// vertices with ν(x) = Σ_i λ_i(x) ν_i at its quadrature points, the viscous element
    /// matrix is Σ_i ν_i W_i with the moments W_i = Σ_q w_q λ_i(x_q) 2(E_h φ, E_h φ)(x_q),
    /// computed once; elsewhere (`None`, e.g. where a clamp bends ν(c)) it is integrated
    /// point by point with `viscosity`. The data-independent forms and the multiplier
    /// rows are kept assembled, and the tets scatter straight into the extended matrix.
    /// Same matrix as [`Self::assemble`] up to round-off; the cache holds 4 × 465
    /// doubles per tet, a copy of the matrix values and a scatter map (≈ 0.2 GB at
    /// level 4, ≈ 0.9 GB at level 5).
    pub fn assemble_nodal(
        &mut self,
        nodal_viscosity: impl Fn(usize) -> Option<[f64; 4]> + Sync,
        viscosity: impl Fn(usize) -> f64 + Sync,
        force: impl Fn(usize) -> Vector3<f64> + Sync,
        divergence: impl Fn(usize) -> f64 + Sync,
    ) {
        let t0 = Instant::now();
        let forms = self.forms();
        if self.cache.is_none() {
            let mut fixed = self.asm.new_matrix();
            self.asm.assemble_matrix(&mut fixed, |t, l| {
                *l = [[0.0; 34]; 34];
                forms.fixed(t, l);
            });
            let mut extended = vec![0.0; self.matrix.values.len()];
            for (k, &e) in self.element_to_matrix.iter().enumerate() {
                extended[e as usize] = fixed.values[k];
            }
            drop(fixed);
            self.fill_constraints(&mut extended);
            let to_matrix = &self.element_to_matrix;
            let scatter = (self.asm.pattern.scatter.par_iter())
                .map(|&k| to_matrix[k as usize])
                .collect();
            let mut moments = vec![0.0; self.mesh.n_tets() * MOMENTS];
            moments
                .par_chunks_mut(MOMENTS)
                .enumerate()
                .for_each(|(t, w)| forms.viscous_moments(t, w));
            self.cache = Some(FormCache {
                fixed: extended,
                scatter,
                moments,
            });
            self.counters.assemble_setup_s = t0.elapsed().as_secs_f64();
        }
        let cache = self.cache.as_ref().expect("cache built above");
        (self.matrix.values.par_iter_mut())
            .zip(&cache.fixed)
            .for_each(|(v, f)| *v = *f);
        let n_fe = self.space.n_dofs();
        self.rhs[..n_fe].iter_mut().for_each(|v| *v = 0.0);
        let zero = |_: usize| 0.0;
        let kernel = |t: usize, l: &mut [[f64; 34]; 34], rhs: &mut [f64; 34]| {
            match nodal_viscosity(t) {
                Some(nu) => {
                    let w = &cache.moments[t * MOMENTS..(t + 1) * MOMENTS];
                    let mut k = 0;
                    for r in 0..30 {
                        for s in r..30 {
                            let m = &w[4 * k..4 * k + 4];
                            let v = nu[0] * m[0] + nu[1] * m[1] + nu[2] * m[2] + nu[3] * m[3];
                            l[r][s] = v;
                            l[s][r] = v;
                            k += 1;
                        }
                    }
                }
                None => forms.viscous(t, &viscosity, &zero, l),
            }
            forms.load(t, &force, &divergence, rhs);
        };
        // SAFETY: `scatter` composes the element pattern's scatter with the injective
        // map of element entries into the extended matrix.
        unsafe {
            self.asm.add_matrix_and_vector(
                &mut self.matrix.values,
                &cache.scatter,
                &mut self.rhs[..n_fe],
                kernel,
            )
        };
        self.shift_pressure_and_set_targets();
        self.counters.assemblies += 1;
        self.counters.assemble_s += t0.elapsed().as_secs_f64();
    }

    /// The multiplier rows and columns of the extended matrix: the constraint values
    /// in the FE columns and rows, zero on the multipliers' diagonal.
    fn fill_constraints(&self, values: &mut [f64]) {
        let n_fe = self.space.n_dofs();
        let n_vel = self.n_velocity();
        let p = &*self.matrix.pattern;
        for j in 0..n_fe {
            let end = p.col_ptr[j + 1] as usize;
            if j < n_vel {
                for c in 0..3 {
                    values[end - 3 + c] = self.constraints[c][j];
                }
            } else {
                values[end - 1] = self.constraints[3][j];
            }
        }
        for c in 0..4 {
            let col = n_fe + c;
            let (s, e) = (p.col_ptr[col] as usize, p.col_ptr[col + 1] as usize);
            let range = if c < 3 { 0..n_vel } else { n_vel..n_fe };
            for (slot, i) in (s..e - 1).zip(range) {
                values[slot] = self.constraints[c][i];
            }
            values[e - 1] = 0.0;
        }
    }

    fn fill_constraints_and_targets(&mut self) {
        let mut values = std::mem::take(&mut self.matrix.values);
        self.fill_constraints(&mut values);
        self.matrix.values = values;
        self.shift_pressure_and_set_targets();
    }

    /// The pressure Schur complement is singular along constants until the mean
    /// multiplier (eliminated last) enters; a shift of 1e-10 relative on the pressure
    /// diagonal keeps every pivot of the elimination away from zero. Then the
    /// multiplier rows of the right-hand side (the FE rows hold the element load).
    fn shift_pressure_and_set_targets(&mut self) {
        let n_fe = self.space.n_dofs();
        let n_vel = self.n_velocity();
        let m = &mut self.matrix;
        let p = &*m.pattern;
        let scale = m
            .values
            .par_iter()
            .map(|v| v.abs())
            .reduce(|| 0.0, f64::max);
        let area: f64 = self.constraints[3].iter().sum();
        for i in n_vel..n_fe {
            let k = p.find(i, i).expect("pressure diagonal");
            m.values[k] -= 1e-10 * scale * self.constraints[3][i] / area;
        }
        self.rhs[n_fe..n_fe + 3].copy_from_slice(&self.rotation_target);
        self.rhs[n_fe + 3] = 0.0;
    }

    fn refactor(&mut self) {
        let t0 = Instant::now();
        // No dynamic regularization: with expected signs and ε/δ set, faer reported a zero
        // pivot at a pressure row of this matrix; the pressure shift of `assemble` and the
        // multipliers ordered last make every pivot well defined without it.
        self.factor
            .refactor_ldlt(&self.matrix, None, 0.0, 0.0)
            .expect("the Stokes system with its multipliers has an LDLᵀ factorization");
        self.factor_ready = true;
        self.factor_stale = false;
        self.renewal = Renewal::default();
        self.counters.factorizations += 1;
        self.counters.factor_s += t0.elapsed().as_secs_f64();
    }

    /// GMRES on the assembled system from the previous solution, preconditioned by the
    /// latest factorization (made now if there is none). The factor is renewed before
    /// the next solve when the iterations it has cost beyond a fresh factor's add up to
    /// what one factorization costs (`Renewal`): the excess is counted against the
    /// fewest iterations of a solve since the factorization, and the price in
    /// iterations is [`factorization_price`], from the factor's flops (16 at level 4,
    /// 30 at level 5; the timers of the runs gave 16–19 and 25–28). That is the balance
    /// of the rent-or-buy problem: the iterations lost to a stale factor do not exceed
    /// what renewing it costs, at any level, without a per-level threshold. A single
    /// solve of more than `refactor_after` iterations renews it too, and one that
    /// exceeds 3 × `refactor_after` (a sudden change) is finished with a fresh factor.
    /// Renewing before the solve rather than inside it saves the iterations spent on the
    /// stale factor: at level 4 that was 25 of every ~200.
    /// Returns the iterations of this call.
    ///
    /// The initial guess is the previous solution x_k or, with `extrapolate` = s > 0, the
    /// linear extrapolation x_k + s(x_k − x_{k−1}) (s = Δt_new/Δt_old when the data move
    /// smoothly in time), whichever has the smaller residual; GMRES starts from that
    /// residual, so the choice costs one product with the matrix (a third of an
    /// iteration).
    pub fn solve_iterative(
        &mut self,
        rtol: f64,
        refactor_after: usize,
        extrapolate: f64,
    ) -> SolveStats {
        let t0 = Instant::now();
        let factor_before = self.counters.factor_s;
        if !self.factor_ready || self.factor_stale {
            self.refactor();
        }
        let n = self.matrix.n();
        let residual = |m: &SparseMatrix, x: &[f64], r: &mut [f64], b: &[f64]| {
            m.mul_symmetric(x, r);
            r.iter_mut().zip(b).for_each(|(r, b)| *r = b - *r);
            crate::linalg::norm(r)
        };
        // The residuals of both guesses are kept: GMRES starts from the chosen one's.
        let r_keep = residual(&self.matrix, &self.x, &mut self.residual_keep, &self.rhs);
        let mut use_guess = false;
        if extrapolate > 0.0 && self.counters.solves >= 2 {
            for ((g, x), p) in self.guess.iter_mut().zip(&self.x).zip(&self.x_prev) {
                *g = x + extrapolate * (x - p);
            }
            let r_extra = residual(
                &self.matrix,
                &self.guess,
                &mut self.residual_guess,
                &self.rhs,
            );
            use_guess = r_extra < r_keep;
        }
        self.x_prev.copy_from_slice(&self.x);
        if use_guess {
            self.x.copy_from_slice(&self.guess);
        }
        let mut gmres = self.gmres.take().unwrap_or_else(|| Gmres::new(n, 30));
        let mut total = SolveStats::default();
        for attempt in 0..2 {
            let cap = if attempt == 0 {
                3 * refactor_after
            } else {
                300
            };
            let (matrix, factor, scratch) = (&self.matrix, &self.factor, &mut self.scratch);
            let stats = gmres.solve_from(
                |x, y| matrix.mul_symmetric(x, y),
                |v| factor.solve_with(v, scratch),
                &self.rhs,
                &mut self.x,
                (attempt == 0).then_some(if use_guess {
                    &self.residual_guess
                } else {
                    &self.residual_keep
                }),
                rtol,
                cap,
            );
            total.iterations += stats.iterations;
            total.relative_residual = stats.relative_residual;
            total.converged = stats.converged;
            if stats.converged || attempt == 1 {
                self.factor_stale = self.account(stats.iterations, refactor_after);
                break;
            }
            // The previous factorization is too stale for this system.
            self.refactor();
        }
        self.gmres = Some(gmres);
        self.counters.solves += 1;
        self.counters.iterations += total.iterations as u64;
        self.counters.solve_s +=
            t0.elapsed().as_secs_f64() - (self.counters.factor_s - factor_before);
        total
    }

    /// Books a solve of `iterations` against the current factor; true when the factor
    /// should be renewed before the next solve (the rule of [`Self::solve_iterative`]).
    fn account(&mut self, iterations: usize, refactor_after: usize) -> bool {
        self.renewal.book(iterations, self.renewal_price) || iterations > refactor_after
    }

    /// The price of a factorization in GMRES iterations used by the renewal rule.
    pub fn renewal_price(&self) -> f64 {
        self.renewal_price
    }

    /// Velocity of the latest iterative solve (3 components per P2 DOF, interleaved).
    pub fn velocity(&self) -> &[f64] {
        &self.x[..self.n_velocity()]
    }

    /// Pressure of the latest iterative solve.
    pub fn pressure(&self) -> &[f64] {
        &self.x[self.n_velocity()..self.space.n_dofs()]
    }

    /// ∫_{Γ_h} u·(e_i × n) of the latest iterative solve.
    pub fn rotation_moments(&self) -> [f64; 3] {
        let n_vel = self.n_velocity();
        std::array::from_fn(|m| crate::linalg::dot(&self.constraints[m][..n_vel], self.velocity()))
    }

    /// Factorizes (LDLᵀ, quasi-definite, multipliers last) and solves, with three steps
    /// of iterative refinement against the exact matrix.
    pub fn solve(&mut self) -> StokesSolution {
        let t0 = Instant::now();
        self.refactor();
        let mut x = self.rhs.clone();
        self.factor.solve_in_place(&mut x);
        let mut r = vec![0.0; x.len()];
        for _ in 0..3 {
            self.matrix.mul_symmetric(&x, &mut r);
            r.iter_mut().zip(&self.rhs).for_each(|(r, b)| *r = b - *r);
            self.factor.solve_in_place(&mut r);
            x.iter_mut().zip(&r).for_each(|(x, d)| *x += d);
        }
        self.matrix.mul_symmetric(&x, &mut r);
        r.iter_mut().zip(&self.rhs).for_each(|(r, b)| *r -= b);
        let relative_residual =
            crate::linalg::norm(&r) / crate::linalg::norm(&self.rhs).max(f64::MIN_POSITIVE);
        self.factor_ms += t0.elapsed().as_secs_f64() * 1e3;
        if std::env::var_os("RAFTSWEEP_DEBUG_STOKES").is_some() {
            eprintln!(
                "stokes: {} unknowns, factor nnz {}, assembly {:.0} ms, factorization + solve {:.0} ms, relative residual {relative_residual:.1e}",
                self.matrix.n(),
                self.factor.factor_nnz(),
                self.counters.assemble_s * 1e3,
                self.factor_ms
            );
        }
        let n_vel = self.n_velocity();
        let n_fe = self.space.n_dofs();
        let velocity = x[..n_vel].to_vec();
        let rotation_moments =
            std::array::from_fn(|m| crate::linalg::dot(&self.constraints[m][..n_vel], &velocity));
        StokesSolution {
            velocity,
            pressure: x[n_vel..n_fe].to_vec(),
            rotation_moments,
            relative_residual,
        }
    }

    /// Nonzeros of the LDLᵀ factor.
    pub fn factor_nnz(&self) -> usize {
        self.factor.factor_nnz()
    }

    pub fn assembler(&self) -> &Assembler<34> {
        &self.asm
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::levelset::Sphere;

    /// The factor is renewed once the iterations beyond a fresh factor's reach the
    /// price of a factorization, counted against the fewest seen since it was made,
    /// the first solve (on the factor's own matrix) aside.
    #[test]
    fn renewal_waits_until_the_excess_iterations_pay_for_a_factorization() {
        let mut r = Renewal::default();
        // Exact first solve (1), fresh 2; then 5 each (3 in excess): 3, 6, 9 < 10, 12 ≥ 10.
        let due: Vec<bool> = [1, 2, 5, 5, 5, 5]
            .iter()
            .map(|&i| r.book(i, 10.0))
            .collect();
        assert_eq!(due, [false, false, false, false, false, true]);
        // The exact first solve is no baseline, however low: steady 7s never renew.
        let mut r = Renewal::default();
        assert!(!r.book(1, 10.0));
        assert!((0..100).all(|_| !r.book(7, 10.0)));
        // A later solve below the fresh count lowers it for what follows.
        let mut r = Renewal::default();
        assert!(!r.book(1, 10.0));
        assert!(!r.book(4, 10.0));
        assert!(!r.book(2, 10.0));
        assert_eq!((r.fresh, r.excess), (Some(2), 0));
        assert!(r.book(12, 10.0));
        // A price below one iteration renews at the first booked excess.
        let mut r = Renewal::default();
        assert!(!r.book(1, 0.5));
        assert!(!r.book(3, 0.5));
        assert!(r.book(4, 0.5));
    }

    /// The cached-moment assembly reproduces the point-by-point one, with a viscosity
    /// that is linear on every tet and handed over as vertex values on two thirds of
    /// them (the rest take the quadrature path inside `assemble_nodal`).
    #[test]
    fn cached_moments_reproduce_the_quadrature_assembly() {
        let sphere = Sphere::unit();
        let mesh = BandMesh::new(2, &sphere);
        let cut = CutMesh::new(&mesh, &sphere);
        let vertex_nu = |v: u32| 1.0 + 0.9 * (0.37 * f64::from(v)).sin();
        let mut nu_q = vec![0.0; cut.quad.x.len()];
        for t in 0..mesh.n_tets() {
            let v = mesh.tets[t];
            for q in cut.quad.range(t) {
                let lam = cut.quad.lambda[q];
                nu_q[q] = (0..4).map(|i| lam[i] * vertex_nu(v[i])).sum();
            }
        }
        let force = |q: usize| {
            let x = cut.quad.x[q];
            Vector3::new(x.y, -x.z * x.x, 1.0)
        };
        let mut reference = StokesSystem::new(&mesh, &cut, StokesConstants::default());
        reference.assemble(|q| nu_q[q], |_| 0.0, force, |q| cut.quad.x[q].x);
        let mut cached = StokesSystem::new(&mesh, &cut, StokesConstants::default());
        for _ in 0..2 {
            cached.assemble_nodal(
                |t| (t % 3 != 0).then(|| mesh.tets[t].map(vertex_nu)),
                |q| nu_q[q],
                force,
                |q| cut.quad.x[q].x,
            );
        }
        let scale = reference
            .matrix
            .values
            .iter()
            .fold(0.0f64, |a, v| a.max(v.abs()));
        let max_diff =
            |a: &[f64], b: &[f64]| (a.iter().zip(b)).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
        let worst = max_diff(&reference.matrix.values, &cached.matrix.values);
        assert!(
            worst <= 1e-13 * scale,
            "matrix differs by {worst:e} (scale {scale:e})"
        );
        let rhs_diff = max_diff(&reference.rhs, &cached.rhs);
        assert!(rhs_diff <= 1e-14, "right-hand side differs by {rhs_diff:e}");
        // The viscous part is not trivially zero: a different viscosity changes it.
        cached.assemble_nodal(
            |t| Some(mesh.tets[t].map(|v| 2.0 * vertex_nu(v))),
            |q| 2.0 * nu_q[q],
            force,
            |q| cut.quad.x[q].x,
        );
        let changed = max_diff(&reference.matrix.values, &cached.matrix.values);
        assert!(changed > 1e-3 * scale, "{changed:e}");
    }
}
