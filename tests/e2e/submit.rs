//! `raftsweep-server --submit SPEC.json`: the whole job in one command, through the real
//! binary, its in-process workers and a real SQLite file.

use crate::helpers::*;
use raftsweep_api::Client;
use raftsweep_api::client::Download;
use raftsweep_api::types::{RunState, SweepState};
use std::collections::HashSet;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// A `raftsweep-server --submit` child with its stdout lines arriving on a channel.
struct Submitted {
    child: Child,
    lines: mpsc::Receiver<String>,
    seen: Vec<String>,
    log: PathBuf,
}

impl Submitted {
    fn start(dir: &Path, spec: &Path, extra: &[&str]) -> Self {
        let log = dir.join("server.log");
        let stderr = std::fs::File::create(&log).expect("server log file");
        let mut child = Command::new(bin("raftsweep-server"))
            .arg("--submit")
            .arg(spec)
            .arg("--db")
            .arg(dir.join("raftsweep.db"))
            .args(["--listen", "127.0.0.1:0"])
            .args(extra)
            .env("RUST_LOG", "info")
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn()
            .expect("start raftsweep-server");
        let stdout = child.stdout.take().expect("server stdout");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            child,
            lines,
            seen: Vec::new(),
            log,
        }
    }

    /// Waits for the first stdout line that `pick` accepts.
    fn line(&mut self, what: &str, timeout: Duration, pick: impl Fn(&str) -> bool) -> String {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if pick(&line) {
                        return line;
                    }
                }
                Err(_) => panic!(
                    "no {what} on stdout within {timeout:?}\nstdout:\n{}\nlog:\n{}",
                    self.seen.join("\n"),
                    std::fs::read_to_string(&self.log).unwrap_or_default()
                ),
            }
        }
    }

    fn terminate(&mut self) -> std::process::ExitStatus {
        let _ = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            if let Some(s) = self.child.try_wait().expect("server exit status") {
                return s;
            }
            assert!(Instant::now() < deadline, "the server did not stop");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Submitted {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn submit_runs_the_sweep_to_the_end_says_where_the_results_are_and_keeps_serving() {
    let dir = tempfile::tempdir().unwrap();
    let spec = dir.path().join("tiny.json");
    // 2 cells × 2 seeds on level 2, t = 0 … 1 s every 0.25 s: 5 outputs per run.
    std::fs::write(&spec, small_sweep(2, 2, 2, 1.0, 0.25).to_string()).unwrap();
    let mut server = Submitted::start(dir.path(), &spec, &["--local-workers", "2"]);

    let first = server.line("`listening on` line", Duration::from_secs(60), |_| true);
    let base = first
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("unexpected first line {first:?}"))
        .to_string();
    let created = server.line("creation line", Duration::from_secs(30), |l| {
        l.starts_with("sweep ")
    });
    let id: i64 = created
        .strip_prefix("sweep ")
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no id in {created:?}"));
    assert!(created.ends_with("created: 4 runs in 2 cells"), "{created}");
    let url = format!("{base}/api/v1/sweeps/{id}");
    server.line("sweep URL", Duration::from_secs(5), |l| l.trim() == url);

    let done = server.line("completion line", Duration::from_secs(300), |l| {
        l.starts_with(&format!("sweep {id} (e2e) completed after "))
    });
    assert!(done.ends_with(": 4 succeeded"), "{done}");
    server.line("the sweep's URL", Duration::from_secs(5), |l| {
        l == format!("the sweep: {url}")
    });
    let download = format!("download {id} --what stats --out stats.csv");
    server.line("download command", Duration::from_secs(5), |l| {
        l.contains("cargo run --release --bin raftsweep -- --server ") && l.ends_with(&download)
    });
    server.line("curl command", Duration::from_secs(5), |l| {
        l.trim() == format!("curl -o stats.csv {url}/stats.csv")
    });
    server.line("still-serving line", Duration::from_secs(5), |l| {
        l.starts_with(&format!("still serving {base}"))
    });

    // The server is still up, and the sweep is complete with every output once.
    let c = Client::new(&base).unwrap();
    let sweep = c.sweep(id).await.unwrap();
    assert_eq!(sweep.state, SweepState::Completed);
    assert_eq!(
        (sweep.runs, sweep.counts.succeeded),
        (4, 4),
        "{:?}",
        sweep.counts
    );
    let runs = c.all_runs(id, None).await.unwrap();
    assert_eq!(runs.len(), 4);
    for r in &runs {
        assert_eq!(r.state, RunState::Succeeded);
        let view = c.run(r.id).await.unwrap();
        assert_eq!(view.attempts.len(), 1, "{:?}", view.attempts);
        assert_eq!(view.samples, 5, "run {}", r.id);
    }
    let ts = c.download_text(id, Download::Timeseries).await.unwrap();
    let mut reader = csv::Reader::from_reader(ts.as_bytes());
    let header = reader.headers().unwrap().clone();
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let (run_col, index_col) = (col("run_id"), col("output_index"));
    let mut seen = HashSet::new();
    for rec in reader.records() {
        let rec = rec.unwrap();
        let key = (rec[run_col].to_string(), rec[index_col].to_string());
        assert!(seen.insert(key.clone()), "output {key:?} twice");
    }
    assert_eq!(seen.len(), 4 * 5);
    for r in &runs {
        for i in 0..5 {
            assert!(seen.contains(&(r.id.to_string(), i.to_string())));
        }
    }

    let status = server.terminate();
    assert!(
        status.success(),
        "{status:?}\nlog:\n{}",
        std::fs::read_to_string(&server.log).unwrap_or_default()
    );
}

#[test]
fn a_bad_spec_file_exits_2_with_a_line_per_bad_field_and_creates_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("raftsweep.db");
    let bad = dir.path().join("bad.json");
    std::fs::write(
        &bad,
        r#"{"composition": "1:1:15", "temperature_c": 40,
            "eta_lo_pa_s_m": {"min": -1, "max": 5e-8, "steps": 2},
            "solver": {"level": 12}}"#,
    )
    .unwrap();
    let missing = dir.path().join("missing.json");
    for (spec, needles) in [
        (
            &bad,
            &["/temperature_c", "/eta_lo_pa_s_m/min", "/solver/level"][..],
        ),
        (&missing, &["cannot read it"][..]),
    ] {
        let out = Command::new(bin("raftsweep-server"))
            .arg("--submit")
            .arg(spec)
            .arg("--db")
            .arg(&db)
            .args(["--listen", "127.0.0.1:0", "--local-workers", "0"])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{spec:?}");
        assert!(
            out.stdout.is_empty(),
            "{}",
            String::from_utf8_lossy(&out.stdout)
        );
        let err = String::from_utf8_lossy(&out.stderr);
        let lines: Vec<&str> = err.lines().collect();
        if spec == &missing {
            assert_eq!(lines.len(), 1, "{err}");
        }
        let name = spec.display().to_string();
        for needle in needles {
            assert!(
                lines.iter().any(|l| l.contains(needle)),
                "{needle} not in {err}"
            );
        }
        assert!(
            lines
                .iter()
                .all(|l| l.starts_with("error: ") && l.contains(&name)),
            "{err}"
        );
        assert!(!db.exists(), "a bad spec creates no database");
    }
}
