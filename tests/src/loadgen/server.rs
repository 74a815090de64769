//! A real `raftsweep-server` process on a temporary database, and its memory as
//! `/proc/<pid>/status` reports it.

use anyhow::{Context, bail};
use serde::Serialize;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// The server binary beside the running executable (`target/release/` when run with
/// `cargo run --release`; test executables sit one level down, in `deps/`).
pub fn find_server_bin() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the running executable")?;
    let mut dir = exe
        .parent()
        .context("the running executable has no directory")?
        .to_path_buf();
    if dir.file_name().is_some_and(|n| n == "deps") {
        dir.pop();
    }
    let bin = dir.join(format!("raftsweep-server{}", std::env::consts::EXE_SUFFIX));
    if !bin.is_file() {
        bail!(
            "{} does not exist: build the binaries first with `cargo build --release --bins` \
             (or pass --server-bin PATH)",
            bin.display()
        );
    }
    Ok(bin)
}

/// How to start the server.
#[derive(Clone, Debug)]
pub struct ServerOptions {
    pub lease_ttl_s: f64,
    pub heartbeat_every_s: f64,
    pub max_poll_s: f64,
    pub max_runs_per_sweep: usize,
    /// Where the server's stderr goes; `None` puts it in the temporary directory.
    pub log: Option<PathBuf>,
}

/// A running server; dropping it kills the process and removes its database.
pub struct ServerProcess {
    child: Child,
    /// `http://127.0.0.1:PORT`
    pub base: String,
    pub db_path: PathBuf,
    pub log_path: PathBuf,
    _dir: tempfile::TempDir,
}

impl ServerProcess {
    /// Starts `bin` on port 0 with `--local-workers 0` and waits for its one stdout line
    /// `listening on http://127.0.0.1:PORT`.
    pub fn spawn(bin: &Path, opts: &ServerOptions) -> anyhow::Result<Self> {
        let dir = tempfile::Builder::new()
            .prefix("raftsweep-loadgen-")
            .tempdir()?;
        let db_path = dir.path().join("raftsweep.db");
        let log_path = opts
            .log
            .clone()
            .unwrap_or_else(|| dir.path().join("server.log"));
        let log = std::fs::File::create(&log_path)
            .with_context(|| format!("creating {}", log_path.display()))?;
        let mut child = Command::new(bin)
            .arg("--db")
            .arg(&db_path)
            .args(["--listen", "127.0.0.1:0", "--local-workers", "0"])
            .args(["--lease-ttl-s", &opts.lease_ttl_s.to_string()])
            .args(["--heartbeat-every-s", &opts.heartbeat_every_s.to_string()])
            .args(["--max-poll-s", &opts.max_poll_s.to_string()])
            .args(["--max-runs-per-sweep", &opts.max_runs_per_sweep.to_string()])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::from(log))
            .spawn()
            .with_context(|| format!("starting {}", bin.display()))?;

        // Read the first line, then keep draining stdout so a chatty server never blocks
        // on (or panics at) a full or closed pipe.
        let stdout = child.stdout.take().expect("stdout is piped");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut reader = BufReader::new(stdout);
            let mut line = String::new();
            let first = reader.read_line(&mut line).map(|_| line);
            let _ = tx.send(first);
            let _ = std::io::copy(&mut reader, &mut std::io::sink());
        });
        let mut server = Self {
            child,
            base: String::new(),
            db_path,
            log_path,
            _dir: dir,
        };
        let line = match rx.recv_timeout(Duration::from_secs(60)) {
            Ok(Ok(line)) => line,
            Ok(Err(e)) => bail!("reading the server's stdout: {e}{}", server.log_tail()),
            Err(_) => bail!(
                "the server printed no `listening on` line within 60 s{}",
                server.log_tail()
            ),
        };
        match line.trim().strip_prefix("listening on ") {
            Some(url) if url.starts_with("http://") => server.base = url.to_string(),
            _ => bail!(
                "unexpected first stdout line from the server: {line:?}{}",
                server.log_tail()
            ),
        }
        Ok(server)
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Resident and peak resident memory now.
    pub fn memory(&self) -> anyhow::Result<Memory> {
        Memory::of(self.pid())
    }

    /// The database file plus its WAL, in bytes.
    pub fn db_bytes(&self) -> u64 {
        ["", "-wal"]
            .iter()
            .filter_map(|s| {
                let mut p = self.db_path.clone().into_os_string();
                p.push(s);
                std::fs::metadata(p).ok()
            })
            .map(|m| m.len())
            .sum()
    }

    /// The last lines of the server's log, formatted to follow an error message.
    pub fn log_tail(&mut self) -> String {
        let status = match self.child.try_wait() {
            Ok(Some(s)) => format!(" (server exited: {s})"),
            _ => String::new(),
        };
        let mut text = String::new();
        if let Ok(mut f) = std::fs::File::open(&self.log_path) {
            let _ = f.read_to_string(&mut text);
        }
        let lines: Vec<&str> = text.lines().collect();
        let tail = lines[lines.len().saturating_sub(20)..].join("\n");
        format!(
            "{status}\n--- last lines of {} ---\n{tail}",
            self.log_path.display()
        )
    }

    /// Fails if the process has exited.
    pub fn check_alive(&mut self) -> anyhow::Result<()> {
        if let Ok(Some(_)) = self.child.try_wait() {
            bail!("the server died{}", self.log_tail());
        }
        Ok(())
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// CPU seconds spent by each thread of a process so far, summed by thread name
/// (`/proc/<pid>/task/*/stat`, utime + stime; 100 ticks per second, the Linux default).
pub fn thread_cpu_s(pid: u32) -> std::collections::BTreeMap<String, f64> {
    const TICKS_PER_S: f64 = 100.0;
    let mut by_name = std::collections::BTreeMap::new();
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return by_name;
    };
    for task in tasks.flatten() {
        let Ok(stat) = std::fs::read_to_string(task.path().join("stat")) else {
            continue;
        };
        // `tid (comm) state ppid …`: comm may hold spaces, so split at the last ')'.
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let name = stat[open + 1..close].to_string();
        let fields: Vec<&str> = stat[close + 1..].split_whitespace().collect();
        // After the comm: state is field 3 of stat(5), so utime (14) and stime (15) are
        // at indices 11 and 12 here.
        let ticks = |i: usize| {
            fields
                .get(i)
                .and_then(|f| f.parse::<u64>().ok())
                .unwrap_or(0)
        };
        *by_name.entry(name).or_insert(0.0) += (ticks(11) + ticks(12)) as f64 / TICKS_PER_S;
    }
    by_name
}

/// `after − before` per thread name, largest first, dropping threads that did nothing.
pub fn cpu_delta(
    before: &std::collections::BTreeMap<String, f64>,
    after: &std::collections::BTreeMap<String, f64>,
) -> Vec<(String, f64)> {
    let mut d: Vec<(String, f64)> = after
        .iter()
        .map(|(k, v)| (k.clone(), v - before.get(k).copied().unwrap_or(0.0)))
        .filter(|(_, v)| *v > 0.0)
        .collect();
    d.sort_by(|a, b| b.1.total_cmp(&a.1));
    d
}

/// `VmRSS` and `VmHWM` of a process, in KiB.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Memory {
    pub rss_kib: u64,
    pub hwm_kib: u64,
}

impl Memory {
    pub fn of(pid: u32) -> anyhow::Result<Self> {
        let path = format!("/proc/{pid}/status");
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {path}"))?;
        let field = |name: &str| -> anyhow::Result<u64> {
            let line = text
                .lines()
                .find(|l| l.starts_with(name))
                .with_context(|| format!("{path} has no {name}"))?;
            let kib = line[name.len()..]
                .trim()
                .trim_end_matches("kB")
                .trim()
                .parse()
                .with_context(|| format!("parsing {line:?}"))?;
            Ok(kib)
        };
        Ok(Self {
            rss_kib: field("VmRSS:")?,
            hwm_kib: field("VmHWM:")?,
        })
    }
}
