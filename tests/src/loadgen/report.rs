//! Markdown tables of a load run, and the targets they are judged against.

use super::csv::CsvPhaseResult;
use super::workers::WorkerPhaseResult;
use serde::Serialize;
use std::fmt::Write;

/// Heartbeat and sample-upload p99 at 1000 workers (heartbeat period 10 s).
pub const TARGET_P99_MS: f64 = 50.0;
/// Worker count the latency target is stated for.
pub const TARGET_WORKERS: usize = 1000;
/// `timeseries.csv` streaming rate.
pub const TARGET_CSV_MB_S: f64 = 50.0;
/// Rows the streaming target is stated for.
pub const TARGET_CSV_ROWS: u64 = 1_000_000;

/// Everything a run produced (also written with `--json`).
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub command: String,
    pub cores: usize,
    /// `/proc/loadavg` (1, 5, 15 min) when the run started and ended: other work on the
    /// machine competes with both server and generator.
    pub load_avg_start: String,
    pub load_avg_end: String,
    pub server_version: String,
    pub duration_s: f64,
    pub heartbeat_every_s: f64,
    pub samples_per_batch: usize,
    pub worker_phases: Vec<WorkerPhaseResult>,
    pub csv_phase: Option<CsvPhaseResult>,
}

/// The 1, 5 and 15 minute load averages, or `?`.
pub fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|| "?".to_string())
}

impl Report {
    pub fn total_errors(&self) -> u64 {
        self.worker_phases
            .iter()
            .map(|w| w.errors.count + w.readers.as_ref().map_or(0, |r| r.errors.count))
            .chain(self.csv_phase.iter().map(|c| c.errors.count))
            .sum()
    }

    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "command: `{}`", self.command);
        let _ = writeln!(
            s,
            "server {}, {} cores shared by server and generator, load average {} at start, \
             {} at end; heartbeat every {} s, {} samples per upload, steady state {} s\n",
            self.server_version,
            self.cores,
            self.load_avg_start,
            self.load_avg_end,
            self.heartbeat_every_s,
            self.samples_per_batch,
            self.duration_s
        );
        if !self.worker_phases.is_empty() {
            s.push_str(
                "| workers | claims/s | claim p50 ms | claim p99 ms | heartbeat p50 ms | \
                 heartbeat p99 ms | heartbeat max ms | upload p50 ms | upload p99 ms | \
                 upload max ms | req/s | rows/s | errors |\n",
            );
            s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
            for w in &self.worker_phases {
                let _ = writeln!(
                    s,
                    "| {} | {:.0} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} | {:.0} | {} |",
                    w.workers,
                    w.claims_per_s,
                    w.claim.p50_ms,
                    w.claim.p99_ms,
                    w.heartbeat.p50_ms,
                    w.heartbeat.p99_ms,
                    w.heartbeat.max_ms,
                    w.upload.p50_ms,
                    w.upload.p99_ms,
                    w.upload.max_ms,
                    w.requests_per_s,
                    w.rows_per_s,
                    w.errors.count
                );
            }
            s.push('\n');
            if self.worker_phases.iter().any(|w| w.readers.is_some()) {
                s.push_str(
                    "| workers | readers | reads | read p50 ms | read p99 ms | read max ms | 2xx | \
                     429 | 503 | other 5xx | other |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
                );
                for w in &self.worker_phases {
                    if let Some(r) = &w.readers {
                        let _ = writeln!(
                            s,
                            "| {} | {} | {} | {:.1} | {:.1} | {:.1} | {} | {} | {} | {} | {} |",
                            w.workers,
                            r.readers,
                            r.reads,
                            r.read.p50_ms,
                            r.read.p99_ms,
                            r.read.max_ms,
                            r.ok,
                            r.too_many,
                            r.unavailable,
                            r.server_errors,
                            r.other
                        );
                    }
                }
                s.push('\n');
            }
        }
        if let Some(c) = &self.csv_phase {
            let mb = |kib: u64| kib as f64 / 1024.0;
            s.push_str(
                "| sample rows | runs × outputs | batch | uploaders | bulk insert rows/s | \
                 upload p50 ms | upload p99 ms | DB + WAL MB |\n|---|---|---|---|---|---|---|---|\n",
            );
            let _ = writeln!(
                s,
                "| {} | {} × {} | {} | {} | {:.0} | {:.1} | {:.1} | {:.1} |\n",
                c.bulk.rows,
                c.runs,
                c.outputs_per_run,
                c.batch,
                c.uploaders,
                c.bulk.rows_per_s,
                c.bulk.upload.p50_ms,
                c.bulk.upload.p99_ms,
                c.db_bytes as f64 / 1e6
            );
            let t = &c.stream;
            s.push_str(
                "| timeseries.csv rows | MB | headers ms | time s | MB/s | rows/s | \
                 server RSS before MiB | RSS peak during MiB | RSS after MiB | \
                 VmHWM before → after MiB | errors |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
            );
            let _ = writeln!(
                s,
                "| {} | {:.1} | {:.1} | {:.2} | {:.1} | {:.0} | {:.1} | {:.1} | {:.1} | {:.1} → {:.1} | {} |\n",
                t.rows,
                t.bytes as f64 / 1e6,
                t.headers_ms,
                t.wall_s,
                t.mb_per_s,
                t.rows_per_s,
                mb(t.memory_before.rss_kib),
                mb(t.peak_rss_during_kib),
                mb(t.memory_after.rss_kib),
                mb(t.memory_before.hwm_kib),
                mb(t.memory_after.hwm_kib),
                c.errors.count
            );
        }
        s.push_str(&self.verdicts());
        let errors: Vec<(String, &Vec<String>)> = self
            .worker_phases
            .iter()
            .filter(|w| w.errors.count > 0)
            .map(|w| (format!("{} workers", w.workers), &w.errors.first))
            .chain(
                self.csv_phase
                    .iter()
                    .filter(|c| c.errors.count > 0)
                    .map(|c| ("csv phase".to_string(), &c.errors.first)),
            )
            .collect();
        if !errors.is_empty() {
            s.push_str("\nerrors (first few per phase):\n");
            for (phase, first) in errors {
                for m in first {
                    let _ = writeln!(s, "- {phase}: {m}");
                }
            }
        }
        s
    }

    /// One line per target: met, missed, or not measured at the stated size.
    fn verdicts(&self) -> String {
        let mut s = String::new();
        let mark = |ok: bool| if ok { "met" } else { "MISSED" };
        match self
            .worker_phases
            .iter()
            .find(|w| w.workers >= TARGET_WORKERS)
        {
            Some(w) => {
                let worst = w.heartbeat.p99_ms.max(w.upload.p99_ms);
                let ok = worst < TARGET_P99_MS && w.errors.count == 0;
                let _ = writeln!(
                    s,
                    "- target: {} workers, heartbeat and upload p99 < {TARGET_P99_MS} ms: {} \
                     (worst p99 {worst:.2} ms at {} workers, {} errors)",
                    TARGET_WORKERS,
                    mark(ok),
                    w.workers,
                    w.errors.count
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "- target: {TARGET_WORKERS} workers p99 < {TARGET_P99_MS} ms: not measured \
                     (largest worker count here is below {TARGET_WORKERS})"
                );
            }
        }
        if let Some(c) = &self.csv_phase {
            let t = &c.stream;
            let growth_mib =
                (t.peak_rss_during_kib as f64 - t.memory_before.rss_kib as f64) / 1024.0;
            if t.rows >= TARGET_CSV_ROWS {
                let _ = writeln!(
                    s,
                    "- target: {TARGET_CSV_ROWS}-row timeseries.csv at ≥ {TARGET_CSV_MB_S} MB/s: {} ({:.1} MB/s)",
                    mark(t.mb_per_s >= TARGET_CSV_MB_S && c.errors.count == 0),
                    t.mb_per_s
                );
            } else {
                let _ = writeln!(
                    s,
                    "- target: {TARGET_CSV_ROWS}-row timeseries.csv at ≥ {TARGET_CSV_MB_S} MB/s: not measured \
                     ({} rows here, {:.1} MB/s)",
                    t.rows, t.mb_per_s
                );
            }
            let server_total = t.server_cpu_s.iter().fold(0.0, |a, (_, c)| a + c);
            let threads: Vec<String> = t
                .server_cpu_s
                .iter()
                .take(4)
                .map(|(n, c)| format!("{n} {c:.2} s"))
                .collect();
            let _ = writeln!(
                s,
                "- CPU while streaming {:.2} s: server {server_total:.2} s ({}), generator {:.2} s",
                t.wall_s,
                threads.join(", "),
                t.loadgen_cpu_s
            );
            let _ = writeln!(
                s,
                "- memory while streaming: RSS {:+.1} MiB over the resting size; VmHWM {}",
                growth_mib,
                if t.memory_after.hwm_kib > t.memory_before.hwm_kib {
                    format!(
                        "rose by {:.1} MiB",
                        (t.memory_after.hwm_kib - t.memory_before.hwm_kib) as f64 / 1024.0
                    )
                } else {
                    "unchanged (the download set no new peak)".to_string()
                }
            );
        }
        s
    }
}
