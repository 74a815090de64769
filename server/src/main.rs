//! `raftsweep-server`: serves the API, runs the reaper and the in-process workers
//! until SIGTERM or SIGINT, then shuts down in the order [`raftsweep_server::service`]
//! gives (local workers first: they release their runs through the still-running API). With
//! `--submit SPEC.json` it also submits that sweep and follows it (see
//! [`raftsweep_server::submit`]).

use anyhow::Context;
use clap::Parser;
use raftsweep_server::config::{Cli, Command};
use raftsweep_server::service::{Job, Service};
use raftsweep_server::submit::{self, SpecFile, report};
use raftsweep_server::{Application, ServerConfig, console};
use raftsweep_worker::signals::StopSignals;
use std::io::{IsTerminal, Write};
use std::process::ExitCode;
use std::sync::{Arc, OnceLock};
use tracing_subscriber::EnvFilter;

/// Bad flags and a bad `--submit` file exit 2 before anything is created, anything that
/// stops the server from starting (or the submission) exits 1; each problem is one
/// line on stderr (`error: --listen must be HOST:PORT`).
fn main() -> ExitCode {
    // Before any thread starts: the in-process workers' large blocks mapped and returned
    // whole (`raftsweep_solver::allocator`).
    raftsweep_worker::hold_mmap_threshold();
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
    let local_url = app.local_url();
    let token = app.state().local_token.to_string();
    let mut service = Service::new(app, slots);
    if let Some(spec) = spec {
        let submitted = Arc::new(OnceLock::new());
        let follow = submit::submit_and_follow(
            spec,
            local_url,
            token,
            slots,
            submitted.clone(),
            std::io::stdout(),
        );
        service = service.with_job(Job {
            task: Box::pin(async move { follow.await.map_err(|e| e.lines()) }),
            on_interrupt: Box::new(move || {
                console::clear_bar();
                if let Some(id) = submitted.get() {
                    let how = report::Invocation::of(std::env::current_exe().ok().as_deref());
                    let _ = write!(std::io::stdout(), "{}", report::interrupted(*id, &how));
                }
            }),
        });
    }
    let stopped = service
        .run_until(async move {
            let name = signals.recv().await;
            tracing::info!(signal = name, "shutdown signal received");
        })
        .await;
    stopped.failure.map_or(Ok(()), Err)
}
