//! SIGTERM and SIGINT, the two signals that stop a worker, its supervisor and the
//! server, as a stream of stop requests.
//!
//! They are blocked in every thread and taken on one thread with `sigwait`
//! (`raftsweep_solver::signals`, which says why: METIS's own SIGTERM handler), and
//! forwarded here to the async code that stops the process gracefully.

pub use raftsweep_solver::signals::name;
use raftsweep_solver::signals::take_stop_signals;
use tokio::sync::mpsc::{UnboundedReceiver, unbounded_channel};

/// The stop signals of this process, delivered one by one to [`StopSignals::recv`].
pub struct StopSignals {
    rx: UnboundedReceiver<&'static str>,
}

impl StopSignals {
    /// Blocks SIGTERM and SIGINT and starts the thread that waits for them, then builds
    /// the multi-threaded async runtime: the one order that works (every runtime thread
    /// inherits the mask). Call it first in `main`, before any other thread starts
    /// (refused otherwise). The worker and the server start this way.
    pub fn with_runtime() -> Result<(tokio::runtime::Runtime, Self), String> {
        let (tx, rx) = unbounded_channel();
        // Once nobody listens any more, a signal ends the process, as it would without
        // this thread.
        take_stop_signals(move |sig| tx.send(name(sig).unwrap_or("SIGTERM")).is_ok())?;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()
            .map_err(|e| format!("cannot start the async runtime: {e}"))?;
        Ok((runtime, Self { rx }))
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
