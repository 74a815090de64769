//! Progress and ETA of a sweep from its run tallies.

use raftsweep_api::types::StateCounts;

/// What the store tallies about a sweep's runs.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunTally {
    pub counts: StateCounts,
    /// Σ over running runs of `api::types::Progress::fraction` (log-scaled time).
    pub running_fraction: f64,
    /// Σ over cancelled runs of how far each got (the same fraction): a cancelled run
    /// counts for the work it did, so a cancelled sweep never shows 100 %.
    pub cancelled_fraction: f64,
    /// Mean wall time of the succeeded runs computed here (not reused), in s (`None`
    /// before the first).
    pub mean_succeeded_wall_s: Option<f64>,
}

impl RunTally {
    /// Fraction done in [0, 1]: succeeded, reused and failed runs count 1, running and cancelled
    /// runs the fraction of their time they reached, queued and waiting runs 0.
    /// Rejected: cancelled runs counting 1, which showed a sweep cancelled at the start
    /// as 100 % done.
    pub fn progress(&self) -> f64 {
        let total = self.counts.total();
        if total == 0 {
            return 0.0;
        }
        let c = &self.counts;
        let done = (c.succeeded + c.reused + c.failed) as f64
            + self.running_fraction
            + self.cancelled_fraction;
        (done / total as f64).clamp(0.0, 1.0)
    }

    /// Run-equivalents still to compute: pending runs count 1, running runs their
    /// remaining fraction.
    pub fn remaining(&self) -> f64 {
        let c = &self.counts;
        ((c.queued + c.retry_wait + c.running) as f64 - self.running_fraction).max(0.0)
    }

    /// Seconds to completion: mean wall time of succeeded runs × remaining
    /// run-equivalents / max(1, runs in flight); `None` until a run has succeeded.
    pub fn eta_s(&self) -> Option<f64> {
        let wall = self.mean_succeeded_wall_s?;
        let in_flight = self.counts.running.max(1) as f64;
        Some(wall * self.remaining() / in_flight)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progress_counts_finished_runs_whole_and_running_runs_by_time() {
        let mut t = RunTally::default();
        t.counts.succeeded = 1;
        t.counts.running = 2;
        t.counts.queued = 1;
        t.running_fraction = 0.5 + 0.25;
        assert!((t.progress() - 1.75 / 4.0).abs() < 1e-12);
        assert_eq!(t.eta_s(), None);
        t.mean_succeeded_wall_s = Some(100.0);
        // remaining = 1 queued + (2 − 0.75) running = 2.25; two in flight.
        assert!((t.eta_s().unwrap() - 112.5).abs() < 1e-9);
    }

    #[test]
    fn cancelled_runs_count_for_the_time_they_reached() {
        let mut t = RunTally::default();
        t.counts.succeeded = 1;
        t.counts.cancelled = 3;
        t.cancelled_fraction = 0.5; // one got half-way, two never started
        assert!((t.progress() - 1.5 / 4.0).abs() < 1e-12);
        t.counts.succeeded = 0;
        t.cancelled_fraction = 0.0;
        assert_eq!(t.progress(), 0.0, "cancelled before anything ran");
    }

    #[test]
    fn an_empty_sweep_has_no_progress_and_a_finished_one_no_eta_left() {
        assert_eq!(RunTally::default().progress(), 0.0);
        let mut t = RunTally::default();
        t.counts.succeeded = 3;
        t.mean_succeeded_wall_s = Some(10.0);
        assert_eq!(t.progress(), 1.0);
        assert_eq!(t.eta_s(), Some(0.0));
        // Runs served from stored results are done.
        let mut r = RunTally::default();
        r.counts.reused = 4;
        r.counts.succeeded = 1;
        r.counts.queued = 1;
        assert!((r.progress() - 5.0 / 6.0).abs() < 1e-12);
    }
}
