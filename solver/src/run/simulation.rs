//! One run in progress: the Cahn–Hilliard stepper and the flow (`nsch`) on one space,
//! the [`Progress`] (state, step control, output position), and the outputs taken from
//! each accepted step's dense output.

use super::{RunError, RunObserver, SOLVER_VERSION};
use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::config::{Derived, FieldError, InitialCondition, Model, RunConfig};
use crate::discretization::SurfaceP1;
use crate::linalg::SolveStats;
use crate::model::ch::{ChModel, ChParams, ChState, ErrorEstimate, SolveFailed, Transport};
use crate::model::constitutive::Potential;
use crate::model::flow::{Flow, FlowParams, SolveCause};
use crate::observables::{Observer, Sample};
use crate::progress::{FlowChecks, Progress, StepCounts};
use crate::timestep::{Controller, Decision, Interpolant};
use crate::units::Scaled;
use std::time::Instant;

/// One run in progress (module docs).
pub(super) struct Simulation<'a> {
    pub(super) config: &'a RunConfig,
    pub(super) scaled: Scaled,
    pub(super) fe: &'a SurfaceP1,
    pub(super) model: ChModel<'a>,
    pub(super) flow: Option<Flow<'a>>,
    pub(super) observables: Observer,
    pub(super) controller: Controller,
    /// The output grid (samples) and the snapshot times, in seconds, and both merged.
    output_times: Vec<f64>,
    snapshot_times: Vec<f64>,
    stops: Vec<f64>,
    pub(super) progress: Progress,
    /// The flow solve of the last attempt (recorded in the flow checks on acceptance).
    last_flow: Option<SolveStats>,
    pub(super) start: Instant,
    pub(super) setup_s: f64,
    pub(super) observe_s: f64,
    /// Interpolation buffers of the outputs.
    c_out: Vec<f64>,
    mu_out: Vec<f64>,
}

/// How a step treats the flow.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum StepKind {
    /// No flow, or the velocity of the last flow solve (explicit transport).
    Explicit,
    /// The flow solved with the step (`model::coupled`), for these lagging rules.
    Coupled(SolveCause),
}

/// The Krylov solves' relative residual as a fraction of the time-step tolerance: the
/// error estimate compares solutions that differ by about `tol`, so the solves must be
/// far more accurate than that. With 1e-8 at a tolerance of 1e-5 the estimate's floor
/// kept Δt below 0.05 s where 4 s is possible (docs/numerics.md, section “Time-step
/// control”).
pub(crate) const KRYLOV_PER_TOL: f64 = 1e-4;

/// Relative rise of E_CH over a step that the energy test attributes to round-off.
const ENERGY_ROUNDOFF: f64 = 1e-12;

/// The configured discretization with the Krylov tolerance tied to the step tolerance.
fn solver_discretization(config: &RunConfig) -> crate::discretization::Discretization {
    let mut disc = config.discretization;
    disc.krylov_rtol = disc.krylov_rtol.min(KRYLOV_PER_TOL * config.tol);
    // The displacement bound is in units of tol·ε̂: the transport error a stale velocity
    // makes is about that displacement times |∇c| ~ 1/ε̂.
    disc.flow_displacement_tol *= config.tol;
    disc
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

impl<'a> Simulation<'a> {
    /// Sets up the models on `fe`, the initial state and, for `nsch`, the initial flow
    /// u⁰: the Stokes solution for c⁰ (its force uses μ(c⁰), `model::flow`). From a
    /// checkpoint, the progress and the solvers' memory are taken from it instead.
    pub(super) fn new(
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
        let disc = solver_discretization(config);
        let potential = Potential::new(config.potential_root);
        let mut model = ChModel::new(fe, params, disc).with_potential(potential);
        let flow = (config.model == Model::Nsch).then(|| {
            Flow::new(
                fe,
                FlowParams::from_scaled(&scaled, config.inertia),
                &disc,
                scaled.eps,
            )
            .with_potential(potential)
        });
        if let Some(flow) = &flow {
            model.set_flow_coupling(flow.coupling());
        }
        let observables = Observer::new(fe, scaled.area_from_um2(config.min_domain_area_um2));
        let output_times = config.output_schedule().times;
        let snapshot_times = config.snapshot_times_s.clone();
        let mut stops: Vec<f64> = output_times
            .iter()
            .chain(&snapshot_times)
            .copied()
            .collect();
        stops.sort_by(f64::total_cmp);
        stops.dedup();
        let n = fe.n_dofs();
        let mut sim = Self {
            config,
            scaled,
            fe,
            model,
            flow,
            observables,
            controller: config.controller(),
            output_times,
            snapshot_times,
            stops,
            progress: Progress {
                state: ChState::initial(Vec::new()),
                dt: config.dt_initial_s,
                control: Default::default(),
                steps: StepCounts::new(),
                flow_checks: FlowChecks::default(),
                initial_draws: 0,
                initial_area_fraction: 0.0,
                energy_ch: 0.0,
                outputs_written: 0,
                next_stop: 0,
            },
            last_flow: None,
            start,
            setup_s: 0.0,
            observe_s: 0.0,
            c_out: vec![0.0; n],
            mu_out: vec![0.0; n],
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
        self.progress.state = ChState::initial(c0);
        self.progress.initial_draws = initial_draws;
        self.progress.initial_area_fraction = self
            .observables
            .area_fraction(self.fe, &self.progress.state.c);
        self.progress.energy_ch = self.energy(&self.progress.state.c);
        self.setup_s = self.start.elapsed().as_secs_f64();
        if let Some(flow) = &mut self.flow {
            let stats = flow.solve_initial(&mut self.model, &self.progress.state.c);
            if !stats.converged {
                return Err(RunError::Diverged {
                    t_s: 0.0,
                    reason: format!(
                        "the initial flow solve did not converge (relative residual {:.3e})",
                        stats.relative_residual
                    ),
                });
            }
            self.model.set_velocity(flow.velocity_at_quadrature());
            self.progress.flow_checks.record(&flow.diagnostics, &stats);
        }
        Ok(())
    }

    /// Takes the run's progress from `cp` (module `checkpoint`): the solvers refactor the
    /// matrices their preconditioners came from, the flow's velocity is evaluated from
    /// its stored solution, and the wall clock counts on from the checkpoint's.
    fn restore(&mut self, cp: Checkpoint) -> Result<(), RunError> {
        let n = self.fe.n_dofs();
        if !cp.progress.state.fits(n) {
            return Err(CheckpointError::Mismatch(format!(
                "{} phase-field values for a mesh of {n} nodes",
                cp.progress.state.c.len()
            ))
            .into());
        }
        if cp.flow.is_some() != self.flow.is_some() || cp.progress.next_stop > self.stops.len() {
            return Err(CheckpointError::Mismatch("another model or output grid".into()).into());
        }
        let mismatch = |e: String| RunError::Checkpoint(CheckpointError::Mismatch(e));
        self.model.restore(cp.model).map_err(mismatch)?;
        if let (Some(flow), Some(stored)) = (&mut self.flow, cp.flow) {
            flow.restore(stored, &mut self.model).map_err(mismatch)?;
            self.model.set_velocity(flow.velocity_at_quadrature());
        }
        self.progress = cp.progress;
        self.setup_s = self.start.elapsed().as_secs_f64();
        let before = std::time::Duration::from_secs_f64(cp.wall_s.max(0.0));
        self.start = self.start.checked_sub(before).unwrap_or(self.start);
        tracing::info!(
            t_s = self.progress.state.t,
            outputs = self.progress.outputs_written,
            steps = self.progress.steps.accepted,
            "resumed from a checkpoint"
        );
        Ok(())
    }

    /// The run as it stands between two steps.
    pub(super) fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            fingerprint: crate::checkpoint::fingerprint(self.config),
            solver_version: SOLVER_VERSION.to_string(),
            wall_s: self.start.elapsed().as_secs_f64(),
            progress: self.progress.clone(),
            model: self.model.checkpoint(),
            flow: self.flow.as_ref().map(Flow::checkpoint),
        }
    }

    /// Hands the observer a checkpoint when it asks for one.
    pub(super) fn offer_checkpoint(
        &mut self,
        observer: &mut dyn RunObserver,
    ) -> Result<(), RunError> {
        if observer.checkpoint_due(self.progress.state.t) {
            observer
                .checkpoint(self.checkpoint())
                .map_err(RunError::Output)?;
        }
        Ok(())
    }

    /// E_CH of the phase field `c` with the run's bulk potential.
    fn energy(&self, c: &[f64]) -> f64 {
        crate::observables::energy_with_potential(
            self.fe,
            c,
            self.scaled.eps,
            self.model.potential(),
        )
    }

    /// Whether the run has reached its final time.
    pub(super) fn finished(&self) -> bool {
        self.progress.state.t >= self.config.t_final_s
    }

    /// Emits the outputs and snapshots at or before the current time that have not been
    /// emitted (at the start: those at t = 0, from the initial state itself).
    pub(super) fn observe_initial(
        &mut self,
        observer: &mut dyn RunObserver,
    ) -> Result<(), RunError> {
        while let Some(&t) = self.stops.get(self.progress.next_stop) {
            if t > self.progress.state.t {
                break;
            }
            let state = &self.progress.state;
            self.c_out.copy_from_slice(&state.c);
            self.mu_out.copy_from_slice(&state.mu);
            self.emit(t, observer)?;
        }
        Ok(())
    }

    /// One attempt toward the final time: a step of the current Δt (the last one landing
    /// on t_final), accepted, or rejected and retried with the controller's Δt, or,
    /// without an error estimate, retried at a quarter of Δt.
    pub(super) fn step(&mut self, observer: &mut dyn RunObserver) -> Result<(), RunError> {
        let state = &self.progress.state;
        let (tau, lands) = Controller::toward(state.t, self.progress.dt, self.config.t_final_s);
        let t = state.t;
        // μ⁰ = 0 is not the chemical potential of c⁰: the first step solves the flow.
        let cause = match &mut self.flow {
            Some(flow) if flow.params.korteweg > 0.0 => {
                if state.previous.is_none() {
                    SolveCause {
                        first: true,
                        ..SolveCause::default()
                    }
                } else {
                    flow.solve_cause(t, tau, &state.c)
                }
            }
            _ => SolveCause::default(),
        };
        let coupled = cause.any();
        let kind = if coupled {
            StepKind::Coupled(cause)
        } else {
            StepKind::Explicit
        };
        let transport = match kind {
            StepKind::Coupled(_) => Transport::Implicit,
            StepKind::Explicit => Transport::Explicit,
        };
        self.model.prepare(state, tau, transport);
        let solved = match (kind, &mut self.flow) {
            (StepKind::Coupled(_), Some(flow)) => {
                let stats = flow.coupled_step(&mut self.model, t, tau);
                tracing::debug!(
                    t,
                    tau,
                    its = stats.iterations,
                    residual = stats.relative_residual,
                    "coupled step"
                );
                self.last_flow = Some(stats);
                if stats.converged {
                    let u = flow.candidate_at_quadrature();
                    self.model.polish(u)
                } else {
                    Err(SolveFailed)
                }
            }
            _ => self.model.solve_prepared(),
        };
        let estimate = solved.map(|()| self.model.finish(&self.progress.state, tau));
        match estimate {
            // The first step has no estimate: keep Δt₀ for the next.
            Ok(ErrorEstimate::FirstStep) => {
                self.progress.energy_ch = self.energy(self.model.attempted_c());
                self.accept(tau, lands, tau, kind, observer)
            }
            Ok(ErrorEstimate::Local(err)) if err.relative.is_finite() => {
                tracing::trace!(
                    t,
                    tau,
                    err = err.relative,
                    order = err.order,
                    coupled,
                    "estimate"
                );
                match self.controller.decide(tau, err, &mut self.progress.control) {
                    Decision::Accept { dt_next } => {
                        // The energy test: E_CH never rises in the model, so a step that
                        // raises it (BDF2 at long steps) is redone at half the length.
                        let energy = self.energy(self.model.attempted_c());
                        let before = self.progress.energy_ch;
                        if energy > before + ENERGY_ROUNDOFF * before.abs()
                            && self.controller.after_failure(tau).is_some()
                        {
                            self.progress.steps.rejected += 1;
                            self.progress.steps.energy_rejected += 1;
                            self.progress.control.reject();
                            self.progress.dt = 0.5 * tau;
                            tracing::debug!(t, tau, energy, before, "step rejected: energy rose");
                            return Ok(());
                        }
                        self.progress.energy_ch = energy;
                        self.accept(tau, lands, dt_next, kind, observer)
                    }
                    Decision::Reject { dt_retry } => {
                        self.progress.steps.rejected += 1;
                        tracing::debug!(t, tau, err = err.relative, "step rejected");
                        self.progress.dt = dt_retry;
                        Ok(())
                    }
                }
            }
            Ok(ErrorEstimate::Local(err)) => self.retry_or_diverge(tau, || {
                format!("error estimate {} at Δt = {tau} s", err.relative)
            }),
            Err(SolveFailed) => {
                let residual = self.last_flow.map_or(f64::NAN, |s| s.relative_residual);
                self.retry_or_diverge(tau, || match kind {
                StepKind::Coupled(_) => format!(
                    "the coupled flow solve did not converge at Δt = {tau} s (relative residual {residual:.3e})"
                ),
                StepKind::Explicit => {
                    format!("the Cahn–Hilliard solve did not converge at Δt = {tau} s")
                }
            })
            }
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
                let steps = &mut self.progress.steps;
                steps.rejected += 1;
                steps.failed += 1;
                tracing::debug!(
                    t = self.progress.state.t,
                    tau,
                    dt_retry,
                    "step failed, retrying"
                );
                self.progress.dt = dt_retry;
                Ok(())
            }
            None => Err(RunError::Diverged {
                t_s: self.progress.state.t,
                reason: reason(),
            }),
        }
    }

    /// Accepts the attempt of length `tau` (landing exactly on t_final when `lands`):
    /// the flow of a coupled step becomes the flow in use, the outputs inside the step
    /// are emitted from its dense output, and progress is reported.
    fn accept(
        &mut self,
        tau: f64,
        lands: bool,
        dt_next: f64,
        kind: StepKind,
        observer: &mut dyn RunObserver,
    ) -> Result<(), RunError> {
        let t_old = self.progress.state.t;
        self.model.accept(&mut self.progress.state, tau);
        if lands {
            self.progress.state.t = self.config.t_final_s;
        }
        let state = &self.progress.state;
        if let (StepKind::Coupled(_), Some(flow)) = (kind, &mut self.flow) {
            flow.commit(state.t, &state.c);
            self.model.set_velocity(flow.velocity_at_quadrature());
            if let Some(stats) = self.last_flow.take() {
                self.progress.flow_checks.record(&flow.diagnostics, &stats);
            }
        }
        let cause = match kind {
            StepKind::Coupled(cause) => Some(cause),
            StepKind::Explicit => None,
        };
        self.progress.steps.record_accepted(tau, cause);
        self.progress.dt = dt_next;
        self.observe_step(t_old, observer)?;
        let p = &self.progress;
        if observer
            .progress(p.state.t, tau, p.steps.accepted)
            .is_break()
        {
            return Err(RunError::Cancelled { t_s: p.state.t });
        }
        let wall_s = self.start.elapsed().as_secs_f64();
        if wall_s > self.config.max_wall_s {
            return Err(RunError::WallLimit {
                t_s: p.state.t,
                wall_s,
                limit_s: self.config.max_wall_s,
            });
        }
        Ok(())
    }

    /// The outputs and snapshots in (t_old, t] of the step just accepted, from its dense
    /// output: the quadratic through the last three solutions (`timestep::Interpolant`).
    fn observe_step(&mut self, t_old: f64, observer: &mut dyn RunObserver) -> Result<(), RunError> {
        while let Some(&t_out) = self.stops.get(self.progress.next_stop) {
            let state = &self.progress.state;
            if t_out > state.t {
                break;
            }
            let (c_n, _) = state
                .previous
                .as_ref()
                .expect("an accepted step has a previous state");
            let older = state.previous2.as_ref();
            let interpolant = Interpolant::new(state.t, t_old, older.map(|(_, tau)| t_old - tau));
            let none: &[f64] = &[];
            interpolant.eval(
                t_out,
                [&state.c, c_n, older.map_or(none, |(c, _)| c)],
                &mut self.c_out,
            );
            // μ (snapshots only) on the line through the step's two ends; before μ at
            // the step's start is a step's solution, the step's own μ.
            match &state.mu_previous {
                Some(mu_old) => Interpolant::new(state.t, t_old, None).eval(
                    t_out,
                    [&state.mu, mu_old, none],
                    &mut self.mu_out,
                ),
                None => self.mu_out.copy_from_slice(&state.mu),
            }
            self.emit(t_out, observer)?;
        }
        Ok(())
    }

    /// At a stop time, with c and μ there in `c_out`, `mu_out`: the sample when it is an
    /// output time, the snapshot when one is requested.
    fn emit(&mut self, t_s: f64, observer: &mut dyn RunObserver) -> Result<(), RunError> {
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
            self.progress.outputs_written += 1;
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
                .snapshot(t_s, &self.fe.cut, &self.c_out, &self.mu_out, &velocity)
                .map_err(RunError::Output)?;
        }
        self.progress.next_stop += 1;
        Ok(())
    }

    /// The row of the time series at `t_s` from c there (`c_out`); the step counters
    /// and the flow are those of the step that covers `t_s`.
    fn sample(&self, t_s: f64) -> Sample {
        let (fe, c, eps) = (self.fe, &self.c_out, self.scaled.eps);
        let obs = &self.observables;
        let area_fraction = obs.area_fraction(fe, c);
        let counts = obs.domains(fe, c);
        let energy_ch = self.energy(c);
        let (fd, (solves, iterations)) = match &self.flow {
            Some(f) => (f.diagnostics, f.solves_and_iterations()),
            None => Default::default(),
        };
        let minority_is_lo = self.config.area_fraction < 0.5;
        let steps = &self.progress.steps;
        Sample {
            t_s,
            dt_s: steps.last_dt,
            step: steps.accepted,
            rejected_steps: steps.rejected,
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
            stokes_solves: solves,
            stokes_iters: iterations,
        }
    }
}
