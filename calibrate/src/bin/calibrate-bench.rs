//! The calibration machinery on the synthetic stand-in (`raftsweep_calibrate::synthetic`,
//! not physics), in markdown tables: egobox's batch Bayesian optimization against
//! argmin's Nelder–Mead on the two-parameter recovery problem, the budget the Bayesian
//! optimizer needs by number of free parameters (Nelder–Mead alongside, in runs of twice
//! the budget), and the objective's seed noise. Every number is computed here; `--quick`
//! shrinks the study to a smoke run (2 truths, 1 optimizer seed, 5 seed sets).
//!
//! Nelder–Mead works in the unit cube from a seeded random start with an initial simplex
//! of edge 0.25; a point outside the cube is evaluated at its clamped image plus
//! 100 × (squared distance outside), and a repeated clamped point costs no new run. Its
//! region is computed like the optimizer's, from the points it evaluated.
//!
//! Run: `cargo run --release -p raftsweep-calibrate --bin calibrate-bench [-- --quick]`.
//!
//! Definitions. A run succeeds when its best point (lowest J) is within a factor 1.5 of the
//! truth in every free parameter and the region (z = 2) contains the truth. "Evaluations
//! to ×1.5": the number of evaluated points (in the order they finished) after which the
//! best point so far is within ×1.5 of the truth in every free parameter and stays so to
//! the end of the run; a run that never gets there counts as beyond the budget.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Instant;

use argmin::core::{CostFunction, Error, Executor};
use argmin::solver::neldermead::NelderMead;
use raftsweep_calibrate::objective::Target;
use raftsweep_calibrate::propose::{Evaluated, initial_design_size};
use raftsweep_calibrate::region::{DEFAULT_Z, region};
use raftsweep_calibrate::synthetic::{Param, Problem, StandIn, TRUTH, calibrate, target};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The calibration's seeds, as the service would run them at every point.
const SEEDS: [u64; 5] = [1, 2, 3, 4, 5];
const BUDGET: usize = 40;
const BATCH: usize = 4;
const FACTOR: f64 = 1.5;

struct Settings {
    truths: usize,
    optimizer_seeds: u64,
    seed_sets: usize,
}

/// Truths spread over the box: a Latin arrangement in unit coordinates of (k, D, η_lo),
/// away from the bounds.
fn truths(n: usize) -> Vec<StandIn> {
    let ku = [0.15, 0.25, 0.35, 0.45, 0.55, 0.65, 0.75, 0.85];
    let du = [0.55, 0.15, 0.85, 0.35, 0.75, 0.25, 0.65, 0.45];
    let eu = [0.4, 0.7, 0.3, 0.6, 0.2, 0.8, 0.5, 0.35];
    let all = Problem {
        free: vec![Param::K, Param::D, Param::EtaLo],
        base: TRUTH,
    };
    let space = all.space();
    (0..n.min(8))
        .map(|i| all.params(&space.from_unit(&[ku[i], du[i], eu[i]])))
        .collect()
}

/// The user's vesicles of truth `i`: seeds the calibration never runs.
fn truth_seeds(i: usize) -> Vec<u64> {
    (0..5).map(|j| 1000 + 10 * i as u64 + j).collect()
}

/// How a run ended.
struct Outcome {
    success: bool,
    close: bool,
    in_region: bool,
    /// Evaluations after which the incumbent stays within ×1.5 (None: never).
    to_factor: Option<usize>,
    final_error: f64,
    evaluations: usize,
}

fn outcome(problem: &Problem, truth: &StandIn, evaluated: &[Evaluated]) -> Outcome {
    let Some(r) = region(evaluated, DEFAULT_Z) else {
        return Outcome {
            success: false,
            close: false,
            in_region: false,
            to_factor: None,
            final_error: f64::INFINITY,
            evaluations: evaluated.len(),
        };
    };
    let best = &evaluated[r.best];
    let final_error = problem.error_factor(&best.x, truth);
    let in_region = problem
        .free
        .iter()
        .enumerate()
        .all(|(j, p)| r.lower[j] <= p.get(truth) && p.get(truth) <= r.upper[j]);
    let mut incumbent = f64::INFINITY;
    let mut to_factor = None;
    for (i, e) in evaluated.iter().enumerate() {
        if e.objective < incumbent {
            incumbent = e.objective;
            let close = problem.error_factor(&e.x, truth) <= FACTOR;
            to_factor = match (close, to_factor) {
                (true, None) => Some(i + 1),
                (true, kept) => kept,
                (false, _) => None,
            };
        }
    }
    let close = final_error <= FACTOR;
    Outcome {
        success: close && in_region,
        close,
        in_region,
        to_factor,
        final_error,
        evaluations: evaluated.len(),
    }
}

/// Nelder–Mead's cost: J at the point clamped into the unit cube plus a quadratic penalty
/// on the distance outside it; every new clamped point is one evaluation (a solver run),
/// and the run stops with an error at the budget.
struct NmCost<'a> {
    problem: &'a Problem,
    target: &'a Target,
    budget: usize,
    evaluated: Rc<RefCell<Vec<Evaluated>>>,
}

impl CostFunction for NmCost<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, u: &Vec<f64>) -> Result<f64, Error> {
        let clamped: Vec<f64> = u.iter().map(|v| v.clamp(0.0, 1.0)).collect();
        let outside: f64 = u.iter().zip(&clamped).map(|(a, b)| (a - b).powi(2)).sum();
        let x = self.problem.space().from_unit(&clamped);
        let mut evaluated = self.evaluated.borrow_mut();
        if let Some(e) = evaluated.iter().find(|e| e.x == x) {
            return Ok(e.objective + 100.0 * outside);
        }
        if evaluated.len() >= self.budget {
            return Err(Error::msg("budget exhausted"));
        }
        let e = self.problem.evaluate(&x, &SEEDS, self.target);
        let j = e.objective;
        evaluated.push(e);
        Ok(j + 100.0 * outside)
    }
}

/// A Nelder–Mead run from a seeded random start in [0.1, 0.9]^d with an initial simplex
/// of edge 0.25 (stepping inwards).
fn nelder_mead(problem: &Problem, target: &Target, seed: u64, budget: usize) -> Vec<Evaluated> {
    let d = problem.free.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x4E4D);
    let x0: Vec<f64> = (0..d).map(|_| 0.1 + 0.8 * rng.random::<f64>()).collect();
    let mut simplex = vec![x0.clone()];
    for i in 0..d {
        let mut v = x0.clone();
        v[i] += if v[i] + 0.25 <= 1.0 { 0.25 } else { -0.25 };
        simplex.push(v);
    }
    let evaluated = Rc::new(RefCell::new(Vec::new()));
    let cost = NmCost {
        problem,
        target,
        budget,
        evaluated: Rc::clone(&evaluated),
    };
    let solver = NelderMead::new(simplex);
    let solver = match solver.with_sd_tolerance(1e-10) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("Nelder-Mead: {e}");
            return Vec::new();
        }
    };
    let result = Executor::new(cost, solver)
        .configure(|state| state.max_iters(10 * budget as u64))
        .run();
    // The budget ends the run with an error by design; anything else is reported.
    if let Err(e) = result
        && e.to_string() != "budget exhausted"
    {
        eprintln!("Nelder-Mead stopped: {e}");
    }
    evaluated.take()
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Evaluations to ×1.5 as printed: beyond the budget as "> 40".
fn evals(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.0}")
    } else {
        format!("> {BUDGET}")
    }
}

fn percent(k: usize, n: usize) -> String {
    format!("{:.0} % ({k}/{n})", 100.0 * k as f64 / n.max(1) as f64)
}

struct Summary {
    runs: usize,
    success: usize,
    close: usize,
    in_region: usize,
    to_factor: Vec<f64>,
    errors: Vec<f64>,
    evaluations: Vec<f64>,
    seconds: f64,
}

fn summarize(outcomes: &[Outcome], seconds: f64) -> Summary {
    Summary {
        runs: outcomes.len(),
        success: outcomes.iter().filter(|o| o.success).count(),
        close: outcomes.iter().filter(|o| o.close).count(),
        in_region: outcomes.iter().filter(|o| o.in_region).count(),
        to_factor: outcomes
            .iter()
            .map(|o| o.to_factor.map_or(f64::INFINITY, |n| n as f64))
            .collect(),
        errors: outcomes.iter().map(|o| o.final_error).collect(),
        evaluations: outcomes.iter().map(|o| o.evaluations as f64).collect(),
        seconds,
    }
}

/// Runs `method` with `budget` over the truths and optimizer seeds on `free`; the
/// outcomes after the first `at` points to finish, and after all.
fn study(
    free: &[Param],
    settings: &Settings,
    budget: usize,
    at: usize,
    method: impl Fn(&Problem, &Target, u64, usize) -> Vec<Evaluated>,
) -> (Summary, Summary) {
    let start = Instant::now();
    let (mut early, mut all) = (Vec::new(), Vec::new());
    for (i, truth) in truths(settings.truths).iter().enumerate() {
        let problem = Problem {
            free: free.to_vec(),
            base: *truth,
        };
        let target = target(truth, &truth_seeds(i));
        for seed in 0..settings.optimizer_seeds {
            let evaluated = method(&problem, &target, seed, budget);
            early.push(outcome(
                &problem,
                truth,
                &evaluated[..at.min(evaluated.len())],
            ));
            all.push(outcome(&problem, truth, &evaluated));
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    (summarize(&early, seconds), summarize(&all, seconds))
}

fn egobox(problem: &Problem, target: &Target, seed: u64, budget: usize) -> Vec<Evaluated> {
    match calibrate(problem, target, &SEEDS, budget, BATCH, seed) {
        Ok(e) => e,
        Err(e) => {
            eprintln!("egobox run failed: {e}");
            Vec::new()
        }
    }
}

fn table_methods(settings: &Settings) {
    println!(
        "## 1. Bayesian optimization (egobox, batch {BATCH}) vs Nelder–Mead (argmin), k and D free\n"
    );
    println!(
        "{} truths × {} optimizer seeds, budget {BUDGET} points × {} seeds, observations from 5 other seeds per truth.\n",
        settings.truths,
        settings.optimizer_seeds,
        SEEDS.len()
    );
    println!(
        "| method | success (×{FACTOR} and truth in region) | best within ×{FACTOR} | truth in region | median evaluations to ×{FACTOR} | median final error factor | max final error factor | median evaluations used | wall time |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let free = [Param::K, Param::D];
    for (name, (s, _)) in [
        (
            "egobox GP-BO, batch 4",
            study(&free, settings, BUDGET, BUDGET, egobox),
        ),
        (
            "Nelder–Mead, sequential",
            study(&free, settings, BUDGET, BUDGET, nelder_mead),
        ),
    ] {
        println!(
            "| {name} | {} | {} | {} | {} | {:.3} | {:.3} | {:.0} | {:.1} s |",
            percent(s.success, s.runs),
            percent(s.close, s.runs),
            percent(s.in_region, s.runs),
            evals(median(s.to_factor.clone())),
            median(s.errors.clone()),
            s.errors.iter().copied().fold(1.0, f64::max),
            median(s.evaluations.clone()),
            s.seconds
        );
    }
    println!();
}

fn table_budget(settings: &Settings) {
    let long = 2 * BUDGET;
    println!("## 2. Budget by number of free parameters\n");
    println!(
        "The others held at each truth's values; runs of {long} points, scored after the first {BUDGET} to finish and after all {long}. egobox with batch {BATCH}; Nelder–Mead (sequential) for comparison.\n"
    );
    println!(
        "| free parameters | method | initial design | median evaluations to ×{FACTOR} | max evaluations to ×{FACTOR} | within ×{FACTOR} at {BUDGET} | success at {BUDGET} (and truth in region) | within ×{FACTOR} at {long} | success at {long} | wall time |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for free in [
        vec![Param::K],
        vec![Param::K, Param::D],
        vec![Param::K, Param::D, Param::EtaLo],
    ] {
        let names: Vec<&str> = free.iter().map(|p| p.name()).collect();
        for (method, design, (early, all)) in [
            (
                "egobox",
                initial_design_size(free.len()).to_string(),
                study(&free, settings, long, BUDGET, egobox),
            ),
            (
                "Nelder–Mead",
                format!("simplex of {}", free.len() + 1),
                study(&free, settings, long, BUDGET, nelder_mead),
            ),
        ] {
            let fmt_evals = |v: f64| {
                if v.is_finite() {
                    format!("{v:.0}")
                } else {
                    format!("> {long}")
                }
            };
            println!(
                "| {} ({}) | {method} | {design} | {} | {} | {} | {} | {} | {} | {:.1} s |",
                free.len(),
                names.join(", "),
                fmt_evals(median(all.to_factor.clone())),
                fmt_evals(all.to_factor.iter().copied().fold(0.0, f64::max)),
                percent(early.close, early.runs),
                percent(early.success, early.runs),
                percent(all.close, all.runs),
                percent(all.success, all.runs),
                all.seconds
            );
        }
    }
    println!();
}

/// `count` disjoint seed sets of `m` seeds (none of them a truth seed).
fn seed_sets(m: usize, count: usize) -> Vec<Vec<u64>> {
    (0..count)
        .map(|i| (0..m).map(|j| 1 + (i * m + j) as u64).collect())
        .collect()
}

fn table_noise(settings: &Settings) {
    println!("## 3. The objective's seed noise at the truth (k = 10, D = 1e-5 cm²/s)\n");
    let problem = Problem {
        free: vec![Param::K, Param::D],
        base: TRUTH,
    };
    let target = target(&TRUTH, &truth_seeds(0));
    let at = [TRUTH.k, TRUTH.d_cm2_s];
    println!(
        "Over {} disjoint seed sets each: the jackknife SE of J, and the spread of J itself across the sets (what the SE estimates).\n",
        settings.seed_sets
    );
    println!("| seeds | mean J | median jackknife SE | SD of J across seed sets |");
    println!("|---|---|---|---|");
    for m in [3, 5, 10] {
        let (mut js, mut ses) = (Vec::new(), Vec::new());
        for set in seed_sets(m, settings.seed_sets) {
            if let Some(o) = problem.objective(&at, &set, &target) {
                js.push(o.value);
                ses.push(o.std_error.unwrap_or(f64::NAN));
            }
        }
        let mean = js.iter().sum::<f64>() / js.len().max(1) as f64;
        let sd = (js.iter().map(|j| (j - mean).powi(2)).sum::<f64>()
            / (js.len().max(2) - 1) as f64)
            .sqrt();
        println!("| {m} | {mean:.3} | {:.3} | {sd:.3} |", median(ses));
    }
    println!();
    println!(
        "Smallest factor f (on a grid of 1.05^i) at which a point with k·f or k/f (resp. D) is told apart from the truth with 5 seeds, J_f − J_truth > 2·√(SE_f² + SE_truth²); median [min–max] over the seed sets; \"same seeds\": both points run with one seed set (as the service runs a calibration), \"independent\": each with its own.\n"
    );
    println!("| parameter | direction | same seeds | independent seeds |");
    println!("|---|---|---|---|");
    let grid: Vec<f64> = (1..=45).map(|i| 1.05f64.powi(i)).collect(); // up to ×9
    let sets = seed_sets(5, settings.seed_sets + 1);
    for (j, name) in [(0usize, "k"), (1usize, "D")] {
        for (dir, label) in [(1.0, "×f"), (-1.0, "/f")] {
            let mut cells = Vec::new();
            for independent in [false, true] {
                let mut found = Vec::new();
                for (s, set) in sets.iter().enumerate().take(settings.seed_sets) {
                    let other = if independent { &sets[s + 1] } else { set };
                    let Some(t) = problem.objective(&at, set, &target) else {
                        continue;
                    };
                    let f = grid.iter().copied().find(|&f| {
                        let mut x = at;
                        x[j] *= f.powf(dir);
                        problem.objective(&x, other, &target).is_some_and(|o| {
                            let se2 = o.std_error.unwrap_or(0.0).powi(2)
                                + t.std_error.unwrap_or(0.0).powi(2);
                            o.value - t.value > 2.0 * se2.sqrt()
                        })
                    });
                    found.push(f.unwrap_or(f64::INFINITY));
                }
                let lo = found.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = found.iter().copied().fold(0.0, f64::max);
                cells.push(format!("{:.2} [{lo:.2}–{hi:.2}]", median(found)));
            }
            println!("| {name} | {label} | {} | {} |", cells[0], cells[1]);
        }
    }
    println!();
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let quick = args.iter().skip(1).any(|a| a == "--quick");
    if let Some(bad) = args.iter().skip(1).find(|a| *a != "--quick") {
        eprintln!("unknown argument {bad}; usage: calibrate-bench [--quick]");
        std::process::exit(2);
    }
    let settings = if quick {
        Settings {
            truths: 2,
            optimizer_seeds: 1,
            seed_sets: 5,
        }
    } else {
        Settings {
            truths: 8,
            optimizer_seeds: 5,
            seed_sets: 20,
        }
    };
    println!("# Calibration bench on the synthetic stand-in (not physics)\n");
    println!("Command: `{}`\n", args.join(" "));
    let truths = truths(settings.truths);
    println!("Truths (k, D cm²/s, η_lo Pa·s·m):");
    for (i, t) in truths.iter().enumerate() {
        println!(
            "{}. ({:.3}, {:.3e}, {:.3e}), observation seeds {:?}",
            i + 1,
            t.k,
            t.d_cm2_s,
            t.eta_lo,
            truth_seeds(i)
        );
    }
    println!();
    let start = Instant::now();
    table_methods(&settings);
    table_budget(&settings);
    table_noise(&settings);
    println!("Total wall time {:.1} s.", start.elapsed().as_secs_f64());
}
