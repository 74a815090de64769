//! The objective a calibration minimizes: how far a point's seeds are from the user's
//! measurements, in one number with its seed noise.
//!
//!   J = (1/n_o) Σ_o CRPS_fair(seeds at t_o, y_o)
//!     + w · (1/n_v) Σ_v (1/m_v) Σ_s (ln(max(v_s(t_v), 1e-12 µm/s) / v_obs))²
//!     + w_ord · (1/n_r) Σ_r D_r,
//!
//! the first term [`crate::score`]'s mean fair CRPS of the observed metric (domain counts),
//! 0 when no observation is compared; the second the mean squared log ratio of each seed's
//! maximum speed to the measured one, averaged over the seeds then over the speed targets,
//! w = `speed_weight` (1 by default); or, with [`SpeedScore::CrpsLog`], in its place the
//! fair CRPS of the seeds' ln v against ln v_obs, (1/n_v) Σ_v CRPS_fair({ln v_s(t_v)},
//! ln v_obs), which grows linearly rather than quadratically with one seed's distance,
//! so one seed caught in a merger (a speed 300 times the others') does not decide a
//! point, and which credits the seeds' spread as the counts' CRPS does; the third the
//! mean discordance of the target
//! orderings of two compositions ([`crate::ordering`]: 0 when every seed of the lower one
//! lies below every seed of the higher one over the window, ½ when they cannot be told
//! apart), w_ord = `ordering_weight` (1 by default). The first two use the envelope's
//! held-value rule (a seed's value at t is its last output at or before t; none before
//! its first output or after its last), and an observation or target no seed reaches is
//! left out of its mean. The log ratio because speeds span decades and a factor 2 too
//! fast is as wrong as a factor 2 too slow; the floor so that a seed at rest (speed 0)
//! gives a large finite penalty (a NaN speed counts as at rest); a measured speed that is
//! not positive and finite cannot be compared and is left out. Its standard error is the
//! jackknife over the seeds (the union of both series' seeds): J₍ₖ₎ is J without seed k
//! in every term, and SE² = (m−1)/m Σₖ (J₍ₖ₎ − J̄)². Rejected: a CRPS of the speeds
//! themselves, whose scale in µm/s would let the fastest targets dominate (of their logs
//! it is the option above); and a χ² with a user-given measurement error,
//! which the users do not have.

use serde::Serialize;

use crate::ordering::{Ordering, ordering_sum};
use crate::score::{SeedValues, crps_sum, fair_crps, jackknife_se};

/// The smallest speed taken for the log ratio, µm/s.
pub const SPEED_FLOOR_UM_S: f64 = 1e-12;

/// How the seeds' speeds at a target time are scored against the measured speed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SpeedScore {
    /// The seeds' mean of (ln v_s/v_obs)².
    #[default]
    SquaredLog,
    /// The fair CRPS of the seeds' ln v_s against ln v_obs.
    CrpsLog,
}

/// What the calibration should reproduce.
#[derive(Clone, Debug, PartialEq)]
pub struct Target {
    /// (t_s, value) of the observed metric (e.g. domain counts).
    pub observations: Vec<(f64, f64)>,
    /// (t_s, max speed in µm/s) pairs.
    pub speeds: Vec<(f64, f64)>,
    /// Weight of the speed term against the CRPS term (default 1.0).
    pub speed_weight: f64,
    /// How a target speed is scored (default the squared log ratio).
    pub speed_score: SpeedScore,
}

impl Default for Target {
    fn default() -> Self {
        Target {
            observations: Vec::new(),
            speeds: Vec::new(),
            speed_weight: 1.0,
            speed_score: SpeedScore::SquaredLog,
        }
    }
}

/// A point's objective and its parts.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Objective {
    /// J = mean fair CRPS over the observations (0 when there are none) + speed_weight × mean over the speed targets of the mean over seeds of (ln(v_seed(t)/v_obs))² + ordering_weight × mean discordance of the orderings.
    pub value: f64,
    /// Jackknife standard error of J across seeds (None below two seeds).
    pub std_error: Option<f64>,
    /// The mean fair CRPS over the compared observations (None when none is compared).
    pub crps: Option<f64>,
    /// The speed term before its weight (None when no speed target is compared).
    pub speed_term: Option<f64>,
    /// The mean discordance of the target orderings before its weight (None when no
    /// ordering is compared).
    pub ordering_term: Option<f64>,
    /// Observations, speed targets and orderings compared (within the computed times of at least one seed).
    pub compared: u64,
    /// Of them, the observations (the envelope fraction is `inside` over these).
    pub observations_compared: u64,
    /// Observations inside the seeds' [min, max] at their time (the envelope fraction).
    pub inside: u64,
    /// Seeds behind it (of either series).
    pub seeds: u64,
}

/// The sum over the compared speed targets of the seeds' score (leaving out seed
/// `without`): the mean squared log ratio, or the fair CRPS of the logs; and how many
/// targets were compared.
fn speed_sum(
    speeds: &SeedValues,
    targets: &[(f64, f64)],
    score: SpeedScore,
    without: Option<u64>,
) -> (f64, u64) {
    let (mut sum, mut n) = (0.0, 0u64);
    for &(t, v_obs) in targets {
        if !(v_obs > 0.0 && v_obs.is_finite()) {
            continue;
        }
        // A NaN speed is a seed at rest: `max` returns the floor.
        let floored: Vec<f64> = speeds
            .at(t)
            .into_iter()
            .filter(|(k, _)| Some(*k) != without)
            .map(|(_, v)| v.max(SPEED_FLOOR_UM_S))
            .collect();
        if floored.is_empty() {
            continue;
        }
        sum += match score {
            SpeedScore::SquaredLog => {
                let mut s = 0.0;
                for v in &floored {
                    s += (v / v_obs).ln().powi(2);
                }
                s / floored.len() as f64
            }
            SpeedScore::CrpsLog => {
                let logs: Vec<f64> = floored.iter().map(|v| v.ln()).collect();
                fair_crps(&logs, v_obs.ln())
            }
        };
        n += 1;
    }
    (sum, n)
}

/// One composition's share of a point: its cell's per-seed series and the targets
/// measured on that composition. A calibration over several compositions scores each
/// composition's observations against its own cell and pools them into one J
/// ([`objective_of_groups`]).
#[derive(Clone, Copy, Debug)]
pub struct Group<'a> {
    /// The observed metric's series, by seed.
    pub metric: &'a SeedValues,
    /// The max_speed_um_s series, by seed.
    pub speeds: &'a SeedValues,
    /// (t_s, value) of the observed metric on this composition.
    pub observations: &'a [(f64, f64)],
    /// (t_s, max speed in µm/s) measured on this composition.
    pub target_speeds: &'a [(f64, f64)],
}

/// The weights of J's terms after the CRPS, and the orderings of the groups.
#[derive(Clone, Copy, Debug)]
pub struct Terms<'a> {
    pub speed_weight: f64,
    pub speed_score: SpeedScore,
    pub orderings: &'a [Ordering],
    pub ordering_weight: f64,
}

impl Terms<'_> {
    /// Speeds weighted by `speed_weight` and scored by `speed_score`, no ordering.
    pub fn speeds(speed_weight: f64, speed_score: SpeedScore) -> Terms<'static> {
        Terms {
            speed_weight,
            speed_score,
            orderings: &[],
            ordering_weight: 1.0,
        }
    }
}

/// J and its parts without seed `without`.
struct Parts {
    value: f64,
    crps: Option<f64>,
    speed: Option<f64>,
    ordering: Option<f64>,
    compared: u64,
    observations: u64,
    inside: u64,
}

/// J without seed `without`; None when nothing is compared.
fn parts(groups: &[Group], terms: &Terms, without: Option<u64>) -> Option<Parts> {
    let (mut crps, mut n_o, mut inside, mut speed, mut n_v) = (0.0, 0u64, 0u64, 0.0, 0u64);
    for g in groups {
        let (s, n, i) = crps_sum(g.metric, g.observations, without);
        crps += s;
        n_o += n;
        inside += i;
        let (s, n) = speed_sum(g.speeds, g.target_speeds, terms.speed_score, without);
        speed += s;
        n_v += n;
    }
    let metric: Vec<&SeedValues> = groups.iter().map(|g| g.metric).collect();
    let (ordering, n_r) = ordering_sum(&metric, terms.orderings, without);
    if n_o == 0 && n_v == 0 && n_r == 0 {
        return None;
    }
    let crps = (n_o > 0).then(|| crps / n_o as f64);
    let speed = (n_v > 0).then(|| speed / n_v as f64);
    let ordering = (n_r > 0).then(|| ordering / n_r as f64);
    let value = crps.unwrap_or(0.0)
        + terms.speed_weight * speed.unwrap_or(0.0)
        + terms.ordering_weight * ordering.unwrap_or(0.0);
    Some(Parts {
        value,
        crps,
        speed,
        ordering,
        compared: n_o + n_v + n_r,
        observations: n_o,
        inside,
    })
}

/// `metric` holds each seed's observed-metric series, `speeds` each seed's max_speed_um_s
/// series (both with the held-value rule of score.rs: a seed's value at t is its last
/// output at or before t; none before its first output or after its last). A seed's speed
/// of 0 or below is floored at 1e-12 µm/s for the log. None when nothing at all could be
/// compared.
pub fn objective(metric: &SeedValues, speeds: &SeedValues, target: &Target) -> Option<Objective> {
    let group = Group {
        metric,
        speeds,
        observations: &target.observations,
        target_speeds: &target.speeds,
    };
    objective_of_groups(
        &[group],
        &Terms::speeds(target.speed_weight, target.speed_score),
    )
}

/// The objective of a point evaluated on several compositions: each group's
/// observations and speeds are compared with its own seeds, and the means run over all
/// of them together (so J of one group is [`objective`]'s, and a composition with more
/// observations weighs more, as each observation is a vesicle). The seeds are the same
/// numbers in every group, so the jackknife leaves seed k out of all groups at once: the
/// groups' seed noise is paired, as the points' is. Rejected: averaging the groups' own
/// J, which would let one observation of a sparsely measured composition count as much
/// as all of another's. `terms.orderings` index `groups`.
pub fn objective_of_groups(groups: &[Group], terms: &Terms) -> Option<Objective> {
    let all = parts(groups, terms, None)?;
    let mut seeds: Vec<u64> = groups
        .iter()
        .flat_map(|g| g.metric.seed_ids().chain(g.speeds.seed_ids()))
        .collect();
    seeds.sort_unstable();
    seeds.dedup();
    let std_error = if seeds.len() >= 2 {
        let loo: Vec<f64> = seeds
            .iter()
            .filter_map(|&k| parts(groups, terms, Some(k)).map(|p| p.value))
            .collect();
        jackknife_se(&loo)
    } else {
        None
    };
    Some(Objective {
        value: all.value,
        std_error,
        crps: all.crps,
        speed_term: all.speed,
        ordering_term: all.ordering,
        compared: all.compared,
        observations_compared: all.observations,
        inside: all.inside,
        seeds: seeds.len() as u64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::score::fair_crps;

    /// The values of the seeds `keep` keeps (a jackknife's leave-one-out sample).
    fn kept(x: [f64; 3], keep: [bool; 3]) -> Vec<f64> {
        x.iter().zip(keep).filter(|p| p.1).map(|p| *p.0).collect()
    }

    /// √((m−1)/m Σ (θ₍ₖ₎ − θ̄)²), written out for the tests.
    fn jackknife_by_hand(loo: &[f64]) -> f64 {
        let m = loo.len() as f64;
        let mean = loo.iter().sum::<f64>() / m;
        ((m - 1.0) / m * loo.iter().map(|x| (x - mean).powi(2)).sum::<f64>()).sqrt()
    }

    fn values(series: &[(u64, &[f64])]) -> SeedValues {
        let mut v = SeedValues::default();
        for (seed, vals) in series {
            for (i, x) in vals.iter().enumerate() {
                v.push(*seed, i as f64, *x);
            }
        }
        v
    }

    #[test]
    fn the_objective_adds_the_crps_and_the_weighted_log_speed_error_with_a_jackknife() {
        let metric = values(&[
            (1, &[10.0, 6.0, 4.0]),
            (2, &[12.0, 8.0, 4.0]),
            (3, &[14.0, 7.0, 5.0]),
        ]);
        // Seed 2 comes to rest at t = 2: floored at 1e-12 µm/s.
        let speeds = values(&[
            (1, &[0.1, 0.2, 0.4]),
            (2, &[0.1, 0.1, 0.0]),
            (3, &[0.2, 0.2, 0.2]),
        ]);
        let target = Target {
            // t = 1.5 holds t = 1; t = 9 is after every output.
            observations: vec![(1.5, 7.0), (2.0, 4.0), (9.0, 1.0)],
            // The −1 µm/s target cannot be compared, nor t = 9.
            speeds: vec![(1.0, 0.2), (2.0, 0.1), (0.5, -1.0), (9.0, 0.1)],
            speed_weight: 0.5,
            ..Target::default()
        };
        let o = objective(&metric, &speeds, &target).unwrap();
        let l = |v: f64, obs: f64| (v.max(1e-12) / obs).ln().powi(2);
        let crps = |a: [f64; 3], b: [f64; 3], keep: [bool; 3]| {
            (fair_crps(&kept(a, keep), 7.0) + fair_crps(&kept(b, keep), 4.0)) / 2.0
        };
        let speed = |keep: [bool; 3]| {
            let at1 = [l(0.2, 0.2), l(0.1, 0.2), l(0.2, 0.2)];
            let at2 = [l(0.4, 0.1), l(0.0, 0.1), l(0.2, 0.1)];
            let mean = |x: [f64; 3]| {
                let k = kept(x, keep);
                k.iter().sum::<f64>() / k.len() as f64
            };
            (mean(at1) + mean(at2)) / 2.0
        };
        let j = |keep| crps([6.0, 8.0, 7.0], [4.0, 4.0, 5.0], keep) + 0.5 * speed(keep);
        let all = [true; 3];
        assert!((o.crps.unwrap() - crps([6.0, 8.0, 7.0], [4.0, 4.0, 5.0], all)).abs() < 1e-12);
        assert!((o.speed_term.unwrap() - speed(all)).abs() < 1e-12);
        assert!((o.value - j(all)).abs() < 1e-12);
        // ln(1e-12 / 0.1)² ≈ 530 dominates: the resting seed is heavily penalized.
        assert!(o.speed_term.unwrap() > 80.0);
        assert_eq!((o.compared, o.inside, o.seeds), (4, 2, 3));
        // The jackknife by hand, each seed left out of both terms.
        let loo = [
            j([false, true, true]),
            j([true, false, true]),
            j([true, true, false]),
        ];
        assert!((o.std_error.unwrap() - jackknife_by_hand(&loo)).abs() < 1e-12);
    }

    #[test]
    fn one_seed_in_a_merger_decides_the_squared_log_but_not_the_crps_of_the_logs() {
        // Three seeds near 0.0055 µm/s and one caught in a merger at 0.87 µm/s, against a
        // measured 0.003 µm/s (1:1:15 at 77 s in the seed paper's calibration).
        let speeds = values(&[(1, &[0.0055]), (2, &[0.0055]), (3, &[0.0055]), (4, &[0.87])]);
        let metric = SeedValues::default();
        let score = |speed_score| {
            let target = Target {
                speeds: vec![(0.0, 0.003)],
                speed_score,
                ..Target::default()
            };
            objective(&metric, &speeds, &target).unwrap()
        };
        let a = (0.0055f64 / 0.003).ln();
        let b = (0.87f64 / 0.003).ln();
        let d = (0.87f64 / 0.0055).ln();
        let squared = score(SpeedScore::SquaredLog);
        assert!((squared.value - (3.0 * a * a + b * b) / 4.0).abs() < 1e-12);
        // Fair CRPS: (3a + b)/4 − (Σᵢ Σⱼ |xᵢ − xⱼ| = 6d)/(2·4·3); b − d = a, so it is a,
        // the score of the three seeds alone: the outlier lies beyond them and adds as
        // much spread as distance.
        let crps = score(SpeedScore::CrpsLog);
        assert!((crps.value - ((3.0 * a + b) / 4.0 - d / 4.0)).abs() < 1e-12);
        assert!((crps.value - a).abs() < 1e-12);
        assert!(squared.value > 10.0 * crps.value);
        // Its jackknife: leaving out seed 4 changes nothing, leaving out another seed
        // gives the CRPS of {a, a, b}, (2a + b)/3 − 2d/6 = a as well.
        assert!(crps.std_error.unwrap() < 1e-12);
        assert!(squared.std_error.unwrap() > 1.0);
    }

    #[test]
    fn without_observations_only_the_speeds_count() {
        let metric = values(&[(1, &[10.0, 6.0]), (2, &[12.0, 8.0])]);
        let speeds = values(&[(1, &[0.1, 0.2]), (2, &[0.1, 0.4])]);
        let target = Target {
            speeds: vec![(1.0, 0.2)],
            ..Target::default()
        };
        let o = objective(&metric, &speeds, &target).unwrap();
        let expected = ((0.2f64 / 0.2).ln().powi(2) + (0.4f64 / 0.2).ln().powi(2)) / 2.0;
        assert_eq!(o.crps, None);
        assert!((o.value - expected).abs() < 1e-12);
        assert_eq!((o.compared, o.inside, o.seeds), (1, 0, 2));
        // Two seeds: the replicates are 0 and ln(2)², SE = √(½·2·(ln(2)²/2)²) = ln(2)²/2.
        let se = (2f64.ln().powi(2)) / 2.0;
        assert!((o.std_error.unwrap() - se).abs() < 1e-12);
        // Only counts: no speed term.
        let counts = Target {
            observations: vec![(0.0, 11.0)],
            ..Target::default()
        };
        let o = objective(&metric, &SeedValues::default(), &counts).unwrap();
        assert_eq!(o.speed_term, None);
        assert!((o.value - fair_crps(&[10.0, 12.0], 11.0)).abs() < 1e-12);
        // Nothing to compare at all: no objective; one seed: no error.
        assert_eq!(objective(&metric, &speeds, &Target::default()), None);
        let late = Target {
            observations: vec![(5.0, 1.0)],
            speeds: vec![(5.0, 0.1)],
            ..Target::default()
        };
        assert_eq!(objective(&metric, &speeds, &late), None);
        let one = values(&[(7, &[3.0])]);
        let o = objective(
            &one,
            &one,
            &Target {
                observations: vec![(0.0, 5.0)],
                ..Target::default()
            },
        );
        assert_eq!(
            o.map(|o| (o.value, o.std_error, o.seeds)),
            Some((2.0, None, 1))
        );
    }

    #[test]
    fn groups_pool_their_observations_and_leave_each_seed_out_of_all_at_once() {
        // Two compositions, the same seeds 1–3; 1:1:15 has two observations, 1:2:25 one
        // and a speed.
        let a = values(&[(1, &[6.0, 4.0]), (2, &[8.0, 4.0]), (3, &[7.0, 5.0])]);
        let b = values(&[(1, &[3.0, 2.0]), (2, &[2.0, 2.0]), (3, &[5.0, 1.0])]);
        let b_speed = values(&[(1, &[0.1, 0.05]), (2, &[0.2, 0.1]), (3, &[0.1, 0.1])]);
        let none = SeedValues::default();
        let obs_a = [(0.0, 7.0), (1.0, 4.0)];
        let obs_b = [(1.0, 1.0)];
        let v_b = [(1.0, 0.1)];
        let groups = [
            Group {
                metric: &a,
                speeds: &none,
                observations: &obs_a,
                target_speeds: &[],
            },
            Group {
                metric: &b,
                speeds: &b_speed,
                observations: &obs_b,
                target_speeds: &v_b,
            },
        ];
        let o = objective_of_groups(&groups, &Terms::speeds(2.0, SpeedScore::SquaredLog)).unwrap();
        let l = |v: f64| (v / 0.1f64).ln().powi(2);
        let j = |keep: [bool; 3]| {
            // Each observation against its own composition's seeds; one mean over all three.
            let crps = (fair_crps(&kept([6.0, 8.0, 7.0], keep), 7.0)
                + fair_crps(&kept([4.0, 4.0, 5.0], keep), 4.0)
                + fair_crps(&kept([2.0, 2.0, 1.0], keep), 1.0))
                / 3.0;
            let s = kept([l(0.05), l(0.1), l(0.1)], keep);
            crps + 2.0 * s.iter().sum::<f64>() / s.len() as f64
        };
        assert!((o.value - j([true; 3])).abs() < 1e-12, "{o:?}");
        assert_eq!((o.compared, o.inside, o.seeds), (4, 3, 3));
        let loo = [
            j([false, true, true]),
            j([true, false, true]),
            j([true, true, false]),
        ];
        assert!((o.std_error.unwrap() - jackknife_by_hand(&loo)).abs() < 1e-12);
        // One group is the single-composition objective, bit for bit.
        let single = Target {
            observations: obs_a.to_vec(),
            speeds: vec![],
            speed_weight: 2.0,
            ..Target::default()
        };
        assert_eq!(
            objective_of_groups(&groups[..1], &Terms::speeds(2.0, SpeedScore::SquaredLog)),
            objective(&a, &none, &single)
        );
        // Observations of the other composition would score differently: the groups are
        // not pooled into one ensemble.
        let swapped = [
            Group {
                observations: &obs_b,
                ..groups[0]
            },
            Group {
                observations: &obs_a,
                ..groups[1]
            },
        ];
        assert!(
            objective_of_groups(&swapped, &Terms::speeds(2.0, SpeedScore::SquaredLog))
                .unwrap()
                .crps
                > o.crps
        );
    }

    #[test]
    fn an_ordering_adds_its_weighted_discordance_and_joins_the_jackknife() {
        // Window [0, 1] covers outputs 0 and 1 (averages = the value at 0 held to 1).
        let a = values(&[(1, &[2.0, 0.0]), (2, &[3.0, 0.0]), (3, &[6.0, 0.0])]);
        let b = values(&[(1, &[4.0, 0.0]), (2, &[5.0, 0.0]), (3, &[1.0, 0.0])]);
        let obs = [(0.0, 3.0)];
        let groups = [
            Group {
                metric: &a,
                speeds: &SeedValues::default(),
                observations: &obs,
                target_speeds: &[],
            },
            Group {
                metric: &b,
                speeds: &SeedValues::default(),
                observations: &[],
                target_speeds: &[],
            },
        ];
        let order = [Ordering {
            lower: 0,
            higher: 1,
            from_s: 0.0,
            to_s: 1.0,
        }];
        let terms = Terms {
            speed_weight: 1.0,
            speed_score: SpeedScore::SquaredLog,
            orderings: &order,
            ordering_weight: 3.0,
        };
        let o = objective_of_groups(&groups, &terms).unwrap();
        let j = |keep: [bool; 3]| {
            let d = crate::ordering::discordance(
                &kept([2.0, 3.0, 6.0], keep),
                &kept([4.0, 5.0, 1.0], keep),
            )
            .unwrap();
            fair_crps(&kept([2.0, 3.0, 6.0], keep), 3.0) + 3.0 * d
        };
        // {2, 3, 6} × {4, 5, 1}: a > b in (2,1), (3,1), (6,4), (6,5), (6,1): 5/9.
        assert!((o.ordering_term.unwrap() - 5.0 / 9.0).abs() < 1e-15);
        assert!((o.value - j([true; 3])).abs() < 1e-12);
        assert_eq!(o.compared, 2);
        let loo = [
            j([false, true, true]),
            j([true, false, true]),
            j([true, true, false]),
        ];
        assert!((o.std_error.unwrap() - jackknife_by_hand(&loo)).abs() < 1e-12);
        // An ordering alone is something to compare; without it J is the CRPS alone.
        let only = [
            Group {
                observations: &[],
                ..groups[0]
            },
            groups[1],
        ];
        let o = objective_of_groups(&only, &terms).unwrap();
        assert!((o.value - 3.0 * 5.0 / 9.0).abs() < 1e-12);
        assert_eq!(o.crps, None);
        let plain =
            objective_of_groups(&groups, &Terms::speeds(1.0, SpeedScore::SquaredLog)).unwrap();
        assert_eq!(plain.ordering_term, None);
        assert!((plain.value - fair_crps(&[2.0, 3.0, 6.0], 3.0)).abs() < 1e-12);
    }
}
