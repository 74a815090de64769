//! Running a configured job: setup, the adaptive time loop (docs/numerics.md, section
//! “Time-step control”) with outputs from each step's dense output, and the summary that
//! goes into `run.json`.
//!
//! A `Simulation` holds one run: `new` sets it up, `step` makes one attempt and, when it
//! is accepted, emits the outputs inside it; `summary` closes it; [`run`] is the loop
//! over those. The loop reports through [`RunObserver`], so the CLI writes files and a
//! progress bar, and a service worker can stream samples and cancel between steps.
//! Output times never steer the steps: only the final time is landed on.

mod observer;
mod simulation;
mod summary;
#[cfg(test)]
mod tests;

pub use observer::{Collect, RunObserver};
pub use summary::{FlowSummary, MeshInfo, RunSummary};

use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::config::{FieldError, RunConfig};
use crate::discretization::SurfaceP1;
use crate::levelset::Sphere;
use simulation::Simulation;
use std::time::Instant;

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

pub use raftsweep_contract::SOLVER_VERSION;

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

/// The time loop: steps to the final time, each accepted step emitting the outputs
/// and snapshots inside it; between steps the observer may ask for a checkpoint.
fn run_on_pool(
    config: &RunConfig,
    from: Option<Checkpoint>,
    observer: &mut dyn RunObserver,
) -> Result<RunSummary, RunError> {
    let start = Instant::now();
    let fe = SurfaceP1::new(config.level, Sphere::unit());
    let mut sim = Simulation::new(config, &fe, start, from)?;
    sim.observe_initial(observer)?;
    while !sim.finished() {
        match sim.step(observer) {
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
    Ok(sim.summary())
}
