//! The CSV phase: fill a fresh server with `csv_rows` sample rows as fast as a few
//! uploaders can (the bulk insert rate), then stream `timeseries.csv` once while
//! watching the server's resident memory.

use super::server::{Memory, ServerProcess, cpu_delta, thread_cpu_s};
use super::stats::{Errors, Latencies, LatencySummary};
use super::{Config, registration, sweep_spec, synthetic_sample};
use anyhow::Context;
use raftsweep_api::client::Download;
use raftsweep_api::types::{CompleteRun, SampleBatch, SampleRecord};
use raftsweep_api::{Client, columns};
use serde::Serialize;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use tokio::time::Instant;

#[derive(Clone, Debug, Serialize)]
pub struct CsvPhaseResult {
    pub server_version: String,
    pub runs: usize,
    pub outputs_per_run: u32,
    pub batch: usize,
    pub uploaders: usize,
    pub bulk: BulkResult,
    /// Database plus WAL after the bulk insert.
    pub db_bytes: u64,
    pub stream: StreamResult,
    pub errors: Errors,
}

#[derive(Clone, Debug, Serialize)]
pub struct BulkResult {
    pub wall_s: f64,
    pub rows: u64,
    pub rows_per_s: f64,
    pub upload: LatencySummary,
    pub complete: LatencySummary,
}

#[derive(Clone, Debug, Serialize)]
pub struct StreamResult {
    pub bytes: u64,
    /// Data rows (lines after the header).
    pub rows: u64,
    pub expected_rows: u64,
    pub header_matches: bool,
    /// Until the response headers arrived.
    pub headers_ms: f64,
    pub wall_s: f64,
    pub mb_per_s: f64,
    pub rows_per_s: f64,
    pub memory_before: Memory,
    /// Largest VmRSS seen while streaming (sampled every 10 ms).
    pub peak_rss_during_kib: u64,
    pub rss_samples: u64,
    pub memory_after: Memory,
    /// CPU seconds the server's threads spent during the stream, by thread name.
    pub server_cpu_s: Vec<(String, f64)>,
    /// CPU seconds this generator spent during the stream (all threads).
    pub loadgen_cpu_s: f64,
}

#[derive(Default)]
struct UploaderTally {
    upload: Latencies,
    complete: Latencies,
    rows: u64,
    errors: Errors,
}

pub async fn run(cfg: &Config) -> anyhow::Result<CsvPhaseResult> {
    let per_run = cfg.csv_outputs_per_run.max(2);
    let runs = cfg.csv_rows.div_ceil(u64::from(per_run)).max(1) as usize;
    let mut server = ServerProcess::spawn(&cfg.server_bin, &cfg.server_options("csv", runs))?;
    let client = Client::new(&server.base)?;
    let health = client.ready().await.context("GET /readyz")?;
    let sweep = client
        .create_sweep(&sweep_spec("loadgen-csv", runs, per_run), None)
        .await
        .context("creating the CSV sweep")?;

    let started = Instant::now();
    let mut tasks = Vec::new();
    for i in 0..cfg.bulk_uploaders.max(1) {
        let client = client.clone();
        let batch = cfg.csv_batch.max(1);
        tasks.push(tokio::spawn(async move {
            bulk_uploader(i, &client, per_run, batch).await
        }));
    }
    let mut total = UploaderTally::default();
    for t in tasks {
        let tally = t.await.context("an uploader panicked")?;
        total.upload.extend(tally.upload);
        total.complete.extend(tally.complete);
        total.rows += tally.rows;
        total.errors.extend(tally.errors);
    }
    let bulk_wall = started.elapsed().as_secs_f64();
    server.check_alive()?;
    let bulk = BulkResult {
        wall_s: bulk_wall,
        rows: total.rows,
        rows_per_s: total.rows as f64 / bulk_wall,
        upload: total.upload.summary(),
        complete: total.complete.summary(),
    };
    let db_bytes = server.db_bytes();
    let mut errors = total.errors;

    let expected_rows = runs as u64 * u64::from(per_run);
    let stream = stream_timeseries(&client, &server, sweep.id, expected_rows, &mut errors).await?;
    server.check_alive()?;
    Ok(CsvPhaseResult {
        server_version: health.version,
        runs,
        outputs_per_run: per_run,
        batch: cfg.csv_batch,
        uploaders: cfg.bulk_uploaders,
        bulk,
        db_bytes,
        stream,
        errors,
    })
}

/// Claims every queued run of the server with `uploaders` simulated workers and
/// completes each with `per_run` synthetic outputs (t = 0, 1, … s), in batches of
/// `batch`: a big finished sweep in seconds, for tests that need one. The rows stored.
pub async fn fill_with_synthetic_samples(
    client: &Client,
    per_run: u32,
    batch: usize,
    uploaders: usize,
) -> anyhow::Result<u64> {
    let mut tasks = Vec::new();
    for i in 0..uploaders.max(1) {
        let client = client.clone();
        tasks.push(tokio::spawn(async move {
            bulk_uploader(i, &client, per_run, batch.max(1)).await
        }));
    }
    let mut rows = 0;
    for t in tasks {
        let tally = t.await.context("an uploader panicked")?;
        if tally.errors.count > 0 {
            anyhow::bail!(
                "uploading synthetic samples: {} errors: {}",
                tally.errors.count,
                tally.errors.first.join("; ")
            );
        }
        rows += tally.rows;
    }
    Ok(rows)
}

/// Claims runs until none is left; uploads each run's outputs in batches, then
/// completes it.
async fn bulk_uploader(i: usize, client: &Client, per_run: u32, batch: usize) -> UploaderTally {
    let mut tally = UploaderTally::default();
    let worker_id = match client.register(&registration("bulk", i)).await {
        Ok(r) => r.worker_id,
        Err(e) => {
            tally.errors.record(format!("register: {e}"));
            return tally;
        }
    };
    loop {
        let lease = match client.claim(worker_id, 0.0).await {
            Ok(Some(l)) => l,
            Ok(None) => return tally,
            Err(e) => {
                tally.errors.record(format!("claim: {e}"));
                return tally;
            }
        };
        let mut ok = true;
        for first in (0..per_run).step_by(batch) {
            let last = (first as usize + batch).min(per_run as usize) as u32;
            let body = SampleBatch {
                lease_token: lease.lease_token.clone(),
                attempt: lease.attempt,
                samples: (first..last)
                    .map(|k| SampleRecord {
                        output_index: k,
                        sample: synthetic_sample(lease.run_id, k),
                    })
                    .collect(),
            };
            let t = Instant::now();
            match client.upload_samples(lease.run_id, &body).await {
                Ok(acc) => {
                    tally.upload.push(t.elapsed());
                    tally.rows += acc.inserted;
                    if acc.inserted != u64::from(last - first) {
                        tally.errors.record(format!(
                            "samples of run {}: sent {} rows, server inserted {}",
                            lease.run_id,
                            last - first,
                            acc.inserted
                        ));
                    }
                }
                Err(e) => {
                    tally
                        .errors
                        .record(format!("samples of run {}: {e}", lease.run_id));
                    ok = false;
                    break;
                }
            }
        }
        if !ok {
            continue;
        }
        let done = CompleteRun {
            lease_token: lease.lease_token.clone(),
            outputs: per_run,
            summary: serde_json::json!({"loadgen": true, "outputs": per_run}),
        };
        let t = Instant::now();
        match client.complete(lease.run_id, &done).await {
            Ok(_) => tally.complete.push(t.elapsed()),
            Err(e) => tally
                .errors
                .record(format!("complete of run {}: {e}", lease.run_id)),
        }
    }
}

/// Streams `timeseries.csv` once, counting bytes and lines, while a side task samples
/// the server's VmRSS.
async fn stream_timeseries(
    client: &Client,
    server: &ServerProcess,
    sweep_id: i64,
    expected_rows: u64,
    errors: &mut Errors,
) -> anyhow::Result<StreamResult> {
    // Let the WAL checkpoint and allocator settle so "before" is the resting size.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let memory_before = server.memory()?;
    let stop = Arc::new(AtomicBool::new(false));
    let pid = server.pid();
    let sampler = {
        let stop = stop.clone();
        tokio::spawn(async move {
            let (mut peak, mut n) = (0u64, 0u64);
            while !stop.load(Ordering::Relaxed) {
                if let Ok(m) = Memory::of(pid) {
                    peak = peak.max(m.rss_kib);
                    n += 1;
                }
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
            (peak, n)
        })
    };

    let expected_header = columns::timeseries_header().join(",");
    let own_pid = std::process::id();
    let (server_cpu_before, own_cpu_before) = (thread_cpu_s(pid), thread_cpu_s(own_pid));
    let started = Instant::now();
    let mut resp = client
        .download(sweep_id, Download::Timeseries)
        .await
        .context("GET timeseries.csv")?;
    let headers_ms = started.elapsed().as_secs_f64() * 1e3;
    let (mut bytes, mut newlines, mut last_byte) = (0u64, 0u64, b'\n');
    let mut header = Vec::new();
    let mut header_done = false;
    while let Some(chunk) = resp.chunk().await.context("reading timeseries.csv")? {
        bytes += chunk.len() as u64;
        newlines += chunk.iter().filter(|&&b| b == b'\n').count() as u64;
        if let Some(&b) = chunk.last() {
            last_byte = b;
        }
        if !header_done {
            match chunk.iter().position(|&b| b == b'\n') {
                Some(p) => {
                    header.extend_from_slice(&chunk[..p]);
                    header_done = true;
                }
                None => header.extend_from_slice(&chunk),
            }
        }
    }
    let wall_s = started.elapsed().as_secs_f64();
    let server_cpu_s = cpu_delta(&server_cpu_before, &thread_cpu_s(pid));
    let loadgen_cpu_s = cpu_delta(&own_cpu_before, &thread_cpu_s(own_pid))
        .iter()
        .fold(0.0, |a, (_, s)| a + s);
    stop.store(true, Ordering::Relaxed);
    let (peak_rss_during_kib, rss_samples) = sampler.await?;
    let memory_after = server.memory()?;

    let lines = newlines + u64::from(bytes > 0 && last_byte != b'\n');
    let rows = lines.saturating_sub(1);
    let header = String::from_utf8_lossy(&header);
    let header = header.trim_end_matches('\r');
    let header_matches = header == expected_header;
    if !header_matches {
        errors.record(format!(
            "timeseries.csv header differs from columns::timeseries_header(): {header:?}"
        ));
    }
    if rows != expected_rows {
        errors.record(format!(
            "timeseries.csv has {rows} data rows, expected {expected_rows}"
        ));
    }
    Ok(StreamResult {
        bytes,
        rows,
        expected_rows,
        header_matches,
        headers_ms,
        wall_s,
        mb_per_s: bytes as f64 / 1e6 / wall_s,
        rows_per_s: rows as f64 / wall_s,
        memory_before,
        peak_rss_during_kib: peak_rss_during_kib.max(memory_after.rss_kib),
        rss_samples,
        memory_after,
        server_cpu_s,
        loadgen_cpu_s,
    })
}
