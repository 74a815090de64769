//! A cheap stochastic stand-in for the solver, to test the calibration machinery against
//! a known truth in milliseconds. It is NOT physics: closed-form curves with the solver's
//! outputs' shapes, scales and seed noise, chosen so that each parameter is identifiable
//! from data like the real problem's, nothing more.
//!
//! Parameters: the line-tension scale k (1–424, log), the lateral diffusivity D (cm²/s,
//! 1e-6–1e-4, log) and the l_o viscosity η_lo (Pa·s·m, 1e-9–1e-7, log). With
//! D̂ = D/1e-5, η̂ = η_lo/1e-8, outputs every 5 s over [0, 200] s:
//!
//!   domain count  N(t) = 60 / (1 + D̂·η̂^(−0.15)·t/20 s)^(2/3)
//!     (domains of size L ~ (D t)^(1/3) on a fixed area, N ∝ L⁻²; 12–29 at the truth over
//!     the observed 40–200 s; η_lo slows the coarsening slightly);
//!   max speed     v(t) = 0.01 µm/s · (k/10) · D̂^(1/3) · η̂^(−1/2) · exp(−t/τ), τ = 80 s·η̂^(1/2)
//!     (∝ k, faster with D, slower and longer-lived with η_lo: the decay rate pins η_lo,
//!     the level then k, so k and η_lo are not degenerate).
//!
//! Seed noise, drawn from the seed alone (the same seed perturbs every parameter point
//! alike, as a seed fixes the solver's initial condition): a per-seed log-normal factor on
//! the coarsening rate ([`RATE_SIGMA`] = 0.15, about ±10 % in count) plus an output-wise
//! normal jitter (σ = 0.8 domain), rounded to an integer of at least 1 (±1–3 domains); a
//! per-seed log-normal factor on the speeds (σ = 0.2) plus an output-wise one (σ = 0.05).
//! With these, 5 seeds and 5 observed vesicles put the minimizer of J itself up to ×1.3
//! from the truth (k and D free, the bench's 8 truths), so the bench's ×1.5 criterion is
//! near what the data allow. Rejected: a per-seed factor on the counts alone (σ = 0.05), with which the
//! ensembles were so narrow that D was pinned to ±3 % and a region of evaluated points
//! could hardly bracket it.
//!
//! The observations a user would bring ([`target`]): the counts of a few vesicles (one
//! truth seed each, seeds the calibration never runs) at 40, 60, …, 200 s, each vesicle's
//! count a separate observation as a microscopist counts each vesicle; and one max-speed
//! curve (the geometric mean over those seeds, as a PIV estimate pools vesicles) at 15, 45,
//! 75, 105 and 135 s. Rejected: the per-time mean count as the observation, which is no
//! draw of the seed distribution and so would favour under-dispersed points.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::objective::{Objective, Target, objective};
use crate::propose::{Evaluated, ProposeError, propose};
use crate::score::SeedValues;
use crate::space::{Bound, Scale, Space};

/// The stand-in's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StandIn {
    /// Line-tension scale.
    pub k: f64,
    /// Lateral diffusivity, cm²/s.
    pub d_cm2_s: f64,
    /// Viscosity of the l_o phase, Pa·s·m.
    pub eta_lo: f64,
}

/// The truth of the recovery test.
pub const TRUTH: StandIn = StandIn {
    k: 10.0,
    d_cm2_s: 1e-5,
    eta_lo: 1e-8,
};

/// Output interval and end time, s.
pub const OUTPUT_DT_S: f64 = 5.0;
pub const T_END_S: f64 = 200.0;
/// The observed count times (40, 60, …, 200 s) and speed times (15, 45, …, 135 s).
pub const COUNT_TIMES_S: [f64; 9] = [40.0, 60.0, 80.0, 100.0, 120.0, 140.0, 160.0, 180.0, 200.0];
pub const SPEED_TIMES_S: [f64; 5] = [15.0, 45.0, 75.0, 105.0, 135.0];

/// A standard normal draw (Box–Muller).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The spread of the seeds' coarsening rates (log-normal σ).
pub const RATE_SIGMA: f64 = 0.15;

/// The noiseless domain count at `t_s`, the coarsening rate scaled by `factor`.
fn count_at_rate(p: &StandIn, t_s: f64, factor: f64) -> f64 {
    let rate = factor * (p.d_cm2_s / 1e-5) * (p.eta_lo / 1e-8).powf(-0.15);
    60.0 / (1.0 + rate * t_s / 20.0).powf(2.0 / 3.0)
}

/// The noiseless domain count at `t_s` (a seed with the median coarsening rate).
pub fn mean_count(p: &StandIn, t_s: f64) -> f64 {
    count_at_rate(p, t_s, 1.0)
}

/// The noiseless maximum speed at `t_s`, µm/s.
pub fn mean_speed(p: &StandIn, t_s: f64) -> f64 {
    let eta = p.eta_lo / 1e-8;
    let tau = 80.0 * eta.sqrt();
    0.01 * (p.k / 10.0) * (p.d_cm2_s / 1e-5).cbrt() / eta.sqrt() * (-t_s / tau).exp()
}

/// One seed's run: (t_s, domain_count, max_speed_um_s) every [`OUTPUT_DT_S`] over
/// [0, [`T_END_S`]].
pub fn simulate(params: &StandIn, seed: u64) -> Vec<(f64, f64, f64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_5EED_0000_0000);
    let rate_factor = (RATE_SIGMA * normal(&mut rng)).exp();
    let speed_factor = (0.2 * normal(&mut rng)).exp();
    let n = (T_END_S / OUTPUT_DT_S).round() as usize;
    (0..=n)
        .map(|i| {
            let t = i as f64 * OUTPUT_DT_S;
            let jitter = 0.8 * normal(&mut rng);
            let count = (count_at_rate(params, t, rate_factor) + jitter)
                .round()
                .max(1.0);
            let speed = mean_speed(params, t) * speed_factor * (0.05 * normal(&mut rng)).exp();
            (t, count, speed)
        })
        .collect()
}

/// The count and speed series of `seeds` at `params`, as the service collects them.
pub fn seed_values(params: &StandIn, seeds: &[u64]) -> (SeedValues, SeedValues) {
    let (mut counts, mut speeds) = (SeedValues::default(), SeedValues::default());
    for &seed in seeds {
        for (t, c, v) in simulate(params, seed) {
            counts.push(seed, t, c);
            speeds.push(seed, t, v);
        }
    }
    (counts, speeds)
}

/// What a user would bring from `truth`: each truth seed's counts at [`COUNT_TIMES_S`]
/// as separate observations, and the geometric-mean speed over the truth seeds at
/// [`SPEED_TIMES_S`]; speed weight 1.
pub fn target(truth: &StandIn, truth_seeds: &[u64]) -> Target {
    let runs: Vec<Vec<(f64, f64, f64)>> = truth_seeds.iter().map(|&s| simulate(truth, s)).collect();
    let at = |run: &[(f64, f64, f64)], t: f64| {
        run.iter()
            .find(|r| (r.0 - t).abs() < 1e-9)
            .copied()
            .unwrap_or((t, f64::NAN, f64::NAN))
    };
    let mut observations = Vec::new();
    for run in &runs {
        for &t in &COUNT_TIMES_S {
            observations.push((t, at(run, t).1));
        }
    }
    let speeds = if runs.is_empty() {
        Vec::new()
    } else {
        SPEED_TIMES_S
            .iter()
            .map(|&t| {
                let log_mean =
                    runs.iter().map(|r| at(r, t).2.ln()).sum::<f64>() / runs.len() as f64;
                (t, log_mean.exp())
            })
            .collect()
    };
    Target {
        observations,
        speeds,
        ..Target::default()
    }
}

/// A stand-in parameter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Param {
    K,
    D,
    EtaLo,
}

impl Param {
    /// Its calibration range.
    pub fn bound(self) -> Bound {
        let (min, max) = match self {
            Param::K => (1.0, 424.0),
            Param::D => (1e-6, 1e-4),
            Param::EtaLo => (1e-9, 1e-7),
        };
        Bound {
            min,
            max,
            scale: Scale::Log,
        }
    }

    pub fn get(self, p: &StandIn) -> f64 {
        match self {
            Param::K => p.k,
            Param::D => p.d_cm2_s,
            Param::EtaLo => p.eta_lo,
        }
    }

    pub fn set(self, p: &mut StandIn, v: f64) {
        match self {
            Param::K => p.k = v,
            Param::D => p.d_cm2_s = v,
            Param::EtaLo => p.eta_lo = v,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Param::K => "k",
            Param::D => "D",
            Param::EtaLo => "eta_lo",
        }
    }
}

/// A calibration problem over the stand-in: the free parameters, the others held at `base`.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    pub free: Vec<Param>,
    pub base: StandIn,
}

impl Problem {
    pub fn space(&self) -> Space {
        Space {
            bounds: self.free.iter().map(|p| p.bound()).collect(),
        }
    }

    /// The stand-in's parameters at physical values `x` of the free parameters.
    pub fn params(&self, x: &[f64]) -> StandIn {
        let mut p = self.base;
        for (param, &v) in self.free.iter().zip(x) {
            param.set(&mut p, v);
        }
        p
    }

    /// The objective of `seeds` at `x`.
    pub fn objective(&self, x: &[f64], seeds: &[u64], target: &Target) -> Option<Objective> {
        let (counts, speeds) = seed_values(&self.params(x), seeds);
        objective(&counts, &speeds, target)
    }

    /// `x` scored as the service stores it; an objective that cannot be computed is +∞.
    pub fn evaluate(&self, x: &[f64], seeds: &[u64], target: &Target) -> Evaluated {
        let o = self.objective(x, seeds, target);
        Evaluated {
            x: x.to_vec(),
            objective: o.map_or(f64::INFINITY, |o| o.value),
            std_error: o.and_then(|o| o.std_error),
        }
    }

    /// The largest factor between `x` and `truth` over the free parameters (1 = exact).
    pub fn error_factor(&self, x: &[f64], truth: &StandIn) -> f64 {
        self.free
            .iter()
            .zip(x)
            .map(|(p, &v)| {
                let r = v / p.get(truth);
                r.max(1.0 / r)
            })
            .fold(1.0, f64::max)
    }
}

/// A calibration as the service runs it: `batch` workers; each round proposes `batch`
/// points with the previous round's last point still pending, then evaluates the pending
/// point and all but the last new one (which stays pending into the next round), until
/// `budget` points are issued; the last pending point is evaluated at the end. The
/// evaluated points in the order they finished.
pub fn calibrate(
    problem: &Problem,
    target: &Target,
    seeds: &[u64],
    budget: usize,
    batch: usize,
    optimizer_seed: u64,
) -> Result<Vec<Evaluated>, ProposeError> {
    let space = problem.space();
    let mut evaluated: Vec<Evaluated> = Vec::new();
    let mut pending: Vec<Vec<f64>> = Vec::new();
    while evaluated.len() + pending.len() < budget {
        let n = batch.min(budget - evaluated.len() - pending.len());
        let new = propose(&space, &evaluated, &pending, n, optimizer_seed)?;
        if new.is_empty() && pending.is_empty() {
            // Nothing in flight and nothing proposed: the cube is saturated.
            break;
        }
        pending.extend(new);
        // Everything but the newest point finishes (everything, in the last round).
        let last_round = evaluated.len() + pending.len() >= budget;
        let stay = usize::from(!last_round && pending.len() > 1);
        let done: Vec<Vec<f64>> = pending.drain(..pending.len() - stay).collect();
        for x in done {
            evaluated.push(problem.evaluate(&x, seeds, target));
        }
    }
    for x in pending.drain(..) {
        evaluated.push(problem.evaluate(&x, seeds, target));
    }
    Ok(evaluated)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::region::{DEFAULT_Z, region};

    #[test]
    fn the_stand_in_has_the_solvers_shapes_and_seed_noise() {
        let run = simulate(&TRUTH, 1);
        assert_eq!(run.len(), 41);
        assert_eq!((run[0].0, run[40].0), (0.0, 200.0));
        assert!(
            run.iter()
                .all(|r| r.1 >= 1.0 && r.1.fract() == 0.0 && r.2 > 0.0)
        );
        assert_eq!(run, simulate(&TRUTH, 1));
        assert_ne!(run, simulate(&TRUTH, 2));
        // Counts 5–40 over the observed window at the truth, coarsening faster with D.
        let (c40, c200) = (mean_count(&TRUTH, 40.0), mean_count(&TRUTH, 200.0));
        assert!(c40 < 40.0 && c200 > 5.0 && c200 < c40);
        let fast = StandIn {
            d_cm2_s: 3e-5,
            ..TRUTH
        };
        assert!(mean_count(&fast, 200.0) < c200);
        // Speeds ∝ k, faster with D, and η_lo changes their decay, not only their level.
        let k2 = StandIn { k: 20.0, ..TRUTH };
        assert!((mean_speed(&k2, 15.0) / mean_speed(&TRUTH, 15.0) - 2.0).abs() < 1e-12);
        assert!(mean_speed(&fast, 15.0) > mean_speed(&TRUTH, 15.0));
        let viscous = StandIn {
            eta_lo: 4e-8,
            ..TRUTH
        };
        let decay = |p: &StandIn| mean_speed(p, 135.0) / mean_speed(p, 15.0);
        assert!(decay(&viscous) > 1.5 * decay(&TRUTH));
        assert!((1e-3..1e-1).contains(&mean_speed(&TRUTH, 15.0)));
        // Seeds scatter by about 20 % in speed and a domain or two in count.
        let speeds: Vec<f64> = (1..=20).map(|s| simulate(&TRUTH, s)[3].2).collect();
        let logs: Vec<f64> = speeds.iter().map(|v| v.ln()).collect();
        let mean = logs.iter().sum::<f64>() / 20.0;
        let sd = (logs.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / 19.0).sqrt();
        assert!((0.1..0.35).contains(&sd), "{sd}");
        let counts: Vec<f64> = (1..=20).map(|s| simulate(&TRUTH, s)[20].1).collect();
        let spread = counts
            .iter()
            .fold(0.0f64, |m, c| m.max((c - mean_count(&TRUTH, 100.0)).abs()));
        assert!((1.0..6.0).contains(&spread), "{spread}");
    }

    #[test]
    fn the_target_pools_the_truth_seeds_as_a_user_would() {
        let t = target(&TRUTH, &[1001, 1002]);
        assert_eq!(t.observations.len(), 18);
        assert_eq!(t.observations[0], (40.0, simulate(&TRUTH, 1001)[8].1));
        assert_eq!(t.observations[9], (40.0, simulate(&TRUTH, 1002)[8].1));
        let (a, b) = (simulate(&TRUTH, 1001)[3].2, simulate(&TRUTH, 1002)[3].2);
        assert_eq!(t.speeds.len(), 5);
        assert!((t.speeds[0].1 - (a * b).sqrt()).abs() < 1e-15);
        // The truth scores better than a point off by ×2 in k or ×1.5 in D.
        let p = Problem {
            free: vec![Param::K, Param::D],
            base: TRUTH,
        };
        let j = |x: [f64; 2]| p.objective(&x, &[1, 2, 3], &t).map(|o| o.value);
        let at_truth = j([10.0, 1e-5]).unwrap_or(f64::NAN);
        assert!(at_truth < j([20.0, 1e-5]).unwrap_or(f64::NAN));
        assert!(at_truth < j([10.0, 1.5e-5]).unwrap_or(f64::NAN));
        assert_eq!(p.error_factor(&[5.0, 1.2e-5], &TRUTH), 2.0);
    }

    /// The truth's seeds (the user's vesicles) and the calibration's, disjoint.
    const TRUTH_SEEDS: [u64; 5] = [1001, 1002, 1003, 1004, 1005];
    const SEEDS: [u64; 5] = [1, 2, 3, 4, 5];
    /// The optimizer's seed of the recovery test. Of seeds 0–29, 26 pass on this truth
    /// (3 and 13 miss ×1.5, 6 and 17 leave the truth outside the region); the bench
    /// measures the rate over 8 truths.
    const OPTIMIZER_SEED: u64 = 0;

    #[test]
    fn a_calibration_of_k_and_d_recovers_the_truth_within_its_region() {
        let problem = Problem {
            free: vec![Param::K, Param::D],
            base: TRUTH,
        };
        let target = target(&TRUTH, &TRUTH_SEEDS);
        let evaluated = calibrate(&problem, &target, &SEEDS, 40, 4, OPTIMIZER_SEED).unwrap();
        assert_eq!(evaluated.len(), 40);
        let r = region(&evaluated, DEFAULT_Z).unwrap();
        let best = &evaluated[r.best];
        let truth = [TRUTH.k, TRUTH.d_cm2_s];
        let summary = format!(
            "best {:?} (J {:.3} ± {:?}), region {:?}–{:?} of {} members",
            best.x,
            best.objective,
            best.std_error,
            r.lower,
            r.upper,
            r.members.len()
        );
        assert!(problem.error_factor(&best.x, &TRUTH) <= 1.5, "{summary}");
        for j in 0..2 {
            assert!(
                r.lower[j] <= truth[j] && truth[j] <= r.upper[j],
                "{summary}"
            );
        }
    }
}
