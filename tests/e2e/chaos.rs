//! Chaos: a sweep of many short runs with three workers, while workers are killed with
//! SIGKILL, the server is killed and restarted at pseudo-random moments, and hostile
//! clients hold what they do not use (half-sent requests, downloads never read,
//! checkpoint uploads with a forged lease). Every run must succeed with every output
//! exactly once, no forged upload may be stored, no checkpoint file may be left over,
//! and the database must pass SQLite's integrity check. The figures (kills, restarts,
//! retries, resumes, hostile requests, wall time) are printed; `RAFTSWEEP_CHAOS_SEED`
//! replays a schedule.

use crate::helpers::*;
use raftsweep_api::types::{AttemptOutcome, RunState};
use std::collections::HashSet;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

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
    let hostile = Hostile::default();
    let hostile_task = tokio::spawn(hostile.clone().run(listen.clone(), sweep.id));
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
    hostile.stop.store(true, Ordering::Relaxed);
    hostile_task.await.unwrap();
    assert_eq!(
        hostile.forged_stored.load(Ordering::Relaxed),
        0,
        "a checkpoint with a forged lease was stored"
    );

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
    // Every run succeeded, so no checkpoint is kept: the reaper removes the file of each
    // (and any a kill left between writing a file and committing its row).
    let mut checkpoint_dir = server.db_path.clone().into_os_string();
    checkpoint_dir.push(".checkpoints");
    let files_left = || std::fs::read_dir(&checkpoint_dir).map_or(0, |d| d.count());
    let settle = Instant::now() + Duration::from_secs(30);
    while files_left() > 0 && Instant::now() < settle {
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    assert_eq!(files_left(), 0, "checkpoint files left over");
    let db_path = server.db_path.clone();
    server.kill9();
    let integrity = integrity_check(&db_path).await;
    assert_eq!(integrity, "ok");
    println!(
        "chaos (seed {seed}): {RUNS} runs, {kills} worker kills, {restarts} server restarts, \
         {attempts} attempts ({} retries, {expired} expired leases), {resumes} resumed from \
         checkpoints, no checkpoint file left, integrity_check {integrity}; meanwhile {}; \
         {:.0} s wall",
        attempts - RUNS as usize,
        hostile.summary(),
        started.elapsed().as_secs_f64()
    );
    assert!(
        kills >= WORKER_KILLS && restarts >= SERVER_RESTARTS,
        "{kills} kills, {restarts} restarts"
    );
}

/// Clients that hold what they do not use, against whichever server is up: every half
/// second a batch of half-sent request heads (kept open), two downloads of
/// `timeseries.csv` whose bodies are never read, and a 1 MB checkpoint upload under a
/// forged lease token. Connection errors are expected (the server is killed); a forged
/// upload that is stored is counted, and must never be.
#[derive(Clone, Default)]
struct Hostile {
    stop: Arc<AtomicBool>,
    half_open: Arc<AtomicU64>,
    stalled_downloads: Arc<AtomicU64>,
    forged_refused: Arc<AtomicU64>,
    forged_stored: Arc<AtomicU64>,
}

impl Hostile {
    async fn run(self, address: String, sweep_id: i64) {
        let mut half_open: Vec<TcpStream> = Vec::new();
        let mut downloads: Vec<(Instant, TcpStream)> = Vec::new();
        while !self.stop.load(Ordering::Relaxed) {
            // Half-sent heads, at most 200 at once: the server closes each after its
            // header timeout (or dies with it), and a closed one is replaced.
            half_open.retain(|s| {
                let mut byte = [0u8; 1];
                matches!(s.try_read(&mut byte), Err(e) if e.kind() == std::io::ErrorKind::WouldBlock)
            });
            while half_open.len() < 200 {
                let Ok(mut s) = TcpStream::connect(&address).await else {
                    break;
                };
                if s.write_all(b"GET /api/v1/sweeps HTTP/1.1\r\nHost: x\r\n")
                    .await
                    .is_err()
                {
                    break;
                }
                self.half_open.fetch_add(1, Ordering::Relaxed);
                half_open.push(s);
            }
            // Two downloads at a time whose bodies are never read, each kept 10 s (or
            // until the server it asked is killed), then replaced.
            downloads.retain(|(opened, _)| opened.elapsed() < Duration::from_secs(10));
            while downloads.len() < 2 {
                let head = format!(
                    "GET /api/v1/sweeps/{sweep_id}/timeseries.csv HTTP/1.1\r\nHost: x\r\n\r\n"
                );
                let Ok(mut s) = TcpStream::connect(&address).await else {
                    break;
                };
                if s.write_all(head.as_bytes()).await.is_err() {
                    break;
                }
                self.stalled_downloads.fetch_add(1, Ordering::Relaxed);
                downloads.push((Instant::now(), s));
            }
            match self.forged_upload(&address).await {
                Some(200) => {
                    self.forged_stored.fetch_add(1, Ordering::Relaxed);
                }
                Some(_) => {
                    self.forged_refused.fetch_add(1, Ordering::Relaxed);
                }
                None => {}
            }
            tokio::time::sleep(Duration::from_millis(500)).await;
        }
    }

    /// A checkpoint PUT of 1 MB for run 1 under a forged lease; the reply's status.
    async fn forged_upload(&self, address: &str) -> Option<u16> {
        let body = vec![0u8; 1 << 20];
        let head = format!(
            "PUT /api/v1/runs/1/checkpoint HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\
             Content-Length: {}\r\n{}: forged\r\n{}: {}\r\n{}: 0.1\r\n{}: 0\r\n\r\n",
            body.len(),
            raftsweep_api::checkpoint::LEASE_TOKEN_HEADER,
            raftsweep_api::checkpoint::SHA256_HEADER,
            raftsweep_api::checkpoint::sha256_hex(&body),
            raftsweep_api::checkpoint::T_HEADER,
            raftsweep_api::checkpoint::OUTPUTS_HEADER,
        );
        let work = async {
            let mut s = TcpStream::connect(address).await.ok()?;
            s.write_all(head.as_bytes()).await.ok()?;
            // The refusal may come before the body is sent; the reply is what counts.
            let _ = s.write_all(&body).await;
            let mut reply = [0u8; 64];
            let n = s.read(&mut reply).await.ok()?;
            let line = std::str::from_utf8(&reply[..n]).ok()?;
            line.split(' ').nth(1)?.parse().ok()
        };
        tokio::time::timeout(Duration::from_secs(10), work)
            .await
            .ok()?
    }

    fn summary(&self) -> String {
        format!(
            "{} half-sent requests, {} downloads never read, {} forged checkpoint uploads \
             refused",
            self.half_open.load(Ordering::Relaxed),
            self.stalled_downloads.load(Ordering::Relaxed),
            self.forged_refused.load(Ordering::Relaxed),
        )
    }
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
