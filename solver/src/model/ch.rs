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
//! (AMD on the P1 graph, expanded per node). Only τ_e K_m changes between solves, so
//! the factorization of an earlier matrix preconditions GMRES; it is refactored when
//! GMRES needs more than `krylov_refactor_after` iterations (solver.md §7).

use crate::assembly::{local, Pattern, SparseMatrix};
use crate::discretization::{Discretization, SurfaceP1};
use crate::linalg::{norm, Gmres, SolveStats, SymmetricFactor};
use crate::observables::{f0_prime, mobility};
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
    Bdf2 { r: f64 },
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

/// Time spent per phase (seconds), matching the bench rows.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Timers {
    pub assemble_s: f64,
    pub factor_s: f64,
    pub solve_s: f64,
    pub observe_s: f64,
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

/// The Cahn–Hilliard stepper on a fixed P1 trace space.
pub struct ChModel<'a> {
    pub fe: &'a SurfaceP1,
    pub params: ChParams,
    pub disc: Discretization,
    ms: SparseMatrix,
    mobility: SparseMatrix,
    /// ∫_{Γ_h} φ_i (row sums of M and of M_s).
    lumped: Vec<f64>,
    block: SparseMatrix,
    /// For P1 entry k: block entries [cc, μc, cμ, μμ].
    block_map: Vec<[u32; 4]>,
    signs: Vec<i8>,
    factor: SymmetricFactor,
    factor_ready: bool,
    gmres: Gmres,
    /// Velocity at the surface quadrature points (None: u = 0).
    velocity: Option<Vec<Vector3<f64>>>,
    source: Option<Box<SourceFn>>,
    // Work vectors, allocated once.
    c_star: Vec<f64>,
    c_hist: Vec<f64>,
    c1: Vec<f64>,
    mu1: Vec<f64>,
    c2: Vec<f64>,
    mu2: Vec<f64>,
    work: Vec<f64>,
    load: Vec<f64>,
    rhs: Vec<f64>,
    z: Vec<f64>,
    pub timers: Timers,
    pub linear: LinearStats,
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
        for (half, which) in [(0usize, 0usize), (1, 2)] {
            for k in s..e {
                let i = p.row_idx[k];
                map[k][which] = row_idx.len() as u32;
                row_idx.push(2 * i);
                map[k][which + 1] = row_idx.len() as u32;
                row_idx.push(2 * i + 1);
            }
            let _ = half;
            col_ptr.push(row_idx.len() as u32);
        }
    }
    (Pattern { n: 2 * n, col_ptr, row_idx, scatter: vec![] }, map)
}

/// AMD on the P1 graph, expanded so that c_i precedes μ_i.
fn node_ordering(p: &Pattern) -> Vec<u32> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::sparse::linalg::amd;
    let n = p.n;
    let mut perm = vec![0u32; n];
    let mut inv = vec![0u32; n];
    let mut buf = MemBuffer::new(amd::order_scratch::<u32>(n, p.nnz()));
    amd::order(&mut perm, &mut inv, p.symbolic(), amd::Control::default(), MemStack::new(&mut buf)).expect("AMD ordering");
    perm.iter().flat_map(|&i| [2 * i, 2 * i + 1]).collect()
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
        let perm = node_ordering(&fe.assembler.pattern);
        let factor = SymmetricFactor::new(bp.symbolic(), Some(&perm), Par::Seq).expect("symbolic analysis of the CH block");
        let signs = (0..2 * n).map(|i| if i % 2 == 0 { -1 } else { 1 }).collect();
        Self {
            fe,
            params,
            disc,
            mobility: fe.assembler.new_matrix(),
            ms,
            lumped,
            block,
            block_map,
            signs,
            factor,
            factor_ready: false,
            gmres: Gmres::new(2 * n, 40),
            velocity: None,
            source: None,
            c_star: vec![0.0; n],
            c_hist: vec![0.0; n],
            c1: vec![0.0; n],
            mu1: vec![0.0; n],
            c2: vec![0.0; n],
            mu2: vec![0.0; n],
            work: vec![0.0; n],
            load: vec![0.0; n],
            rhs: vec![0.0; 2 * n],
            z: vec![0.0; 2 * n],
            timers: Timers::default(),
            linear: LinearStats::default(),
        }
    }

    /// A prescribed velocity u(x) (evaluated once at the surface quadrature points).
    pub fn with_velocity(mut self, u: impl Fn(&Vector3<f64>) -> Vector3<f64>) -> Self {
        self.velocity = Some(self.fe.cut.quad.x.iter().map(u).collect());
        self
    }

    /// A source term f(x, t) on the right-hand side of the c equation.
    pub fn with_source(mut self, f: impl Fn(&Vector3<f64>, f64) -> f64 + Send + Sync + 'static) -> Self {
        self.source = Some(Box::new(f));
        self
    }

    pub fn n_dofs(&self) -> usize {
        self.fe.n_dofs()
    }

    /// Nonzeros of the block matrix and of its factor.
    pub fn sizes(&self) -> (usize, usize) {
        (self.block.pattern.nnz(), self.factor.factor_nnz())
    }

    /// Initial state with c0 and μ0 = 0 at t = 0.
    pub fn initial_state(&self, c0: Vec<f64>) -> ChState {
        ChState { t: 0.0, mu: vec![0.0; c0.len()], c: c0, previous: None }
    }

    /// Assembles the step's matrix and right-hand side for `scheme` from `state`:
    /// K_m(c*), the block μμ entries τ_e K_m, and rhs = [g; h] interleaved.
    pub fn assemble_step(&mut self, scheme: Scheme, tau: f64, state: &ChState) {
        let t0 = Instant::now();
        let n = self.n_dofs();
        let (tau_e, alpha) = match (scheme, &state.previous) {
            (Scheme::Bdf1, _) | (_, None) => {
                self.c_star.copy_from_slice(&state.c);
                self.c_hist.copy_from_slice(&state.c);
                (tau, 1.0)
            }
            (Scheme::Bdf2 { r }, Some((c_prev, _))) => {
                let alpha = (1.0 + 2.0 * r) / (1.0 + r);
                for i in 0..n {
                    self.c_star[i] = (1.0 + r) * state.c[i] - r * c_prev[i];
                    self.c_hist[i] = ((1.0 + r) * state.c[i] - r * r / (1.0 + r) * c_prev[i]) / alpha;
                }
                (tau / alpha, alpha)
            }
        };
        let _ = alpha;
        let fe = self.fe;
        let cut = &fe.cut;
        let asm = &fe.assembler;
        let d_hat = self.params.diffusivity;
        let c_star = &self.c_star;
        asm.assemble_matrix(&mut self.mobility, |t, l| {
            let d = asm.tet_dofs(t);
            local::weighted_stiffness(cut, t, |q| d_hat * mobility(local::interpolate(cut, &d, q, c_star)), l)
        });
        for (k, m) in self.block_map.iter().enumerate() {
            self.block.values[m[3] as usize] = tau_e * self.mobility.values[k];
        }

        // g = (f0'(c*), v) − β M_s c*
        asm.assemble_vector(&mut self.load, |t, l| {
            let d = asm.tet_dofs(t);
            local::load(cut, t, |q| f0_prime(local::interpolate(cut, &d, q, c_star)), l)
        });
        self.ms.mul_symmetric(c_star, &mut self.work);
        for i in 0..n {
            self.rhs[2 * i] = self.load[i] - self.disc.beta * self.work[i];
        }
        // h = M_s c_hist + τ_e [(c* u, ∇v) + (f, v)]
        self.ms.mul_symmetric(&self.c_hist, &mut self.work);
        for i in 0..n {
            self.rhs[2 * i + 1] = self.work[i];
        }
        if let Some(u) = &self.velocity {
            asm.assemble_vector(&mut self.load, |t, l| {
                let d = asm.tet_dofs(t);
                local::transport(cut, t, |q| u[q] * local::interpolate(cut, &d, q, c_star), l)
            });
            for i in 0..n {
                self.rhs[2 * i + 1] += tau_e * self.load[i];
            }
        }
        if let Some(f) = &self.source {
            let t_new = state.t + tau;
            asm.assemble_vector(&mut self.load, |t, l| local::load(cut, t, |q| f(&cut.quad.x[q], t_new), l));
            for i in 0..n {
                self.rhs[2 * i + 1] += tau_e * self.load[i];
            }
        }
        self.timers.assemble_s += t0.elapsed().as_secs_f64();
    }

    fn refactor(&mut self) {
        let t0 = Instant::now();
        let scale = self.block.values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        self.factor
            .refactor_ldlt(&self.block, Some(&self.signs), 1e-14 * scale, 1e-10 * scale)
            .expect("quasi-definite CH block has an LDLᵀ factorization");
        self.factor_ready = true;
        self.linear.factorizations += 1;
        self.timers.factor_s += t0.elapsed().as_secs_f64();
    }

    /// Solves the assembled system, starting from (c_guess, μ_guess), into (c, μ).
    pub fn solve_step(&mut self, c_guess: &[f64], mu_guess: &[f64], c: &mut [f64], mu: &mut [f64]) -> SolveStats {
        if !self.factor_ready {
            self.refactor();
        }
        let t0 = Instant::now();
        let n = self.n_dofs();
        for i in 0..n {
            self.z[2 * i] = c_guess[i];
            self.z[2 * i + 1] = mu_guess[i];
        }
        let rtol = self.disc.krylov_rtol;
        let cap = self.disc.krylov_refactor_after;
        let block = &self.block;
        let factor = &mut self.factor;
        let mut stats =
            self.gmres.solve(|x, y| block.mul_symmetric(x, y), |v| factor.solve_in_place(v), &self.rhs, &mut self.z, rtol, cap);
        let mut iterations = stats.iterations;
        if !stats.converged {
            self.timers.solve_s += t0.elapsed().as_secs_f64();
            self.refactor();
            let t1 = Instant::now();
            let block = &self.block;
            let factor = &mut self.factor;
            stats = self.gmres.solve(
                |x, y| block.mul_symmetric(x, y),
                |v| factor.solve_in_place(v),
                &self.rhs,
                &mut self.z,
                rtol,
                200,
            );
            iterations += stats.iterations;
            self.timers.solve_s += t1.elapsed().as_secs_f64();
        } else {
            self.timers.solve_s += t0.elapsed().as_secs_f64();
        }
        for i in 0..n {
            c[i] = self.z[2 * i];
            mu[i] = self.z[2 * i + 1];
        }
        // The exact solution satisfies ∫c^{n+1} = Σ_i h_i (row sums of K_m vanish);
        // remove the Krylov residual's share of that defect with a constant shift.
        let target: f64 = (0..n).map(|i| self.rhs[2 * i + 1]).sum();
        let have: f64 = c.iter().zip(&self.lumped).map(|(c, w)| c * w).sum();
        let area: f64 = self.lumped.iter().sum();
        let shift = (target - have) / area;
        c.iter_mut().for_each(|c| *c += shift);
        self.linear.max_conservation_correction = self.linear.max_conservation_correction.max(shift.abs());
        self.linear.solves += 1;
        self.linear.krylov_iterations += iterations as u64;
        SolveStats { iterations, ..stats }
    }

    /// Relative difference ‖a − b‖_M / ‖a‖_M in the Γ_h mass norm.
    pub fn estimate_error(&mut self, bdf2: &[f64], bdf1: &[f64]) -> f64 {
        for i in 0..self.work.len() {
            self.work[i] = bdf2[i] - bdf1[i];
        }
        let num = self.fe.l2_norm(&self.work);
        num / self.fe.l2_norm(bdf2).max(f64::MIN_POSITIVE)
    }

    /// Residual norm of the last assembled system at (c, μ), relative to the rhs.
    pub fn residual(&mut self, c: &[f64], mu: &[f64]) -> f64 {
        let n = self.n_dofs();
        let mut x = vec![0.0; 2 * n];
        for i in 0..n {
            x[2 * i] = c[i];
            x[2 * i + 1] = mu[i];
        }
        let mut y = vec![0.0; 2 * n];
        self.block.mul_symmetric(&x, &mut y);
        y.iter_mut().zip(&self.rhs).for_each(|(y, b)| *y -= b);
        norm(&y) / norm(&self.rhs)
    }

    /// The Cahn–Hilliard energy of a state.
    pub fn energy(&self, c: &[f64]) -> f64 {
        crate::observables::energy(self.fe, c, self.params.eps)
    }

    /// One step attempt of size `tau` from `state`: the BDF1 solution into (c1, μ1) and,
    /// once a previous step exists, the BDF2 solution into (c2, μ2). Returns the error
    /// estimate (0 for the very first step, which is BDF1 only).
    pub fn attempt(&mut self, state: &ChState, tau: f64) -> f64 {
        let mut c1 = std::mem::take(&mut self.c1);
        let mut mu1 = std::mem::take(&mut self.mu1);
        let mut c2 = std::mem::take(&mut self.c2);
        let mut mu2 = std::mem::take(&mut self.mu2);
        self.assemble_step(Scheme::Bdf1, tau, state);
        self.solve_step(&state.c, &state.mu, &mut c1, &mut mu1);
        let err = match &state.previous {
            Some((_, tau_prev)) => {
                self.assemble_step(Scheme::Bdf2 { r: tau / tau_prev }, tau, state);
                self.solve_step(&c1, &mu1, &mut c2, &mut mu2);
                self.estimate_error(&c2, &c1)
            }
            None => {
                c2.copy_from_slice(&c1);
                mu2.copy_from_slice(&mu1);
                0.0
            }
        };
        (self.c1, self.mu1, self.c2, self.mu2) = (c1, mu1, c2, mu2);
        err
    }

    /// Solves one step with a fixed scheme and size (no adaptivity): used by the
    /// convergence studies in time.
    pub fn fixed_step(&mut self, state: &mut ChState, tau: f64, scheme: Scheme) {
        let scheme = match (scheme, &state.previous) {
            (Scheme::Bdf2 { .. }, Some((_, tau_prev))) => Scheme::Bdf2 { r: tau / tau_prev },
            _ => Scheme::Bdf1,
        };
        let mut c = std::mem::take(&mut self.c1);
        let mut mu = std::mem::take(&mut self.mu1);
        self.assemble_step(scheme, tau, state);
        self.solve_step(&state.c, &state.mu, &mut c, &mut mu);
        let old = std::mem::replace(&mut state.c, c);
        self.c1 = state.previous.take().map(|(p, _)| p).unwrap_or_else(|| vec![0.0; old.len()]);
        state.previous = Some((old, tau));
        self.mu1 = std::mem::replace(&mut state.mu, mu);
        state.t += tau;
    }

    /// Accepts the last attempt: the BDF2 solution (c2, μ2) becomes the new state.
    pub fn accept(&mut self, state: &mut ChState, tau: f64) {
        let c_new = std::mem::take(&mut self.c2);
        let old = std::mem::replace(&mut state.c, c_new);
        self.c2 = state.previous.take().map(|(p, _)| p).unwrap_or_else(|| vec![0.0; old.len()]);
        state.previous = Some((old, tau));
        std::mem::swap(&mut state.mu, &mut self.mu2);
        state.t += tau;
    }
}
