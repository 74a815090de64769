//! In-process workers: the default local setup runs the solver inside the server
//! process, talking to the server's own HTTP address with the same protocol remote
//! workers use (so there is one code path for leases, fencing and release).

use crate::config::cores;
use tokio_util::sync::CancellationToken;

/// The worker configuration for `slots` concurrent local runs against `server_url`:
/// one worker with concurrency `slots`, each run's solver given cores / slots threads,
/// carrying the server's in-process token.
pub fn worker_config(
    server_url: &str,
    slots: usize,
    token: &str,
) -> raftsweep_worker::WorkerConfig {
    let mut cfg = raftsweep_worker::WorkerConfig::new(server_url, "local");
    cfg.concurrency = slots;
    cfg.token = Some(token.to_string());
    cfg.solver_threads = Some((cores() / slots.max(1)).max(1));
    cfg
}

/// Runs the local worker until `shutdown` is cancelled; it releases its runs on the way
/// out.
pub async fn run_until_stopped(
    server_url: String,
    slots: usize,
    token: String,
    shutdown: CancellationToken,
) -> anyhow::Result<()> {
    let cfg = worker_config(&server_url, slots, &token);
    tracing::info!(
        slots,
        solver_threads = ?cfg.solver_threads,
        server = %server_url,
        "starting in-process worker"
    );
    raftsweep_worker::run_until_stopped(cfg, shutdown).await
}
