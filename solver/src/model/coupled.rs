//! The coupled Navier–Stokes–Cahn–Hilliard step: the Cahn–Hilliard step of
//! `model::ch` with its transport taken with the new velocity, solved together with the
//! quasi-static flow that its new chemical potential drives (docs/numerics.md, section
//! “Flow coupling”).
//!
//! With c* the step's extrapolation (`model::ch`) as the coefficient of the transport,
//! of the force and of the viscosity:
//!
//!   M_s c + τ_e K_m(c*) μ − τ_e (c* u, ∇_Γ v) = M_s c_hist
//!   M_s μ − L c                              = (f0'(c*), v) − β M_s c*
//!   a_{ν(c*)}(u, w) + b(w, p) + Σ'(c* ∇_Γ μ, w) = 0,   b(u, q) − ρ_p s(p, q) = 0
//!
//! Energy law: testing the c equation with μ, the μ equation with the change of c and
//! the momentum equation with u, the transport term τ_e Σ'(c* u, ∇μ) and the force's work
//! cancel, so the step dissipates Σ'·E_CH at any Δt (up to the linearization's β term,
//! as for Cahn–Hilliard alone) with the extra dissipation τ_e a(u, u) ≥ 0. Rejected:
//! the transport with the velocity of the last flow solve (explicit in u), stable only
//! for steps up to a few coupling times τ_B; with a line tension 424 times the
//! published one that bound is below 10⁻³ s (docs/numerics.md gives the measurements).
//!
//! The system is linear in (c, μ, u, p). With G the transport matrix,
//! G_{i,(a,k)} = (c* φ_a e_k, ∇_Γ λ_i), the velocity and pressure scaled by
//! α = (Σ'/τ_e)^½ (ũ = u/α, p̃ = p/α) and the momentum rows by −1/α, it is symmetric:
//!
//! ```text
//!   [ CH(τ_e)         −(τ_e Σ')^½ G ] [c, μ]   [g, h]
//!   [ −(τ_e Σ')^½ Gᵀ  −S(ν(c*))    ] [ũ, p̃] = [−f/α]
//! ```
//!
//! where CH is the block of `model::ch` and S the extended Stokes matrix of
//! `model::stokes` (null-mode multipliers included). The Stokes block does not scale with
//! τ and the coupling vanishes as τ → 0, so one factorization stays a good preconditioner
//! across steps of different length; at τ = 0 the system is block diagonal and solves the
//! flow alone (the initial velocity). It is factored by LDLᵀ without pivoting in the
//! Stokes system's nested-dissection ordering, each pressure unknown expanded into
//! (c_i, μ_i, p_i) so that c_i is eliminated before μ_i, and solved by GMRES with the
//! factorization of an earlier step, renewed by the rent-or-buy rule of
//! `linalg::renewal`.

use super::ch::StepSystem;
use super::stokes::{StokesSystem, StokesTarget};
use crate::linalg::{
    FactorRenewal, Gmres, Pattern, Precision, SolveScratch, SolveStats, SparseMatrix,
    SymmetricFactor, factorization_price,
};
use faer::Par;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::time::Instant;

/// Work done by the coupled system so far.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize)]
pub struct CoupledCounters {
    pub solves: u64,
    pub iterations: u64,
    pub factorizations: u64,
    pub assemble_s: f64,
    pub factor_s: f64,
    pub solve_s: f64,
}

/// Where the unknowns of the two subsystems sit in the coupled numbering: velocity
/// (as in the Stokes system), then c, μ and p per P1 node, then the four multipliers.
#[derive(Clone, Copy, Debug)]
struct Layout {
    n_vel: usize,
    n: usize,
}

impl Layout {
    fn total(&self) -> usize {
        self.n_vel + 3 * self.n + 4
    }
    /// Coupled index of Stokes unknown j (velocity, pressure, multiplier).
    fn stokes(&self, j: usize) -> usize {
        let n_fe = self.n_vel + self.n;
        if j < self.n_vel {
            j
        } else if j < n_fe {
            self.n_vel + 2 * self.n + (j - self.n_vel)
        } else {
            self.n_vel + 3 * self.n + (j - n_fe)
        }
    }
    /// Coupled index of Cahn–Hilliard unknown k ((c, μ) interleaved).
    fn ch(&self, k: usize) -> usize {
        self.n_vel + (k % 2) * self.n + k / 2
    }
    fn mu(&self, i: usize) -> usize {
        self.n_vel + self.n + i
    }
}

/// What the factorization in use was assembled from, so that a resumed run can make the
/// same factorization again: the phase field c* of its coefficients, τ_e, and the time
/// since the previous flow solve (the mass term with inertia).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FactorInput {
    pub c_star: Vec<f64>,
    pub tau_e: f64,
    pub inertia_dt: Option<f64>,
    /// The μμ entries of the Cahn–Hilliard block (τ_e K_m(c*)).
    pub mumu: Vec<f64>,
}

/// The coupled system's state between steps (`checkpoint`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CoupledCheckpoint {
    factored: Option<FactorInput>,
    factor_stale: bool,
    renewal: FactorRenewal,
    counters: CoupledCounters,
}

/// The coupled matrix, its factorization and the maps that fill it from the
/// Cahn–Hilliard block, the Stokes matrix and the transport coupling.
pub struct CoupledSystem {
    layout: Layout,
    matrix: SparseMatrix,
    /// Position of every Cahn–Hilliard block entry and every Stokes entry (the latter
    /// freed by [`Self::release_stokes_map`] once `stokes_fixed` is made).
    ch_to: Vec<u32>,
    stokes_to: Vec<u32>,
    /// The data-independent part of −S in the coupled order (`StokesTarget`), made by
    /// the first Stokes assembly into this system.
    stokes_fixed: Vec<f64>,
    /// `StokesSystem::tet_scatter` composed with `stokes_to` (a velocity column's rows
    /// keep their order and adjacency in the coupled pattern).
    stokes_scatter: Vec<u32>,
    /// Per velocity–P1-node pair b (the velocity rows of pressure column i of the Stokes
    /// matrix, in order): the positions of (μ_i, u) and (u, μ_i).
    g_to: Vec<[u32; 2]>,
    /// Per pair b, its velocity row and P1 node.
    g_pairs: Vec<(u32, u32)>,
    /// Per tet, for local (i, 3a + k) at 30 i + 3a + k: the pair b.
    g_local: Vec<u32>,
    g_values: Vec<f64>,
    factor: SymmetricFactor,
    scratch: SolveScratch,
    factor_ready: bool,
    factor_stale: bool,
    renewal: FactorRenewal,
    factored: Option<FactorInput>,
    rhs: Vec<f64>,
    pub(crate) x: Vec<f64>,
    gmres: Gmres,
    pub counters: CoupledCounters,
}

/// Builds a CSC pattern from unsorted column lists.
fn pattern_from_columns(columns: Vec<Vec<u32>>) -> Pattern {
    let n = columns.len();
    let mut col_ptr = Vec::with_capacity(n + 1);
    col_ptr.push(0u32);
    let total: usize = columns.iter().map(Vec::len).sum();
    let mut row_idx = Vec::with_capacity(total);
    for mut col in columns {
        col.sort_unstable();
        col.dedup();
        row_idx.extend_from_slice(&col);
        col_ptr.push(row_idx.len() as u32);
    }
    Pattern::from_csc(n, col_ptr, row_idx)
}

impl CoupledSystem {
    /// The coupled pattern, its maps and the symbolic factorization, for the Stokes
    /// system `stokes` and a Cahn–Hilliard block of pattern `ch` on the same P1 nodes.
    pub fn new(stokes: &StokesSystem, ch: &Pattern, precision: Precision) -> Self {
        let n_vel = stokes.n_velocity();
        let n = stokes.n_pressure();
        assert_eq!(
            ch.n,
            2 * n,
            "the Cahn–Hilliard block lives on the pressure nodes"
        );
        let layout = Layout { n_vel, n };
        let (s_matrix, _) = stokes.system();
        let sp = &*s_matrix.pattern;
        let mut columns: Vec<Vec<u32>> = vec![Vec::new(); layout.total()];
        for j in 0..sp.n {
            let rows = &sp.row_idx[sp.col_ptr[j] as usize..sp.col_ptr[j + 1] as usize];
            let col = &mut columns[layout.stokes(j)];
            col.extend(rows.iter().map(|&r| layout.stokes(r as usize) as u32));
            if (n_vel..n_vel + n).contains(&j) {
                // Pressure column of node i: its velocity rows couple to μ_i.
                let i = j - n_vel;
                for &r in rows.iter().filter(|&&r| (r as usize) < n_vel) {
                    columns[r as usize].push(layout.mu(i) as u32);
                    columns[layout.mu(i)].push(r);
                }
            }
        }
        for k in 0..ch.n {
            let rows = &ch.row_idx[ch.col_ptr[k] as usize..ch.col_ptr[k + 1] as usize];
            columns[layout.ch(k)].extend(rows.iter().map(|&r| layout.ch(r as usize) as u32));
        }
        let pattern = Arc::new(pattern_from_columns(columns));
        let find =
            |i: usize, j: usize| pattern.find(i, j).expect("entry in coupled pattern") as u32;
        let mut stokes_to = vec![0u32; sp.nnz()];
        for j in 0..sp.n {
            for k in sp.col_ptr[j] as usize..sp.col_ptr[j + 1] as usize {
                stokes_to[k] = find(layout.stokes(sp.row_idx[k] as usize), layout.stokes(j));
            }
        }
        let stokes_scatter: Vec<u32> = stokes
            .tet_scatter()
            .iter()
            .map(|&p| {
                let to = stokes_to[p as usize];
                assert!(
                    (1..3).all(|r| stokes_to[p as usize + r] == to + r as u32),
                    "a node pair's three rows are adjacent in the coupled pattern"
                );
                to
            })
            .collect();
        let mut ch_to = vec![0u32; ch.nnz()];
        for j in 0..ch.n {
            for k in ch.col_ptr[j] as usize..ch.col_ptr[j + 1] as usize {
                ch_to[k] = find(layout.ch(ch.row_idx[k] as usize), layout.ch(j));
            }
        }
        // The velocity–node pairs b, numbered along the pressure columns of S, where the
        // velocity rows come first.
        let mut pair_start = vec![0u32; n + 1];
        let mut g_to = Vec::new();
        let mut g_pairs = Vec::new();
        for i in 0..n {
            let j = n_vel + i;
            for k in sp.col_ptr[j] as usize..sp.col_ptr[j + 1] as usize {
                let r = sp.row_idx[k] as usize;
                if r < n_vel {
                    g_to.push([find(layout.mu(i), r), find(r, layout.mu(i))]);
                    g_pairs.push((r as u32, i as u32));
                }
            }
            pair_start[i + 1] = g_to.len() as u32;
        }
        let n_tets = stokes.assembler().n_tets();
        let mut g_local = vec![0u32; 120 * n_tets];
        for t in 0..n_tets {
            let d = stokes.assembler().tet_dofs(t);
            for i in 0..4 {
                let node = d[30 + i] as usize - n_vel;
                let col = n_vel + node;
                for r in 0..30 {
                    let pos = stokes.local_position(t, r, 30 + i) as usize;
                    let offset = pos - sp.col_ptr[col] as usize;
                    g_local[120 * t + 30 * i + r] = pair_start[node] + offset as u32;
                }
            }
        }
        let s_perm = stokes.ordering();
        let mut perm = Vec::with_capacity(layout.total());
        for &old in &s_perm {
            let old = old as usize;
            if old < n_vel {
                perm.push(old as u32);
            } else if old < n_vel + n {
                let i = old - n_vel;
                perm.extend(
                    [layout.ch(2 * i), layout.ch(2 * i + 1), layout.stokes(old)].map(|k| k as u32),
                );
            } else {
                perm.push(layout.stokes(old) as u32);
            }
        }
        let factor =
            SymmetricFactor::with_precision(pattern.symbolic(), Some(&perm), Par::Seq, precision)
                .expect("symbolic analysis of the coupled system");
        let scratch = factor.new_scratch();
        let matrix = SparseMatrix::zeros(pattern);
        let renewal = FactorRenewal::new(factorization_price(&factor, matrix.values.len()));
        let n_total = layout.total();
        Self {
            layout,
            ch_to,
            stokes_to,
            stokes_fixed: Vec::new(),
            stokes_scatter,
            g_values: vec![0.0; g_to.len()],
            g_to,
            g_pairs,
            g_local,
            factor,
            scratch,
            factor_ready: false,
            factor_stale: false,
            renewal,
            factored: None,
            rhs: vec![0.0; n_total],
            x: vec![0.0; n_total],
            gmres: Gmres::new(n_total, 30),
            matrix,
            counters: CoupledCounters::default(),
        }
    }

    /// Where the Stokes assembly writes its block, −S, straight into the coupled matrix
    /// (`StokesSystem::assemble_nodal_into`). Rejected: assembling S in a matrix of its
    /// own and copying it here at every coupled step, which kept a second copy of the
    /// Stokes values and pattern (a tenth of the level-5 peak).
    pub fn stokes_target(&mut self) -> StokesTarget<'_> {
        // SAFETY: `stokes_to` holds positions found in the coupled pattern for distinct
        // (row, column) pairs (the layout is injective), or is empty once `stokes_fixed`
        // (as long as the matrix) is made; `stokes_scatter` is `tet_scatter` composed
        // with it, each node pair's three rows adjacent (asserted in `new`).
        unsafe {
            StokesTarget::new(
                &mut self.matrix.values,
                &self.stokes_to,
                &self.stokes_scatter,
                -1.0,
                &mut self.stokes_fixed,
            )
        }
    }

    /// Frees the map of the Stokes entries once the first assembly through
    /// [`Self::stokes_target`] has made the fixed part (a flow without inertia never
    /// needs it again; [`Self::copy_stokes`] does).
    pub fn release_stokes_map(&mut self) {
        if !self.stokes_fixed.is_empty() {
            self.stokes_to = Vec::new();
        }
    }

    /// Copies −S from a Stokes system assembled in its own matrix (the element path of a
    /// flow with inertia).
    pub fn copy_stokes(&mut self, stokes: &StokesSystem) {
        assert!(
            !self.stokes_to.is_empty(),
            "copy_stokes after the Stokes map was released"
        );
        let (s, _) = stokes.system();
        let values = &mut self.matrix.values;
        for (k, &p) in self.stokes_to.iter().enumerate() {
            values[p as usize] = -s.values[k];
        }
    }

    /// Nonzeros of the coupled matrix and of its factor.
    pub fn sizes(&self) -> (usize, usize) {
        (self.matrix.values.len(), self.factor.factor_nnz())
    }

    /// The price of a factorization in GMRES iterations (`linalg::renewal`).
    pub fn renewal_price(&self) -> f64 {
        self.renewal.price()
    }

    /// Fills the coupled matrix from the prepared Cahn–Hilliard block `ch` and the
    /// transport coupling of c* (given at the quadrature points by `c_star_q`), for the
    /// coupling strength (τ_e Σ')^½; the Stokes block is already in place (written by
    /// the Stokes assembly through [`Self::stokes_target`] or [`Self::copy_stokes`]).
    fn assemble(
        &mut self,
        ch: &SparseMatrix,
        stokes: &StokesSystem,
        c_star_q: &(impl Fn(usize) -> f64 + Sync),
        coupling: f64,
    ) {
        let t0 = Instant::now();
        let values = &mut self.matrix.values;
        for (k, &p) in self.ch_to.iter().enumerate() {
            values[p as usize] = ch.values[k];
        }
        self.g_values.iter_mut().for_each(|g| *g = 0.0);
        if coupling > 0.0 {
            let forms = stokes.forms();
            let g_ptr = SharedMut(self.g_values.as_mut_ptr());
            let g_local = &self.g_local;
            stokes.assembler().for_each_tet_coloured(|t| {
                let mut local = [[0.0; 30]; 4];
                forms.transport_coupling(t, c_star_q, &mut local);
                let map = &g_local[120 * t..120 * (t + 1)];
                let p = g_ptr;
                for i in 0..4 {
                    for r in 0..30 {
                        // SAFETY: within one colour no two tets share a DOF, so no two
                        // write the same (node, velocity) pair; the map indexes inside
                        // `g_values` by construction.
                        unsafe { *p.0.add(map[30 * i + r] as usize) += local[i][r] };
                    }
                }
            });
        }
        for (b, &[p, q]) in self.g_to.iter().enumerate() {
            let v = -coupling * self.g_values[b];
            values[p as usize] = v;
            values[q as usize] = v;
        }
        self.counters.assemble_s += t0.elapsed().as_secs_f64();
    }

    fn refactor(&mut self) {
        let t0 = Instant::now();
        self.factor
            .refactor_ldlt(&self.matrix, None, 0.0, 0.0)
            .expect("the coupled system has an LDLᵀ factorization in its ordering");
        self.factor_ready = true;
        self.factor_stale = false;
        self.renewal.restart();
        self.counters.factorizations += 1;
        self.counters.factor_s += t0.elapsed().as_secs_f64();
    }

    /// GMRES on the assembled system from `self.x`, refactoring first when the factor
    /// is missing or stale, and once more when the first `3·refactor_after` iterations
    /// do not converge. `record` keeps what the factor is made from.
    ///
    /// The flow's rows are weighted by `weight` in GMRES's residual (and the
    /// preconditioner by its inverse, so that the preconditioned operator stays near the
    /// identity): with weight ‖b_CH‖/‖F‖, F the force on the flow, the stopping test
    /// bounds the flow rows' residual relative to the force that drives them, not to
    /// the Cahn–Hilliard right-hand side, which is far larger when the flow is weak.
    fn solve(
        &mut self,
        rtol: f64,
        refactor_after: usize,
        weight: f64,
        record: impl Fn() -> FactorInput,
    ) -> SolveStats {
        let t0 = Instant::now();
        let factor_before = self.counters.factor_s;
        if !self.factor_ready || self.factor_stale {
            self.refactor();
            self.factored = Some(record());
        }
        let layout = self.layout;
        let ch_rows = layout.n_vel..layout.n_vel + 2 * layout.n;
        let scale_flow_rows = |v: &mut [f64], w: f64| {
            if w != 1.0 {
                v[..ch_rows.start].iter_mut().for_each(|x| *x *= w);
                v[ch_rows.end..].iter_mut().for_each(|x| *x *= w);
            }
        };
        scale_flow_rows(&mut self.rhs, weight);
        let mut total = SolveStats::default();
        for attempt in 0..2 {
            let cap = if attempt == 0 {
                3 * refactor_after
            } else {
                300
            };
            let (matrix, factor, scratch) = (&self.matrix, &self.factor, &mut self.scratch);
            let stats = self.gmres.solve(
                |x, y| {
                    matrix.mul_symmetric(x, y);
                    scale_flow_rows(y, weight);
                },
                |v| {
                    scale_flow_rows(v, 1.0 / weight);
                    factor.solve_with(v, scratch)
                },
                &self.rhs,
                &mut self.x,
                rtol,
                cap,
            );
            total.iterations += stats.iterations;
            total.relative_residual = stats.relative_residual;
            total.converged = stats.converged;
            if stats.converged || attempt == 1 {
                self.factor_stale =
                    self.renewal.charge(stats.iterations) || stats.iterations > refactor_after;
                break;
            }
            self.refactor();
            self.factored = Some(record());
        }
        self.counters.solves += 1;
        self.counters.iterations += total.iterations as u64;
        self.counters.solve_s +=
            t0.elapsed().as_secs_f64() - (self.counters.factor_s - factor_before);
        total
    }

    /// The coupled step: solves for (c, μ) of the prepared Cahn–Hilliard system `ch`
    /// (its guess in `ch.z`, the solution left there) and the velocity and pressure
    /// (guess `flow_guess`, FE unknowns and multipliers of the Stokes system, unscaled;
    /// the solution left there), with the Stokes system assembled for ν(c*) and without
    /// the Korteweg force, whose implicit form is the coupling.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn step(
        &mut self,
        ch: &mut StepSystem,
        stokes: &StokesSystem,
        c_star_q: &(impl Fn(usize) -> f64 + Sync),
        korteweg: f64,
        flow_guess: &mut [f64],
        rtol: f64,
        refactor_after: usize,
        inertia_dt: Option<f64>,
        mumu: &[u32],
    ) -> SolveStats {
        let tau_e = ch.tau_e;
        let coupling = (tau_e * korteweg).sqrt();
        let alpha = (korteweg / tau_e).sqrt();
        self.assemble(&ch.block, stokes, c_star_q, coupling);
        let layout = self.layout;
        let (_, s_rhs) = stokes.system();
        for (k, &v) in ch.rhs.iter().enumerate() {
            self.rhs[layout.ch(k)] = v;
            self.x[layout.ch(k)] = ch.z[k];
        }
        for (j, &v) in s_rhs.iter().enumerate() {
            self.rhs[layout.stokes(j)] = -v / alpha;
            self.x[layout.stokes(j)] = flow_guess[j] / alpha;
        }
        // The force the guess's μ drives, −(τ_e Σ')^½ Gᵀμ on the flow rows.
        let mut force = vec![0.0; layout.n_vel];
        for (b, &(r, i)) in self.g_pairs.iter().enumerate() {
            force[r as usize] -= coupling * self.g_values[b] * self.x[layout.mu(i as usize)];
        }
        let force_norm = crate::linalg::norm(&force);
        let ch_norm = crate::linalg::norm(&ch.rhs);
        let weight = if force_norm > 0.0 {
            (ch_norm / force_norm).clamp(1.0, 1e8)
        } else {
            1.0
        };
        // What a factorization is made from, copied only when one is made.
        let (c_star, block) = (&ch.c_star, &ch.block);
        let stats = self.solve(rtol, refactor_after, weight, || FactorInput {
            c_star: c_star.clone(),
            tau_e,
            inertia_dt,
            mumu: mumu.iter().map(|&i| block.values[i as usize]).collect(),
        });
        for k in 0..ch.z.len() {
            ch.z[k] = self.x[layout.ch(k)];
        }
        for (j, g) in flow_guess.iter_mut().enumerate() {
            *g = alpha * self.x[layout.stokes(j)];
        }
        stats
    }

    /// The flow alone for the Stokes right-hand side as assembled (with its force): the
    /// coupled system at τ = 0 is block diagonal, so its factorization (made now)
    /// solves the Stokes system exactly; the Cahn–Hilliard block is that of `ch` with
    /// its μμ entries zero. Used for the initial velocity.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn solve_flow_alone(
        &mut self,
        ch: &mut StepSystem,
        stokes: &StokesSystem,
        c_star: &[f64],
        mumu: &[u32],
        velocity: &mut [f64],
        rtol: f64,
        refactor_after: usize,
    ) -> SolveStats {
        for &i in mumu {
            ch.block.values[i as usize] = 0.0;
        }
        self.assemble(&ch.block, stokes, &|_| 0.0, 0.0);
        let layout = self.layout;
        let (_, s_rhs) = stokes.system();
        self.rhs.iter_mut().for_each(|v| *v = 0.0);
        self.x.iter_mut().for_each(|v| *v = 0.0);
        for (j, &v) in s_rhs.iter().enumerate() {
            self.rhs[layout.stokes(j)] = -v;
        }
        self.factor_stale = true;
        let zeros = vec![0.0; mumu.len()];
        let stats = self.solve(rtol, refactor_after, 1.0, || FactorInput {
            c_star: c_star.to_vec(),
            tau_e: 0.0,
            inertia_dt: None,
            mumu: zeros.clone(),
        });
        for (j, v) in velocity.iter_mut().enumerate() {
            *v = self.x[layout.stokes(j)];
        }
        stats
    }

    /// What the factorization was made from ([`Self::restore`] remakes it).
    pub fn factored(&self) -> Option<&FactorInput> {
        self.factored.as_ref()
    }

    /// Remakes the factorization from a matrix assembled again from its input (the
    /// caller assembles `ch` and `stokes` for it first).
    pub(crate) fn refactor_from(
        &mut self,
        ch: &SparseMatrix,
        stokes: &StokesSystem,
        c_star_q: &(impl Fn(usize) -> f64 + Sync),
        input: FactorInput,
        korteweg: f64,
    ) {
        self.assemble(ch, stokes, c_star_q, (input.tau_e * korteweg).sqrt());
        self.refactor();
        self.factored = Some(input);
    }

    pub fn checkpoint(&self) -> CoupledCheckpoint {
        CoupledCheckpoint {
            factored: self.factored.clone(),
            factor_stale: self.factor_stale,
            renewal: self.renewal,
            counters: self.counters,
        }
    }

    /// The bookkeeping of `cp`; the factorization itself is remade by the caller through
    /// [`Self::refactor_from`] from `cp`'s input ([`CoupledCheckpoint::factored`]).
    pub(crate) fn restore_bookkeeping(&mut self, cp: &CoupledCheckpoint) {
        self.factor_stale = cp.factor_stale;
        self.renewal = cp.renewal;
        self.counters = cp.counters;
    }
}

impl CoupledCheckpoint {
    pub(crate) fn factored(&self) -> Option<&FactorInput> {
        self.factored.as_ref()
    }
}

/// A raw pointer that may cross threads; writes through it are made race-free by the
/// colouring of the tets.
#[derive(Clone, Copy)]
struct SharedMut(*mut f64);
unsafe impl Send for SharedMut {}
unsafe impl Sync for SharedMut {}
