//! `raftsweep-server`: serves the API, runs the reaper and the in-process workers
//! until SIGTERM or SIGINT, then shuts down in order: local workers first (they release
//! their runs through the still-running API), then the API and the reaper.

use anyhow::Context;
use clap::Parser;
use raftsweep_server::{Application, ServerConfig, local_workers, reaper};
use std::io::{IsTerminal, Write};
use std::process::ExitCode;
use std::time::Duration;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;
use tracing_subscriber::EnvFilter;

/// How long local workers get to release their runs at shutdown.
const WORKER_GRACE: Duration = Duration::from_secs(30);
/// How long in-flight requests get to finish at shutdown.
const SERVE_GRACE: Duration = Duration::from_secs(30);

/// Bad flags exit 2 and anything that stops the server from starting exits 1, each with
/// one line on stderr (`error: --listen must be HOST:PORT`).
#[tokio::main]
async fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    let config = ServerConfig::parse();
    if let Err(e) = config
        .validate()
        .and_then(|()| config.listen_addr().map(|_| ()))
    {
        eprintln!("error: {e:#}");
        return ExitCode::from(2);
    }
    match serve(config).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

async fn serve(config: ServerConfig) -> anyhow::Result<()> {
    let slots = config.local_workers();
    let app = Application::build(config).await?;
    {
        let mut out = std::io::stdout().lock();
        writeln!(out, "listening on {}", app.url()).context("writing to stdout")?;
        out.flush().context("flushing stdout")?;
    }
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
            local_url,
            slots,
            stop_workers.clone(),
        ))
    } else {
        tokio::spawn(async { std::future::pending().await })
    };

    let mut api_done = false;
    let mut workers_done = false;
    tokio::select! {
        r = &mut api => { api_done = true; report("API", r) }
        r = &mut reaper => report("reaper", r),
        r = &mut workers => { workers_done = true; report("in-process workers", r) }
        _ = shutdown_signal() => tracing::info!("shutdown signal received"),
    }

    stop_workers.cancel();
    if !workers_done {
        if slots == 0 {
            workers.abort();
        } else {
            match tokio::time::timeout(WORKER_GRACE, &mut workers).await {
                Ok(r) => report("in-process workers", r),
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
            Ok(r) => report("API", r),
            Err(_) => {
                tracing::warn!("in-flight requests did not finish in time");
                api.abort();
            }
        }
    }
    reaper.abort();
    state.db.close().await;
    tracing::info!("stopped");
    Ok(())
}

fn report(task: &str, r: Result<anyhow::Result<()>, tokio::task::JoinError>) {
    match r {
        Ok(Ok(())) => tracing::info!("{task} stopped"),
        Ok(Err(e)) => tracing::error!(error = ?e, "{task} failed"),
        Err(e) => tracing::error!(error = %e, "{task} panicked or was aborted"),
    }
}

async fn shutdown_signal() {
    let ctrl_c = async {
        if let Err(e) = tokio::signal::ctrl_c().await {
            tracing::error!(error = %e, "cannot listen for SIGINT");
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(e) => {
                tracing::error!(error = %e, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}
