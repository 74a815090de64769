//! Cancel, pause, resume and retry reach running runs through heartbeat replies.

use crate::helpers::*;
use raftsweep_api::ClientError;
use raftsweep_api::types::{AttemptOutcome, Command, ReleaseRun, RunState, SweepState};

fn release(lease: &raftsweep_api::types::Lease) -> ReleaseRun {
    ReleaseRun {
        lease_token: lease.lease_token.clone(),
        reason: "told to stop".into(),
    }
}

#[tokio::test]
async fn cancel_stops_pending_runs_now_and_running_runs_at_their_heartbeat() {
    let app = spawn_app().await;
    let sweep = app.create(&spec(2)).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();

    let reply = app.client.sweep_action(sweep.id, "cancel").await.unwrap();
    assert_eq!(reply.runs_changed, 3);
    assert_eq!(reply.sweep.state, SweepState::Cancelled);
    assert_eq!(
        (reply.sweep.counts.cancelled, reply.sweep.counts.running),
        (3, 1)
    );
    assert!(app.claim(worker).await.is_none(), "nothing claimable");

    let hb = app.heartbeat(&lease, 0.2).await.unwrap();
    assert_eq!(hb.command, Command::Cancel);
    let r = app
        .client
        .release(lease.run_id, &release(&lease))
        .await
        .unwrap();
    assert_eq!(r.state, RunState::Cancelled);
    let run = app.client.run(lease.run_id).await.unwrap();
    assert_eq!(run.attempts[0].outcome, AttemptOutcome::Cancelled);
    assert_eq!(run.attempts_used, 0);

    let view = app.client.sweep(sweep.id).await.unwrap();
    assert_eq!(
        (view.state, view.counts.cancelled),
        (SweepState::Cancelled, 4)
    );
    // Cancelling again changes nothing; resuming or retrying a cancelled sweep is 409.
    let again = app.client.sweep_action(sweep.id, "cancel").await.unwrap();
    assert_eq!(again.runs_changed, 0);
    for action in ["resume", "retry", "pause"] {
        let err = app.client.sweep_action(sweep.id, action).await.unwrap_err();
        let ClientError::Problem(p) = err else {
            panic!("{err:?}")
        };
        assert_eq!(
            (p.status, p.kind.as_str()),
            (409, "/problems/conflict"),
            "{action}"
        );
    }
    assert_eq!(
        app.client
            .sweep_action(999, "cancel")
            .await
            .unwrap_err()
            .status(),
        Some(404)
    );
}

#[tokio::test]
async fn pause_holds_the_queue_and_releases_running_runs_until_resume() {
    let app = spawn_app().await;
    let sweep = app.create(&spec(1)).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    app.upload(&lease, counted_samples(&[9, 7])).await.unwrap();

    let reply = app.client.sweep_action(sweep.id, "pause").await.unwrap();
    assert_eq!(
        (reply.sweep.state, reply.runs_changed),
        (SweepState::Paused, 0)
    );
    assert!(
        app.claim(worker).await.is_none(),
        "a paused sweep hands out nothing"
    );
    assert_eq!(
        app.heartbeat(&lease, 0.5).await.unwrap().command,
        Command::Pause
    );
    let r = app
        .client
        .release(lease.run_id, &release(&lease))
        .await
        .unwrap();
    assert_eq!(r.state, RunState::Queued);
    let view = app.client.sweep(sweep.id).await.unwrap();
    assert_eq!((view.counts.queued, view.counts.running), (2, 0));
    // The paused sweep still shows what its released run computed.
    let stats = app.client.stats(sweep.id).await.unwrap();
    let cell = stats
        .cells
        .iter()
        .find(|c| c.points.iter().any(|p| p.n_seeds > 0))
        .expect("the released run's samples in the statistics");
    assert_eq!(cell.points.len(), 2);
    assert_eq!(cell.points[1].metrics["domain_count"].mean, 7.0);

    // A claim waiting on the paused sweep is woken by the resume.
    let client = app.client.clone();
    let waiting = tokio::spawn(async move { client.claim(worker, 10.0).await });
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    let reply = app.client.sweep_action(sweep.id, "resume").await.unwrap();
    assert_eq!(reply.sweep.state, SweepState::Active);
    let again = waiting.await.unwrap().unwrap().expect("a run after resume");
    assert_eq!((again.run_id, again.attempt), (lease.run_id, 2));
    assert_eq!(
        app.heartbeat(&again, 0.1).await.unwrap().command,
        Command::Continue
    );
    let run = app.client.run(lease.run_id).await.unwrap();
    assert_eq!(run.attempts_used, 1, "the released attempt was given back");
}

#[tokio::test]
async fn a_completed_sweep_can_be_retried_but_not_cancelled() {
    let app = spawn_app().await;
    let sweep = app.create(&one_run_spec()).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    app.client
        .fail(
            lease.run_id,
            &raftsweep_api::types::FailRun {
                lease_token: lease.lease_token.clone(),
                class: raftsweep_api::types::FailureClass::InvalidInput,
                error: "bad mesh".into(),
            },
        )
        .await
        .unwrap();
    let view = app.client.sweep(sweep.id).await.unwrap();
    assert_eq!((view.state, view.counts.failed), (SweepState::Completed, 1));
    assert_eq!(view.eta_s, None, "no run succeeded");
    let err = app
        .client
        .sweep_action(sweep.id, "cancel")
        .await
        .unwrap_err();
    assert_eq!(err.status(), Some(409));
    let reply = app.client.sweep_action(sweep.id, "retry").await.unwrap();
    assert_eq!(
        (reply.sweep.state, reply.runs_changed),
        (SweepState::Active, 1)
    );
    assert_eq!(app.claim(worker).await.unwrap().attempt, 2);
}
