//! The server's configuration: a documented CLI (`raftsweep-server --help` is the
//! reference), each setting also readable from a `RAFTSWEEP_…` environment variable.
//!
//! Durations are `*_s` numbers (fractions allowed, so tests can use short leases) behind
//! `Duration` accessors.
//!
//! [`Cli`] is the whole command line: the [`ServerConfig`] every part of the server
//! shares, plus `--submit`, a job for this one invocation (no environment variable:
//! a stray `RAFTSWEEP_SUBMIT` would resubmit a sweep at every restart).

use anyhow::{Context, bail};
use clap::{Args, Parser};
use raftsweep_api::spec::Limits;
use std::path::PathBuf;
use std::time::Duration;

/// `raftsweep-server`: the sweep service with an embedded SQLite store and in-process
/// workers.
#[derive(Clone, Debug, Parser)]
#[command(name = "raftsweep-server", version, about, long_about = None)]
pub struct Cli {
    #[command(flatten)]
    pub server: ServerConfig,

    /// Submit this sweep specification (JSON, checked as `POST /api/v1/sweeps` checks
    /// it) once the server is up, show its progress, print where its results are when
    /// it finishes, and keep serving until Ctrl-C or SIGTERM.
    #[arg(long, value_name = "SPEC.json")]
    pub submit: Option<PathBuf>,

    #[command(subcommand)]
    pub command: Option<Command>,
}

/// What to do instead of serving.
#[derive(Clone, Debug, clap::Subcommand)]
pub enum Command {
    /// Manage the bearer tokens clients need once any exists.
    #[command(subcommand)]
    Token(TokenCommand),
}

/// `raftsweep-server token …`: works on the database file directly, with or without a
/// server running on it.
#[derive(Clone, Debug, clap::Subcommand)]
pub enum TokenCommand {
    /// Create a token; the secret is printed alone on the last line, once (only its
    /// SHA-256 is stored).
    Create {
        /// SQLite database file of the server.
        #[arg(long, env = "RAFTSWEEP_DB", default_value = "./raftsweep.db")]
        db: PathBuf,
        /// `read` (every GET), `submit` (read, and create and control sweeps) or
        /// `worker` (the worker protocol only).
        #[arg(long)]
        role: String,
        /// A unique name, shown in listings and in the attempts a worker ran
        /// (default: the role and a number).
        #[arg(long)]
        name: Option<String>,
    },
    /// Store a token whose secret is in a file (a compose or Kubernetes secret), so
    /// the operator chooses it; again with the same name and secret changes nothing.
    Import {
        #[arg(long, env = "RAFTSWEEP_DB", default_value = "./raftsweep.db")]
        db: PathBuf,
        #[arg(long)]
        role: String,
        #[arg(long)]
        name: String,
        /// File holding the secret alone (at least 32 characters).
        #[arg(long)]
        from_file: PathBuf,
    },
    /// List the tokens: name, role, created, revoked.
    List {
        #[arg(long, env = "RAFTSWEEP_DB", default_value = "./raftsweep.db")]
        db: PathBuf,
    },
    /// Revoke a token by name: requests with it get 401 from then on.
    Revoke {
        #[arg(long, env = "RAFTSWEEP_DB", default_value = "./raftsweep.db")]
        db: PathBuf,
        name: String,
    },
}

/// The server's settings, shared by every handler.
#[derive(Clone, Debug, Args)]
pub struct ServerConfig {
    /// SQLite database file (created, with its schema, if missing).
    #[arg(long, env = "RAFTSWEEP_DB", default_value = "./raftsweep.db")]
    pub db: PathBuf,

    /// Address to listen on (`HOST:PORT`; port 0 picks a free port).
    #[arg(long, env = "RAFTSWEEP_LISTEN", default_value = "127.0.0.1:8080")]
    pub listen: String,

    /// Runs executed in this process at once (one in-process worker with this
    /// concurrency); default: the number of cores; 0 runs none.
    #[arg(long, env = "RAFTSWEEP_LOCAL_WORKERS")]
    pub local_workers: Option<usize>,

    /// Lease length in seconds: a run whose worker has not sent a heartbeat for this
    /// long is taken back by the reaper.
    #[arg(long, env = "RAFTSWEEP_LEASE_TTL_S", default_value_t = 30.0)]
    pub lease_ttl_s: f64,

    /// Heartbeat interval in seconds told to workers at registration (must be below
    /// the lease TTL).
    #[arg(long, env = "RAFTSWEEP_HEARTBEAT_EVERY_S", default_value_t = 10.0)]
    pub heartbeat_every_s: f64,

    /// Longest a claim long-poll waits, in seconds, whatever the worker asks for.
    #[arg(long, env = "RAFTSWEEP_MAX_POLL_S", default_value_t = 20.0)]
    pub max_poll_s: f64,

    /// How often the reaper looks for expired leases, in seconds.
    #[arg(long, env = "RAFTSWEEP_REAPER_EVERY_S", default_value_t = 1.0)]
    pub reaper_every_s: f64,

    /// Base of the retry backoff in seconds: retry k waits base·2^(k−1), at most 300 s.
    #[arg(long, env = "RAFTSWEEP_RETRY_BACKOFF_S", default_value_t = 5.0)]
    pub retry_backoff_s: f64,

    /// Most runs (cells × seeds) one sweep may expand to.
    #[arg(long, env = "RAFTSWEEP_MAX_RUNS_PER_SWEEP", default_value_t = 10_000)]
    pub max_runs_per_sweep: usize,

    /// When a commit is on disk: `full` syncs the write-ahead log before every reply (a
    /// sample or sweep acknowledged survives a power loss), `normal` only at checkpoints
    /// (it survives a process kill; the last commits may roll back after a power loss).
    #[arg(
        long,
        env = "RAFTSWEEP_SYNCHRONOUS",
        value_enum,
        default_value = "full"
    )]
    pub synchronous: crate::store::Durability,

    /// Most client connections served at once (lowered to the descriptor limit minus a
    /// reserve); more wait in the accept queue. Half-sent requests and idle keep-alive
    /// connections are closed after 10 s.
    #[arg(long, env = "RAFTSWEEP_MAX_CONNECTIONS", default_value_t = 1000)]
    pub max_connections: usize,

    /// Listen on a non-loopback address even though no token exists, so anyone who
    /// reaches the port may do anything. Without it such a server refuses to start.
    #[arg(long, env = "RAFTSWEEP_INSECURE_NO_AUTH")]
    pub insecure_no_auth: bool,
}

impl ServerConfig {
    /// The defaults with `db` as the database and port 0 on loopback, no local workers
    /// (for tests and embedding).
    pub fn for_tests(db: impl Into<PathBuf>) -> Self {
        Self {
            db: db.into(),
            listen: "127.0.0.1:0".into(),
            local_workers: Some(0),
            lease_ttl_s: 30.0,
            heartbeat_every_s: 10.0,
            max_poll_s: 20.0,
            reaper_every_s: 1.0,
            retry_backoff_s: 5.0,
            max_runs_per_sweep: 10_000,
            insecure_no_auth: false,
            max_connections: 1000,
            synchronous: crate::store::Durability::Full,
        }
    }

    /// Checks the numbers hang together.
    pub fn validate(&self) -> anyhow::Result<()> {
        let positive = |name: &str, v: f64| {
            if !(v > 0.0) || !v.is_finite() {
                bail!("--{name} must be a positive number of seconds, got {v}");
            }
            Ok(())
        };
        positive("lease-ttl-s", self.lease_ttl_s)?;
        positive("heartbeat-every-s", self.heartbeat_every_s)?;
        positive("reaper-every-s", self.reaper_every_s)?;
        if self.heartbeat_every_s >= self.lease_ttl_s {
            bail!(
                "--heartbeat-every-s ({}) must be below --lease-ttl-s ({})",
                self.heartbeat_every_s,
                self.lease_ttl_s
            );
        }
        if !(self.max_poll_s >= 0.0) || !self.max_poll_s.is_finite() {
            bail!(
                "--max-poll-s must be a non-negative number, got {}",
                self.max_poll_s
            );
        }
        if !(self.retry_backoff_s >= 0.0) || !self.retry_backoff_s.is_finite() {
            bail!(
                "--retry-backoff-s must be a non-negative number, got {}",
                self.retry_backoff_s
            );
        }
        if self.max_runs_per_sweep == 0 {
            bail!("--max-runs-per-sweep must be at least 1");
        }
        if self.max_connections < 16 {
            bail!(
                "--max-connections must be at least 16 (workers, the dashboard and clients \
                 share them), got {}",
                self.max_connections
            );
        }
        Ok(())
    }

    /// What one sweep may ask for.
    pub fn sweep_limits(&self) -> Limits {
        Limits {
            max_runs: self.max_runs_per_sweep,
        }
    }

    /// Local worker slots: the flag, or the number of cores.
    pub fn local_workers(&self) -> usize {
        self.local_workers.unwrap_or_else(cores)
    }

    pub fn lease_ttl(&self) -> Duration {
        Duration::from_secs_f64(self.lease_ttl_s)
    }

    pub fn heartbeat_every(&self) -> Duration {
        Duration::from_secs_f64(self.heartbeat_every_s)
    }

    pub fn max_poll(&self) -> Duration {
        Duration::from_secs_f64(self.max_poll_s)
    }

    pub fn reaper_every(&self) -> Duration {
        Duration::from_secs_f64(self.reaper_every_s)
    }

    pub fn retry_backoff(&self) -> Duration {
        Duration::from_secs_f64(self.retry_backoff_s)
    }

    /// The database path as a string for log lines.
    pub fn db_display(&self) -> String {
        self.db.display().to_string()
    }

    /// Parses `--listen` early so a typo fails with the flag's name.
    pub fn listen_addr(&self) -> anyhow::Result<String> {
        if self.listen.trim().is_empty() {
            bail!("--listen must be HOST:PORT");
        }
        let (_, port) = self
            .listen
            .rsplit_once(':')
            .context("--listen must be HOST:PORT")?;
        port.parse::<u16>()
            .with_context(|| format!("--listen {}: bad port", self.listen))?;
        Ok(self.listen.clone())
    }
}

/// Number of cores this process may use (1 if unknown).
pub fn cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_those_documented() {
        let cli = Cli::parse_from(["raftsweep-server"]);
        assert_eq!(cli.submit, None);
        let c = cli.server;
        assert_eq!(c.db, PathBuf::from("./raftsweep.db"));
        assert_eq!(c.listen, "127.0.0.1:8080");
        assert_eq!(
            (c.lease_ttl_s, c.heartbeat_every_s, c.max_poll_s),
            (30.0, 10.0, 20.0)
        );
        assert_eq!((c.reaper_every_s, c.retry_backoff_s), (1.0, 5.0));
        assert_eq!(c.max_runs_per_sweep, 10_000);
        assert_eq!(c.local_workers(), cores());
        c.validate().unwrap();
    }

    #[test]
    fn a_heartbeat_slower_than_the_lease_is_refused() {
        let mut c = ServerConfig::for_tests("x.db");
        c.heartbeat_every_s = 30.0;
        assert!(c.validate().is_err());
        c.heartbeat_every_s = 0.5;
        c.lease_ttl_s = 1.0;
        c.validate().unwrap();
    }

    #[test]
    fn submit_goes_with_the_other_flags() {
        let cli = Cli::parse_from([
            "raftsweep-server",
            "--submit",
            "quick.json",
            "--db",
            "x.db",
            "--local-workers",
            "2",
        ]);
        assert_eq!(cli.submit, Some(PathBuf::from("quick.json")));
        assert_eq!(cli.server.db, PathBuf::from("x.db"));
        assert_eq!(cli.server.local_workers(), 2);
    }
}
