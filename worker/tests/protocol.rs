//! The worker against a fake server that speaks the worker protocol: every path of
//! `try_execute_run` (complete, fail, release on command or shutdown, lost lease,
//! transient failures) with the real solver on a small mesh.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::post;
use raftsweep_api::types::*;
use raftsweep_api::{Client, Problem, RunConfig, Sample};
use raftsweep_worker::{Outcome, Registered, WorkerConfig, run_until_stopped, try_execute_run};
use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio_util::sync::CancellationToken;

#[derive(Default)]
struct Fake {
    queue: VecDeque<Lease>,
    /// Stored samples by (run, attempt, output index).
    samples: BTreeMap<(i64, u32, u32), Sample>,
    /// Answer this many sample uploads with 503 before accepting.
    upload_failures: u32,
    /// Answer this many heartbeats with 503 before accepting.
    heartbeat_failures: u32,
    /// What heartbeats answer.
    command: Option<Command>,
    /// Heartbeats answer 409 from now on, as does everything else.
    stale: bool,
    /// Every call, in order: "heartbeat 1", "samples 1 6", "complete 1", ….
    log: Vec<String>,
    completes: Vec<(i64, CompleteRun)>,
    fails: Vec<(i64, FailRun)>,
    releases: Vec<(i64, ReleaseRun)>,
    heartbeats: Vec<Progress>,
    registered: u32,
}

type Shared = Arc<Mutex<Fake>>;

fn problem(status: StatusCode, title: &str) -> Response {
    let body = Problem {
        kind: format!("/problems/{}", status.as_u16()),
        title: title.into(),
        status: status.as_u16(),
        detail: None,
        errors: vec![],
    };
    (status, Json(body)).into_response()
}

fn token_ok(f: &Fake, token: &str) -> bool {
    !f.stale && token.starts_with("token-")
}

async fn register(State(s): State<Shared>, Json(_): Json<RegisterWorker>) -> Response {
    s.lock().unwrap().registered += 1;
    Json(WorkerRegistered {
        worker_id: 7,
        lease_ttl_s: 30.0,
        heartbeat_every_s: 0.05,
        max_poll_s: 1.0,
    })
    .into_response()
}

async fn claim(State(s): State<Shared>, Path(_): Path<i64>) -> Response {
    match s.lock().unwrap().queue.pop_front() {
        Some(lease) => Json(lease).into_response(),
        None => StatusCode::NO_CONTENT.into_response(),
    }
}

async fn heartbeat(
    State(s): State<Shared>,
    Path(id): Path<i64>,
    Json(hb): Json<Heartbeat>,
) -> Response {
    let mut f = s.lock().unwrap();
    f.log.push(format!("heartbeat {id}"));
    if !token_ok(&f, &hb.lease_token) {
        return problem(StatusCode::CONFLICT, "stale lease");
    }
    if f.heartbeat_failures > 0 {
        f.heartbeat_failures -= 1;
        return problem(StatusCode::SERVICE_UNAVAILABLE, "restarting");
    }
    f.heartbeats.push(hb.progress);
    Json(HeartbeatReply {
        command: f.command.unwrap_or(Command::Continue),
        lease_ttl_s: 30.0,
    })
    .into_response()
}

async fn samples(
    State(s): State<Shared>,
    Path(id): Path<i64>,
    Json(b): Json<SampleBatch>,
) -> Response {
    let mut f = s.lock().unwrap();
    f.log.push(format!("samples {id} {}", b.samples.len()));
    if !token_ok(&f, &b.lease_token) {
        return problem(StatusCode::CONFLICT, "stale lease");
    }
    if f.upload_failures > 0 {
        f.upload_failures -= 1;
        return problem(StatusCode::SERVICE_UNAVAILABLE, "restarting");
    }
    let (mut inserted, mut duplicates) = (0, 0);
    for r in b.samples {
        if f.samples
            .insert((id, b.attempt, r.output_index), r.sample)
            .is_some()
        {
            duplicates += 1;
        } else {
            inserted += 1;
        }
    }
    Json(SamplesAccepted {
        inserted,
        duplicates,
    })
    .into_response()
}

async fn complete(
    State(s): State<Shared>,
    Path(id): Path<i64>,
    Json(c): Json<CompleteRun>,
) -> Response {
    let mut f = s.lock().unwrap();
    f.log.push(format!("complete {id}"));
    if !token_ok(&f, &c.lease_token) {
        return problem(StatusCode::CONFLICT, "stale lease");
    }
    let held = f.samples.keys().filter(|(r, _, _)| *r == id).count();
    if held != c.outputs as usize {
        return problem(StatusCode::UNPROCESSABLE_ENTITY, "missing samples");
    }
    f.completes.push((id, c));
    Json(RunStateReply {
        run_id: id,
        state: RunState::Succeeded,
    })
    .into_response()
}

async fn fail(State(s): State<Shared>, Path(id): Path<i64>, Json(r): Json<FailRun>) -> Response {
    let mut f = s.lock().unwrap();
    f.log.push(format!("fail {id}"));
    if !token_ok(&f, &r.lease_token) {
        return problem(StatusCode::CONFLICT, "stale lease");
    }
    f.fails.push((id, r));
    Json(RunStateReply {
        run_id: id,
        state: RunState::Failed,
    })
    .into_response()
}

async fn release(
    State(s): State<Shared>,
    Path(id): Path<i64>,
    Json(r): Json<ReleaseRun>,
) -> Response {
    let mut f = s.lock().unwrap();
    f.log.push(format!("release {id}"));
    if !token_ok(&f, &r.lease_token) {
        return problem(StatusCode::CONFLICT, "stale lease");
    }
    f.releases.push((id, r));
    Json(RunStateReply {
        run_id: id,
        state: RunState::Queued,
    })
    .into_response()
}

struct FakeServer {
    client: Client,
    state: Shared,
}

async fn spawn_fake(fake: Fake) -> FakeServer {
    let state: Shared = Arc::new(Mutex::new(fake));
    let app = axum::Router::new()
        .route("/api/v1/workers/register", post(register))
        .route("/api/v1/workers/{id}/claim", post(claim))
        .route("/api/v1/runs/{id}/heartbeat", post(heartbeat))
        .route("/api/v1/runs/{id}/samples", post(samples))
        .route("/api/v1/runs/{id}/complete", post(complete))
        .route("/api/v1/runs/{id}/fail", post(fail))
        .route("/api/v1/runs/{id}/release", post(release))
        .with_state(state.clone());
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move { axum::serve(listener, app).await.unwrap() });
    FakeServer {
        client: Client::new(&format!("http://{addr}")).unwrap(),
        state,
    }
}

fn lease(run_id: i64, config: RunConfig) -> Lease {
    Lease {
        run_id,
        sweep_id: 1,
        attempt: 1,
        lease_token: format!("token-{run_id}"),
        lease_ttl_s: 30.0,
        config,
        checkpoint: None,
    }
}

/// Six outputs (t = 0, 0.01, …, 0.05) on a level-3 mesh: well under a second.
fn short() -> RunConfig {
    RunConfig {
        level: 3,
        t_final_s: 0.05,
        output_every_s: 0.01,
        seed: 5,
        threads: Some(1),
        ..RunConfig::default()
    }
}

/// Long enough (thousands of steps) to be stopped halfway.
fn long() -> RunConfig {
    RunConfig {
        level: 3,
        t_final_s: 4000.0,
        output_every_s: 10.0,
        seed: 5,
        threads: Some(1),
        ..RunConfig::default()
    }
}

fn worker() -> Registered {
    Registered {
        worker_id: 7,
        lease_ttl_s: 30.0,
        heartbeat_every_s: 0.05,
        max_poll_s: 1.0,
    }
}

fn cfg(server: &FakeServer) -> WorkerConfig {
    WorkerConfig::new(server.client.base(), "test-worker")
}

async fn step(server: &FakeServer, shutdown: &CancellationToken) -> Outcome {
    tokio::time::timeout(
        Duration::from_secs(60),
        try_execute_run(&server.client, &worker(), &cfg(server), shutdown),
    )
    .await
    .expect("the step finished in time")
    .expect("the step succeeded")
}

#[tokio::test]
async fn an_empty_queue_is_idle() {
    let server = spawn_fake(Fake::default()).await;
    assert_eq!(
        step(&server, &CancellationToken::new()).await,
        Outcome::Idle
    );
}

#[tokio::test]
async fn a_finished_run_uploads_every_sample_before_it_completes() {
    let server = spawn_fake(Fake {
        queue: [lease(1, short())].into(),
        ..Fake::default()
    })
    .await;
    assert_eq!(
        step(&server, &CancellationToken::new()).await,
        Outcome::Completed
    );
    let f = server.state.lock().unwrap();
    let indices: Vec<u32> = f.samples.keys().map(|(_, _, i)| *i).collect();
    assert_eq!(indices, vec![0, 1, 2, 3, 4, 5]);
    assert_eq!(f.samples[&(1, 1, 5)].t_s, 0.05);
    assert_eq!(f.completes.len(), 1);
    let (_, c) = &f.completes[0];
    assert_eq!(c.outputs, 6);
    assert_eq!(c.summary["outputs"], 6);
    assert_eq!(c.summary["final_t_s"], 0.05);
    assert!(f.fails.is_empty() && f.releases.is_empty());
    assert_eq!(f.log.last().map(String::as_str), Some("complete 1"));
}

#[tokio::test]
async fn the_worker_fills_in_solver_threads_only_when_the_run_sets_none() {
    let mut config = short();
    config.threads = None;
    let server = spawn_fake(Fake {
        queue: [lease(1, config)].into(),
        ..Fake::default()
    })
    .await;
    let mut cfg = cfg(&server);
    cfg.solver_threads = Some(1);
    let outcome = try_execute_run(&server.client, &worker(), &cfg, &CancellationToken::new())
        .await
        .unwrap();
    assert_eq!(outcome, Outcome::Completed);
    let f = server.state.lock().unwrap();
    assert_eq!(f.completes[0].1.summary["threads"], 1);
    assert_eq!(f.completes[0].1.summary["config"]["threads"], 1);
}

#[tokio::test]
async fn uploads_that_meet_a_restarting_server_are_retried_and_lose_nothing() {
    let server = spawn_fake(Fake {
        queue: [lease(1, short())].into(),
        upload_failures: 3,
        heartbeat_failures: 2,
        ..Fake::default()
    })
    .await;
    assert_eq!(
        step(&server, &CancellationToken::new()).await,
        Outcome::Completed
    );
    let f = server.state.lock().unwrap();
    assert_eq!(f.samples.len(), 6);
    assert_eq!(f.completes[0].1.outputs, 6);
    assert_eq!(f.upload_failures, 0);
}

#[tokio::test]
async fn a_configuration_the_solver_refuses_fails_as_invalid_input() {
    let server = spawn_fake(Fake {
        queue: [lease(
            1,
            RunConfig {
                level: 12,
                ..short()
            },
        )]
        .into(),
        ..Fake::default()
    })
    .await;
    assert_eq!(
        step(&server, &CancellationToken::new()).await,
        Outcome::Failed
    );
    let f = server.state.lock().unwrap();
    assert_eq!(f.fails.len(), 1);
    assert_eq!(f.fails[0].1.class, FailureClass::InvalidInput);
    assert!(
        f.fails[0].1.error.contains("level"),
        "{}",
        f.fails[0].1.error
    );
    assert!(f.completes.is_empty());
}

#[tokio::test]
async fn a_cancel_command_stops_the_solver_and_releases_the_run() {
    let server = spawn_fake(Fake {
        queue: [lease(1, long())].into(),
        command: Some(Command::Cancel),
        ..Fake::default()
    })
    .await;
    let started = std::time::Instant::now();
    assert_eq!(
        step(&server, &CancellationToken::new()).await,
        Outcome::Released
    );
    assert!(started.elapsed() < Duration::from_secs(20));
    let f = server.state.lock().unwrap();
    assert_eq!(f.releases.len(), 1);
    assert_eq!(f.releases[0].1.reason, "cancelled");
    assert!(f.completes.is_empty() && f.fails.is_empty());
    assert!(f.heartbeats[0].t_final_s == 4000.0);
}

#[tokio::test]
async fn a_pause_command_releases_the_run_as_paused() {
    let server = spawn_fake(Fake {
        queue: [lease(1, long())].into(),
        command: Some(Command::Pause),
        ..Fake::default()
    })
    .await;
    assert_eq!(
        step(&server, &CancellationToken::new()).await,
        Outcome::Released
    );
    assert_eq!(server.state.lock().unwrap().releases[0].1.reason, "paused");
}

#[tokio::test]
async fn shutdown_stops_the_solver_between_steps_and_releases_the_run() {
    let server = spawn_fake(Fake {
        queue: [lease(1, long())].into(),
        ..Fake::default()
    })
    .await;
    let shutdown = CancellationToken::new();
    let stopper = shutdown.clone();
    let state = server.state.clone();
    tokio::spawn(async move {
        // Once the run is under way (a heartbeat went through).
        loop {
            tokio::time::sleep(Duration::from_millis(20)).await;
            if !state.lock().unwrap().heartbeats.is_empty() {
                break;
            }
        }
        stopper.cancel();
    });
    assert_eq!(step(&server, &shutdown).await, Outcome::Released);
    let f = server.state.lock().unwrap();
    assert_eq!(f.releases[0].1.reason, "worker shutting down");
    assert!(f.heartbeats.iter().all(|p| p.t_s < 4000.0));
}

#[tokio::test]
async fn a_stale_lease_abandons_the_run_and_nothing_more_is_written() {
    let server = spawn_fake(Fake {
        queue: [lease(1, long())].into(),
        stale: true,
        ..Fake::default()
    })
    .await;
    assert_eq!(
        step(&server, &CancellationToken::new()).await,
        Outcome::Lost
    );
    // Give any stray write time to arrive.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let f = server.state.lock().unwrap();
    let rejected = f.log.len();
    assert!(rejected >= 1, "{:?}", f.log);
    // Exactly one write was refused; nothing came after it.
    assert_eq!(rejected, 1, "{:?}", f.log);
    assert!(f.completes.is_empty() && f.fails.is_empty() && f.releases.is_empty());
}

#[tokio::test]
async fn a_lease_lost_while_running_stops_the_run_before_it_finishes() {
    let server = spawn_fake(Fake {
        queue: [lease(1, long())].into(),
        ..Fake::default()
    })
    .await;
    let state = server.state.clone();
    tokio::spawn(async move {
        loop {
            tokio::time::sleep(Duration::from_millis(20)).await;
            let mut f = state.lock().unwrap();
            if f.heartbeats.len() >= 2 {
                f.stale = true;
                break;
            }
        }
    });
    let started = std::time::Instant::now();
    assert_eq!(
        step(&server, &CancellationToken::new()).await,
        Outcome::Lost
    );
    assert!(started.elapsed() < Duration::from_secs(20));
    let f = server.state.lock().unwrap();
    assert!(f.completes.is_empty() && f.releases.is_empty() && f.fails.is_empty());
}

#[tokio::test]
async fn run_until_stopped_drains_the_queue_on_two_slots_and_stops_on_shutdown() {
    let server = spawn_fake(Fake {
        queue: (1..=4)
            .map(|id| {
                lease(
                    id,
                    RunConfig {
                        seed: id as u64,
                        ..short()
                    },
                )
            })
            .collect(),
        ..Fake::default()
    })
    .await;
    let mut cfg = cfg(&server);
    cfg.concurrency = 2;
    cfg.poll_wait_s = 0.2;
    let shutdown = CancellationToken::new();
    let worker = tokio::spawn(run_until_stopped(cfg, shutdown.clone()));
    for _ in 0..600 {
        tokio::time::sleep(Duration::from_millis(50)).await;
        if server.state.lock().unwrap().completes.len() == 4 {
            break;
        }
    }
    shutdown.cancel();
    tokio::time::timeout(Duration::from_secs(10), worker)
        .await
        .expect("stopped in time")
        .unwrap()
        .unwrap();
    let f = server.state.lock().unwrap();
    assert_eq!(f.registered, 1);
    let mut done: Vec<i64> = f.completes.iter().map(|(id, _)| *id).collect();
    done.sort();
    assert_eq!(done, vec![1, 2, 3, 4]);
    assert_eq!(f.samples.len(), 24);
}
