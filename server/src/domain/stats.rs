//! Cross-seed statistics of a cell's time series (service.md, "REST": stats).
//!
//! For each cell and output index: the number of seeds, and for every metric of
//! [`raftsweep_api::columns::metrics`] the mean, minimum, maximum and sample standard
//! deviation across seeds.
//!
//! # Computed on read, not stored
//!
//! service.md sketches a stored `cell_stats` table (n, mean, min, max, M2) updated as
//! samples arrive. This server instead folds the samples on every request, in one pass
//! over a single query ordered by (cell position, output index), with Welford's
//! update. The reasons:
//!
//! - A run can be re-attempted: its new attempt's samples replace the old attempt's in
//!   the statistics. Welford's M2 cannot be "un-added" exactly, so a stored aggregate
//!   would have to be rebuilt anyway; folding the current attempt's samples of the runs
//!   in state `running` or `succeeded` never double counts and needs no bookkeeping.
//! - Statistics are live for free (a sample is visible the moment it is committed), and
//!   the sample upload path stays one `INSERT OR IGNORE` per row.
//! - The cost is one scan of the sweep's samples per request (read in place, see
//!   `store::raw`, and sorted by SQLite): about one second per million samples on the
//!   reference machine (2 cores).

use raftsweep_api::Sample;
use raftsweep_api::columns;
use raftsweep_api::types::{StatsPoint, Summary};
use std::collections::BTreeMap;

/// Welford's running mean and M2 (sum of squared deviations), with min and max.
///
/// Update for the n-th value x: δ = x − mean; mean += δ/n; M2 += δ·(x − mean).
/// The sample variance is M2/(n − 1). Unlike the two-pass Σx² − n·mean² formula it does
/// not lose precision when the spread is small compared with the mean.
#[derive(Clone, Copy, Debug)]
pub struct Welford {
    n: u64,
    mean: f64,
    m2: f64,
    min: f64,
    max: f64,
}

impl Default for Welford {
    fn default() -> Self {
        Self {
            n: 0,
            mean: 0.0,
            m2: 0.0,
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
        }
    }
}

impl Welford {
    pub fn push(&mut self, x: f64) {
        self.n += 1;
        let delta = x - self.mean;
        self.mean += delta / self.n as f64;
        self.m2 += delta * (x - self.mean);
        self.min = self.min.min(x);
        self.max = self.max.max(x);
    }

    pub fn n(&self) -> u64 {
        self.n
    }

    pub fn mean(&self) -> f64 {
        self.mean
    }

    /// Sample standard deviation (n − 1); `None` for fewer than two values.
    pub fn std(&self) -> Option<f64> {
        (self.n >= 2).then(|| (self.m2.max(0.0) / (self.n - 1) as f64).sqrt())
    }

    /// The summary, `None` when nothing was pushed.
    pub fn summary(&self) -> Option<Summary> {
        (self.n > 0).then(|| Summary {
            mean: self.mean,
            min: self.min,
            max: self.max,
            std: self.std(),
        })
    }
}

/// Accumulates the samples of one cell at one output index, one per seed.
#[derive(Clone, Debug)]
pub struct PointAccumulator {
    output_index: u32,
    t_s: Welford,
    metrics: Vec<Welford>,
}

impl PointAccumulator {
    pub fn new(output_index: u32, n_metrics: usize) -> Self {
        Self {
            output_index,
            t_s: Welford::default(),
            metrics: vec![Welford::default(); n_metrics],
        }
    }

    /// Adds one seed's sample; `names` are the metric names, in the order given to `new`.
    pub fn push(&mut self, names: &[&str], sample: &Sample) {
        self.t_s.push(sample.t_s);
        for (acc, name) in self.metrics.iter_mut().zip(names) {
            if let Some(x) = columns::metric(sample, name) {
                acc.push(x);
            }
        }
    }

    /// The statistics point; its `t_s` is the mean output time over the seeds (they
    /// share one output schedule, so all are equal).
    pub fn finish(&self, names: &[&str]) -> StatsPoint {
        let metrics: BTreeMap<String, Summary> = names
            .iter()
            .zip(&self.metrics)
            .filter_map(|(name, acc)| acc.summary().map(|s| (name.to_string(), s)))
            .collect();
        StatsPoint {
            output_index: self.output_index,
            t_s: self.t_s.mean(),
            n_seeds: self.t_s.n(),
            metrics,
        }
    }
}

/// Folds samples arriving ordered by (cell, output index) into one [`StatsPoint`] per
/// (cell, output index).
#[derive(Debug)]
pub struct StatsFold<K> {
    names: Vec<&'static str>,
    current: Option<(K, PointAccumulator)>,
    done: Vec<(K, StatsPoint)>,
}

impl<K: PartialEq + Copy> Default for StatsFold<K> {
    fn default() -> Self {
        Self::new()
    }
}

impl<K: PartialEq + Copy> StatsFold<K> {
    /// A fold over every metric of [`columns::metrics`].
    pub fn new() -> Self {
        Self::of(columns::metrics())
    }

    /// A fold over `names` only: a figure of one metric costs a twentieth of the work
    /// of all of them.
    pub fn of(names: Vec<&'static str>) -> Self {
        Self {
            names,
            current: None,
            done: Vec::new(),
        }
    }

    /// Adds the sample of one seed of `cell` at `output_index`. Samples must arrive
    /// ordered by (cell, output index); a new key closes the previous point.
    pub fn push(&mut self, cell: K, output_index: u32, sample: &Sample) {
        let same = matches!(&self.current, Some((k, acc)) if *k == cell && acc.output_index == output_index);
        if !same {
            self.flush();
            self.current = Some((cell, PointAccumulator::new(output_index, self.names.len())));
        }
        if let Some((_, acc)) = &mut self.current {
            acc.push(&self.names, sample);
        }
    }

    fn flush(&mut self) {
        if let Some((k, acc)) = self.current.take() {
            self.done.push((k, acc.finish(&self.names)));
        }
    }

    /// Every point, in arrival order, tagged with its cell.
    pub fn finish(mut self) -> Vec<(K, StatsPoint)> {
        self.flush();
        self.done
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_pass(xs: &[f64]) -> (f64, f64) {
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
        (mean, var.sqrt())
    }

    #[test]
    fn welford_agrees_with_the_two_pass_formula() {
        let xs = [3.0, 1.5, 4.25, 1e-3, 9.0, 2.5, 6.125];
        let mut w = Welford::default();
        xs.iter().for_each(|&x| w.push(x));
        let (mean, std) = two_pass(&xs);
        let s = w.summary().unwrap();
        assert!((s.mean - mean).abs() < 1e-12);
        assert!((s.std.unwrap() - std).abs() < 1e-12);
        assert_eq!((s.min, s.max), (1e-3, 9.0));
    }

    #[test]
    fn welford_keeps_precision_where_sum_of_squares_does_not() {
        // Values near 1e9 with a spread of 1: Σx² − n·mean² cancels catastrophically.
        let xs: Vec<f64> = (0..10).map(|i| 1e9 + i as f64).collect();
        let mut w = Welford::default();
        xs.iter().for_each(|&x| w.push(x));
        let (_, std) = two_pass(&xs);
        assert!((w.std().unwrap() - std).abs() < 1e-9, "{:?}", w.std());
    }

    #[test]
    fn one_seed_has_no_standard_deviation() {
        let mut w = Welford::default();
        assert!(w.summary().is_none());
        w.push(2.0);
        let s = w.summary().unwrap();
        assert_eq!((s.mean, s.min, s.max, s.std), (2.0, 2.0, 2.0, None));
    }

    #[test]
    fn the_fold_closes_a_point_per_cell_and_output_index() {
        let sample = |t: f64, e: f64| Sample {
            t_s: t,
            energy_ch: e,
            domain_count: 2,
            ..Sample::default()
        };
        let mut fold = StatsFold::<i64>::new();
        fold.push(1, 0, &sample(0.0, 1.0));
        fold.push(1, 0, &sample(0.0, 3.0));
        fold.push(1, 1, &sample(1.0, 0.5));
        fold.push(2, 0, &sample(0.0, 7.0));
        let points = fold.finish();
        assert_eq!(points.len(), 3);
        let (cell, p) = &points[0];
        assert_eq!((*cell, p.output_index, p.n_seeds), (1, 0, 2));
        let e = p.metrics["energy_ch"];
        assert_eq!((e.mean, e.min, e.max), (2.0, 1.0, 3.0));
        assert!((e.std.unwrap() - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(p.metrics["domain_count"].std, Some(0.0));
        assert_eq!(points[1].1.metrics["energy_ch"].std, None);
        assert_eq!((points[2].0, points[2].1.t_s), (2, 0.0));
        assert_eq!(p.metrics.len(), columns::metrics().len());
    }
}
