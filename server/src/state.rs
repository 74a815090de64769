//! [`AppState`]: what every handler, the reaper and startup share. Its own module so
//! that `startup` (which builds it) and `routes` (which read it) both depend on it and
//! not on each other.

use crate::config::ServerConfig;
use crate::domain::schedule::ScheduleCache;
use crate::metrics::Metrics;
use crate::queries::streaming::DownloadSlots;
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
    /// Output schedules of runs being written, to check their samples.
    pub schedules: Arc<ScheduleCache>,
    /// The in-process token (in-process workers, `--submit`): made at start-up, held
    /// only in memory, allowed everything.
    pub local_token: Arc<str>,
    /// Whether a request without a token may be served while no token was ever stored:
    /// on loopback, or beyond it with `--insecure-no-auth`. Fixed at bind, so revoking
    /// tokens at run time can never open a server on the network.
    pub anonymous_allowed: bool,
    /// Streamed downloads open per client address.
    pub downloads: Arc<DownloadSlots>,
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
            schedules: Arc::new(ScheduleCache::default()),
            local_token: crate::domain::secret::generate_token().into(),
            anonymous_allowed: true,
            downloads: Arc::new(DownloadSlots::default()),
        }
    }

    /// Wakes every waiting claim.
    pub fn wake_claimers(&self) {
        self.claimable.notify_waiters();
    }
}
