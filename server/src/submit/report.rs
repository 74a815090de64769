//! What `--submit` prints: pure functions of the sweep's view and the server's URL, so
//! the exact text (commands and routes included) is unit-tested.

use raftsweep_api::API_PREFIX;
use raftsweep_api::client::Download;
use raftsweep_api::types::{SweepState, SweepView};
use std::time::Duration;

/// The CLI's server when `--server` is not given: its commands need no flag for it.
pub const CLI_DEFAULT_SERVER: &str = "http://127.0.0.1:8080";

/// How the printed commands run the two programs, from where this server runs: inside
/// a cargo target directory the README's `cargo run --release --bin …`, else the
/// installed names (the CLI `raftsweep` is installed beside the server).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Invocation {
    /// The CLI: `raftsweep`, or `cargo run --release --bin raftsweep --`.
    pub cli: String,
    /// This server: its file name, or `cargo run --release --bin raftsweep-server --`.
    pub server: String,
}

impl Invocation {
    /// From the path of the running executable (`std::env::current_exe`).
    pub fn of(exe: Option<&std::path::Path>) -> Self {
        let in_cargo_tree = exe.is_some_and(|p| {
            let parts: Vec<&std::ffi::OsStr> = p.components().map(|c| c.as_os_str()).collect();
            parts
                .windows(2)
                .any(|w| w[0] == "target" && (w[1] == "release" || w[1] == "debug"))
        });
        if in_cargo_tree {
            Self {
                cli: "cargo run --release --bin raftsweep --".into(),
                server: "cargo run --release --bin raftsweep-server --".into(),
            }
        } else {
            let server = exe
                .and_then(|p| p.file_name())
                .and_then(|n| n.to_str())
                .unwrap_or("raftsweep-server");
            Self {
                cli: "raftsweep".into(),
                server: server.into(),
            }
        }
    }
}

/// `http://ADDR/api/v1/sweeps/ID`.
pub fn sweep_url(base: &str, id: i64) -> String {
    format!("{base}{API_PREFIX}/sweeps/{id}")
}

/// The sweep's dashboard page, `http://ADDR/sweeps/ID`.
pub fn page_url(base: &str, id: i64) -> String {
    format!("{base}/sweeps/{id}")
}

/// The CLI prefix for the server at `base` (with `--server` unless it is the default).
fn cli(how: &Invocation, base: &str) -> String {
    if base == CLI_DEFAULT_SERVER {
        how.cli.clone()
    } else {
        format!("{} --server {base}", how.cli)
    }
}

/// A duration for people: `45s`, `1m 32s`, `2h 5m 12s`.
pub fn duration(d: Duration) -> String {
    humantime::format_duration(Duration::from_secs(d.as_secs_f64().round() as u64)).to_string()
}

/// The server's estimate of the time left, as the progress line shows it.
pub fn eta(sweep: &SweepView) -> String {
    match (sweep.state, sweep.eta_s) {
        (SweepState::Paused, _) => "paused".into(),
        (_, Some(s)) if s.is_finite() && s >= 0.0 => duration(Duration::from_secs_f64(s)),
        _ => "after the first run".into(),
    }
}

/// The progress bar's message: `3 succeeded, 2 running, 1 queued · eta 40s`.
pub fn progress_message(sweep: &SweepView) -> String {
    format!("{} · eta {}", sweep.counts.summary(), eta(sweep))
}

/// A progress log line (when stderr is not a terminal):
/// `sweep 1: 3/6 runs done · 3 succeeded, 2 running, 1 queued · eta 40s`.
pub fn progress_line(sweep: &SweepView) -> String {
    format!(
        "sweep {}: {}/{} runs done · {}",
        sweep.id,
        sweep.counts.finished(),
        sweep.runs,
        progress_message(sweep)
    )
}

/// Printed once the sweep is created.
pub fn created(sweep: &SweepView, base: &str, local_workers: usize) -> String {
    let mut out = format!(
        "sweep {} ({}) created: {} runs in {} cells\n  {}\n",
        sweep.id,
        sweep.name,
        sweep.runs,
        sweep.cells,
        sweep_url(base, sweep.id)
    );
    out += &format!("watch it in a browser: {}\n", page_url(base, sweep.id));
    for w in &sweep.warnings {
        out += &format!("warning: {w}\n");
    }
    if local_workers == 0 {
        out += &format!(
            "no in-process workers (--local-workers 0): the runs wait for \
             `raftsweep-worker --server {base}`\n"
        );
    }
    out
}

/// Printed when the sweep is completed or cancelled: how it ended and where to look.
pub fn finished(sweep: &SweepView, base: &str, took: Duration, run_as: &Invocation) -> String {
    let id = sweep.id;
    let how = match sweep.state {
        SweepState::Cancelled => "was cancelled",
        _ => "completed",
    };
    let mut out = format!(
        "sweep {id} ({}) {how} after {}: {}\n",
        sweep.name,
        duration(took),
        sweep.counts.summary()
    );
    let cli = cli(run_as, base);
    if sweep.counts.failed > 0 {
        out += &format!(
            "{} of {} runs failed; see why with\n  {cli} runs {id} --state failed\n  \
             curl '{}/runs?state=failed'\n",
            sweep.counts.failed,
            sweep.runs,
            sweep_url(base, id)
        );
    }
    out += &format!("the figure: {}\n", page_url(base, id));
    out += &format!("the sweep: {}\n", sweep_url(base, id));
    out += "its CSVs (stats: per cell and output time; results: per run; timeseries: per run \
            and output time):\n";
    let exports = [Download::Stats, Download::Results, Download::Timeseries];
    for what in exports {
        let file = what.file_name();
        let flag = file.trim_end_matches(".csv");
        out += &format!("  {cli} download {id} --what {flag} --out {file}\n");
    }
    out += "or with curl:\n";
    for what in exports {
        let file = what.file_name();
        out += &format!("  curl -o {file} {}/{file}\n", sweep_url(base, id));
    }
    out
}

/// The last line: the server goes on serving.
pub fn serving(base: &str) -> String {
    format!("still serving {base}; stop with Ctrl-C (SIGINT) or SIGTERM\n")
}

/// Printed when the server is stopped before the sweep finished.
pub fn interrupted(id: i64, how: &Invocation) -> String {
    format!(
        "stopped before sweep {id} finished: its unfinished runs stay queued and resume \
         when {} starts again on the same --db\n",
        how.server
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cargo() -> Invocation {
        Invocation::of(Some(std::path::Path::new(
            "/src/raftsweep/target/release/raftsweep-server",
        )))
    }

    #[test]
    fn commands_name_the_programs_as_this_server_was_started() {
        assert_eq!(cargo().cli, "cargo run --release --bin raftsweep --");
        let installed = Invocation::of(Some(std::path::Path::new(
            "/usr/local/bin/raftsweep-server",
        )));
        assert_eq!(installed.cli, "raftsweep");
        assert_eq!(installed.server, "raftsweep-server");
        assert!(interrupted(3, &installed).contains("when raftsweep-server starts again"));
        assert!(
            interrupted(3, &cargo())
                .contains("when cargo run --release --bin raftsweep-server -- starts")
        );
        let v = view(SweepState::Completed, StateCounts::default());
        let text = finished(&v, CLI_DEFAULT_SERVER, Duration::from_secs(1), &installed);
        assert!(
            text.contains("  raftsweep download 7 --what stats --out stats.csv\n"),
            "{text}"
        );
    }
    use raftsweep_api::spec::{Limits, Sweep};
    use raftsweep_api::types::StateCounts;

    fn view(state: SweepState, counts: StateCounts) -> SweepView {
        let spec = serde_json::json!({"name": "quick", "composition": "1:1:15",
            "eta_lo_pa_s_m": [1e-8, 5e-8], "seeds": {"count": 3}});
        let normalized = Sweep::parse(&spec, &Limits::default()).unwrap();
        SweepView {
            id: 7,
            name: "quick".into(),
            state,
            created_at: "2026-01-01T00:00:00Z".into(),
            updated_at: "2026-01-01T00:01:00Z".into(),
            created_by: None,
            spec,
            normalized,
            cells: 2,
            runs: counts.total(),
            counts,
            progress: 0.5,
            eta_s: Some(40.2),
            warnings: vec![],
            calibration: None,
        }
    }

    #[test]
    fn the_progress_line_counts_finished_runs_and_the_states() {
        let v = view(
            SweepState::Active,
            StateCounts {
                queued: 1,
                running: 2,
                succeeded: 3,
                ..Default::default()
            },
        );
        assert_eq!(
            progress_line(&v),
            "sweep 7: 3/6 runs done · 3 succeeded, 2 running, 1 queued · eta 40s"
        );
        let fresh = SweepView {
            eta_s: None,
            ..v.clone()
        };
        assert!(progress_message(&fresh).ends_with("eta after the first run"));
    }

    #[test]
    fn the_final_report_names_the_url_the_cli_commands_and_the_curl_routes() {
        let v = view(
            SweepState::Completed,
            StateCounts {
                succeeded: 6,
                ..Default::default()
            },
        );
        let text = finished(&v, CLI_DEFAULT_SERVER, Duration::from_secs(92), &cargo());
        assert!(
            text.starts_with("sweep 7 (quick) completed after 1m 32s: 6 succeeded\n"),
            "{text}"
        );
        assert!(text.contains("the sweep: http://127.0.0.1:8080/api/v1/sweeps/7\n"));
        assert!(text.contains("the figure: http://127.0.0.1:8080/sweeps/7\n"));
        assert!(text.contains(
            "  cargo run --release --bin raftsweep -- download 7 --what stats --out stats.csv\n"
        ));
        assert!(text.contains(
            "  curl -o timeseries.csv http://127.0.0.1:8080/api/v1/sweeps/7/timeseries.csv\n"
        ));
        assert!(!text.contains("failed"), "{text}");
    }

    #[test]
    fn another_address_gets_a_server_flag_and_failures_are_counted() {
        let v = view(
            SweepState::Completed,
            StateCounts {
                succeeded: 4,
                failed: 2,
                ..Default::default()
            },
        );
        let text = finished(
            &v,
            "http://127.0.0.1:9000",
            Duration::from_secs(5),
            &cargo(),
        );
        assert!(text.contains("2 of 6 runs failed"), "{text}");
        assert!(text.contains(
            "cargo run --release --bin raftsweep -- --server http://127.0.0.1:9000 runs 7 --state failed"
        ));
        assert!(text.contains(
            "-- --server http://127.0.0.1:9000 download 7 --what results --out results.csv"
        ));
    }
}
