//! `raftsweep-worker`: a remote worker for a raftsweep server. Claims runs over HTTP,
//! runs the solver, streams samples; SIGTERM or SIGINT stops running runs between time
//! steps, checkpoints and releases them (no attempt spent), then exits 0.
//!
//! The process started from the command line is a supervisor (`supervisor.rs`): it
//! starts the worker proper as a child and reports the child's runs as `crashed` if it
//! dies of a signal; `--no-supervisor` runs the worker in this process instead.

use clap::Parser;
use raftsweep_worker::signals::StopSignals;
use raftsweep_worker::supervisor::{self, Journal};
use raftsweep_worker::{WorkerConfig, run_until_stopped};
use std::io::IsTerminal;
use std::process::ExitCode;
use tokio_util::sync::CancellationToken;
use tracing::{info, warn};

/// Executes raftsweep runs claimed from a server.
#[derive(Parser, Debug)]
#[command(name = "raftsweep-worker", version, about)]
struct Args {
    /// Base URL of the raftsweep server, e.g. http://127.0.0.1:8080.
    #[arg(long, env = "RAFTSWEEP_SERVER")]
    server: String,
    /// Name to register under (shown in run attempts) [default: HOSTNAME-PID].
    #[arg(long, env = "RAFTSWEEP_WORKER_NAME")]
    name: Option<String>,
    /// Runs to execute at once.
    #[arg(long, env = "RAFTSWEEP_WORKER_CONCURRENCY", default_value_t = 1,
          value_parser = clap::value_parser!(u32).range(1..=1024))]
    concurrency: u32,
    /// Solver threads per run, for runs whose configuration sets none [default: all cores].
    #[arg(long, env = "RAFTSWEEP_SOLVER_THREADS",
          value_parser = clap::value_parser!(u32).range(1..=4096))]
    solver_threads: Option<u32>,
    /// Longest a claim waits for work, in seconds (the server may cap it).
    #[arg(long, env = "RAFTSWEEP_POLL_WAIT_S", default_value_t = 20.0, value_parser = parse_wait_s)]
    poll_wait_s: f64,
    /// Bearer token with role `worker` (`raftsweep-server token create --role worker`).
    #[arg(long, env = "RAFTSWEEP_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// File holding the token alone (instead of --token).
    #[arg(long, env = "RAFTSWEEP_TOKEN_FILE")]
    token_file: Option<std::path::PathBuf>,
    /// Seconds of wall time between checkpoints of a run (uploaded to the server; the
    /// next attempt resumes from the latest); 0 turns them off. A run given back on
    /// SIGTERM checkpoints first.
    #[arg(long, env = "RAFTSWEEP_CHECKPOINT_EVERY_S", value_parser = parse_wait_s,
          default_value_t = raftsweep_worker::DEFAULT_CHECKPOINT_EVERY_S)]
    checkpoint_every_s: f64,
    /// Exit 0 once no run has come for this many seconds (a batch job's workers end
    /// with the queue) [default: serve until stopped].
    #[arg(long, env = "RAFTSWEEP_EXIT_WHEN_IDLE_S", value_parser = parse_wait_s)]
    exit_when_idle_s: Option<f64>,
    /// Run the worker in this process, without a supervisor: a run that crashes the
    /// process is then seen by the server as a lost lease (retried up to max_attempts)
    /// instead of a crash (retried once).
    #[arg(long, env = "RAFTSWEEP_WORKER_NO_SUPERVISOR")]
    no_supervisor: bool,
}

fn parse_wait_s(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        Ok(v) => Err(format!("must be a non-negative number of seconds, got {v}")),
        Err(e) => Err(e.to_string()),
    }
}

fn main() -> ExitCode {
    // Before any thread starts: the runs' large blocks mapped and returned whole
    // (`raftsweep_solver::allocator`).
    raftsweep_solver::allocator::hold_mmap_threshold();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    let args = Args::parse();
    // A bad URL is a usage error: say so in one line before starting anything.
    if let Err(e) = raftsweep_api::Client::new(&args.server) {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let token = match raftsweep_api::token::resolve(args.token, args.token_file.as_deref()) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let name = args
        .name
        .unwrap_or_else(|| format!("{}-{}", raftsweep_worker::hostname(), std::process::id()));
    let role = if supervisor::is_supervised() {
        Role::Child
    } else if args.no_supervisor {
        Role::Alone
    } else {
        Role::Supervisor
    };
    // The first threads of the process: the stop signals are blocked before them
    // (raftsweep_solver::signals says why).
    let (runtime, signals) = match StopSignals::with_runtime() {
        Ok(started) => started,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    if role == Role::Supervisor {
        let client = match raftsweep_api::Client::with_token(&args.server, token.as_deref()) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
        };
        let own_args: Vec<std::ffi::OsString> = std::env::args_os().skip(1).collect();
        return runtime.block_on(supervisor::supervise(own_args, name, client, signals));
    }
    let cfg = WorkerConfig {
        server: args.server,
        name,
        concurrency: args.concurrency as usize,
        solver_threads: args.solver_threads.map(|n| n as usize),
        poll_wait_s: args.poll_wait_s,
        token,
        checkpoint_every_s: (args.checkpoint_every_s > 0.0).then_some(args.checkpoint_every_s),
        exit_when_idle_s: args.exit_when_idle_s,
    };
    let code = runtime.block_on(serve(cfg, role, signals));
    // Exit here, with the runtime and the stop-signal receiver still alive: dropping
    // them first would leave a window in which a late SIGTERM (Slurm repeats them, and
    // so does a signal to the process group) takes its default action and the process
    // dies of it after a clean stop, which its supervisor reads as a crash and restarts.
    // (The stdin reader of a supervised child is a blocking read that would also keep
    // an orderly runtime shutdown waiting.)
    std::process::exit(code)
}

/// Which process this is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Role {
    /// The supervisor: starts the worker as its child and watches it.
    Supervisor,
    /// The supervised worker: journals its leases, follows the supervisor's word.
    Child,
    /// A worker without a supervisor (`--no-supervisor`).
    Alone,
}

/// Runs the worker until it is stopped; the process's exit code.
async fn serve(cfg: WorkerConfig, role: Role, mut signals: StopSignals) -> i32 {
    let shutdown = CancellationToken::new();
    if role == Role::Child {
        Journal::enable();
        tokio::spawn(supervisor::follow_supervisor(shutdown.clone()));
    }
    let stopper = shutdown.clone();
    tokio::spawn(async move {
        let name = signals.recv().await;
        info!(
            signal = name,
            "shutting down: stopping and releasing running runs (signal again to exit at once)"
        );
        stopper.cancel();
        if role == Role::Child {
            // The supervisor passes signals on as `stop` and `exit`; a signal sent to
            // the whole process group (Ctrl-C, Slurm) reaches this process as well and
            // must not count twice.
            loop {
                signals.recv().await;
            }
        }
        signals.recv().await;
        warn!("second signal: exiting without releasing");
        std::process::exit(130);
    });
    match run_until_stopped(cfg, shutdown).await {
        Ok(()) => {
            info!("stopped");
            0
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            1
        }
    }
}
