//! Surface Cahn–Hilliard with degenerate mobility, stabilized linear scheme and
//! adaptive BDF1/BDF2 time stepping (solver.md §2, §4).
//!
//! Continuous model on Γ (scaled units, R = 1, time in s):
//!
//!   ∂t c + div_Γ(c u) − div_Γ(D̂ m(c) ∇_Γ μ) = f,   μ = f0'(c) − ε̂² Δ_Γ c,
//!
//! with m(c) = max(c(1−c), 0) and f0(c) = c²(1−c)²/4 (`model::constitutive`; u = 0 and
//! f = 0 in the `ch` model; a given u and f serve the advected verification case).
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
//! See docs/numerics.md, section “Cahn-Hilliard step”.
//!
//! With the μ-equation first and unknowns (c, μ) interleaved per node, the matrix is
//! symmetric and quasi-definite:
//!
//! ```text
//!   [ −L    M_s  ] [c]   [g]
//!   [ M_s  τ_e K_m] [μ] = [h]
//! ```
//!
//! so an LDLᵀ without pivoting exists for an ordering that eliminates c_i before μ_i
//! (nested dissection of the P1 graph, expanded per node). Only τ_e K_m changes
//! between solves, so the factorization of an earlier matrix preconditions GMRES; it is
//! refactored when GMRES needs more than `krylov_refactor_after` iterations
//! (solver.md §7). The BDF1 and BDF2 systems of a step depend only on old data, so they
//! are assembled and solved side by side on two threads (each triangular solve is
//! memory-bound and single-threaded), each with the factorization of its own scheme's
//! matrix (`SchemeSystem`). See docs/numerics.md, section “Preconditioning and solves”.
//!
//! Flow coupling (`nsch`): the transport (c* u, ∇v) uses the velocity of the last flow
//! solve, a delayed explicit treatment of the flow's feedback on c, stable on its own
//! only for steps up to a few coupling times τ_B (`model::flow::coupling_time`). The
//! step therefore adds the semi-implicit term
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
//! added term is O(τ) and vanishes as the step shrinks. Below 4 τ_B, where the explicit
//! coupling is stable on its own and the term would only add error, γ is scaled by
//! τ/(4 τ_B), which makes the term O(τ²); the proof covers steps from 4 τ_B on. The
//! weighted mean is removed so that B annihilates constants and ∫c stays exactly
//! conserved. That mean is a rank-one term −u uᵀ/(1ᵀu), u = γM_w 1: it is applied in
//! GMRES's matrix–vector product and left out of the factorization (one Krylov vector
//! at most). Rejected: the explicit coupling alone (A = 0), whose total energy rises at
//! steps beyond the coupling time. See docs/numerics.md, section “Flow coupling
//! stabilization”.

use crate::assembly::local::{self, ChCoefficients};
use crate::discretization::{Discretization, SurfaceP1};
use crate::linalg::{
    BlockPattern, Gmres, Pattern, SolveScratch, SolveStats, SparseMatrix, SymmetricFactor,
};
use crate::model::constitutive;
use faer::Par;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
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
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ChState {
    pub t: f64,
    pub c: Vec<f64>,
    pub mu: Vec<f64>,
    /// c^{n−1} and τ_{n−1}, once a step has been taken.
    pub previous: Option<(Vec<f64>, f64)>,
}

/// What a step attempt whose solves converged knows about its error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ErrorEstimate {
    /// The first step of a run is BDF1 alone: without a previous step there is no BDF2
    /// solution to compare with (solver.md §4: keep Δt₀ for the next step).
    FirstStep,
    /// e = ‖c_BDF2 − c_BDF1‖_M / ‖c_BDF2‖_M in the Γ_h mass norm; not finite when the
    /// solution blew up.
    Relative(f64),
}

/// A step attempt whose GMRES solve failed even with a fresh factorization: it has no
/// error estimate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("the Cahn–Hilliard GMRES did not converge with a fresh factorization")]
pub struct SolveFailed;

/// The semi-implicit flow coupling of the module docs: stiffness γ = A·Σ'/(4ν_min),
/// in full for steps of at least `full_step` (4 τ_B), scaled by τ/`full_step` below.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlowCoupling {
    pub gamma: f64,
    pub full_step: f64,
}

impl FlowCoupling {
    /// No coupling term (the `ch` model, or A = 0).
    pub const OFF: Self = Self {
        gamma: 0.0,
        full_step: 1.0,
    };

    /// γ for a step of length τ.
    fn gamma_at(&self, tau: f64) -> f64 {
        self.gamma * (tau / self.full_step).min(1.0)
    }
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

/// The discrete problem both systems of a step share: the space and its fixed
/// matrices, the block layout, and the data (transport velocity, flow coupling, source).
struct ChProblem<'a> {
    fe: &'a SurfaceP1,
    params: ChParams,
    disc: Discretization,
    /// M_s = M + ρS.
    ms: SparseMatrix,
    /// ∫_{Γ_h} φ_i (row sums of M and of M_s), and their sum |Γ_h|.
    lumped: Vec<f64>,
    area: f64,
    /// For P1 entry k, at 4k..4k+4: block entries [cc, μc, cμ, μμ] (`BlockPattern`).
    block_map: Vec<u32>,
    /// The μμ entries alone (the only ones that change between steps).
    mumu: Vec<u32>,
    /// Velocity at the surface quadrature points (None: u = 0).
    velocity: Option<Vec<Vector3<f64>>>,
    coupling: FlowCoupling,
    source: Option<Box<SourceFn>>,
}

/// The linear system of one scheme (BDF1 or BDF2) with its own workspace and
/// preconditioner.
///
/// Each scheme keeps its own factorization: the two matrices differ in τ_e (τ against
/// τ/α) on the whole μμ block, and with the flow coupling γ|P∇c*|² that block
/// dominates, so a factor of one system is a poor preconditioner for the other.
/// Rejected: one factor shared by both, which at long coupled steps stalls GMRES. See
/// docs/numerics.md, section “Preconditioning and solves”.
struct SchemeSystem {
    block: SparseMatrix,
    factor: SymmetricFactor,
    factor_ready: bool,
    /// The μμ block entries the factor was made from: a resumed run remakes the same
    /// factor from them (`ChModel::restore`).
    factored_mumu: Vec<f64>,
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

/// Which of the two systems of a step an operation acts on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Systems {
    bdf1: bool,
    bdf2: bool,
}

impl Systems {
    const BDF1: Self = Self {
        bdf1: true,
        bdf2: false,
    };
    const BOTH: Self = Self {
        bdf1: true,
        bdf2: true,
    };

    /// The systems for which `f(index)` holds (index 0: BDF1, 1: BDF2).
    fn filter(f: impl Fn(usize) -> bool) -> Self {
        Self {
            bdf1: f(0),
            bdf2: f(1),
        }
    }

    fn is_empty(&self) -> bool {
        !self.bdf1 && !self.bdf2
    }
}

/// The Cahn–Hilliard stepper on a fixed P1 trace space.
pub struct ChModel<'a> {
    problem: ChProblem<'a>,
    signs: Vec<i8>,
    /// The BDF1 system (index 0) and the BDF2 system (index 1).
    systems: [SchemeSystem; 2],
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

/// A fill-reducing ordering of the P1 graph, expanded so that c_i precedes μ_i.
fn node_ordering(p: &Pattern, method: crate::ordering::Ordering) -> Vec<u32> {
    crate::ordering::order(p, method)
        .iter()
        .flat_map(|&i| [2 * i, 2 * i + 1])
        .collect()
}

/// The outcome reported for a system that is not solved (already converged or unused).
const SKIPPED: SolveStats = SolveStats {
    iterations: 0,
    relative_residual: 0.0,
    converged: true,
};

impl SchemeSystem {
    /// Refactors this system's preconditioner from its own block matrix; `mumu` are the
    /// positions of the block's μμ entries, kept as the factor's source.
    fn refactor(&mut self, signs: &[i8], mumu: &[u32]) {
        let t0 = Instant::now();
        self.factored_mumu.clear();
        self.factored_mumu
            .extend(mumu.iter().map(|&i| self.block.values[i as usize]));
        let scale = self.block.values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        self.factor
            .refactor_ldlt(&self.block, Some(signs), 1e-14 * scale, 1e-10 * scale)
            .expect("quasi-definite CH block has an LDLᵀ factorization");
        self.factor_ready = true;
        self.factorizations += 1;
        self.factor_s += t0.elapsed().as_secs_f64();
    }

    /// c* and c_hist of `scheme` from `state` (module docs); returns τ_e.
    fn extrapolate(&mut self, scheme: Scheme, tau: f64, state: &ChState) -> f64 {
        match (scheme, &state.previous) {
            (Scheme::Bdf1, _) | (_, None) => {
                self.c_star.copy_from_slice(&state.c);
                self.c_hist.copy_from_slice(&state.c);
                tau
            }
            (Scheme::Bdf2 { r }, Some((c_prev, _))) => {
                let alpha = (1.0 + 2.0 * r) / (1.0 + r);
                for i in 0..state.c.len() {
                    self.c_star[i] = (1.0 + r) * state.c[i] - r * c_prev[i];
                    self.c_hist[i] =
                        ((1.0 + r) * state.c[i] - r * r / (1.0 + r) * c_prev[i]) / alpha;
                }
                tau / alpha
            }
        }
    }
}

impl ChProblem<'_> {
    /// Assembles `system`'s matrix and right-hand side for `scheme` from `state`:
    /// K_m(c*), the block μμ entries τ_e K_m, and rhs = [g; h] interleaved.
    fn assemble(&self, system: &mut SchemeSystem, scheme: Scheme, tau: f64, state: &ChState) {
        let t0 = Instant::now();
        let tau_e = system.extrapolate(scheme, tau, state);
        let gamma = self.coupling.gamma_at(tau);
        if gamma > 0.0 {
            self.coupling_weights(system, gamma);
        }
        self.assemble_matrix(system, gamma, tau_e);
        self.assemble_rhs(system, gamma, tau, tau_e, state);
        system.assemble_s += t0.elapsed().as_secs_f64();
    }

    /// γ|P∇c*|² per tet, computed once for the passes of [`Self::assemble_matrix`] and
    /// [`Self::assemble_rhs`].
    fn coupling_weights(&self, system: &mut SchemeSystem, gamma: f64) {
        let cut = &self.fe.cut;
        let asm = &self.fe.assembler;
        let c_star = &system.c_star;
        for (t, w) in system.weight.iter_mut().enumerate() {
            *w = gamma * local::surface_gradient(cut, &asm.tet_dofs(t), t, c_star).norm_squared();
        }
    }

    /// K_m(c*) (+ γ M_{|P∇c*|²}) and (f0'(c*), v) in one pass, the block's μμ entries
    /// τ_e K_m, and the coupling's rank-one part (applied in [`Self::solve`]).
    fn assemble_matrix(&self, system: &mut SchemeSystem, gamma: f64, tau_e: f64) {
        let cut = &self.fe.cut;
        let asm = &self.fe.assembler;
        let coefficients = ChCoefficients {
            diffusivity: self.params.diffusivity,
            mobility: constitutive::mobility,
            f0_prime: constitutive::f0_prime,
        };
        let c_star = &system.c_star;
        let weight = &system.weight;
        asm.assemble_matrix_and_vector(&mut system.mobility, &mut system.load, |t, l, b| {
            let d = asm.tet_dofs(t);
            local::mobility_and_potential(cut, t, &d, c_star, &coefficients, l, b);
            if gamma > 0.0 {
                let w = weight[t];
                if w > 0.0 {
                    local::add_weighted_mass(cut, t, w, l);
                }
            }
        });
        system.rank_one_scale = 0.0;
        if gamma > 0.0 {
            // u = γ M_w 1 and the rank-one part −τ_e u uᵀ/(1ᵀu) of the coupling block.
            asm.assemble_vector(&mut system.rank_one, |t, l| {
                let w = weight[t];
                if w > 0.0 {
                    local::load(cut, t, |_| w, l);
                } else {
                    *l = [0.0; 4];
                }
            });
            let total: f64 = system.rank_one.iter().sum();
            if total > 0.0 {
                system.rank_one_scale = tau_e / total;
            }
        }
        for (k, m) in self.block_map.chunks_exact(4).enumerate() {
            system.block.values[m[3] as usize] = tau_e * system.mobility.values[k];
        }
    }

    /// rhs = [g; h] interleaved, with `system.load` holding (f0'(c*), v) on entry:
    /// g = (f0'(c*), v) − β M_s c*, h = M_s c_hist + τ_e [(c* u, ∇v) + (f, v)] plus the
    /// explicit half of the flow coupling.
    fn assemble_rhs(
        &self,
        system: &mut SchemeSystem,
        gamma: f64,
        tau: f64,
        tau_e: f64,
        state: &ChState,
    ) {
        let n = self.fe.n_dofs();
        let cut = &self.fe.cut;
        let asm = &self.fe.assembler;
        let c_star = &system.c_star;
        // g = (f0'(c*), v) − β M_s c*
        self.ms.mul_symmetric(c_star, &mut system.work);
        for i in 0..n {
            system.rhs[2 * i] = system.load[i] - self.disc.beta * system.work[i];
        }
        // h = M_s c_hist + τ_e [(c* u, ∇v) + (f, v)]
        self.ms.mul_symmetric(&system.c_hist, &mut system.work);
        for i in 0..n {
            system.rhs[2 * i + 1] = system.work[i];
        }
        if self.velocity.is_some() || gamma > 0.0 {
            // (c* u, ∇v) + γ(|P∇c*|² μⁿ, v): the stale velocity's transport and the
            // explicit half of the semi-implicit coupling.
            let u = self.velocity.as_deref();
            let weight = &system.weight;
            asm.assemble_vector(&mut system.load, |t, l| {
                let d = asm.tet_dofs(t);
                *l = [0.0; 4];
                if let Some(u) = u {
                    let flux = |q| u[q] * local::interpolate(cut, &d, q, c_star);
                    local::transport(cut, t, flux, l);
                }
                if gamma > 0.0 {
                    let w = weight[t];
                    if w > 0.0 {
                        let mu = d.map(|i| state.mu[i as usize]);
                        local::add_weighted_mass_action(cut, t, w, &mu, l);
                    }
                }
            });
            for i in 0..n {
                system.rhs[2 * i + 1] += tau_e * system.load[i];
            }
            if system.rank_one_scale > 0.0 {
                let um = crate::linalg::dot(&system.rank_one, &state.mu);
                for i in 0..n {
                    system.rhs[2 * i + 1] -= system.rank_one_scale * um * system.rank_one[i];
                }
            }
        }
        if let Some(f) = &self.source {
            let t_new = state.t + tau;
            asm.assemble_vector(&mut system.load, |t, l| {
                local::load(cut, t, |q| f(&cut.quad.x[q], t_new), l)
            });
            for i in 0..n {
                system.rhs[2 * i + 1] += tau_e * system.load[i];
            }
        }
    }

    /// GMRES on `system` from the guess in `system.z`, preconditioned by its factor, at
    /// most `max_iter` iterations; the solution stays in `system.z`.
    fn solve(&self, system: &mut SchemeSystem, max_iter: usize) -> SolveStats {
        let t0 = Instant::now();
        let (block, factor) = (&system.block, &system.factor);
        let scratch = &mut system.scratch;
        let (u, kappa) = (&system.rank_one, system.rank_one_scale);
        let stats = system.gmres.solve(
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
            &system.rhs,
            &mut system.z,
            self.disc.krylov_rtol,
            max_iter,
        );
        system.iterations += stats.iterations as u64;
        system.solve_s += t0.elapsed().as_secs_f64();
        stats
    }

    /// Copies the solution out, restoring ∫c exactly: the exact solution satisfies
    /// ∫c^{n+1} = Σ_i h_i (row sums of K_m vanish), so the Krylov residual's share of
    /// that defect is removed with a constant shift (recorded; at tolerance level).
    fn extract(&self, system: &mut SchemeSystem, c: &mut [f64], mu: &mut [f64]) {
        let n = c.len();
        for i in 0..n {
            c[i] = system.z[2 * i];
            mu[i] = system.z[2 * i + 1];
        }
        let target: f64 = (0..n).map(|i| system.rhs[2 * i + 1]).sum();
        let have: f64 = c.iter().zip(&self.lumped).map(|(c, w)| c * w).sum();
        let shift = (target - have) / self.area;
        c.iter_mut().for_each(|c| *c += shift);
        system.max_shift = system.max_shift.max(shift.abs());
        system.solves += 1;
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
        // Column 2j holds the (·, c_j) entries, column 2j+1 the (·, μ_j) entries.
        let BlockPattern {
            pattern: bp,
            block_entry: block_map,
            ..
        } = BlockPattern::new(&fe.assembler.pattern, 2, &[]);
        let bp = Arc::new(bp);
        let mut block = SparseMatrix::zeros(bp.clone());
        for (k, m) in block_map.chunks_exact(4).enumerate() {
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
        let system = || {
            let factor = new_factor();
            SchemeSystem {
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
                factored_mumu: Vec::new(),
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
        let systems = [system(), system()];
        Self {
            problem: ChProblem {
                fe,
                params,
                disc,
                ms,
                area: lumped.iter().sum(),
                lumped,
                mumu: block_map.chunks_exact(4).map(|m| m[3]).collect(),
                block_map,
                velocity: None,
                coupling: FlowCoupling::OFF,
                source: None,
            },
            signs,
            systems,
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
        self.problem.velocity = Some(self.problem.fe.cut.quad.x.iter().map(u).collect());
        self
    }

    /// Replaces the transporting velocity (given at the surface quadrature points), e.g.
    /// after a flow solve; the next step attempt uses it.
    pub fn set_velocity(&mut self, u: &[Vector3<f64>]) {
        match &mut self.problem.velocity {
            Some(v) => v.copy_from_slice(u),
            None => self.problem.velocity = Some(u.to_vec()),
        }
    }

    /// Makes the flow coupling semi-implicit (module docs, "Flow coupling"; γ = 0
    /// switches it off). Takes effect from the next attempt.
    pub fn set_flow_coupling(&mut self, coupling: FlowCoupling) {
        self.problem.coupling = FlowCoupling {
            gamma: coupling.gamma.max(0.0),
            full_step: coupling.full_step.max(f64::MIN_POSITIVE),
        };
    }

    /// A source term f(x, t) on the right-hand side of the c equation.
    pub fn with_source(
        mut self,
        f: impl Fn(&Vector3<f64>, f64) -> f64 + Send + Sync + 'static,
    ) -> Self {
        self.problem.source = Some(Box::new(f));
        self
    }

    pub fn n_dofs(&self) -> usize {
        self.problem.fe.n_dofs()
    }

    /// Nonzeros of the block matrix and of its factor.
    pub fn sizes(&self) -> (usize, usize) {
        (
            self.systems[0].block.pattern.nnz(),
            self.systems[0].factor.factor_nnz(),
        )
    }

    /// Time per phase so far.
    pub fn timers(&self) -> Timers {
        Timers {
            assemble_s: self.systems.iter().map(|s| s.assemble_s).sum(),
            factor_s: self.systems.iter().map(|s| s.factor_s).sum(),
            solve_s: self.systems.iter().map(|s| s.solve_s).sum(),
            observe_s: 0.0,
            step_s: self.step_s,
        }
    }

    /// Linear-algebra counters so far.
    pub fn linear(&self) -> LinearStats {
        LinearStats {
            solves: self.systems.iter().map(|s| s.solves).sum(),
            krylov_iterations: self.systems.iter().map(|s| s.iterations).sum(),
            factorizations: self.systems.iter().map(|s| s.factorizations).sum(),
            max_conservation_correction: self
                .systems
                .iter()
                .map(|s| s.max_shift)
                .fold(0.0, f64::max),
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

    /// Refactors the preconditioners of `which` from their own matrices (side by side
    /// when both).
    fn refactor(&mut self, which: Systems) {
        let (signs, mumu) = (&self.signs, &self.problem.mumu);
        let [s1, s2] = &mut self.systems;
        match (which.bdf1, which.bdf2) {
            (true, true) => {
                rayon::join(|| s1.refactor(signs, mumu), || s2.refactor(signs, mumu));
            }
            (true, false) => s1.refactor(signs, mumu),
            (false, true) => s2.refactor(signs, mumu),
            (false, false) => {}
        }
    }

    /// Refactors the BDF1 system's preconditioner from its last assembled matrix now.
    pub fn force_refactor(&mut self) {
        self.refactor(Systems::BDF1);
    }

    /// Times one preconditioner application and one block mat-vec (ms), averaged.
    pub fn time_kernels(&mut self, reps: usize) -> (f64, f64) {
        let system = &mut self.systems[0];
        let mut v = system.rhs.clone();
        let t0 = Instant::now();
        for _ in 0..reps {
            system.factor.solve_with(&mut v, &mut system.scratch);
        }
        let solve = t0.elapsed().as_secs_f64() * 1e3 / reps as f64;
        let mut y = vec![0.0; v.len()];
        let t1 = Instant::now();
        for _ in 0..reps {
            system.block.mul_symmetric(&system.rhs, &mut y);
        }
        (solve, t1.elapsed().as_secs_f64() * 1e3 / reps as f64)
    }

    /// Solves the systems in `used` (assembled already, guesses in their `z`), each
    /// with its own preconditioner. A system that exceeds the iteration cap is
    /// refactored from its own matrix and solved again.
    fn solve_systems(&mut self, used: Systems) -> Result<(), SolveFailed> {
        let stale = Systems::filter(|k| [used.bdf1, used.bdf2][k] && !self.systems[k].factor_ready);
        self.refactor(stale);
        let first = self.run_gmres(used, self.problem.disc.krylov_refactor_after);
        let pending = Systems::filter(|k| !first[k].converged);
        if pending.is_empty() {
            return Ok(());
        }
        self.refactor(pending);
        let second = self.run_gmres(pending, 400);
        if second.iter().all(|r| r.converged) {
            Ok(())
        } else {
            tracing::debug!(?second, "CH GMRES failed with a fresh factorization");
            Err(SolveFailed)
        }
    }

    /// GMRES on the systems in `which` (side by side when both), at most `max_iter`
    /// iterations each; a system left out reports converged.
    fn run_gmres(&mut self, which: Systems, max_iter: usize) -> [SolveStats; 2] {
        let problem = &self.problem;
        let [s1, s2] = &mut self.systems;
        let (r1, r2) = match (which.bdf1, which.bdf2) {
            (true, true) => rayon::join(
                || problem.solve(s1, max_iter),
                || problem.solve(s2, max_iter),
            ),
            (true, false) => (problem.solve(s1, max_iter), SKIPPED),
            (false, true) => (SKIPPED, problem.solve(s2, max_iter)),
            (false, false) => (SKIPPED, SKIPPED),
        };
        [r1, r2]
    }

    /// The initial guesses of both systems: c and μ linearly extrapolated (O(τ²) away
    /// instead of O(τ)); μ only from the second accepted step on.
    fn set_guesses(&mut self, state: &ChState, tau: f64) {
        let n = self.n_dofs();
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
        for system in &mut self.systems {
            for i in 0..n {
                system.z[2 * i] = self.c_guess[i];
                system.z[2 * i + 1] = (1.0 + r_mu) * state.mu[i] - r_mu * self.mu_prev[i];
            }
        }
    }

    /// One step attempt of size `tau` from `state`: the BDF1 solution into (c1, μ1) and,
    /// once a previous step exists, the BDF2 solution into (c2, μ2), side by side.
    pub fn attempt(&mut self, state: &ChState, tau: f64) -> Result<ErrorEstimate, SolveFailed> {
        let t0 = Instant::now();
        self.set_guesses(state, tau);
        let used = match &state.previous {
            Some((_, tau_prev)) => {
                let r = tau / tau_prev;
                let problem = &self.problem;
                let [s1, s2] = &mut self.systems;
                rayon::join(
                    || problem.assemble(s1, Scheme::Bdf1, tau, state),
                    || problem.assemble(s2, Scheme::Bdf2 { r }, tau, state),
                );
                Systems::BOTH
            }
            None => {
                self.problem
                    .assemble(&mut self.systems[0], Scheme::Bdf1, tau, state);
                Systems::BDF1
            }
        };
        let estimate = self.solve_systems(used).map(|()| {
            let (problem, [s1, s2]) = (&self.problem, &mut self.systems);
            problem.extract(s1, &mut self.c1, &mut self.mu1);
            if used.bdf2 {
                problem.extract(s2, &mut self.c2, &mut self.mu2);
                ErrorEstimate::Relative(self.estimate_error())
            } else {
                self.c2.copy_from_slice(&self.c1);
                self.mu2.copy_from_slice(&self.mu1);
                ErrorEstimate::FirstStep
            }
        });
        self.step_s += t0.elapsed().as_secs_f64();
        estimate
    }

    /// e = ‖c_BDF2 − c_BDF1‖_M / ‖c_BDF2‖_M in the Γ_h mass norm.
    fn estimate_error(&mut self) -> f64 {
        let work = &mut self.systems[0].work;
        for i in 0..work.len() {
            work[i] = self.c2[i] - self.c1[i];
        }
        let fe = self.problem.fe;
        fe.l2_norm(work) / fe.l2_norm(&self.c2).max(f64::MIN_POSITIVE)
    }

    /// Solves one step with a fixed scheme and size (no adaptivity): used by the
    /// convergence studies in time.
    ///
    /// # Panics
    /// If GMRES does not converge even with a fresh factorization.
    pub fn fixed_step(&mut self, state: &mut ChState, tau: f64, scheme: Scheme) {
        let scheme = match (scheme, &state.previous) {
            (Scheme::Bdf2 { .. }, Some((_, tau_prev))) => Scheme::Bdf2 { r: tau / tau_prev },
            _ => Scheme::Bdf1,
        };
        let n = self.n_dofs();
        let system = &mut self.systems[0];
        for i in 0..n {
            system.z[2 * i] = state.c[i];
            system.z[2 * i + 1] = state.mu[i];
        }
        self.problem
            .assemble(&mut self.systems[0], scheme, tau, state);
        if let Err(e) = self.solve_systems(Systems::BDF1) {
            panic!("{e}");
        }
        let mut c = std::mem::take(&mut self.c1);
        let mut mu = std::mem::take(&mut self.mu1);
        self.problem.extract(&mut self.systems[0], &mut c, &mut mu);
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

    /// c at the end of the last attempt (what [`Self::accept`] makes the state's c).
    pub fn attempted_c(&self) -> &[f64] {
        &self.c2
    }

    /// What [`Self::accept`] changes in the model besides the state: enough to take an
    /// accepted step back ([`Self::take_back`]).
    pub fn before_accept(&self) -> AcceptedStep {
        AcceptedStep {
            mu_prev: self.mu_prev.clone(),
        }
    }

    /// Takes back the step accepted after `before` was recorded; the caller restores
    /// the state it cloned then. Used when the flow solve after a step fails, so the step
    /// is redone shorter like a failed Cahn–Hilliard solve.
    pub fn take_back(&mut self, before: AcceptedStep) {
        self.mu_prev = before.mu_prev;
        self.accepted -= 1;
    }
}

/// What [`ChModel`] carries from step to step besides the state: μ^{n−1}, the step
/// count and, per scheme, the matrix its preconditioner was factored from.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ChModelCheckpoint {
    mu_prev: Vec<f64>,
    accepted: u64,
    systems: [SystemCheckpoint; 2],
}

/// One scheme's preconditioner source (None: not factored yet) and counters.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct SystemCheckpoint {
    factored_mumu: Option<Vec<f64>>,
    factorizations: u64,
    iterations: u64,
    solves: u64,
    max_shift: f64,
}

impl ChModel<'_> {
    /// The model's part of a checkpoint ([`Self::restore`] takes it back).
    pub fn checkpoint(&self) -> ChModelCheckpoint {
        ChModelCheckpoint {
            mu_prev: self.mu_prev.clone(),
            accepted: self.accepted,
            systems: self.systems.each_ref().map(|s| SystemCheckpoint {
                factored_mumu: s.factor_ready.then(|| s.factored_mumu.clone()),
                factorizations: s.factorizations,
                iterations: s.iterations,
                solves: s.solves,
                max_shift: s.max_shift,
            }),
        }
    }

    /// Continues from `cp`: each preconditioner is factored again from the same matrix
    /// (the same factor bit for bit), so the next GMRES solves repeat the original ones.
    /// Rejected: a fresh factor of the next step's matrix, which changes the iterates at
    /// the Krylov tolerance and the step sizes after them.
    pub fn restore(&mut self, cp: ChModelCheckpoint) -> Result<(), String> {
        let n = self.n_dofs();
        let entries = self.problem.mumu.len();
        if cp.mu_prev.len() != n {
            return Err(format!(
                "the checkpoint has {} values of μ, this mesh {n} nodes",
                cp.mu_prev.len()
            ));
        }
        for (k, sc) in cp.systems.into_iter().enumerate() {
            if let Some(values) = &sc.factored_mumu {
                if values.len() != entries {
                    return Err(format!(
                        "the checkpoint's preconditioner has {} entries, this mesh {entries}",
                        values.len()
                    ));
                }
                let system = &mut self.systems[k];
                for (&i, &v) in self.problem.mumu.iter().zip(values) {
                    system.block.values[i as usize] = v;
                }
                system.refactor(&self.signs, &self.problem.mumu);
            }
            let system = &mut self.systems[k];
            system.factorizations = sc.factorizations;
            system.iterations = sc.iterations;
            system.solves = sc.solves;
            system.max_shift = sc.max_shift;
        }
        self.mu_prev = cp.mu_prev;
        self.accepted = cp.accepted;
        Ok(())
    }
}

/// The model's part of an accepted step, kept to take the step back.
#[derive(Clone, Debug)]
pub struct AcceptedStep {
    mu_prev: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Derived, RunConfig};
    use crate::levelset::Sphere;
    use crate::model::flow::{Flow, FlowParams};

    /// GMRES iterations from a zero guess for each system's assembled matrix with the
    /// factors the systems hold now.
    fn iterations_from_zero(model: &mut ChModel) -> [usize; 2] {
        let problem = &model.problem;
        model.systems.each_mut().map(|system| {
            system.z.iter_mut().for_each(|z| *z = 0.0);
            let stats = problem.solve(system, 400);
            assert!(stats.converged, "{stats:?}");
            stats.iterations
        })
    }

    /// Why each scheme keeps its own factorization (`SchemeSystem`). With the flow
    /// coupling at long steps the μμ block τ_e(K_m + γM_{|P∇c*|²}) dominates, and the
    /// BDF1 and BDF2 matrices differ there in τ_e and in c* (cⁿ against the
    /// extrapolation) wherever the interface moved. A fresh factor of the system's own
    /// matrix leaves only the rank-one part of the coupling to GMRES; the other scheme's
    /// factor needs several times more iterations (docs/numerics.md, section
    /// “Preconditioning and solves”).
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
        let coupling = Flow::new(
            &fe,
            FlowParams::from_scaled(&scaled, false),
            &disc,
            scaled.eps,
        )
        .coupling();
        assert!(coupling.gamma > 0.0);
        let mut model = ChModel::new(&fe, params, disc);
        model.set_flow_coupling(FlowCoupling {
            gamma: coupling.gamma,
            full_step: 1e-9,
        });
        let c0 = crate::ic::rafts(&fe, 6, 0.29, scaled.eps).unwrap();
        let mut state = model.initial_state(c0);
        let tau = 4.0;
        let converges = |estimate: Result<ErrorEstimate, SolveFailed>| match estimate {
            Ok(ErrorEstimate::FirstStep) => true,
            Ok(ErrorEstimate::Relative(e)) => e.is_finite(),
            Err(SolveFailed) => false,
        };
        for _ in 0..3 {
            assert!(converges(model.attempt(&state, tau)));
            model.accept(&mut state, tau);
        }
        assert!(converges(model.attempt(&state, tau)));
        model.refactor(Systems::BOTH);
        let own = iterations_from_zero(&mut model);
        let [s1, s2] = &mut model.systems;
        std::mem::swap(&mut s1.factor, &mut s2.factor);
        let crossed = iterations_from_zero(&mut model);
        assert!(own.iter().all(|&i| i <= 4), "own factors: {own:?}");
        assert!(
            crossed.iter().all(|&i| i >= 3 * own.iter().max().unwrap()),
            "own {own:?}, crossed {crossed:?}"
        );
    }

    /// The first attempt of a run has no BDF2 partner; later ones carry an estimate.
    #[test]
    fn the_first_attempt_reports_no_estimate_and_later_ones_a_relative_error() {
        let fe = SurfaceP1::new(2, Sphere::unit());
        let scaled = RunConfig::default().scaled();
        let params = ChParams {
            eps: scaled.eps,
            diffusivity: scaled.diffusivity,
        };
        let mut model = ChModel::new(&fe, params, Discretization::default());
        let c0 = crate::ic::rafts(&fe, 6, 0.29, 0.1).unwrap();
        let mut state = model.initial_state(c0);
        assert_eq!(model.attempt(&state, 1e-4), Ok(ErrorEstimate::FirstStep));
        model.accept(&mut state, 1e-4);
        match model.attempt(&state, 1e-4) {
            Ok(ErrorEstimate::Relative(e)) => assert!(e.is_finite() && e > 0.0, "{e}"),
            other => panic!("{other:?}"),
        }
    }
}
