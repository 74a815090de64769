//! Surface Cahn–Hilliard with degenerate mobility, stabilized linear scheme and
//! variable-step BDF2 (docs/numerics.md, sections “Cahn-Hilliard step” and “Time-step
//! control”).
//!
//! Continuous model on Γ (scaled units, R = 1, time in s):
//!
//!   ∂t c + div_Γ(c u) − div_Γ(D̂ m(c) ∇_Γ μ) = f,   μ = f0'(c) − ε̂² Δ_Γ c,
//!
//! with m(c) = max(c(1−c), 0) and the bulk potential f0 of `model::constitutive::Potential`,
//! f0'(c) = c(c − 1)(c − a) (a = ½ by default: f0(c) = c²(1−c)²/4); u = 0 and f = 0 in
//! the `ch` model; a given u and f serve the advected verification case.
//!
//! Discrete step t_n → t_{n+1} = t_n + τ, P1 trace FE for (c, μ), stabilized mass
//! M_s = M + ρS (S the normal-gradient form, ρ = `stab_p1`·h), L = βM_s + ε̂²K:
//!
//!   M_s c + τ_e K_m(c*) μ = M_s c_hist + τ_e [(c* u, ∇_Γ v) + (f, v)]
//!   M_s μ − L c          = (f0'(c*), v) − β M_s c*
//!
//! BDF1 (the first step): c* = cⁿ, c_hist = cⁿ, τ_e = τ. Variable-step BDF2 with
//! r = τ/τ_{n−1}, α = (1+2r)/(1+r): c* = (1+r)cⁿ − r c^{n−1},
//! c_hist = [(1+r)cⁿ − r²/(1+r) c^{n−1}]/α, τ_e = τ/α. K_m(c*) is the degenerate
//! stiffness (D̂ m(c*)∇_Γμ, ∇_Γv). The error of the step is estimated from an explicit
//! predictor (`timestep`), so each step is one solve.
//!
//! The linear stabilization β M_s(c − c*) bounds the explicit f0'(c*) by the Lipschitz
//! constant of f0', max|f0''| = max(a, 1 − a) on ℝ (the quadratic extension keeps f0''
//! at a and 1 − a outside [0, 1]): the configuration requires β ≥ ¼·max(a, 1 − a)
//! (`config::min_stabilization`, 1/8 at a = ½), and the default β = 1 exceeds max|f0''|
//! itself for every accepted a (at most 0.95), so the step stays as stable for a biased
//! potential as for the symmetric one (docs/numerics.md, “The bulk potential”).
//!
//! The transport term (c* u, ∇v) takes one of two forms ([`Transport`]):
//! - **explicit**, with a given velocity (the `ch` model has none; a lagged flow velocity
//!   in the steps of `nsch` that do not re-solve the flow; a prescribed one in the
//!   verification): it goes to the right-hand side, the matrix stays symmetric and ∫c
//!   is conserved exactly (v = 1 removes it);
//! - **implicit** (`nsch` steps that solve the flow): the velocity is an unknown of the
//!   coupled system of `model::coupled`, which adds the transport with the new u to
//!   this system's c equation; here the right-hand side carries none of it.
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
//! (nested dissection of the P1 graph, expanded per node). Only τ_e K_m changes between
//! solves, so the factorization of an earlier matrix preconditions GMRES; it is
//! refactored when GMRES needs more than `krylov_refactor_after` iterations. See
//! docs/numerics.md, section “Preconditioning and solves”.
//!
//! Lagged flow (explicit transport with the velocity of the last flow solve, `nsch`):
//! a delayed explicit treatment of the flow's feedback on c, stable on its own only for
//! steps up to a few coupling times τ_B (`model::flow::coupling_time`); such steps are
//! taken only below ½ τ_B (longer ones solve the flow with the step). The step adds the
//! semi-implicit term
//!
//!   τ_e γ (|P∇c*|² (μ − μⁿ − mean_w(μ − μⁿ)), v),   γ = A·Σ'/(4ν_min)·τ/(4τ_B),
//!
//! to the c equation (μ at the new level, μⁿ of the current state, mean_w the
//! |P∇c*|²-weighted mean). The quasi-static velocity is u = −Σ'S⁻¹(c∇μ), so the
//! transport acts on μ as the operator F: μ ↦ Σ'⟨S⁻¹(c∇μ), c∇·⟩, and on the unit sphere
//! 2‖E(u)‖² ≥ 4‖u‖² for solenoidal u without rigid rotation (the ℓ = 2 Stokes
//! eigenvalue), so ⟨Fμ, μ⟩ ≤ Σ'/(4ν_min)·∫|P∇c|²(μ − m)² for every constant m: at full
//! strength the term bounds F (the stabilized semi-implicit splitting). Below 4 τ_B the
//! explicit coupling is stable on its own, so it is scaled by τ/(4 τ_B) (O(τ²)). The
//! weighted mean is removed so that ∫c stays exactly conserved; that mean is a rank-one
//! term −u uᵀ/(1ᵀu), u = γM_w 1, applied in GMRES's matrix–vector product and left out
//! of the factorization. See docs/numerics.md, section “Flow coupling”.

use crate::assembly::local::{self, ChCoefficients};
use crate::discretization::{Discretization, SurfaceP1};
use crate::linalg::{
    BlockPattern, Gmres, Pattern, SolveScratch, SolveStats, SparseMatrix, SymmetricFactor,
};
use crate::model::constitutive::{self, Potential};
use crate::timestep::{LocalError, Predictor};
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

/// The time discretization of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scheme {
    Bdf1,
    /// Variable-step BDF2 with step ratio r = τ_n/τ_{n−1}.
    Bdf2 {
        r: f64,
    },
}

/// How a step treats the transport (c* u, ∇v) (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Transport {
    /// With the model's velocity (none, lagged or prescribed) on the right-hand side.
    Explicit,
    /// With the new velocity, in the coupled system of `model::coupled`.
    Implicit,
}

/// The time-discrete state: cⁿ and μⁿ at t, and the earlier solutions BDF2, its error
/// estimate and its dense output need.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ChState {
    pub t: f64,
    pub c: Vec<f64>,
    pub mu: Vec<f64>,
    /// c^{n−1} and τ_{n−1} = t − t_{n−1}, once a step has been taken.
    pub previous: Option<(Vec<f64>, f64)>,
    /// c^{n−2} and τ_{n−2} = t_{n−1} − t_{n−2}, once two steps have been taken.
    pub previous2: Option<(Vec<f64>, f64)>,
    /// μ^{n−1} once it is the solution of a step (μ⁰ = 0 is not the chemical potential
    /// of c⁰, so it is neither extrapolated from nor interpolated).
    pub mu_previous: Option<Vec<f64>>,
}

impl ChState {
    /// The state at t = 0: c⁰ and μ⁰ = 0.
    pub fn initial(c0: Vec<f64>) -> Self {
        Self {
            t: 0.0,
            mu: vec![0.0; c0.len()],
            c: c0,
            previous: None,
            previous2: None,
            mu_previous: None,
        }
    }

    /// Whether the node counts of every stored field are `n`.
    pub fn fits(&self, n: usize) -> bool {
        let history = |h: &Option<(Vec<f64>, f64)>| h.as_ref().is_none_or(|(v, _)| v.len() == n);
        self.c.len() == n
            && self.mu.len() == n
            && history(&self.previous)
            && history(&self.previous2)
            && self.mu_previous.as_ref().is_none_or(|m| m.len() == n)
    }
}

/// What a step attempt whose solve converged knows about its error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ErrorEstimate {
    /// The first step of a run is BDF1 with no earlier solution to predict from: keep
    /// Δt₀ for the next step.
    FirstStep,
    /// The estimated local error (`timestep`); not finite when the solution blew up.
    Local(LocalError),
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

/// Time spent per phase (seconds), matching the bench rows; `step_s` is wall time of
/// the step attempts (the flow's split is in `RunSummary::flow`).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Timers {
    pub assemble_s: f64,
    pub factor_s: f64,
    pub solve_s: f64,
    pub observe_s: f64,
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

/// The discrete problem: the space and its fixed matrices, the block layout, and the
/// data (transport velocity, flow coupling, source).
struct ChProblem<'a> {
    fe: &'a SurfaceP1,
    params: ChParams,
    /// The bulk potential whose f0' the step evaluates at c*.
    potential: Potential,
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

/// The linear system of a step with its workspace and preconditioner.
pub(crate) struct StepSystem {
    pub(crate) block: SparseMatrix,
    factor: SymmetricFactor,
    factor_ready: bool,
    /// The μμ block entries the factor was made from: a resumed run remakes the same
    /// factor from them (`ChModel::restore`).
    factored_mumu: Vec<f64>,
    factor_s: f64,
    factorizations: u64,
    mobility: SparseMatrix,
    pub(crate) rhs: Vec<f64>,
    /// The guess on entry to a solve, the solution after it ((c, μ) interleaved).
    pub(crate) z: Vec<f64>,
    pub(crate) c_star: Vec<f64>,
    c_hist: Vec<f64>,
    /// τ_e of the assembled step.
    pub(crate) tau_e: f64,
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

/// A fill-reducing ordering of the P1 graph, expanded so that c_i precedes μ_i.
fn node_ordering(p: &Pattern, method: crate::ordering::Ordering) -> Vec<u32> {
    crate::ordering::order(p, method)
        .iter()
        .flat_map(|&i| [2 * i, 2 * i + 1])
        .collect()
}

impl StepSystem {
    /// Refactors the preconditioner from the block matrix; `mumu` are the positions of
    /// the block's μμ entries, kept as the factor's source.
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
    fn assemble(
        &self,
        system: &mut StepSystem,
        scheme: Scheme,
        tau: f64,
        state: &ChState,
        transport: Transport,
    ) {
        let t0 = Instant::now();
        let tau_e = system.extrapolate(scheme, tau, state);
        system.tau_e = tau_e;
        let gamma = match transport {
            Transport::Explicit if self.velocity.is_some() => self.coupling.gamma_at(tau),
            _ => 0.0,
        };
        if gamma > 0.0 {
            self.coupling_weights(system, gamma);
        }
        self.assemble_matrix(system, gamma, tau_e);
        self.assemble_rhs(system, gamma, tau, tau_e, state, transport);
        system.assemble_s += t0.elapsed().as_secs_f64();
    }

    /// γ|P∇c*|² per tet, computed once for the passes of [`Self::assemble_matrix`] and
    /// [`Self::assemble_rhs`].
    fn coupling_weights(&self, system: &mut StepSystem, gamma: f64) {
        let cut = &self.fe.cut;
        let asm = &self.fe.assembler;
        let c_star = &system.c_star;
        for (t, w) in system.weight.iter_mut().enumerate() {
            *w = gamma * local::surface_gradient(cut, &asm.tet_dofs(t), t, c_star).norm_squared();
        }
    }

    /// K_m(c*) (+ γ M_{|P∇c*|²}) and (f0'(c*), v) in one pass, the block's μμ entries
    /// τ_e K_m, and the coupling's rank-one part (applied in [`Self::solve`]).
    fn assemble_matrix(&self, system: &mut StepSystem, gamma: f64, tau_e: f64) {
        let cut = &self.fe.cut;
        let asm = &self.fe.assembler;
        let potential = self.potential;
        let coefficients = ChCoefficients {
            diffusivity: self.params.diffusivity,
            mobility: constitutive::mobility,
            f0_prime: move |c| potential.f0_prime(c),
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
    /// g = (f0'(c*), v) − β M_s c*, h = M_s c_hist + τ_e (f, v), plus, with explicit
    /// transport, τ_e (c* u, ∇v) and the explicit half of the flow coupling.
    fn assemble_rhs(
        &self,
        system: &mut StepSystem,
        gamma: f64,
        tau: f64,
        tau_e: f64,
        state: &ChState,
        transport: Transport,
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
        let velocity = match transport {
            Transport::Explicit => self.velocity.as_deref(),
            Transport::Implicit => None,
        };
        if velocity.is_some() || gamma > 0.0 {
            // (c* u, ∇v) + γ(|P∇c*|² μⁿ, v): the given velocity's transport and the
            // explicit half of the semi-implicit coupling.
            let weight = &system.weight;
            asm.assemble_vector(&mut system.load, |t, l| {
                let d = asm.tet_dofs(t);
                *l = [0.0; 4];
                if let Some(u) = velocity {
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

    /// Adds τ_e (c* u, ∇v) to the c rows of the right-hand side: the transport by the
    /// velocity `u` (at the quadrature points) of a coupled step, for its polish solve.
    fn add_transport(&self, system: &mut StepSystem, u: &[Vector3<f64>]) {
        let cut = &self.fe.cut;
        let asm = &self.fe.assembler;
        let c_star = &system.c_star;
        asm.assemble_vector(&mut system.load, |t, l| {
            let d = asm.tet_dofs(t);
            let flux = |q| u[q] * local::interpolate(cut, &d, q, c_star);
            local::transport(cut, t, flux, l);
        });
        for i in 0..self.fe.n_dofs() {
            system.rhs[2 * i + 1] += system.tau_e * system.load[i];
        }
    }

    /// GMRES on `system` from the guess in `system.z`, preconditioned by its factor, at
    /// most `max_iter` iterations; the solution stays in `system.z`.
    fn solve(&self, system: &mut StepSystem, max_iter: usize) -> SolveStats {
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
    /// ∫c^{n+1} = Σ_i h_i (row sums of K_m and of the transport vanish), so the Krylov
    /// residual's share of that defect is removed with a constant shift (recorded; at
    /// tolerance level).
    fn extract(&self, system: &mut StepSystem, c: &mut [f64], mu: &mut [f64]) {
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

/// The Cahn–Hilliard stepper on a fixed P1 trace space.
pub struct ChModel<'a> {
    problem: ChProblem<'a>,
    signs: Vec<i8>,
    system: StepSystem,
    /// c^{n+1} and μ^{n+1} of the last attempt.
    c_new: Vec<f64>,
    mu_new: Vec<f64>,
    step_s: f64,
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
        let factor = SymmetricFactor::with_precision(
            bp.symbolic(),
            Some(&perm),
            Par::Seq,
            disc.preconditioner,
        )
        .expect("symbolic analysis of the CH block");
        let signs = (0..2 * n)
            .map(|i| if i % 2 == 0 { -1 } else { 1 })
            .collect();
        let system = StepSystem {
            block,
            mobility: fe.assembler.new_matrix(),
            rhs: vec![0.0; 2 * n],
            z: vec![0.0; 2 * n],
            c_star: vec![0.0; n],
            c_hist: vec![0.0; n],
            tau_e: 0.0,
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
        };
        Self {
            problem: ChProblem {
                fe,
                params,
                potential: Potential::SYMMETRIC,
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
            system,
            c_new: vec![0.0; n],
            mu_new: vec![0.0; n],
            step_s: 0.0,
        }
    }

    /// The bulk potential of the step (the symmetric well a = ½ unless set). Energy
    /// stability of the linear scheme needs β ≥ ¼ max|f0''| = ¼·max(a, 1 − a) (module
    /// docs); the run configuration checks it, and the default β = 1 satisfies it, with
    /// room, for every root the configuration accepts.
    pub fn with_potential(mut self, potential: Potential) -> Self {
        self.problem.potential = potential;
        self
    }

    /// The bulk potential of the step.
    pub fn potential(&self) -> Potential {
        self.problem.potential
    }

    /// A prescribed velocity u(x) (evaluated once at the surface quadrature points).
    pub fn with_velocity(mut self, u: impl Fn(&Vector3<f64>) -> Vector3<f64>) -> Self {
        self.problem.velocity = Some(self.problem.fe.cut.quad.x.iter().map(u).collect());
        self
    }

    /// Replaces the transporting velocity of explicit steps (given at the surface
    /// quadrature points), e.g. after a flow solve.
    pub fn set_velocity(&mut self, u: &[Vector3<f64>]) {
        match &mut self.problem.velocity {
            Some(v) => v.copy_from_slice(u),
            None => self.problem.velocity = Some(u.to_vec()),
        }
    }

    /// Makes the lagged flow coupling semi-implicit (module docs; γ = 0 switches it
    /// off). Takes effect from the next attempt.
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
            self.system.block.pattern.nnz(),
            self.system.factor.factor_nnz(),
        )
    }

    /// The block's pattern (the coupled system of `model::coupled` embeds it).
    pub(crate) fn block_pattern(&self) -> &Pattern {
        &self.system.block.pattern
    }

    /// Time per phase so far.
    pub fn timers(&self) -> Timers {
        Timers {
            assemble_s: self.system.assemble_s,
            factor_s: self.system.factor_s,
            solve_s: self.system.solve_s,
            observe_s: 0.0,
            step_s: self.step_s,
        }
    }

    /// Linear-algebra counters so far.
    pub fn linear(&self) -> LinearStats {
        let s = &self.system;
        LinearStats {
            solves: s.solves,
            krylov_iterations: s.iterations,
            factorizations: s.factorizations,
            max_conservation_correction: s.max_shift,
        }
    }

    /// Initial state with c0 and μ0 = 0 at t = 0.
    pub fn initial_state(&self, c0: Vec<f64>) -> ChState {
        ChState::initial(c0)
    }

    /// Refactors the preconditioner from the last assembled matrix now.
    pub fn force_refactor(&mut self) {
        self.system.refactor(&self.signs, &self.problem.mumu);
    }

    /// Times one preconditioner application and one block mat-vec (ms), averaged.
    pub fn time_kernels(&mut self, reps: usize) -> (f64, f64) {
        let system = &mut self.system;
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

    /// The scheme of a step of `tau` from `state`: BDF1 for the first, BDF2 after.
    pub fn scheme(state: &ChState, tau: f64) -> Scheme {
        match &state.previous {
            Some((_, tau_prev)) => Scheme::Bdf2 { r: tau / tau_prev },
            None => Scheme::Bdf1,
        }
    }

    /// Assembles the step of `tau` from `state` (matrix, right-hand side and the initial
    /// guess: c and μ linearly extrapolated, μ only once μ^{n−1} is a solution).
    pub fn prepare(&mut self, state: &ChState, tau: f64, transport: Transport) {
        let t0 = Instant::now();
        let scheme = Self::scheme(state, tau);
        self.problem
            .assemble(&mut self.system, scheme, tau, state, transport);
        let n = self.n_dofs();
        let r = match &state.previous {
            Some((_, tau_prev)) => tau / tau_prev,
            None => 0.0,
        };
        let z = &mut self.system.z;
        for i in 0..n {
            // c*: cⁿ for the first step, the linear extrapolation after.
            z[2 * i] = self.system.c_star[i];
            z[2 * i + 1] = match &state.mu_previous {
                Some(m) => (1.0 + r) * state.mu[i] - r * m[i],
                None => state.mu[i],
            };
        }
        self.step_s += t0.elapsed().as_secs_f64();
    }

    /// Solves the prepared system alone (explicit transport). A solve that exceeds the
    /// iteration cap is refactored from its own matrix and solved again.
    pub fn solve_prepared(&mut self) -> Result<(), SolveFailed> {
        let t0 = Instant::now();
        let result = self.solve_inner();
        self.step_s += t0.elapsed().as_secs_f64();
        result
    }

    /// Solves the step prepared with implicit transport again with the transport by the
    /// coupled solve's velocity `u` (at the quadrature points) on the right-hand side,
    /// from the coupled solution in the system's `z`, to the Cahn–Hilliard tolerance
    /// (`model::coupled`: the coupled solve itself stops at the flow's tolerance).
    pub fn polish(&mut self, u: &[Vector3<f64>]) -> Result<(), SolveFailed> {
        let t0 = Instant::now();
        let t_asm = Instant::now();
        self.problem.add_transport(&mut self.system, u);
        self.system.assemble_s += t_asm.elapsed().as_secs_f64();
        let result = self.solve_inner();
        self.step_s += t0.elapsed().as_secs_f64();
        result
    }

    fn solve_inner(&mut self) -> Result<(), SolveFailed> {
        if !self.system.factor_ready {
            self.force_refactor();
        }
        let cap = self.problem.disc.krylov_refactor_after;
        if self.problem.solve(&mut self.system, cap).converged {
            return Ok(());
        }
        self.force_refactor();
        if self.problem.solve(&mut self.system, 400).converged {
            Ok(())
        } else {
            tracing::debug!("CH GMRES failed with a fresh factorization");
            Err(SolveFailed)
        }
    }

    /// The prepared system for the coupled solver, which solves it together with the
    /// flow and leaves (c, μ) in its `z`, and the positions of the block's μμ entries.
    pub(crate) fn prepared_parts(&mut self) -> (&mut StepSystem, &[u32]) {
        (&mut self.system, &self.problem.mumu)
    }

    /// The block matrix as it stands.
    pub(crate) fn block(&self) -> &SparseMatrix {
        &self.system.block
    }

    /// Positions of the block's μμ entries.
    pub(crate) fn mumu_positions(&self) -> &[u32] {
        &self.problem.mumu
    }

    /// Sets the block's μμ entries (a factorization's input being remade).
    pub(crate) fn set_mumu(&mut self, values: &[f64]) {
        for (&i, &v) in self.problem.mumu.iter().zip(values) {
            self.system.block.values[i as usize] = v;
        }
    }

    /// Takes the solution of the prepared step out of the system (∫c restored) and
    /// estimates its error (`timestep::Predictor`).
    pub fn finish(&mut self, state: &ChState, tau: f64) -> ErrorEstimate {
        let (problem, system) = (&self.problem, &mut self.system);
        problem.extract(system, &mut self.c_new, &mut self.mu_new);
        let Some((c_prev, tau1)) = &state.previous else {
            return ErrorEstimate::FirstStep;
        };
        let predictor = Predictor::new(tau, *tau1, state.previous2.as_ref().map(|p| p.1));
        let [w0, w1, w2] = predictor.weights;
        let older = state.previous2.as_ref().map(|p| &p.0);
        let work = &mut system.work;
        for i in 0..work.len() {
            let mut pred = w0 * state.c[i] + w1 * c_prev[i];
            if let Some(o) = older {
                pred += w2 * o[i];
            }
            work[i] = self.c_new[i] - pred;
        }
        let fe = problem.fe;
        let relative =
            predictor.scale * fe.l2_norm(work) / fe.l2_norm(&self.c_new).max(f64::MIN_POSITIVE);
        ErrorEstimate::Local(LocalError {
            relative,
            order: predictor.order,
        })
    }

    /// One step attempt of size `tau` from `state` with explicit transport.
    pub fn attempt(&mut self, state: &ChState, tau: f64) -> Result<ErrorEstimate, SolveFailed> {
        self.prepare(state, tau, Transport::Explicit);
        self.solve_prepared()?;
        Ok(self.finish(state, tau))
    }

    /// Solves one step with a fixed scheme and size (no adaptivity, explicit transport):
    /// used by the convergence studies in time.
    ///
    /// # Panics
    /// If GMRES does not converge even with a fresh factorization.
    pub fn fixed_step(&mut self, state: &mut ChState, tau: f64, scheme: Scheme) {
        let scheme = match (scheme, &state.previous) {
            (Scheme::Bdf2 { .. }, Some((_, tau_prev))) => Scheme::Bdf2 { r: tau / tau_prev },
            _ => Scheme::Bdf1,
        };
        self.problem
            .assemble(&mut self.system, scheme, tau, state, Transport::Explicit);
        let n = self.n_dofs();
        for i in 0..n {
            self.system.z[2 * i] = state.c[i];
            self.system.z[2 * i + 1] = state.mu[i];
        }
        if let Err(e) = self.solve_inner() {
            panic!("{e}");
        }
        self.problem
            .extract(&mut self.system, &mut self.c_new, &mut self.mu_new);
        self.accept(state, tau);
    }

    /// Accepts the last attempt: its solution becomes the new state.
    pub fn accept(&mut self, state: &mut ChState, tau: f64) {
        let had_previous = state.previous.is_some();
        let c_old = std::mem::replace(&mut state.c, std::mem::take(&mut self.c_new));
        let mu_old = std::mem::replace(&mut state.mu, std::mem::take(&mut self.mu_new));
        // Recycle the buffers that fall out of the history.
        let recycled = state.previous2.take().map(|(v, _)| v);
        state.previous2 = state.previous.take();
        state.previous = Some((c_old, tau));
        let mu_recycled = state.mu_previous.take();
        state.mu_previous = had_previous.then_some(mu_old);
        let n = state.c.len();
        self.c_new = recycled.unwrap_or_else(|| vec![0.0; n]);
        self.mu_new = mu_recycled.unwrap_or_else(|| vec![0.0; n]);
        state.t += tau;
    }

    /// c at the end of the last attempt (what [`Self::accept`] makes the state's c).
    pub fn attempted_c(&self) -> &[f64] {
        &self.c_new
    }
}

/// What [`ChModel`] carries from step to step besides the state: the matrix its
/// preconditioner was factored from and the counters.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ChModelCheckpoint {
    factored_mumu: Option<Vec<f64>>,
    factorizations: u64,
    iterations: u64,
    solves: u64,
    max_shift: f64,
}

impl ChModel<'_> {
    /// The model's part of a checkpoint ([`Self::restore`] takes it back).
    pub fn checkpoint(&self) -> ChModelCheckpoint {
        let s = &self.system;
        ChModelCheckpoint {
            factored_mumu: s.factor_ready.then(|| s.factored_mumu.clone()),
            factorizations: s.factorizations,
            iterations: s.iterations,
            solves: s.solves,
            max_shift: s.max_shift,
        }
    }

    /// Continues from `cp`: the preconditioner is factored again from the same matrix
    /// (the same factor bit for bit), so the next GMRES solves repeat the original ones.
    /// Rejected: a fresh factor of the next step's matrix, which changes the iterates at
    /// the Krylov tolerance and the step sizes after them.
    pub fn restore(&mut self, cp: ChModelCheckpoint) -> Result<(), String> {
        let entries = self.problem.mumu.len();
        if let Some(values) = &cp.factored_mumu {
            if values.len() != entries {
                return Err(format!(
                    "the checkpoint's preconditioner has {} entries, this mesh {entries}",
                    values.len()
                ));
            }
            for (&i, &v) in self.problem.mumu.iter().zip(values) {
                self.system.block.values[i as usize] = v;
            }
            self.system.refactor(&self.signs, &self.problem.mumu);
        }
        let s = &mut self.system;
        s.factorizations = cp.factorizations;
        s.iterations = cp.iterations;
        s.solves = cp.solves;
        s.max_shift = cp.max_shift;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::RunConfig;
    use crate::levelset::Sphere;

    /// The first attempt of a run has no estimate; the second a first-order one, later
    /// ones BDF2's own (third order).
    #[test]
    fn the_first_attempt_reports_no_estimate_and_later_ones_a_local_error() {
        let fe = SurfaceP1::new(2, Sphere::unit());
        let scaled = crate::config::Derived::scaled(&RunConfig::default());
        let params = ChParams {
            eps: scaled.eps,
            diffusivity: scaled.diffusivity,
        };
        let mut model = ChModel::new(&fe, params, Discretization::default());
        let c0 = crate::ic::rafts(&fe, 6, 0.29, 0.1).unwrap();
        let mut state = model.initial_state(c0);
        assert_eq!(model.attempt(&state, 1e-4), Ok(ErrorEstimate::FirstStep));
        model.accept(&mut state, 1e-4);
        assert!(state.mu_previous.is_none(), "μ⁰ is not a solution");
        for order in [2, 3, 3] {
            match model.attempt(&state, 1e-4) {
                Ok(ErrorEstimate::Local(e)) => {
                    assert!(e.relative.is_finite() && e.relative > 0.0, "{e:?}");
                    assert_eq!(e.order, order);
                }
                other => panic!("{other:?}"),
            }
            model.accept(&mut state, 1e-4);
        }
        assert!(state.previous2.is_some() && state.mu_previous.is_some());
        assert!(state.fits(fe.n_dofs()));
    }
}
