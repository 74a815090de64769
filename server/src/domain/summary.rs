//! The summary contrast: one pre-declared number per question (`GET
//! /sweeps/{id}/contrasts?…&from_s=&to_s=[&margin=]`; docs/service.md, “Cells and
//! contrasts”).
//!
//! The per-time contrast ([`crate::domain::contrast`]) answers with one interval per
//! output time: many correlated intervals, t intervals on small samples of integers,
//! and "no effect" read off an interval that contains 0. This module reduces each seed
//! to one number, its time average over a window declared with the question, and tests
//! the difference of those numbers:
//!
//! - the time average of the value held from each output until the next
//!   ([`held_average`]); a seed without outputs at or before the window's start and at
//!   or after its end is left out and counted;
//! - a permutation test that needs no distribution: exact sign flips of the paired
//!   differences ([`sign_flip`]) or exact splits of the pooled values
//!   ([`two_sample`]), a seeded Monte Carlo when there are too many;
//! - the t interval of the contrast's method (paired or Welch), except when the seeds
//!   leave no spread: then the common difference, and no interval pretending to be
//!   information;
//! - with a margin δ, equivalence by two one-sided t tests (TOST).
//!
//! (Rejected: a bootstrap interval, which at n ≤ 10 seeds undercovers and adds a
//! resampling seed to every answer; the t interval is kept beside the permutation test
//! because it is what the per-time contrast shows.)

use crate::domain::contrast::{SeedSeries, mean_var, t_quantile, welch_se_df};
use raftsweep_api::types::{ContrastMethod, ContrastSummary};
use statrs::distribution::{ContinuousCDF, StudentsT};
use std::collections::BTreeMap;

/// Largest number of pairs whose 2ⁿ sign assignments are all enumerated.
pub const MAX_EXACT_PAIRS: usize = 16;

/// Most two-sample splits enumerated; beyond, a Monte Carlo.
pub const MAX_EXACT_SPLITS: u64 = 200_000;

/// Assignments a Monte Carlo permutation test draws.
pub const MONTE_CARLO_DRAWS: u64 = 100_000;

/// Seed of the Monte Carlo draws: the same data give the same p-value.
pub const MONTE_CARLO_SEED: u64 = 0x5241_4654_5357_4550;

/// Relative tolerance within which a permuted statistic ties the observed one.
pub const TIE_TOLERANCE: f64 = 1e-12;

/// Level of each one-sided test of the TOST.
pub const TOST_ALPHA: f64 = 0.05;

/// The averaging window, in s (`from_s < to_s`, checked by the route).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Window {
    pub from_s: f64,
    pub to_s: f64,
}

/// (1/(to − from)) ∫ held(t) dt over the window, held(t) the value of the last output at
/// or before t, from one seed's `outputs` (time, value) in time order; `None` unless an
/// output lies at or before `from_s` and one at or after `to_s`. The calibrations' target
/// orderings average the same way: one implementation, in `raftsweep_calibrate`.
pub fn held_average(outputs: &[(f64, f64)], w: Window) -> Option<f64> {
    raftsweep_calibrate::ordering::held_average(outputs, w.from_s, w.to_s)
}

/// One cell's per-seed time averages, and how many of its seeds were left out.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SeedAverages {
    pub values: BTreeMap<u64, f64>,
    pub left_out: u64,
}

/// Every seed's [`held_average`] over `w`.
pub fn seed_averages(s: &SeedSeries, w: Window) -> SeedAverages {
    let mut by_seed: BTreeMap<u64, Vec<(f64, f64)>> = BTreeMap::new();
    for (t, values) in &s.points {
        for (&seed, &x) in values {
            by_seed.entry(seed).or_default().push((*t, x));
        }
    }
    let mut out = SeedAverages::default();
    for (seed, outputs) in by_seed {
        match held_average(&outputs, w) {
            Some(x) if x.is_finite() => {
                out.values.insert(seed, x);
            }
            _ => out.left_out += 1,
        }
    }
    out
}

/// A permutation test's two-sided p-value and how it was reached.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Permutation {
    pub p: f64,
    /// Assignments enumerated (exact) or drawn (Monte Carlo).
    pub assignments: u64,
    pub exact: bool,
}

impl Permutation {
    fn exact(hits: u64, assignments: u64) -> Self {
        Self {
            p: hits as f64 / assignments as f64,
            assignments,
            exact: true,
        }
    }

    /// (1 + hits)/(1 + draws): the observed assignment counted once, so p > 0.
    fn sampled(hits: u64) -> Self {
        Self {
            p: (1 + hits) as f64 / (1 + MONTE_CARLO_DRAWS) as f64,
            assignments: MONTE_CARLO_DRAWS,
            exact: false,
        }
    }
}

/// SplitMix64 (Steele, Lea and Flood 2014): a small, well-mixed generator, enough to
/// draw permutations reproducibly without a dependency.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in 0..n (multiply-shift; the bias is below n/2⁶⁴).
    fn below(&mut self, n: usize) -> usize {
        ((u128::from(self.next()) * n as u128) >> 64) as usize
    }
}

/// The exact sign-flip permutation test of the mean of the paired differences `d`:
/// under H₀ each difference is as likely negative as positive, so the 2ⁿ sign
/// assignments are equally likely; p = #{|Σ sᵢdᵢ| ≥ |Σ dᵢ|} / 2ⁿ, the observed one
/// included. Above [`MAX_EXACT_PAIRS`] pairs, [`MONTE_CARLO_DRAWS`] seeded random
/// assignments.
pub fn sign_flip(d: &[f64]) -> Permutation {
    let observed: f64 = d.iter().sum::<f64>().abs();
    let scale: f64 = d.iter().map(|x| x.abs()).sum();
    let threshold = observed - TIE_TOLERANCE * scale.max(observed);
    let n = d.len();
    if n <= MAX_EXACT_PAIRS {
        let assignments = 1u64 << n;
        let hits = (0..assignments)
            .filter(|mask| {
                let s: f64 = d
                    .iter()
                    .enumerate()
                    .map(|(i, x)| if (mask >> i) & 1 == 1 { -x } else { *x })
                    .sum();
                s.abs() >= threshold
            })
            .count() as u64;
        return Permutation::exact(hits, assignments);
    }
    let mut rng = SplitMix64(MONTE_CARLO_SEED);
    let mut hits = 0u64;
    for _ in 0..MONTE_CARLO_DRAWS {
        let mut s = 0.0;
        for chunk in d.chunks(64) {
            let bits = rng.next();
            for (i, x) in chunk.iter().enumerate() {
                s += if (bits >> i) & 1 == 1 { -x } else { *x };
            }
        }
        hits += u64::from(s.abs() >= threshold);
    }
    Permutation::sampled(hits)
}

/// C(n, k), or `None` when it exceeds `cap`.
fn binomial_up_to(n: usize, k: usize, cap: u64) -> Option<u64> {
    let k = k.min(n.saturating_sub(k));
    let mut c: u128 = 1;
    for i in 0..k {
        // C(n, i + 1) = C(n, i) · (n − i)/(i + 1), exact at every step.
        c = c * (n - i) as u128 / (i + 1) as u128;
        if c > u128::from(cap) {
            return None;
        }
    }
    Some(c as u64)
}

/// Calls `f` with the sum of every `k`-element subset of `z[start..]`, plus `acc`.
fn each_subset_sum(z: &[f64], k: usize, start: usize, acc: f64, f: &mut impl FnMut(f64)) {
    if k == 0 {
        f(acc);
        return;
    }
    for i in start..=z.len() - k {
        each_subset_sum(z, k - 1, i + 1, acc + z[i], f);
    }
}

/// The exact two-sample permutation test of mean(a) − mean(b): under H₀ the labels are
/// exchangeable, so every split of the pooled values into groups of n_a and n_b is
/// equally likely; p = #{|T*| ≥ |T|} / C(n_a + n_b, n_a), the observed split included.
/// Above [`MAX_EXACT_SPLITS`] splits, [`MONTE_CARLO_DRAWS`] seeded random splits.
pub fn two_sample(a: &[f64], b: &[f64]) -> Permutation {
    let (na, nb) = (a.len(), b.len());
    let z: Vec<f64> = a.iter().chain(b).copied().collect();
    let total: f64 = z.iter().sum();
    let stat = |sum_a: f64| sum_a / na as f64 - (total - sum_a) / nb as f64;
    let observed = stat(a.iter().sum()).abs();
    let scale = z.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let threshold = observed - TIE_TOLERANCE * scale.max(observed);
    // Each split is drawn as its smaller group (a shallow recursion, short draws); the
    // other group's sum is the rest of the total.
    let k = na.min(nb);
    let sum_a = |sum_k: f64| if k == na { sum_k } else { total - sum_k };
    if let Some(splits) = binomial_up_to(na + nb, k, MAX_EXACT_SPLITS) {
        let mut hits = 0u64;
        each_subset_sum(&z, k, 0, 0.0, &mut |sum_k| {
            hits += u64::from(stat(sum_a(sum_k)).abs() >= threshold);
        });
        return Permutation::exact(hits, splits);
    }
    // A partial Fisher–Yates shuffle per draw: its first k values are a uniform random
    // group (shuffling the previous draw's order is as uniform as the first).
    let mut rng = SplitMix64(MONTE_CARLO_SEED);
    let mut z = z;
    let mut hits = 0u64;
    for _ in 0..MONTE_CARLO_DRAWS {
        let mut sum_k = 0.0;
        for i in 0..k {
            let j = i + rng.below(z.len() - i);
            z.swap(i, j);
            sum_k += z[i];
        }
        hits += u64::from(stat(sum_a(sum_k)).abs() >= threshold);
    }
    Permutation::sampled(hits)
}

/// Whether `xs` have no spread: max − min within [`TIE_TOLERANCE`] of `scale`.
fn no_spread(xs: &[f64], scale: f64) -> bool {
    let (lo, hi) = xs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
            (lo.min(x), hi.max(x))
        });
    hi - lo <= TIE_TOLERANCE * scale
}

fn max_abs<'a>(xs: impl IntoIterator<Item = &'a f64>) -> f64 {
    xs.into_iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

/// The TOST p-value of H₀: |Δ| ≥ δ for the estimate `d` with standard error `se` on
/// `df` degrees of freedom: max of P(T ≥ (d + δ)/se) and P(T ≤ (d − δ)/se).
pub fn tost(d: f64, se: f64, df: f64, margin: f64) -> Option<f64> {
    if !(se > 0.0) || !se.is_finite() || !(df > 0.0) || !df.is_finite() {
        return None;
    }
    let t = StudentsT::new(0.0, 1.0, df).ok()?;
    let p_lower = t.sf((d + margin) / se);
    let p_upper = t.cdf((d - margin) / se);
    Some(p_lower.max(p_upper)).filter(|p| p.is_finite())
}

/// Why there is no summary: no seed of a side (or no pair) covers the window.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NoSeeds(pub String);

/// The summary contrast of the per-seed averages `a` and `b` by `method`, over `w`,
/// with the equivalence margin `margin` if given.
pub fn summarize(
    a: &SeedAverages,
    b: &SeedAverages,
    method: ContrastMethod,
    w: Window,
    margin: Option<f64>,
) -> Result<ContrastSummary, NoSeeds> {
    let window = format!("[{}, {}] s", w.from_s, w.to_s);
    for (side, s) in [("a", a), ("b", b)] {
        if s.values.is_empty() {
            return Err(NoSeeds(format!(
                "no seed of cell {side} has outputs at or before the start and at or after \
                 the end of {window} ({} left out)",
                s.left_out
            )));
        }
    }
    let mut stats = match method {
        ContrastMethod::Paired => paired(a, b, &window)?,
        ContrastMethod::Welch => welch(a, b),
    };
    let mut method_text = std::mem::take(&mut stats.method);
    let (mut p_tost, mut equivalent) = (None, None);
    if let Some(delta) = margin {
        if stats.all_equal {
            equivalent = Some(stats.difference.abs() < delta);
            method_text.push_str(&format!(
                "; equivalence at ±{delta}: no spread, so equivalent iff |d| < {delta}"
            ));
        } else if let (Some(se), Some(df)) = (stats.se, stats.df) {
            p_tost = tost(stats.difference, se, df, delta);
            equivalent = p_tost.map(|p| p < TOST_ALPHA);
            method_text.push_str(&format!(
                "; equivalence at ±{delta}: two one-sided t tests at 5 % on {} df (TOST)",
                round_df(df)
            ));
        } else {
            method_text.push_str("; equivalence not tested: fewer than two seeds");
        }
    }
    method_text.push_str(&format!(
        "; each seed's value is its time average over {window}, held from each output to the next"
    ));
    let uncovered = a.left_out + b.left_out;
    if stats.left_out > 0 {
        let mut why = Vec::new();
        if uncovered > 0 {
            why.push(format!("{uncovered} without outputs over the whole window"));
        }
        if stats.unpaired > 0 {
            why.push(format!(
                "{} without a partner in the other cell",
                stats.unpaired
            ));
        }
        method_text.push_str(&format!(
            "; {} left out ({})",
            seeds(stats.left_out),
            why.join(", ")
        ));
    }
    Ok(ContrastSummary {
        from_s: w.from_s,
        to_s: w.to_s,
        n: match method {
            ContrastMethod::Paired => stats.n_a,
            ContrastMethod::Welch => stats.n_a + stats.n_b,
        },
        n_a: stats.n_a,
        n_b: stats.n_b,
        left_out: stats.left_out,
        mean_a: stats.mean_a,
        mean_b: stats.mean_b,
        difference: stats.difference,
        ci_low: stats.ci.map(|c| c.0),
        ci_high: stats.ci.map(|c| c.1),
        df: stats.df,
        all_equal: stats.all_equal,
        p_permutation: stats.permutation.p,
        permutations: stats.permutation.assignments,
        exact: stats.permutation.exact,
        margin,
        p_tost,
        equivalent,
        method: method_text,
    })
}

/// `n seed(s)`.
fn seeds(n: u64) -> String {
    format!("{n} seed{}", if n == 1 { "" } else { "s" })
}

/// `x` to six significant digits, without trailing zeros (for sentences).
fn short(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let digits = (5 - x.abs().log10().floor() as i32).clamp(0, 17) as usize;
    let text = format!("{x:.digits$}");
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    }
}

fn round_df(df: f64) -> String {
    if df.fract() == 0.0 {
        format!("{df}")
    } else {
        format!("{df:.1}")
    }
}

/// What [`paired`] and [`welch`] compute.
struct Tested {
    n_a: u64,
    n_b: u64,
    left_out: u64,
    /// Seeds with an average in one cell only (paired).
    unpaired: u64,
    mean_a: f64,
    mean_b: f64,
    difference: f64,
    se: Option<f64>,
    df: Option<f64>,
    ci: Option<(f64, f64)>,
    all_equal: bool,
    permutation: Permutation,
    method: String,
}

fn permutation_text(kind: &str, p: &Permutation) -> String {
    if p.exact {
        format!(
            "exact {kind} permutation test over all {} assignments",
            p.assignments
        )
    } else {
        format!(
            "Monte Carlo {kind} permutation test: {} random assignments (seed {:#x}), \
             p = (1 + hits)/(1 + {})",
            p.assignments, MONTE_CARLO_SEED, p.assignments
        )
    }
}

/// The t interval d ± t·se on `df`, if both are finite and se > 0.
fn t_interval(d: f64, se: f64, df: f64) -> Option<(f64, f64)> {
    if !(se > 0.0) || !se.is_finite() || !df.is_finite() {
        return None;
    }
    t_quantile(df).map(|q| (d - q * se, d + q * se))
}

fn paired(a: &SeedAverages, b: &SeedAverages, window: &str) -> Result<Tested, NoSeeds> {
    let pairs: Vec<(f64, f64)> = a
        .values
        .iter()
        .filter_map(|(seed, x)| b.values.get(seed).map(|y| (*x, *y)))
        .collect();
    if pairs.is_empty() {
        return Err(NoSeeds(format!(
            "no seed has outputs over {window} in both cells"
        )));
    }
    let n = pairs.len() as u64;
    let unpaired = (a.values.len() + b.values.len()) as u64 - 2 * n;
    let d: Vec<f64> = pairs.iter().map(|(x, y)| x - y).collect();
    let (_, mean_d, var) = mean_var(d.iter().copied());
    let (_, mean_a, _) = mean_var(pairs.iter().map(|p| p.0));
    let (_, mean_b, _) = mean_var(pairs.iter().map(|p| p.1));
    let scale = max_abs(pairs.iter().flat_map(|(x, y)| [x, y]));
    let all_equal = n >= 2 && no_spread(&d, scale);
    let permutation = sign_flip(&d);
    let (difference, se, df, ci) = if all_equal {
        (mean_d, None, None, None)
    } else {
        let se = (var / n as f64).sqrt();
        let df = (n as f64) - 1.0;
        let ok = se.is_finite() && n >= 2;
        (
            mean_d,
            ok.then_some(se),
            ok.then_some(df),
            t_interval(mean_d, se, df),
        )
    };
    let mut method = format!(
        "paired: the difference a − b of each seed's time average (n = {n}); {}",
        permutation_text("sign-flip", &permutation)
    );
    method.push_str(&match (all_equal, n) {
        (true, _) => format!(
            "; all {n} seeds differ by exactly {}: no interval",
            short(difference)
        ),
        (false, 1) => "; one pair: no interval".to_string(),
        (false, _) => format!("; 95 % t interval on {} df", n - 1),
    });
    Ok(Tested {
        n_a: n,
        n_b: n,
        left_out: a.left_out + b.left_out + unpaired,
        unpaired,
        mean_a,
        mean_b,
        difference,
        se,
        df,
        ci,
        all_equal,
        permutation,
        method,
    })
}

fn welch(a: &SeedAverages, b: &SeedAverages) -> Tested {
    let xa: Vec<f64> = a.values.values().copied().collect();
    let xb: Vec<f64> = b.values.values().copied().collect();
    let (na, mean_a, va) = mean_var(xa.iter().copied());
    let (nb, mean_b, vb) = mean_var(xb.iter().copied());
    let scale = max_abs(xa.iter().chain(&xb));
    let all_equal = na >= 2 && nb >= 2 && no_spread(&xa, scale) && no_spread(&xb, scale);
    let permutation = two_sample(&xa, &xb);
    let (difference, se, df, ci) = if all_equal {
        (mean_a - mean_b, None, None, None)
    } else {
        let d = mean_a - mean_b;
        let (se, df) = welch_se_df((na, va), (nb, vb));
        let ok = se.is_finite() && se > 0.0 && df.is_finite();
        (d, ok.then_some(se), ok.then_some(df), t_interval(d, se, df))
    };
    let mut method = format!(
        "welch: the difference of the means of each seed's time average (n_a = {na}, n_b = {nb}); {}",
        permutation_text("two-sample", &permutation)
    );
    method.push_str(&match (all_equal, df) {
        (true, _) => format!(
            "; the seeds of each cell all agree, a − b = {} exactly: no interval",
            short(difference)
        ),
        (false, Some(df)) => format!("; Welch's 95 % t interval on {} df", round_df(df)),
        (false, None) => "; no interval: fewer than two seeds in a cell".to_string(),
    });
    Tested {
        n_a: na,
        n_b: nb,
        left_out: a.left_out + b.left_out,
        unpaired: 0,
        mean_a,
        mean_b,
        difference,
        se,
        df,
        ci,
        all_equal,
        permutation,
        method,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: Window = Window {
        from_s: 5.0,
        to_s: 25.0,
    };

    fn averages(values: &[(u64, f64)]) -> SeedAverages {
        SeedAverages {
            values: values.iter().copied().collect(),
            left_out: 0,
        }
    }

    #[test]
    fn the_time_average_holds_each_output_until_the_next() {
        // Outputs 5, 4, 2, 1 at t = 0, 10, 20, 30; window [5, 25], starting between
        // outputs: 5 on [5, 10), 4 on [10, 20), 2 on [20, 25): (25 + 40 + 10)/20.
        let outputs = [(0.0, 5.0), (10.0, 4.0), (20.0, 2.0), (30.0, 1.0)];
        assert_eq!(held_average(&outputs, W), Some(3.75));
        // A window on output times: [10, 30] → (4·10 + 2·10)/20 = 3; the value at the
        // window's end does not count.
        let on = Window {
            from_s: 10.0,
            to_s: 30.0,
        };
        assert_eq!(held_average(&outputs, on), Some(3.0));
        // Inside one output interval: the held value itself.
        let inside = Window {
            from_s: 11.0,
            to_s: 19.0,
        };
        assert_eq!(held_average(&outputs, inside), Some(4.0));
        // No output at or before the start, or none at or after the end: left out.
        assert_eq!(held_average(&outputs[1..], W), None);
        assert_eq!(held_average(&outputs[..3], W), None);
        // An end equal to an output time to 1e-9 relative covers it.
        let near = Window {
            from_s: 0.0,
            to_s: 30.0 + 1e-12,
        };
        assert!(held_average(&outputs, near).is_some());
    }

    #[test]
    fn seeds_without_outputs_over_the_window_are_left_out_and_counted() {
        let mut s = SeedSeries::default();
        for (t, seeds) in [
            (0.0, vec![(1, 5.0), (2, 7.0)]),
            (10.0, vec![(1, 4.0), (2, 6.0), (3, 1.0)]),
            (20.0, vec![(1, 2.0), (3, 1.0)]),
            (30.0, vec![(1, 1.0), (3, 1.0)]),
        ] {
            for (seed, x) in seeds {
                s.push(t, seed, x);
            }
        }
        // Seed 2 has not reached t = 25 yet, seed 3 started after t = 5.
        let avg = seed_averages(&s, W);
        assert_eq!(avg.values, BTreeMap::from([(1, 3.75)]));
        assert_eq!(avg.left_out, 2);
    }

    #[test]
    fn sign_flips_of_one_two_three_give_a_quarter() {
        // ±1 ± 2 ± 3: 6, 4, 2, 0, 0, −2, −4, −6; |·| ≥ 6 twice of 8.
        let p = sign_flip(&[1.0, 2.0, 3.0]);
        assert_eq!((p.p, p.assignments, p.exact), (0.25, 8, true));
        // The order and the sign of the observed statistic do not matter.
        assert_eq!(sign_flip(&[-3.0, -1.0, -2.0]).p, 0.25);
        // Zero differences: every assignment ties.
        assert_eq!(sign_flip(&[0.0, 0.0]).p, 1.0);
        // 1, 2, 3, 4: |Σ| = 10 only for all + or all −: 2 of 16. Against |Σ| = 8 (the
        // 1 negative), also ±(−1 + 2 + 3 + 4): 4 of 16.
        assert_eq!(sign_flip(&[1.0, 2.0, 3.0, 4.0]).p, 2.0 / 16.0);
        assert_eq!(sign_flip(&[-1.0, 2.0, 3.0, 4.0]).p, 4.0 / 16.0);
    }

    #[test]
    fn five_equal_differences_are_all_equal_with_p_two_in_thirty_two() {
        let a = averages(&[(1, 11.0), (2, 12.0), (3, 13.0), (4, 14.0), (5, 15.0)]);
        let b = averages(&[(1, 10.0), (2, 11.0), (3, 12.0), (4, 13.0), (5, 14.0)]);
        let s = summarize(&a, &b, ContrastMethod::Paired, W, Some(0.5)).unwrap();
        assert_eq!((s.n, s.n_a, s.n_b, s.left_out), (5, 5, 5, 0));
        assert!(s.all_equal);
        assert_eq!(
            (s.difference, s.ci_low, s.ci_high, s.df),
            (1.0, None, None, None)
        );
        assert_eq!(
            (s.p_permutation, s.permutations, s.exact),
            (0.0625, 32, true)
        );
        // No spread: equivalent iff |d| < δ, no t test.
        assert_eq!((s.p_tost, s.equivalent), (None, Some(false)));
        let wide = summarize(&a, &b, ContrastMethod::Paired, W, Some(1.5)).unwrap();
        assert_eq!(wide.equivalent, Some(true));
        assert!(
            s.method.contains("all 5 seeds differ by exactly 1"),
            "{}",
            s.method
        );
        // Differences equal but for rounding (10.4 − 10 and 7.4 − 7) count as equal.
        let a = averages(&[(1, 10.4), (2, 7.4)]);
        let b = averages(&[(1, 10.0), (2, 7.0)]);
        let s = summarize(&a, &b, ContrastMethod::Paired, W, None).unwrap();
        assert!(s.all_equal && s.ci_low.is_none(), "{s:?}");
    }

    #[test]
    fn two_sample_splits_are_counted_exactly() {
        // a = 3, 4 and b = 1, 2: T = 2. The six splits of {1, 2, 3, 4} give 2, −2, −1,
        // 0, 0, 1: |T*| ≥ 2 twice.
        let p = two_sample(&[3.0, 4.0], &[1.0, 2.0]);
        assert_eq!((p.assignments, p.exact), (6, true));
        assert!((p.p - 1.0 / 3.0).abs() < 1e-15, "{p:?}");
        // a = 5, 6, 7 and b = 1, 2: T = 4.5, the largest |T*| of the ten splits (the
        // next, a = 1, 2, 5, gives −3.83): p = 1/10.
        let p = two_sample(&[5.0, 6.0, 7.0], &[1.0, 2.0]);
        assert_eq!((p.assignments, p.p), (10, 0.1));
        assert_eq!(binomial_up_to(20, 10, MAX_EXACT_SPLITS), Some(184_756));
        assert_eq!(binomial_up_to(22, 11, MAX_EXACT_SPLITS), None);
    }

    #[test]
    fn many_seeds_fall_back_to_a_seeded_monte_carlo() {
        // 20 pairs: 2²⁰ assignments are too many to list. All differences 1: only the
        // all-+ and all-− assignments reach |Σ| = 20, so the hits are ≈ 2·10⁵/2²⁰ ≈ 0.
        let d = vec![1.0; 20];
        let p = sign_flip(&d);
        assert_eq!((p.assignments, p.exact), (MONTE_CARLO_DRAWS, false));
        assert!(p.p >= 1.0 / 100_001.0 && p.p < 1e-3, "{p:?}");
        assert_eq!(sign_flip(&d), p, "the same draws every time");
        // Differences around 0: p near 1.
        let d: Vec<f64> = (0..20)
            .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        assert!(sign_flip(&d).p > 0.9);
        // Two samples of 12: C(24, 12) = 2.7 million splits. Identical samples: every
        // split is at least as extreme as T = 0.
        let x: Vec<f64> = (0..12).map(f64::from).collect();
        let p = two_sample(&x, &x);
        assert_eq!((p.exact, p.p), (false, 1.0));
        let y: Vec<f64> = x.iter().map(|v| v + 100.0).collect();
        let p = two_sample(&x, &y);
        assert!(p.p < 1e-4, "{p:?}");
    }

    #[test]
    fn the_paired_summary_has_the_one_sample_interval_and_the_tost_of_the_t_distribution() {
        // d = 1, 2, 3, 4, 5: mean 3, s² = 2.5, se = √0.5, 4 df.
        let a = averages(&[(1, 11.0), (2, 22.0), (3, 33.0), (4, 44.0), (5, 55.0)]);
        let b = averages(&[
            (1, 10.0),
            (2, 20.0),
            (3, 30.0),
            (4, 40.0),
            (5, 50.0),
            (6, 1.0),
        ]);
        let s = summarize(&a, &b, ContrastMethod::Paired, W, Some(5.0)).unwrap();
        assert_eq!(
            (s.n, s.left_out, s.difference, s.df),
            (5, 1, 3.0, Some(4.0))
        );
        assert_eq!((s.mean_a, s.mean_b), (33.0, 30.0));
        let half = 2.776_445 * 0.5f64.sqrt();
        assert!((s.ci_low.unwrap() - (3.0 - half)).abs() < 1e-5);
        assert!((s.ci_high.unwrap() - (3.0 + half)).abs() < 1e-5);
        // All five positive: 2 of 32.
        assert_eq!(s.p_permutation, 0.0625);
        // TOST at δ = 5: t_upper = (3 − 5)/√0.5 = −2√2. With 4 df, F(t) = ½ + (x/4)(3 − x²)
        // for x = t/√(4 + t²) = −√(2/3): p_upper = ½ − (7/12)√(2/3) = 0.02371; the other
        // side, t = 8/√0.5, is far smaller.
        let p_upper = 0.5 - 7.0 / 12.0 * (2.0f64 / 3.0).sqrt();
        assert!((s.p_tost.unwrap() - p_upper).abs() < 1e-10, "{s:?}");
        assert_eq!(s.equivalent, Some(true));
        // δ = 4: t = −√2, x = −√(1/3): p = ½ − (2/3)/√3 = 0.1151, not equivalent.
        let s = summarize(&a, &b, ContrastMethod::Paired, W, Some(4.0)).unwrap();
        let p = 0.5 - (2.0 / 3.0) / 3f64.sqrt();
        assert!((s.p_tost.unwrap() - p).abs() < 1e-10, "{s:?}");
        assert_eq!(s.equivalent, Some(false));
        assert!(
            s.method.contains("TOST")
                && s.method
                    .contains("1 seed left out (1 without a partner in the other cell)"),
            "{}",
            s.method
        );
        // Without a margin, no equivalence test.
        let s = summarize(&a, &b, ContrastMethod::Paired, W, None).unwrap();
        assert_eq!((s.margin, s.p_tost, s.equivalent), (None, None, None));
    }

    #[test]
    fn the_welch_summary_uses_the_two_sample_test_and_satterthwaite() {
        // a: 1, 2, 3 (var 1); b: 10, 14 (var 8): d = −10, ν = (13/3)²/(1/18 + 16).
        let a = averages(&[(1, 1.0), (2, 2.0), (3, 3.0)]);
        let b = averages(&[(7, 10.0), (8, 14.0)]);
        let s = summarize(&a, &b, ContrastMethod::Welch, W, Some(1.0)).unwrap();
        assert_eq!((s.n, s.n_a, s.n_b, s.difference), (5, 3, 2, -10.0));
        let nu = (13.0f64 / 3.0).powi(2) / (1.0 / 18.0 + 16.0);
        assert!((s.df.unwrap() - nu).abs() < 1e-12);
        // The observed split is the most extreme of C(5, 3) = 10.
        assert_eq!((s.p_permutation, s.permutations), (0.1, 10));
        // TOST: far from equivalent at ±1.
        let se = (13.0f64 / 3.0).sqrt();
        let t = StudentsT::new(0.0, 1.0, nu).unwrap();
        let expected = t.sf((-10.0 + 1.0) / se).max(t.cdf((-10.0 - 1.0) / se));
        assert!((s.p_tost.unwrap() - expected).abs() < 1e-12);
        assert_eq!(s.equivalent, Some(false));
        // Each cell without spread: the difference is exact.
        let a = averages(&[(1, 4.0), (2, 4.0)]);
        let b = averages(&[(3, 2.5), (4, 2.5), (5, 2.5)]);
        let s = summarize(&a, &b, ContrastMethod::Welch, W, None).unwrap();
        assert!(s.all_equal && s.ci_low.is_none() && s.df.is_none(), "{s:?}");
        assert_eq!((s.difference, s.p_permutation), (1.5, 0.1));
    }

    #[test]
    fn a_side_or_pairs_without_seeds_have_no_summary_and_one_pair_no_interval() {
        let a = averages(&[(1, 1.0)]);
        let none = SeedAverages {
            values: BTreeMap::new(),
            left_out: 3,
        };
        let e = summarize(&a, &none, ContrastMethod::Welch, W, None).unwrap_err();
        assert!(
            e.0.contains("no seed of cell b") && e.0.contains("3 left out"),
            "{e:?}"
        );
        let other = averages(&[(2, 1.0)]);
        let e = summarize(&a, &other, ContrastMethod::Paired, W, None).unwrap_err();
        assert!(e.0.contains("in both cells"), "{e:?}");
        let b = averages(&[(1, 0.0)]);
        let s = summarize(&a, &b, ContrastMethod::Paired, W, Some(2.0)).unwrap();
        assert_eq!(
            (s.n, s.difference, s.ci_low, s.all_equal),
            (1, 1.0, None, false)
        );
        assert_eq!((s.p_permutation, s.p_tost, s.equivalent), (1.0, None, None));
    }
}
