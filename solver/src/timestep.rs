//! Adaptive time-step control (solver.md §4, after Gómez, Calo, Bazilevs, Hughes,
//! CMAME 197 (2008) 4333, §4.2).
//!
//! Every step is solved twice from the same data, by BDF1 and by variable-step BDF2;
//! e = ‖c_BDF2 − c_BDF1‖/‖c_BDF2‖ estimates the local error of the first-order solution,
//! and Δt_new = s·(tol/e)^½·Δt. A step with e > tol is redone with Δt_new unless it is
//! already at Δt_min.

use serde::{Deserialize, Serialize};

/// Controller settings (all times in seconds).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Controller {
    pub tol: f64,
    pub dt_min: f64,
    pub dt_max: f64,
    /// Safety factor s = 0.9.
    pub safety: f64,
    /// Largest ratio Δt_{n+1}/Δt_n. Variable-step BDF2 is zero-stable only for ratios
    /// below 1 + √2 (Grigorieff 1983); 2 keeps a margin.
    pub max_growth: f64,
}

impl Default for Controller {
    fn default() -> Self {
        Self {
            tol: 1e-3,
            dt_min: 1e-7,
            dt_max: 4.0,
            safety: 0.9,
            max_growth: 2.0,
        }
    }
}

/// What the controller decided about an attempted step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Decision {
    Accept { dt_next: f64 },
    Reject { dt_retry: f64 },
}

impl Controller {
    /// Decision for a step of size `dt` with error estimate `err`.
    pub fn decide(&self, dt: f64, err: f64) -> Decision {
        let factor = if err > 0.0 {
            self.safety * (self.tol / err).sqrt()
        } else {
            self.max_growth
        };
        let proposed = (factor.min(self.max_growth) * dt).clamp(self.dt_min, self.dt_max);
        if err > self.tol && self.above_min(dt) {
            Decision::Reject { dt_retry: proposed }
        } else {
            Decision::Accept { dt_next: proposed }
        }
    }

    /// The step to retry with after a step whose linear solve failed (no error estimate
    /// exists): a quarter of it, at least Δt_min. None at Δt_min: the run cannot go on.
    pub fn after_failure(&self, dt: f64) -> Option<f64> {
        self.above_min(dt).then(|| (dt / 4.0).max(self.dt_min))
    }

    /// Whether a step of `dt` can still be shortened (not at Δt_min up to round-off).
    fn above_min(&self, dt: f64) -> bool {
        dt > self.dt_min * (1.0 + 1e-12)
    }
}

/// The output grid: observables are emitted exactly at these times (the stepper
/// shortens steps to land on them, never interpolates).
#[derive(Clone, Debug)]
pub struct OutputSchedule {
    pub times: Vec<f64>,
}

impl OutputSchedule {
    /// t = 0, every, 2·every, …, plus t_final itself.
    pub fn uniform(t_final: f64, every: f64) -> Self {
        Self {
            times: raftsweep_contract::config::uniform_output_times(t_final, every),
        }
    }

    /// Chooses the step toward the next output time `t_out` from `t`: lands exactly on
    /// it, and splits a remainder below two steps evenly so no sliver step follows.
    pub fn clip_step(t: f64, dt: f64, t_out: f64) -> (f64, bool) {
        let rest = t_out - t;
        if dt >= rest * (1.0 - 1e-12) {
            (rest, true)
        } else if dt * 2.0 > rest {
            (rest / 2.0, false)
        } else {
            (dt, false)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_large_error_rejects_and_a_small_one_grows_the_step() {
        let c = Controller::default();
        assert!(
            matches!(c.decide(1e-3, 4e-3), Decision::Reject { dt_retry } if (dt_retry - 0.45e-3).abs() < 1e-12)
        );
        assert!(
            matches!(c.decide(1e-3, 4e-4), Decision::Accept { dt_next } if (dt_next - 0.9 * 2.5f64.sqrt() * 1e-3).abs() < 1e-15)
        );
        assert!(matches!(c.decide(1e-3, 1e-6), Decision::Accept { dt_next } if dt_next == 2e-3));
        // At Δt_min a step is accepted whatever the error.
        assert!(matches!(c.decide(1e-7, 1.0), Decision::Accept { .. }));
        // Never beyond Δt_max.
        assert!(matches!(c.decide(3.9, 1e-12), Decision::Accept { dt_next } if dt_next == 4.0));
    }

    #[test]
    fn a_failed_solve_retries_a_quarter_step_down_to_dt_min() {
        let c = Controller::default();
        assert_eq!(c.after_failure(4.0), Some(1.0));
        assert_eq!(c.after_failure(2e-7), Some(1e-7));
        assert_eq!(c.after_failure(1e-7), None);
    }

    #[test]
    fn uniform_schedule_ends_exactly_at_t_final() {
        assert_eq!(
            OutputSchedule::uniform(1.0, 0.25).times,
            vec![0.0, 0.25, 0.5, 0.75, 1.0]
        );
        assert_eq!(OutputSchedule::uniform(1.0, 0.3).times.last(), Some(&1.0));
        assert_eq!(OutputSchedule::clip_step(0.0, 0.3, 0.25), (0.25, true));
        assert_eq!(OutputSchedule::clip_step(0.0, 0.2, 0.25), (0.125, false));
    }
}
