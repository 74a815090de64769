//! Running a configured job: setup, the adaptive time loop of solver.md §4 with
//! outputs on a fixed grid, and the summary that goes into `run.json`.
//!
//! A `Simulation` holds one run: `new` sets it up, `step` makes one attempt, `observe`
//! samples at an output time, `summary` closes it; [`run`] is the loop over those. The
//! loop reports through [`RunObserver`], so the CLI writes files and a progress bar,
//! and a service worker can stream samples and cancel between steps.

use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::config::{Derived, FieldError, InitialCondition, Model, RunConfig};
use crate::cut::CutMesh;
use crate::discretization::SurfaceP1;
use crate::levelset::Sphere;
use crate::linalg::SolveStats;
use crate::model::ch::{
    ChModel, ChParams, ChState, ErrorEstimate, LinearStats, SolveFailed, Timers,
};
use crate::model::flow::{Flow, FlowDiagnostics, FlowParams};
use crate::model::stokes::StokesCounters;
use crate::observables::{Observer, Sample};
use crate::timestep::{Controller, Decision, OutputSchedule};
use crate::units::Scaled;
use raftsweep_contract::Dimensionless;
use serde::Serialize;
use std::ops::ControlFlow;
use std::time::Instant;

/// Receives what a run produces.
pub trait RunObserver: Send {
    /// One row of the time series, at each output time.
    fn sample(&mut self, sample: &Sample) -> anyhow::Result<()>;
    /// A snapshot of c and μ (nodal P1) and the velocity (at the cut points of Γ_h,
    /// in µm/s; empty for `ch`) at a requested time.
    fn snapshot(
        &mut self,
        _t_s: f64,
        _cut: &CutMesh,
        _c: &[f64],
        _mu: &[f64],
        _velocity_um_s: &[nalgebra::Vector3<f64>],
    ) -> anyhow::Result<()> {
        Ok(())
    }
    /// Called after every accepted step; `Break` stops the run (cooperative cancel).
    fn progress(&mut self, _t_s: f64, _dt_s: f64, _steps: u64) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
    /// Asked between time steps: whether to take a [`Checkpoint`] now.
    fn checkpoint_due(&mut self, _t_s: f64) -> bool {
        false
    }
    /// Whether a run stopped by `progress` hands over a checkpoint before it returns
    /// `Cancelled` (a worker giving a run back keeps its progress).
    fn checkpoint_on_stop(&self) -> bool {
        false
    }
    /// Receives a checkpoint; every sample before it has been passed to `sample`.
    fn checkpoint(&mut self, _checkpoint: Checkpoint) -> anyhow::Result<()> {
        Ok(())
    }
}

/// Collects samples in memory (tests, benchmarks).
#[derive(Default)]
pub struct Collect {
    pub samples: Vec<Sample>,
}

impl RunObserver for Collect {
    fn sample(&mut self, sample: &Sample) -> anyhow::Result<()> {
        self.samples.push(sample.clone());
        Ok(())
    }
}

/// Why a run stopped early.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("invalid configuration: {}", .0.iter().map(|e| e.to_string()).collect::<Vec<_>>().join("; "))]
    Config(Vec<FieldError>),
    #[error(transparent)]
    InitialCondition(#[from] crate::ic::IcError),
    #[error("solver diverged at t = {t_s} s: {reason}")]
    Diverged { t_s: f64, reason: String },
    #[error("cancelled at t = {t_s} s")]
    Cancelled { t_s: f64 },
    /// The attempt ran longer than `max_wall_s`: stopped so a run that cannot finish does
    /// not hold a worker forever while its heartbeats keep it alive.
    #[error(
        "wall-clock limit reached at t = {t_s} s: {wall_s:.0} s of wall time, max_wall_s = {limit_s} s"
    )]
    WallLimit { t_s: f64, wall_s: f64, limit_s: f64 },
    #[error("output failed: {0:#}")]
    Output(anyhow::Error),
    #[error("cannot resume: {0}")]
    Checkpoint(#[from] CheckpointError),
}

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
    /// Stokes factor (`nsch` only).
    pub velocity_dofs: usize,
    pub pressure_dofs: usize,
    pub stokes_factor_nnz: usize,
}

/// What the flow solver did over a run (`nsch`).
#[derive(Clone, Debug, Serialize)]
pub struct FlowSummary {
    pub params: FlowParams,
    pub stokes: StokesCounters,
    /// The price of a Stokes factorization in GMRES iterations that renews the factor.
    pub stokes_renewal_price: f64,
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
    pub config: RunConfig,
    pub scaled: Scaled,
    /// Whether the flow can matter: Pe, viscosity ratio, Cahn number, ε/h.
    pub dimensionless: Dimensionless,
    pub mesh: MeshInfo,
    /// Active P1 nodes (unknowns per field).
    pub dofs: usize,
    pub initial_draws: usize,
    pub steps: u64,
    pub rejected_steps: u64,
    /// Attempts whose Cahn–Hilliard solve failed and were redone at a quarter of the
    /// step (counted in `rejected_steps` too).
    pub failed_steps: u64,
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

pub const SOLVER_VERSION: &str = env!("CARGO_PKG_VERSION");

/// Runs `config` to completion (or cancellation) on the current rayon pool, or on a
/// pool of `config.threads` threads when set.
pub fn run(config: &RunConfig, observer: &mut dyn RunObserver) -> Result<RunSummary, RunError> {
    resume(config, None, observer)
}

/// As [`run`], continuing from `from` when given: the observer then receives the
/// samples after the checkpoint's, and the series equals the uninterrupted run's.
pub fn resume(
    config: &RunConfig,
    from: Option<Checkpoint>,
    observer: &mut dyn RunObserver,
) -> Result<RunSummary, RunError> {
    config.validate().map_err(RunError::Config)?;
    if let Some(cp) = &from {
        cp.check_run(config)?;
    }
    match config.threads {
        Some(n) => {
            // More threads than cores only oversubscribes; the output is the same.
            let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n.min(cores))
                .build()
                .map_err(|e| RunError::Output(anyhow::anyhow!("thread pool: {e}")))?;
            pool.install(|| run_on_pool(config, from, observer))
        }
        None => run_on_pool(config, from, observer),
    }
}

/// The time loop of solver.md §4: step onto every output and snapshot time, observe
/// there, summarize at the end. Between steps the observer may ask for a checkpoint.
fn run_on_pool(
    config: &RunConfig,
    from: Option<Checkpoint>,
    observer: &mut dyn RunObserver,
) -> Result<RunSummary, RunError> {
    let start = Instant::now();
    let fe = SurfaceP1::new(config.level, Sphere::unit());
    let mut sim = Simulation::new(config, &fe, start, from)?;
    let stops = sim.stop_times();
    while let Some(&stop) = stops.get(sim.next_stop) {
        while sim.state.t < stop {
            match sim.step(stop, observer) {
                Err(e @ RunError::Cancelled { .. }) => {
                    if observer.checkpoint_on_stop() {
                        observer
                            .checkpoint(sim.checkpoint())
                            .map_err(RunError::Output)?;
                    }
                    return Err(e);
                }
                other => other?,
            }
            sim.offer_checkpoint(observer)?;
        }
        sim.observe(stop, observer)?;
        sim.next_stop += 1;
        sim.offer_checkpoint(observer)?;
    }
    Ok(sim.summary())
}

/// One run in progress: the Cahn–Hilliard stepper and the flow (`nsch`) on one space,
/// the state, the step control and what the summary records.
struct Simulation<'a> {
    config: &'a RunConfig,
    scaled: Scaled,
    fe: &'a SurfaceP1,
    model: ChModel<'a>,
    flow: Option<Flow<'a>>,
    observables: Observer,
    state: ChState,
    controller: Controller,
    /// The output grid (samples) and the snapshot times, in seconds.
    output_times: Vec<f64>,
    snapshot_times: Vec<f64>,
    /// Δt of the next attempt.
    dt: f64,
    steps: StepCounts,
    flow_checks: FlowChecks,
    start: Instant,
    setup_s: f64,
    observe_s: f64,
    initial_draws: usize,
    initial_area_fraction: f64,
    outputs_written: usize,
    /// Index into `stop_times()` of the next stop not yet observed.
    next_stop: usize,
}

/// How a flow solve after a step ended.
enum FlowOutcome {
    Converged,
    /// GMRES stopped above its tolerance even with a fresh factorization (the relative
    /// residual reached).
    NotConverged(f64),
}

/// Accepted, rejected and failed steps, and the step sizes taken.
#[derive(Clone, Copy, Debug, Serialize, serde::Deserialize)]
pub(crate) struct StepCounts {
    pub(crate) accepted: u64,
    rejected: u64,
    failed: u64,
    last_dt: f64,
    dt_min: f64,
    dt_max: f64,
}

impl StepCounts {
    fn new() -> Self {
        Self {
            accepted: 0,
            rejected: 0,
            failed: 0,
            last_dt: 0.0,
            dt_min: f64::INFINITY,
            dt_max: 0.0,
        }
    }

    fn record_accepted(&mut self, tau: f64) {
        self.accepted += 1;
        self.last_dt = tau;
        self.dt_min = self.dt_min.min(tau);
        self.dt_max = self.dt_max.max(tau);
    }
}

/// The largest value of each flow check over the solves of a run.
#[derive(Clone, Copy, Debug, Default, Serialize, serde::Deserialize)]
pub(crate) struct FlowChecks {
    rotation_moment: f64,
    relative_residual: f64,
    normal_velocity_l2: f64,
    divergence_l2: f64,
}

impl FlowChecks {
    fn record(&mut self, d: &FlowDiagnostics, stats: &SolveStats) {
        let rotation = d
            .rotation_moments
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        self.rotation_moment = self.rotation_moment.max(rotation);
        self.relative_residual = self.relative_residual.max(stats.relative_residual);
        self.normal_velocity_l2 = self.normal_velocity_l2.max(d.normal_l2);
        self.divergence_l2 = self.divergence_l2.max(d.divergence_l2);
    }
}

/// c⁰ of the configured initial condition and the number of random draws it took.
fn initial_condition(
    config: &RunConfig,
    fe: &SurfaceP1,
    scaled: &Scaled,
) -> Result<(Vec<f64>, usize), RunError> {
    match config.initial_condition {
        InitialCondition::Random => Ok(crate::ic::random(
            fe,
            config.area_fraction,
            config.seed,
            1e-3,
        )?),
        InitialCondition::Rafts { k } => {
            let c = crate::ic::rafts(fe, k, config.area_fraction, scaled.eps).map_err(|e| {
                RunError::Config(vec![FieldError {
                    field: "initial_condition".into(),
                    reason: e.to_string(),
                }])
            })?;
            Ok((c, 0))
        }
    }
}

/// Solves the flow for the phase field of `state` and hands the velocity to the
/// Cahn–Hilliard step.
fn update_flow(
    flow: &mut Flow,
    model: &mut ChModel,
    state: &ChState,
    checks: &mut FlowChecks,
) -> SolveStats {
    let stats = flow.solve(state.t, &state.c);
    if stats.converged {
        model.set_velocity(flow.velocity_at_quadrature());
        checks.record(&flow.diagnostics, &stats);
    }
    stats
}

impl<'a> Simulation<'a> {
    /// Sets up the models on `fe`, the initial state and, for `nsch`, the initial flow
    /// u⁰: the Stokes solution for c⁰ (its force uses μ(c⁰), `model::flow`). From a
    /// checkpoint, the state and the solvers' memory are taken from it instead.
    fn new(
        config: &'a RunConfig,
        fe: &'a SurfaceP1,
        start: Instant,
        from: Option<Checkpoint>,
    ) -> Result<Self, RunError> {
        let scaled = config.scaled();
        let params = ChParams {
            eps: scaled.eps,
            diffusivity: scaled.diffusivity,
        };
        let mut model = ChModel::new(fe, params, config.discretization);
        let flow = (config.model == Model::Nsch).then(|| {
            Flow::new(
                fe,
                FlowParams::from_scaled(&scaled, config.inertia),
                &config.discretization,
                scaled.eps,
            )
        });
        if let Some(flow) = &flow {
            model.set_flow_coupling(flow.coupling());
        }
        let observables = Observer::new(fe, scaled.area_from_um2(config.min_domain_area_um2));
        let mut sim = Self {
            config,
            scaled,
            fe,
            model,
            flow,
            observables,
            state: ChState {
                t: 0.0,
                c: Vec::new(),
                mu: Vec::new(),
                previous: None,
            },
            controller: config.controller(),
            output_times: config.output_schedule().times,
            snapshot_times: config.snapshot_times_s.clone(),
            dt: config.dt_initial_s,
            steps: StepCounts::new(),
            flow_checks: FlowChecks::default(),
            start,
            setup_s: 0.0,
            observe_s: 0.0,
            initial_draws: 0,
            initial_area_fraction: 0.0,
            outputs_written: 0,
            next_stop: 0,
        };
        match from {
            None => sim.start_fresh()?,
            Some(cp) => sim.restore(cp)?,
        }
        Ok(sim)
    }

    /// c⁰ of the initial condition, μ⁰ = 0 and, for `nsch`, the flow u⁰ for c⁰.
    fn start_fresh(&mut self) -> Result<(), RunError> {
        let (c0, initial_draws) = initial_condition(self.config, self.fe, &self.scaled)?;
        self.state = self.model.initial_state(c0);
        self.initial_draws = initial_draws;
        self.initial_area_fraction = self.observables.area_fraction(self.fe, &self.state.c);
        self.setup_s = self.start.elapsed().as_secs_f64();
        if let Some(flow) = &mut self.flow {
            let stats = update_flow(flow, &mut self.model, &self.state, &mut self.flow_checks);
            if !stats.converged {
                return Err(RunError::Diverged {
                    t_s: 0.0,
                    reason: format!(
                        "the initial flow solve did not converge (relative residual {:.3e})",
                        stats.relative_residual
                    ),
                });
            }
        }
        Ok(())
    }

    /// Takes the run's state from `cp` (module `checkpoint`): the solvers refactor the
    /// matrices their preconditioners came from, the flow's velocity is evaluated from
    /// its stored solution, and the wall clock counts on from the checkpoint's.
    fn restore(&mut self, cp: Checkpoint) -> Result<(), RunError> {
        let n = self.fe.n_dofs();
        let state_fits = cp.state.c.len() == n
            && cp.state.mu.len() == n
            && cp.state.previous.as_ref().is_none_or(|(p, _)| p.len() == n);
        if !state_fits {
            return Err(CheckpointError::Mismatch(format!(
                "{} phase-field values for a mesh of {n} nodes",
                cp.state.c.len()
            ))
            .into());
        }
        if cp.flow.is_some() != self.flow.is_some() || cp.next_stop > self.stop_times().len() {
            return Err(CheckpointError::Mismatch("another model or output grid".into()).into());
        }
        let mismatch = |e: String| RunError::Checkpoint(CheckpointError::Mismatch(e));
        self.model.restore(cp.model).map_err(mismatch)?;
        if let (Some(flow), Some(stored)) = (&mut self.flow, cp.flow) {
            flow.restore(stored).map_err(mismatch)?;
            self.model.set_velocity(flow.velocity_at_quadrature());
        }
        self.state = cp.state;
        self.dt = cp.dt;
        self.steps = cp.steps;
        self.flow_checks = cp.flow_checks;
        self.initial_draws = cp.initial_draws;
        self.initial_area_fraction = cp.initial_area_fraction;
        self.outputs_written = cp.outputs_written;
        self.next_stop = cp.next_stop;
        self.setup_s = self.start.elapsed().as_secs_f64();
        let before = std::time::Duration::from_secs_f64(cp.wall_s.max(0.0));
        self.start = self.start.checked_sub(before).unwrap_or(self.start);
        tracing::info!(
            t_s = self.state.t,
            outputs = self.outputs_written,
            steps = self.steps.accepted,
            "resumed from a checkpoint"
        );
        Ok(())
    }

    /// The run as it stands between two steps.
    fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            fingerprint: crate::checkpoint::fingerprint(self.config),
            solver_version: SOLVER_VERSION.to_string(),
            next_stop: self.next_stop,
            outputs_written: self.outputs_written,
            dt: self.dt,
            steps: self.steps,
            flow_checks: self.flow_checks,
            initial_draws: self.initial_draws,
            initial_area_fraction: self.initial_area_fraction,
            wall_s: self.start.elapsed().as_secs_f64(),
            state: self.state.clone(),
            model: self.model.checkpoint(),
            flow: self.flow.as_ref().map(Flow::checkpoint),
        }
    }

    /// Hands the observer a checkpoint when it asks for one.
    fn offer_checkpoint(&mut self, observer: &mut dyn RunObserver) -> Result<(), RunError> {
        if observer.checkpoint_due(self.state.t) {
            observer
                .checkpoint(self.checkpoint())
                .map_err(RunError::Output)?;
        }
        Ok(())
    }

    /// The times the loop steps onto exactly: outputs and snapshots, in order.
    fn stop_times(&self) -> Vec<f64> {
        let mut stops: Vec<f64> = self
            .output_times
            .iter()
            .chain(&self.snapshot_times)
            .copied()
            .collect();
        stops.sort_by(f64::total_cmp);
        stops.dedup();
        stops
    }

    /// One attempt toward `stop` (solver.md §4): BDF1 and BDF2 from the same data, then
    /// accepted, or rejected and retried with the controller's Δt, or, without an error
    /// estimate, retried at a quarter of Δt.
    fn step(&mut self, stop: f64, observer: &mut dyn RunObserver) -> Result<(), RunError> {
        let (tau, lands) = OutputSchedule::clip_step(self.state.t, self.dt, stop);
        let landing = lands.then_some(stop);
        match self.model.attempt(&self.state, tau) {
            // The first step is BDF1 alone (no estimate): keep Δt₀ for the next.
            Ok(ErrorEstimate::FirstStep) => self.accept(tau, landing, tau, observer),
            Ok(ErrorEstimate::Relative(err)) if err.is_finite() => {
                match self.controller.decide(tau, err) {
                    Decision::Accept { dt_next } => self.accept(tau, landing, dt_next, observer),
                    Decision::Reject { dt_retry } => {
                        self.steps.rejected += 1;
                        tracing::debug!(t = self.state.t, tau, err, "step rejected");
                        self.dt = dt_retry;
                        Ok(())
                    }
                }
            }
            Ok(ErrorEstimate::Relative(err)) => {
                self.retry_or_diverge(tau, || format!("error estimate {err} at Δt = {tau} s"))
            }
            Err(SolveFailed) => self.retry_or_diverge(tau, || {
                format!("the Cahn–Hilliard solve did not converge at Δt = {tau} s")
            }),
        }
    }

    /// A failed attempt (no error estimate) is redone shorter, counted as a rejection;
    /// at Δt_min the run has diverged.
    fn retry_or_diverge(
        &mut self,
        tau: f64,
        reason: impl FnOnce() -> String,
    ) -> Result<(), RunError> {
        match self.controller.after_failure(tau) {
            Some(dt_retry) => {
                self.steps.rejected += 1;
                self.steps.failed += 1;
                tracing::debug!(t = self.state.t, tau, dt_retry, "step failed, retrying");
                self.dt = dt_retry;
                Ok(())
            }
            None => Err(RunError::Diverged {
                t_s: self.state.t,
                reason: reason(),
            }),
        }
    }

    /// Accepts the attempt of length `tau` (landing exactly on `landing` when given),
    /// re-solves the flow when it is due and reports progress.
    fn accept(
        &mut self,
        tau: f64,
        landing: Option<f64>,
        dt_next: f64,
        observer: &mut dyn RunObserver,
    ) -> Result<(), RunError> {
        let first = self.state.previous.is_none();
        // Whether the flow is re-solved after this step, decided on the attempt's c at
        // the step's end time. μ⁰ = 0 is not the chemical potential of c⁰: the first step
        // makes μ consistent, so its flow is solved.
        let t_end = landing.unwrap_or(self.state.t + tau);
        let flow_due = match &mut self.flow {
            Some(flow) => first || flow.needs_update(t_end, tau, self.model.attempted_c()),
            None => false,
        };
        // A flow solve may still fail the step: keep what taking it back needs (a copy
        // of the state), only when one follows.
        let before = flow_due.then(|| {
            (
                self.state.clone(),
                self.model.before_accept(),
                self.steps,
                self.dt,
            )
        });
        self.model.accept(&mut self.state, tau);
        if let Some(stop) = landing {
            self.state.t = stop;
        }
        self.steps.record_accepted(tau);
        self.dt = dt_next;
        if flow_due
            && let FlowOutcome::NotConverged(residual) = self.solve_flow(tau)?
            && let Some((state, model, steps, dt)) = before
        {
            // Taken back and redone shorter, like a failed Cahn–Hilliard solve.
            self.state = state;
            self.model.take_back(model);
            self.steps = steps;
            self.dt = dt;
            return self.retry_or_diverge(tau, || {
                format!(
                    "the flow solve did not converge after Δt = {tau} s (relative residual {residual:.3e})"
                )
            });
        }
        if observer
            .progress(self.state.t, tau, self.steps.accepted)
            .is_break()
        {
            return Err(RunError::Cancelled { t_s: self.state.t });
        }
        let wall_s = self.start.elapsed().as_secs_f64();
        if wall_s > self.config.max_wall_s {
            return Err(RunError::WallLimit {
                t_s: self.state.t,
                wall_s,
                limit_s: self.config.max_wall_s,
            });
        }
        Ok(())
    }

    /// Re-solves the flow after an accepted step of length `tau`. A solve that does not
    /// converge (after its retry with a fresh factorization) is reported, not used.
    /// Rejected: accepting any finite residual, which let an unconverged velocity carry c.
    fn solve_flow(&mut self, tau: f64) -> Result<FlowOutcome, RunError> {
        let Self {
            flow: Some(flow),
            model,
            state,
            flow_checks,
            ..
        } = self
        else {
            return Ok(FlowOutcome::Converged);
        };
        let stats = update_flow(flow, model, state, flow_checks);
        tracing::debug!(
            t = state.t,
            tau,
            its = stats.iterations,
            factorizations = flow.counters().factorizations,
            max_speed_r_per_s = flow.diagnostics.max_speed,
            "flow solved"
        );
        if !stats.converged {
            return Ok(FlowOutcome::NotConverged(stats.relative_residual));
        }
        Ok(FlowOutcome::Converged)
    }

    /// At a stop time: the sample when it is an output time, the snapshot when one is
    /// requested.
    fn observe(&mut self, t_s: f64, observer: &mut dyn RunObserver) -> Result<(), RunError> {
        if self.output_times.contains(&t_s) {
            let t0 = Instant::now();
            let sample = self.sample(t_s);
            if !sample.area_fraction.is_finite() || !sample.energy_ch.is_finite() {
                return Err(RunError::Diverged {
                    t_s,
                    reason: "non-finite observables".into(),
                });
            }
            self.observe_s += t0.elapsed().as_secs_f64();
            observer.sample(&sample).map_err(RunError::Output)?;
            self.outputs_written += 1;
        }
        if self.snapshot_times.contains(&t_s) {
            let um = self.scaled.length_to_um(1.0);
            let velocity: Vec<_> = self.flow.as_ref().map_or_else(Vec::new, |f| {
                f.velocity_at_cut_points()
                    .into_iter()
                    .map(|u| u * um)
                    .collect()
            });
            observer
                .snapshot(t_s, &self.fe.cut, &self.state.c, &self.state.mu, &velocity)
                .map_err(RunError::Output)?;
        }
        Ok(())
    }

    /// The row of the time series at `t_s` (solver.md §6).
    fn sample(&self, t_s: f64) -> Sample {
        let (fe, c, eps) = (self.fe, &self.state.c, self.scaled.eps);
        let obs = &self.observables;
        let area_fraction = obs.area_fraction(fe, c);
        let counts = obs.domains(fe, c);
        let energy_ch = crate::observables::energy(fe, c, eps);
        let (fd, fc) = match &self.flow {
            Some(f) => (f.diagnostics, f.counters()),
            None => Default::default(),
        };
        let minority_is_lo = self.config.area_fraction < 0.5;
        Sample {
            t_s,
            dt_s: self.steps.last_dt,
            step: self.steps.accepted,
            rejected_steps: self.steps.rejected,
            area_fraction,
            perimeter_r: obs.perimeter(fe, c, eps),
            isoline_length_r: obs.isoline_length(fe, c),
            domains_lo: counts.lo,
            domains_ld: counts.ld,
            domain_count: if minority_is_lo { counts.lo } else { counts.ld },
            energy_ch,
            krylov_iters: self.model.linear().krylov_iterations,
            wall_s: self.start.elapsed().as_secs_f64(),
            max_speed_um_s: self.scaled.length_to_um(fd.max_speed),
            kinetic_energy: fd.kinetic_energy,
            energy_total: self.scaled.korteweg * energy_ch + fd.kinetic_energy,
            normal_velocity_l2: fd.normal_l2,
            divergence_l2: fd.divergence_l2,
            stokes_solves: fc.solves,
            stokes_iters: fc.iterations,
        }
    }

    /// What `run.json` records besides the time series.
    fn summary(self) -> RunSummary {
        let (fe, config) = (self.fe, self.config);
        let mut timers = self.model.timers();
        timers.observe_s = self.observe_s;
        let (block_nnz, factor_nnz) = self.model.sizes();
        let flow = self.flow.as_ref();
        let (velocity_dofs, pressure_dofs) = flow.map_or((0, 0), |f| f.n_dofs());
        let checks = self.flow_checks;
        let flow_summary = flow.map(|f| FlowSummary {
            params: f.params,
            stokes: f.counters(),
            stokes_renewal_price: f.renewal_price(),
            max_rotation_moment: checks.rotation_moment,
            max_relative_residual: checks.relative_residual,
            max_normal_velocity_l2: checks.normal_velocity_l2,
            max_divergence_l2: checks.divergence_l2,
        });
        let final_area_fraction = self.observables.area_fraction(fe, &self.state.c);
        RunSummary {
            solver_version: SOLVER_VERSION,
            config: config.clone(),
            scaled: self.scaled,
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
            initial_draws: self.initial_draws,
            steps: self.steps.accepted,
            rejected_steps: self.steps.rejected,
            failed_steps: self.steps.failed,
            outputs: self.outputs_written,
            setup_s: self.setup_s,
            wall_s: self.start.elapsed().as_secs_f64(),
            timers,
            linear: self.model.linear(),
            flow: flow_summary,
            threads: rayon::current_num_threads(),
            final_t_s: self.state.t,
            area_fraction_drift: (final_area_fraction - self.initial_area_fraction).abs(),
            dt_min_used_s: self.steps.dt_min,
            dt_max_used_s: self.steps.dt_max,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> RunConfig {
        RunConfig {
            model: Model::Ch,
            level: 3,
            t_final_s: 0.2,
            output_every_s: 0.02,
            seed: 3,
            ..RunConfig::default()
        }
    }

    #[test]
    fn a_random_run_conserves_area_fraction_and_dissipates_energy() {
        let mut out = Collect::default();
        let s = run(&small(), &mut out).unwrap();
        assert_eq!(out.samples.len(), 11);
        let a0 = out.samples[0].area_fraction;
        for w in out.samples.windows(2) {
            assert!(
                (w[1].area_fraction - a0).abs() < 1e-10,
                "drift {}",
                w[1].area_fraction - a0
            );
            assert!(
                w[1].energy_ch <= w[0].energy_ch * (1.0 + 1e-12),
                "energy rose: {} -> {}",
                w[0].energy_ch,
                w[1].energy_ch
            );
        }
        assert!(s.area_fraction_drift < 1e-10);
        assert!(s.steps > 10 && s.final_t_s == 0.2);
        // The dimensionless numbers' mesh size is the mesh's own.
        let eps_over_h = s.scaled.eps / s.mesh.h;
        assert!((s.dimensionless.epsilon_over_h - eps_over_h).abs() < 1e-12 * eps_over_h);
        // The scheme itself conserves: the correcting shift is at solver-tolerance level.
        assert!(
            s.linear.max_conservation_correction < 1e-8,
            "{}",
            s.linear.max_conservation_correction
        );
        // Coarsening: fewer domains at the end than right after the quench.
        assert!(out.samples.last().unwrap().domain_count <= out.samples[1].domain_count);
    }

    #[test]
    fn the_same_seed_gives_identical_output_with_one_and_two_threads() {
        let run_with = |threads| {
            let mut out = Collect::default();
            run(
                &RunConfig {
                    threads: Some(threads),
                    ..small()
                },
                &mut out,
            )
            .unwrap();
            out.samples
                .into_iter()
                .map(|s| Sample { wall_s: 0.0, ..s })
                .collect::<Vec<_>>()
        };
        assert_eq!(run_with(1), run_with(2));
    }

    #[test]
    fn a_rafts_run_starts_from_k_domains_at_the_requested_fraction() {
        let cfg = RunConfig {
            initial_condition: InitialCondition::Rafts { k: 12 },
            area_fraction: 0.64,
            level: 4,
            t_final_s: 0.01,
            output_every_s: 0.01,
            ..small()
        };
        let mut out = Collect::default();
        run(&cfg, &mut out).unwrap();
        assert_eq!(out.samples[0].domains_lo, 12);
        assert!((out.samples[0].area_fraction - 0.64).abs() < 1e-8);
        assert!((out.samples[1].area_fraction - 0.64).abs() < 1e-8);
    }

    /// A step whose linear solve fails has no error estimate. It is redone at a quarter
    /// of Δt, down to Δt_min, and only then reported as diverged. Here a GMRES tolerance
    /// below round-off makes every solve fail.
    #[test]
    fn a_failed_solve_is_retried_at_quarter_steps_down_to_dt_min() {
        let mut cfg = RunConfig {
            dt_initial_s: 1.6e-3,
            dt_min_s: 1e-4,
            ..small()
        };
        cfg.discretization.krylov_rtol = 1e-30;
        match run(&cfg, &mut Collect::default()) {
            Err(RunError::Diverged { t_s, reason }) => {
                assert_eq!(t_s, 0.0);
                // 1.6e-3 → 4e-4 → 1e-4 = Δt_min, where it gives up.
                assert_eq!(
                    reason,
                    "the Cahn–Hilliard solve did not converge at Δt = 0.0001 s"
                );
            }
            other => panic!("{other:?}"),
        }
    }

    /// A flow solve that does not reach its tolerance, even after the retry with a fresh
    /// factorization, is not used: at t = 0 the run has no step to redo, so it diverges.
    #[test]
    fn an_unconverged_flow_solve_is_not_accepted() {
        let mut cfg = small_nsch(0.1);
        cfg.discretization.stokes_rtol = 1e-30;
        match run(&cfg, &mut Collect::default()) {
            Err(RunError::Diverged { t_s, reason }) => {
                assert_eq!(t_s, 0.0);
                assert!(
                    reason.starts_with("the initial flow solve did not converge"),
                    "{reason}"
                );
            }
            other => panic!("{other:?}"),
        }
    }

    fn small_nsch(t_final_s: f64) -> RunConfig {
        RunConfig {
            model: Model::Nsch,
            t_final_s,
            output_every_s: t_final_s / 10.0,
            ..small()
        }
    }

    #[test]
    fn an_nsch_run_conserves_area_and_its_total_energy_never_rises() {
        let mut out = Collect::default();
        // GMRES to 1e-6, so that the rotation moments are checked against a tolerance
        // far below the flow (at the default 1e-4 they measure 1.6·rtol·|u|max·|Γ|).
        let mut cfg = small_nsch(0.2);
        cfg.discretization.stokes_rtol = 1e-6;
        let s = run(&cfg, &mut out).unwrap();
        let f = s.flow.as_ref().expect("nsch records its flow");
        assert!(s.area_fraction_drift < 1e-10, "{}", s.area_fraction_drift);
        let a0 = out.samples[0].area_fraction;
        for w in out.samples.windows(2) {
            assert!((w[1].area_fraction - a0).abs() < 1e-10);
            assert!(
                w[1].energy_total <= w[0].energy_total * (1.0 + 1e-12),
                "total energy rose: {} -> {}",
                w[0].energy_total,
                w[1].energy_total
            );
        }
        let last = out.samples.last().unwrap();
        // The line-tension force drives a flow, the solver re-solves it as c moves.
        assert!(last.max_speed_um_s > 1e-3, "{}", last.max_speed_um_s);
        assert!(last.stokes_solves > 5 && last.stokes_solves < last.step);
        // Tangential and divergence-free up to the discretization: u·n against the
        // speed, div u against the velocity gradient.
        let speed_r = last.max_speed_um_s / s.scaled.length_to_um(1.0);
        let area = s.mesh.surface_area;
        assert!(
            last.normal_velocity_l2 < 0.02 * speed_r * area.sqrt(),
            "‖u·n‖ = {} vs |u|max = {speed_r}",
            last.normal_velocity_l2
        );
        // No rigid rotation, to the GMRES tolerance relative to the data.
        let rtol = s.config.discretization.stokes_rtol;
        assert!(
            f.max_rotation_moment < rtol * speed_r * area,
            "{} vs |u|max·|Γ| = {}",
            f.max_rotation_moment,
            speed_r * area
        );
        assert!(f.max_relative_residual <= s.config.discretization.stokes_rtol);
        assert!(
            last.kinetic_energy > 0.0 && last.kinetic_energy < 1e-6 * last.energy_total,
            "inertia is negligible for lipid data"
        );
    }

    #[test]
    fn lagging_the_flow_solve_matches_solving_every_step() {
        let with = |update: f64, displacement: f64| {
            let mut cfg = small_nsch(0.05);
            cfg.discretization.flow_update_tol = update;
            cfg.discretization.flow_displacement_tol = displacement;
            let mut out = Collect::default();
            let s = run(&cfg, &mut out).unwrap();
            (out.samples, s)
        };
        let d = RunConfig::default().discretization;
        let (lagged, s_lagged) = with(d.flow_update_tol, d.flow_displacement_tol);
        let (exact, s_exact) = with(0.0, 0.0);
        let (a, b) = (lagged.last().unwrap(), exact.last().unwrap());
        assert!(s_lagged.flow.unwrap().stokes.solves * 3 < s_exact.flow.unwrap().stokes.solves);
        assert_eq!(a.domains_lo, b.domains_lo);
        assert!(
            (a.energy_total / b.energy_total - 1.0).abs() < 1e-4,
            "{} vs {}",
            a.energy_total,
            b.energy_total
        );
        assert!(
            (a.max_speed_um_s / b.max_speed_um_s - 1.0).abs() < 0.05,
            "{} vs {}",
            a.max_speed_um_s,
            b.max_speed_um_s
        );
    }

    /// Fixed steps of 10 s from six rafts at level 3 (more than 8 τ_B), the flow solved
    /// every step: with the coupling explicit (A = 0) the total energy rises within ten
    /// steps; the semi-implicit coupling (`model::ch`, "Flow coupling") lets it fall at
    /// every step and keeps ∫c exact (docs/numerics.md, section “Flow coupling
    /// stabilization”).
    #[test]
    fn the_semi_implicit_coupling_keeps_steps_beyond_the_coupling_time_stable() {
        let with = |a: f64| {
            let mut cfg = RunConfig {
                model: Model::Nsch,
                level: 3,
                initial_condition: InitialCondition::Rafts { k: 6 },
                t_final_s: 100.0,
                output_every_s: 10.0,
                dt_initial_s: 10.0,
                dt_min_s: 10.0,
                dt_max_s: 10.0,
                ..RunConfig::default()
            };
            cfg.discretization.flow_update_tol = 0.0;
            cfg.discretization.flow_stabilization = a;
            let mut out = Collect::default();
            let s = run(&cfg, &mut out).unwrap();
            (cfg, out.samples, s)
        };
        let rises = |samples: &[Sample]| {
            samples
                .windows(2)
                .filter(|w| w[1].energy_total > w[0].energy_total)
                .count()
        };
        let (cfg, explicit, s) = with(0.0);
        let scaled = cfg.scaled();
        let params = FlowParams::from_scaled(&scaled, false);
        let tau_b = crate::model::flow::coupling_time(&params, s.mesh.h, scaled.eps);
        assert!(
            cfg.dt_min_s > 8.0 * tau_b,
            "Δt = {} s, τ_B = {tau_b} s",
            cfg.dt_min_s
        );
        assert_eq!(s.steps, 10);
        assert!(rises(&explicit) > 0, "the explicit coupling stayed stable");
        let (_, semi, s) = with(RunConfig::default().discretization.flow_stabilization);
        assert_eq!(
            rises(&semi),
            0,
            "{:?}",
            semi.iter().map(|s| s.energy_total).collect::<Vec<_>>()
        );
        assert!(semi.last().unwrap().energy_total < semi[0].energy_total);
        assert!(s.area_fraction_drift < 1e-10, "{}", s.area_fraction_drift);
    }

    /// Bitwise the same series (but the wall time) with one and two threads, while the
    /// other tests of this binary run solvers beside it: the reductions are
    /// order-fixed (`linalg::reduce`) and METIS calls are serialized
    /// (`ordering::MetisCall`). See docs/numerics.md, section “Determinism and threads”.
    #[test]
    fn an_nsch_run_is_reproducible_with_one_and_two_threads() {
        let run_with = |threads| {
            let mut out = Collect::default();
            run(
                &RunConfig {
                    threads: Some(threads),
                    ..small_nsch(0.02)
                },
                &mut out,
            )
            .unwrap();
            out.samples
        };
        let (a, b) = (run_with(1), run_with(2));
        assert_same_series(&a, &b);
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(
                (x.step, x.domains_lo, x.domains_ld, x.stokes_solves),
                (y.step, y.domains_lo, y.domains_ld, y.stokes_solves)
            );
        }
    }

    /// Stops the run after `stop_after` accepted steps, with a checkpoint every
    /// `every` steps before that; keeps the samples and the checkpoints.
    #[derive(Default)]
    struct Interrupt {
        stop_after: u64,
        every: u64,
        steps: u64,
        samples: Vec<Sample>,
        checkpoints: Vec<Checkpoint>,
    }

    impl RunObserver for Interrupt {
        fn sample(&mut self, sample: &Sample) -> anyhow::Result<()> {
            self.samples.push(sample.clone());
            Ok(())
        }
        fn progress(&mut self, _: f64, _: f64, steps: u64) -> ControlFlow<()> {
            self.steps = steps;
            if self.stop_after > 0 && steps >= self.stop_after {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        }
        fn checkpoint_due(&mut self, _: f64) -> bool {
            self.every > 0 && self.steps > 0 && self.steps % self.every == 0
        }
        fn checkpoint_on_stop(&self) -> bool {
            true
        }
        fn checkpoint(&mut self, checkpoint: Checkpoint) -> anyhow::Result<()> {
            self.checkpoints.push(checkpoint);
            Ok(())
        }
    }

    /// Every column but the wall time, bit for bit, and the same number of rows.
    fn assert_same_series(a: &[Sample], b: &[Sample]) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            for (k, (u, v)) in x.values().iter().zip(y.values()).enumerate() {
                if Sample::COLUMNS[k] == "wall_s" {
                    continue;
                }
                assert!(
                    u.to_bits() == v.to_bits(),
                    "{} at t = {}: {u} vs {v}",
                    Sample::COLUMNS[k],
                    x.t_s
                );
            }
        }
    }

    /// Interrupts `config` after `stop_after` steps, resumes from the checkpoint number
    /// `pick` (through its bytes) and returns the stitched series with the summaries.
    fn interrupted_and_resumed(
        config: &RunConfig,
        stop_after: u64,
        every: u64,
        pick: usize,
    ) -> (Vec<Sample>, RunSummary, Checkpoint) {
        let mut first = Interrupt {
            stop_after,
            every,
            ..Interrupt::default()
        };
        let err = run(config, &mut first).unwrap_err();
        assert!(matches!(err, RunError::Cancelled { .. }), "{err:?}");
        let chosen = first.checkpoints.swap_remove(pick);
        let bytes = chosen.to_bytes().unwrap();
        let restored = Checkpoint::from_bytes(&bytes).unwrap();
        let mut stitched: Vec<Sample> = first.samples[..restored.outputs_written()].to_vec();
        let mut rest = Collect::default();
        let summary = resume(config, Some(restored), &mut rest).unwrap();
        stitched.extend(rest.samples);
        (stitched, summary, chosen)
    }

    /// The resumed `ch` run repeats the uninterrupted one bit for bit: from the
    /// checkpoint taken when the run was stopped, and from one taken earlier between
    /// two output times (whose later samples the first attempt had already emitted).
    #[test]
    fn a_resumed_ch_run_repeats_the_uninterrupted_series_bit_for_bit() {
        let config = RunConfig {
            t_final_s: 0.02,
            output_every_s: 0.002,
            ..small()
        };
        let mut whole = Collect::default();
        let reference = run(&config, &mut whole).unwrap();
        assert!(reference.steps > 12, "{} steps", reference.steps);
        let stop_after = reference.steps / 2;
        for pick in [0, 1] {
            // every 5 steps, then the stop: checkpoints at 5, 10, …, and at the stop.
            let (series, summary, cp) = interrupted_and_resumed(&config, stop_after, 5, pick);
            assert!(cp.t_s() > 0.0 && cp.t_s() < config.t_final_s);
            assert_same_series(&whole.samples, &series);
            assert_eq!(
                (summary.steps, summary.rejected_steps, summary.outputs),
                (reference.steps, reference.rejected_steps, reference.outputs)
            );
            assert_eq!(
                summary.linear.factorizations, reference.linear.factorizations,
                "the same preconditioner renewals"
            );
        }
        // The checkpoint at the stop is the last one taken.
        let (series, _, cp) = interrupted_and_resumed(&config, stop_after, 0, 0);
        assert_eq!(cp.steps(), stop_after);
        assert_same_series(&whole.samples, &series);
    }

    /// With the flow: the Stokes iterate, its factor (remade from the phase field it
    /// was assembled from) and the lagging policy's memory carry over, so the resumed
    /// `nsch` run is bitwise the uninterrupted one as well.
    #[test]
    fn a_resumed_nsch_run_repeats_the_uninterrupted_series_bit_for_bit() {
        let config = small_nsch(0.02);
        let mut whole = Collect::default();
        let reference = run(&config, &mut whole).unwrap();
        let stop_after = reference.steps / 2;
        let (series, summary, _) = interrupted_and_resumed(&config, stop_after, 0, 0);
        assert_same_series(&whole.samples, &series);
        let (a, b) = (summary.flow.unwrap().stokes, reference.flow.unwrap().stokes);
        assert_eq!(
            (a.solves, a.factorizations, a.iterations),
            (b.solves, b.factorizations, b.iterations)
        );
    }

    #[test]
    fn a_checkpoint_of_another_configuration_is_refused() {
        let config = small();
        let mut first = Interrupt {
            stop_after: 2,
            ..Interrupt::default()
        };
        run(&config, &mut first).unwrap_err();
        let cp = first.checkpoints.pop().unwrap();
        let other = RunConfig {
            seed: config.seed + 1,
            ..config.clone()
        };
        let err = resume(&other, Some(cp.clone()), &mut Collect::default()).unwrap_err();
        assert!(
            matches!(err, RunError::Checkpoint(CheckpointError::OtherRun)),
            "{err:?}"
        );
        // Threads do not change the numbers: accepted.
        let threads = RunConfig {
            threads: Some(2),
            ..config
        };
        resume(&threads, Some(cp), &mut Collect::default()).unwrap();
    }

    #[test]
    fn outputs_land_exactly_on_the_grid() {
        let mut out = Collect::default();
        run(
            &RunConfig {
                output_times_s: Some(vec![0.013, 0.1]),
                t_final_s: 0.15,
                ..small()
            },
            &mut out,
        )
        .unwrap();
        let t: Vec<f64> = out.samples.iter().map(|s| s.t_s).collect();
        assert_eq!(t, vec![0.0, 0.013, 0.1, 0.15]);
    }

    #[test]
    fn a_progress_break_cancels_the_run() {
        struct StopAt(u64);
        impl RunObserver for StopAt {
            fn sample(&mut self, _: &Sample) -> anyhow::Result<()> {
                Ok(())
            }
            fn progress(&mut self, _: f64, _: f64, steps: u64) -> ControlFlow<()> {
                if steps >= self.0 {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            }
        }
        assert!(matches!(
            run(&small(), &mut StopAt(5)),
            Err(RunError::Cancelled { .. })
        ));
    }

    #[test]
    fn a_run_past_its_wall_clock_limit_stops_with_its_own_error() {
        let config = RunConfig {
            max_wall_s: 1e-9,
            ..small()
        };
        let e = run(&config, &mut Collect::default()).unwrap_err();
        assert!(
            matches!(e, RunError::WallLimit { limit_s, .. } if limit_s == 1e-9),
            "{e:?}"
        );
    }
}
