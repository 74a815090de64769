//! SIGTERM and SIGINT kept away from METIS, for every process that runs the solver.
//!
//! METIS (`ordering`) installs a SIGTERM handler of its own for the length of each call,
//! and a SIGTERM taken by that handler jumps through a stale buffer: the process
//! segfaults, or the call fails and the run with it. [`take_stop_signals`] blocks both
//! signals in every thread and takes them on one thread with `sigwait(2)`, so no handler,
//! whoever installed it, ever runs for them. The worker and the server turn them into a
//! graceful stop; `raftsweep-sim` ends by their default action, as it would without
//! METIS. Rejected: a handler (tokio's or signal-hook's), which METIS displaces while it
//! runs, and restoring it after each call, which leaves the call itself open.

/// The name of the thread that waits for the stop signals (as `ps` and `/proc` show it).
pub const SIGNAL_THREAD: &str = "stop-signals";

/// Blocks SIGTERM and SIGINT and starts the thread that waits for them; each one is
/// passed to `on_signal`, and ends the process by its default action when `on_signal`
/// returns `false`.
///
/// Call it first in `main`, before any other thread starts (an async runtime, the rayon
/// pool): a thread inherits the mask of the thread that creates it, and one created
/// before would still take the signals with their default action, or METIS's handler.
/// Refused if the process already has other threads. Child processes start with an empty
/// mask (the standard library resets it when it spawns).
pub fn take_stop_signals(
    mut on_signal: impl FnMut(libc::c_int) -> bool + Send + 'static,
) -> Result<(), String> {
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
    std::thread::Builder::new()
        .name(SIGNAL_THREAD.into())
        .spawn(move || {
            loop {
                let mut sig: libc::c_int = 0;
                // SAFETY: `set` holds the blocked signals; `sig` is a valid out-parameter.
                if unsafe { libc::sigwait(&set, &mut sig) } != 0 {
                    continue;
                }
                if !on_signal(sig) {
                    die_of(sig);
                }
            }
        })
        .map(drop)
        .map_err(|e| format!("cannot start the signal thread: {e}"))
}

/// Ends the process by `sig`'s default action, as if the signal had never been blocked:
/// the parent sees "killed by signal", not an exit code. Called on the signal thread,
/// which unblocks `sig` for itself only; the disposition is reset first because METIS may
/// have swapped it in for a call that is running now.
fn die_of(sig: libc::c_int) -> ! {
    // SAFETY: SIG_DFL is a valid disposition; the set is initialized before use;
    // raising a signal on the calling thread is always allowed.
    unsafe {
        libc::signal(sig, libc::SIG_DFL);
        let mut one: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut one);
        libc::sigaddset(&mut one, sig);
        libc::pthread_sigmask(libc::SIG_UNBLOCK, &one, std::ptr::null_mut());
        libc::raise(sig);
    }
    // Only if the default action does not end the process (it does for both signals).
    std::process::exit(128 + sig)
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

/// The name of a signal that stops or kills a process running the solver, if it is one
/// of those.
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
        match take_stop_signals(|_| true) {
            Err(e) => assert!(e.contains("threads are running already"), "{e}"),
            Ok(()) => panic!("installed with other threads running"),
        }
    }
}
