//! The SQLite store: one named function per SQL statement, each taking
//! `&mut SqliteConnection` so the caller decides the transaction.
//!
//! Every write goes through [`Db::writer`], a pool of exactly one connection, so writes
//! are serialized and a check-then-write inside one transaction cannot race. Reads use
//! [`Db::reader`], read-only connections that WAL lets proceed while the writer
//! commits.
//!
//! Integers SQLite cannot hold as u64 (seeds, step counters) are stored as i64 by bit
//! reinterpretation ([`to_db`], [`from_db`]), so every u64 round-trips.

pub mod attempts;
pub mod calibrations;
pub mod cells;
pub mod checkpoint_files;
pub mod checkpoints;
pub mod observations;
pub mod raw;
pub mod runs;
pub mod samples;
pub mod snapshots;
pub mod sweeps;
pub mod tokens;
pub mod workers;

use anyhow::Context;
use raftsweep_api::types::UnknownName;
use sqlx::ConnectOptions;
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

/// The schema, embedded at build time from `migrations/`.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations");

/// How long a connection waits on a locked database before giving up.
pub const BUSY_TIMEOUT: Duration = Duration::from_secs(5);

/// Read-only connections in the reader pool.
pub const READERS: u32 = 4;

/// Read-only connections for streamed downloads, apart from the readers: a download
/// holds one for as long as its client reads, so they must not be the ones every view
/// and the dashboard need.
pub const EXPORT_READERS: u32 = 4;

/// How long a download waits for an export connection before it answers 503 with
/// `Retry-After`.
pub const EXPORT_ACQUIRE: Duration = Duration::from_secs(10);

/// When a commit is on disk (SQLite's `synchronous` in WAL mode).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Durability {
    /// The WAL is synced at every commit, before the reply: an acknowledged write
    /// survives a power loss or an OS crash (SQLite, "synchronous=FULL").
    Full,
    /// Synced at checkpoints only: an acknowledged write survives a process kill, but the
    /// last commits can roll back after a power loss (SQLite, "synchronous=NORMAL").
    Normal,
}

/// The two pools over one database file.
#[derive(Clone, Debug)]
pub struct Db {
    /// The single writer connection: every INSERT, UPDATE and DELETE.
    pub writer: SqlitePool,
    /// Read-only connections for listings, views and exports.
    pub reader: SqlitePool,
    /// Read-only connections for the token checks of every request, apart from
    /// [`Db::reader`], so a heartbeat never waits behind a slow listing for its token
    /// check.
    pub auth: SqlitePool,
    /// Read-only connections of streamed downloads (`timeseries.csv`, `results.csv`).
    pub exports: SqlitePool,
    /// The checkpoint files beside the database file.
    pub checkpoints: Arc<checkpoint_files::CheckpointFiles>,
    /// The run snapshots (a rendered PNG and the VTU per snapshot time), beside it too.
    pub snapshots: Arc<checkpoint_files::CheckpointFiles>,
}

impl Db {
    /// [`Db::open_with`] with durable commits ([`Durability::Full`]).
    pub async fn open(path: &Path) -> anyhow::Result<Self> {
        Self::open_with(path, Durability::Full).await
    }

    /// Opens (creating if missing) the database at `path`, applies the migrations and
    /// opens the reader pools and the checkpoint directory (`<db>.checkpoints`). WAL, `durability`, busy_timeout 5 s, foreign keys.
    pub async fn open_with(path: &Path, durability: Durability) -> anyhow::Result<Self> {
        let base = SqliteConnectOptions::new()
            .filename(path)
            .busy_timeout(BUSY_TIMEOUT)
            .foreign_keys(true)
            .synchronous(match durability {
                Durability::Full => SqliteSynchronous::Full,
                Durability::Normal => SqliteSynchronous::Normal,
            })
            .log_slow_statements(log::LevelFilter::Warn, Duration::from_secs(5));
        let writer = SqlitePoolOptions::new()
            .max_connections(1)
            .min_connections(1)
            .acquire_timeout(Duration::from_secs(60))
            .connect_with(
                base.clone()
                    .create_if_missing(true)
                    .journal_mode(SqliteJournalMode::Wal),
            )
            .await
            .with_context(|| format!("opening database {}", path.display()))?;
        MIGRATOR
            .run(&writer)
            .await
            .with_context(|| format!("migrating database {}", path.display()))?;
        cells::fill_identities(&writer)
            .await
            .with_context(|| format!("computing the cell identities of {}", path.display()))?;
        let base = base.read_only(true);
        let reader = SqlitePoolOptions::new()
            .max_connections(READERS)
            .acquire_timeout(Duration::from_secs(30))
            .connect_with(base.clone().row_buffer_size(4096))
            .await
            .with_context(|| format!("opening readers of {}", path.display()))?;
        let exports = SqlitePoolOptions::new()
            .max_connections(EXPORT_READERS)
            .acquire_timeout(EXPORT_ACQUIRE)
            .connect_with(
                base.clone()
                    .row_buffer_size(4096)
                    .log_slow_statements(log::LevelFilter::Debug, Duration::from_secs(5)),
            )
            .await
            .with_context(|| format!("opening the export readers of {}", path.display()))?;
        let auth = SqlitePoolOptions::new()
            .max_connections(2)
            .acquire_timeout(Duration::from_secs(30))
            .connect_with(base)
            .await
            .with_context(|| format!("opening the token readers of {}", path.display()))?;
        let checkpoints = checkpoint_files::CheckpointFiles::beside(path)
            .with_context(|| format!("creating the checkpoint directory of {}", path.display()))?;
        let snapshots =
            checkpoint_files::CheckpointFiles::beside_named(path, "snapshots", &["png", "vtu"])
                .with_context(|| {
                    format!("creating the snapshot directory of {}", path.display())
                })?;
        Ok(Self {
            writer,
            reader,
            auth,
            exports,
            checkpoints,
            snapshots,
        })
    }

    /// Closes every pool (after the last write has committed).
    pub async fn close(&self) {
        self.exports.close().await;
        self.auth.close().await;
        self.reader.close().await;
        self.writer.close().await;
    }
}

/// `SELECT 1`: the database answers.
pub async fn ping(conn: &mut sqlx::SqliteConnection) -> sqlx::Result<()> {
    let one: i64 = sqlx::query_scalar("SELECT 1").fetch_one(conn).await?;
    if one == 1 {
        Ok(())
    } else {
        Err(sqlx::Error::Protocol(format!("SELECT 1 returned {one}")))
    }
}

/// A state, outcome or class column read back, through the wire names of
/// [`raftsweep_api::types`] (the schema's CHECK constraints allow no others). Row types
/// decode their required name columns the same way, with `#[sqlx(try_from = "String")]`.
pub fn decode_name<T: std::str::FromStr<Err = UnknownName>>(s: &str) -> sqlx::Result<T> {
    s.parse()
        .map_err(|e: UnknownName| sqlx::Error::Decode(Box::new(e)))
}

/// A u64 as SQLite stores it (bit-reinterpreted).
pub fn to_db(x: u64) -> i64 {
    x as i64
}

/// A u64 back from SQLite.
pub fn from_db(x: i64) -> u64 {
    x as u64
}
