//! The server's long-lived tasks and the order they stop in.
//!
//! [`Service::run_until`] serves the API, runs the reaper, the calibrator, the in-process
//! workers and an
//! optional [`Job`] (the `--submit` follower) until its shutdown future resolves or one
//! of them ends, then stops them in this order:
//!
//! 1. the job (aborted: it only follows the sweep);
//! 2. the in-process workers, given [`WORKER_GRACE`]: they checkpoint and release their
//!    runs through the API, which is still serving;
//! 3. the API, given [`SERVE_GRACE`] for in-flight requests (long-polls return 204);
//! 4. the reaper and the calibrator (aborted: a step cut short rolls back whole), then
//!    the database pool.
//!
//! Rejected: stopping everything at once, which loses the workers' releases (their runs
//! would wait for the lease to expire and spend an attempt).

use crate::calibrator;
use crate::local_workers;
use crate::reaper;
use crate::startup::Application;
use std::future::Future;
use std::pin::Pin;
use std::time::Duration;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

/// How long in-process workers get to release their runs at shutdown.
pub const WORKER_GRACE: Duration = Duration::from_secs(30);
/// How long in-flight requests get to finish at shutdown.
pub const SERVE_GRACE: Duration = Duration::from_secs(30);

/// A task beside the server that stops it when it fails.
pub struct Job {
    /// The work (spawned by the service, which aborts it at shutdown); its error lines
    /// end the server with a failure.
    pub task: Pin<Box<dyn Future<Output = Result<(), Vec<String>>> + Send>>,
    /// Called when the shutdown cuts the job short, before anything else stops.
    pub on_interrupt: Box<dyn FnOnce() + Send>,
}

/// The parts of the service, in the order [`Service::run_until`] stops them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    Job,
    Workers,
    Api,
    Reaper,
    Database,
}

/// How the service ended.
#[derive(Debug)]
pub struct Stopped {
    /// The parts that were running, in the order they stopped.
    pub order: Vec<Part>,
    /// The job's error lines, if it failed.
    pub failure: Option<Vec<String>>,
}

/// A bound server with its in-process workers and job, not yet running.
pub struct Service {
    app: Application,
    local_workers: usize,
    job: Option<Job>,
}

impl Service {
    /// `local_workers` runs at once in this process (0: none).
    pub fn new(app: Application, local_workers: usize) -> Self {
        Self {
            app,
            local_workers,
            job: None,
        }
    }

    /// Runs `job` beside the server.
    pub fn with_job(mut self, job: Job) -> Self {
        self.job = Some(job);
        self
    }

    /// Serves until `shutdown` resolves or a part ends, then stops the parts in order.
    pub async fn run_until(self, shutdown: impl Future<Output = ()>) -> Stopped {
        let Service {
            app,
            local_workers: slots,
            job,
        } = self;
        let state = app.state();
        let stop_serving = app.shutdown_token();
        let stop_workers = CancellationToken::new();
        let local_url = app.local_url();
        let mut order = Vec::new();

        let mut api: JoinHandle<anyhow::Result<()>> = tokio::spawn(app.run_until_stopped());
        let mut reaper: JoinHandle<anyhow::Result<()>> = tokio::spawn(reaper::run_until_stopped(
            state.clone(),
            stop_serving.clone(),
        ));
        let mut calibrator: JoinHandle<anyhow::Result<()>> = tokio::spawn(
            calibrator::run_until_stopped(state.clone(), stop_serving.clone()),
        );
        let mut workers: Option<JoinHandle<anyhow::Result<()>>> = (slots > 0).then(|| {
            tokio::spawn(local_workers::run_until_stopped(
                local_url,
                slots,
                state.local_token.to_string(),
                stop_workers.clone(),
            ))
        });
        let (mut job, on_interrupt) = match job {
            Some(Job { task, on_interrupt }) => (Some(tokio::spawn(task)), Some(on_interrupt)),
            None => (None, None),
        };

        let mut api_done = false;
        let mut workers_done = false;
        let mut job_done = job.is_none();
        let mut failure: Option<Vec<String>> = None;
        tokio::pin!(shutdown);
        loop {
            tokio::select! {
                r = &mut api => { api_done = true; log_stopped("API", r); break }
                r = &mut reaper => { log_stopped("reaper", r); break }
                r = &mut calibrator => { log_stopped("calibrator", r); break }
                r = pending_or(&mut workers) => {
                    workers_done = true;
                    log_stopped("in-process workers", r);
                    break
                }
                r = pending_or(&mut job), if !job_done => {
                    job_done = true;
                    match r {
                        Ok(Ok(())) => continue,
                        Ok(Err(lines)) => failure = Some(lines),
                        Err(e) => failure = Some(vec![format!("error: the submission stopped: {e}")]),
                    }
                    break;
                }
                () = &mut shutdown => break,
            }
        }
        if let Some(task) = job.as_ref().filter(|_| !job_done) {
            task.abort();
            if let Some(f) = on_interrupt {
                f();
            }
            order.push(Part::Job);
        }

        stop_workers.cancel();
        if let Some(mut w) = workers {
            if !workers_done {
                match tokio::time::timeout(WORKER_GRACE, &mut w).await {
                    Ok(r) => log_stopped("in-process workers", r),
                    Err(_) => {
                        tracing::warn!(
                            "in-process workers did not stop in time; their leases will expire"
                        );
                        w.abort();
                    }
                }
            }
            order.push(Part::Workers);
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
        order.push(Part::Api);
        reaper.abort();
        calibrator.abort();
        order.push(Part::Reaper);
        state.db.close().await;
        order.push(Part::Database);
        tracing::info!("stopped");
        Stopped { order, failure }
    }
}

/// The task's result, or never when there is none.
async fn pending_or<T>(task: &mut Option<JoinHandle<T>>) -> Result<T, tokio::task::JoinError> {
    match task {
        Some(t) => t.await,
        None => std::future::pending().await,
    }
}

fn log_stopped(task: &str, r: Result<anyhow::Result<()>, tokio::task::JoinError>) {
    match r {
        Ok(Ok(())) => tracing::info!("{task} stopped"),
        Ok(Err(e)) => tracing::error!(error = ?e, "{task} failed"),
        Err(e) => tracing::error!(error = %e, "{task} panicked or was aborted"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Cli;
    use crate::store::Db;
    use clap::Parser;
    use raftsweep_api::client::Client;
    use raftsweep_api::types::{AttemptOutcome, RunState};

    /// A run in progress on the in-process worker at shutdown is released through the
    /// API (queued again, its attempt `released` and not spent), which holds only if the
    /// workers stop before the API; and the parts stop in the documented order.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn workers_release_their_runs_before_the_api_stops() {
        let dir = tempfile::tempdir().expect("temp dir");
        let db = dir.path().join("service.db");
        let cli = Cli::try_parse_from([
            "raftsweep-server",
            "--db",
            db.to_str().expect("utf-8 path"),
            "--listen",
            "127.0.0.1:0",
            "--local-workers",
            "1",
        ])
        .expect("flags");
        let app = Application::build(cli.server).await.expect("server");
        let client = Client::new(&app.url()).expect("client");
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let service = tokio::spawn(Service::new(app, 1).run_until(async {
            let _ = stopped.await;
        }));
        // Far longer than the test: the run is mid-way at shutdown.
        let spec = serde_json::json!({
            "composition": "1:1:15",
            "model": ["nsch"],
            "level": 3,
            "seeds": {"count": 1},
            "solver": {"t_final_s": 4000, "threads": 1}
        });
        let sweep = client.create_sweep(&spec, None).await.expect("sweep");
        let run_id = client.all_runs(sweep.id, None).await.expect("runs")[0].id;
        let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
        loop {
            let run = client.run(run_id).await.expect("run");
            if run.state == RunState::Running && run.progress.t_s > 0.0 {
                break;
            }
            assert!(
                tokio::time::Instant::now() < deadline,
                "the run did not start"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        stop.send(()).expect("service running");
        let stopped = service.await.expect("service task");
        assert_eq!(
            stopped.order,
            [Part::Workers, Part::Api, Part::Reaper, Part::Database]
        );
        assert!(stopped.failure.is_none());

        let db = Db::open(&db).await.expect("reopen");
        let mut conn = db.reader.acquire().await.expect("connection");
        let run = crate::store::runs::get_run(&mut conn, run_id)
            .await
            .expect("query")
            .expect("run");
        assert_eq!(run.state, RunState::Queued);
        assert_eq!(run.attempts_used, 0, "a release spends no attempt");
        let attempts = crate::store::attempts::list_attempts(&mut conn, run_id)
            .await
            .expect("attempts");
        assert_eq!(attempts.len(), 1);
        assert_eq!(attempts[0].outcome, AttemptOutcome::Released);
    }
}
