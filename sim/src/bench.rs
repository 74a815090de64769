//! `raftsweep-sim bench` and `bench-flow`: timing tables, one row per mesh level.
//!
//! `bench` times the parts of a Cahn–Hilliard step. Each level starts from the published random initial data (a = 0.29, seed 1), runs
//! the adaptive stepper for a warm-up (the first steps of spinodal decomposition),
//! then averages `attempts` step attempts (each one BDF2 solve) split into
//! assembly, factorization, Krylov solve and observables. A Laplace–Beltrami assembly
//! is timed for comparison with the reference library.

use raftsweep_solver::assembly::local;
use raftsweep_solver::discretization::{Discretization, SurfaceP1};
use raftsweep_solver::levelset::Sphere;
use raftsweep_solver::model::ch::{ChModel, ChParams, ErrorEstimate, SolveFailed};
use raftsweep_solver::observables::Observer;
use raftsweep_solver::timestep::{Controller, Decision, LocalError};
use raftsweep_solver::units::{Physical, Scaled};
use std::process::ExitCode;
use std::time::Instant;

/// One row of the benchmark table (times in ms).
#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchRow {
    pub level: u32,
    pub dofs: usize,
    pub setup_ms: f64,
    pub lb_assembly_ms: f64,
    pub one_factorization_ms: f64,
    pub assemble_ms: f64,
    pub factor_ms: f64,
    pub solve_ms: f64,
    pub attempt_ms: f64,
    pub krylov_per_solve: f64,
    pub refactors_per_attempt: f64,
    pub observe_ms: f64,
    pub precond_ms: f64,
    pub matvec_ms: f64,
    pub block_nnz: usize,
    pub factor_nnz: usize,
}

fn parse_levels(s: &str) -> anyhow::Result<Vec<u32>> {
    let bad = || anyhow::anyhow!("--levels: expected N or A..B with levels in 1..=7, got `{s}`");
    let levels: Vec<u32> = if let Some((a, b)) = s.split_once("..") {
        let (a, b): (u32, u32) = (
            a.parse().map_err(|_| bad())?,
            b.trim_start_matches('=').parse().map_err(|_| bad())?,
        );
        (a..=b).collect()
    } else {
        vec![s.parse().map_err(|_| bad())?]
    };
    if levels.is_empty() || levels.iter().any(|l| !(1..=7).contains(l)) {
        return Err(bad());
    }
    Ok(levels)
}

/// Benchmarks one level.
pub fn bench_level(level: u32, attempts: usize, disc: Discretization) -> BenchRow {
    let t0 = Instant::now();
    let fe = SurfaceP1::new(level, Sphere::unit());
    let setup_ms = t0.elapsed().as_secs_f64() * 1e3;

    // Laplace–Beltrami system assembly: mass, stiffness, stabilization, load.
    let t1 = Instant::now();
    let reps = 5;
    for _ in 0..reps {
        let mut a = fe.assembler.new_matrix();
        fe.assembler.assemble_matrix(&mut a, |t, l| {
            let (mut m, mut k, mut s) = ([[0.0; 4]; 4], [[0.0; 4]; 4], [[0.0; 4]; 4]);
            local::mass(&fe.cut, t, &mut m);
            local::stiffness(&fe.cut, t, &mut k);
            local::normal_gradient(&fe.cut, t, &mut s);
            for i in 0..4 {
                for j in 0..4 {
                    l[i][j] = m[i][j] + k[i][j] + fe.h() * s[i][j];
                }
            }
        });
        let mut b = vec![0.0; fe.n_dofs()];
        fe.assembler.assemble_vector(&mut b, |t, l| {
            local::load(
                &fe.cut,
                t,
                |q| 7.0 * fe.cut.quad.x[q].x * fe.cut.quad.x[q].y,
                l,
            )
        });
        std::hint::black_box((&a, &b));
    }
    let lb_assembly_ms = t1.elapsed().as_secs_f64() * 1e3 / reps as f64;

    let scaled = Scaled::from_physical(&Physical::published());
    let params = ChParams {
        eps: scaled.eps,
        diffusivity: scaled.diffusivity,
    };
    let mut model = ChModel::new(&fe, params, disc);
    let (c0, _) = raftsweep_solver::ic::random(&fe, 0.29, 1, 1e-3).expect("initial draw");
    let mut state = model.initial_state(c0);
    let controller = Controller::default();
    let mut memory = Default::default();
    let mut dt = 1e-6;
    // Warm-up: 30 accepted steps of the adaptive stepper.
    let mut accepted = 0;
    // The controller's number for an attempt: 0 without an estimate, NaN after a failure.
    let error_of = |attempt: Result<ErrorEstimate, SolveFailed>| match attempt {
        Ok(ErrorEstimate::Local(e)) => e,
        Ok(ErrorEstimate::FirstStep) => LocalError {
            relative: 0.0,
            order: 2,
        },
        Err(_) => LocalError {
            relative: f64::NAN,
            order: 2,
        },
    };
    while accepted < 30 {
        let err = error_of(model.attempt(&state, dt));
        match controller.decide(dt, err, &mut memory) {
            Decision::Accept { dt_next } => {
                let first = state.previous.is_none();
                model.accept(&mut state, dt);
                dt = if first { dt } else { dt_next };
                accepted += 1;
            }
            Decision::Reject { dt_retry } => dt = dt_retry,
        }
    }
    let t_one = Instant::now();
    model.force_refactor();
    let one_factorization_ms = t_one.elapsed().as_secs_f64() * 1e3;
    let (precond_ms, matvec_ms) = model.time_kernels(20);
    let (block_nnz, factor_nnz) = model.sizes();

    let timers0 = model.timers();
    let linear0 = model.linear();
    let t2 = Instant::now();
    for _ in 0..attempts {
        let err = error_of(model.attempt(&state, dt));
        match controller.decide(dt, err, &mut memory) {
            Decision::Accept { dt_next } => {
                model.accept(&mut state, dt);
                dt = dt_next;
            }
            Decision::Reject { dt_retry } => dt = dt_retry,
        }
    }
    let attempt_ms = t2.elapsed().as_secs_f64() * 1e3 / attempts as f64;
    let per = |a: f64, b: f64| (a - b) * 1e3 / attempts as f64;
    let (timers, linear) = (model.timers(), model.linear());
    let solves = (linear.solves - linear0.solves) as f64;
    let obs = Observer::new(&fe, 0.0);
    let t3 = Instant::now();
    let reps_obs = 5;
    for _ in 0..reps_obs {
        std::hint::black_box((
            obs.area_fraction(&fe, &state.c),
            obs.perimeter(&fe, &state.c, scaled.eps),
            obs.isoline_length(&fe, &state.c),
            obs.domains(&fe, &state.c),
            raftsweep_solver::observables::energy(&fe, &state.c, scaled.eps),
        ));
    }
    let observe_ms = t3.elapsed().as_secs_f64() * 1e3 / reps_obs as f64;
    BenchRow {
        level,
        dofs: fe.n_dofs(),
        setup_ms,
        lb_assembly_ms,
        one_factorization_ms,
        assemble_ms: per(timers.assemble_s, timers0.assemble_s),
        factor_ms: per(timers.factor_s, timers0.factor_s),
        solve_ms: per(timers.solve_s, timers0.solve_s),
        attempt_ms,
        krylov_per_solve: (linear.krylov_iterations - linear0.krylov_iterations) as f64 / solves,
        refactors_per_attempt: (linear.factorizations - linear0.factorizations) as f64
            / attempts as f64,
        observe_ms,
        precond_ms,
        matvec_ms,
        block_nnz,
        factor_nnz,
    }
}

/// `raftsweep-sim bench`: the step benchmark table, one row per level.
pub fn cmd_bench(
    levels: &str,
    attempts: usize,
    precision: &str,
    refactor_after: Option<usize>,
) -> anyhow::Result<ExitCode> {
    let preconditioner = match precision {
        "single" => raftsweep_solver::linalg::Precision::Single,
        "double" => raftsweep_solver::linalg::Precision::Double,
        other => anyhow::bail!("--precision: expected single or double, got `{other}`"),
    };
    let mut disc = Discretization {
        preconditioner,
        ..Discretization::default()
    };
    if let Some(k) = refactor_after {
        if k == 0 {
            anyhow::bail!("--refactor-after: must be at least 1");
        }
        disc.krylov_refactor_after = k;
    }
    let levels = parse_levels(levels)?;
    if attempts == 0 {
        anyhow::bail!("--attempts: must be at least 1");
    }
    if cfg!(debug_assertions) {
        eprintln!("warning: debug build; build with --release for meaningful timings");
    }
    println!(
        "Cahn–Hilliard step attempt (BDF1 + BDF2 solves), a = 0.29, ε = 0.1 µm, D = 1e-5 cm²/s, {} threads",
        rayon::current_num_threads()
    );
    println!(
        "times in ms, averaged over {attempts} attempts after 30 warm-up steps; preconditioner solves in {precision} precision; refactor after {} Krylov iterations\n",
        disc.krylov_refactor_after
    );
    println!(
        "| level | P1 dofs | block nnz | factor nnz | setup | LB assembly | one LDLᵀ | precond apply | mat-vec | assemble | factor (amortized) | solve | Krylov its/solve | refactors/attempt | attempt total | observables |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for level in levels {
        let r = bench_level(level, attempts, disc);
        println!(
            "| {} | {} | {} | {} | {:.1} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} | {:.2} | {:.2} | {:.2} |",
            r.level,
            r.dofs,
            r.block_nnz,
            r.factor_nnz,
            r.setup_ms,
            r.lb_assembly_ms,
            r.one_factorization_ms,
            r.precond_ms,
            r.matvec_ms,
            r.assemble_ms,
            r.factor_ms,
            r.solve_ms,
            r.krylov_per_solve,
            r.refactors_per_attempt,
            r.attempt_ms,
            r.observe_ms
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// One row of the flow benchmark: the `nsch` time loop from the published random
/// initial data (1:1:15, seed 1) to `t_final`, with the Stokes costs split by phase.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FlowBenchRow {
    pub level: u32,
    pub velocity_dofs: usize,
    pub pressure_dofs: usize,
    pub stokes_factor_nnz: usize,
    pub steps: u64,
    pub flow_solves: u64,
    pub factorizations: u64,
    /// Per assembly, without the one-time setup.
    pub assemble_ms: f64,
    /// The one-time cache of the assembly.
    pub assemble_setup_ms: f64,
    pub factorization_ms: f64,
    pub gmres_per_solve: f64,
    pub gmres_solve_ms: f64,
    pub stokes_per_step_ms: f64,
    pub ch_per_step_ms: f64,
    pub wall_s: f64,
    pub peak_rss_mib: f64,
}

/// Peak resident memory of this process (VmHWM), MiB; 0 where /proc is missing.
pub fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kib| kib / 1024.0)
}

/// Runs the `nsch` loop at `level` to `t_final` and reports where the time went.
pub fn bench_flow_level(level: u32, t_final: f64) -> anyhow::Result<FlowBenchRow> {
    let config = raftsweep_solver::config::RunConfig {
        model: raftsweep_solver::config::Model::Nsch,
        level,
        t_final_s: t_final,
        output_every_s: t_final,
        ..raftsweep_solver::config::RunConfig::default()
    };
    let mut out = raftsweep_solver::run::Collect::default();
    let s = raftsweep_solver::run::run(&config, &mut out)?;
    let f = s
        .flow
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("an nsch run records its flow"))?;
    let st = &f.stokes;
    let cp = &f.coupled;
    let per = |x: f64, n: u64| if n == 0 { 0.0 } else { 1e3 * x / n as f64 };
    let flow_s = st.assemble_s + cp.assemble_s + cp.factor_s + cp.solve_s;
    Ok(FlowBenchRow {
        level,
        velocity_dofs: s.mesh.velocity_dofs,
        pressure_dofs: s.mesh.pressure_dofs,
        stokes_factor_nnz: s.mesh.stokes_factor_nnz,
        steps: s.steps,
        flow_solves: cp.solves,
        factorizations: cp.factorizations,
        assemble_ms: per(st.assemble_s - st.assemble_setup_s, st.assemblies),
        assemble_setup_ms: 1e3 * st.assemble_setup_s,
        factorization_ms: per(cp.factor_s, cp.factorizations),
        gmres_per_solve: cp.iterations as f64 / cp.solves.max(1) as f64,
        gmres_solve_ms: per(cp.solve_s, cp.solves),
        stokes_per_step_ms: per(flow_s, s.steps),
        ch_per_step_ms: per(s.timers.step_s, s.steps),
        wall_s: s.wall_s,
        peak_rss_mib: peak_rss_mib(),
    })
}

/// `raftsweep-sim bench-flow`: the flow benchmark table.
pub fn cmd_bench_flow(levels: &str, t_final: f64) -> anyhow::Result<ExitCode> {
    let levels = parse_levels(levels)?;
    if !(t_final.is_finite() && t_final > 0.0) {
        anyhow::bail!("--t-final: must be a positive number of seconds, got {t_final}");
    }
    if cfg!(debug_assertions) {
        eprintln!("warning: debug build; build with --release for meaningful timings");
    }
    let d = Discretization::default();
    println!(
        "nsch time loop, 1:1:15 defaults, random start (seed 1), 0 → {t_final} s, {} threads; the flow solved with the step when c changes by {} or the lagged velocity moves c by {} tol·ε; coupled GMRES to {:e}, factor renewed once the iterations beyond a fresh factor's pay for one factorization, or after a solve of more than {} iterations\n",
        rayon::current_num_threads(),
        d.flow_update_tol,
        d.flow_displacement_tol,
        d.stokes_rtol,
        d.stokes_refactor_after
    );
    println!(
        "| level | velocity + pressure DOFs | coupled factor nnz | steps | coupled steps | factorizations | Stokes assembly (setup) | one factorization | GMRES its/solve | GMRES solve | flow per step | CH per step | wall | peak RSS |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for level in levels {
        let r = bench_flow_level(level, t_final)?;
        println!(
            "| {} | {} + {} | {} | {} | {} | {} | {:.0} ms ({:.0} ms) | {:.0} ms | {:.1} | {:.0} ms | {:.0} ms | {:.1} ms | {:.1} s | {:.0} MiB |",
            r.level,
            r.velocity_dofs,
            r.pressure_dofs,
            r.stokes_factor_nnz,
            r.steps,
            r.flow_solves,
            r.factorizations,
            r.assemble_ms,
            r.assemble_setup_ms,
            r.factorization_ms,
            r.gmres_per_solve,
            r.gmres_solve_ms,
            r.stokes_per_step_ms,
            r.ch_per_step_ms,
            r.wall_s,
            r.peak_rss_mib
        );
    }
    Ok(ExitCode::SUCCESS)
}
