//! Every numerical constant of the discretization in one documented struct
//! (docs/numerics.md, sections “Quadrature and stabilization” to “Preconditioning and solves”), the `discretization` key of a run configuration. The solver
//! reads these values; the measurements behind the defaults are in docs/numerics.md.

use serde::{Deserialize, Serialize};

/// Which fill-reducing ordering a factorization uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Ordering {
    /// Approximate minimum degree (faer).
    Amd,
    /// METIS multilevel nested dissection.
    NestedDissection,
}

/// Precision of a preconditioner's factor. `Single` factors and solves in f32: the
/// triangular solves stream the whole factor from memory, so fewer bytes is less time,
/// the factor takes a third of the memory of an f64 factor with an f32 copy, and the
/// supernodal updates run at twice the SIMD width; the outer Krylov method restores full
/// accuracy. (Rejected: factoring in f64 and keeping an f32 copy for the solves, which
/// holds both; docs/numerics.md, “Preconditioning and solves”.)
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// The factor computed and applied in f32.
    Single,
    Double,
}

/// Numerical constants. Defaults and their sources:
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Discretization {
    /// Normal-gradient stabilization of the P1 fields c, μ: weight ρ = `stab_p1`·h on
    /// ∫_band (n·∇u)(n·∇v). Theory allows ρ ∈ [h, h⁻¹] (Grande, Lehrenfeld, Reusken 2018);
    /// ~h keeps the stabilized mass within O(h²) of the surface mass.
    pub stab_p1: f64,
    /// Linear stabilization β of the Cahn–Hilliard step, μ = f0'(c*) + β(c − c*) − ε²Δc.
    /// Energy stability needs β ≥ ¼ max|f0''| = ¼·max(a, 1 − a), a the `potential_root`
    /// (1/8 for the default a = ½; `config::min_stabilization`, docs/numerics.md,
    /// “Cahn-Hilliard step”); 1 is the spec value, above max|f0''| itself for every
    /// accepted a.
    pub beta: f64,
    /// Relative residual to which Krylov solves are converged.
    pub krylov_rtol: f64,
    /// Krylov iterations after which the stale preconditioner is refactorized.
    pub krylov_refactor_after: usize,
    /// Fill-reducing ordering of the factorizations (nested dissection: less fill on
    /// band matrices than AMD; docs/numerics.md, “Preconditioning and solves”).
    pub ordering: Ordering,
    /// Precision of the preconditioner factorizations (single: factored and applied in
    /// f32; GMRES keeps the solution in double precision).
    pub preconditioner: Precision,
    /// Tangential penalty τ = c_τ h⁻² of the surface Stokes problem (results flat in
    /// c_τ from ~100 on; docs/verification.md).
    pub stokes_c_tau: f64,
    /// The flow is re-solved when c has changed by more than this since the last
    /// Stokes solve, ‖c − c_flow‖/‖c‖ in the Γ_h mass norm (0: every step), ...
    pub flow_update_tol: f64,
    /// ... or when the stale velocity has carried c further than this many times
    /// tol·ε̂ from where the current one would have (estimated from how fast u changed
    /// between the last two solves; tol the time-step tolerance). A stale velocity
    /// changes c only through transport, by about that displacement times |∇c| ~ 1/ε̂,
    /// so the bound keeps that error at the order of the step's (docs/numerics.md,
    /// “Lagging the flow”).
    pub flow_displacement_tol: f64,
    /// ... and after every step of at least this multiple of the coupling time
    /// τ_B = ν h²/(Σ'ε̂²), ν the smaller viscosity: a velocity held over such steps
    /// oscillates.
    pub flow_lag_step_limit: f64,
    /// Multiple A of the semi-implicit flow coupling γ = A·Σ'/(4ν_min) in the
    /// Cahn–Hilliard step: A ≥ 1 bounds the flow's transport operator, which makes the
    /// lagged-velocity step energy-stable at any Δt; 0 is the plain explicit coupling,
    /// stable only for steps ≲ 8 τ_B. Steps below 4 τ_B, where that coupling is stable
    /// alone, get it scaled by τ/(4 τ_B) (docs/numerics.md, “Flow coupling
    /// stabilization”).
    pub flow_stabilization: f64,
    /// Relative residual of the Stokes GMRES solves: two orders below the velocity
    /// change the lagging above tolerates. (Rejected: 1e-6, the same steps and energies
    /// for more iterations; docs/numerics.md, “Lagging the flow”.)
    pub stokes_rtol: f64,
    /// A Stokes solve needing more GMRES iterations than this renews the factorization
    /// before the next solve. Between such solves the factor is renewed once the
    /// iterations it cost beyond a fresh factor's pay for one factorization (priced from
    /// its flops). 10 keeps the solves that exceed the count rare at level 5, where a
    /// factorization is expensive. Rejected: 20 (slower at level 4) and 6 (about four
    /// times as many renewals at level 5); docs/numerics.md, “Stokes factor renewal”.
    pub stokes_refactor_after: usize,
}

impl Default for Discretization {
    fn default() -> Self {
        Self {
            stab_p1: 1.0,
            beta: 1.0,
            krylov_rtol: 1e-8,
            krylov_refactor_after: 8,
            ordering: Ordering::NestedDissection,
            preconditioner: Precision::Single,
            stokes_c_tau: 100.0,
            flow_update_tol: 0.1,
            flow_displacement_tol: 30.0,
            flow_lag_step_limit: 0.5,
            flow_stabilization: 1.0,
            stokes_rtol: 1e-4,
            stokes_refactor_after: 10,
        }
    }
}
