//! What `run.json` records besides the time series: the configuration as resolved, the
//! mesh sizes, the work of every solver and where the time went.

use super::SOLVER_VERSION;
use super::simulation::Simulation;
use crate::config::RunConfig;
use crate::model::ch::{LinearStats, Timers};
use crate::model::constitutive::Potential;
use crate::model::coupled::CoupledCounters;
use crate::model::flow::FlowParams;
use crate::model::stokes::StokesCounters;
use crate::progress::CoupledBy;
use crate::units::Scaled;
use raftsweep_contract::Dimensionless;
use serde::Serialize;

/// Mesh sizes of a run.
#[derive(Clone, Debug, Serialize)]
pub struct MeshInfo {
    pub level: u32,
    pub h: f64,
    pub dofs: usize,
    pub active_tets: usize,
    pub facets: usize,
    pub surface_area: f64,
    pub block_nnz: usize,
    pub factor_nnz: usize,
    /// P2 velocity (3 per node) and P1 pressure unknowns, and the nonzeros of the
    /// factor that solves the flow (`nsch` only: the coupled system's).
    pub velocity_dofs: usize,
    pub pressure_dofs: usize,
    pub stokes_factor_nnz: usize,
}

/// What the flow solver did over a run (`nsch`).
#[derive(Clone, Debug, Serialize)]
pub struct FlowSummary {
    pub params: FlowParams,
    /// Assemblies of the Stokes matrix (and solves of the flow alone: the initial one).
    pub stokes: StokesCounters,
    /// The coupled steps' solves, GMRES iterations, factorizations and times.
    pub coupled: CoupledCounters,
    /// The price of a factorization of the flow's system in GMRES iterations that renews
    /// the factor.
    pub renewal_price: f64,
    /// The coupling time τ_B = ν_min h²/(Σ'ε̂²) in s: steps of at least
    /// `flow_lag_step_limit`·τ_B solve the flow with the step.
    pub coupling_time_s: f64,
    /// The coupled steps by the lagging rules that asked them to solve the flow.
    pub coupled_by: CoupledBy,
    /// Largest |∫u·(e_i × n)| after any solve (the rotation constraint; ~round-off).
    pub max_rotation_moment: f64,
    /// Largest GMRES relative residual of a flow solve.
    pub max_relative_residual: f64,
    /// Largest ‖u·n‖ and ‖div_Γ u‖ over the solves.
    pub max_normal_velocity_l2: f64,
    pub max_divergence_l2: f64,
}

/// What `run.json` records besides the configuration.
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    pub solver_version: &'static str,
    /// The configuration as run, a named line-tension convention given as its scale.
    pub config: RunConfig,
    pub scaled: Scaled,
    /// The bulk potential solved with, `{"root": a}` of f0' = c(c − 1)(c − a): the
    /// configuration's `potential_root`, recorded here also at the default ½, which
    /// `config` leaves out (so that a configuration keeps the identity it had before the
    /// key existed).
    pub potential: Potential,
    /// Whether the flow can matter: Pe, viscosity ratio, Cahn number, ε/h.
    pub dimensionless: Dimensionless,
    pub mesh: MeshInfo,
    /// Active P1 nodes (unknowns per field).
    pub dofs: usize,
    pub initial_draws: usize,
    pub steps: u64,
    pub rejected_steps: u64,
    /// Attempts whose solve failed and were redone at a quarter of the step (counted in
    /// `rejected_steps` too).
    pub failed_steps: u64,
    /// Attempts redone because they raised E_CH (counted in `rejected_steps` too).
    pub energy_rejected_steps: u64,
    /// Accepted steps that solved the flow with the step (`nsch`).
    pub coupled_steps: u64,
    pub outputs: usize,
    pub setup_s: f64,
    pub wall_s: f64,
    pub timers: Timers,
    pub linear: LinearStats,
    /// The flow solver's work and checks (absent for `ch`).
    pub flow: Option<FlowSummary>,
    pub threads: usize,
    pub final_t_s: f64,
    /// |a(t_final) − a(0)| of the discrete area fraction.
    pub area_fraction_drift: f64,
    pub dt_min_used_s: f64,
    pub dt_max_used_s: f64,
}

impl Simulation<'_> {
    /// What `run.json` records besides the time series.
    pub(super) fn summary(self) -> RunSummary {
        let (fe, config) = (self.fe, self.config);
        let mut timers = self.model.timers();
        timers.observe_s = self.observe_s;
        let (block_nnz, factor_nnz) = self.model.sizes();
        let flow = self.flow.as_ref();
        let (velocity_dofs, pressure_dofs) = flow.map_or((0, 0), |f| f.n_dofs());
        let p = &self.progress;
        let checks = p.flow_checks;
        let flow_summary = flow.map(|f| FlowSummary {
            params: f.params,
            stokes: f.counters(),
            coupled: f.coupled_counters(),
            renewal_price: f.renewal_price(),
            coupling_time_s: crate::model::flow::coupling_time(&f.params, fe.h(), self.scaled.eps),
            coupled_by: p.steps.coupled_by,
            max_rotation_moment: checks.rotation_moment,
            max_relative_residual: checks.relative_residual,
            max_normal_velocity_l2: checks.normal_velocity_l2,
            max_divergence_l2: checks.divergence_l2,
        });
        let final_area_fraction = self.observables.area_fraction(fe, &p.state.c);
        RunSummary {
            solver_version: SOLVER_VERSION,
            config: config.normalized(),
            scaled: self.scaled,
            potential: self.model.potential(),
            dimensionless: Dimensionless::of(config),
            mesh: MeshInfo {
                level: config.level,
                h: fe.h(),
                dofs: fe.n_dofs(),
                active_tets: fe.mesh.n_tets(),
                facets: fe.cut.facets.len(),
                surface_area: fe.cut.surface_area(),
                block_nnz,
                factor_nnz,
                velocity_dofs,
                pressure_dofs,
                stokes_factor_nnz: flow.map_or(0, |f| f.factor_nnz()),
            },
            dofs: fe.n_dofs(),
            initial_draws: p.initial_draws,
            steps: p.steps.accepted,
            rejected_steps: p.steps.rejected,
            failed_steps: p.steps.failed,
            energy_rejected_steps: p.steps.energy_rejected,
            coupled_steps: p.steps.coupled,
            outputs: p.outputs_written,
            setup_s: self.setup_s,
            wall_s: self.start.elapsed().as_secs_f64(),
            timers,
            linear: self.model.linear(),
            flow: flow_summary,
            threads: rayon::current_num_threads(),
            final_t_s: p.state.t,
            area_fraction_drift: (final_area_fraction - p.initial_area_fraction).abs(),
            dt_min_used_s: p.steps.dt_min,
            dt_max_used_s: p.steps.dt_max,
        }
    }
}
