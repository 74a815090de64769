//! Running a configured job: setup, the adaptive time loop of solver.md §4 with
//! outputs on a fixed grid, and the summary that goes into `run.json`.
//!
//! The loop reports through [`RunObserver`], so the CLI writes files and a progress
//! bar, and a service worker can stream samples and cancel between steps.

use crate::config::{FieldError, InitialCondition, RunConfig};
use crate::cut::CutMesh;
use crate::discretization::SurfaceP1;
use crate::levelset::Sphere;
use crate::model::ch::{ChModel, ChParams, LinearStats, Timers};
use crate::observables::{Observer, Sample};
use crate::timestep::{Decision, OutputSchedule};
use crate::units::Scaled;
use serde::Serialize;
use std::ops::ControlFlow;
use std::time::Instant;

/// Receives what a run produces.
pub trait RunObserver: Send {
    /// One row of the time series, at each output time.
    fn sample(&mut self, sample: &Sample) -> anyhow::Result<()>;
    /// A snapshot of c and μ on Γ_h at a requested time.
    fn snapshot(
        &mut self,
        _t_s: f64,
        _cut: &CutMesh,
        _c: &[f64],
        _mu: &[f64],
    ) -> anyhow::Result<()> {
        Ok(())
    }
    /// Called after every accepted step; `Break` stops the run (cooperative cancel).
    fn progress(&mut self, _t_s: f64, _dt_s: f64, _steps: u64) -> ControlFlow<()> {
        ControlFlow::Continue(())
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
    #[error("output failed: {0:#}")]
    Output(anyhow::Error),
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
}

/// What `run.json` records besides the configuration.
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    pub solver_version: &'static str,
    pub config: RunConfig,
    pub scaled: Scaled,
    pub mesh: MeshInfo,
    /// Active P1 nodes (unknowns per field).
    pub dofs: usize,
    pub initial_draws: usize,
    pub steps: u64,
    pub rejected_steps: u64,
    pub outputs: usize,
    pub setup_s: f64,
    pub wall_s: f64,
    pub timers: Timers,
    pub linear: LinearStats,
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
    config.validate().map_err(RunError::Config)?;
    match config.threads {
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| RunError::Output(anyhow::anyhow!("thread pool: {e}")))?;
            pool.install(|| run_on_pool(config, observer))
        }
        None => run_on_pool(config, observer),
    }
}

fn run_on_pool(config: &RunConfig, observer: &mut dyn RunObserver) -> Result<RunSummary, RunError> {
    let start = Instant::now();
    let scaled = config.scaled();
    let fe = SurfaceP1::new(config.level, Sphere::unit());
    let (c0, draws) = match config.initial_condition {
        InitialCondition::Random => {
            crate::ic::random(&fe, config.area_fraction, config.seed, 1e-3)?
        }
        InitialCondition::Rafts { k } => {
            let c = crate::ic::rafts(&fe, k, config.area_fraction, scaled.eps).map_err(|e| {
                RunError::Config(vec![FieldError {
                    field: "initial_condition".into(),
                    reason: e.to_string(),
                }])
            })?;
            (c, 0)
        }
    };
    let params = ChParams {
        eps: scaled.eps,
        diffusivity: scaled.diffusivity,
    };
    let mut model = ChModel::new(&fe, params, config.discretization);
    let obs = Observer::new(&fe, scaled.area_from_um2(config.min_domain_area_um2));
    let mut state = model.initial_state(c0);
    let setup_s = start.elapsed().as_secs_f64();

    let outputs = config.output_schedule().times;
    let mut stops: Vec<f64> = outputs
        .iter()
        .chain(&config.snapshot_times_s)
        .copied()
        .collect();
    stops.sort_by(f64::total_cmp);
    stops.dedup();
    let is_output = |t: f64| outputs.contains(&t);
    let is_snapshot = |t: f64| config.snapshot_times_s.contains(&t);
    let controller = config.controller();
    let minority_is_lo = config.area_fraction < 0.5;

    let mut dt = config.dt_initial_s;
    let (mut steps, mut rejected, mut n_out) = (0u64, 0u64, 0usize);
    let mut last_dt = 0.0;
    let (mut dt_lo, mut dt_hi) = (f64::INFINITY, 0.0f64);
    let a0 = obs.area_fraction(&fe, &state.c);
    let mut observe_s = 0.0;

    for &stop in &stops {
        while state.t < stop {
            let (tau, lands) = OutputSchedule::clip_step(state.t, dt, stop);
            let err = model.attempt(&state, tau);
            if !err.is_finite() {
                return Err(RunError::Diverged {
                    t_s: state.t,
                    reason: format!("error estimate {err} at Δt = {tau} s"),
                });
            }
            match controller.decide(tau, err) {
                Decision::Reject { dt_retry } => {
                    rejected += 1;
                    dt = dt_retry;
                }
                Decision::Accept { dt_next } => {
                    let first = state.previous.is_none();
                    model.accept(&mut state, tau);
                    if lands {
                        state.t = stop;
                    }
                    steps += 1;
                    last_dt = tau;
                    dt_lo = dt_lo.min(tau);
                    dt_hi = dt_hi.max(tau);
                    // The first step is BDF1 alone (no estimate): keep Δt₀ for the next.
                    dt = if first { tau } else { dt_next };
                    if observer.progress(state.t, tau, steps).is_break() {
                        return Err(RunError::Cancelled { t_s: state.t });
                    }
                }
            }
        }
        if is_output(stop) {
            let t0 = Instant::now();
            let af = obs.area_fraction(&fe, &state.c);
            let counts = obs.domains(&fe, &state.c);
            let sample = Sample {
                t_s: stop,
                dt_s: last_dt,
                step: steps,
                rejected_steps: rejected,
                area_fraction: af,
                perimeter_r: obs.perimeter(&fe, &state.c, scaled.eps),
                isoline_length_r: obs.isoline_length(&fe, &state.c),
                domains_lo: counts.lo,
                domains_ld: counts.ld,
                domain_count: if minority_is_lo { counts.lo } else { counts.ld },
                energy_ch: crate::observables::energy(&fe, &state.c, scaled.eps),
                krylov_iters: model.linear().krylov_iterations,
                wall_s: start.elapsed().as_secs_f64(),
            };
            if !af.is_finite() || !sample.energy_ch.is_finite() {
                return Err(RunError::Diverged {
                    t_s: stop,
                    reason: "non-finite observables".into(),
                });
            }
            observe_s += t0.elapsed().as_secs_f64();
            observer.sample(&sample).map_err(RunError::Output)?;
            n_out += 1;
        }
        if is_snapshot(stop) {
            observer
                .snapshot(stop, &fe.cut, &state.c, &state.mu)
                .map_err(RunError::Output)?;
        }
    }
    let mut timers = model.timers();
    timers.observe_s = observe_s;
    let (block_nnz, factor_nnz) = model.sizes();
    Ok(RunSummary {
        solver_version: SOLVER_VERSION,
        config: config.clone(),
        scaled,
        mesh: MeshInfo {
            level: config.level,
            h: fe.h(),
            dofs: fe.n_dofs(),
            active_tets: fe.mesh.n_tets(),
            facets: fe.cut.facets.len(),
            surface_area: fe.cut.surface_area(),
            block_nnz,
            factor_nnz,
        },
        dofs: fe.n_dofs(),
        initial_draws: draws,
        steps,
        rejected_steps: rejected,
        outputs: n_out,
        setup_s,
        wall_s: start.elapsed().as_secs_f64(),
        timers,
        linear: model.linear(),
        threads: rayon::current_num_threads(),
        final_t_s: state.t,
        area_fraction_drift: (obs.area_fraction(&fe, &state.c) - a0).abs(),
        dt_min_used_s: dt_lo,
        dt_max_used_s: dt_hi,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> RunConfig {
        RunConfig {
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
}
