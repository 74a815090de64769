//! A proper score of a cell against measured values: the fair continuous ranked
//! probability score (CRPS) of the cell's seeds at each observation's time, averaged
//! over the observations, with its standard error across seeds (jackknife).
//!
//! For an ensemble x₁…x_m (one value per seed, held from each output time to the next
//! as the envelope holds it) and an observation y, the fair CRPS (Ferro 2014, eq. 5) is
//!   CRPS = (1/m) Σᵢ |xᵢ − y| − 1/(2m(m−1)) Σᵢ Σⱼ |xᵢ − xⱼ|,
//! an unbiased estimate of the CRPS of the distribution the seeds sample, so cells with
//! different seed counts compare fairly; lower is better, 0 only when every seed hits y.
//! It rewards a cell whose seeds are both close to the data and as spread as the data
//! warrant, where the fraction inside [min, max] rewards wide bands. Its noise: the
//! jackknife over seeds, SE² = (m−1)/m Σₖ (θ₍ₖ₎ − θ̄)², θ₍ₖ₎ the score without seed k;
//! two cells whose scores differ by more than about 2·√(SE_a² + SE_b²) are told apart
//! by their seeds. Rejected: the ensemble CRPS with 1/(2m²), which favours cells with
//! more seeds; and a squared error of the mean, which ignores the seed spread.

use std::collections::BTreeMap;

/// The fair CRPS of `ensemble` (at least one value) against `y`; with one member, |x − y|.
pub fn fair_crps(ensemble: &[f64], y: f64) -> f64 {
    let m = ensemble.len() as f64;
    let skill = ensemble.iter().map(|x| (x - y).abs()).sum::<f64>() / m;
    if ensemble.len() < 2 {
        return skill;
    }
    let mut spread = 0.0;
    for (i, a) in ensemble.iter().enumerate() {
        for b in &ensemble[i + 1..] {
            spread += (a - b).abs();
        }
    }
    // Σᵢ Σⱼ counts each pair twice: 2·spread / (2m(m−1)).
    skill - spread / (m * (m - 1.0))
}

/// A cell's per-seed values of one metric by output time.
#[derive(Clone, Debug, Default)]
pub struct SeedValues {
    by_seed: BTreeMap<u64, Vec<(f64, f64)>>,
}

impl SeedValues {
    /// Adds seed `seed`'s value at `t_s` (outputs in increasing time per seed).
    pub fn push(&mut self, seed: u64, t_s: f64, value: f64) {
        self.by_seed.entry(seed).or_default().push((t_s, value));
    }

    pub fn seeds(&self) -> usize {
        self.by_seed.len()
    }

    /// The seeds, in increasing order.
    pub(crate) fn seed_ids(&self) -> impl Iterator<Item = u64> + '_ {
        self.by_seed.keys().copied()
    }

    /// Each seed's outputs (time, value), by seed.
    pub(crate) fn series(&self) -> impl Iterator<Item = (u64, &[(f64, f64)])> + '_ {
        self.by_seed.iter().map(|(&seed, s)| (seed, s.as_slice()))
    }

    /// Each seed's value at `t` by the envelope's rule (the last output at or before t;
    /// none before the first output or after the seed's last), by seed.
    pub(crate) fn at(&self, t: f64) -> Vec<(u64, f64)> {
        self.by_seed
            .iter()
            .filter_map(|(&seed, series)| {
                let last = series.last()?;
                if t > last.0 {
                    return None;
                }
                let i = series.partition_point(|p| p.0 <= t);
                Some((seed, series.get(i.checked_sub(1)?)?.1))
            })
            .collect()
    }
}

/// The jackknife standard error from the leave-one-seed-out replicates θ₍ₖ₎:
/// √((k−1)/k Σ (θ₍ₖ₎ − θ̄)²); `None` below two replicates.
pub(crate) fn jackknife_se(replicates: &[f64]) -> Option<f64> {
    if replicates.len() < 2 {
        return None;
    }
    let k = replicates.len() as f64;
    let mean = replicates.iter().sum::<f64>() / k;
    let ss = replicates.iter().map(|x| (x - mean).powi(2)).sum::<f64>();
    Some(((k - 1.0) / k * ss).sqrt())
}

/// A cell's score against observations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Score {
    /// Observations compared (within the computed times of at least one seed).
    pub compared: u64,
    /// Seeds behind it.
    pub seeds: u64,
    /// The mean fair CRPS over the compared observations.
    pub crps: f64,
    /// Its jackknife standard error across seeds (`None` with fewer than two seeds).
    pub std_error: Option<f64>,
    /// Observations inside the seeds' [min, max] at their time.
    pub inside: u64,
}

/// The mean fair CRPS of `values` against `observations` (t, y) leaving out seed
/// `without`; `None` when no observation has a value.
pub(crate) fn mean_crps(
    values: &SeedValues,
    observations: &[(f64, f64)],
    without: Option<u64>,
) -> Option<(f64, u64, u64)> {
    let (sum, n, inside) = crps_sum(values, observations, without);
    (n > 0).then(|| (sum / n as f64, n, inside))
}

/// The sum of the fair CRPS over the observations some seed reaches (leaving out seed
/// `without`), how many those are, and how many lie inside the seeds' [min, max].
pub(crate) fn crps_sum(
    values: &SeedValues,
    observations: &[(f64, f64)],
    without: Option<u64>,
) -> (f64, u64, u64) {
    let (mut sum, mut n, mut inside) = (0.0, 0u64, 0u64);
    for &(t, y) in observations {
        let ens: Vec<f64> = values
            .at(t)
            .into_iter()
            .filter(|(s, _)| Some(*s) != without)
            .map(|(_, v)| v)
            .collect();
        if ens.is_empty() {
            continue;
        }
        sum += fair_crps(&ens, y);
        n += 1;
        let (lo, hi) = ens
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        if lo <= y && y <= hi {
            inside += 1;
        }
    }
    (sum, n, inside)
}

/// The score of a cell's seeds against observations (t, y); `None` when none is within
/// the computed times.
pub fn score(values: &SeedValues, observations: &[(f64, f64)]) -> Option<Score> {
    let (crps, compared, inside) = mean_crps(values, observations, None)?;
    let m = values.seeds();
    let std_error = (m >= 2)
        .then(|| {
            let loo: Vec<f64> = values
                .seed_ids()
                .filter_map(|k| mean_crps(values, observations, Some(k)).map(|r| r.0))
                .collect();
            jackknife_se(&loo)
        })
        .flatten();
    Some(Score {
        compared,
        seeds: m as u64,
        crps,
        std_error,
        inside,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fair_crps_matches_its_formula_and_is_zero_only_for_a_perfect_ensemble() {
        assert_eq!(fair_crps(&[3.0], 5.0), 2.0);
        // {1, 3} against 2: skill (1 + 1)/2 = 1, spread |1 − 3| · 2 / (2·2·1) = 1.
        assert_eq!(fair_crps(&[1.0, 3.0], 2.0), 0.0);
        assert_eq!(fair_crps(&[4.0, 4.0, 4.0], 4.0), 0.0);
        // {0, 1, 2} against 5: skill (5 + 4 + 3)/3 = 4; pairs 1 + 2 + 1 = 4, twice over
        // 2·3·2 = 12: 8/12.
        assert!((fair_crps(&[0.0, 1.0, 2.0], 5.0) - (4.0 - 8.0 / 12.0)).abs() < 1e-12);
        // Unbiased: over every two-member draw from {0, 2} (equally likely), the mean
        // fair score against y = 0 is the CRPS of that distribution, E|X| − ½E|X − X′|
        // = 1 − ½ = 0.5.
        let draws = [[0.0, 0.0], [0.0, 2.0], [2.0, 0.0], [2.0, 2.0]];
        let mean = draws.iter().map(|d| fair_crps(d, 0.0)).sum::<f64>() / 4.0;
        assert_eq!(mean, 0.5);
        assert!((fair_crps(&[0.0, 2.0, 0.0, 2.0], 0.0) - (1.0 - 8.0 / 12.0)).abs() < 1e-12);
    }

    #[test]
    fn observations_are_scored_against_the_held_seed_values_with_a_jackknife_error() {
        let mut v = SeedValues::default();
        for (seed, counts) in [
            (1, [10.0, 6.0, 4.0]),
            (2, [12.0, 8.0, 4.0]),
            (3, [14.0, 7.0, 5.0]),
        ] {
            for (i, c) in counts.iter().enumerate() {
                v.push(seed, i as f64, *c);
            }
        }
        // t = 1.5 holds t = 1: {6, 8, 7}; t = 2: {4, 4, 5}; t = 9 is after every output.
        let obs = [(1.5, 7.0), (2.0, 4.0), (9.0, 1.0)];
        let s = score(&v, &obs).unwrap();
        assert_eq!((s.compared, s.seeds, s.inside), (2, 3, 2));
        let expected = (fair_crps(&[6.0, 8.0, 7.0], 7.0) + fair_crps(&[4.0, 4.0, 5.0], 4.0)) / 2.0;
        assert!((s.crps - expected).abs() < 1e-12);
        // The jackknife by hand.
        let loo = [
            (fair_crps(&[8.0, 7.0], 7.0) + fair_crps(&[4.0, 5.0], 4.0)) / 2.0,
            (fair_crps(&[6.0, 7.0], 7.0) + fair_crps(&[4.0, 5.0], 4.0)) / 2.0,
            (fair_crps(&[6.0, 8.0], 7.0) + fair_crps(&[4.0, 4.0], 4.0)) / 2.0,
        ];
        let mean = loo.iter().sum::<f64>() / 3.0;
        let se = (2.0 / 3.0 * loo.iter().map(|x| (x - mean).powi(2)).sum::<f64>()).sqrt();
        assert!((s.std_error.unwrap() - se).abs() < 1e-12);
        // Nothing within the computed times: no score; one seed: no error.
        assert_eq!(score(&v, &[(-1.0, 3.0), (9.0, 1.0)]), None);
        let mut one = SeedValues::default();
        one.push(1, 0.0, 3.0);
        assert_eq!(score(&one, &[(0.0, 5.0)]).unwrap().std_error, None);
    }
}
