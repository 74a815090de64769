//! `raftsweep-server`: serves the API, runs the reaper and the in-process workers
//! until SIGTERM or SIGINT, then shuts down in order: local workers first (they release
//! their runs through the still-running API), then the API and the reaper. With
//! `--submit SPEC.json` it also submits that sweep and follows it (see
//! [`raftsweep_server::submit`]).

use anyhow::Context;
use clap::Parser;
use raftsweep_server::config::{Cli, Command};
use raftsweep_server::submit::{self, SpecFile, report};
use raftsweep_server::{Application, ServerConfig, console, local_workers, reaper};
use raftsweep_worker::signals::StopSignals;
use std::io::{IsTerminal, Write};
use std::process::ExitCode;
use std::sync::{Arc, OnceLock};
use std::time::Duration;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;
use tracing_subscriber::EnvFilter;

/// How long local workers get to release their runs at shutdown.
const WORKER_GRACE: Duration = Duration::from_secs(30);
/// How long in-flight requests get to finish at shutdown.
const SERVE_GRACE: Duration = Duration::from_secs(30);

/// Bad flags and a bad `--submit` file exit 2 before anything is created, anything that
/// stops the server from starting (or the submission) exits 1; each problem is one
/// line on stderr (`error: --listen must be HOST:PORT`).
fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(console::LogWriter)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    let Cli {
        server: config,
        submit,
        command,
    } = Cli::parse();
    if let Some(Command::Token(cmd)) = command {
        // Token commands keep the default signal actions: Ctrl-C ends them at once.
        let runtime = match tokio::runtime::Runtime::new() {
            Ok(rt) => rt,
            Err(e) => {
                eprintln!("error: cannot start the async runtime: {e}");
                return ExitCode::FAILURE;
            }
        };
        let done = runtime.block_on(raftsweep_server::tokens::run(cmd, &mut std::io::stdout()));
        return match done {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::FAILURE
            }
        };
    }
    if let Err(e) = config
        .validate()
        .and_then(|()| config.listen_addr().map(|_| ()))
    {
        eprintln!("error: {e:#}");
        return ExitCode::from(2);
    }
    let spec = match submit
        .map(|path| SpecFile::load(&path, &config.sweep_limits()))
        .transpose()
    {
        Ok(spec) => spec,
        Err(e) => {
            for line in e.lines() {
                eprintln!("{line}");
            }
            return ExitCode::from(2);
        }
    };
    // The stop signals blocked before the runtime's threads start
    // (raftsweep_solver::signals says why: the in-process workers call METIS).
    let (runtime, signals) = match StopSignals::with_runtime() {
        Ok(started) => started,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    match runtime.block_on(serve(config, spec, signals)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(lines) => {
            for line in lines {
                eprintln!("{line}");
            }
            ExitCode::FAILURE
        }
    }
}

/// Serves until stopped; the error lines if the server or the submission failed.
async fn serve(
    config: ServerConfig,
    spec: Option<SpecFile>,
    mut signals: StopSignals,
) -> Result<(), Vec<String>> {
    let one_line = |e: anyhow::Error| vec![format!("error: {e:#}")];
    let slots = config.local_workers();
    let db = config.db_display();
    let app = Application::build(config).await.map_err(one_line)?;
    {
        let mut out = std::io::stdout().lock();
        writeln!(out, "listening on {}", app.url())
            .and_then(|()| out.flush())
            .context("writing to stdout")
            .map_err(one_line)?;
    }
    tracing::info!(
        version = env!("CARGO_PKG_VERSION"),
        url = %app.url(),
        db = %db,
        local_workers = slots,
        "raftsweep-server listening on {}; dashboard at {}/",
        app.url(),
        app.local_url()
    );
    let state = app.state();
    let stop_serving = app.shutdown_token();
    let stop_workers = CancellationToken::new();
    let local_url = app.local_url();

    let mut api: JoinHandle<anyhow::Result<()>> = tokio::spawn(app.run_until_stopped());
    let mut reaper: JoinHandle<anyhow::Result<()>> = tokio::spawn(reaper::run_until_stopped(
        state.clone(),
        stop_serving.clone(),
    ));
    let mut workers: JoinHandle<anyhow::Result<()>> = if slots > 0 {
        tokio::spawn(local_workers::run_until_stopped(
            local_url.clone(),
            slots,
            state.local_token.to_string(),
            stop_workers.clone(),
        ))
    } else {
        tokio::spawn(async { std::future::pending().await })
    };
    let submitted = Arc::new(OnceLock::new());
    let mut job: JoinHandle<Result<(), submit::SubmitError>> = match spec {
        Some(spec) => tokio::spawn(submit::submit_and_follow(
            spec,
            local_url,
            state.local_token.to_string(),
            slots,
            submitted.clone(),
            std::io::stdout(),
        )),
        None => tokio::spawn(async { std::future::pending().await }),
    };

    let mut api_done = false;
    let mut workers_done = false;
    let mut job_done = false;
    let mut failure: Option<Vec<String>> = None;
    let signal = signals.recv();
    tokio::pin!(signal);
    loop {
        tokio::select! {
            r = &mut api => { api_done = true; log_stopped("API", r); break }
            r = &mut reaper => { log_stopped("reaper", r); break }
            r = &mut workers => { workers_done = true; log_stopped("in-process workers", r); break }
            r = &mut job, if !job_done => {
                job_done = true;
                match r {
                    Ok(Ok(())) => continue,
                    Ok(Err(e)) => failure = Some(e.lines()),
                    Err(e) => failure = Some(vec![format!("error: the submission stopped: {e}")]),
                }
                break;
            }
            name = &mut signal => { tracing::info!(signal = name, "shutdown signal received"); break }
        }
    }
    if !job_done {
        job.abort();
        console::clear_bar();
        if let Some(id) = submitted.get() {
            let _ = write!(std::io::stdout(), "{}", report::interrupted(*id));
        }
    }

    stop_workers.cancel();
    if !workers_done {
        if slots == 0 {
            workers.abort();
        } else {
            match tokio::time::timeout(WORKER_GRACE, &mut workers).await {
                Ok(r) => log_stopped("in-process workers", r),
                Err(_) => {
                    tracing::warn!(
                        "in-process workers did not stop in time; their leases will expire"
                    );
                    workers.abort();
                }
            }
        }
    }
    stop_serving.cancel();
    if !api_done {
        match tokio::time::timeout(SERVE_GRACE, &mut api).await {
            Ok(r) => log_stopped("API", r),
            Err(_) => {
                tracing::warn!("in-flight requests did not finish in time");
                api.abort();
            }
        }
    }
    reaper.abort();
    state.db.close().await;
    tracing::info!("stopped");
    failure.map_or(Ok(()), Err)
}

fn log_stopped(task: &str, r: Result<anyhow::Result<()>, tokio::task::JoinError>) {
    match r {
        Ok(Ok(())) => tracing::info!("{task} stopped"),
        Ok(Err(e)) => tracing::error!(error = ?e, "{task} failed"),
        Err(e) => tracing::error!(error = %e, "{task} panicked or was aborted"),
    }
}
