//! What a failed call or a failed run means for the worker.
//!
//! Two questions, kept apart: how to react to a failed HTTP call ([`classify`]: retry,
//! abandon the run, or give up on the call), and which failure class a solver error is
//! reported under ([`failure_class`]: only infrastructure failures are retried by the
//! server).

use raftsweep_api::ClientError;
use raftsweep_api::types::FailureClass;
use raftsweep_solver::run::RunError;

/// How the worker reacts to a failed call about a leased run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CallError {
    /// 409: the lease token is stale; another worker owns the run now. Stop at once and
    /// write nothing more about it.
    StaleLease,
    /// No answer, a 5xx or a 429: retry with backoff (uploads are idempotent).
    Transient,
    /// Anything else (a 4xx other than 409, an undecodable reply): retrying will not help.
    Fatal,
}

/// Sorts a client error into [`CallError`].
pub fn classify(e: &ClientError) -> CallError {
    if e.is_stale_lease() {
        CallError::StaleLease
    } else if e.is_transient() {
        CallError::Transient
    } else {
        CallError::Fatal
    }
}

/// The failure class a solver error is reported under, or `None` for a cancellation
/// (which is a release, not a failure).
///
/// - divergence (Δt below its minimum, non-finite values): `Divergence`, not retried;
/// - a configuration or initial condition the solver refuses: `InvalidInput`, not retried;
/// - an attempt past its `max_wall_s`: `WallLimit`, not retried;
/// - an output error (the sample channel closed, a thread pool that would not start):
///   `Infrastructure`, retried.
pub fn failure_class(e: &RunError) -> Option<FailureClass> {
    match e {
        RunError::Diverged { .. } => Some(FailureClass::Divergence),
        RunError::Config(_) | RunError::InitialCondition(_) => Some(FailureClass::InvalidInput),
        RunError::WallLimit { .. } => Some(FailureClass::WallLimit),
        RunError::Output(_) | RunError::Checkpoint(_) => Some(FailureClass::Infrastructure),
        RunError::Cancelled { .. } => None,
    }
}

/// The class and a readable message of a solver task that did not return: a panic is
/// [`FailureClass::Panic`] (deterministic, not retried), anything else (the task was
/// aborted) `Infrastructure`.
pub fn join_failure(e: tokio::task::JoinError) -> (FailureClass, String) {
    let class = if e.is_panic() {
        FailureClass::Panic
    } else {
        FailureClass::Infrastructure
    };
    (class, join_error_message(e))
}

/// A readable message for a solver task that did not return (a panic, usually).
fn join_error_message(e: tokio::task::JoinError) -> String {
    if e.is_panic() {
        let payload = e.into_panic();
        let text = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "non-string panic payload".to_string());
        format!("solver panicked: {text}")
    } else {
        format!("solver task did not finish: {e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use raftsweep_api::Problem;
    use raftsweep_solver::config::FieldError;

    fn problem(status: u16) -> ClientError {
        ClientError::Problem(Problem {
            kind: "/problems/test".into(),
            title: "test".into(),
            status,
            detail: None,
            errors: vec![],
        })
    }

    #[tokio::test]
    async fn a_solver_panic_is_a_failure_of_the_run_not_of_the_machine() {
        let join = tokio::task::spawn_blocking(|| panic!("index out of bounds"))
            .await
            .expect_err("the task panicked");
        let (class, message) = join_failure(join);
        assert_eq!(class, FailureClass::Panic);
        assert!(!class.is_retried());
        assert_eq!(message, "solver panicked: index out of bounds");
    }

    #[test]
    fn a_409_means_the_lease_is_lost() {
        assert_eq!(classify(&problem(409)), CallError::StaleLease);
        let plain = ClientError::Status {
            status: 409,
            body: "conflict".into(),
        };
        assert_eq!(classify(&plain), CallError::StaleLease);
    }

    #[test]
    fn server_errors_and_429_are_retried() {
        for status in [500, 502, 503, 429] {
            assert_eq!(classify(&problem(status)), CallError::Transient, "{status}");
        }
        let plain = ClientError::Status {
            status: 503,
            body: String::new(),
        };
        assert_eq!(classify(&plain), CallError::Transient);
    }

    #[test]
    fn other_client_errors_are_not_retried() {
        for status in [400, 404, 422] {
            assert_eq!(classify(&problem(status)), CallError::Fatal, "{status}");
        }
        assert_eq!(classify(&ClientError::Url("nope".into())), CallError::Fatal);
    }

    #[tokio::test]
    async fn a_refused_connection_is_transient() {
        // Bind and drop a listener: the port is then (almost surely) closed.
        let port = {
            let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
            l.local_addr().unwrap().port()
        };
        let client = raftsweep_api::Client::new(&format!("http://127.0.0.1:{port}")).unwrap();
        let err = client.health().await.unwrap_err();
        assert_eq!(classify(&err), CallError::Transient, "{err:?}");
    }

    #[test]
    fn divergence_and_bad_input_are_not_retried_but_output_errors_are() {
        let diverged = RunError::Diverged {
            t_s: 1.0,
            reason: "NaN".into(),
        };
        assert_eq!(failure_class(&diverged), Some(FailureClass::Divergence));
        let config = RunError::Config(vec![FieldError {
            field: "level".into(),
            reason: "must be in 1..=7, got 12".into(),
        }]);
        assert_eq!(failure_class(&config), Some(FailureClass::InvalidInput));
        let output = RunError::Output(anyhow::anyhow!("disk full"));
        assert_eq!(failure_class(&output), Some(FailureClass::Infrastructure));
        assert_eq!(failure_class(&RunError::Cancelled { t_s: 2.0 }), None);
    }

    #[tokio::test]
    async fn a_panic_in_the_solver_task_is_reported_with_its_message() {
        let err = tokio::task::spawn_blocking(|| -> () { panic!("index out of bounds") })
            .await
            .unwrap_err();
        assert_eq!(
            join_error_message(err),
            "solver panicked: index out of bounds"
        );
    }
}
