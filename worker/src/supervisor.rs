//! The worker's supervisor: `raftsweep-worker` starts itself again as a child process
//! that does the work, and watches it, so that a run which takes its process down
//! (an abort on a failed allocation, a segfault, the kernel's out-of-memory kill) is
//! reported as `crashed` at once and retried once, instead of looking like a worker
//! killed by an operator (a lease expiry, retried up to `max_attempts`).
//!
//! The two processes talk over the child's standard streams:
//! - the child writes a line of JSON to its stdout for every lease it takes and every
//!   lease it is done with ([`Journal`]); the supervisor keeps the set of held leases;
//! - the supervisor writes `stop` (first SIGTERM/SIGINT: checkpoint, release, exit 0)
//!   or `exit` (second: exit at once) to the child's stdin. When the supervisor is gone
//!   (killed with SIGKILL) the child reads end-of-file and exits at once too, so that
//!   killing the worker's process still kills the worker.
//!
//! When the child ends holding leases, the supervisor gives them back, fenced by their
//! lease tokens: unasked, with `POST /runs/{id}/fail` (class `crashed`); after a stop
//! was asked for (a second signal, a kill while releasing), with `release`, so that
//! stopping a worker never spends an attempt ([`GiveBack`]). A child that died of a
//! signal unasked is started again after a pause (1 s doubling to 60 s); any exit with
//! a code ends the supervisor with that code. Alternative rejected: a crash marker written from a
//! signal handler and reported on the next start — it cannot see an out-of-memory kill,
//! and its report comes after the lease has expired.

use crate::backoff::Backoff;
use crate::signals::StopSignals;
use raftsweep_api::Client;
use raftsweep_api::types::{FailRun, FailureClass, ReleaseRun};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::ffi::OsString;
use std::io::Write;
use std::os::unix::process::ExitStatusExt;
use std::process::{ExitCode, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::process::{Child, ChildStdin, Command};
use tokio_util::sync::CancellationToken;
use tracing::{error, info, warn};

/// Set in the child's environment: this process is the supervised worker.
pub const SUPERVISED_ENV: &str = "RAFTSWEEP_WORKER_SUPERVISED";

/// A child that lived this long before crashing starts again after the shortest pause.
const STABLE_AFTER: Duration = Duration::from_secs(600);

/// Whether this process is a supervised child.
pub fn is_supervised() -> bool {
    std::env::var_os(SUPERVISED_ENV).is_some_and(|v| v == "1")
}

/// One line of the child's journal.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JournalLine {
    /// The child holds the lease `lease_token` on attempt `attempt` of run `run_id`.
    Held {
        run_id: i64,
        attempt: u32,
        lease_token: String,
    },
    /// The child is done with run `run_id` (reported, released or lost).
    Ended { run_id: i64 },
}

/// The child's side of the journal: lines on stdout, written only in a supervised
/// child (the server's in-process workers and unsupervised workers write nothing).
pub struct Journal;

static JOURNAL_ON: AtomicBool = AtomicBool::new(false);

impl Journal {
    /// Turns the journal on (the supervised child's `main`).
    pub fn enable() {
        JOURNAL_ON.store(true, Ordering::SeqCst);
    }

    /// Records a lease taken.
    pub fn held(run_id: i64, attempt: u32, lease_token: &str) {
        Self::write(&JournalLine::Held {
            run_id,
            attempt,
            lease_token: lease_token.to_string(),
        });
    }

    /// Records a lease done with.
    pub fn ended(run_id: i64) {
        Self::write(&JournalLine::Ended { run_id });
    }

    fn write(line: &JournalLine) {
        if !JOURNAL_ON.load(Ordering::SeqCst) {
            return;
        }
        // One short line per write: a pipe write under PIPE_BUF is atomic, so lines
        // from two slots do not interleave.
        if let Ok(mut text) = serde_json::to_string(line) {
            text.push('\n');
            let mut out = std::io::stdout().lock();
            if let Err(e) = out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
                warn!(error = %e, "cannot write to the supervisor");
            }
        }
    }
}

/// The child's side of the control channel: `stop` cancels `shutdown` (as SIGTERM
/// does), `exit` or end-of-file (the supervisor is gone) exits the process at once,
/// without releasing anything.
pub async fn follow_supervisor(shutdown: CancellationToken) {
    let mut lines = BufReader::new(tokio::io::stdin()).lines();
    loop {
        match lines.next_line().await {
            Ok(Some(line)) if line.trim() == "stop" => {
                info!("the supervisor asks to stop: releasing running runs");
                shutdown.cancel();
            }
            Ok(Some(line)) if line.trim() == "exit" => {
                warn!("the supervisor asks to exit at once: exiting without releasing");
                std::process::exit(130);
            }
            Ok(Some(_)) => {}
            Ok(None) | Err(_) => {
                warn!("the supervisor is gone: exiting without releasing");
                std::process::exit(137);
            }
        }
    }
}

/// What ended a child.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChildEnd {
    /// It exited with this code: the supervisor exits with it.
    Code(i32),
    /// It died of a signal the supervisor did not send on purpose: a crash.
    Crash(i32),
    /// It died of a signal after the supervisor had asked it to stop.
    Stopped(i32),
}

/// How a child's exit status reads, given whether a stop had been asked for.
pub fn child_end(status: ExitStatus, stopping: bool) -> ChildEnd {
    match (status.code(), status.signal()) {
        (Some(code), _) => ChildEnd::Code(code),
        (None, Some(sig)) if stopping => ChildEnd::Stopped(sig),
        (None, Some(sig)) => ChildEnd::Crash(sig),
        (None, None) => ChildEnd::Code(1),
    }
}

/// A signal's name for messages; SIGKILL with its most likely sender.
pub fn signal_name(sig: i32) -> String {
    match crate::signals::name(sig) {
        Some("SIGKILL") => {
            "SIGKILL (the kernel's out-of-memory killer sends it when memory runs out)".into()
        }
        Some(name) => name.into(),
        None => format!("signal {sig}"),
    }
}

/// Runs the worker as a supervised child with `args` (the supervisor's own
/// arguments) and `name` (the worker name, kept across restarts), until it exits with
/// a code or is stopped by a signal; `client` reports crashes.
pub async fn supervise(
    args: Vec<OsString>,
    name: String,
    client: Client,
    mut signals: StopSignals,
) -> ExitCode {
    let exe = match std::env::current_exe() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: cannot find the worker's own executable to supervise it: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut restart = Backoff::new(Duration::from_secs(1), Duration::from_secs(60));
    let mut signals_seen = 0u32;
    loop {
        let mut child = match Command::new(&exe)
            .args(&args)
            .env(SUPERVISED_ENV, "1")
            .env("RAFTSWEEP_WORKER_NAME", &name)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .kill_on_drop(false)
            .spawn()
        {
            Ok(c) => c,
            Err(e) => {
                eprintln!("error: cannot start the worker process: {e}");
                return ExitCode::FAILURE;
            }
        };
        let started = Instant::now();
        let (end, held) = watch(&mut child, &mut signals_seen, &mut signals).await;
        if !held.is_empty() {
            let how = GiveBack::after(end, signals_seen > 0);
            match &how {
                GiveBack::Crashed(what) => error!(
                    runs = held.len(),
                    "the worker process {what}; reporting its runs as crashed"
                ),
                GiveBack::Released(what) => warn!(
                    runs = held.len(),
                    "the worker process {what} before it released its runs; releasing them"
                ),
            }
            tokio::select! {
                () = give_back_all(&client, &held, &how) => {}
                name = signals.recv() => {
                    warn!(signal = name, "not waiting for the server: the leases will expire");
                }
            }
        }
        match end {
            ChildEnd::Code(code) => return ExitCode::from(u8::try_from(code).unwrap_or(1)),
            ChildEnd::Stopped(sig) => {
                return ExitCode::from(u8::try_from(128 + sig).unwrap_or(1));
            }
            ChildEnd::Crash(_) => {
                if started.elapsed() >= STABLE_AFTER {
                    restart.reset();
                }
                let pause = restart.next_delay();
                info!(?pause, "starting the worker process again");
                // A stop between children has nothing to release: a clean exit.
                tokio::select! {
                    () = tokio::time::sleep(pause) => {}
                    _ = signals.recv() => return ExitCode::SUCCESS,
                }
            }
        }
    }
}

/// Waits for `child` to end, forwarding SIGTERM/SIGINT as `stop` then `exit` and
/// reading its journal; how it ended and the leases it held then.
async fn watch(
    child: &mut Child,
    signals_seen: &mut u32,
    signals: &mut StopSignals,
) -> (ChildEnd, HashMap<i64, (u32, String)>) {
    let mut held: HashMap<i64, (u32, String)> = HashMap::new();
    let mut stdin: Option<ChildStdin> = child.stdin.take();
    let mut journal = child.stdout.take().map(|out| BufReader::new(out).lines());
    loop {
        tokio::select! {
            status = child.wait() => {
                // Lines written just before the end are still in the pipe.
                if let Some(lines) = journal.as_mut() {
                    while let Ok(Some(line)) = lines.next_line().await {
                        apply(&mut held, &line);
                    }
                }
                let end = match status {
                    Ok(s) => child_end(s, *signals_seen > 0),
                    Err(e) => {
                        error!(error = %e, "cannot wait for the worker process");
                        ChildEnd::Code(1)
                    }
                };
                return (end, held);
            }
            line = next_line(&mut journal) => match line {
                Some(line) => apply(&mut held, &line),
                None => journal = None,
            },
            name = signals.recv() => forward(&mut stdin, signals_seen, name).await,
        }
    }
}

/// The journal's next line; pending forever once it is closed.
async fn next_line(
    journal: &mut Option<tokio::io::Lines<BufReader<tokio::process::ChildStdout>>>,
) -> Option<String> {
    match journal {
        Some(lines) => lines.next_line().await.ok().flatten(),
        None => std::future::pending().await,
    }
}

/// Applies one journal line to the held leases (anything else the child printed is
/// passed on to the supervisor's stdout).
fn apply(held: &mut HashMap<i64, (u32, String)>, line: &str) {
    match serde_json::from_str::<JournalLine>(line) {
        Ok(JournalLine::Held {
            run_id,
            attempt,
            lease_token,
        }) => {
            held.insert(run_id, (attempt, lease_token));
        }
        Ok(JournalLine::Ended { run_id }) => {
            held.remove(&run_id);
        }
        Err(_) => println!("{line}"),
    }
}

/// Tells the child to stop (first signal) or to exit at once (later ones).
async fn forward(stdin: &mut Option<ChildStdin>, signals_seen: &mut u32, name: &str) {
    *signals_seen += 1;
    let word = if *signals_seen == 1 {
        "stop\n"
    } else {
        "exit\n"
    };
    info!(
        signal = name,
        "passing on to the worker process: {}",
        word.trim()
    );
    if let Some(pipe) = stdin.as_mut()
        && let Err(e) = pipe.write_all(word.as_bytes()).await
    {
        warn!(error = %e, "cannot reach the worker process");
    }
}

/// What the supervisor does with the leases a child held when it ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum GiveBack {
    /// The process died unasked: report each attempt as `crashed` (retried once).
    Crashed(String),
    /// The process ended after a stop was asked for, before it released its runs
    /// (a second signal, a kill during the release): release them (no attempt
    /// spent; they resume from their last checkpoint).
    Released(String),
}

impl GiveBack {
    /// The treatment of the leases left by a child that ended as `end` (a death by a
    /// signal says itself whether a stop had been asked for; an exit with a code is
    /// read with `stopping`). Alternative rejected: leaving a stopping child's leases
    /// to expire, which spends an attempt on a run that did nothing wrong.
    pub fn after(end: ChildEnd, stopping: bool) -> Self {
        let died = |sig| format!("died of {}", signal_name(sig));
        match end {
            ChildEnd::Crash(sig) => GiveBack::Crashed(died(sig)),
            ChildEnd::Stopped(sig) => GiveBack::Released(died(sig)),
            ChildEnd::Code(code) if stopping => {
                GiveBack::Released(format!("exited with code {code}"))
            }
            ChildEnd::Code(code) => GiveBack::Crashed(format!("exited with code {code}")),
        }
    }
}

/// Gives back every lease in `held` as `how` says.
async fn give_back_all(client: &Client, held: &HashMap<i64, (u32, String)>, how: &GiveBack) {
    for (run_id, (attempt, token)) in held {
        give_back(client, *run_id, *attempt, token, how).await;
    }
}

/// Reports attempt `attempt` of run `run_id` as crashed, or releases it, retrying a
/// server that does not answer for up to a minute (after that its lease expires and
/// the reaper retries it as a lost lease).
async fn give_back(client: &Client, run_id: i64, attempt: u32, token: &str, how: &GiveBack) {
    let mut backoff = Backoff::standard();
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let reply = match how {
            GiveBack::Crashed(what) => {
                let req = FailRun {
                    lease_token: token.to_string(),
                    class: FailureClass::Crashed,
                    error: format!("the worker process {what} while running attempt {attempt}"),
                };
                client.fail(run_id, &req).await
            }
            GiveBack::Released(what) => {
                let req = ReleaseRun {
                    lease_token: token.to_string(),
                    reason: format!("worker stopping; its process {what}"),
                };
                client.release(run_id, &req).await
            }
        };
        match reply {
            Ok(reply) => {
                info!(run_id, attempt, state = ?reply.state, "given back");
                return;
            }
            Err(e) if e.is_transient() && Instant::now() < deadline => {
                tokio::time::sleep(backoff.next_delay()).await;
            }
            Err(e) => {
                warn!(run_id, attempt, error = %e, "cannot give the run back; the lease will expire");
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_journal_keeps_the_leases_held_and_passes_other_lines_on() {
        let mut held = HashMap::new();
        let line = |l: &JournalLine| serde_json::to_string(l).unwrap();
        apply(
            &mut held,
            &line(&JournalLine::Held {
                run_id: 3,
                attempt: 2,
                lease_token: "t3".into(),
            }),
        );
        apply(
            &mut held,
            &line(&JournalLine::Held {
                run_id: 4,
                attempt: 1,
                lease_token: "t4".into(),
            }),
        );
        apply(&mut held, &line(&JournalLine::Ended { run_id: 3 }));
        apply(&mut held, "not a journal line");
        assert_eq!(held.len(), 1);
        assert_eq!(held[&4], (1, "t4".to_string()));
    }

    #[test]
    fn a_signal_is_a_crash_unless_a_stop_was_asked_for() {
        let by_signal = |sig| ExitStatus::from_raw(sig);
        let with_code = |code| ExitStatus::from_raw(code << 8);
        assert_eq!(child_end(by_signal(6), false), ChildEnd::Crash(6));
        assert_eq!(child_end(by_signal(9), false), ChildEnd::Crash(9));
        assert_eq!(child_end(by_signal(9), true), ChildEnd::Stopped(9));
        assert_eq!(child_end(with_code(0), false), ChildEnd::Code(0));
        assert_eq!(child_end(with_code(130), true), ChildEnd::Code(130));
        assert!(signal_name(6).starts_with("SIGABRT"));
    }

    #[test]
    fn leases_left_by_a_stopping_child_are_released_and_by_any_other_reported_crashed() {
        let released = |w: &str| GiveBack::Released(w.into());
        let crashed = |w: &str| GiveBack::Crashed(w.into());
        for (end, stopping, expected) in [
            (ChildEnd::Stopped(11), true, released("died of SIGSEGV")),
            (ChildEnd::Code(130), true, released("exited with code 130")),
            (ChildEnd::Crash(6), false, crashed("died of SIGABRT")),
            (ChildEnd::Code(101), false, crashed("exited with code 101")),
        ] {
            assert_eq!(GiveBack::after(end, stopping), expected, "{end:?}");
        }
    }
}
