//! The resumable part of a run between two time steps: the time-discrete state, the step
//! control and the output position. A [`Checkpoint`](crate::checkpoint::Checkpoint)
//! carries it whole, beside what the solvers remember; the run loop owns it while it
//! runs.

use crate::linalg::SolveStats;
use crate::model::ch::ChState;
use crate::model::flow::FlowDiagnostics;
use crate::timestep::ControllerMemory;
use serde::{Deserialize, Serialize};

/// Where a run stands (module docs).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Progress {
    pub state: ChState,
    /// Δt of the next attempt and what the step control remembers.
    pub dt: f64,
    pub control: ControllerMemory,
    pub steps: StepCounts,
    pub flow_checks: FlowChecks,
    /// Random draws the initial condition took, and its discrete area fraction.
    pub initial_draws: usize,
    pub initial_area_fraction: f64,
    /// E_CH of the state (the energy test of a step compares the new value with it).
    pub energy_ch: f64,
    /// Samples emitted so far.
    pub outputs_written: usize,
    /// Index into the run's sorted output and snapshot times of the next one not yet
    /// emitted.
    pub next_stop: usize,
}

/// Accepted, rejected and failed steps, the steps that solved the flow, and the step
/// sizes taken.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct StepCounts {
    pub accepted: u64,
    pub rejected: u64,
    pub failed: u64,
    /// Rejections by the energy test (counted in `rejected` too).
    pub energy_rejected: u64,
    /// Accepted steps that solved the flow with the step (`nsch`).
    pub coupled: u64,
    pub last_dt: f64,
    pub dt_min: f64,
    pub dt_max: f64,
}

impl StepCounts {
    pub fn new() -> Self {
        Self {
            accepted: 0,
            rejected: 0,
            failed: 0,
            energy_rejected: 0,
            coupled: 0,
            last_dt: 0.0,
            dt_min: f64::INFINITY,
            dt_max: 0.0,
        }
    }

    pub fn record_accepted(&mut self, tau: f64, coupled: bool) {
        self.accepted += 1;
        self.coupled += u64::from(coupled);
        self.last_dt = tau;
        self.dt_min = self.dt_min.min(tau);
        self.dt_max = self.dt_max.max(tau);
    }
}

impl Default for StepCounts {
    fn default() -> Self {
        Self::new()
    }
}

/// The largest value of each flow check over the solves of a run.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize)]
pub struct FlowChecks {
    pub rotation_moment: f64,
    pub relative_residual: f64,
    pub normal_velocity_l2: f64,
    pub divergence_l2: f64,
}

impl FlowChecks {
    pub fn record(&mut self, d: &FlowDiagnostics, stats: &SolveStats) {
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
