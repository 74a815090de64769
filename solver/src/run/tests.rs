//! Tests of the run loop: conservation, energy, reproducibility, resume, outputs.

use super::*;
use crate::config::{Derived, InitialCondition, Model};
use crate::model::flow::FlowParams;
use crate::observables::Sample;
use std::ops::ControlFlow;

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

/// The biased potential of the DROPS variant, a = c₀/4 = 0.125, reaches the step and the
/// reported energy: ∫c stays put, E_CH of that potential never rises, and the energy at
/// t = 0 is that potential's energy of c⁰ (the symmetric one's differs).
#[test]
fn a_run_with_the_biased_potential_conserves_the_mean_and_dissipates_its_energy() {
    use crate::model::constitutive::Potential;
    let cfg = RunConfig {
        potential_root: 0.125,
        t_final_s: 0.05,
        output_every_s: 0.005,
        ..small()
    };
    let mut out = Collect::default();
    let s = run(&cfg, &mut out).unwrap();
    assert_eq!(s.potential, Potential::new(0.125));
    assert_eq!(s.config.potential_root, 0.125);
    assert_eq!(out.samples.len(), 11);
    assert!(s.steps > 5, "{}", s.steps);
    let a0 = out.samples[0].area_fraction;
    for w in out.samples.windows(2) {
        assert!(
            (w[1].area_fraction - a0).abs() < 1e-12,
            "drift {}",
            w[1].area_fraction - a0
        );
        assert!(
            w[1].energy_ch <= w[0].energy_ch + 1e-12 * w[0].energy_ch.abs(),
            "energy rose: {} -> {}",
            w[0].energy_ch,
            w[1].energy_ch
        );
    }
    assert!(s.area_fraction_drift < 1e-12, "{}", s.area_fraction_drift);
    let fe = SurfaceP1::new(cfg.level, Sphere::unit());
    let (c0, _) = crate::ic::random(&fe, cfg.area_fraction, cfg.seed, 1e-3).unwrap();
    let eps = cfg.scaled().eps;
    let e0 = crate::observables::energy_with_potential(&fe, &c0, eps, Potential::new(0.125));
    assert_eq!(out.samples[0].energy_ch, e0);
    assert_ne!(e0, crate::observables::energy(&fe, &c0, eps));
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
    cfg.discretization.krylov_rtol = 1e-30;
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
    let cfg = small_nsch(0.2);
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
    // The line-tension force drives a flow, solved with the steps that need it.
    assert!(last.max_speed_um_s > 1e-3, "{}", last.max_speed_um_s);
    assert!(
        s.coupled_steps > 5 && s.coupled_steps < s.steps,
        "{} of {}",
        s.coupled_steps,
        s.steps
    );
    assert!(
        last.stokes_solves > s.coupled_steps,
        "the initial solve and every coupled step"
    );
    // Every coupled step is counted under the rules that asked for it: the first step,
    // and after it at least one rule each, one alone at most once.
    let by = f.coupled_by;
    assert_eq!((by.first, by.every_step), (1, 0));
    let alone = by.alone.step_limit + by.alone.displacement + by.alone.change;
    let asked = by.asked.step_limit + by.asked.displacement + by.asked.change;
    assert!(
        alone < s.coupled_steps && s.coupled_steps - 1 <= asked,
        "{by:?}"
    );
    assert!(by.alone.step_limit <= by.asked.step_limit);
    assert!(by.alone.displacement <= by.asked.displacement);
    assert!(by.alone.change <= by.asked.change);
    // Tangential and divergence-free up to the discretization: u·n against the
    // speed, div u against the velocity gradient.
    let speed_r = last.max_speed_um_s / s.scaled.length_to_um(1.0);
    let area = s.mesh.surface_area;
    assert!(
        last.normal_velocity_l2 < 0.02 * speed_r * area.sqrt(),
        "‖u·n‖ = {} vs |u|max = {speed_r}",
        last.normal_velocity_l2
    );
    // No rigid rotation: the coupled solves stop at a residual relative to the whole
    // right-hand side (the Cahn–Hilliard rows' dominate), which leaves a rotation of
    // about 1e-4 of the flow.
    let rtol = s.config.discretization.stokes_rtol;
    assert!(
        f.max_rotation_moment < 1e-3 * speed_r * area,
        "{} vs |u|max·|Γ| = {}",
        f.max_rotation_moment,
        speed_r * area
    );
    assert!(f.max_relative_residual <= rtol);
    assert!(
        last.kinetic_energy > 0.0 && last.kinetic_energy < 1e-6 * last.energy_total,
        "inertia is negligible for lipid data"
    );
}

/// With flow, the force uses μ of the same biased potential as the step: the total
/// energy Σ'·E_CH + KE of that potential never rises, and ∫c stays put.
#[test]
fn an_nsch_run_with_the_biased_potential_never_raises_its_total_energy() {
    let cfg = RunConfig {
        potential_root: 0.125,
        ..small_nsch(0.05)
    };
    let mut out = Collect::default();
    let s = run(&cfg, &mut out).unwrap();
    assert_eq!(s.potential.root, 0.125);
    assert!(s.coupled_steps > 0);
    let a0 = out.samples[0].area_fraction;
    for w in out.samples.windows(2) {
        assert!((w[1].area_fraction - a0).abs() < 1e-12);
        assert!(
            w[1].energy_total <= w[0].energy_total + 1e-12 * w[0].energy_total.abs(),
            "total energy rose: {} -> {}",
            w[0].energy_total,
            w[1].energy_total
        );
    }
    assert!(out.samples.last().unwrap().max_speed_um_s > 0.0);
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
    let (lagged_solves, exact_solves) = (
        s_lagged.flow.unwrap().coupled.solves,
        s_exact.flow.unwrap().coupled.solves,
    );
    assert!(
        lagged_solves * 3 < exact_solves,
        "{lagged_solves} against {exact_solves}"
    );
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

/// Fixed steps of 10 s from six rafts at level 3, far beyond the coupling time τ_B (1.16
/// s at the published line tension, 2.7 ms at 424 times it): the coupled step (the
/// transport with the new velocity, `model::coupled`) lets the total energy fall at every
/// step and keeps ∫c exact at both (docs/numerics.md, section “Flow coupling”).
#[test]
fn the_coupled_step_keeps_steps_far_beyond_the_coupling_time_stable() {
    for scale in [1.0, 424.0] {
        let cfg = RunConfig {
            model: Model::Nsch,
            level: 3,
            initial_condition: InitialCondition::Rafts { k: 6 },
            t_final_s: 100.0,
            output_every_s: 10.0,
            dt_initial_s: 10.0,
            dt_min_s: 10.0,
            dt_max_s: 10.0,
            line_tension_scale: scale,
            ..RunConfig::default()
        };
        let mut out = Collect::default();
        let s = run(&cfg, &mut out).unwrap();
        let scaled = cfg.scaled();
        let params = FlowParams::from_scaled(&scaled, false);
        let tau_b = crate::model::flow::coupling_time(&params, s.mesh.h, scaled.eps);
        assert!(
            cfg.dt_min_s > 8.0 * tau_b,
            "Δt = {} s, τ_B = {tau_b} s",
            cfg.dt_min_s
        );
        assert_eq!((s.steps, s.coupled_steps), (10, 10));
        for w in out.samples.windows(2) {
            assert!(
                w[1].energy_total < w[0].energy_total,
                "k = {scale}: {:?}",
                out.samples
                    .iter()
                    .map(|s| s.energy_total)
                    .collect::<Vec<_>>()
            );
        }
        assert!(s.area_fraction_drift < 1e-10, "{}", s.area_fraction_drift);
    }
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
fn outputs_are_emitted_at_the_requested_times() {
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

/// Outputs come from the steps' dense output and never shorten a step: a run with more
/// output times gives the same values at the times both have, bit for bit, with and
/// without the flow.
#[test]
fn adding_output_times_changes_no_other_output() {
    for base in [small(), small_nsch(0.05)] {
        let with = |times: Vec<f64>| {
            let mut out = Collect::default();
            let cfg = RunConfig {
                output_times_s: Some(times),
                ..base.clone()
            };
            run(&cfg, &mut out).unwrap();
            out.samples
        };
        let t_final = base.t_final_s;
        let sparse = with(vec![0.3 * t_final, 0.6 * t_final]);
        let mut times: Vec<f64> = (1..40).map(|k| k as f64 * t_final / 41.0).collect();
        times.extend([0.3 * t_final, 0.6 * t_final]);
        times.sort_by(f64::total_cmp);
        let dense = with(times);
        let kept: Vec<Sample> = dense
            .into_iter()
            .filter(|d| sparse.iter().any(|s| s.t_s == d.t_s))
            .collect();
        assert_eq!(kept.len(), 4);
        assert_same_series(&sparse, &kept);
    }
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
