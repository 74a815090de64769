//! raftsweep-worker: claims runs from a raftsweep server over HTTP, runs the solver on
//! them, streams samples and heartbeats, and reports how each run ended
//! (service.md, "Runs and workers").
//!
//! The worker is a step function, [`try_execute_run`]: claim one run (long-polling),
//! execute it, report, return an [`Outcome`]. [`run_until_stopped`] registers and loops
//! that step on `concurrency` slots until the shutdown token is cancelled; the binary
//! cancels it on SIGTERM/SIGINT, and the server embeds the same loop for its
//! in-process workers.
//!
//! Guarantees:
//! - every write about a run carries its lease token; a 409 (stale lease) stops the
//!   run at once and nothing more is written about it;
//! - transient failures (no answer, 5xx, 429) are retried with backoff (0.2 s doubling
//!   to 5 s, or to a fifth of the lease if that is shorter); samples stay in memory
//!   until the server acknowledged them. While shutting down, a server unreachable past
//!   the lease is given up on (the run is lost, nothing is left to release);
//! - cancel, pause and shutdown stop the solver between time steps and release the run
//!   (no attempt spent); a run is completed only after all its samples are stored.

pub mod backoff;
pub mod classify;
mod execute;
pub mod observer;
pub mod outbox;
pub mod signals;
pub mod supervisor;

pub use execute::try_execute_run;
pub use raftsweep_solver::allocator::hold_mmap_threshold;

use anyhow::Context;
use backoff::Backoff;
use raftsweep_api::Client;
use raftsweep_api::types::{RegisterWorker, WorkerRegistered};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;
use tokio::task::JoinSet;
use tokio_util::sync::CancellationToken;
use tracing::{Instrument, debug, error, info, info_span, warn};

/// Checkpoint interval of [`WorkerConfig::new`]: a lost lease costs at most about this
/// much compute, and a checkpoint every 5 minutes is negligible traffic at the published
/// mesh (sizes: docs/service.md, “Runs, workers and leases”).
pub const DEFAULT_CHECKPOINT_EVERY_S: f64 = 300.0;

/// How a worker runs.
#[derive(Clone, Debug, PartialEq)]
pub struct WorkerConfig {
    /// Base URL of the server (`http://127.0.0.1:8080`).
    pub server: String,
    /// The name the worker registers under (shown in attempts).
    pub name: String,
    /// Runs executed at once.
    pub concurrency: usize,
    /// Solver threads per run when the run's configuration sets none (`None`: the
    /// shared rayon pool, all cores).
    pub solver_threads: Option<usize>,
    /// Longest a claim waits for work, in s (capped by the server's `max_poll_s`).
    pub poll_wait_s: f64,
    /// Bearer token with role `worker` (needed once the server has tokens).
    pub token: Option<String>,
    /// Wall time between checkpoints of a run, in s (`None`: no checkpoints). A run also
    /// checkpoints when it is given back (shutdown, pause).
    pub checkpoint_every_s: Option<f64>,
    /// Stop once no run has come for this long, in s (`None`: serve until shut down):
    /// a batch job's workers end when the queue is empty instead of holding the
    /// allocation.
    pub exit_when_idle_s: Option<f64>,
}

impl WorkerConfig {
    /// Concurrency 1, solver threads from the run configuration, 20 s long-polls.
    pub fn new(server: impl Into<String>, name: impl Into<String>) -> Self {
        Self {
            server: server.into(),
            name: name.into(),
            concurrency: 1,
            solver_threads: None,
            poll_wait_s: 20.0,
            token: None,
            checkpoint_every_s: Some(DEFAULT_CHECKPOINT_EVERY_S),
            exit_when_idle_s: None,
        }
    }
}

/// How one call of [`try_execute_run`] ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// The run finished; all its samples are stored and the server accepted it.
    Completed,
    /// The run failed and the failure was reported (divergence, invalid input, or an
    /// infrastructure error the server may retry).
    Failed,
    /// No run became available within the poll (or shutdown came first).
    Idle,
    /// The run was given back without spending an attempt (cancel, pause, shutdown).
    Released,
    /// The lease was lost (409, or the server unreachable past the lease while shutting
    /// down); nothing more was written about the run.
    Lost,
}

/// A registration: the worker's id and the timing the server asks it to keep.
#[derive(Clone, Debug, PartialEq)]
pub struct Registered {
    pub worker_id: i64,
    pub lease_ttl_s: f64,
    pub heartbeat_every_s: f64,
    pub max_poll_s: f64,
}

impl From<WorkerRegistered> for Registered {
    fn from(r: WorkerRegistered) -> Self {
        Self {
            worker_id: r.worker_id,
            lease_ttl_s: r.lease_ttl_s,
            heartbeat_every_s: r.heartbeat_every_s,
            max_poll_s: r.max_poll_s,
        }
    }
}

impl Registered {
    /// The heartbeat period (at least 10 ms; 5 s if the server sent nonsense).
    pub fn heartbeat_every(&self) -> Duration {
        seconds_or(self.heartbeat_every_s, 5.0).max(Duration::from_millis(10))
    }

    /// How long a claim may wait: `min(poll_wait_s, max_poll_s)`, never negative.
    pub fn claim_wait_s(&self, poll_wait_s: f64) -> f64 {
        let wanted = if poll_wait_s.is_finite() {
            poll_wait_s.max(0.0)
        } else {
            0.0
        };
        if self.max_poll_s.is_finite() {
            wanted.min(self.max_poll_s.max(0.0))
        } else {
            wanted
        }
    }
}

/// `s` seconds as a duration, or `fallback_s` when `s` is not a finite non-negative number.
pub(crate) fn seconds_or(s: f64, fallback_s: f64) -> Duration {
    Duration::try_from_secs_f64(s).unwrap_or_else(|_| Duration::from_secs_f64(fallback_s))
}

/// Registers with the server, retrying transient failures with backoff until it
/// answers. `Ok(None)` when `shutdown` came first.
pub async fn register(
    client: &Client,
    cfg: &WorkerConfig,
    shutdown: &CancellationToken,
) -> anyhow::Result<Option<Registered>> {
    let req = RegisterWorker {
        name: cfg.name.clone(),
        host: hostname(),
        concurrency: u32::try_from(cfg.concurrency).unwrap_or(u32::MAX),
        version: env!("CARGO_PKG_VERSION").to_string(),
    };
    let mut backoff = Backoff::standard();
    loop {
        let answer = tokio::select! {
            answer = client.register(&req) => answer,
            () = shutdown.cancelled() => return Ok(None),
        };
        match answer {
            Ok(registered) => return Ok(Some(registered.into())),
            Err(e) if e.is_transient() => {
                let delay = backoff.next_delay();
                warn!(server = client.base(), error = %e, ?delay, "cannot register yet; retrying");
                tokio::select! {
                    () = tokio::time::sleep(delay) => {}
                    () = shutdown.cancelled() => return Ok(None),
                }
            }
            Err(e) => {
                return Err(anyhow::Error::new(e))
                    .with_context(|| format!("registering with {}", client.base()));
            }
        }
    }
}

/// Registers, then executes runs on `cfg.concurrency` slots until `shutdown` is
/// cancelled. Running runs are then stopped between time steps and released; the
/// function returns once every slot has finished.
///
/// # Errors
/// An invalid server URL, or a registration the server refused (not a transient
/// failure: those are retried).
pub async fn run_until_stopped(
    cfg: WorkerConfig,
    shutdown: CancellationToken,
) -> anyhow::Result<()> {
    let client =
        Client::with_token(&cfg.server, cfg.token.as_deref()).context("worker configuration")?;
    let Some(worker) = register(&client, &cfg, &shutdown).await? else {
        info!("shut down before registering");
        return Ok(());
    };
    info!(
        worker_id = worker.worker_id,
        name = %cfg.name,
        server = client.base(),
        concurrency = cfg.concurrency,
        "registered"
    );
    let worker = Arc::new(worker);
    let cfg = Arc::new(cfg);
    let slots = cfg.concurrency.max(1);
    let mut set = JoinSet::new();
    // Task id → slot number, to respawn a slot that panicked.
    let mut slot_of = HashMap::new();
    let spawn = |set: &mut JoinSet<()>, slot_of: &mut HashMap<tokio::task::Id, usize>, slot| {
        let (client, worker, cfg, shutdown) = (
            client.clone(),
            worker.clone(),
            cfg.clone(),
            shutdown.clone(),
        );
        let span = info_span!("slot", worker_id = worker.worker_id, slot);
        let handle = set.spawn(
            async move { slot_loop(&client, &worker, &cfg, &shutdown).await }.instrument(span),
        );
        slot_of.insert(handle.id(), slot);
    };
    for slot in 0..slots {
        spawn(&mut set, &mut slot_of, slot);
    }
    while let Some(joined) = set.join_next_with_id().await {
        match joined {
            Ok((id, ())) => {
                debug!(slot = slot_of.remove(&id), "slot stopped");
            }
            Err(e) => {
                // A bug, not a run failure (those are reported): keep the capacity.
                let slot = slot_of.remove(&e.id()).unwrap_or(0);
                error!(slot, error = %e, "a worker slot panicked");
                if !shutdown.is_cancelled() {
                    spawn(&mut set, &mut slot_of, slot);
                }
            }
        }
    }
    info!("all slots stopped");
    Ok(())
}

/// One slot: execute runs one after another until shutdown (or, with
/// `exit_when_idle_s`, until no run has come for that long).
async fn slot_loop(
    client: &Client,
    worker: &Registered,
    cfg: &WorkerConfig,
    shutdown: &CancellationToken,
) {
    // A claim that comes back empty faster than this (a server that does not
    // long-poll, or poll_wait_s = 0) waits out the rest so idle slots do not spin.
    const MIN_IDLE_CYCLE: Duration = Duration::from_millis(250);
    let mut backoff = Backoff::standard();
    let mut busy_at = tokio::time::Instant::now();
    let idle_limit = cfg.exit_when_idle_s.map(|s| seconds_or(s, 0.0));
    while !shutdown.is_cancelled() {
        let started = tokio::time::Instant::now();
        match try_execute_run(client, worker, cfg, shutdown).await {
            Ok(Outcome::Idle) => {
                backoff.reset();
                if let Some(limit) = idle_limit
                    && busy_at.elapsed() >= limit
                {
                    info!(
                        idle_s = limit.as_secs_f64(),
                        "no run came: stopping this slot"
                    );
                    return;
                }
                let rest = MIN_IDLE_CYCLE.saturating_sub(started.elapsed());
                if !rest.is_zero() {
                    tokio::select! {
                        () = tokio::time::sleep(rest) => {}
                        () = shutdown.cancelled() => {}
                    }
                }
            }
            Ok(outcome) => {
                backoff.reset();
                busy_at = tokio::time::Instant::now();
                debug!(?outcome, "run finished");
            }
            Err(e) => {
                // An unreachable server counts as idle too: a batch job's workers must
                // not outlive the server they were started for.
                if let Some(limit) = idle_limit
                    && busy_at.elapsed() >= limit
                {
                    warn!(
                        error = format!("{e:#}"),
                        "no run for the idle limit and the server fails: stopping this slot"
                    );
                    return;
                }
                let delay = backoff.next_delay();
                warn!(
                    error = format!("{e:#}"),
                    ?delay,
                    "worker step failed; backing off"
                );
                tokio::select! {
                    () = tokio::time::sleep(delay) => {}
                    () = shutdown.cancelled() => {}
                }
            }
        }
    }
}

/// The machine's host name (Linux), or `HOSTNAME`, or `localhost`.
pub fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok().filter(|s| !s.is_empty()))
        .unwrap_or_else(|| "localhost".to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn registered(heartbeat_every_s: f64, max_poll_s: f64) -> Registered {
        Registered {
            worker_id: 1,
            lease_ttl_s: 30.0,
            heartbeat_every_s,
            max_poll_s,
        }
    }

    #[test]
    fn the_default_config_runs_one_slot_and_polls_for_20_s() {
        let c = WorkerConfig::new("http://127.0.0.1:8080", "w1");
        assert_eq!(c.concurrency, 1);
        assert_eq!(c.solver_threads, None);
        assert_eq!(c.poll_wait_s, 20.0);
    }

    #[test]
    fn a_claim_waits_no_longer_than_the_server_allows() {
        assert_eq!(registered(5.0, 10.0).claim_wait_s(20.0), 10.0);
        assert_eq!(registered(5.0, 30.0).claim_wait_s(20.0), 20.0);
        assert_eq!(registered(5.0, 30.0).claim_wait_s(-1.0), 0.0);
        assert_eq!(registered(5.0, f64::NAN).claim_wait_s(20.0), 20.0);
        assert_eq!(registered(5.0, 30.0).claim_wait_s(f64::NAN), 0.0);
    }

    #[test]
    fn a_nonsense_heartbeat_period_falls_back_to_5_s() {
        assert_eq!(
            registered(2.5, 1.0).heartbeat_every(),
            Duration::from_millis(2500)
        );
        assert_eq!(
            registered(-1.0, 1.0).heartbeat_every(),
            Duration::from_secs(5)
        );
        assert_eq!(
            registered(f64::NAN, 1.0).heartbeat_every(),
            Duration::from_secs(5)
        );
        assert_eq!(
            registered(0.0, 1.0).heartbeat_every(),
            Duration::from_millis(10)
        );
    }

    #[tokio::test]
    async fn registering_gives_up_quietly_when_shutdown_comes_first() {
        let port = {
            let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
            l.local_addr().unwrap().port()
        };
        let client = Client::new(&format!("http://127.0.0.1:{port}")).unwrap();
        let cfg = WorkerConfig::new(client.base(), "w");
        let shutdown = CancellationToken::new();
        let stopper = shutdown.clone();
        tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(300)).await;
            stopper.cancel();
        });
        let got = tokio::time::timeout(Duration::from_secs(5), register(&client, &cfg, &shutdown))
            .await
            .unwrap()
            .unwrap();
        assert_eq!(got, None);
    }
}
