//! State rules (service.md, "Runs and workers").
//!
//! Runs: `queued → running → succeeded | failed | cancelled`, `running → retry_wait →
//! running`, `running → queued` on release. Sweeps: `active | paused | cancelled |
//! completed`. Users act on sweeps; workers learn of it through heartbeat replies.

use raftsweep_api::types::{Command, FailureClass, RunState, SweepState};
use std::fmt;

/// What a user can do to a sweep.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SweepAction {
    /// Stop for good: pending runs are cancelled now, running runs at their next
    /// heartbeat.
    Cancel,
    /// Hold: queued runs stay queued but are not handed out; running runs are released.
    Pause,
    /// Undo a pause.
    Resume,
    /// Put failed runs back in the queue with a fresh attempt budget.
    Retry,
    /// New runs for more seeds of every cell.
    AddSeeds,
}

impl SweepAction {
    pub fn as_str(self) -> &'static str {
        match self {
            SweepAction::Cancel => "cancel",
            SweepAction::Pause => "pause",
            SweepAction::Resume => "resume",
            SweepAction::Retry => "retry",
            SweepAction::AddSeeds => "add_seeds",
        }
    }
}

/// An action the sweep's state does not allow (409).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct IllegalTransition {
    pub action: SweepAction,
    pub from: SweepState,
}

impl fmt::Display for IllegalTransition {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "cannot {} a sweep that is {}",
            self.action.as_str(),
            self.from.as_str()
        )
    }
}

/// The sweep state after `action` on a sweep in state `from`.
///
/// Repeating an action (pausing a paused sweep, cancelling a cancelled one, resuming an
/// active one) is allowed and changes nothing. A completed sweep can only be retried
/// (it becomes active again if failed runs were re-queued); a cancelled one nothing.
/// Retry keeps a paused sweep paused: its re-queued runs wait for the resume. Adding
/// seeds follows retry: a completed sweep reopens, a paused one stays paused.
pub fn next_sweep_state(
    action: SweepAction,
    from: SweepState,
) -> Result<SweepState, IllegalTransition> {
    use SweepAction as A;
    use SweepState as S;
    let illegal = Err(IllegalTransition { action, from });
    match (action, from) {
        (A::Cancel, S::Active | S::Paused | S::Cancelled) => Ok(S::Cancelled),
        (A::Cancel, S::Completed) => illegal,
        (A::Pause, S::Active | S::Paused) => Ok(S::Paused),
        (A::Pause, S::Cancelled | S::Completed) => illegal,
        (A::Resume, S::Active | S::Paused) => Ok(S::Active),
        (A::Resume, S::Cancelled | S::Completed) => illegal,
        (A::Retry | A::AddSeeds, S::Active | S::Completed) => Ok(S::Active),
        (A::Retry | A::AddSeeds, S::Paused) => Ok(S::Paused),
        (A::Retry | A::AddSeeds, S::Cancelled) => illegal,
    }
}

/// What a heartbeat reply tells the worker of a run in a sweep in state `sweep`.
pub fn command_for(sweep: SweepState) -> Command {
    match sweep {
        SweepState::Cancelled => Command::Cancel,
        SweepState::Paused => Command::Pause,
        SweepState::Active | SweepState::Completed => Command::Continue,
    }
}

/// The state of a run its worker released (no attempt spent).
pub fn after_release(sweep: SweepState) -> RunState {
    match sweep {
        SweepState::Cancelled => RunState::Cancelled,
        _ => RunState::Queued,
    }
}

/// Why an attempt ended without success.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AttemptFailure {
    /// The worker reported a failure of this class (other than a crash).
    Reported(FailureClass),
    /// The worker's supervisor reported that its process died running the run;
    /// `crashes` attempts of the run have crashed, this one included.
    Crashed { crashes: u32 },
    /// The lease ran out (the reaper found it).
    LeaseExpired,
}

impl AttemptFailure {
    /// Most attempts of one run that may crash: the first crash is retried (the machine
    /// may have been short of memory for a moment), the second fails the run. Retrying
    /// up to `max_attempts` would let one bad run take down that many worker processes.
    pub const MAX_CRASHES: u32 = 2;

    /// Worth another attempt: infrastructure failures, lost leases, a first crash.
    pub fn is_retried(self) -> bool {
        match self {
            AttemptFailure::Reported(c) => c.is_retried(),
            AttemptFailure::Crashed { crashes } => crashes < Self::MAX_CRASHES,
            AttemptFailure::LeaseExpired => true,
        }
    }
}

/// The state of a run after a failed attempt, with `attempts_used` attempts spent
/// (including this one) of `max_attempts`.
///
/// Divergence and invalid input fail the run at once. Retried failures go to
/// `retry_wait` while attempts remain, else fail the run. In a cancelled sweep a
/// retried failure cancels the run instead (it would never be handed out again).
pub fn after_failure(
    failure: AttemptFailure,
    attempts_used: u32,
    max_attempts: u32,
    sweep: SweepState,
) -> RunState {
    if !failure.is_retried() {
        return RunState::Failed;
    }
    if sweep == SweepState::Cancelled {
        return RunState::Cancelled;
    }
    if attempts_used < max_attempts {
        RunState::RetryWait
    } else {
        RunState::Failed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use raftsweep_api::types::FailureClass as F;

    #[test]
    fn a_cancelled_sweep_can_be_neither_resumed_nor_retried() {
        for action in [SweepAction::Resume, SweepAction::Retry, SweepAction::Pause] {
            assert!(next_sweep_state(action, SweepState::Cancelled).is_err());
        }
        assert_eq!(
            next_sweep_state(SweepAction::Cancel, SweepState::Cancelled),
            Ok(SweepState::Cancelled)
        );
    }

    #[test]
    fn pause_and_resume_round_trip_and_repeat_harmlessly() {
        let s = next_sweep_state(SweepAction::Pause, SweepState::Active).unwrap();
        assert_eq!(s, SweepState::Paused);
        assert_eq!(
            next_sweep_state(SweepAction::Pause, s),
            Ok(SweepState::Paused)
        );
        assert_eq!(
            next_sweep_state(SweepAction::Resume, s),
            Ok(SweepState::Active)
        );
        assert!(next_sweep_state(SweepAction::Cancel, SweepState::Completed).is_err());
        assert_eq!(
            next_sweep_state(SweepAction::Retry, SweepState::Completed),
            Ok(SweepState::Active)
        );
    }

    #[test]
    fn heartbeat_commands_follow_the_sweep() {
        assert_eq!(command_for(SweepState::Active), Command::Continue);
        assert_eq!(command_for(SweepState::Paused), Command::Pause);
        assert_eq!(command_for(SweepState::Cancelled), Command::Cancel);
        assert_eq!(after_release(SweepState::Paused), RunState::Queued);
        assert_eq!(after_release(SweepState::Cancelled), RunState::Cancelled);
    }

    #[test]
    fn only_infrastructure_failures_and_lost_leases_are_retried() {
        let a = SweepState::Active;
        let r = AttemptFailure::Reported;
        assert_eq!(after_failure(r(F::Divergence), 1, 3, a), RunState::Failed);
        assert_eq!(after_failure(r(F::InvalidInput), 1, 3, a), RunState::Failed);
        assert_eq!(
            after_failure(r(F::Infrastructure), 1, 3, a),
            RunState::RetryWait
        );
        assert_eq!(
            after_failure(r(F::Infrastructure), 3, 3, a),
            RunState::Failed
        );
        assert_eq!(
            after_failure(AttemptFailure::LeaseExpired, 2, 3, a),
            RunState::RetryWait
        );
        assert_eq!(
            after_failure(AttemptFailure::LeaseExpired, 3, 3, a),
            RunState::Failed
        );
        assert_eq!(
            after_failure(AttemptFailure::LeaseExpired, 1, 3, SweepState::Cancelled),
            RunState::Cancelled
        );
        assert_eq!(
            after_failure(r(F::Divergence), 1, 3, SweepState::Cancelled),
            RunState::Failed
        );
    }

    #[test]
    fn a_crash_is_retried_once_whatever_the_attempts_left() {
        let a = SweepState::Active;
        let crashed = |crashes| AttemptFailure::Crashed { crashes };
        assert_eq!(after_failure(crashed(1), 1, 10, a), RunState::RetryWait);
        assert_eq!(after_failure(crashed(2), 2, 10, a), RunState::Failed);
        // After an expired lease in between, the second crash still ends it.
        assert_eq!(after_failure(crashed(2), 3, 10, a), RunState::Failed);
        assert_eq!(after_failure(crashed(1), 1, 1, a), RunState::Failed);
    }
}
