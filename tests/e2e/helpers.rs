//! Spawning real server and worker processes.
//!
//! Binaries are found beside the test executable (`target/<profile>/`), where
//! `cargo test --workspace` builds them; `CARGO_BIN_EXE_*` exists only inside the
//! owning package. Every child writes its stderr to a log file in the test's temporary
//! directory, and [`TestServer::logs`] / [`TestWorker::logs`] put it into failure
//! messages.

use raftsweep_api::Client;
use std::future::Future;
use std::io::{BufRead, BufReader};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// A binary of this workspace, built beside the test executable.
pub fn bin(name: &str) -> PathBuf {
    let mut dir = std::env::current_exe().expect("test executable path");
    dir.pop();
    if dir.ends_with("deps") {
        dir.pop();
    }
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is missing: run the tests with `cargo test --workspace` (it builds every binary)",
        path.display()
    );
    path
}

/// A free loopback port (for a server that must come back on the same address).
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// A running `raftsweep-server`.
pub struct TestServer {
    pub address: String,
    pub client: Client,
    pub db_path: PathBuf,
    log: PathBuf,
    child: Child,
}

/// Options of a test server; `extra` are further flags.
pub struct ServerOptions<'a> {
    pub listen: String,
    pub local_workers: u32,
    pub extra: &'a [&'a str],
}

impl Default for ServerOptions<'_> {
    fn default() -> Self {
        Self {
            listen: "127.0.0.1:0".into(),
            local_workers: 0,
            extra: &[],
        }
    }
}

impl ServerOptions<'static> {
    /// The defaults with [`FAST_LEASES`].
    pub fn fast_leases() -> Self {
        Self {
            extra: &FAST_LEASES,
            ..Default::default()
        }
    }
}

/// Starts the server on `dir/raftsweep.db` and waits for its `listening on URL` line.
pub fn spawn_server(dir: &Path, opts: ServerOptions<'_>) -> TestServer {
    let db_path = dir.join("raftsweep.db");
    let n = std::fs::read_dir(dir).map(|d| d.count()).unwrap_or(0);
    let log = dir.join(format!("server-{n}.log"));
    let stderr = std::fs::File::create(&log).expect("server log file");
    let mut child = Command::new(bin("raftsweep-server"))
        .arg("--db")
        .arg(&db_path)
        .args(["--listen", &opts.listen])
        .args(["--local-workers", &opts.local_workers.to_string()])
        .args(opts.extra)
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(stderr)
        .spawn()
        .expect("start raftsweep-server");
    let stdout = child.stdout.take().expect("server stdout");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut lines = BufReader::new(stdout).lines();
        if let Some(Ok(line)) = lines.next() {
            let _ = tx.send(line);
        }
        // Keep draining so the child never blocks on a full pipe.
        for _ in lines {}
    });
    let line = match rx.recv_timeout(Duration::from_secs(60)) {
        Ok(line) => line,
        Err(_) => {
            let _ = child.kill();
            panic!(
                "server printed no `listening on` line within 60 s; log:\n{}",
                std::fs::read_to_string(&log).unwrap_or_default()
            );
        }
    };
    let address = line
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("unexpected first stdout line {line:?}"))
        .to_string();
    let client = Client::new(&address).expect("client");
    TestServer {
        address,
        client,
        db_path,
        log,
        child,
    }
}

impl TestServer {
    /// The server's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The server's log so far.
    pub fn logs(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// SIGKILL: no shutdown handler runs.
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for TestServer {
    fn drop(&mut self) {
        self.kill9();
    }
}

/// A running `raftsweep-worker`.
pub struct TestWorker {
    log: PathBuf,
    child: Child,
}

/// Starts a worker named `name` against `server_url`.
pub fn spawn_worker(dir: &Path, server_url: &str, name: &str, extra: &[&str]) -> TestWorker {
    let log = dir.join(format!("worker-{name}.log"));
    let stderr = std::fs::File::create(&log).expect("worker log file");
    let child = Command::new(bin("raftsweep-worker"))
        .args(["--server", server_url, "--name", name])
        .args(extra)
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()
        .expect("start raftsweep-worker");
    TestWorker { log, child }
}

impl TestWorker {
    pub fn logs(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// The process ids of the worker proper: the children of the supervisor (the
    /// process this test started).
    pub fn children(&self) -> Vec<u32> {
        let pid = self.child.id();
        std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children"))
            .unwrap_or_default()
            .split_whitespace()
            .filter_map(|p| p.parse().ok())
            .collect()
    }

    /// The supervisor's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Waits up to 60 s for the supervisor to exit; its exit status. Panics with the log
    /// (and kills the worker) if it is still running, so a worker that does not stop
    /// fails its test instead of hanging the suite.
    pub fn wait(&mut self) -> std::process::ExitStatus {
        let started = Instant::now();
        while started.elapsed() < Duration::from_secs(60) {
            match self.child.try_wait() {
                Ok(Some(status)) => return status,
                Ok(None) => std::thread::sleep(Duration::from_millis(50)),
                Err(e) => panic!("worker exit status: {e}"),
            }
        }
        let logs = self.logs();
        self.kill9();
        panic!("the worker had not exited 60 s after it was asked to stop:\n{logs}");
    }

    /// Whether the supervisor is still running.
    pub fn is_running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// SIGKILL: the worker cannot release its runs.
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// SIGTERM, then waits for the process to exit; returns its exit status.
    pub fn terminate(&mut self) -> std::process::ExitStatus {
        let _ = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        self.child.wait().expect("worker exit status")
    }
}

impl Drop for TestWorker {
    fn drop(&mut self) {
        self.kill9();
    }
}

/// Polls `probe` every 100 ms until it returns `Some`, or panics after `timeout` with
/// `what` and the output of `context`.
pub async fn wait_for<T, F, Fut>(
    what: &str,
    timeout: Duration,
    mut probe: F,
    context: impl Fn() -> String,
) -> T
where
    F: FnMut() -> Fut,
    Fut: Future<Output = Option<T>>,
{
    let start = Instant::now();
    loop {
        if let Some(v) = probe().await {
            return v;
        }
        if start.elapsed() > timeout {
            panic!(
                "timed out after {timeout:?} waiting for {what}\n{}",
                context()
            );
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Waits until sweep `id` is completed and returns its final view.
pub async fn wait_for_completion(
    what: &str,
    client: &Client,
    id: i64,
    timeout: Duration,
    context: impl Fn() -> String,
) -> raftsweep_api::types::SweepView {
    wait_for(
        what,
        timeout,
        || async {
            let s = client.sweep(id).await.ok()?;
            (s.state == raftsweep_api::types::SweepState::Completed).then_some(s)
        },
        context,
    )
    .await
}

/// Waits until calibration `id` is completed (its budget spent and every point scored).
pub async fn wait_for_calibration(
    client: &Client,
    id: i64,
    timeout: Duration,
    context: impl Fn() -> String,
) -> raftsweep_api::calibration::CalibrationView {
    wait_for(
        "the calibration to complete",
        timeout,
        || async {
            let v = client.calibration(id).await.ok()?;
            (v.state == raftsweep_api::calibration::CalibrationState::Completed).then_some(v)
        },
        context,
    )
    .await
}

/// A sweep document on the smallest mesh with a short final time.
pub fn small_sweep(
    cells: u32,
    seeds: u32,
    level: u32,
    t_final_s: f64,
    every_s: f64,
) -> serde_json::Value {
    let eta: Vec<f64> = (0..cells).map(|i| 1e-8 * f64::from(i + 1)).collect();
    serde_json::json!({
        "name": "e2e",
        "composition": "1:1:15",
        "temperature_c": 25,
        "eta_lo_pa_s_m": eta,
        "eta_ld_pa_s_m": [3e-9],
        "line_tension_pn": [1.4],
        "seeds": {"count": seeds, "start": 1},
        "solver": {"model": "ch", "level": level, "t_final_s": t_final_s, "output_every_s": every_s}
    })
}

/// One raw HTTP/1.1 request (so a test sees exactly what goes over the wire): returns the
/// status, the Content-Type and the body.
pub async fn raw_http(base: &str, method: &str, path: &str, body: &str) -> (u16, String, String) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let addr = base.trim_start_matches("http://");
    let mut s = tokio::net::TcpStream::connect(addr).await.expect("connect");
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    s.write_all(req.as_bytes()).await.expect("send");
    let mut out = String::new();
    s.read_to_string(&mut out).await.expect("read");
    let status = out[9..12].parse().expect("status code");
    let (head, body) = out.split_once("\r\n\r\n").unwrap_or((&out, ""));
    let ctype = head
        .lines()
        .find_map(|l| {
            let (k, v) = l.split_once(':')?;
            k.eq_ignore_ascii_case("content-type")
                .then(|| v.trim().to_string())
        })
        .unwrap_or_default();
    (status, ctype, body.to_string())
}

/// Waits until the server has heard from `n` workers (its `raftsweep_workers` gauge), so
/// a test's work is offered to all of them.
pub async fn wait_for_workers(server: &TestServer, n: usize) {
    let want = format!("raftsweep_workers {n}\n");
    wait_for(
        &format!("{n} workers to register"),
        Duration::from_secs(60),
        || async {
            let (_, _, body) = raw_http(&server.address, "GET", "/metrics", "").await;
            body.contains(&want).then_some(())
        },
        || server.logs(),
    )
    .await;
}

/// Server flags for leases of `ttl_s` seconds with heartbeats every 0.5 s and a reaper
/// and retry backoff of 0.2 s, so a dead worker is noticed within seconds.
pub const fn fast_leases(ttl_s: &'static str) -> [&'static str; 8] {
    [
        "--lease-ttl-s",
        ttl_s,
        "--heartbeat-every-s",
        "0.5",
        "--retry-backoff-s",
        "0.2",
        "--reaper-every-s",
        "0.2",
    ]
}

/// 6 s leases: 12 heartbeats, a margin a live worker keeps on a loaded 2-core machine
/// (2 s was not always).
pub const FAST_LEASES: [&str; 8] = fast_leases("6");

/// The attempts of `run` for which `f` holds.
pub fn count_attempts(
    run: &raftsweep_api::types::RunView,
    f: impl Fn(&raftsweep_api::types::AttemptView) -> bool,
) -> usize {
    run.attempts.iter().filter(|a| f(a)).count()
}

/// Asserts that run `id`'s time series holds the outputs 0 … n − 1, each once, in order.
pub async fn assert_every_output_once(client: &Client, id: i64, n: u32) {
    let ts = client.timeseries(id).await.unwrap();
    let idx: Vec<u32> = ts.samples.iter().map(|s| s.output_index).collect();
    assert_eq!(idx, (0..n).collect::<Vec<u32>>(), "run {id}");
}

/// Sends `signal` (`-TERM`, `-STOP`, ...) to process `pid`; whether it was there.
pub fn try_signal(signal: &str, pid: u32) -> bool {
    Command::new("kill")
        .args([signal, &pid.to_string()])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Whether process `pid` has exited (gone, or a zombie its parent has not reaped yet).
pub fn process_gone(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        // The state follows the parenthesized command name.
        Ok(stat) => stat
            .rsplit(')')
            .next()
            .is_some_and(|rest| rest.trim_start().starts_with('Z')),
    }
}

/// Sends `signal` to process `pid`, which must be there.
pub fn send_signal(signal: &str, pid: u32) {
    assert!(try_signal(signal, pid), "kill {signal} {pid}");
}

/// `raftsweep-server token ARGS… --db DB`, which must succeed; its standard output.
pub fn token_command(db: &std::path::Path, args: &[&str]) -> String {
    let out = Command::new(bin("raftsweep-server"))
        .arg("token")
        .args(args)
        .arg("--db")
        .arg(db)
        .output()
        .expect("run raftsweep-server token");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// `raftsweep-server token create --db DB --role ROLE --name NAME`; the secret.
pub fn create_token(db: &std::path::Path, role: &str, name: &str) -> String {
    let text = token_command(db, &["create", "--role", role, "--name", name]);
    text.lines().last().unwrap().to_string()
}

/// Runs the `raftsweep` CLI against `server`, as a user would type it.
pub fn raftsweep(server: &TestServer, args: &[&str]) -> Output {
    Command::new(bin("raftsweep"))
        .args(["--server", &server.address])
        .args(args)
        .output()
        .expect("run raftsweep")
}

/// A CLI run's exit status and both streams, for assertion messages.
pub fn text(o: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}
