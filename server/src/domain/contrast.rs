//! The difference of two cells' means over time with a confidence interval per output
//! time (`GET /sweeps/{id}/contrasts`; docs/service.md, “Cells and contrasts”).
//!
//! Two cells that share initial conditions (same area fraction, mesh level,
//! initial-condition kind, vesicle size and interface width: the seed then draws the
//! same c⁰) and at least two seeds are compared seed by seed: d_i = a_i − b_i over the
//! seeds present in both, interval d̄ ± t_{n−1} s_d/√n ([`pairing`]). With fewer seeds
//! in common (the same cell in two sweeps of disjoint seeds, 1–3 against 4–6) they are
//! independent samples, as below. The pairing removes the seed-to-seed spread both cells
//! share, which at small n is most of the variance. Otherwise the cells are independent
//! samples and the interval is Welch's: (ā − b̄) ± t_ν √(s_a²/n_a + s_b²/n_b), ν by
//! Welch–Satterthwaite. (Rejected: a pooled-variance t interval, which assumes equal
//! spreads that two models or compositions need not have.)
//!
//! Output times are matched exactly (to 1e-9 relative); times of either cell without a
//! match are left out and counted. Cells of one sweep share their output schedule.
//!
//! One pre-declared number per question instead of one interval per time, the seeds'
//! time averages over a window with permutation and equivalence tests, is
//! [`crate::domain::summary`].

use raftsweep_api::types::{ContrastMethod, ContrastPoint};
use statrs::distribution::{ContinuousCDF, StudentsT};
use std::collections::{BTreeMap, BTreeSet};

/// Coverage of the intervals.
pub const CONFIDENCE: f64 = 0.95;

/// How output times of the two cells are matched.
pub const ALIGNMENT: &str =
    "output times present in both cells (equal to 1e-9 relative); the others are left out";

/// One cell's values of a metric: per output time, the value of each seed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SeedSeries {
    pub points: Vec<(f64, BTreeMap<u64, f64>)>,
}

impl SeedSeries {
    /// Every seed with a value at some output time.
    pub fn seeds(&self) -> BTreeSet<u64> {
        self.points
            .iter()
            .flat_map(|(_, values)| values.keys().copied())
            .collect()
    }
}

impl SeedSeries {
    /// Adds seed `seed`'s value at time `t_s`; samples arrive ordered by output time.
    pub fn push(&mut self, t_s: f64, seed: u64, value: f64) {
        match self.points.last_mut() {
            Some((t, values)) if same_time(*t, t_s) => {
                values.insert(seed, value);
            }
            _ => self.points.push((t_s, BTreeMap::from([(seed, value)]))),
        }
    }
}

/// Two output times are the same time (to 1e-9 relative, 1e-9 s absolute near 0).
pub(crate) fn same_time(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

/// The two-sided t quantile of [`CONFIDENCE`] with `df` degrees of freedom.
pub(crate) fn t_quantile(df: f64) -> Option<f64> {
    StudentsT::new(0.0, 1.0, df)
        .ok()
        .map(|t| t.inverse_cdf(0.5 + CONFIDENCE / 2.0))
        .filter(|q| q.is_finite())
}

/// Mean and sample variance (n − 1), by Welford's update.
pub(crate) fn mean_var(xs: impl Iterator<Item = f64>) -> (u64, f64, f64) {
    let (mut n, mut mean, mut m2) = (0u64, 0.0, 0.0);
    for x in xs {
        n += 1;
        let d = x - mean;
        mean += d / n as f64;
        m2 += d * (x - mean);
    }
    let var = if n >= 2 {
        m2.max(0.0) / (n - 1) as f64
    } else {
        f64::NAN
    };
    (n, mean, var)
}

/// The point estimate `d` with half-width `t·se` on `df` degrees of freedom; a zero
/// standard error gives the point itself (no df).
fn interval(d: f64, se: f64, df: f64) -> (Option<f64>, Option<f64>, Option<f64>) {
    if se == 0.0 {
        return (Some(d), Some(d), None);
    }
    if !se.is_finite() || !df.is_finite() {
        return (None, None, None);
    }
    match t_quantile(df) {
        Some(q) => (Some(d - q * se), Some(d + q * se), Some(df)),
        None => (None, None, None),
    }
}

fn paired_point(t_s: f64, a: &BTreeMap<u64, f64>, b: &BTreeMap<u64, f64>) -> Option<ContrastPoint> {
    let pairs: Vec<(f64, f64)> = a
        .iter()
        .filter_map(|(seed, x)| b.get(seed).map(|y| (*x, *y)))
        .collect();
    if pairs.is_empty() {
        return None;
    }
    let (n, d, var) = mean_var(pairs.iter().map(|(x, y)| x - y));
    let (_, mean_a, _) = mean_var(pairs.iter().map(|p| p.0));
    let (_, mean_b, _) = mean_var(pairs.iter().map(|p| p.1));
    let se = (var / n as f64).sqrt();
    Some(point(
        t_s,
        (n, n),
        (mean_a, mean_b),
        d,
        se,
        (n as f64) - 1.0,
    ))
}

fn welch_point(t_s: f64, a: &BTreeMap<u64, f64>, b: &BTreeMap<u64, f64>) -> Option<ContrastPoint> {
    let (na, mean_a, va) = mean_var(a.values().copied());
    let (nb, mean_b, vb) = mean_var(b.values().copied());
    if na == 0 || nb == 0 {
        return None;
    }
    let (se, df) = welch_se_df((na, va), (nb, vb));
    Some(point(
        t_s,
        (na, nb),
        (mean_a, mean_b),
        mean_a - mean_b,
        se,
        df,
    ))
}

/// The standard error √(s_a²/n_a + s_b²/n_b) of a difference of two independent means,
/// from each side's (n, sample variance), and its Welch–Satterthwaite degrees of freedom
/// ν = (q_a + q_b)² / (q_a²/(n_a − 1) + q_b²/(n_b − 1)), q = s²/n.
pub(crate) fn welch_se_df((na, va): (u64, f64), (nb, vb): (u64, f64)) -> (f64, f64) {
    let (qa, qb) = (va / na as f64, vb / nb as f64);
    let df = (qa + qb).powi(2) / (qa * qa / (na as f64 - 1.0) + qb * qb / (nb as f64 - 1.0));
    ((qa + qb).sqrt(), df)
}

/// How two cells' seeds are compared.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Pairing {
    /// Seed by seed over the `common` seeds both have; `left_out` seeds of either are
    /// not used.
    Paired { common: usize, left_out: usize },
    /// Independent samples: the initial conditions differ (`same_c0` false), or fewer
    /// than two seeds are common to both.
    Welch { same_c0: bool, common: usize },
}

/// How to compare `a` and `b`: paired when the same seed draws the same c⁰ in both
/// (`same_c0`) and at least two seeds are common (a paired interval needs two
/// differences), else Welch over all seeds.
pub fn pairing(same_c0: bool, a: &SeedSeries, b: &SeedSeries) -> Pairing {
    let (sa, sb) = (a.seeds(), b.seeds());
    let common = sa.intersection(&sb).count();
    if same_c0 && common >= 2 {
        Pairing::Paired {
            common,
            left_out: sa.len() + sb.len() - 2 * common,
        }
    } else {
        Pairing::Welch { same_c0, common }
    }
}

/// The contrast point of difference `d` with standard error `se` on `df` degrees of
/// freedom (its interval from [`interval`]).
fn point(t_s: f64, n: (u64, u64), means: (f64, f64), d: f64, se: f64, df: f64) -> ContrastPoint {
    let (ci_low, ci_high, df) = interval(d, se, df);
    ContrastPoint {
        t_s,
        n_a: n.0,
        n_b: n.1,
        mean_a: means.0,
        mean_b: means.1,
        difference: d,
        ci_low,
        ci_high,
        df,
    }
}

/// The contrast a − b at every output time the two series share; also the number of
/// times of either without a match.
pub fn contrast(
    a: &SeedSeries,
    b: &SeedSeries,
    method: ContrastMethod,
) -> (Vec<ContrastPoint>, u64) {
    let (mut i, mut j) = (0, 0);
    let mut points = Vec::new();
    let mut unmatched = 0u64;
    while i < a.points.len() && j < b.points.len() {
        let (ta, va) = &a.points[i];
        let (tb, vb) = &b.points[j];
        if same_time(*ta, *tb) {
            let p = match method {
                ContrastMethod::Paired => paired_point(*ta, va, vb),
                ContrastMethod::Welch => welch_point(*ta, va, vb),
            };
            points.extend(p);
            i += 1;
            j += 1;
        } else if ta < tb {
            unmatched += 1;
            i += 1;
        } else {
            unmatched += 1;
            j += 1;
        }
    }
    unmatched += (a.points.len() - i + b.points.len() - j) as u64;
    (points, unmatched)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(rows: &[(f64, &[(u64, f64)])]) -> SeedSeries {
        let mut s = SeedSeries::default();
        for (t, values) in rows {
            for &(seed, v) in *values {
                s.push(*t, seed, v);
            }
        }
        s
    }

    #[test]
    fn the_t_quantiles_match_the_tables() {
        // Two-sided 95 %: t_{1} = 12.706, t_{4} = 2.776, t_{9} = 2.262, t_{100} = 1.984;
        // fractional degrees of freedom (Welch) lie between their neighbours.
        for (df, q) in [
            (1.0, 12.7062),
            (4.0, 2.7764),
            (9.0, 2.2622),
            (100.0, 1.9840),
        ] {
            let t = t_quantile(df).unwrap();
            assert!((t - q).abs() < 1e-4, "df {df}: {t}");
        }
        let (t4, t45, t5) = (t_quantile(4.0), t_quantile(4.5), t_quantile(5.0));
        assert!(t4 > t45 && t45 > t5, "{t4:?} {t45:?} {t5:?}");
    }

    fn one_time(seeds: &[u64]) -> SeedSeries {
        SeedSeries {
            points: vec![(0.0, seeds.iter().map(|&s| (s, s as f64)).collect())],
        }
    }

    #[test]
    fn cells_pair_only_on_two_or_more_common_seeds_of_the_same_initial_condition() {
        let (a, b) = (one_time(&[1, 2, 3]), one_time(&[2, 3, 4, 5]));
        assert_eq!(
            pairing(true, &a, &b),
            Pairing::Paired {
                common: 2,
                left_out: 3
            }
        );
        let disjoint = one_time(&[4, 5, 6]);
        assert_eq!(
            pairing(true, &a, &disjoint),
            Pairing::Welch {
                same_c0: true,
                common: 0
            }
        );
        assert_eq!(
            pairing(true, &a, &one_time(&[3, 9])),
            Pairing::Welch {
                same_c0: true,
                common: 1
            }
        );
        assert_eq!(
            pairing(false, &a, &a),
            Pairing::Welch {
                same_c0: false,
                common: 3
            }
        );
        // Welch over disjoint seeds has points, never an empty table.
        let (points, unmatched) = contrast(&a, &disjoint, ContrastMethod::Welch);
        assert_eq!((points.len(), unmatched), (1, 0));
        assert_eq!(points[0].difference, 2.0 - 5.0);
    }

    #[test]
    fn paired_differences_give_the_one_sample_interval() {
        // d = 1, 2, 3, 4, 5: mean 3, s = √2.5, se = √0.5, t_4 = 2.7764.
        let a = series(&[(
            1.0,
            &[(1, 11.0), (2, 22.0), (3, 33.0), (4, 44.0), (5, 55.0)],
        )]);
        let b = series(&[(
            1.0,
            &[(1, 10.0), (2, 20.0), (3, 30.0), (4, 40.0), (5, 50.0)],
        )]);
        let (points, unmatched) = contrast(&a, &b, ContrastMethod::Paired);
        assert_eq!((points.len(), unmatched), (1, 0));
        let p = &points[0];
        assert_eq!((p.n_a, p.n_b, p.difference), (5, 5, 3.0));
        let half = 2.776_445 * 0.5f64.sqrt();
        assert!((p.ci_low.unwrap() - (3.0 - half)).abs() < 1e-5);
        assert!((p.ci_high.unwrap() - (3.0 + half)).abs() < 1e-5);
        assert_eq!(p.df, Some(4.0));
        // The same numbers unpaired: the seed spread (s ≈ 15.8) swamps the difference.
        let (w, _) = contrast(&a, &b, ContrastMethod::Welch);
        assert!(
            w[0].ci_low.unwrap() < 0.0 && w[0].ci_high.unwrap() > 6.0,
            "{:?}",
            w[0]
        );
    }

    #[test]
    fn welch_uses_satterthwaite_degrees_of_freedom() {
        // a: 1, 2, 3 (var 1, n 3); b: 10, 14 (var 8, n 2). q_a = 1/3, q_b = 4;
        // ν = (13/3)² / ((1/9)/2 + 16/1) = 1.1699; d = 2 − 12 = −10.
        let a = series(&[(0.5, &[(1, 1.0), (2, 2.0), (3, 3.0)])]);
        let b = series(&[(0.5, &[(7, 10.0), (8, 14.0)])]);
        let (points, _) = contrast(&a, &b, ContrastMethod::Welch);
        let p = &points[0];
        assert_eq!((p.n_a, p.n_b, p.difference), (3, 2, -10.0));
        let nu = (13.0f64 / 3.0).powi(2) / (1.0 / 18.0 + 16.0);
        assert!((p.df.unwrap() - nu).abs() < 1e-12);
        let half = t_quantile(nu).unwrap() * (13.0f64 / 3.0).sqrt();
        assert!((p.ci_high.unwrap() - (-10.0 + half)).abs() < 1e-9);
    }

    #[test]
    fn only_shared_times_and_seeds_count_and_identical_cells_differ_by_exactly_zero() {
        let a = series(&[
            (0.0, &[(1, 5.0), (2, 6.0)]),
            (1.0, &[(1, 4.0), (2, 3.0), (3, 9.0)]),
            (2.0, &[(1, 1.0)]),
        ]);
        let b = series(&[
            (0.0, &[(1, 5.0), (2, 6.0)]),
            (1.0 + 1e-12, &[(1, 4.0), (2, 3.0)]),
            (3.0, &[(1, 1.0)]),
        ]);
        let (points, unmatched) = contrast(&a, &b, ContrastMethod::Paired);
        assert_eq!(points.len(), 2);
        assert_eq!(unmatched, 2, "t = 2 of a and t = 3 of b");
        for p in &points {
            assert_eq!(
                (p.n_a, p.difference, p.ci_low, p.ci_high),
                (2, 0.0, Some(0.0), Some(0.0))
            );
            assert_eq!(p.df, None);
        }
    }

    #[test]
    fn one_seed_has_a_difference_but_no_interval() {
        let a = series(&[(1.0, &[(1, 3.0)])]);
        let b = series(&[(1.0, &[(1, 1.0), (2, 2.0)])]);
        let (p, _) = contrast(&a, &b, ContrastMethod::Paired);
        assert_eq!((p[0].n_a, p[0].difference, p[0].ci_low), (1, 2.0, None));
        let (w, _) = contrast(&a, &b, ContrastMethod::Welch);
        assert_eq!((w[0].difference, w[0].ci_low), (1.5, None));
    }
}
