//! The worker phases for one worker count N: N workers register and claim at once
//! (claim throughput and latency), then hold their leases for `duration_s`,
//! heartbeating and uploading a batch of samples once per heartbeat period.

use super::readers::{self, ReaderResult};
use super::server::{Memory, ServerProcess};
use super::stats::{Errors, Latencies, LatencySummary};
use super::{Config, registration, start_offset, sweep_spec, synthetic_sample};
use anyhow::Context;
use raftsweep_api::Client;
use raftsweep_api::types::{Command, Heartbeat, Lease, Progress, SampleBatch, SampleRecord};
use serde::Serialize;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{Barrier, watch};
use tokio::time::Instant;

/// What one worker count measured.
#[derive(Clone, Debug, Serialize)]
pub struct WorkerPhaseResult {
    pub workers: usize,
    pub server_version: String,
    pub runs_in_sweep: u64,
    pub register: LatencySummary,
    pub claim_wall_s: f64,
    pub claims_per_s: f64,
    pub claim: LatencySummary,
    pub steady_wall_s: f64,
    pub heartbeat: LatencySummary,
    pub upload: LatencySummary,
    pub requests: u64,
    pub requests_per_s: f64,
    /// Sample rows the server acknowledged as inserted.
    pub rows: u64,
    pub rows_per_s: f64,
    /// Runs the server reports as running after the steady state (should be N).
    pub running_after: u64,
    pub server_memory_after: Memory,
    pub errors: Errors,
    /// The reading clients beside the workers (`--readers`), if any.
    pub readers: Option<ReaderResult>,
}

/// What one simulated worker saw.
#[derive(Default)]
struct Tally {
    register: Latencies,
    claim: Latencies,
    heartbeat: Latencies,
    upload: Latencies,
    requests: u64,
    rows: u64,
    errors: Errors,
}

/// The shared timing of a phase run: the schedule every worker follows.
struct Plan {
    heartbeat_every: Duration,
    duration: Duration,
    samples_per_batch: usize,
    outputs: u32,
}

/// Runs the claim and steady-state phases with `n` workers against a fresh server.
pub async fn run(cfg: &Config, n: usize) -> anyhow::Result<WorkerPhaseResult> {
    let mut server = ServerProcess::spawn(
        &cfg.server_bin,
        &cfg.server_options(&format!("workers-{n}"), n),
    )?;
    let client = Client::new(&server.base)?;
    let health = client.ready().await.context("GET /readyz")?;

    // Enough outputs for every batch a worker can send: one per period plus the first.
    let ticks = (cfg.duration_s / cfg.heartbeat_every_s).ceil() as usize + 1;
    let outputs = u32::try_from(ticks * cfg.samples_per_batch + 1)?;
    let sweep = client
        .create_sweep(&sweep_spec(&format!("loadgen-{n}"), n, outputs), None)
        .await
        .context("creating the load sweep")?;
    let plan = Arc::new(Plan {
        heartbeat_every: Duration::from_secs_f64(cfg.heartbeat_every_s),
        duration: Duration::from_secs_f64(cfg.duration_s),
        samples_per_batch: cfg.samples_per_batch,
        outputs,
    });

    // Every task passes both barriers whatever happens to it, so the phases stay in step.
    let registered = Arc::new(Barrier::new(n + 1));
    let claimed = Arc::new(Barrier::new(n + 1));
    let (start_tx, start_rx) = watch::channel(None::<Instant>);
    let mut tasks = Vec::with_capacity(n);
    for i in 0..n {
        let (client, plan) = (client.clone(), plan.clone());
        let (registered, claimed, start_rx) =
            (registered.clone(), claimed.clone(), start_rx.clone());
        tasks.push(tokio::spawn(async move {
            simulate_worker(i, &client, &plan, &registered, &claimed, start_rx).await
        }));
    }

    registered.wait().await;
    let claim_start = Instant::now();
    claimed.wait().await;
    let claim_wall = claim_start.elapsed();
    let steady_start = Instant::now();
    start_tx.send_replace(Some(steady_start));
    let reading = (cfg.readers > 0).then(|| {
        let base = server.base.clone();
        let (n_readers, until) = (cfg.readers, steady_start + plan.duration);
        tokio::spawn(async move { readers::run(&base, n_readers, sweep.id, until).await })
    });

    let mut total = Tally::default();
    for t in tasks {
        let tally = t.await.context("a simulated worker panicked")?;
        total.register.extend(tally.register);
        total.claim.extend(tally.claim);
        total.heartbeat.extend(tally.heartbeat);
        total.upload.extend(tally.upload);
        total.requests += tally.requests;
        total.rows += tally.rows;
        total.errors.extend(tally.errors);
    }
    let readers = match reading {
        Some(task) => Some(task.await.context("the readers panicked")?),
        None => None,
    };
    let steady_wall = steady_start.elapsed().as_secs_f64();
    server.check_alive()?;

    let view = client
        .sweep(sweep.id)
        .await
        .context("reading the sweep back")?;
    if view.counts.running != n as u64 {
        total.errors.record(format!(
            "after the steady state the server reports {} running runs, expected {n}",
            view.counts.running
        ));
    }
    let claim_wall_s = claim_wall.as_secs_f64();
    Ok(WorkerPhaseResult {
        workers: n,
        server_version: health.version,
        runs_in_sweep: sweep.runs,
        register: total.register.summary(),
        claim_wall_s,
        claims_per_s: total.claim.len() as f64 / claim_wall_s,
        claim: total.claim.summary(),
        steady_wall_s: steady_wall,
        heartbeat: total.heartbeat.summary(),
        upload: total.upload.summary(),
        requests: total.requests,
        requests_per_s: total.requests as f64 / steady_wall,
        rows: total.rows,
        rows_per_s: total.rows as f64 / steady_wall,
        running_after: view.counts.running,
        server_memory_after: server.memory()?,
        errors: total.errors,
        readers,
    })
}

/// One worker: register, (barrier) claim, (barrier) heartbeat + upload each period.
async fn simulate_worker(
    i: usize,
    client: &Client,
    plan: &Plan,
    registered: &Barrier,
    claimed: &Barrier,
    mut start: watch::Receiver<Option<Instant>>,
) -> Tally {
    let mut tally = Tally::default();

    let t = Instant::now();
    let worker_id = match client.register(&registration("steady", i)).await {
        Ok(r) => {
            tally.register.push(t.elapsed());
            Some(r.worker_id)
        }
        Err(e) => {
            tally.errors.record(format!("register: {e}"));
            None
        }
    };
    registered.wait().await;

    let mut lease = None;
    if let Some(worker_id) = worker_id {
        let t = Instant::now();
        match client.claim(worker_id, 1.0).await {
            Ok(Some(l)) => {
                tally.claim.push(t.elapsed());
                lease = Some(l);
            }
            Ok(None) => tally.errors.record("claim: no run available (204)"),
            Err(e) => tally.errors.record(format!("claim: {e}")),
        }
    }
    claimed.wait().await;

    let Ok(start) = start.wait_for(Option::is_some).await.map(|s| s.unwrap()) else {
        return tally;
    };
    if let Some(lease) = lease {
        hold_lease(i, client, plan, &lease, start, &mut tally).await;
    }
    tally
}

/// The steady state of one worker: at start + offset + k·period, a heartbeat and then
/// a batch of the next `samples_per_batch` outputs.
async fn hold_lease(
    i: usize,
    client: &Client,
    plan: &Plan,
    lease: &Lease,
    start: Instant,
    tally: &mut Tally,
) {
    let end = start + plan.duration;
    let mut tick = start + plan.heartbeat_every.mul_f64(start_offset(i));
    let mut next_index = 0u32;
    let t_final_s = f64::from(plan.outputs - 1);
    while tick < end {
        tokio::time::sleep_until(tick).await;
        tick += plan.heartbeat_every;

        let hb = Heartbeat {
            lease_token: lease.lease_token.clone(),
            progress: Progress {
                t_s: f64::from(next_index),
                t_final_s,
                steps: u64::from(next_index) * 7,
                wall_s: start.elapsed().as_secs_f64(),
            },
        };
        let t = Instant::now();
        tally.requests += 1;
        match client.heartbeat(lease.run_id, &hb).await {
            Ok(reply) => {
                tally.heartbeat.push(t.elapsed());
                if reply.command != Command::Continue {
                    tally.errors.record(format!(
                        "heartbeat of run {}: command {:?}",
                        lease.run_id, reply.command
                    ));
                }
            }
            Err(e) => tally
                .errors
                .record(format!("heartbeat of run {}: {e}", lease.run_id)),
        }

        let last = (next_index as usize + plan.samples_per_batch).min(plan.outputs as usize) as u32;
        if last == next_index {
            continue;
        }
        let batch = SampleBatch {
            lease_token: lease.lease_token.clone(),
            attempt: lease.attempt,
            samples: (next_index..last)
                .map(|k| SampleRecord {
                    output_index: k,
                    sample: synthetic_sample(lease.run_id, k),
                })
                .collect(),
        };
        let t = Instant::now();
        tally.requests += 1;
        match client.upload_samples(lease.run_id, &batch).await {
            Ok(acc) => {
                tally.upload.push(t.elapsed());
                tally.rows += acc.inserted;
                let sent = u64::from(last - next_index);
                if acc.inserted != sent {
                    tally.errors.record(format!(
                        "samples of run {}: sent {sent} new rows, server inserted {} ({} duplicates)",
                        lease.run_id, acc.inserted, acc.duplicates
                    ));
                }
            }
            Err(e) => tally
                .errors
                .record(format!("samples of run {}: {e}", lease.run_id)),
        }
        next_index = last;
    }
}
