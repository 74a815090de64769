//! raftsweep-server: the sweep service (service.md).
//!
//! - [`config`]: the CLI / environment configuration.
//! - [`auth`]: bearer tokens with roles, checked on every request once any exists.
//! - [`tokens`]: `raftsweep-server token create | list | revoke`.
//! - [`connections`]: the accept loop: header-read and idle timeouts, the connection
//!   limit, the peer address.
//! - [`startup`]: [`startup::Application`] (bind, migrate, serve) and the router.
//! - [`routes`]: one module per resource (`sweeps`, `runs`, `workers`, `exports`,
//!   `observations`, `ops`).
//! - [`queries`]: what several routes read (cells, statistics, streamed CSV), so no
//!   route imports another.
//! - [`dashboard`]: the web pages at `/`, with their assets embedded in the binary.
//! - [`domain`]: the rules (lease tokens, state transitions, backoff, progress,
//!   statistics) without HTTP or SQL.
//! - [`store`]: one function per SQL statement; the caller owns the transaction.
//! - [`error`]: [`error::ApiError`] → `application/problem+json`.
//! - [`ledger`]: the one place an attempt ends (complete, fail, release, expiry).
//! - [`reaper`]: takes back expired leases.
//! - [`service`]: the long-lived tasks (API, reaper, in-process workers, `--submit`
//!   job) and the order they stop in.
//! - [`metrics`]: Prometheus counters and gauges.
//! - [`local_workers`]: the in-process worker of the one-command local setup.
//! - [`submit`]: `--submit SPEC.json`, the main job in one command.
//! - [`console`]: stderr shared by the log and the progress bar.
//! - [`text`]: user text bounded and neutralized for replies, logs and CSV.
//! - [`state`]: [`AppState`], what handlers, the reaper and startup share.

pub mod auth;
pub mod calibrator;
pub mod config;
pub mod connections;
pub mod console;
pub mod csv_out;
pub mod dashboard;
pub mod domain;
pub mod error;
pub mod extract;
pub mod ledger;
pub mod local_workers;
pub mod metrics;
pub mod openapi;
pub mod periodic;
pub mod queries;
pub mod reaper;
pub mod routes;
pub mod service;
pub mod startup;
pub mod state;
pub mod store;
pub mod submit;
pub mod text;
pub mod tokens;

pub use config::ServerConfig;
pub use startup::Application;
pub use state::AppState;
