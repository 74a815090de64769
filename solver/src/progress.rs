//! The resumable part of a run between two time steps: the time-discrete state, the step
//! control and the output position. A [`Checkpoint`](crate::checkpoint::Checkpoint)
//! carries it whole, beside what the solvers remember; the run loop owns it while it
//! runs.

use crate::linalg::SolveStats;
use crate::model::ch::ChState;
use crate::model::flow::{FlowDiagnostics, SolveCause};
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
    /// Which lagging rules asked those steps to.
    pub coupled_by: CoupledBy,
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
            coupled_by: CoupledBy::default(),
            last_dt: 0.0,
            dt_min: f64::INFINITY,
            dt_max: 0.0,
        }
    }

    /// An accepted step, with the rules that made it solve the flow (`None`: it did
    /// not).
    pub fn record_accepted(&mut self, tau: f64, coupled: Option<SolveCause>) {
        self.accepted += 1;
        if let Some(cause) = coupled {
            self.coupled += 1;
            self.coupled_by.record(cause);
        }
        self.last_dt = tau;
        self.dt_min = self.dt_min.min(tau);
        self.dt_max = self.dt_max.max(tau);
    }
}

/// The accepted coupled steps by the lagging rules that asked them to solve the flow
/// (docs/numerics.md, “Lagging the flow”): how often each rule asked, and how often it
/// asked alone, which is what loosening that rule alone could save.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CoupledBy {
    /// The first flow solve of the run.
    pub first: u64,
    /// Steps of a run whose tolerances make every step coupled.
    pub every_step: u64,
    pub asked: RuleCounts,
    pub alone: RuleCounts,
}

/// Counts per lagging rule.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RuleCounts {
    /// The step was at least `flow_lag_step_limit`·τ_B.
    pub step_limit: u64,
    /// The stale velocity's estimated displacement exceeded its bound.
    pub displacement: u64,
    /// c had changed by more than `flow_update_tol` since the last solve.
    pub change: u64,
}

impl CoupledBy {
    fn record(&mut self, cause: SolveCause) {
        self.first += u64::from(cause.first);
        self.every_step += u64::from(cause.every_step);
        let rules = [cause.step_limit, cause.displacement, cause.change];
        let alone = rules.iter().filter(|&&r| r).count() == 1;
        for (r, (asked, lone)) in rules.into_iter().zip([
            (&mut self.asked.step_limit, &mut self.alone.step_limit),
            (&mut self.asked.displacement, &mut self.alone.displacement),
            (&mut self.asked.change, &mut self.alone.change),
        ]) {
            *asked += u64::from(r);
            *lone += u64::from(r && alone);
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A rule counts as asked whenever it asked, and as alone only when no other did.
    #[test]
    fn coupled_steps_are_counted_by_the_rules_that_asked() {
        let mut steps = StepCounts::new();
        let rule = |step_limit, displacement, change| SolveCause {
            step_limit,
            displacement,
            change,
            ..SolveCause::default()
        };
        let first = SolveCause {
            first: true,
            ..SolveCause::default()
        };
        steps.record_accepted(0.1, Some(first));
        steps.record_accepted(0.1, None);
        steps.record_accepted(0.2, Some(rule(false, true, false)));
        steps.record_accepted(0.2, Some(rule(false, true, true)));
        steps.record_accepted(0.3, Some(rule(true, false, false)));
        assert_eq!((steps.accepted, steps.coupled), (5, 4));
        let by = steps.coupled_by;
        assert_eq!(by.first, 1);
        let counts = |r: RuleCounts| (r.step_limit, r.displacement, r.change);
        assert_eq!(counts(by.asked), (1, 2, 1));
        assert_eq!(counts(by.alone), (1, 1, 0));
    }
}
