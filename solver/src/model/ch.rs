//! Surface Cahn–Hilliard with degenerate mobility, stabilized linear scheme and
//! adaptive BDF1/BDF2 time stepping (solver.md §2, §4).
//!
//! Continuous model on Γ (scaled units, R = 1, time in s):
//!
//!   ∂t c + div_Γ(c u) − div_Γ(D̂ m(c) ∇_Γ μ) = f,   μ = f0'(c) − ε̂² Δ_Γ c,
//!
//! with m(c) = max(c(1−c), 0) and f0(c) = c²(1−c)²/4 (u = 0 and f = 0 in the `ch`
//! model; a given u and f serve the advected verification case).
//!
//! Discrete step t_n → t_{n+1} = t_n + τ, P1 trace FE for (c, μ), stabilized mass
//! M_s = M + ρS (S the normal-gradient form, ρ = `stab_p1`·h), L = βM_s + ε̂²K:
//!
//!   M_s c + τ_e K_m(c*) μ = M_s c_hist + τ_e [(c* u, ∇_Γ v) + (f, v)]
//!   M_s μ − L c          = (f0'(c*), v) − β M_s c*
//!
//! BDF1: c* = cⁿ, c_hist = cⁿ, τ_e = τ. Variable-step BDF2 with r = τ/τ_{n−1},
//! α = (1+2r)/(1+r): c* = (1+r)cⁿ − r c^{n−1}, c_hist = [(1+r)cⁿ − r²/(1+r) c^{n−1}]/α,
//! τ_e = τ/α. K_m(c*) is the degenerate stiffness (D̂ m(c*)∇_Γμ, ∇_Γv). Transport is
//! explicit in c* with the lagged velocity: it keeps the matrix symmetric, costs one
//! order of accuracy in neither scheme, and conserves ∫c exactly (v = 1 kills it).
//!
//! With the μ-equation first and unknowns (c, μ) interleaved per node, the matrix is
//! symmetric and quasi-definite:
//!
//!   [ −L    M_s  ] [c]   [g]
//!   [ M_s  τ_e K_m] [μ] = [h]
//!
//! so an LDLᵀ without pivoting exists for an ordering that eliminates c_i before μ_i
//! (nested dissection of the P1 graph, expanded per node). Only τ_e K_m changes
//! between solves, so the factorization of an earlier matrix preconditions GMRES; it is
//! refactored when GMRES needs more than `krylov_refactor_after` iterations
//! (solver.md §7). The BDF1 and BDF2 systems of a step depend only on old data, so they
//! are assembled and solved side by side on two threads (each triangular solve is
//! memory-bound and single-threaded), each with the factorization of its own scheme's
//! matrix (`Slot`).
//!
//! Flow coupling (`nsch`): the transport (c* u, ∇v) uses the velocity of the last flow
//! solve, a delayed explicit treatment of the flow's feedback on c. On its own it is
//! stable only for steps up to ~8–10 τ_B (`model::flow::coupling_time`; at level 4
//! max|u| grew ×1.25 per step at 3–3.5 s, and Δt cycled around 2–3 s with rejections
//! where the published runs take 4 s). The step therefore adds the semi-implicit term
//!
//!   τ_e γ (|P∇c*|² (μ − μⁿ − mean_w(μ − μⁿ)), v),   γ = A·Σ'/(4ν_min),
//!
//! to the c equation (μ at the new level, μⁿ of the current state, mean_w the
//! |P∇c*|²-weighted mean). Why it works: the quasi-static velocity is u = −Σ'S⁻¹(c∇μ),
//! so the transport acts on μ as the operator F: μ ↦ Σ'⟨S⁻¹(c∇μ), c∇·⟩. Only the
//! solenoidal part of the force drives u and c∇μ = ∇(c(μ − m)) − (μ − m)∇c, and on the
//! unit sphere 2‖E(u)‖² ≥ 4‖u‖² for solenoidal u without rigid rotation (the ℓ = 2
//! Stokes eigenvalue), so ⟨Fμ, μ⟩ ≤ Σ'/(4ν_min)·∫|P∇c|²(μ − m)² for every constant m:
//! the added term B with A ≥ 1 bounds F. The step then treats F(μⁿ) explicitly and the
//! increment B(μ − μⁿ) implicitly, the classical stabilized semi-implicit splitting, and
//! the energy plus τ/2·⟨(B − F)μ, μ⟩ does not grow for any Δt (as for the β term). The
//! added term is O(τ) and vanishes as the step shrinks. Below 4 τ_B the explicit
//! coupling is stable on its own and the term only adds error (the step control sees
//! it: with γ in full at every step, level 5 needed 22 % more steps to t = 20 s), so
//! there γ is scaled by τ/(4 τ_B); the term is then O(τ²), and the proof above covers
//! steps from 4 τ_B on (shorter ones rest on the measured bound). The weighted mean is removed
//! so that B annihilates constants and ∫c stays exactly conserved. That mean is a
//! rank-one term −u uᵀ/(1ᵀu), u = γM_w 1: it is applied in GMRES's matrix–vector
//! product and left out of the factorization (one Krylov vector at most). Measured at
//! level 3 from six rafts with fixed steps of 10 s (8.6 τ_B), flow solved every step:
//! with A = 0 the total energy rose from the fifth step on (4.60 → 8.73 by step 9), and
//! with 20 s steps the run diverged; with A = 1 it fell at every step.

use crate::assembly::{Pattern, SparseMatrix, local};
use crate::discretization::{Discretization, SurfaceP1};
use crate::linalg::{Gmres, SolveScratch, SolveStats, SymmetricFactor};
use faer::Par;
use nalgebra::Vector3;
use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;

/// Scaled model parameters.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct ChParams {
    /// ε̂ = ε/R.
    pub eps: f64,
    /// D̂ = D/R² in 1/s.
    pub diffusivity: f64,
}

/// The two schemes solved from the same data each step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scheme {
    Bdf1,
    /// Variable-step BDF2 with step ratio r = τ_n/τ_{n−1}.
    Bdf2 {
        r: f64,
    },
}

/// The time-discrete state.
#[derive(Clone, Debug)]
pub struct ChState {
    pub t: f64,
    pub c: Vec<f64>,
    pub mu: Vec<f64>,
    /// c^{n−1} and τ_{n−1}, once a step has been taken.
    pub previous: Option<(Vec<f64>, f64)>,
}

/// Time spent per phase (seconds), matching the bench rows. Assembly and solve are
/// summed over the two concurrent systems of a step; `step_s` is wall time.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Timers {
    pub assemble_s: f64,
    pub factor_s: f64,
    pub solve_s: f64,
    pub observe_s: f64,
    /// Cahn–Hilliard step attempts, wall time (the flow's split is in
    /// `RunSummary::flow`).
    pub step_s: f64,
}

/// Counters of the linear algebra.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct LinearStats {
    pub solves: u64,
    pub krylov_iterations: u64,
    pub factorizations: u64,
    /// Largest constant shift applied to restore ∫c after an inexact solve (should be at
    /// the level of the Krylov tolerance).
    pub max_conservation_correction: f64,
}

type SourceFn = dyn Fn(&Vector3<f64>, f64) -> f64 + Send + Sync;

/// What is fixed for a run and shared by both systems of a step.
struct Shared<'a> {
    fe: &'a SurfaceP1,
    params: ChParams,
    disc: Discretization,
    /// M_s = M + ρS.
    ms: SparseMatrix,
    /// ∫_{Γ_h} φ_i (row sums of M and of M_s), and their sum |Γ_h|.
    lumped: Vec<f64>,
    area: f64,
    /// For P1 entry k: block entries [cc, μc, cμ, μμ].
    block_map: Vec<[u32; 4]>,
    /// Velocity at the surface quadrature points (None: u = 0).
    velocity: Option<Vec<Vector3<f64>>>,
    /// γ of the semi-implicit flow coupling γ|P∇c*|²(μ − μⁿ) (module docs; 0: off)
    /// and the step from which it acts in full (below it is scaled by τ/τ_full).
    coupling: (f64, f64),
    source: Option<Box<SourceFn>>,
}

/// One linear system of a step (BDF1 or BDF2) with its own workspace and preconditioner.
///
/// Each scheme keeps its own factorization: the two matrices differ in τ_e (τ against
/// τ/α) on the whole μμ block, and with the flow coupling γ|P∇c*|² that block dominates,
/// so a factor of one system is a poor preconditioner for the other (level 5 with 4-s
/// steps: GMRES stalled at a relative residual of 2e-3 with the other scheme's factor).
struct Slot {
    block: SparseMatrix,
    factor: SymmetricFactor,
    factor_ready: bool,
    factor_s: f64,
    factorizations: u64,
    mobility: SparseMatrix,
    rhs: Vec<f64>,
    z: Vec<f64>,
    c_star: Vec<f64>,
    c_hist: Vec<f64>,
    load: Vec<f64>,
    work: Vec<f64>,
    gmres: Gmres,
    scratch: SolveScratch,
    /// γ|P∇c*|² per tet of the latest assembly (the coupling's weight w).
    weight: Vec<f64>,
    /// u = γ M_w 1 and τ_e/(1ᵀu) of the coupling's rank-one part (0: none).
    rank_one: Vec<f64>,
    rank_one_scale: f64,
    assemble_s: f64,
    solve_s: f64,
    iterations: u64,
    solves: u64,
    max_shift: f64,
}

/// The Cahn–Hilliard stepper on a fixed P1 trace space.
pub struct ChModel<'a> {
    shared: Shared<'a>,
    signs: Vec<i8>,
    slots: [Slot; 2],
    c_guess: Vec<f64>,
    /// μ^{n−1} (for the extrapolated guess) and the number of accepted steps: μ⁰ = 0
    /// is not consistent with c⁰, so μ is extrapolated only from the second step on.
    mu_prev: Vec<f64>,
    accepted: u64,
    c1: Vec<f64>,
    mu1: Vec<f64>,
    c2: Vec<f64>,
    mu2: Vec<f64>,
    step_s: f64,
}

/// |P_h∇c|² on tet t (P1: constant per tet; P_h from the facet normal).
fn surface_gradient_squared(
    cut: &crate::cut::CutMesh,
    dofs: &[u32; 4],
    t: usize,
    c: &[f64],
) -> f64 {
    let g = local::gradient(cut, dofs, t, c);
    let n = cut.normal_h[t];
    (g - n * n.dot(&g)).norm_squared()
}

/// Interleaved (c, μ) pattern of a P1 pattern, and where each P1 entry's four copies go.
fn block_pattern(p: &Pattern) -> (Pattern, Vec<[u32; 4]>) {
    let n = p.n;
    let mut col_ptr = Vec::with_capacity(2 * n + 1);
    let mut row_idx = Vec::with_capacity(4 * p.nnz());
    let mut map = vec![[0u32; 4]; p.nnz()];
    col_ptr.push(0u32);
    for j in 0..n {
        let (s, e) = (p.col_ptr[j] as usize, p.col_ptr[j + 1] as usize);
        // Column 2j holds the (·, c_j) entries, column 2j+1 the (·, μ_j) entries.
        for which in [0usize, 2] {
            for k in s..e {
                let i = p.row_idx[k];
                map[k][which] = row_idx.len() as u32;
                row_idx.push(2 * i);
                map[k][which + 1] = row_idx.len() as u32;
                row_idx.push(2 * i + 1);
            }
            col_ptr.push(row_idx.len() as u32);
        }
    }
    (Pattern::from_csc(2 * n, col_ptr, row_idx), map)
}

/// A fill-reducing ordering of the P1 graph, expanded so that c_i precedes μ_i.
fn node_ordering(p: &Pattern, method: crate::ordering::Ordering) -> Vec<u32> {
    crate::ordering::order(p, method)
        .iter()
        .flat_map(|&i| [2 * i, 2 * i + 1])
        .collect()
}

/// The outcome reported for a slot that is not solved (already converged or unused).
const SKIPPED: SolveStats = SolveStats {
    iterations: 0,
    relative_residual: 0.0,
    converged: true,
};

impl Slot {
    /// Refactors this slot's preconditioner from its own block matrix.
    fn refactor(&mut self, signs: &[i8]) {
        let t0 = Instant::now();
        let scale = self.block.values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        self.factor
            .refactor_ldlt(&self.block, Some(signs), 1e-14 * scale, 1e-10 * scale)
            .expect("quasi-definite CH block has an LDLᵀ factorization");
        self.factor_ready = true;
        self.factorizations += 1;
        self.factor_s += t0.elapsed().as_secs_f64();
    }
}

impl Shared<'_> {
    /// Assembles `slot`'s matrix and right-hand side for `scheme` from `state`:
    /// K_m(c*), the block μμ entries τ_e K_m, and rhs = [g; h] interleaved.
    fn assemble(&self, slot: &mut Slot, scheme: Scheme, tau: f64, state: &ChState) {
        let t0 = Instant::now();
        let n = self.fe.n_dofs();
        let tau_e = match (scheme, &state.previous) {
            (Scheme::Bdf1, _) | (_, None) => {
                slot.c_star.copy_from_slice(&state.c);
                slot.c_hist.copy_from_slice(&state.c);
                tau
            }
            (Scheme::Bdf2 { r }, Some((c_prev, _))) => {
                let alpha = (1.0 + 2.0 * r) / (1.0 + r);
                for i in 0..n {
                    slot.c_star[i] = (1.0 + r) * state.c[i] - r * c_prev[i];
                    slot.c_hist[i] =
                        ((1.0 + r) * state.c[i] - r * r / (1.0 + r) * c_prev[i]) / alpha;
                }
                tau / alpha
            }
        };
        let fe = self.fe;
        let cut = &fe.cut;
        let asm = &fe.assembler;
        let d_hat = self.params.diffusivity;
        let c_star = &slot.c_star;
        let (gamma_full, tau_full) = self.coupling;
        let gamma = gamma_full * (tau / tau_full).min(1.0);
        // γ|P∇c*|² per tet, computed once for the three passes below.
        if gamma > 0.0 {
            for (t, w) in slot.weight.iter_mut().enumerate() {
                *w = gamma * surface_gradient_squared(cut, &asm.tet_dofs(t), t, c_star);
            }
        }
        let weight = &slot.weight;
        // K_m(c*) (+ γ M_{|P∇c*|²}) and (f0'(c*), v) in one pass.
        asm.assemble_matrix_and_vector(&mut slot.mobility, &mut slot.load, |t, l, b| {
            let d = asm.tet_dofs(t);
            local::mobility_and_potential(cut, t, &d, c_star, d_hat, l, b);
            if gamma > 0.0 {
                let w = weight[t];
                if w > 0.0 {
                    let mut m = [[0.0; 4]; 4];
                    local::mass(cut, t, &mut m);
                    for (li, mi) in l.iter_mut().zip(&m) {
                        for (a, b) in li.iter_mut().zip(mi) {
                            *a += w * b;
                        }
                    }
                }
            }
        });
        slot.rank_one_scale = 0.0;
        if gamma > 0.0 {
            // u = γ M_w 1 and the rank-one part −τ_e u uᵀ/(1ᵀu) of the coupling block,
            // applied in the matrix–vector product (`solve`).
            asm.assemble_vector(&mut slot.rank_one, |t, l| {
                let w = weight[t];
                *l = [0.0; 4];
                if w > 0.0 {
                    for q in cut.quad.range(t) {
                        let (wq, lam) = (cut.quad.weight[q], &cut.quad.lambda[q]);
                        for i in 0..4 {
                            l[i] += w * wq * lam[i];
                        }
                    }
                }
            });
            let total: f64 = slot.rank_one.iter().sum();
            if total > 0.0 {
                slot.rank_one_scale = tau_e / total;
            }
        }
        for (k, m) in self.block_map.iter().enumerate() {
            slot.block.values[m[3] as usize] = tau_e * slot.mobility.values[k];
        }
        // g = (f0'(c*), v) − β M_s c*
        self.ms.mul_symmetric(c_star, &mut slot.work);
        for i in 0..n {
            slot.rhs[2 * i] = slot.load[i] - self.disc.beta * slot.work[i];
        }
        // h = M_s c_hist + τ_e [(c* u, ∇v) + (f, v)]
        self.ms.mul_symmetric(&slot.c_hist, &mut slot.work);
        for i in 0..n {
            slot.rhs[2 * i + 1] = slot.work[i];
        }
        if self.velocity.is_some() || gamma > 0.0 {
            // (c* u, ∇v) + γ(|P∇c*|² μⁿ, v): the stale velocity's transport and the
            // explicit half of the semi-implicit coupling.
            let u = self.velocity.as_deref();
            asm.assemble_vector(&mut slot.load, |t, l| {
                let d = asm.tet_dofs(t);
                *l = [0.0; 4];
                if let Some(u) = u {
                    let flux = |q| u[q] * local::interpolate(cut, &d, q, c_star);
                    local::transport(cut, t, flux, l);
                }
                if gamma > 0.0 {
                    let w = weight[t];
                    if w > 0.0 {
                        let mut m = [[0.0; 4]; 4];
                        local::mass(cut, t, &mut m);
                        let mu = d.map(|i| state.mu[i as usize]);
                        for (li, mi) in l.iter_mut().zip(&m) {
                            *li += w * (0..4).map(|j| mi[j] * mu[j]).sum::<f64>();
                        }
                    }
                }
            });
            for i in 0..n {
                slot.rhs[2 * i + 1] += tau_e * slot.load[i];
            }
            if slot.rank_one_scale > 0.0 {
                let um = crate::linalg::dot(&slot.rank_one, &state.mu);
                for i in 0..n {
                    slot.rhs[2 * i + 1] -= slot.rank_one_scale * um * slot.rank_one[i];
                }
            }
        }
        if let Some(f) = &self.source {
            let t_new = state.t + tau;
            asm.assemble_vector(&mut slot.load, |t, l| {
                local::load(cut, t, |q| f(&cut.quad.x[q], t_new), l)
            });
            for i in 0..n {
                slot.rhs[2 * i + 1] += tau_e * slot.load[i];
            }
        }
        slot.assemble_s += t0.elapsed().as_secs_f64();
    }

    /// GMRES on `slot`'s system from the guess in `slot.z`, preconditioned by `factor`,
    /// at most `max_iter` iterations; the solution stays in `slot.z`.
    fn solve(&self, slot: &mut Slot, max_iter: usize) -> SolveStats {
        let t0 = Instant::now();
        let (block, factor) = (&slot.block, &slot.factor);
        let scratch = &mut slot.scratch;
        let (u, kappa) = (&slot.rank_one, slot.rank_one_scale);
        let stats = slot.gmres.solve(
            |x, y| {
                block.mul_symmetric(x, y);
                if kappa > 0.0 {
                    // The coupling's rank-one part on the (c-equation, μ) block; the
                    // factorization leaves it out (one extra Krylov vector at most).
                    let ux: f64 = u.iter().enumerate().map(|(i, u)| u * x[2 * i + 1]).sum();
                    for (i, u) in u.iter().enumerate() {
                        y[2 * i + 1] -= kappa * ux * u;
                    }
                }
            },
            |v| factor.solve_with(v, scratch),
            &slot.rhs,
            &mut slot.z,
            self.disc.krylov_rtol,
            max_iter,
        );
        slot.iterations += stats.iterations as u64;
        slot.solve_s += t0.elapsed().as_secs_f64();
        stats
    }

    /// Copies the solution out, restoring ∫c exactly: the exact solution satisfies
    /// ∫c^{n+1} = Σ_i h_i (row sums of K_m vanish), so the Krylov residual's share of
    /// that defect is removed with a constant shift (recorded; at tolerance level).
    fn extract(&self, slot: &mut Slot, c: &mut [f64], mu: &mut [f64]) {
        let n = c.len();
        for i in 0..n {
            c[i] = slot.z[2 * i];
            mu[i] = slot.z[2 * i + 1];
        }
        let target: f64 = (0..n).map(|i| slot.rhs[2 * i + 1]).sum();
        let have: f64 = c.iter().zip(&self.lumped).map(|(c, w)| c * w).sum();
        let shift = (target - have) / self.area;
        c.iter_mut().for_each(|c| *c += shift);
        slot.max_shift = slot.max_shift.max(shift.abs());
        slot.solves += 1;
    }
}

impl<'a> ChModel<'a> {
    /// Sets up matrices, the block pattern, its symbolic factorization and workspaces.
    pub fn new(fe: &'a SurfaceP1, params: ChParams, disc: Discretization) -> Self {
        let rho = disc.stab_p1 * fe.h();
        let ms = fe.combine(1.0, 0.0, rho);
        let l = fe.combine(disc.beta, params.eps * params.eps, disc.beta * rho);
        let n = fe.n_dofs();
        let mut lumped = vec![0.0; n];
        fe.mass.mul_symmetric(&vec![1.0; n], &mut lumped);
        let (bp, block_map) = block_pattern(&fe.assembler.pattern);
        let bp = Arc::new(bp);
        let mut block = SparseMatrix::zeros(bp.clone());
        for (k, m) in block_map.iter().enumerate() {
            block.values[m[0] as usize] = -l.values[k];
            block.values[m[1] as usize] = ms.values[k];
            block.values[m[2] as usize] = ms.values[k];
        }
        let perm = node_ordering(&fe.assembler.pattern, disc.ordering);
        let new_factor = || {
            SymmetricFactor::with_precision(
                bp.symbolic(),
                Some(&perm),
                Par::Seq,
                disc.preconditioner,
            )
            .expect("symbolic analysis of the CH block")
        };
        let signs = (0..2 * n)
            .map(|i| if i % 2 == 0 { -1 } else { 1 })
            .collect();
        let slot = || {
            let factor = new_factor();
            Slot {
                block: block.clone(),
                mobility: fe.assembler.new_matrix(),
                rhs: vec![0.0; 2 * n],
                z: vec![0.0; 2 * n],
                c_star: vec![0.0; n],
                c_hist: vec![0.0; n],
                load: vec![0.0; n],
                work: vec![0.0; n],
                gmres: Gmres::new(2 * n, 40),
                scratch: factor.new_scratch(),
                factor,
                factor_ready: false,
                factor_s: 0.0,
                factorizations: 0,
                weight: vec![0.0; fe.mesh.n_tets()],
                rank_one: vec![0.0; n],
                rank_one_scale: 0.0,
                assemble_s: 0.0,
                solve_s: 0.0,
                iterations: 0,
                solves: 0,
                max_shift: 0.0,
            }
        };
        let slots = [slot(), slot()];
        Self {
            shared: Shared {
                fe,
                params,
                disc,
                ms,
                area: lumped.iter().sum(),
                lumped,
                block_map,
                velocity: None,
                coupling: (0.0, 1.0),
                source: None,
            },
            signs,
            slots,
            c_guess: vec![0.0; n],
            mu_prev: vec![0.0; n],
            accepted: 0,
            c1: vec![0.0; n],
            mu1: vec![0.0; n],
            c2: vec![0.0; n],
            mu2: vec![0.0; n],
            step_s: 0.0,
        }
    }

    /// A prescribed velocity u(x) (evaluated once at the surface quadrature points).
    pub fn with_velocity(mut self, u: impl Fn(&Vector3<f64>) -> Vector3<f64>) -> Self {
        self.shared.velocity = Some(self.shared.fe.cut.quad.x.iter().map(u).collect());
        self
    }

    /// Replaces the transporting velocity (given at the surface quadrature points), e.g.
    /// after a flow solve; the next step attempt uses it.
    pub fn set_velocity(&mut self, u: &[Vector3<f64>]) {
        match &mut self.shared.velocity {
            Some(v) => v.copy_from_slice(u),
            None => self.shared.velocity = Some(u.to_vec()),
        }
    }

    /// Makes the flow coupling semi-implicit with stiffness γ in full from steps of
    /// `tau_full` on, scaled by τ/τ_full below (module docs, "Flow coupling"; γ = 0
    /// switches it off). Takes effect from the next attempt.
    pub fn set_flow_coupling(&mut self, gamma: f64, tau_full: f64) {
        self.shared.coupling = (gamma.max(0.0), tau_full.max(f64::MIN_POSITIVE));
    }

    /// A source term f(x, t) on the right-hand side of the c equation.
    pub fn with_source(
        mut self,
        f: impl Fn(&Vector3<f64>, f64) -> f64 + Send + Sync + 'static,
    ) -> Self {
        self.shared.source = Some(Box::new(f));
        self
    }

    pub fn n_dofs(&self) -> usize {
        self.shared.fe.n_dofs()
    }

    /// Nonzeros of the block matrix and of its factor.
    pub fn sizes(&self) -> (usize, usize) {
        (
            self.slots[0].block.pattern.nnz(),
            self.slots[0].factor.factor_nnz(),
        )
    }

    /// Time per phase so far.
    pub fn timers(&self) -> Timers {
        Timers {
            assemble_s: self.slots.iter().map(|s| s.assemble_s).sum(),
            factor_s: self.slots.iter().map(|s| s.factor_s).sum(),
            solve_s: self.slots.iter().map(|s| s.solve_s).sum(),
            observe_s: 0.0,
            step_s: self.step_s,
        }
    }

    /// Linear-algebra counters so far.
    pub fn linear(&self) -> LinearStats {
        LinearStats {
            solves: self.slots.iter().map(|s| s.solves).sum(),
            krylov_iterations: self.slots.iter().map(|s| s.iterations).sum(),
            factorizations: self.slots.iter().map(|s| s.factorizations).sum(),
            max_conservation_correction: self.slots.iter().map(|s| s.max_shift).fold(0.0, f64::max),
        }
    }

    /// Initial state with c0 and μ0 = 0 at t = 0.
    pub fn initial_state(&self, c0: Vec<f64>) -> ChState {
        ChState {
            t: 0.0,
            mu: vec![0.0; c0.len()],
            c: c0,
            previous: None,
        }
    }

    /// Refactors the preconditioner of the slots in `which` from their own matrices
    /// (side by side when both are).
    fn refactor(&mut self, which: [bool; 2]) {
        let signs = &self.signs;
        let [s0, s1] = &mut self.slots;
        match which {
            [true, true] => {
                rayon::join(|| s0.refactor(signs), || s1.refactor(signs));
            }
            [true, false] => s0.refactor(signs),
            [false, true] => s1.refactor(signs),
            [false, false] => {}
        }
    }

    /// Refactors the BDF1 system's preconditioner from its last assembled matrix now.
    pub fn force_refactor(&mut self) {
        self.refactor([true, false]);
    }

    /// Times one preconditioner application and one block mat-vec (ms), averaged.
    pub fn time_kernels(&mut self, reps: usize) -> (f64, f64) {
        let slot = &mut self.slots[0];
        let mut v = slot.rhs.clone();
        let t0 = Instant::now();
        for _ in 0..reps {
            slot.factor.solve_with(&mut v, &mut slot.scratch);
        }
        let solve = t0.elapsed().as_secs_f64() * 1e3 / reps as f64;
        let mut y = vec![0.0; v.len()];
        let t1 = Instant::now();
        for _ in 0..reps {
            slot.block.mul_symmetric(&slot.rhs, &mut y);
        }
        (solve, t1.elapsed().as_secs_f64() * 1e3 / reps as f64)
    }

    /// Solves the slots' systems (BDF1, and BDF2 when `both`; assembled already,
    /// guesses in their `z`), each with its own preconditioner. A slot that exceeds the
    /// iteration cap is refactored from its own matrix and solved again. False when GMRES
    /// fails even with a fresh factorization.
    fn solve_slots(&mut self, both: bool) -> bool {
        let used = [true, both];
        let stale = [0, 1].map(|k| used[k] && !self.slots[k].factor_ready);
        self.refactor(stale);
        let first = self.solve_some(used, self.shared.disc.krylov_refactor_after);
        let pending = first.map(|r| !r.converged);
        if pending == [false, false] {
            return true;
        }
        self.refactor(pending);
        let second = self.solve_some(pending, 400);
        let converged = second.iter().all(|r| r.converged);
        if !converged {
            tracing::debug!(?second, "CH GMRES failed with a fresh factorization");
        }
        converged
    }

    /// GMRES on the slots in `which` (side by side when both), at most `max_iter`
    /// iterations each; a slot left out reports converged.
    fn solve_some(&mut self, which: [bool; 2], max_iter: usize) -> [SolveStats; 2] {
        let shared = &self.shared;
        let [s0, s1] = &mut self.slots;
        let (r0, r1) = match which {
            [true, true] => {
                rayon::join(|| shared.solve(s0, max_iter), || shared.solve(s1, max_iter))
            }
            [true, false] => (shared.solve(s0, max_iter), SKIPPED),
            [false, true] => (SKIPPED, shared.solve(s1, max_iter)),
            [false, false] => (SKIPPED, SKIPPED),
        };
        [r0, r1]
    }

    /// One step attempt of size `tau` from `state`: the BDF1 solution into (c1, μ1) and,
    /// once a previous step exists, the BDF2 solution into (c2, μ2), side by side.
    /// Returns the error estimate (0 for the very first step, which is BDF1 only), NaN
    /// when the linear solve failed.
    pub fn attempt(&mut self, state: &ChState, tau: f64) -> f64 {
        let t0 = Instant::now();
        let n = self.n_dofs();
        // Initial guesses: c and μ linearly extrapolated (O(τ²) away instead of O(τ)).
        let r = match &state.previous {
            Some((c_prev, tau_prev)) => {
                let r = tau / tau_prev;
                for i in 0..n {
                    self.c_guess[i] = (1.0 + r) * state.c[i] - r * c_prev[i];
                }
                r
            }
            None => {
                self.c_guess.copy_from_slice(&state.c);
                0.0
            }
        };
        let r_mu = if self.accepted >= 2 { r } else { 0.0 };
        for slot in &mut self.slots {
            for i in 0..n {
                slot.z[2 * i] = self.c_guess[i];
                slot.z[2 * i + 1] = (1.0 + r_mu) * state.mu[i] - r_mu * self.mu_prev[i];
            }
        }
        let both = state.previous.is_some();
        {
            let shared = &self.shared;
            let [s0, s1] = &mut self.slots;
            match &state.previous {
                Some((_, tau_prev)) => {
                    let r = tau / tau_prev;
                    rayon::join(
                        || shared.assemble(s0, Scheme::Bdf1, tau, state),
                        || shared.assemble(s1, Scheme::Bdf2 { r }, tau, state),
                    );
                }
                None => shared.assemble(s0, Scheme::Bdf1, tau, state),
            }
        }
        if !self.solve_slots(both) {
            self.step_s += t0.elapsed().as_secs_f64();
            return f64::NAN;
        }
        let (shared, [s0, s1]) = (&self.shared, &mut self.slots);
        shared.extract(s0, &mut self.c1, &mut self.mu1);
        let err = if both {
            shared.extract(s1, &mut self.c2, &mut self.mu2);
            self.estimate_error()
        } else {
            self.c2.copy_from_slice(&self.c1);
            self.mu2.copy_from_slice(&self.mu1);
            0.0
        };
        self.step_s += t0.elapsed().as_secs_f64();
        err
    }

    /// e = ‖c_BDF2 − c_BDF1‖_M / ‖c_BDF2‖_M in the Γ_h mass norm.
    fn estimate_error(&mut self) -> f64 {
        let work = &mut self.slots[0].work;
        for i in 0..work.len() {
            work[i] = self.c2[i] - self.c1[i];
        }
        let fe = self.shared.fe;
        fe.l2_norm(work) / fe.l2_norm(&self.c2).max(f64::MIN_POSITIVE)
    }

    /// Solves one step with a fixed scheme and size (no adaptivity): used by the
    /// convergence studies in time.
    pub fn fixed_step(&mut self, state: &mut ChState, tau: f64, scheme: Scheme) {
        let scheme = match (scheme, &state.previous) {
            (Scheme::Bdf2 { .. }, Some((_, tau_prev))) => Scheme::Bdf2 { r: tau / tau_prev },
            _ => Scheme::Bdf1,
        };
        let n = self.n_dofs();
        let slot = &mut self.slots[0];
        for i in 0..n {
            slot.z[2 * i] = state.c[i];
            slot.z[2 * i + 1] = state.mu[i];
        }
        self.shared.assemble(&mut self.slots[0], scheme, tau, state);
        assert!(
            self.solve_slots(false),
            "GMRES did not converge with a fresh factorization"
        );
        let mut c = std::mem::take(&mut self.c1);
        let mut mu = std::mem::take(&mut self.mu1);
        self.shared.extract(&mut self.slots[0], &mut c, &mut mu);
        let old = std::mem::replace(&mut state.c, c);
        self.c1 = state
            .previous
            .take()
            .map(|(p, _)| p)
            .unwrap_or_else(|| vec![0.0; n]);
        state.previous = Some((old, tau));
        self.mu1 = std::mem::replace(&mut state.mu, mu);
        state.t += tau;
    }

    /// Accepts the last attempt: the BDF2 solution (c2, μ2) becomes the new state.
    pub fn accept(&mut self, state: &mut ChState, tau: f64) {
        let c_new = std::mem::take(&mut self.c2);
        let old = std::mem::replace(&mut state.c, c_new);
        self.c2 = state
            .previous
            .take()
            .map(|(p, _)| p)
            .unwrap_or_else(|| vec![0.0; old.len()]);
        state.previous = Some((old, tau));
        self.mu_prev.copy_from_slice(&state.mu);
        self.accepted += 1;
        std::mem::swap(&mut state.mu, &mut self.mu2);
        state.t += tau;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Derived, RunConfig};
    use crate::levelset::Sphere;
    use crate::model::flow::{Flow, FlowParams};

    /// GMRES iterations from a zero guess for each slot's assembled system with the
    /// factors the slots hold now.
    fn iterations_from_zero(model: &mut ChModel) -> [usize; 2] {
        let shared = &model.shared;
        model.slots.each_mut().map(|slot| {
            slot.z.iter_mut().for_each(|z| *z = 0.0);
            let stats = shared.solve(slot, 400);
            assert!(stats.converged, "{stats:?}");
            stats.iterations
        })
    }

    /// Why each scheme keeps its own factorization (`Slot`). With the flow coupling at
    /// long steps the μμ block τ_e(K_m + γM_{|P∇c*|²}) dominates, and the BDF1 and BDF2
    /// matrices differ there in τ_e and in c* (cⁿ against the extrapolation) wherever
    /// the interface moved. A fresh factor of the system's own matrix leaves only the
    /// rank-one part of the coupling to GMRES; the other scheme's factor (what both
    /// shared before) needs several times more iterations. At level 5 with 4-s steps it
    /// stalled at a relative residual of 2e-3 and ended the run.
    #[test]
    fn each_scheme_converges_in_a_few_iterations_with_its_own_factor() {
        let config = RunConfig::default();
        let scaled = config.scaled();
        let fe = SurfaceP1::new(4, Sphere::unit());
        let params = ChParams {
            eps: scaled.eps,
            diffusivity: scaled.diffusivity,
        };
        let disc = config.discretization;
        let (gamma, _) = Flow::new(
            &fe,
            FlowParams::from_scaled(&scaled, false),
            &disc,
            scaled.eps,
        )
        .coupling();
        assert!(gamma > 0.0);
        let mut model = ChModel::new(&fe, params, disc);
        model.set_flow_coupling(gamma, 1e-9);
        let c0 = crate::ic::rafts(&fe, 6, 0.29, scaled.eps).unwrap();
        let mut state = model.initial_state(c0);
        let tau = 4.0;
        for _ in 0..3 {
            assert!(model.attempt(&state, tau).is_finite());
            model.accept(&mut state, tau);
        }
        assert!(model.attempt(&state, tau).is_finite());
        model.refactor([true, true]);
        let own = iterations_from_zero(&mut model);
        let [s0, s1] = &mut model.slots;
        std::mem::swap(&mut s0.factor, &mut s1.factor);
        let crossed = iterations_from_zero(&mut model);
        // Measured: own [3, 3], crossed [19, 18].
        assert!(own.iter().all(|&i| i <= 4), "own factors: {own:?}");
        assert!(
            crossed.iter().all(|&i| i >= 3 * own.iter().max().unwrap()),
            "own {own:?}, crossed {crossed:?}"
        );
    }
}
