//! Adaptive time-step control and dense output of the variable-step BDF2 integrator
//! (docs/numerics.md, section “Time-step control”).
//!
//! Each step is solved once, by variable-step BDF2 (the first step of a run by BDF1).
//! Its local error is estimated from the difference between the new solution and an
//! explicit predictor through the previous solutions (Milne's device, as in the BDF
//! codes DASSL and CVODE): the quadratic extrapolation through c^{n−2}, c^{n−1}, cⁿ has
//! the error −P/6·c''' at t_{n+1}, P = τ(τ+τ₁)(τ+τ₁+τ₂), BDF2 the local error
//! A/6·c''' with A = τ³(1+r)²/(r(1+2r)), r = τ/τ₁, so
//!
//!   e = A/(A + P) · ‖c_{n+1} − c_pred‖ / ‖c_{n+1}‖   (2/11 at constant steps),
//!
//! estimates the error of the solution that is kept, at no extra solve. The second step,
//! with one earlier solution only, uses the linear extrapolation c* (whose error is
//! τ(τ+τ₁)/2·c''): e = r/(1+r)·‖c_{n+1} − c*‖/‖c_{n+1}‖ estimates the first-order error
//! τ²/2·c'', a bound on BDF2's. Then
//!
//!   Δt_new = s (tol/e)^{1/(p+1)} Δt,   p = 3 (2 for the first-order estimate), s = 0.7,
//!
//! clamped to [Δt_min, Δt_max] and to at most twice Δt (never more than Δt right after a
//! rejection); a step with e > tol is redone with Δt_new unless it is at Δt_min. Rejected: solving each step twice, by BDF1 and BDF2,
//! and controlling their difference: it costs a second solve and factorization per step,
//! and the difference measures BDF1's splitting error (its linearization c* = cⁿ), not
//! the kept solution's; docs/numerics.md gives the measurements.
//!
//! Output times do not steer the steps: observables at t ∈ (t_n, t_{n+1}] are evaluated
//! on the quadratic through (t_{n−1}, c^{n−1}), (t_n, cⁿ), (t_{n+1}, c^{n+1}) — the
//! polynomial whose derivative at t_{n+1} is BDF2's, with the accuracy of the step
//! ([`Interpolant`]). Adding or removing an output time changes no other value.

use serde::{Deserialize, Serialize};

/// Controller settings (all times in seconds).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Controller {
    pub tol: f64,
    pub dt_min: f64,
    pub dt_max: f64,
    /// Safety factor s = 0.7.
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
            safety: 0.7,
            max_growth: 2.0,
        }
    }
}

/// An estimate of a step's local error, relative to the solution, and the power of Δt it
/// scales with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalError {
    pub relative: f64,
    /// p with e ∝ Δt^p: 3 for BDF2's own error, 2 for the first-order bound.
    pub order: u32,
}

/// What the controller decided about an attempted step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Decision {
    Accept { dt_next: f64 },
    Reject { dt_retry: f64 },
}

/// What the controller remembers between steps: whether the last attempt was rejected.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ControllerMemory {
    rejected: bool,
}

impl ControllerMemory {
    /// Records a rejection for another reason than the error estimate (the energy test).
    pub fn reject(&mut self) {
        self.rejected = true;
    }
}

impl Controller {
    /// Decision for a step of size `dt` with error estimate `err`, updating `memory`:
    /// Δt_new = s (tol/e)^{1/(p+1)} Δt, and no growth on the step after a rejection.
    ///
    /// The exponent 1/(p+1) rather than 1/p and s = 0.7 because the estimate grows
    /// faster than Δt^p when Δt changes (BDF2's parasitic root, excited by the change,
    /// shows in the predictor): with 1/p and s = 0.9 about one step in seven was
    /// rejected. Rejected: Gustafsson's predictive controller and Söderlind's H211b
    /// filter, which left the rejections as they were (docs/numerics.md, section
    /// “Time-step control”).
    pub fn decide(&self, dt: f64, err: LocalError, memory: &mut ControllerMemory) -> Decision {
        let p = f64::from(err.order.max(1));
        let ratio = err.relative / self.tol;
        let (safety, max_growth) = (self.safety, self.max_growth);
        let mut factor = if ratio > 0.0 {
            safety * ratio.powf(-1.0 / (p + 1.0))
        } else {
            max_growth
        };
        let accept = !(ratio > 1.0) || !self.above_min(dt);
        if accept && memory.rejected {
            factor = factor.min(1.0);
        }
        memory.rejected = !accept;
        let proposed = (factor.clamp(0.2, max_growth) * dt).clamp(self.dt_min, self.dt_max);
        if accept {
            Decision::Accept { dt_next: proposed }
        } else {
            Decision::Reject { dt_retry: proposed }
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

    /// The step toward the final time `t_final` from `t`: lands exactly on it, and
    /// splits a remainder below two steps evenly so no sliver step follows. Only the
    /// final time is landed on; outputs come from the [`Interpolant`].
    pub fn toward(t: f64, dt: f64, t_final: f64) -> (f64, bool) {
        let rest = t_final - t;
        if dt >= rest * (1.0 - 1e-12) {
            (rest, true)
        } else if dt * 2.0 > rest {
            (rest / 2.0, false)
        } else {
            (dt, false)
        }
    }
}

/// Lagrange weights of the values at `nodes` for the polynomial through them at `t`.
fn lagrange<const N: usize>(nodes: [f64; N], t: f64) -> [f64; N] {
    std::array::from_fn(|i| {
        (0..N)
            .filter(|&j| j != i)
            .map(|j| (t - nodes[j]) / (nodes[i] - nodes[j]))
            .product()
    })
}

/// The explicit predictor of the new solution and the factor that turns the distance
/// between it and the new solution into BDF2's local error (module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Predictor {
    /// Weights of cⁿ, c^{n−1}, c^{n−2} (the last 0 for the linear predictor).
    pub weights: [f64; 3],
    /// e = scale·‖c_{n+1} − c_pred‖/‖c_{n+1}‖.
    pub scale: f64,
    pub order: u32,
}

impl Predictor {
    /// For a step of `tau` after steps of `tau1` (to cⁿ from c^{n−1}) and, when known,
    /// `tau2` (to c^{n−1} from c^{n−2}).
    pub fn new(tau: f64, tau1: f64, tau2: Option<f64>) -> Self {
        let r = tau / tau1;
        match tau2 {
            Some(tau2) => {
                let [w0, w1, w2] = lagrange([0.0, -tau1, -tau1 - tau2], tau);
                let a = tau.powi(3) * (1.0 + r).powi(2) / (r * (1.0 + 2.0 * r));
                let p = tau * (tau + tau1) * (tau + tau1 + tau2);
                Self {
                    weights: [w0, w1, w2],
                    scale: a / (p + a),
                    order: 3,
                }
            }
            None => Self {
                weights: [1.0 + r, -r, 0.0],
                scale: r / (1.0 + r),
                order: 2,
            },
        }
    }
}

/// The dense output of one accepted step: c (or μ) at t ∈ [t_n, t_{n+1}] from the values
/// at up to three step times, newest first.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interpolant {
    /// t_{n+1}, t_n and (when a step before exists) t_{n−1}.
    times: [f64; 3],
    quadratic: bool,
}

impl Interpolant {
    /// The quadratic through the step's end, its start and the step before it, or the
    /// line through the first step's two ends.
    pub fn new(t_new: f64, t_old: f64, t_older: Option<f64>) -> Self {
        Self {
            times: [t_new, t_old, t_older.unwrap_or(f64::NAN)],
            quadratic: t_older.is_some(),
        }
    }

    /// Weights of the values at t_{n+1}, t_n, t_{n−1} at time `t`.
    pub fn weights(&self, t: f64) -> [f64; 3] {
        let [a, b, c] = self.times;
        if t == a {
            return [1.0, 0.0, 0.0];
        }
        if self.quadratic {
            lagrange([a, b, c], t)
        } else {
            let [wa, wb] = lagrange([a, b], t);
            [wa, wb, 0.0]
        }
    }

    /// Σ w_k v_k into `out`, with the values at t_{n+1}, t_n and t_{n−1}.
    pub fn eval(&self, t: f64, values: [&[f64]; 3], out: &mut [f64]) {
        let w = self.weights(t);
        for (i, o) in out.iter_mut().enumerate() {
            let mut v = w[0] * values[0][i] + w[1] * values[1][i];
            if w[2] != 0.0 {
                v += w[2] * values[2][i];
            }
            *o = v;
        }
    }
}

/// The output grid: t = 0, every, 2·every, …, plus t_final itself.
#[derive(Clone, Debug)]
pub struct OutputSchedule {
    pub times: Vec<f64>,
}

impl OutputSchedule {
    pub fn uniform(t_final: f64, every: f64) -> Self {
        Self {
            times: raftsweep_contract::config::uniform_output_times(t_final, every),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(relative: f64, order: u32) -> LocalError {
        LocalError { relative, order }
    }

    #[test]
    fn a_large_error_rejects_and_a_small_one_grows_the_step() {
        let c = Controller::default();
        let fresh = || ControllerMemory::default();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12 * b;
        // Second order: Δt·0.7·(tol/e)^{1/3}.
        assert!(
            matches!(c.decide(1e-3, err(4e-3, 2), &mut fresh()), Decision::Reject { dt_retry } if close(dt_retry, 0.7 * 0.25f64.cbrt() * 1e-3))
        );
        assert!(
            matches!(c.decide(1e-3, err(4e-4, 2), &mut fresh()), Decision::Accept { dt_next } if close(dt_next, 0.7 * 2.5f64.cbrt() * 1e-3))
        );
        // Third order: the fourth root.
        assert!(
            matches!(c.decide(1e-3, err(8e-3, 3), &mut fresh()), Decision::Reject { dt_retry } if close(dt_retry, 0.7 * 0.125f64.powf(0.25) * 1e-3))
        );
        assert!(
            matches!(c.decide(1e-3, err(1e-9, 3), &mut fresh()), Decision::Accept { dt_next } if dt_next == 2e-3)
        );
        // At Δt_min a step is accepted whatever the error.
        assert!(matches!(
            c.decide(1e-7, err(1.0, 3), &mut fresh()),
            Decision::Accept { .. }
        ));
        // Never beyond Δt_max.
        assert!(
            matches!(c.decide(3.9, err(1e-12, 3), &mut fresh()), Decision::Accept { dt_next } if dt_next == 4.0)
        );
    }

    /// After a rejection the next accepted step does not grow.
    #[test]
    fn the_step_after_a_rejection_does_not_grow() {
        let c = Controller::default();
        let mut m = ControllerMemory::default();
        assert!(matches!(
            c.decide(1e-3, err(2e-3, 3), &mut m),
            Decision::Reject { .. }
        ));
        assert!(
            matches!(c.decide(0.8e-3, err(1e-5, 3), &mut m), Decision::Accept { dt_next } if dt_next == 0.8e-3)
        );
        assert!(
            matches!(c.decide(0.8e-3, err(1e-5, 3), &mut m), Decision::Accept { dt_next } if dt_next > 1e-3)
        );
    }

    #[test]
    fn a_failed_solve_retries_a_quarter_step_down_to_dt_min() {
        let c = Controller::default();
        assert_eq!(c.after_failure(4.0), Some(1.0));
        assert_eq!(c.after_failure(2e-7), Some(1e-7));
        assert_eq!(c.after_failure(1e-7), None);
    }

    #[test]
    fn the_last_step_lands_on_the_final_time_without_a_sliver() {
        assert_eq!(Controller::toward(0.0, 0.3, 0.25), (0.25, true));
        assert_eq!(Controller::toward(0.0, 0.2, 0.25), (0.125, false));
        assert_eq!(Controller::toward(0.0, 0.1, 0.25), (0.1, false));
        assert_eq!(
            OutputSchedule::uniform(1.0, 0.25).times,
            vec![0.0, 0.25, 0.5, 0.75, 1.0]
        );
    }

    /// The quadratic predictor is exact for quadratics, and its scale turns the
    /// distance to BDF2's solution into BDF2's local error: for y = t³ the exact
    /// solution, the predictor and BDF2 differ by c''' terms only.
    #[test]
    fn the_predictor_recovers_the_bdf2_local_error_of_a_cubic() {
        let (tau, tau1, tau2) = (0.3, 0.2, 0.25);
        let y = |t: f64| t * t * t;
        let dy = |t: f64| 3.0 * t * t;
        let t = 1.0;
        let p = Predictor::new(tau, tau1, Some(tau2));
        let pred =
            p.weights[0] * y(t) + p.weights[1] * y(t - tau1) + p.weights[2] * y(t - tau1 - tau2);
        // The quadratic part is reproduced exactly.
        let q = |t: f64| 2.0 + t - 0.5 * t * t;
        let pq =
            p.weights[0] * q(t) + p.weights[1] * q(t - tau1) + p.weights[2] * q(t - tau1 - tau2);
        assert!((pq - q(t + tau)).abs() < 1e-13);
        // One BDF2 step for y' = f(t) (exact data): α0 y1 = (1+r) yn − r²/(1+r) yn−1 + τ f(t+τ).
        let r = tau / tau1;
        let a0 = (1.0 + 2.0 * r) / (1.0 + r);
        let y1 = ((1.0 + r) * y(t) - r * r / (1.0 + r) * y(t - tau1) + tau * dy(t + tau)) / a0;
        let lte = (y1 - y(t + tau)).abs();
        let estimate = p.scale * (y1 - pred).abs();
        assert!((estimate / lte - 1.0).abs() < 1e-9, "{estimate} vs {lte}");
        // The linear predictor's scale gives the first-order error τ²/2·y''.
        let l = Predictor::new(tau, tau1, None);
        let lin = l.weights[0] * q(t) + l.weights[1] * q(t - tau1);
        let first_order = 0.5 * tau * tau * 1.0; // |q''| = 1
        assert!((l.scale * (q(t + tau) - lin).abs() / first_order - 1.0).abs() < 1e-12);
    }

    #[test]
    fn the_interpolant_passes_through_its_nodes_and_is_exact_for_quadratics() {
        let q = |t: f64| 1.0 - 2.0 * t + 3.0 * t * t;
        let it = Interpolant::new(1.0, 0.7, Some(0.2));
        let values = [vec![q(1.0)], vec![q(0.7)], vec![q(0.2)]];
        let mut out = [0.0];
        for t in [0.7, 0.8, 0.95, 1.0] {
            it.eval(t, [&values[0], &values[1], &values[2]], &mut out);
            assert!((out[0] - q(t)).abs() < 1e-13, "{t}");
        }
        assert_eq!(it.weights(1.0), [1.0, 0.0, 0.0]);
        let line = Interpolant::new(1.0, 0.5, None);
        line.eval(0.75, [&[2.0], &[1.0], &[]], &mut out);
        assert_eq!(out[0], 1.5);
    }
}
