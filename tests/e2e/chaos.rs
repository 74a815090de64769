//! Chaos: a sweep of many short runs with three workers, while workers are killed with
//! SIGKILL and the server is killed and restarted at pseudo-random moments. Every run
//! must succeed with every output exactly once, and the database must pass SQLite's
//! integrity check. The figures (kills, restarts, retries, resumes, wall time) are
//! printed; `RAFTSWEEP_CHAOS_SEED` replays a schedule.

use crate::helpers::*;
use raftsweep_api::types::{AttemptOutcome, RunState};
use std::collections::HashSet;
use std::time::{Duration, Instant};

/// xorshift64*: a reproducible schedule without a dependency.
struct Schedule(u64);

impl Schedule {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    /// Uniform in [lo, hi).
    fn between(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

const RUNS: u32 = 50;
const WORKER_KILLS: u32 = 20;
const SERVER_RESTARTS: u32 = 5;
const OUTPUTS: usize = 9;

#[tokio::test(flavor = "multi_thread")]
async fn a_sweep_survives_worker_kills_and_server_restarts_with_every_output_once() {
    let seed = std::env::var("RAFTSWEEP_CHAOS_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_261_217u64);
    let mut schedule = Schedule(seed.max(1));
    let started = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let listen = format!("127.0.0.1:{}", free_port());
    let opts = || ServerOptions {
        listen: listen.clone(),
        ..ServerOptions::fast_leases()
    };
    let mut server = spawn_server(dir.path(), opts());
    let c = server.client.clone();
    // 50 runs of about a second each, checkpointed every 0.2 s of wall time.
    let mut spec = small_sweep(5, RUNS / 5, 3, 2.0, 0.25);
    spec["max_attempts"] = serde_json::json!(20);
    let sweep = c.create_sweep(&spec, None).await.unwrap();
    let worker_flags = ["--checkpoint-every-s", "0.2", "--poll-wait-s", "1"];
    let mut workers: Vec<TestWorker> = (0..3)
        .map(|i| {
            spawn_worker(
                dir.path(),
                &server.address,
                &format!("w{i}-0"),
                &worker_flags,
            )
        })
        .collect();
    let (mut kills, mut restarts, mut generation) = (0u32, 0u32, 0u32);
    let deadline = Instant::now() + Duration::from_secs(600);
    loop {
        let done = match c.sweep(sweep.id).await {
            Ok(view) => view.counts.succeeded == u64::from(RUNS),
            Err(_) => false,
        };
        if done && kills >= WORKER_KILLS && restarts >= SERVER_RESTARTS {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "chaos did not settle in 600 s (kills {kills}, restarts {restarts})\n{}",
            server.logs()
        );
        tokio::time::sleep(Duration::from_secs_f64(schedule.between(0.2, 1.2))).await;
        if done {
            // The sweep finished before the chaos quota: nothing left to hit.
            break;
        }
        if restarts < SERVER_RESTARTS && schedule.next() % 5 == 0 {
            server.kill9();
            tokio::time::sleep(Duration::from_secs_f64(schedule.between(0.1, 1.0))).await;
            server = spawn_server(dir.path(), opts());
            restarts += 1;
        } else if kills < WORKER_KILLS {
            let k = (schedule.next() % workers.len() as u64) as usize;
            workers[k].kill9();
            generation += 1;
            workers[k] = spawn_worker(
                dir.path(),
                &server.address,
                &format!("w{k}-{generation}"),
                &worker_flags,
            );
            kills += 1;
        }
    }
    let done = wait_for_completion(
        "the sweep to complete after the chaos",
        &c,
        sweep.id,
        Duration::from_secs(300),
        || server.logs(),
    )
    .await;
    assert_eq!(done.counts.succeeded, u64::from(RUNS), "{:?}", done.counts);

    let (mut attempts, mut resumes, mut expired) = (0usize, 0usize, 0usize);
    for r in c.all_runs(sweep.id, None).await.unwrap() {
        let run = c.run(r.id).await.unwrap();
        assert_eq!(run.state, RunState::Succeeded);
        let successes = count_attempts(&run, |a| a.outcome == AttemptOutcome::Succeeded);
        assert_eq!(successes, 1, "run {}: {:?}", r.id, run.attempts);
        attempts += run.attempts.len();
        resumes += count_attempts(&run, |a| a.resumed_from_t_s.is_some());
        expired += count_attempts(&run, |a| a.outcome == AttemptOutcome::Expired);
        assert_every_output_once(&c, r.id, OUTPUTS as u32).await;
        let ts = c.timeseries(r.id).await.unwrap();
        let times: HashSet<u64> = ts.samples.iter().map(|s| s.sample.t_s.to_bits()).collect();
        assert_eq!(times.len(), OUTPUTS, "run {}: distinct output times", r.id);
    }
    for w in &mut workers {
        w.kill9();
    }
    let db_path = server.db_path.clone();
    server.kill9();
    let integrity = integrity_check(&db_path).await;
    assert_eq!(integrity, "ok");
    println!(
        "chaos (seed {seed}): {RUNS} runs, {kills} worker kills, {restarts} server restarts, \
         {attempts} attempts ({} retries, {expired} expired leases), {resumes} resumed from \
         checkpoints, integrity_check {integrity}, {:.0} s wall",
        attempts - RUNS as usize,
        started.elapsed().as_secs_f64()
    );
    assert!(
        kills >= WORKER_KILLS && restarts >= SERVER_RESTARTS,
        "{kills} kills, {restarts} restarts"
    );
}

/// `PRAGMA integrity_check` of the database file, read-only.
async fn integrity_check(path: &std::path::Path) -> String {
    use sqlx::ConnectOptions;
    let mut conn = sqlx::sqlite::SqliteConnectOptions::new()
        .filename(path)
        .read_only(true)
        .connect()
        .await
        .unwrap();
    sqlx::query_scalar("PRAGMA integrity_check")
        .fetch_one(&mut conn)
        .await
        .unwrap()
}
