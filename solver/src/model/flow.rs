//! The flow half of a Navier–Stokes–Cahn–Hilliard step (docs/numerics.md, “The model”; docs/numerics.md, “Cahn-Hilliard step” step 2):
//!
//!   ρ'(c)(∂t u + (∇_Γ u)u) − P div_Γ(2ν(c) E_s(u)) + ∇_Γ p = −Σ' c ∇_Γ μ,  div_Γ u = 0,
//!
//! with ν(c) = ν_ld + (ν_lo − ν_ld)·clip(c) and ρ'(c) likewise (clip to [0, 1]), solved
//! by `model::stokes` with c, μ of the accepted Cahn–Hilliard step as data. The force
//! uses the same projected gradient P_h∇ as the conservative transport of `model::ch`,
//! so the discrete work of the force on u is exactly the transport term's contribution
//! to dE_CH/dt: Σ'·E_CH + KE is non-increasing up to time-discretization errors.
//!
//! The chemical potential in the force is μ(c) = f0'(c) − ε̂²Δ_Γc of the accepted c (f0
//! the run's bulk potential, `model::constitutive::Potential`, the Cahn–Hilliard step's),
//! recomputed by an L2 projection (M_s μ = (f0'(c), v) + ε̂²(∇_Γc, ∇_Γv), one Cholesky
//! factorization per run), so that the quasi-static velocity is a function of c alone.
//! Rejected: the μ of the stabilized step, whose O(Δt) term β(c − c*) drives a flow that
//! is an artefact of the step size near equilibrium. See docs/numerics.md, section
//! “Flow step”.
//!
//! Inertia (option, default off; ρ' ≈ 1e-8): BDF1 mass ρ'(c)/Δt (u − uⁿ) with Δt the
//! time since the previous flow solve, and the convection (∇_Γ uⁿ)uⁿ taken explicitly
//! from the previous velocity (keeps the system symmetric; at ρ' ≈ 1e-8 the Oseen
//! linearization would change nothing measurable).
//!
//! Coupling (docs/numerics.md, sections “Flow coupling” and “Lagging the flow”): a
//! step either solves the flow with the Cahn–Hilliard step (`model::coupled`: the
//! transport with the new velocity, unconditionally energy-stable), or moves c with the
//! velocity of the last such step (explicit transport, cheaper: no flow solve). The
//! quasi-static u is a function of c and changes only as fast as c does, and a stale u
//! changes c only through transport, so a step solves the flow when ‖c − c_flow‖_M/‖c‖_M
//! exceeds `flow_update_tol`, when the estimated transport error of the stale velocity,
//! r T²/2 with r = max|Δu|/Δt of the last two solves and T the time since the last one,
//! exceeds `flow_displacement_tol`·ε̂ (either 0: every step), when the step is at least
//! `flow_lag_step_limit`·τ_B ([`coupling_time`]), and always at the first step. In the
//! spinodal and coarsening phases c changes fast by diffusion while the flow moves it by
//! far less than ε̂ per step, and the displacement bound decides; once the steps reach
//! ½ τ_B every step is coupled, because the explicit transport is stable only for steps
//! of a few τ_B. Rejected: a bound on the velocity's age instead of its displacement,
//! which re-solves far more often for the same results.

use super::ch::{ChModel, FlowCoupling};
use super::constitutive::Potential;
use super::coupled::{CoupledCheckpoint, CoupledCounters, CoupledSystem};
use super::stokes::{StokesConstants, StokesCounters, StokesSystem};
use crate::assembly::{local, p2::evaluate_vector};
use crate::cut::tangential_projector;
use crate::discretization::{Discretization, SurfaceP1};
use crate::linalg::{Precision, SolveStats, SymmetricFactor, deterministic_sum};
use crate::space::DofMap;
use crate::units::Scaled;
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Scaled coefficients of the momentum equation.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct FlowParams {
    /// ν = η/η_ld in the l_o (c = 1) and l_d (c = 0) phase.
    pub viscosity_lo: f64,
    pub viscosity_ld: f64,
    /// Σ' of the force −Σ'c∇_Γμ.
    pub korteweg: f64,
    /// ρ' per phase (used with inertia only).
    pub density_lo: f64,
    pub density_ld: f64,
    pub inertia: bool,
    /// A prescribed rigid rotation ω × x (0 for the model: the vesicle's frame). Rigid
    /// rotations are the kernel of quasi-static Stokes on the sphere, so a value must be
    /// chosen; the exact coupled verification case prescribes one.
    pub rotation: [f64; 3],
}

impl FlowParams {
    pub fn from_scaled(s: &Scaled, inertia: bool) -> Self {
        Self {
            viscosity_lo: s.viscosity_lo,
            viscosity_ld: s.viscosity_ld,
            korteweg: s.korteweg,
            density_lo: s.density_lo,
            density_ld: s.density_ld,
            inertia,
            rotation: [0.0; 3],
        }
    }

    fn viscosity(&self, c: f64) -> f64 {
        let c = c.clamp(0.0, 1.0);
        self.viscosity_ld + (self.viscosity_lo - self.viscosity_ld) * c
    }

    fn density(&self, c: f64) -> f64 {
        let c = c.clamp(0.0, 1.0);
        self.density_ld + (self.density_lo - self.density_ld) * c
    }
}

/// Diagnostics of the latest flow solve (scaled units: R = 1, time in s).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct FlowDiagnostics {
    /// max |u| at the surface quadrature points, R/s.
    pub max_speed: f64,
    /// ½∫ρ'(c)|u|².
    pub kinetic_energy: f64,
    /// ‖u·n‖_{L2(Γ_h)} with the exact normal.
    pub normal_l2: f64,
    /// ‖div_Γ u‖_{L2(Γ_h)}, div_Γ u = tr(P∇u).
    pub divergence_l2: f64,
    /// ‖P∇u P‖_{L2(Γ_h)} (Frobenius): the scale against which the divergence is small.
    pub gradient_l2: f64,
    /// ∫_{Γ_h} u·(e_i × n) (the prescribed rotation's values; 0 by default).
    pub rotation_moments: [f64; 3],
    /// GMRES relative residual of the latest solve.
    pub relative_residual: f64,
}

/// The rules of the lagging policy (module docs) that ask a step to solve the flow.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SolveCause {
    /// No flow solved yet (or the run's first step).
    pub first: bool,
    /// `flow_update_tol` or `flow_displacement_tol` is 0: every step is coupled.
    pub every_step: bool,
    /// The step is at least `flow_lag_step_limit`·τ_B.
    pub step_limit: bool,
    /// The stale velocity's estimated displacement exceeds the bound.
    pub displacement: bool,
    /// c has changed by more than `flow_update_tol` since the last solve.
    pub change: bool,
}

impl SolveCause {
    pub fn any(&self) -> bool {
        self.first || self.every_step || self.step_limit || self.displacement || self.change
    }
}

/// τ_B = ν h²/(Σ'ε̂²) with ν the smaller phase viscosity (ν_ld in the published
/// problems): the time in which the flow's feedback on c acts across one element. On the
/// scale h the transport by u = S(−Σ'c∇μ) acts like a diffusion of c with coefficient
/// ~Σ'ε̂²/ν (a heuristic scaling; the measured stability bounds in units of τ_B are in
/// docs/numerics.md, section “Lagging the flow”), so a velocity held over steps of this
/// length is a delayed explicit treatment of it.
pub fn coupling_time(params: &FlowParams, h: f64, eps: f64) -> f64 {
    let nu = params.viscosity_lo.min(params.viscosity_ld);
    if params.korteweg > 0.0 {
        nu * h * h / (params.korteweg * eps * eps)
    } else {
        f64::INFINITY
    }
}

/// Steps, in units of τ_B, from which the semi-implicit coupling acts in full; below,
/// the explicit coupling is stable on its own and the term is scaled down (`model::ch`,
/// "Flow coupling"). See docs/numerics.md, “Lagging the flow” (the factor τ/(4τ_B) of γ).
pub const FULL_COUPLING: f64 = 4.0;

/// What one surface quadrature point contributes to [`FlowDiagnostics`]: |u|, the
/// weighted ½ρ'|u|², (u·n)², (div_Γ u)², |P∇u P|², and |u − u_old|.
struct PointDiagnostics {
    speed: f64,
    kinetic_energy: f64,
    normal_squared: f64,
    divergence_squared: f64,
    gradient_squared: f64,
    change: f64,
}

/// The flow solver of a run: the Stokes system, the coupled system of the steps that
/// solve the flow, the velocity in use and the lagging policy.
pub struct Flow<'a> {
    fe: &'a SurfaceP1,
    stokes: StokesSystem<'a>,
    /// Made at the first coupled step.
    coupled: Option<CoupledSystem>,
    precision: Precision,
    pub params: FlowParams,
    update_tol: f64,
    /// Displacement bound in units of R (`flow_displacement_tol`·ε̂).
    displacement: f64,
    /// Steps at least this long solve the flow with the step (`flow_lag_step_limit`·τ_B,
    /// see `coupling_time`).
    step_limit: f64,
    rtol: f64,
    krylov_rtol: f64,
    refactor_after: usize,
    /// The semi-implicit coupling term of the lagged Cahn–Hilliard steps ([`Self::coupling`]).
    coupling: FlowCoupling,
    /// Tet of every surface quadrature point.
    quad_tet: Vec<u32>,
    /// The flow in use (Stokes FE unknowns and multipliers, unscaled) and the one before
    /// it, for the extrapolated guess of the next coupled step.
    solution: Vec<f64>,
    solution_prev: Vec<f64>,
    /// The last coupled attempt's flow, committed when its step is accepted.
    candidate: Vec<f64>,
    /// c and t at the last solve.
    c_flow: Vec<f64>,
    t_flow: f64,
    /// Time between the last two solves.
    lag_prev: f64,
    /// max_q |u_new − u_old| / (t_new − t_old) over the last two solves (R/s²).
    velocity_rate: f64,
    solved: bool,
    /// u and (∇_Γ u)u at the surface quadrature points.
    u_quad: Vec<Vector3<f64>>,
    convection_quad: Vec<Vector3<f64>>,
    /// The candidate velocity at the quadrature points ([`Self::candidate_at_quadrature`]).
    work_quad: Vec<Vector3<f64>>,
    /// Per-quadrature-point coefficients of the next assembly.
    nu_q: Vec<f64>,
    mass_q: Vec<f64>,
    force_q: Vec<Vector3<f64>>,
    work: Vec<f64>,
    /// LLᵀ of the stabilized P1 mass M_s, ε̂² and the bulk potential, for the projection
    /// of μ(c).
    mass_factor: SymmetricFactor,
    eps2: f64,
    potential: Potential,
    mu_c: Vec<f64>,
    pub diagnostics: FlowDiagnostics,
}

/// The flow's state between steps ([`Flow::checkpoint`]): the flow in use, the lagging
/// policy's memory and the coupled system's factor input and bookkeeping.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FlowCheckpoint {
    solution: Vec<f64>,
    solution_prev: Vec<f64>,
    c_flow: Vec<f64>,
    t_flow: f64,
    lag_prev: f64,
    velocity_rate: f64,
    solved: bool,
    relative_residual: f64,
    stokes: StokesCounters,
    coupled: Option<CoupledCheckpoint>,
}

/// Which matrix a flow assembly fills: the Stokes system's own (a Stokes solve) or the
/// Stokes block of the coupled system (a coupled step).
#[derive(Clone, Copy)]
enum FlowMatrix {
    Stokes,
    Coupled,
}

impl<'a> Flow<'a> {
    /// Sets up the Taylor–Hood system (patterns, forms) on `fe`'s mesh. `eps` is ε̂, the
    /// unit of the displacement bound.
    pub fn new(fe: &'a SurfaceP1, params: FlowParams, disc: &Discretization, eps: f64) -> Self {
        let constants = StokesConstants {
            c_tau: disc.stokes_c_tau,
            alpha: 0.0,
            precision: disc.preconditioner,
        };
        let step_limit = disc.flow_lag_step_limit * coupling_time(&params, fe.h(), eps);
        let mut stokes = StokesSystem::new(&fe.mesh, &fe.cut, constants);
        stokes.set_rotation(Vector3::from(params.rotation));
        let ms = fe.combine(1.0, 0.0, disc.stab_p1 * fe.h());
        let mut mass_factor = SymmetricFactor::new(ms.pattern.symbolic(), None, faer::Par::Seq)
            .expect("symbolic analysis of the P1 mass");
        mass_factor
            .refactor_llt(&ms)
            .expect("the stabilized mass matrix is positive definite");
        let nq = fe.cut.quad.x.len();
        let mut quad_tet = vec![0u32; nq];
        for t in 0..fe.mesh.n_tets() {
            for q in fe.cut.quad.range(t) {
                quad_tet[q] = t as u32;
            }
        }
        let n_flow = stokes.space.n_dofs() + 4;
        Self {
            fe,
            stokes,
            coupled: None,
            precision: disc.preconditioner,
            params,
            update_tol: disc.flow_update_tol,
            step_limit,
            displacement: disc.flow_displacement_tol * eps,
            rtol: disc.stokes_rtol,
            krylov_rtol: disc.krylov_rtol,
            refactor_after: disc.stokes_refactor_after,
            coupling: FlowCoupling {
                gamma: disc.flow_stabilization * params.korteweg
                    / (4.0 * params.viscosity_lo.min(params.viscosity_ld)),
                full_step: FULL_COUPLING * coupling_time(&params, fe.h(), eps),
            },
            quad_tet,
            solution: vec![0.0; n_flow],
            solution_prev: vec![0.0; n_flow],
            candidate: vec![0.0; n_flow],
            c_flow: vec![0.0; fe.n_dofs()],
            t_flow: 0.0,
            lag_prev: 0.0,
            velocity_rate: 0.0,
            solved: false,
            u_quad: vec![Vector3::zeros(); nq],
            convection_quad: vec![Vector3::zeros(); nq],
            work_quad: vec![Vector3::zeros(); nq],
            nu_q: vec![0.0; nq],
            mass_q: vec![0.0; nq],
            force_q: vec![Vector3::zeros(); nq],
            work: vec![0.0; fe.n_dofs()],
            mass_factor,
            eps2: eps * eps,
            potential: Potential::SYMMETRIC,
            mu_c: vec![0.0; fe.n_dofs()],
            diagnostics: FlowDiagnostics::default(),
        }
    }

    /// The bulk potential of μ(c) in the force (the symmetric well unless set): the
    /// Cahn–Hilliard step's, so that the force is the variation of the E_CH it dissipates.
    pub fn with_potential(mut self, potential: Potential) -> Self {
        self.potential = potential;
        self
    }

    /// The state a resumed run needs to continue bitwise as if never stopped.
    pub fn checkpoint(&self) -> FlowCheckpoint {
        FlowCheckpoint {
            solution: self.solution.clone(),
            solution_prev: self.solution_prev.clone(),
            c_flow: self.c_flow.clone(),
            t_flow: self.t_flow,
            lag_prev: self.lag_prev,
            velocity_rate: self.velocity_rate,
            solved: self.solved,
            relative_residual: self.diagnostics.relative_residual,
            stokes: self.stokes.counters,
            coupled: self.coupled.as_ref().map(CoupledSystem::checkpoint),
        }
    }

    /// Continues from `cp`: remakes the coupled factorization from the data it was
    /// assembled from (the same matrix, so the same factor bit for bit; `model` lends
    /// its block for it), then the velocity at the quadrature points from the stored
    /// flow.
    pub fn restore(&mut self, cp: FlowCheckpoint, model: &mut ChModel) -> Result<(), String> {
        let n = self.fe.n_dofs();
        if cp.c_flow.len() != n || cp.solution.len() != self.solution.len() {
            return Err(format!(
                "the flow checkpoint has {} phase-field and {} flow values, this mesh {n} and {}",
                cp.c_flow.len(),
                cp.solution.len(),
                self.solution.len()
            ));
        }
        if let Some(coupled) = &cp.coupled {
            self.coupled_system(model);
            if let Some(input) = coupled.factored() {
                if input.c_star.len() != n || input.mumu.len() != model.mumu_positions().len() {
                    return Err("the coupled factorization's input does not fit this mesh".into());
                }
                self.assemble(&input.c_star, input.inertia_dt, false, FlowMatrix::Coupled);
                model.set_mumu(&input.mumu);
                let (fe, quad_tet, korteweg) = (self.fe, &self.quad_tet, self.params.korteweg);
                let c_star = &input.c_star;
                let c_q = |q: usize| {
                    let d = fe.assembler.tet_dofs(quad_tet[q] as usize);
                    local::interpolate(&fe.cut, &d, q, c_star)
                };
                let system = self.coupled.as_mut().expect("made above");
                system.refactor_from(model.block(), &self.stokes, &c_q, input.clone(), korteweg);
            }
            let system = self.coupled.as_mut().expect("made above");
            system.restore_bookkeeping(coupled);
        }
        self.stokes.counters = cp.stokes;
        self.solution = cp.solution;
        self.solution_prev = cp.solution_prev;
        self.c_flow = cp.c_flow;
        self.t_flow = cp.t_flow;
        self.lag_prev = cp.lag_prev;
        self.solved = cp.solved;
        if self.solved {
            let c = std::mem::take(&mut self.c_flow);
            self.evaluate(&c);
            self.c_flow = c;
        }
        self.velocity_rate = cp.velocity_rate;
        self.diagnostics.relative_residual = cp.relative_residual;
        Ok(())
    }

    /// The coupled system, made on first use (from the Stokes system's pattern and
    /// element maps, which the first assembly into it then releases).
    fn coupled_system(&mut self, model: &ChModel) -> &mut CoupledSystem {
        if self.coupled.is_none() {
            let system = CoupledSystem::new(&self.stokes, model.block_pattern(), self.precision);
            self.coupled = Some(system);
        }
        self.coupled.as_mut().expect("made above")
    }

    /// Velocity + pressure unknowns.
    pub fn n_dofs(&self) -> (usize, usize) {
        (self.stokes.n_velocity(), self.stokes.n_pressure())
    }

    /// Nonzeros of the factor that solves the flow: the coupled system's, or the Stokes
    /// system's when only that was factored.
    pub fn factor_nnz(&self) -> usize {
        self.coupled
            .as_ref()
            .map_or(self.stokes.factor_nnz(), |c| c.sizes().1)
    }

    pub fn counters(&self) -> StokesCounters {
        self.stokes.counters
    }

    pub fn coupled_counters(&self) -> CoupledCounters {
        self.coupled
            .as_ref()
            .map(|c| c.counters)
            .unwrap_or_default()
    }

    /// Flow solves and their GMRES iterations so far, coupled and alone.
    pub fn solves_and_iterations(&self) -> (u64, u64) {
        let c = self.coupled_counters();
        let s = self.stokes.counters;
        (c.solves + s.solves, c.iterations + s.iterations)
    }

    /// The price of the flow's factorization in GMRES iterations (`linalg::renewal`).
    pub fn renewal_price(&self) -> f64 {
        self.coupled
            .as_ref()
            .map_or(self.stokes.renewal_price(), CoupledSystem::renewal_price)
    }

    /// γ = A·Σ'/(4ν_min) of the semi-implicit coupling of the lagged steps (`model::ch`),
    /// and the step FULL_COUPLING·τ_B from which it acts in full. On the unit sphere
    /// 2‖E(u)‖² ≥ 4‖u‖² for divergence-free u without rigid rotation (the ℓ = 2 Stokes
    /// eigenvalue), so the flow's transport operator μ ↦ Σ'⟨S⁻¹(c∇μ), c∇μ⟩ is at most
    /// Σ'/(4ν_min)·∫|P∇c|²(μ − μ̄)².
    pub fn coupling(&self) -> FlowCoupling {
        self.coupling
    }

    /// The velocity in use at the surface quadrature points (for the lagged transport).
    pub fn velocity_at_quadrature(&self) -> &[Vector3<f64>] {
        &self.u_quad
    }

    /// Whether the step from `t` of length `tau` from the phase field `c` must solve the
    /// flow (module docs): c has changed, or the stale flow would have carried it, enough
    /// since the last solve, or the step is too long to hold the velocity over it.
    pub fn needs_update(&mut self, t: f64, tau: f64, c: &[f64]) -> bool {
        self.solve_cause(t, tau, c).any()
    }

    /// Every rule of the lagging policy that asks the step from `t` of length `tau` to
    /// solve the flow, evaluated all (not only up to the first that asks), so that a run
    /// can count which rule alone held each coupled step ([`SolveCause`]).
    pub fn solve_cause(&mut self, t: f64, tau: f64, c: &[f64]) -> SolveCause {
        if !self.solved {
            return SolveCause {
                first: true,
                ..SolveCause::default()
            };
        }
        if self.update_tol == 0.0 || self.displacement == 0.0 {
            return SolveCause {
                every_step: true,
                ..SolveCause::default()
            };
        }
        let lag = t + tau - self.t_flow;
        for (w, (a, b)) in self.work.iter_mut().zip(c.iter().zip(&self.c_flow)) {
            *w = a - b;
        }
        SolveCause {
            step_limit: tau >= self.step_limit,
            // A velocity that changes at rate r carries c, over the time T since the
            // last solve, r T²/2 away from where the current velocity would have put it.
            displacement: 0.5 * self.velocity_rate * lag * lag > self.displacement,
            change: self.fe.l2_norm(&self.work) > self.update_tol * self.fe.l2_norm(c),
            ..SolveCause::default()
        }
    }

    /// μ(c) = f0'(c) − ε̂²Δc by L2 projection onto P1 (with the stabilized mass).
    fn project_mu(&mut self, c: &[f64]) {
        let fe = self.fe;
        let potential = self.potential;
        let cut = &fe.cut;
        let asm = &fe.assembler;
        asm.assemble_vector(&mut self.mu_c, |t, l| {
            let d = asm.tet_dofs(t);
            local::load(
                cut,
                t,
                |q| potential.f0_prime(local::interpolate(cut, &d, q, c)),
                l,
            )
        });
        fe.stiffness.mul_symmetric(c, &mut self.work);
        for (m, k) in self.mu_c.iter_mut().zip(&self.work) {
            *m += self.eps2 * k;
        }
        self.mass_factor.solve_in_place(&mut self.mu_c);
    }

    /// The flow alone for the phase field c at time t (Stokes, GMRES with its own
    /// factorization), with the force from μ(c), not a step's μ; the flow in use becomes
    /// its solution. Used by the verification, whose velocity does not depend on μ.
    pub fn solve(&mut self, t: f64, c: &[f64]) -> SolveStats {
        let dt = t - self.t_flow;
        let inertia = self.params.inertia && self.solved && dt > 0.0;
        self.project_mu(c);
        self.assemble(c, inertia.then_some(dt), true, FlowMatrix::Stokes);
        let extrapolate = if self.lag_prev > 0.0 && dt > 0.0 {
            (dt / self.lag_prev).min(4.0)
        } else {
            0.0
        };
        let stats = self
            .stokes
            .solve_iterative(self.rtol, self.refactor_after, extrapolate);
        if !stats.converged {
            self.diagnostics.relative_residual = stats.relative_residual;
            return stats;
        }
        let n = self.stokes.space.n_dofs();
        self.candidate[..n].copy_from_slice(self.stokes.solution());
        self.commit(t, c);
        self.diagnostics.relative_residual = stats.relative_residual;
        stats
    }

    /// The initial flow: u⁰ for c⁰ with the force from μ(c⁰), solved with the coupled
    /// system at τ = 0 (block diagonal: the flow alone), whose factorization then serves
    /// the first steps. The flow in use becomes u⁰.
    pub fn solve_initial(&mut self, model: &mut ChModel, c0: &[f64]) -> SolveStats {
        self.project_mu(c0);
        self.coupled_system(model);
        self.assemble(c0, None, true, FlowMatrix::Coupled);
        let (rtol, refactor_after) = (self.krylov_rtol, self.refactor_after);
        let system = self.coupled.as_mut().expect("made above");
        let (ch, mumu) = model.prepared_parts();
        let stats = system.solve_flow_alone(
            ch,
            &self.stokes,
            c0,
            mumu,
            &mut self.candidate,
            rtol,
            refactor_after,
        );
        if stats.converged {
            self.commit(0.0, c0);
        }
        self.diagnostics.relative_residual = stats.relative_residual;
        stats
    }

    /// The coupled step (`model::coupled`) of the Cahn–Hilliard step prepared in `model`
    /// with implicit transport, from `t` with length `tau`: (c, μ) stay in the model's
    /// system for `ChModel::finish`, the flow is kept as the candidate that
    /// [`Self::commit`] makes the flow in use once the step is accepted.
    pub fn coupled_step(&mut self, model: &mut ChModel, t: f64, tau: f64) -> SolveStats {
        let dt = t + tau - self.t_flow;
        let inertia = self.params.inertia && self.solved && dt > 0.0;
        let c_star = model.prepared_parts().0.c_star.clone();
        self.coupled_system(model);
        self.assemble(&c_star, inertia.then_some(dt), false, FlowMatrix::Coupled);
        // Guess: the flow in use, extrapolated when the last two solves were steps apart.
        let extrapolate = if self.lag_prev > 0.0 {
            (dt / self.lag_prev).min(4.0)
        } else {
            0.0
        };
        for ((g, x), p) in self
            .candidate
            .iter_mut()
            .zip(&self.solution)
            .zip(&self.solution_prev)
        {
            *g = x + extrapolate * (x - p);
        }
        let (rtol, refactor_after, korteweg) =
            (self.rtol, self.refactor_after, self.params.korteweg);
        self.coupled_system(model);
        let system = self.coupled.as_mut().expect("made above");
        let (fe, quad_tet) = (self.fe, &self.quad_tet);
        let c_q = |q: usize| {
            let d = fe.assembler.tet_dofs(quad_tet[q] as usize);
            local::interpolate(&fe.cut, &d, q, &c_star)
        };
        let (ch, mumu) = model.prepared_parts();
        let stats = system.step(
            ch,
            &self.stokes,
            &c_q,
            korteweg,
            &mut self.candidate,
            rtol,
            refactor_after,
            inertia.then_some(dt),
            mumu,
        );
        self.diagnostics.relative_residual = stats.relative_residual;
        stats
    }

    /// The candidate velocity of the last coupled step at the surface quadrature points
    /// (for the Cahn–Hilliard polish of that step, `ChModel::polish`).
    pub fn candidate_at_quadrature(&mut self) -> &[Vector3<f64>] {
        let fe = self.fe;
        let cut = &fe.cut;
        let space = &self.stokes.space;
        let vel = &self.candidate[..self.stokes.n_velocity()];
        let quad_tet = &self.quad_tet;
        self.work_quad
            .par_iter_mut()
            .enumerate()
            .for_each(|(q, u)| {
                let tet = quad_tet[q] as usize;
                let d = space.tet_dofs(tet);
                *u = evaluate_vector(&d, &cut.quad.lambda[q], &cut.grad[tet], vel).0;
            });
        &self.work_quad
    }

    /// Makes the last solved flow the flow in use, at time t with phase field c (the
    /// accepted step's end): the lagging policy's memory, the velocity at the quadrature
    /// points and the diagnostics follow it.
    pub fn commit(&mut self, t: f64, c: &[f64]) {
        let dt = t - self.t_flow;
        std::mem::swap(&mut self.solution_prev, &mut self.solution);
        self.solution.copy_from_slice(&self.candidate);
        self.lag_prev = if self.solved { dt } else { 0.0 };
        self.c_flow.copy_from_slice(c);
        let change = self.evaluate(c);
        self.velocity_rate = if self.solved && dt > 0.0 {
            change / dt
        } else {
            0.0
        };
        self.t_flow = t;
        self.solved = true;
    }

    /// Assembles the Stokes system with ν(c) and, with inertia (time `inertia_dt` since
    /// the previous solve), the mass ρ/dt and the old velocity's terms; `korteweg` adds
    /// the force −Σ'c P∇μ with the μ of [`Self::project_mu`] (the coupled step leaves it
    /// out: its force is the implicit coupling).
    fn assemble(&mut self, c: &[f64], inertia_dt: Option<f64>, korteweg: bool, into: FlowMatrix) {
        let mu = &self.mu_c;
        let fe = self.fe;
        let cut = &fe.cut;
        let asm = &fe.assembler;
        let p = self.params;
        let (u_old, conv) = (&self.u_quad, &self.convection_quad);
        let quad_tet = &self.quad_tet;
        (&mut self.nu_q, (&mut self.mass_q, &mut self.force_q))
            .into_par_iter()
            .enumerate()
            .for_each(|(q, (nu, (m, f)))| {
                let tet = quad_tet[q] as usize;
                let d = asm.tet_dofs(tet);
                let cq = local::interpolate(cut, &d, q, c);
                *nu = p.viscosity(cq);
                *f = if korteweg {
                    -p.korteweg * cq * local::surface_gradient(cut, &d, tet, mu)
                } else {
                    Vector3::zeros()
                };
                *m = 0.0;
                if let Some(dt) = inertia_dt {
                    let rho = p.density(cq);
                    *m = rho / dt;
                    *f += rho / dt * u_old[q] - rho * conv[q];
                }
            });
        let (nu_q, mass_q, force_q) = (&self.nu_q, &self.mass_q, &self.force_q);
        let coupled = match into {
            FlowMatrix::Coupled => Some(self.coupled.as_mut().expect("coupled system made first")),
            FlowMatrix::Stokes => None,
        };
        if inertia_dt.is_some() {
            self.stokes
                .assemble(|q| nu_q[q], |q| mass_q[q], |q| force_q[q], |_| 0.0);
            if let Some(system) = coupled {
                system.copy_stokes(&self.stokes);
            }
        } else {
            // ν is the P1 interpolant of ν(c_i) at the vertices (c clipped to [0, 1]
            // there), so every tet takes the cached-moment path. It differs from ν(c_h)
            // only on tets where c_h crosses 0 or 1, by O(h²). Rejected: ν(c_h) by
            // quadrature on those tets, which in the late phase, with c a little below 0
            // or above 1 in the bulk, was most of them and doubled the assembly time.
            let nodal = |t: usize| Some(asm.tet_dofs(t).map(|i| p.viscosity(c[i as usize])));
            let load = korteweg.then_some((|q: usize| force_q[q], |_: usize| 0.0));
            // Into the coupled system, the Stokes matrix and element maps are freed
            // (made again only by an element assembly, with inertia, or a Stokes solve's).
            let into_coupled = coupled.is_some();
            let target = coupled.map(CoupledSystem::stokes_target);
            self.stokes
                .assemble_nodal_into(target, nodal, |q| nu_q[q], load);
            // Without inertia the Stokes block is never copied, so its map can go.
            if into_coupled && !p.inertia {
                self.coupled
                    .as_mut()
                    .expect("made first")
                    .release_stokes_map();
            }
        }
    }

    /// u and (∇u)u at the quadrature points from the latest solution, and diagnostics;
    /// returns max_q |u_new − u_old|.
    fn evaluate(&mut self, c: &[f64]) -> f64 {
        let fe = self.fe;
        let cut = &fe.cut;
        let asm = &fe.assembler;
        let space = &self.stokes.space;
        let vel = &self.solution[..self.stokes.n_velocity()];
        let p = self.params;
        let quad_tet = &self.quad_tet;
        let points: Vec<PointDiagnostics> = (&mut self.u_quad, &mut self.convection_quad)
            .into_par_iter()
            .enumerate()
            .map(|(q, (u, conv))| {
                let tet = quad_tet[q] as usize;
                let d = space.tet_dofs(tet);
                let (val, gu) = evaluate_vector(&d, &cut.quad.lambda[q], &cut.grad[tet], vel);
                let n = cut.quad.normal[q];
                let proj = tangential_projector(&n);
                let surface_grad = gu * proj;
                let change = (val - *u).norm();
                *u = val;
                *conv = proj * (surface_grad * val);
                let w = cut.quad.weight[q];
                let cq = local::interpolate(cut, &asm.tet_dofs(tet), q, c);
                let div = (proj * surface_grad).trace();
                PointDiagnostics {
                    speed: val.norm(),
                    kinetic_energy: 0.5 * w * p.density(cq) * val.norm_squared(),
                    normal_squared: w * n.dot(&val).powi(2),
                    divergence_squared: w * div * div,
                    gradient_squared: w * (proj * surface_grad).norm_squared(),
                    change,
                }
            })
            .collect();
        let sum =
            |f: fn(&PointDiagnostics) -> f64| deterministic_sum(points.len(), |q| f(&points[q]));
        self.diagnostics = FlowDiagnostics {
            max_speed: points.iter().fold(0.0, |m, v| m.max(v.speed)),
            kinetic_energy: sum(|v| v.kinetic_energy),
            normal_l2: sum(|v| v.normal_squared).sqrt(),
            divergence_l2: sum(|v| v.divergence_squared).sqrt(),
            gradient_l2: sum(|v| v.gradient_squared).sqrt(),
            rotation_moments: self.stokes.rotation_moments_of(vel),
            relative_residual: self.diagnostics.relative_residual,
        };
        points.iter().fold(0.0, |m, v| m.max(v.change))
    }

    /// The velocity at the cut points of Γ_h (VTK snapshots), evaluated in the tet of
    /// a facet that uses the point.
    pub fn velocity_at_cut_points(&self) -> Vec<Vector3<f64>> {
        let fe = self.fe;
        let cut = &fe.cut;
        let vel = &self.solution[..self.stokes.n_velocity()];
        let mut out = vec![Vector3::zeros(); cut.points.len()];
        let mut done = vec![false; cut.points.len()];
        for facet in &cut.facets {
            let tet = facet.tet as usize;
            let verts = fe.mesh.tets[tet];
            let d = self.stokes.space.tet_dofs(tet);
            for &i in &facet.points {
                let i = i as usize;
                if done[i] {
                    continue;
                }
                let pt = &cut.points[i];
                let mut lam = [0.0; 4];
                for (k, &v) in verts.iter().enumerate() {
                    if v == pt.a {
                        lam[k] += 1.0 - pt.t;
                    }
                    if v == pt.b {
                        lam[k] += pt.t;
                    }
                }
                out[i] = evaluate_vector(&d, &lam, &cut.grad[tet], vel).0;
                done[i] = true;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Derived, Model, RunConfig};
    use crate::levelset::Sphere;

    /// The step-length bound alone: with c unchanged and no velocity history, only a
    /// step of at least `flow_lag_step_limit`·τ_B asks for a new solve.
    #[test]
    fn steps_longer_than_the_coupling_time_re_solve_the_flow() {
        let cfg = RunConfig {
            model: Model::Nsch,
            level: 2,
            ..RunConfig::default()
        };
        let scaled = cfg.scaled();
        let fe = SurfaceP1::new(cfg.level, Sphere::unit());
        let c: Vec<f64> = (0..fe.n_dofs())
            .map(|i| ((i * 7919) % 13) as f64 / 12.0)
            .collect();
        let params = FlowParams::from_scaled(&scaled, false);
        let mut flow = Flow::new(&fe, params, &cfg.discretization, scaled.eps);
        flow.solve(0.0, &c);
        assert!(flow.diagnostics.max_speed > 0.0);
        let tau_b = coupling_time(&params, fe.h(), scaled.eps);
        // ν_ld h²/(Σ'ε̂²) with the published 1:1:15 numbers.
        let expected =
            scaled.viscosity_ld * fe.h().powi(2) / (scaled.korteweg * scaled.eps.powi(2));
        assert!(
            (tau_b / expected - 1.0).abs() < 1e-12,
            "{tau_b} vs {expected}"
        );
        let limit = cfg.discretization.flow_lag_step_limit * tau_b;
        assert!(!flow.needs_update(0.5 * limit, 0.5 * limit, &c));
        assert!(!flow.needs_update(3.0 * limit, 0.99 * limit, &c));
        assert!(flow.needs_update(limit, limit, &c));
        let only_the_limit = SolveCause {
            step_limit: true,
            ..SolveCause::default()
        };
        assert_eq!(flow.solve_cause(limit, limit, &c), only_the_limit);
        // A changed c asks too, and both are reported.
        let moved: Vec<f64> = c.iter().map(|x| 1.0 - x).collect();
        let both = SolveCause {
            change: true,
            ..only_the_limit
        };
        assert_eq!(flow.solve_cause(limit, limit, &moved), both);
        assert!(!flow.solve_cause(0.0, 0.5 * limit, &moved).step_limit);
    }

    /// μ(c) of the force is projected with the flow's potential: the default is the
    /// symmetric well, and a biased one changes μ by the projection of the change in f0',
    /// whose integral (M_s's row sums are those of M) is ∫ (f0'_a − f0'_½)(c).
    #[test]
    fn the_projected_chemical_potential_uses_the_flows_potential() {
        let cfg = RunConfig {
            model: Model::Nsch,
            level: 2,
            ..RunConfig::default()
        };
        let scaled = cfg.scaled();
        let fe = SurfaceP1::new(cfg.level, Sphere::unit());
        let c: Vec<f64> = (0..fe.n_dofs())
            .map(|i| ((i * 7919) % 13) as f64 / 12.0 - 0.05)
            .collect();
        let params = FlowParams::from_scaled(&scaled, false);
        let new = || Flow::new(&fe, params, &cfg.discretization, scaled.eps);
        let (mut default, mut symmetric) = (new(), new().with_potential(Potential::SYMMETRIC));
        let biased = Potential::new(0.125);
        let mut flow = new().with_potential(biased);
        for f in [&mut default, &mut symmetric, &mut flow] {
            f.project_mu(&c);
        }
        assert_eq!(default.mu_c, symmetric.mu_c);
        let change: Vec<f64> = flow
            .mu_c
            .iter()
            .zip(&default.mu_c)
            .map(|(b, s)| b - s)
            .collect();
        let asm = &fe.assembler;
        let expected = asm.integrate(|t| {
            let d = asm.tet_dofs(t);
            fe.cut
                .quad
                .range(t)
                .map(|q| {
                    let cq = local::interpolate(&fe.cut, &d, q, &c);
                    fe.cut.quad.weight[q]
                        * (biased.f0_prime(cq) - Potential::SYMMETRIC.f0_prime(cq))
                })
                .sum()
        });
        let got = fe.integral(&change);
        assert!(expected.abs() > 1e-3, "{expected}");
        assert!(
            (got - expected).abs() < 1e-10 * expected.abs(),
            "{got} vs {expected}"
        );
    }
}
