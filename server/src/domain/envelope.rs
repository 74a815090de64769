//! Measured values against the computed cross-seed envelope: for each observation, the
//! cell's min, mean and max across seeds at the observation's time, and whether the
//! value lies in [min, max]. The fraction of observations inside is the figure of merit
//! of the published comparison with microscopy (89 % for 1:2:25, 91 % for 1:1:15).
//!
//! Between two output times t₀ ≤ t < t₁ each statistic is the one at t₀: the band holds
//! the last output, which is how the dashboard and `raftsweep plot` draw it, so an
//! observation drawn outside the band is counted outside. Observations before the first
//! or after the last output time with statistics are not compared. Rejected: linear
//! interpolation in t, which disagreed with the stepped figure (an observation drawn ten
//! domains below the band counted as inside), and the nearest output time, which on the
//! usual logarithmic output grid moves a late observation by up to half a decade.

use raftsweep_api::types::{InsideFraction, Summary};
use std::collections::BTreeMap;

/// The rule as the envelope reply states it.
pub const INTERPOLATION: &str = "step-wise: between two output times the statistics of the \
     earlier one (the band holds the last output, as the figures draw it); exact at output \
     times; observations outside the computed output times are not compared";

/// One cell's statistics of one metric, by increasing output time.
#[derive(Clone, Debug, Default)]
pub struct Band {
    points: Vec<(f64, u64, Summary)>,
}

/// The statistics of a band at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct At {
    pub n_seeds: u64,
    pub min: f64,
    pub mean: f64,
    pub max: f64,
}

impl At {
    pub fn contains(&self, value: f64) -> bool {
        self.min <= value && value <= self.max
    }
}

impl Band {
    /// A band from `(t_s, n_seeds, summary)` points in any order.
    pub fn new(mut points: Vec<(f64, u64, Summary)>) -> Self {
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        Self { points }
    }

    /// The statistics at `t` by the rule of [`INTERPOLATION`]; `None` outside.
    pub fn at(&self, t: f64) -> Option<At> {
        let i = self.points.partition_point(|p| p.0 < t);
        let (t1, n1, s1) = *self.points.get(i)?;
        if t1 == t {
            return Some(At {
                n_seeds: n1,
                min: s1.min,
                mean: s1.mean,
                max: s1.max,
            });
        }
        let (_, n0, s0) = *self.points.get(i.checked_sub(1)?)?;
        Some(At {
            n_seeds: n0,
            min: s0.min,
            mean: s0.mean,
            max: s0.max,
        })
    }
}

/// Counts of compared and inside observations, by a key.
#[derive(Debug, Default)]
pub struct Tally {
    by: BTreeMap<Option<String>, (u64, u64)>,
}

impl Tally {
    pub fn add(&mut self, key: Option<&str>, inside: bool) {
        let e = self.by.entry(key.map(str::to_string)).or_default();
        e.0 += 1;
        e.1 += u64::from(inside);
    }

    /// One fraction per key, keys in order (`None` first).
    pub fn fractions(&self) -> Vec<InsideFraction> {
        self.by
            .iter()
            .map(|(k, &(compared, inside))| fraction(k.clone(), compared, inside))
            .collect()
    }

    /// Everything added, under the key `None`.
    pub fn total(&self) -> InsideFraction {
        let (c, i) = self
            .by
            .values()
            .fold((0, 0), |(c, i), &(dc, di)| (c + dc, i + di));
        fraction(None, c, i)
    }
}

fn fraction(key: Option<String>, compared: u64, inside: u64) -> InsideFraction {
    InsideFraction {
        key,
        compared,
        inside,
        fraction: (compared > 0).then(|| inside as f64 / compared as f64),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(min: f64, mean: f64, max: f64) -> Summary {
        Summary {
            mean,
            min,
            max,
            std: None,
        }
    }

    fn band() -> Band {
        Band::new(vec![
            (10.0, 3, s(4.0, 6.0, 9.0)),
            (0.0, 3, s(20.0, 25.0, 30.0)),
            (1.0, 2, s(10.0, 12.0, 14.0)),
        ])
    }

    #[test]
    fn output_times_give_their_own_values() {
        let b = band();
        assert_eq!(
            b.at(1.0),
            Some(At {
                n_seeds: 2,
                min: 10.0,
                mean: 12.0,
                max: 14.0
            })
        );
        assert_eq!(b.at(0.0).unwrap().mean, 25.0);
        assert_eq!(b.at(10.0).unwrap().max, 9.0);
    }

    #[test]
    fn between_output_times_the_band_holds_the_earlier_output() {
        let at = band().at(5.5).unwrap();
        // Between t = 1 (10, 12, 14; 2 seeds) and t = 10 (4, 6, 9; 3 seeds).
        assert_eq!((at.min, at.mean, at.max), (10.0, 12.0, 14.0));
        assert_eq!(at.n_seeds, 2, "the earlier output's seeds");
        assert_eq!(band().at(9.999).unwrap().min, 10.0);
        // Drawn below the held band, so outside, although a line from (1, 10) to
        // (10, 4) would pass under it.
        assert!(!at.contains(7.0));
        assert!(at.contains(10.0) && at.contains(14.0) && !at.contains(14.1));
    }

    #[test]
    fn outside_the_output_times_nothing_is_compared() {
        assert_eq!(band().at(10.5), None);
        assert_eq!(band().at(-0.1), None);
        assert_eq!(Band::default().at(1.0), None);
    }

    #[test]
    fn fractions_by_key_and_overall() {
        let mut t = Tally::default();
        t.add(Some("v1"), true);
        t.add(Some("v1"), false);
        t.add(None, true);
        t.add(Some("v2"), true);
        let f = t.fractions();
        assert_eq!(f.len(), 3);
        assert_eq!(f[0].key, None);
        assert_eq!(
            (f[1].compared, f[1].inside, f[1].fraction),
            (2, 1, Some(0.5))
        );
        let all = t.total();
        assert_eq!((all.compared, all.inside, all.fraction), (4, 3, Some(0.75)));
        assert_eq!(Tally::default().total().fraction, None);
    }
}
