//! SIGTERM and SIGINT, the two signals that stop a worker (and its supervisor).

use tokio::signal::unix::{Signal, SignalKind, signal};

/// Listeners for SIGTERM and SIGINT; installing them replaces the default action
/// (exit), so the process decides what a stop means.
pub struct StopSignals {
    term: Signal,
    int: Signal,
}

impl StopSignals {
    /// Installs both listeners, or says which could not be.
    pub fn install() -> Result<Self, String> {
        match (
            signal(SignalKind::terminate()),
            signal(SignalKind::interrupt()),
        ) {
            (Ok(term), Ok(int)) => Ok(Self { term, int }),
            (Err(e), _) | (_, Err(e)) => Err(format!("cannot install signal handlers: {e}")),
        }
    }

    /// Waits for the next of the two; its name.
    pub async fn recv(&mut self) -> &'static str {
        tokio::select! {
            _ = self.term.recv() => "SIGTERM",
            _ = self.int.recv() => "SIGINT",
        }
    }
}
