//! Samples waiting to be acknowledged by the server, and when to send them.
//!
//! A sample stays in the outbox until an upload containing it succeeded, so a server
//! restart or a dropped connection never loses one (uploads are idempotent by run,
//! attempt and output index, so re-sending is safe). A batch is due when
//! [`MAX_BATCH`] samples wait or the oldest has waited [`MAX_AGE`], whichever first.

use raftsweep_api::types::SampleRecord;
use std::collections::VecDeque;
use std::time::Duration;
use tokio::time::Instant;

/// Most samples in one upload.
pub const MAX_BATCH: usize = 64;
/// Longest a sample waits before its batch is due.
pub const MAX_AGE: Duration = Duration::from_secs(1);

/// Pending samples in output order, each with the time it arrived.
#[derive(Debug)]
pub struct Outbox {
    pending: VecDeque<(Instant, SampleRecord)>,
    max_batch: usize,
    max_age: Duration,
    received: u32,
}

impl Default for Outbox {
    fn default() -> Self {
        Self::new(MAX_BATCH, MAX_AGE)
    }
}

impl Outbox {
    /// An outbox sending at most `max_batch` samples at once, none later than `max_age`
    /// after it arrived (when the server answers).
    ///
    /// # Panics
    /// If `max_batch` is 0.
    pub fn new(max_batch: usize, max_age: Duration) -> Self {
        assert!(max_batch > 0, "a batch holds at least one sample");
        Self {
            pending: VecDeque::new(),
            max_batch,
            max_age,
            received: 0,
        }
    }

    /// Adds a sample that arrived at `now`.
    pub fn push(&mut self, record: SampleRecord, now: Instant) {
        self.pending.push_back((now, record));
        self.received += 1;
    }

    /// Samples not yet acknowledged.
    pub fn len(&self) -> usize {
        self.pending.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pending.is_empty()
    }

    /// Samples pushed since the outbox was made (acknowledged or not): the run's
    /// `outputs` once the solver has returned.
    pub fn received(&self) -> u32 {
        self.received
    }

    /// When the next batch falls due by age (`None` when empty).
    pub fn deadline(&self) -> Option<Instant> {
        self.pending.front().map(|(at, _)| *at + self.max_age)
    }

    /// Whether a batch should be sent at `now`: enough samples wait, or the oldest has
    /// waited long enough.
    pub fn is_due(&self, now: Instant) -> bool {
        self.pending.len() >= self.max_batch || self.deadline().is_some_and(|d| now >= d)
    }

    /// The next batch (the oldest samples, at most `max_batch`), left in the outbox
    /// until [`Outbox::ack`].
    pub fn batch(&self) -> Vec<SampleRecord> {
        self.pending
            .iter()
            .take(self.max_batch)
            .map(|(_, r)| r.clone())
            .collect()
    }

    /// Drops the `n` oldest samples: the server has acknowledged them.
    pub fn ack(&mut self, n: usize) {
        let n = n.min(self.pending.len());
        self.pending.drain(..n);
    }

    /// Forgets everything pending (the run was given back).
    pub fn clear(&mut self) {
        self.pending.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use raftsweep_solver::observables::Sample;

    fn record(i: u32) -> SampleRecord {
        SampleRecord {
            output_index: i,
            sample: Sample {
                t_s: f64::from(i),
                dt_s: 0.0,
                step: u64::from(i),
                rejected_steps: 0,
                area_fraction: 0.29,
                perimeter_r: 0.0,
                isoline_length_r: 0.0,
                domains_lo: 1,
                domains_ld: 1,
                domain_count: 1,
                energy_ch: 0.1,
                krylov_iters: 0,
                wall_s: 0.0,
                max_speed_um_s: 0.0,
                kinetic_energy: 0.0,
                energy_total: 0.0,
                normal_velocity_l2: 0.0,
                divergence_l2: 0.0,
                stokes_solves: 0,
                stokes_iters: 0,
            },
        }
    }

    #[test]
    fn an_empty_outbox_is_never_due() {
        let o = Outbox::default();
        assert!(o.is_empty());
        assert_eq!(o.deadline(), None);
        assert!(!o.is_due(Instant::now() + Duration::from_secs(3600)));
    }

    #[test]
    fn a_batch_falls_due_when_the_oldest_sample_has_waited_a_second() {
        let t0 = Instant::now();
        let mut o = Outbox::default();
        o.push(record(0), t0);
        o.push(record(1), t0 + Duration::from_millis(600));
        assert!(!o.is_due(t0 + Duration::from_millis(999)));
        assert_eq!(o.deadline(), Some(t0 + MAX_AGE));
        assert!(o.is_due(t0 + MAX_AGE));
    }

    #[test]
    fn a_batch_falls_due_at_once_when_64_samples_wait() {
        let t0 = Instant::now();
        let mut o = Outbox::default();
        for i in 0..63 {
            o.push(record(i), t0);
        }
        assert!(!o.is_due(t0));
        o.push(record(63), t0);
        assert!(o.is_due(t0));
    }

    #[test]
    fn batches_take_the_oldest_64_and_keep_them_until_acknowledged() {
        let t0 = Instant::now();
        let mut o = Outbox::default();
        for i in 0..100 {
            o.push(record(i), t0 + Duration::from_millis(u64::from(i)));
        }
        let first = o.batch();
        assert_eq!(first.len(), 64);
        assert_eq!(first[0].output_index, 0);
        assert_eq!(first[63].output_index, 63);
        // Not acknowledged (the upload failed): the same batch again.
        assert_eq!(o.batch(), first);
        o.ack(first.len());
        let rest = o.batch();
        assert_eq!(rest.len(), 36);
        assert_eq!(rest[0].output_index, 64);
        // The remainder's deadline is its own oldest sample's.
        assert_eq!(o.deadline(), Some(t0 + Duration::from_millis(64) + MAX_AGE));
        o.ack(rest.len());
        assert!(o.is_empty());
        assert_eq!(o.received(), 100);
    }

    #[test]
    fn acknowledging_more_than_pending_empties_the_outbox() {
        let mut o = Outbox::new(4, MAX_AGE);
        o.push(record(0), Instant::now());
        o.ack(10);
        assert!(o.is_empty());
    }
}
