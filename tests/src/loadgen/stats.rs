//! Latency histograms as sorted vectors, and the few numbers a report needs.

use serde::Serialize;
use std::time::Duration;

/// Every latency of one kind of request, in the order they were recorded.
#[derive(Clone, Debug, Default)]
pub struct Latencies(Vec<Duration>);

impl Latencies {
    pub fn push(&mut self, d: Duration) {
        self.0.push(d);
    }

    pub fn extend(&mut self, other: Latencies) {
        self.0.extend(other.0);
    }

    pub fn len(&self) -> usize {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Percentiles by nearest rank (p99 of 100 values is the 99th smallest).
    pub fn summary(&self) -> LatencySummary {
        let mut v = self.0.clone();
        v.sort_unstable();
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        let rank = |p: f64| -> f64 {
            if v.is_empty() {
                return f64::NAN;
            }
            let i = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
            ms(v[i])
        };
        let mean_ms = if v.is_empty() {
            f64::NAN
        } else {
            v.iter().map(|d| ms(*d)).sum::<f64>() / v.len() as f64
        };
        LatencySummary {
            n: v.len(),
            mean_ms,
            p50_ms: rank(0.50),
            p99_ms: rank(0.99),
            max_ms: v.last().map_or(f64::NAN, |d| ms(*d)),
        }
    }
}

/// Percentiles of a [`Latencies`] in milliseconds (`NaN` when empty).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct LatencySummary {
    pub n: usize,
    pub mean_ms: f64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

/// Requests that failed, and the first few messages (a report shows them verbatim).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Errors {
    pub count: u64,
    pub first: Vec<String>,
}

impl Errors {
    const KEEP: usize = 8;

    pub fn record(&mut self, what: impl std::fmt::Display) {
        self.count += 1;
        if self.first.len() < Self::KEEP {
            self.first.push(what.to_string());
        }
    }

    pub fn extend(&mut self, other: Errors) {
        self.count += other.count;
        for m in other.first {
            if self.first.len() < Self::KEEP {
                self.first.push(m);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_use_the_nearest_rank() {
        let mut l = Latencies::default();
        for ms in 1..=100 {
            l.push(Duration::from_millis(ms));
        }
        let s = l.summary();
        assert_eq!(
            (s.n, s.p50_ms, s.p99_ms, s.max_ms),
            (100, 50.0, 99.0, 100.0)
        );
        assert!(Latencies::default().summary().p99_ms.is_nan());
    }
}
