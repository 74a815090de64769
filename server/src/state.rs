//! [`AppState`]: what every handler, the reaper and startup share. Its own module so
//! that `startup` (which builds it) and `routes` (which read it) both depend on it and
//! not on each other.

use crate::config::ServerConfig;
use crate::metrics::Metrics;
use crate::store::Db;
use std::sync::Arc;
use tokio::sync::Notify;
use tokio_util::sync::CancellationToken;

/// What every handler shares.
#[derive(Clone, Debug)]
pub struct AppState {
    pub db: Db,
    pub config: Arc<ServerConfig>,
    /// Woken whenever runs may have become claimable (new sweep, release, requeue,
    /// resume, retry); claim long-polls wait on it.
    pub claimable: Arc<Notify>,
    pub metrics: Arc<Metrics>,
    /// Cancelled when the server stops serving: long-polls return early.
    pub shutdown: CancellationToken,
}

impl AppState {
    /// The state of a server on `db` with `config`, nobody waiting and nothing counted.
    pub fn new(db: Db, config: ServerConfig) -> Self {
        Self {
            db,
            config: Arc::new(config),
            claimable: Arc::new(Notify::new()),
            metrics: Arc::new(Metrics::default()),
            shutdown: CancellationToken::new(),
        }
    }

    /// Wakes every waiting claim.
    pub fn wake_claimers(&self) {
        self.claimable.notify_waiters();
    }
}
