//! What a run will cost before it runs: its steps and its wall time on one thread,
//! from rates measured on the published problem (the figures and the runs behind them:
//! docs/performance.md, section “What a run costs”).
//!
//! The model: the accepted steps to reach t follow the measured step count of the
//! level-4 run (`ch`, or `nsch` at k = 1) at the default tolerance, times a measured
//! factor per level and (tol₀/tol)^⅓ (the controller's exponent for a third-order
//! estimate); the wall time is those steps times the measured seconds per step of the
//! level and model, times a factor for the strength of the flow (a shorter coupling
//! time makes more steps solve the flow, and a larger Péclet number takes more steps),
//! plus the setup. Levels beyond the measured ones grow by the
//! measured ratio from level 4 to 5. It is an estimate to plan with and to refuse runs
//! that cannot finish, not a promise: the rates are whole-run averages of single runs.
//! Rejected: a fixed cost per run and output time, which misses that the spinodal phase
//! takes most of the steps and the late phase most of the simulated time.

use crate::config::{Model, RunConfig};
use crate::dimensionless::{Dimensionless, korteweg_n_m};

/// The estimated cost of one run on one thread.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunCost {
    /// Accepted steps.
    pub steps: f64,
    /// Wall time on one thread (s).
    pub wall_s: f64,
}

/// The tolerance the step counts below were measured at (the default `tol`).
const TOL_MEASURED: f64 = 1e-5;

/// Accepted steps to reach t (s), level 4, seed 1 of the published 1:1:15 problem, at
/// `tol` 1e-5: `nsch` at k = 1.
const STEPS_NSCH: [(f64, f64); 18] = [
    (0.001, 67.0),
    (0.01, 146.0),
    (0.1, 302.0),
    (0.2, 399.0),
    (0.5, 644.0),
    (1.0, 761.0),
    (2.0, 971.0),
    (5.0, 1275.0),
    (10.0, 1847.0),
    (20.0, 2483.0),
    (50.0, 3449.0),
    (100.0, 4341.0),
    (200.0, 5237.0),
    (500.0, 5383.0),
    (1000.0, 5510.0),
    (2000.0, 5760.0),
    (4000.0, 6260.0),
    (1e6, 6260.0 + (1e6 - 4000.0) / 4.0),
];

/// The same for `ch`.
const STEPS_CH: [(f64, f64); 18] = [
    (0.001, 57.0),
    (0.01, 124.0),
    (0.1, 255.0),
    (0.2, 338.0),
    (0.5, 543.0),
    (1.0, 638.0),
    (2.0, 817.0),
    (5.0, 1077.0),
    (10.0, 1534.0),
    (20.0, 2016.0),
    (50.0, 2795.0),
    (100.0, 3494.0),
    (200.0, 4193.0),
    (500.0, 4289.0),
    (1000.0, 4414.0),
    (2000.0, 4664.0),
    (4000.0, 5164.0),
    (1e6, 5164.0 + (1e6 - 4000.0) / 4.0),
];

/// Per level: the steps relative to level 4, the seconds per accepted step on one
/// thread of `nsch` at k = 1 and of `ch`, and the setup seconds.
const PER_LEVEL: [(u32, f64, f64, f64, f64); 3] = [
    (3, 0.46, 0.040, 0.002, 0.3),
    (4, 1.0, 0.073, 0.0113, 1.0),
    (5, 1.55, 0.64, 0.13, 5.0),
];

/// Growth per level beyond the measured ones: of the steps, and of the cost per step.
const STEPS_PER_LEVEL: f64 = 1.55;
const COST_PER_LEVEL: f64 = 8.0;

/// The largest line-tension scale whose cost was measured at level 4, on the published
/// 1:1:15 problem (beyond its Péclet number the factor below is held;
/// docs/performance.md, “What a run costs”).
pub const K_MEASURED: f64 = 424.0;

/// The line-tension scale that gives the published 1:1:15 problem (the runs the flow
/// factor was measured on) the Péclet number of `config`: Pe is linear in k, and the
/// extra steps of a strong flow follow Pe, not k (1:2:25, whose larger η_lo makes Pe 4.3
/// times smaller at the same k, took 1.5 times its k = 1 steps at k = 424 where 1:1:15
/// took 2.0 times, three-seed means at level 4). Rejected: k itself, which would put
/// 1:2:25's k = 424 runs at 3.7 times their k = 1 cost against the 3.0 measured.
pub fn equivalent_scale(config: &RunConfig) -> f64 {
    let measured = measured_problem();
    let per_k = Dimensionless::of(&measured).peclet / measured.line_tension_k();
    Dimensionless::of(config).peclet / per_k
}

/// The line-tension scale that gives the measured problem `config`'s Σ/(η_min·D), the
/// ratio of the steps' time scale ∝ 1/D to the coupling time τ_B = ν_min h²/(Σ'ε̂²) at a
/// given mesh and ε̂: how often a step solves the flow follows it, since a step of at
/// least ½ τ_B always does. It holds the smaller viscosity where Pe holds the
/// area-weighted one, so it does not see η_lo (1:2:25's flow solves grew like 1:1:15's at
/// the same k up to k = 50, 1.5–2.7×, while its Pe is 4.3 times smaller).
pub fn coupling_scale(config: &RunConfig) -> f64 {
    let drive = |c: &RunConfig| {
        let sigma = korteweg_n_m(c.line_tension_k(), c.line_tension_pn, 0.5 * c.diameter_um);
        sigma / (c.eta_lo_pa_s_m.min(c.eta_ld_pa_s_m) * c.diffusivity_cm2_s)
    };
    let measured = measured_problem();
    drive(config) / (drive(&measured) / measured.line_tension_k())
}

/// The problem the rates were measured on: the published 1:1:15 defaults with the
/// studies' η_lo = 3e-8 Pa·s·m.
fn measured_problem() -> RunConfig {
    RunConfig {
        eta_lo_pa_s_m: 3e-8,
        ..RunConfig::default()
    }
}

/// Whether an `nsch` run's flow is stronger than any whose cost was measured at level
/// 4 and up (its estimate may then be far too low).
pub fn beyond_measured(config: &RunConfig) -> bool {
    config.model == Model::Nsch
        && config.level >= 4
        && equivalent_scale(config) > K_MEASURED * (1.0 + 1e-9)
}

/// The growth of an `nsch` run's wall time over k = 1 as the product of two measured
/// growths (level 4, 1:1:15 and 1:2:25, three seeds each, their steps and flow solves
/// costed at the level-4 rates; docs/performance.md, “What a run costs”): the flow
/// solves, at the coupling scale `k_flow`, linear in log k up to FLOW_AT_50 at 50 and
/// held beyond; and the extra steps of a strong flow, at the Péclet-equivalent scale
/// `k_pe`, 1 up to 50 and linear in log k up to STEPS_AT_424 at 424, held beyond.
/// Rejected: one factor at the Péclet-equivalent scale, which underestimated 1:2:25's
/// runs at k = 3 to 50 by 1.2–1.4× (their flow solves follow k, not Pe).
fn scale_factor(k_flow: f64, k_pe: f64) -> f64 {
    const FLOW_AT_50: f64 = 2.21;
    const STEPS_AT_424: f64 = 1.68;
    let flow = 1.0 + (FLOW_AT_50 - 1.0) * k_flow.clamp(1.0, 50.0).log10() / 50f64.log10();
    let steps = 1.0
        + (STEPS_AT_424 - 1.0) * (k_pe.clamp(50.0, K_MEASURED) / 50.0).log10()
            / (K_MEASURED / 50.0).log10();
    flow * steps
}

/// Piecewise log–log interpolation of a step-count table at t.
fn steps_at(table: &[(f64, f64)], t: f64) -> f64 {
    let t = t.max(table[0].0);
    for w in table.windows(2) {
        let ((t0, s0), (t1, s1)) = (w[0], w[1]);
        if t <= t1 {
            let f = (t / t0).ln() / (t1 / t0).ln();
            return (s0.ln() + f * (s1 / s0).ln()).exp();
        }
    }
    table[table.len() - 1].1
}

/// The step factor, the seconds per step and the setup of `model` at `level`.
fn rates(model: Model, level: u32) -> (f64, f64, f64) {
    let pick = |&(_, steps, n, c, setup): &(u32, f64, f64, f64, f64)| match model {
        Model::Nsch => (steps, n, setup),
        Model::Ch => (steps, c, setup),
    };
    if let Some(row) = PER_LEVEL.iter().find(|r| r.0 == level) {
        return pick(row);
    }
    let (lo, hi) = (PER_LEVEL[0], PER_LEVEL[PER_LEVEL.len() - 1]);
    let (row, d) = if level < lo.0 {
        (lo, -((lo.0 - level) as i32))
    } else {
        (hi, (level - hi.0) as i32)
    };
    let (steps, per_step, setup) = pick(&row);
    let g = COST_PER_LEVEL.powi(d);
    (steps * STEPS_PER_LEVEL.powi(d), per_step * g, setup * g)
}

/// The estimated cost of `config`.
pub fn estimate(config: &RunConfig) -> RunCost {
    let table: &[(f64, f64)] = match config.model {
        Model::Nsch => &STEPS_NSCH,
        Model::Ch => &STEPS_CH,
    };
    let tol_factor = (TOL_MEASURED / config.tol).cbrt();
    let (level_factor, per_step, setup) = rates(config.model, config.level);
    // Steps are at least t_final/Δt_max.
    let steps = (steps_at(table, config.t_final_s) * tol_factor * level_factor)
        .max(config.t_final_s / config.dt_max_s);
    let k = match config.model {
        Model::Nsch => scale_factor(coupling_scale(config), equivalent_scale(config)),
        Model::Ch => 1.0,
    };
    RunCost {
        steps,
        wall_s: setup + steps * per_step * k,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(model: Model, level: u32, t_final_s: f64) -> RunConfig {
        RunConfig {
            model,
            level,
            t_final_s,
            ..RunConfig::default()
        }
    }

    #[test]
    fn the_estimate_reproduces_the_measured_table_and_grows_with_every_axis() {
        let c = run(Model::Nsch, 4, 50.0);
        assert!((estimate(&c).steps - 3449.0).abs() < 1e-6);
        let base = estimate(&run(Model::Nsch, 4, 1000.0));
        for bigger in [
            run(Model::Nsch, 4, 4000.0),
            run(Model::Nsch, 5, 1000.0),
            run(Model::Nsch, 7, 1000.0),
            RunConfig {
                line_tension_scale: 50.0,
                ..run(Model::Nsch, 4, 1000.0)
            },
            RunConfig {
                line_tension_scale: 424.0,
                ..run(Model::Nsch, 4, 1000.0)
            },
            RunConfig {
                tol: 1e-6,
                ..run(Model::Nsch, 4, 1000.0)
            },
        ] {
            assert!(estimate(&bigger).wall_s > base.wall_s, "{bigger:?}");
        }
        assert!(estimate(&run(Model::Ch, 4, 1000.0)).wall_s < base.wall_s);
        // The k factor: continuous at 50, the measured growths at 50 and 424, held beyond.
        let f = |k: f64| scale_factor(k, k);
        assert!((f(50.0 - 1e-9) - f(50.0 + 1e-9)).abs() < 1e-6);
        assert!((f(50.0) - 2.21).abs() < 1e-12);
        assert!((f(424.0) - 2.21 * 1.68).abs() < 1e-12);
        assert_eq!(f(424.0), f(2000.0));
        assert_eq!(f(0.1), 1.0);
        assert!(estimate(&run(Model::Nsch, 1, 1000.0)).wall_s > 0.0);
        // Past the table: the late phase at Δt_max.
        let long = estimate(&run(Model::Nsch, 4, 1e6));
        assert!(long.steps >= 1e6 / 4.0);
    }

    #[test]
    fn the_flow_factor_follows_the_coupling_time_and_the_peclet_number() {
        let at = |k: f64, eta_lo: f64, d: f64| RunConfig {
            line_tension_scale: k,
            eta_lo_pa_s_m: eta_lo,
            diffusivity_cm2_s: d,
            ..run(Model::Nsch, 4, 1000.0)
        };
        let published = measured_problem();
        // The measured problem: the equivalent scale is k.
        let e = equivalent_scale(&at(50.0, published.eta_lo_pa_s_m, 1e-5));
        assert!((e - 50.0).abs() < 1e-9, "{e}");
        // A ten times larger D makes Pe ten times smaller: the cost of k/10.
        let a = estimate(&at(424.0, published.eta_lo_pa_s_m, 1e-4)).wall_s;
        let b = estimate(&at(42.4, published.eta_lo_pa_s_m, 1e-5)).wall_s;
        assert!((a / b - 1.0).abs() < 1e-9, "{a} {b}");
        // A more viscous l_o phase: a cheaper run at the same k, and no warning at 424.
        let viscous = at(424.0, 6.5e-8, 1e-5);
        assert!(
            estimate(&viscous).wall_s < estimate(&at(424.0, published.eta_lo_pa_s_m, 1e-5)).wall_s
        );
        assert!(!beyond_measured(&viscous));
        // Below Pe's k = 50 only the flow solves grow, and they do not see η_lo.
        let slow = at(10.0, 6.5e-8, 1e-5);
        assert!((coupling_scale(&slow) - 10.0).abs() < 1e-9);
        assert!(equivalent_scale(&slow) < 10.0);
        let same = estimate(&at(10.0, published.eta_lo_pa_s_m, 1e-5)).wall_s;
        assert!((estimate(&slow).wall_s / same - 1.0).abs() < 1e-12);
        assert!(beyond_measured(&at(500.0, published.eta_lo_pa_s_m, 1e-5)));
        assert!(!beyond_measured(&RunConfig {
            level: 3,
            ..at(5000.0, published.eta_lo_pa_s_m, 1e-5)
        }));
    }

    #[test]
    fn a_short_maximum_step_bounds_the_steps_from_below() {
        let c = RunConfig {
            dt_max_s: 0.01,
            ..run(Model::Ch, 3, 1000.0)
        };
        assert!(estimate(&c).steps >= 1e5);
    }
}
