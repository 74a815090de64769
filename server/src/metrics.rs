//! Prometheus counters, and the text exposition of `/metrics`.
//!
//! Counters live in atomics bumped on the request path; gauges (runs by state,
//! workers) are read from the database at scrape time.

use raftsweep_api::types::RunState;
use std::fmt::Write;
use std::sync::atomic::{AtomicU64, Ordering};

/// Process-lifetime counters.
#[derive(Debug, Default)]
pub struct Metrics {
    pub claims: AtomicU64,
    pub heartbeats: AtomicU64,
    pub samples_inserted: AtomicU64,
    pub samples_duplicate: AtomicU64,
    pub stale_lease_rejections: AtomicU64,
    pub reaped_leases: AtomicU64,
    pub checkpoints_stored: AtomicU64,
    /// Attempts that started from a checkpoint instead of t = 0.
    pub resumes: AtomicU64,
    /// Claims that got a run, and the time they long-polled for it (µs, summed).
    pub claim_wait_us: AtomicU64,
    /// Claims that ended without a run (the poll ran out).
    pub claims_empty: AtomicU64,
    /// HTTP replies by status class 1xx … 5xx (index 0 … 4).
    pub http_requests: [AtomicU64; 5],
}

/// The gauges read at scrape time.
#[derive(Clone, Debug, Default)]
pub struct Gauges {
    pub runs_by_state: Vec<(RunState, u64)>,
    /// Per sweep with work left (active or paused): queued, running and retry_wait runs.
    pub sweep_runs: Vec<SweepRuns>,
    /// Workers heard from within three lease lengths, and within the last minute.
    pub workers: u64,
    pub workers_last_minute: u64,
    pub sweeps: u64,
    /// Age of the longest-waiting claimable run (s; 0 with none).
    pub oldest_claimable_s: f64,
}

/// The unfinished runs of one sweep (`Gauges::sweep_runs`).
#[derive(Clone, Debug, Default)]
pub struct SweepRuns {
    pub sweep_id: i64,
    pub queued: u64,
    pub running: u64,
    pub retry_wait: u64,
}

impl Metrics {
    pub fn inc(counter: &AtomicU64, n: u64) {
        counter.fetch_add(n, Ordering::Relaxed);
    }

    /// Counts a reply with `status`.
    pub fn count_http(&self, status: u16) {
        let class = (status / 100).clamp(1, 5) as usize - 1;
        Self::inc(&self.http_requests[class], 1);
    }

    /// The Prometheus text exposition (version 0.0.4).
    pub fn render(&self, g: &Gauges) -> String {
        let mut out = String::new();
        let load = |c: &AtomicU64| c.load(Ordering::Relaxed);
        let mut counter = |name: &str, help: &str, v: u64| {
            let _ = writeln!(out, "# HELP {name} {help}");
            let _ = writeln!(out, "# TYPE {name} counter");
            let _ = writeln!(out, "{name} {v}");
        };
        counter(
            "raftsweep_claims_total",
            "Runs leased to workers.",
            load(&self.claims),
        );
        counter(
            "raftsweep_heartbeats_total",
            "Heartbeats accepted.",
            load(&self.heartbeats),
        );
        counter(
            "raftsweep_samples_inserted_total",
            "Samples stored.",
            load(&self.samples_inserted),
        );
        counter(
            "raftsweep_samples_duplicate_total",
            "Samples uploaded again and ignored.",
            load(&self.samples_duplicate),
        );
        counter(
            "raftsweep_stale_lease_rejections_total",
            "Worker writes refused for a stale lease token (409).",
            load(&self.stale_lease_rejections),
        );
        counter(
            "raftsweep_reaped_leases_total",
            "Expired leases taken back by the reaper.",
            load(&self.reaped_leases),
        );
        counter(
            "raftsweep_checkpoints_stored_total",
            "Checkpoints stored by workers.",
            load(&self.checkpoints_stored),
        );
        counter(
            "raftsweep_resumes_total",
            "Attempts that resumed from a checkpoint.",
            load(&self.resumes),
        );
        let _ = writeln!(
            out,
            "# HELP raftsweep_http_requests_total HTTP replies by status class."
        );
        let _ = writeln!(out, "# TYPE raftsweep_http_requests_total counter");
        for (i, c) in self.http_requests.iter().enumerate() {
            let _ = writeln!(
                out,
                "raftsweep_http_requests_total{{class=\"{}xx\"}} {}",
                i + 1,
                load(c)
            );
        }
        let _ = writeln!(out, "# HELP raftsweep_runs Runs by state.");
        let _ = writeln!(out, "# TYPE raftsweep_runs gauge");
        for state in RunState::ALL {
            let n = g
                .runs_by_state
                .iter()
                .find(|(s, _)| *s == state)
                .map_or(0, |(_, n)| *n);
            let _ = writeln!(out, "raftsweep_runs{{state=\"{}\"}} {n}", state.as_str());
        }
        let _ = writeln!(
            out,
            "# HELP raftsweep_workers Workers heard from within three lease lengths."
        );
        let _ = writeln!(out, "# TYPE raftsweep_workers gauge");
        let _ = writeln!(out, "raftsweep_workers {}", g.workers);
        let _ = writeln!(
            out,
            "# HELP raftsweep_workers_last_minute Workers heard from within the last 60 s."
        );
        let _ = writeln!(out, "# TYPE raftsweep_workers_last_minute gauge");
        let _ = writeln!(
            out,
            "raftsweep_workers_last_minute {}",
            g.workers_last_minute
        );
        let _ = writeln!(
            out,
            "# HELP raftsweep_sweep_runs Unfinished runs per sweep with work left (active or paused)."
        );
        let _ = writeln!(out, "# TYPE raftsweep_sweep_runs gauge");
        for s in &g.sweep_runs {
            for (state, n) in [
                ("queued", s.queued),
                ("running", s.running),
                ("retry_wait", s.retry_wait),
            ] {
                let _ = writeln!(
                    out,
                    "raftsweep_sweep_runs{{sweep=\"{}\",state=\"{state}\"}} {n}",
                    s.sweep_id
                );
            }
        }
        let _ = writeln!(
            out,
            "# HELP raftsweep_oldest_claimable_run_seconds How long the longest-waiting claimable run has waited."
        );
        let _ = writeln!(out, "# TYPE raftsweep_oldest_claimable_run_seconds gauge");
        let _ = writeln!(
            out,
            "raftsweep_oldest_claimable_run_seconds {:.3}",
            g.oldest_claimable_s
        );
        let claims = load(&self.claims);
        let _ = writeln!(
            out,
            "# HELP raftsweep_claim_wait_seconds Time a claim long-polled before it got a run."
        );
        let _ = writeln!(out, "# TYPE raftsweep_claim_wait_seconds summary");
        let _ = writeln!(
            out,
            "raftsweep_claim_wait_seconds_sum {:.6}",
            load(&self.claim_wait_us) as f64 * 1e-6
        );
        let _ = writeln!(out, "raftsweep_claim_wait_seconds_count {claims}");
        let _ = writeln!(
            out,
            "# HELP raftsweep_claims_empty_total Claims whose long-poll ended without a run."
        );
        let _ = writeln!(out, "# TYPE raftsweep_claims_empty_total counter");
        let _ = writeln!(
            out,
            "raftsweep_claims_empty_total {}",
            load(&self.claims_empty)
        );
        let _ = writeln!(out, "# HELP raftsweep_sweeps Sweeps stored.");
        let _ = writeln!(out, "# TYPE raftsweep_sweeps gauge");
        let _ = writeln!(out, "raftsweep_sweeps {}", g.sweeps);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_exposition_lists_every_counter_and_state() {
        let m = Metrics::default();
        Metrics::inc(&m.claims, 2);
        m.count_http(204);
        m.count_http(409);
        let text = m.render(&Gauges {
            runs_by_state: vec![(RunState::Queued, 5)],
            workers: 1,
            sweeps: 1,
            sweep_runs: vec![SweepRuns {
                sweep_id: 4,
                queued: 3,
                running: 1,
                retry_wait: 0,
            }],
            ..Gauges::default()
        });
        assert!(text.contains("raftsweep_sweep_runs{sweep=\"4\",state=\"queued\"} 3\n"));
        assert!(text.contains("raftsweep_claim_wait_seconds_count 2\n"));
        assert!(text.contains("raftsweep_claims_total 2\n"));
        assert!(text.contains("raftsweep_http_requests_total{class=\"2xx\"} 1\n"));
        assert!(text.contains("raftsweep_http_requests_total{class=\"4xx\"} 1\n"));
        assert!(text.contains("raftsweep_runs{state=\"queued\"} 5\n"));
        assert!(text.contains("raftsweep_runs{state=\"retry_wait\"} 0\n"));
        assert!(text.contains("raftsweep_workers 1\n"));
    }
}
