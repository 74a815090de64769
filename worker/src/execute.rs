//! One step of the worker: claim a run, execute it, report how it ended.
//!
//! Two futures share the run, polled together on one task:
//! - [`heartbeat_loop`] renews the lease every `heartbeat_every_s` with the solver's
//!   progress and forwards `cancel`/`pause` commands; it runs until the run is reported,
//!   so the lease stays alive while the last samples upload;
//! - [`drive`] receives samples and checkpoints from the solver thread, uploads them
//!   (a checkpoint only after every sample before it), reacts to commands and
//!   shutdown, and reports the result (complete, fail or release).
//!
//! A lease that offers a checkpoint is resumed from it: the bytes are fetched, checked
//! against the SHA-256 the lease names, decoded and handed to the solver; anything
//! wrong with them starts the run from t = 0 instead (its samples are the same).
//!
//! Every write goes through [`RunCtx::write`]: it retries transient failures with
//! backoff and turns a 409 into "lost", after which neither future writes again.

use crate::backoff::Backoff;
use crate::classify::{CallError, classify, failure_class, join_failure};
use crate::observer::{ChannelObserver, EncodedCheckpoint, EncodedSnapshot, RunEvent, RunShared};
use crate::outbox::Outbox;
use crate::supervisor::Journal;
use crate::{Outcome, Registered, WorkerConfig, seconds_or};
use anyhow::Context;
use raftsweep_api::types::{
    CheckpointUpload, Command, CompleteRun, FailRun, FailureClass, Heartbeat, Lease, ReleaseRun,
    SampleBatch,
};
use raftsweep_api::{Client, ClientError};
use raftsweep_solver::checkpoint::Checkpoint;
use raftsweep_solver::run::{RunError, RunSummary, resume, run};
use std::convert::Infallible;
use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant as StdInstant};
use tokio::sync::mpsc::{self, UnboundedReceiver, UnboundedSender};
use tokio::task::JoinHandle;
use tokio::time::{Instant, MissedTickBehavior};
use tokio_util::sync::CancellationToken;
use tracing::{Instrument, debug, info, info_span, warn};

/// Claims one run (long-polling up to `min(cfg.poll_wait_s, worker.max_poll_s)`) and,
/// if one came, executes it to the end and reports the result.
///
/// `Ok(Outcome::Idle)` when nothing came within the poll or `shutdown` was cancelled
/// while waiting. `Err` for a failed claim (the caller backs off) or a report the
/// server refused for a reason other than a stale lease.
pub async fn try_execute_run(
    client: &Client,
    worker: &Registered,
    cfg: &WorkerConfig,
    shutdown: &CancellationToken,
) -> anyhow::Result<Outcome> {
    if shutdown.is_cancelled() {
        return Ok(Outcome::Idle);
    }
    let wait_s = worker.claim_wait_s(cfg.poll_wait_s);
    // Dropping a claim in flight on shutdown is safe unless the server had already
    // leased a run to us and its reply was on the wire; that run's lease then expires
    // and the reaper requeues it.
    let lease = tokio::select! {
        claimed = client.claim(worker.worker_id, wait_s) => {
            claimed.with_context(|| format!("claiming a run from {}", client.base()))?
        }
        () = shutdown.cancelled() => return Ok(Outcome::Idle),
    };
    let Some(lease) = lease else {
        return Ok(Outcome::Idle);
    };
    let span = info_span!("run", run_id = lease.run_id, attempt = lease.attempt);
    execute_lease(client, worker, cfg, shutdown, lease)
        .instrument(span)
        .await
}

/// Why a run is given back.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum StopReason {
    Cancel,
    Pause,
    Shutdown,
}

impl StopReason {
    fn as_str(self) -> &'static str {
        match self {
            StopReason::Cancel => "cancelled",
            StopReason::Pause => "paused",
            StopReason::Shutdown => "worker shutting down",
        }
    }
}

/// Why a write about the run did not go through.
#[derive(Debug)]
enum WriteError {
    /// The lease is gone (409, or unreachable past the lease while shutting down).
    Lost,
    /// The server refused the write for another reason.
    Refused(ClientError),
}

/// What both futures of a run share.
struct RunCtx<'a> {
    client: &'a Client,
    shutdown: &'a CancellationToken,
    run_id: i64,
    attempt: u32,
    lease_token: String,
    /// Cancelled once the lease is known lost: nothing more may be written.
    lost: CancellationToken,
    /// When the server last acknowledged a write, and the lease length it granted.
    lease_clock: Mutex<(Instant, f64)>,
}

impl RunCtx<'_> {
    fn touch(&self, ttl_s: Option<f64>) {
        if let Ok(mut clock) = self.lease_clock.lock() {
            clock.0 = Instant::now();
            if let Some(ttl) = ttl_s.filter(|t| t.is_finite() && *t > 0.0) {
                clock.1 = ttl;
            }
        }
    }

    /// The retry schedule for writes: 0.2 s doubling to 5 s, but to no more than a
    /// fifth of the lease, so a short lease gets several tries after the server is back.
    fn backoff(&self) -> Backoff {
        let ttl_s = self.lease_clock.lock().map(|c| c.1).unwrap_or(30.0);
        let cap =
            seconds_or(ttl_s / 5.0, 5.0).clamp(Duration::from_millis(200), Duration::from_secs(5));
        Backoff::new(Duration::from_millis(200), cap)
    }

    /// Past the lease since the last acknowledged write: the server has (or will have)
    /// taken the run back.
    fn is_lease_surely_expired(&self) -> bool {
        match self.lease_clock.lock() {
            Ok(clock) => clock.0.elapsed() > seconds_or(clock.1, 30.0),
            Err(_) => false,
        }
    }

    /// Makes one write about the run, retrying transient failures with backoff until
    /// the server answers. A 409 marks the run lost. While shutting down, retrying
    /// stops once the lease has surely expired (there is nothing left to release).
    async fn write<T, F, Fut>(&self, what: &'static str, mut call: F) -> Result<T, WriteError>
    where
        F: FnMut() -> Fut,
        Fut: Future<Output = Result<T, ClientError>>,
    {
        let mut backoff = self.backoff();
        loop {
            if self.lost.is_cancelled() {
                return Err(WriteError::Lost);
            }
            let e = match call().await {
                Ok(v) => {
                    self.touch(None);
                    return Ok(v);
                }
                Err(e) => e,
            };
            match classify(&e) {
                CallError::StaleLease => {
                    warn!(call = what, error = %e, "lease lost (409): abandoning the run");
                    self.lost.cancel();
                    return Err(WriteError::Lost);
                }
                CallError::Transient => {
                    if self.shutdown.is_cancelled() && self.is_lease_surely_expired() {
                        warn!(call = what, error = %e, "server unreachable past the lease while shutting down: abandoning the run");
                        self.lost.cancel();
                        return Err(WriteError::Lost);
                    }
                    let delay = backoff.next_delay();
                    warn!(call = what, error = %e, ?delay, "transient failure; retrying");
                    tokio::select! {
                        () = tokio::time::sleep(delay) => {}
                        () = self.lost.cancelled() => {}
                    }
                }
                CallError::Fatal => return Err(WriteError::Refused(e)),
            }
        }
    }
}

/// The solver's blocking task, joined at most once.
struct SolverTask {
    handle: JoinHandle<Result<RunSummary, RunError>>,
    done: bool,
}

impl SolverTask {
    /// Waits for the solver to return, if it has not been joined yet.
    async fn wait(&mut self) {
        if !self.done {
            let _ = (&mut self.handle).await;
            self.done = true;
        }
    }
}

/// Stops the solver if the run's future is dropped (a bug or an aborted task), so no
/// orphaned solver keeps computing.
struct StopOnDrop(Arc<RunShared>);

impl Drop for StopOnDrop {
    fn drop(&mut self) {
        self.0.request_stop();
    }
}

/// Journals the end of a lease when the run's future ends, however it ends.
struct EndedOnDrop(i64);

impl Drop for EndedOnDrop {
    fn drop(&mut self) {
        Journal::ended(self.0);
    }
}

async fn execute_lease(
    client: &Client,
    worker: &Registered,
    cfg: &WorkerConfig,
    shutdown: &CancellationToken,
    lease: Lease,
) -> anyhow::Result<Outcome> {
    let started = StdInstant::now();
    // The supervisor reports the lease as crashed if the process dies holding it.
    Journal::held(lease.run_id, lease.attempt, &lease.lease_token);
    let _journal = EndedOnDrop(lease.run_id);
    let from = match &lease.checkpoint {
        Some(info) => fetch_checkpoint(client, &lease, info).await,
        None => None,
    };
    let mut config = lease.config;
    if config.threads.is_none() {
        config.threads = cfg.solver_threads;
    }
    let t_final_s = config.t_final_s;
    info!(
        level = config.level,
        seed = config.seed,
        t_final_s,
        threads = ?config.threads,
        "claimed"
    );

    let shared = Arc::new(RunShared::default());
    let _stop_guard = StopOnDrop(shared.clone());
    let (event_tx, event_rx) = mpsc::unbounded_channel();
    let mut observer = ChannelObserver::new(event_tx, shared.clone())
        .with_checkpoints(cfg.checkpoint_every_s.map(Duration::from_secs_f64))
        .with_snapshots(config.snapshot_times_s.clone());
    if let Some(cp) = &from {
        observer.number_from(u32::try_from(cp.outputs_written()).unwrap_or(0));
    }
    let mut solver = SolverTask {
        handle: tokio::task::spawn_blocking(move || {
            let mut observer = observer;
            match resume(&config, from, &mut observer) {
                Err(RunError::Checkpoint(e)) => {
                    warn!(error = %e, "cannot resume from the checkpoint: starting at t = 0");
                    observer.number_from(0);
                    run(&config, &mut observer)
                }
                other => other,
            }
        }),
        done: false,
    };

    let ctx = RunCtx {
        client,
        shutdown,
        run_id: lease.run_id,
        attempt: lease.attempt,
        lease_token: lease.lease_token,
        lost: CancellationToken::new(),
        lease_clock: Mutex::new((Instant::now(), lease.lease_ttl_s)),
    };
    let (command_tx, command_rx) = mpsc::unbounded_channel();
    let outcome = tokio::select! {
        outcome = drive(&ctx, &shared, &mut solver, event_rx, command_rx) => outcome,
        never = heartbeat_loop(&ctx, worker, &shared, t_final_s, started, command_tx) => match never {},
    };
    // Whatever happened, the solver has stopped before the slot takes the next run.
    shared.request_stop();
    solver.wait().await;
    match &outcome {
        Ok(o) => info!(outcome = ?o, wall_s = started.elapsed().as_secs_f64(), "run finished"),
        Err(e) => warn!(error = format!("{e:#}"), "run ended with an error"),
    }
    outcome
}

/// The checkpoint `info` of the lease, fetched, checked against its SHA-256 and
/// decoded; `None` (the run starts from t = 0) if any of that fails.
async fn fetch_checkpoint(
    client: &Client,
    lease: &Lease,
    info: &raftsweep_api::types::CheckpointInfo,
) -> Option<Checkpoint> {
    let (bytes, _) = match client
        .download_checkpoint(lease.run_id, &lease.lease_token)
        .await
    {
        Ok(got) => got,
        Err(e) => {
            warn!(error = %e, "cannot fetch the checkpoint: starting at t = 0");
            return None;
        }
    };
    let sha = raftsweep_api::checkpoint::sha256_hex(&bytes);
    if sha != info.sha256 {
        warn!(expected = %info.sha256, got = %sha, "checkpoint hash mismatch: starting at t = 0");
        return None;
    }
    match Checkpoint::from_bytes(&bytes) {
        Ok(cp) if cp.outputs_written() == info.outputs as usize => {
            info!(
                t_s = cp.t_s(),
                outputs = info.outputs,
                bytes = bytes.len(),
                "resuming from a checkpoint"
            );
            Some(cp)
        }
        Ok(cp) => {
            warn!(
                outputs = cp.outputs_written(),
                lease_outputs = info.outputs,
                "the checkpoint's sample count differs from the lease's: starting at t = 0"
            );
            None
        }
        Err(e) => {
            warn!(error = %e, "cannot decode the checkpoint: starting at t = 0");
            None
        }
    }
}

/// Renews the lease with progress until the run's future is dropped; forwards
/// non-`continue` commands. Stops writing once the lease is lost.
async fn heartbeat_loop(
    ctx: &RunCtx<'_>,
    worker: &Registered,
    shared: &RunShared,
    t_final_s: f64,
    started: StdInstant,
    commands: UnboundedSender<Command>,
) -> Infallible {
    let every = worker.heartbeat_every();
    let mut ticker = tokio::time::interval_at(Instant::now() + every, every);
    ticker.set_missed_tick_behavior(MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = ticker.tick() => {}
            () = ctx.lost.cancelled() => break,
        }
        let reply = ctx
            .write("heartbeat", || {
                let hb = Heartbeat {
                    lease_token: ctx.lease_token.clone(),
                    progress: shared.progress(t_final_s, started),
                };
                async move { ctx.client.heartbeat(ctx.run_id, &hb).await }
            })
            .await;
        match reply {
            Ok(reply) => {
                ctx.touch(Some(reply.lease_ttl_s));
                debug!(t_s = shared.t_s(), steps = shared.steps(), command = ?reply.command, "heartbeat");
                if reply.command != Command::Continue {
                    let _ = commands.send(reply.command);
                }
            }
            Err(WriteError::Lost) => break,
            // A heartbeat refused outright (4xx other than 409): keep the schedule; the
            // lease runs out if this persists and the next write sees the 409.
            Err(WriteError::Refused(e)) => warn!(error = %e, "heartbeat refused"),
        }
    }
    std::future::pending().await
}

/// Runs the sample pipeline and reports the result. Returns as soon as the lease is
/// lost (the caller then waits for the solver); otherwise only after the solver
/// returned.
async fn drive(
    ctx: &RunCtx<'_>,
    shared: &RunShared,
    solver: &mut SolverTask,
    mut events: UnboundedReceiver<RunEvent>,
    mut commands: UnboundedReceiver<Command>,
) -> anyhow::Result<Outcome> {
    let mut outbox = Outbox::default();
    let mut stopping: Option<StopReason> = None;
    // The latest checkpoint not uploaded yet.
    let mut checkpoint: Option<EncodedCheckpoint> = None;
    // Snapshots not uploaded yet, in time order.
    let mut snapshots: Vec<EncodedSnapshot> = Vec::new();
    let joined = loop {
        let deadline = outbox.deadline();
        tokio::select! {
            biased;
            () = ctx.lost.cancelled() => {
                shared.request_stop();
                return Ok(Outcome::Lost);
            }
            joined = &mut solver.handle, if !solver.done => {
                solver.done = true;
                break joined;
            }
            Some(command) = commands.recv() => {
                if stopping.is_none() {
                    let reason = match command {
                        Command::Cancel => StopReason::Cancel,
                        Command::Pause => StopReason::Pause,
                        Command::Continue => continue,
                    };
                    info!(reason = reason.as_str(), "stopping the solver");
                    stopping = Some(reason);
                    shared.request_stop();
                }
            }
            () = ctx.shutdown.cancelled(), if stopping.is_none() => {
                info!("shutting down: stopping the solver");
                stopping = Some(StopReason::Shutdown);
                shared.request_stop();
            }
            Some(event) = events.recv() => match event {
                RunEvent::Sample(record) => outbox.push(record, Instant::now()),
                RunEvent::Checkpoint(cp) => checkpoint = Some(cp),
                RunEvent::Snapshot(snap) => snapshots.push(snap),
            },
            () = sleep_until(deadline), if deadline.is_some() && stopping.is_none() => {}
        }
        if stopping.is_none()
            && let Some(cp) = checkpoint.take()
            && let Err(WriteError::Lost) = store_checkpoint(ctx, &mut outbox, &cp).await
        {
            shared.request_stop();
            return Ok(Outcome::Lost);
        }
        if stopping.is_none() {
            for snap in snapshots.drain(..) {
                if let Err(WriteError::Lost) = store_snapshot(ctx, &snap).await {
                    shared.request_stop();
                    return Ok(Outcome::Lost);
                }
            }
        }
        if stopping.is_none() && outbox.is_due(Instant::now()) {
            match upload_due(ctx, &mut outbox).await {
                Ok(()) => {}
                Err(WriteError::Lost) => {
                    shared.request_stop();
                    return Ok(Outcome::Lost);
                }
                Err(WriteError::Refused(e)) => {
                    shared.request_stop();
                    solver.wait().await;
                    return report_failure(
                        ctx,
                        FailureClass::Infrastructure,
                        format!("the server refused samples: {e}"),
                    )
                    .await;
                }
            }
        }
    };
    // The observer (the sender) is dropped when the solver returns: every sample and
    // checkpoint is in the channel now.
    while let Ok(event) = events.try_recv() {
        match event {
            RunEvent::Sample(record) => outbox.push(record, Instant::now()),
            RunEvent::Checkpoint(cp) => checkpoint = Some(cp),
            RunEvent::Snapshot(snap) => snapshots.push(snap),
        }
    }
    // Snapshots the solver wrote before it returned go up before the run is reported.
    for snap in snapshots.drain(..) {
        if let Err(WriteError::Lost) = store_snapshot(ctx, &snap).await {
            return Ok(Outcome::Lost);
        }
    }
    if let Some(reason) = stopping {
        // Given back, not cancelled: keep the progress for the next attempt.
        match checkpoint.take() {
            Some(cp) if reason != StopReason::Cancel => {
                if let Err(WriteError::Lost) = store_checkpoint(ctx, &mut outbox, &cp).await {
                    return Ok(Outcome::Lost);
                }
            }
            _ => outbox.clear(),
        }
        return release(ctx, reason).await;
    }
    match joined {
        Ok(Ok(summary)) => complete(ctx, &mut outbox, summary).await,
        Ok(Err(RunError::Cancelled { .. })) => {
            // Only our stop flag breaks the loop; treat a stray cancel as a release.
            release(ctx, StopReason::Cancel).await
        }
        Ok(Err(e)) => {
            let class = failure_class(&e).unwrap_or(FailureClass::Infrastructure);
            warn!(class = ?class, error = %e, "solver failed");
            // The samples up to the failure are worth keeping (they show what went wrong).
            match flush_all(ctx, &mut outbox).await {
                Err(WriteError::Lost) => return Ok(Outcome::Lost),
                Err(WriteError::Refused(u)) => warn!(error = %u, "samples refused"),
                Ok(()) => {}
            }
            report_failure(ctx, class, e.to_string()).await
        }
        Err(join) => {
            let (class, message) = join_failure(join);
            warn!(class = ?class, error = %message, "solver task failed");
            match flush_all(ctx, &mut outbox).await {
                Err(WriteError::Lost) => return Ok(Outcome::Lost),
                Err(WriteError::Refused(u)) => warn!(error = %u, "samples refused"),
                Ok(()) => {}
            }
            report_failure(ctx, class, message).await
        }
    }
}

/// Sleeps until `deadline`, or forever when there is none.
async fn sleep_until(deadline: Option<Instant>) {
    match deadline {
        Some(d) => tokio::time::sleep_until(d).await,
        None => std::future::pending().await,
    }
}

/// Sends one batch of `outbox`; the samples leave it only once acknowledged.
async fn upload_batch(ctx: &RunCtx<'_>, outbox: &mut Outbox) -> Result<(), WriteError> {
    let batch = SampleBatch {
        lease_token: ctx.lease_token.clone(),
        attempt: ctx.attempt,
        samples: outbox.batch(),
    };
    let n = batch.samples.len();
    let accepted = ctx
        .write("upload samples", || {
            ctx.client.upload_samples(ctx.run_id, &batch)
        })
        .await?;
    debug!(
        n,
        inserted = accepted.inserted,
        duplicates = accepted.duplicates,
        "samples uploaded"
    );
    outbox.ack(n);
    Ok(())
}

/// Uploads every pending sample, then `cp`. A checkpoint the server refuses (4xx other
/// than 409) is logged and dropped: the run goes on, the next one may be taken.
/// Uploads a snapshot's PNG and VTU. A refusal (too large, say) is logged and the run
/// goes on: a snapshot is a picture of the run, not part of its result.
async fn store_snapshot(ctx: &RunCtx<'_>, snap: &EncodedSnapshot) -> Result<(), WriteError> {
    let files = [("png", snap.png.as_ref()), ("vtu", Some(&snap.vtu))];
    for (kind, bytes) in files {
        let Some(bytes) = bytes else { continue };
        match ctx
            .write("snapshot", || {
                ctx.client.upload_snapshot(
                    ctx.run_id,
                    &ctx.lease_token,
                    snap.index,
                    kind,
                    bytes.clone(),
                )
            })
            .await
        {
            Ok(_) => info!(t_s = snap.t_s, kind, bytes = bytes.len(), "snapshot stored"),
            Err(WriteError::Refused(e)) => {
                warn!(t_s = snap.t_s, kind, error = %e, "snapshot refused")
            }
            Err(lost) => return Err(lost),
        }
    }
    Ok(())
}

async fn store_checkpoint(
    ctx: &RunCtx<'_>,
    outbox: &mut Outbox,
    cp: &EncodedCheckpoint,
) -> Result<(), WriteError> {
    match flush_all(ctx, outbox).await {
        Ok(()) => {}
        Err(WriteError::Refused(e)) => {
            warn!(error = %e, "samples refused before a checkpoint; checkpoint dropped");
            return Ok(());
        }
        Err(lost) => return Err(lost),
    }
    let meta = CheckpointUpload {
        lease_token: ctx.lease_token.clone(),
        t_s: cp.t_s,
        outputs: cp.outputs,
    };
    match ctx
        .write("checkpoint", || {
            ctx.client
                .upload_checkpoint(ctx.run_id, &meta, cp.bytes.clone())
        })
        .await
    {
        Ok(stored) => {
            info!(
                t_s = stored.t_s,
                outputs = stored.outputs,
                bytes = stored.size_bytes,
                "checkpoint stored"
            );
            Ok(())
        }
        Err(WriteError::Refused(e)) => {
            warn!(error = %e, "checkpoint refused");
            Ok(())
        }
        Err(lost) => Err(lost),
    }
}

/// Sends batches while one is due.
async fn upload_due(ctx: &RunCtx<'_>, outbox: &mut Outbox) -> Result<(), WriteError> {
    while outbox.is_due(Instant::now()) {
        upload_batch(ctx, outbox).await?;
    }
    Ok(())
}

/// Sends everything pending.
async fn flush_all(ctx: &RunCtx<'_>, outbox: &mut Outbox) -> Result<(), WriteError> {
    while !outbox.is_empty() {
        upload_batch(ctx, outbox).await?;
    }
    Ok(())
}

/// All samples stored, then `complete`.
async fn complete(
    ctx: &RunCtx<'_>,
    outbox: &mut Outbox,
    summary: RunSummary,
) -> anyhow::Result<Outcome> {
    match flush_all(ctx, outbox).await {
        Ok(()) => {}
        Err(WriteError::Lost) => return Ok(Outcome::Lost),
        Err(WriteError::Refused(e)) => {
            return report_failure(
                ctx,
                FailureClass::Infrastructure,
                format!("the server refused samples: {e}"),
            )
            .await;
        }
    }
    // Counted by the solver: with a resumed attempt, the samples before the checkpoint
    // were stored by an earlier one.
    let outputs = u32::try_from(summary.outputs).unwrap_or(u32::MAX);
    let summary = match serde_json::to_value(&summary) {
        Ok(v) => v,
        Err(e) => {
            return report_failure(
                ctx,
                FailureClass::Infrastructure,
                format!("cannot serialize the run summary: {e}"),
            )
            .await;
        }
    };
    let req = CompleteRun {
        lease_token: ctx.lease_token.clone(),
        outputs,
        summary,
    };
    match ctx
        .write("complete", || ctx.client.complete(ctx.run_id, &req))
        .await
    {
        Ok(reply) => {
            info!(
                outputs = req.outputs,
                state = reply.state.as_str(),
                "completed"
            );
            Ok(Outcome::Completed)
        }
        Err(WriteError::Lost) => Ok(Outcome::Lost),
        Err(WriteError::Refused(e)) => {
            // Report it so the server retries the run instead of waiting for the lease.
            report_failure(
                ctx,
                FailureClass::Infrastructure,
                format!("the server refused completion: {e}"),
            )
            .await
        }
    }
}

/// Reports a failure of `class`.
async fn report_failure(
    ctx: &RunCtx<'_>,
    class: FailureClass,
    error: String,
) -> anyhow::Result<Outcome> {
    let req = FailRun {
        lease_token: ctx.lease_token.clone(),
        class,
        error,
    };
    match ctx
        .write("fail", || ctx.client.fail(ctx.run_id, &req))
        .await
    {
        Ok(reply) => {
            info!(class = ?class, error = %req.error, state = reply.state.as_str(), "failure reported");
            Ok(Outcome::Failed)
        }
        Err(WriteError::Lost) => Ok(Outcome::Lost),
        Err(WriteError::Refused(e)) => Err(anyhow::Error::new(e))
            .with_context(|| format!("reporting the failure of run {}", ctx.run_id)),
    }
}

/// Gives the run back without spending an attempt.
async fn release(ctx: &RunCtx<'_>, reason: StopReason) -> anyhow::Result<Outcome> {
    let req = ReleaseRun {
        lease_token: ctx.lease_token.clone(),
        reason: reason.as_str().to_string(),
    };
    match ctx
        .write("release", || ctx.client.release(ctx.run_id, &req))
        .await
    {
        Ok(reply) => {
            info!(
                reason = reason.as_str(),
                state = reply.state.as_str(),
                "released"
            );
            Ok(Outcome::Released)
        }
        Err(WriteError::Lost) => Ok(Outcome::Lost),
        Err(WriteError::Refused(e)) => {
            Err(anyhow::Error::new(e)).with_context(|| format!("releasing run {}", ctx.run_id))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ctx_with_ttl<'a>(
        client: &'a Client,
        shutdown: &'a CancellationToken,
        ttl_s: f64,
    ) -> RunCtx<'a> {
        RunCtx {
            client,
            shutdown,
            run_id: 1,
            attempt: 1,
            lease_token: "t".into(),
            lost: CancellationToken::new(),
            lease_clock: Mutex::new((Instant::now(), ttl_s)),
        }
    }

    fn delays_ms(mut b: Backoff) -> Vec<u128> {
        (0..7).map(|_| b.next_delay().as_millis()).collect()
    }

    #[test]
    fn writes_retry_at_most_a_fifth_of_the_lease_apart() {
        let client = Client::new("http://127.0.0.1:1").unwrap();
        let shutdown = CancellationToken::new();
        let short = ctx_with_ttl(&client, &shutdown, 5.0);
        assert_eq!(
            delays_ms(short.backoff()),
            vec![200, 400, 800, 1000, 1000, 1000, 1000]
        );
        let default = ctx_with_ttl(&client, &shutdown, 30.0);
        assert_eq!(
            delays_ms(default.backoff()),
            vec![200, 400, 800, 1600, 3200, 5000, 5000]
        );
        let tiny = ctx_with_ttl(&client, &shutdown, 0.1);
        assert_eq!(delays_ms(tiny.backoff())[3], 200);
    }

    #[tokio::test(start_paused = true)]
    async fn the_lease_counts_as_expired_only_after_its_ttl_without_an_acknowledged_write() {
        let client = Client::new("http://127.0.0.1:1").unwrap();
        let shutdown = CancellationToken::new();
        let ctx = ctx_with_ttl(&client, &shutdown, 5.0);
        tokio::time::advance(Duration::from_secs(4)).await;
        assert!(!ctx.is_lease_surely_expired());
        ctx.touch(Some(10.0));
        tokio::time::advance(Duration::from_secs(9)).await;
        assert!(!ctx.is_lease_surely_expired());
        tokio::time::advance(Duration::from_secs(2)).await;
        assert!(ctx.is_lease_surely_expired());
    }

    #[tokio::test(start_paused = true)]
    async fn while_shutting_down_an_unreachable_server_is_given_up_once_the_lease_is_gone() {
        let port = {
            let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
            l.local_addr().unwrap().port()
        };
        let client = Client::new(&format!("http://127.0.0.1:{port}")).unwrap();
        let shutdown = CancellationToken::new();
        shutdown.cancel();
        let ctx = ctx_with_ttl(&client, &shutdown, 2.0);
        let req = ReleaseRun {
            lease_token: "t".into(),
            reason: "worker shutting down".into(),
        };
        let got = ctx.write("release", || client.release(1, &req)).await;
        assert!(matches!(got, Err(WriteError::Lost)), "{got:?}");
        assert!(ctx.lost.is_cancelled());
    }
}
