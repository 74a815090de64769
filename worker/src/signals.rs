//! SIGTERM and SIGINT, the two signals that stop a worker, its supervisor and the
//! server.
//!
//! They are blocked in every thread of the process and taken by one thread with
//! `sigwait(2)`, so no signal handler ever runs for them. METIS (`solver::ordering`)
//! installs a SIGTERM handler of its own for the length of each call, and a SIGTERM
//! delivered to that handler jumps through another call's stale buffer: the process
//! segfaults instead of releasing its runs (seen when Slurm signals a job step while a
//! run is setting up its orderings). A blocked signal reaches no handler, whoever
//! installed it. Rejected: a handler (tokio's or signal-hook's), which METIS displaces
//! while it runs, and restoring it after each call, which leaves the call itself open.

use tokio::sync::mpsc::{UnboundedReceiver, unbounded_channel};

/// The stop signals of this process, delivered one by one to [`StopSignals::recv`].
pub struct StopSignals {
    rx: UnboundedReceiver<&'static str>,
}

impl StopSignals {
    /// Blocks SIGTERM and SIGINT and starts the thread that waits for them.
    ///
    /// Call it first in `main`, before the async runtime or any other thread starts: a
    /// thread inherits the mask of the thread that creates it, and one thread created
    /// before would still take the signals with their default action (or METIS's
    /// handler). Refused if the process already has other threads. Child processes
    /// start with an empty mask (the standard library resets it when it spawns).
    pub fn install() -> Result<Self, String> {
        if let Some(n) = thread_count()
            && n > 1
        {
            return Err(format!(
                "cannot take over SIGTERM and SIGINT: {n} threads are running already"
            ));
        }
        let set = stop_set();
        // SAFETY: `set` is an initialized signal set; a null old-set pointer is allowed.
        let rc = unsafe { libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut()) };
        if rc != 0 {
            return Err(format!(
                "cannot block SIGTERM and SIGINT: {}",
                std::io::Error::from_raw_os_error(rc)
            ));
        }
        // A signal that comes before the thread waits stays pending until it does.
        let (tx, rx) = unbounded_channel();
        std::thread::Builder::new()
            .name("stop-signals".into())
            .spawn(move || {
                loop {
                    let mut sig: libc::c_int = 0;
                    // SAFETY: `set` holds the blocked signals; `sig` is a valid out-parameter.
                    if unsafe { libc::sigwait(&set, &mut sig) } != 0 {
                        continue;
                    }
                    if tx.send(name(sig).unwrap_or("SIGTERM")).is_err() {
                        // Nobody listens any more: the signal ends the process, as it
                        // would without this thread.
                        std::process::exit(128 + sig);
                    }
                }
            })
            .map_err(|e| format!("cannot start the signal thread: {e}"))?;
        Ok(Self { rx })
    }

    /// Blocks the stop signals, then builds the multi-threaded async runtime: the one
    /// order that works (every runtime thread inherits the mask). The worker and the
    /// server start this way.
    pub fn with_runtime() -> Result<(tokio::runtime::Runtime, Self), String> {
        let signals = Self::install()?;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()
            .map_err(|e| format!("cannot start the async runtime: {e}"))?;
        Ok((runtime, signals))
    }

    /// Waits for the next stop signal; its name.
    pub async fn recv(&mut self) -> &'static str {
        match self.rx.recv().await {
            Some(name) => name,
            // The signal thread is gone: no signal will come.
            None => std::future::pending().await,
        }
    }
}

/// SIGTERM and SIGINT as a signal set.
fn stop_set() -> libc::sigset_t {
    // SAFETY: sigemptyset initializes the set before sigaddset reads it.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGTERM);
        libc::sigaddset(&mut set, libc::SIGINT);
        set
    }
}

/// The name of a signal that stops or kills a worker, if it is one of those.
pub fn name(sig: libc::c_int) -> Option<&'static str> {
    Some(match sig {
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGILL => "SIGILL",
        libc::SIGTRAP => "SIGTRAP",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGKILL => "SIGKILL",
        libc::SIGSEGV => "SIGSEGV",
        _ => return None,
    })
}

/// The process's thread count, where the system says (Linux: `/proc/self/task`).
fn thread_count() -> Option<usize> {
    std::fs::read_dir("/proc/self/task").ok().map(|d| d.count())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taking_over_the_signals_is_refused_once_other_threads_run() {
        // The test harness runs this test on a thread of its own.
        let _other = std::thread::spawn(|| std::thread::sleep(std::time::Duration::from_secs(2)));
        match StopSignals::install() {
            Err(e) => assert!(e.contains("threads are running already"), "{e}"),
            Ok(_) => panic!("installed with other threads running"),
        }
    }
}
