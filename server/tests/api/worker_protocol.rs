//! Register, claim, heartbeat, samples, complete, fail, release, and fencing.

use crate::helpers::*;
use raftsweep_api::ClientError;
use raftsweep_api::types::{
    AttemptOutcome, Command, CompleteRun, FailRun, FailureClass, Heartbeat, Progress, ReleaseRun,
    RunState, SweepState,
};
use serde_json::json;
use std::time::{Duration, Instant};

fn complete_req(lease: &raftsweep_api::types::Lease, outputs: u32) -> CompleteRun {
    CompleteRun {
        lease_token: lease.lease_token.clone(),
        outputs,
        summary: json!({"solver_version": "test", "steps": 30}),
    }
}

#[tokio::test]
async fn a_run_is_claimed_heartbeated_filled_with_samples_and_completed() {
    let app = spawn_app_with(|c| {
        c.lease_ttl_s = 12.0;
        c.heartbeat_every_s = 4.0;
        c.max_poll_s = 3.0;
    })
    .await;
    let reg = app
        .client
        .register(&raftsweep_api::types::RegisterWorker {
            name: "w1".into(),
            host: "h".into(),
            concurrency: 2,
            version: "0".into(),
        })
        .await
        .unwrap();
    assert_eq!(
        (reg.lease_ttl_s, reg.heartbeat_every_s, reg.max_poll_s),
        (12.0, 4.0, 3.0)
    );
    let sweep = app.create(&one_run_spec()).await;
    let lease = app.claim(reg.worker_id).await.expect("a run to claim");
    assert_eq!((lease.sweep_id, lease.attempt), (sweep.id, 1));
    assert_eq!(lease.lease_token.len(), 32);
    assert_eq!((lease.config.seed, lease.config.level), (7, 2));
    assert!(app.claim(reg.worker_id).await.is_none(), "only one run");

    let reply = app.heartbeat(&lease, 0.5).await.unwrap();
    assert_eq!(
        (reply.command, reply.lease_ttl_s),
        (Command::Continue, 12.0)
    );
    let view = app.client.sweep(sweep.id).await.unwrap();
    assert_eq!(view.counts.running, 1);
    // One run of one: its log-scaled time fraction at t = 0.5 s.
    let expected = 1.5f64.ln() / (1.0 + lease.config.t_final_s).ln();
    assert!(
        (view.progress - expected).abs() < 1e-12,
        "{}",
        view.progress
    );

    let samples = three_samples([3.0, 2.0, 1.0]);
    let first = app.upload(&lease, samples[..2].to_vec()).await.unwrap();
    assert_eq!((first.inserted, first.duplicates), (2, 0));
    let ts = app.client.timeseries(lease.run_id).await.unwrap();
    assert_eq!(
        (ts.state, ts.attempt, ts.samples.len()),
        (RunState::Running, Some(1), 2)
    );

    // Completing before every sample is stored is refused, naming `outputs`.
    let err = app
        .client
        .complete(lease.run_id, &complete_req(&lease, 3))
        .await
        .unwrap_err();
    let ClientError::Problem(p) = err else {
        panic!("{err:?}")
    };
    assert_eq!((p.status, p.errors[0].field.as_str()), (422, "/outputs"));

    // A retried upload counts its duplicates.
    let second = app.upload(&lease, samples.clone()).await.unwrap();
    assert_eq!((second.inserted, second.duplicates), (1, 2));
    let reply = app
        .client
        .complete(lease.run_id, &complete_req(&lease, 3))
        .await
        .unwrap();
    assert_eq!(reply.state, RunState::Succeeded);

    let run = app.client.run(lease.run_id).await.unwrap();
    assert_eq!(run.state, RunState::Succeeded);
    assert_eq!(
        (run.attempts_used, run.samples, run.current_attempt),
        (1, 3, Some(1))
    );
    assert_eq!(run.attempts.len(), 1);
    assert_eq!(run.attempts[0].outcome, AttemptOutcome::Succeeded);
    assert_eq!(run.attempts[0].worker_name, "w1");
    assert_eq!(run.attempts[0].samples, 3);
    assert_eq!(run.provenance.unwrap()["steps"], 30);
    assert!(run.finished_at.is_some());
    assert_eq!(run.progress.t_s, 1.0);
    assert!(
        (run.progress.wall_s - 0.3).abs() < 1e-12,
        "last sample's wall time"
    );

    let view = app.client.sweep(sweep.id).await.unwrap();
    assert_eq!(view.state, SweepState::Completed);
    assert_eq!((view.counts.succeeded, view.progress), (1, 1.0));
    assert_eq!(view.eta_s, Some(0.0));
}

#[tokio::test]
async fn a_stale_lease_token_gets_409_and_changes_nothing() {
    let app = spawn_app().await;
    app.create(&one_run_spec()).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    app.upload(&lease, three_samples([1.0, 1.0, 1.0])[..1].to_vec())
        .await
        .unwrap();
    let before = app.client.run(lease.run_id).await.unwrap();

    let mut stale = lease.clone();
    stale.lease_token = "0".repeat(32);
    let token = stale.lease_token.clone();
    let id = lease.run_id;
    let c = &app.client;
    let errors = vec![
        app.heartbeat(&stale, 0.9).await.unwrap_err(),
        app.upload(&stale, three_samples([9.0; 3]))
            .await
            .unwrap_err(),
        c.complete(id, &complete_req(&stale, 1)).await.unwrap_err(),
        c.fail(
            id,
            &FailRun {
                lease_token: token.clone(),
                class: FailureClass::Divergence,
                error: "x".into(),
            },
        )
        .await
        .unwrap_err(),
        c.release(
            id,
            &ReleaseRun {
                lease_token: token.clone(),
                reason: "x".into(),
            },
        )
        .await
        .unwrap_err(),
    ];
    for e in errors {
        let ClientError::Problem(p) = e else {
            panic!("{e:?}")
        };
        assert_eq!((p.status, p.kind.as_str()), (409, "/problems/stale-lease"));
        assert!(ClientError::Problem(p).is_stale_lease());
    }
    let after = app.client.run(lease.run_id).await.unwrap();
    assert_eq!(after, before);

    // An unknown run is 404, not 409.
    let mut ghost = lease.clone();
    ghost.run_id = 4242;
    assert_eq!(
        app.heartbeat(&ghost, 0.1).await.unwrap_err().status(),
        Some(404)
    );

    // After the run succeeds its token is stale too.
    app.upload(&lease, three_samples([1.0; 3])).await.unwrap();
    app.client
        .complete(id, &complete_req(&lease, 3))
        .await
        .unwrap();
    let err = app.heartbeat(&lease, 1.0).await.unwrap_err();
    assert!(err.is_stale_lease());
}

#[tokio::test]
async fn samples_must_belong_to_the_current_attempt() {
    let app = spawn_app().await;
    app.create(&one_run_spec()).await;
    let worker = app.register("w").await;
    let mut lease = app.claim(worker).await.unwrap();
    lease.attempt = 2;
    let err = app
        .upload(&lease, three_samples([1.0; 3]))
        .await
        .unwrap_err();
    let ClientError::Problem(p) = err else {
        panic!("{err:?}")
    };
    assert_eq!((p.status, p.errors[0].field.as_str()), (422, "/attempt"));
}

#[tokio::test]
async fn a_sample_without_the_flow_fields_from_an_older_worker_is_stored_with_them_as_0() {
    let app = spawn_app().await;
    app.create(&one_run_spec()).await;
    let worker = app.register("old").await;
    let lease = app.claim(worker).await.unwrap();
    // A worker from before the flow observables sends the first thirteen fields only.
    let body = json!({
        "lease_token": lease.lease_token,
        "attempt": lease.attempt,
        "samples": [{
            "output_index": 0, "t_s": 0.0, "dt_s": 1e-3, "step": 0, "rejected_steps": 0,
            "area_fraction": 0.29, "perimeter_R": 30.5, "isoline_length_R": 41.0,
            "domains_lo": 12, "domains_ld": 1, "domain_count": 12, "energy_ch": 0.83,
            "krylov_iters": 4, "wall_s": 0.1
        }]
    });
    let r = app
        .http
        .post(app.url(&format!("/runs/{}/samples", lease.run_id)))
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200, "{}", r.text().await.unwrap());
    let ts = app.client.timeseries(lease.run_id).await.unwrap();
    let s = &ts.samples[0].sample;
    assert_eq!(
        (s.energy_ch, s.perimeter_r, s.krylov_iters),
        (0.83, 30.5, 4)
    );
    assert_eq!(
        (s.max_speed_um_s, s.kinetic_energy, s.energy_total),
        (0.0, 0.0, 0.0)
    );
    assert_eq!((s.normal_velocity_l2, s.divergence_l2), (0.0, 0.0));
    assert_eq!((s.stokes_solves, s.stokes_iters), (0, 0));
}

#[tokio::test]
async fn the_reaper_requeues_an_expired_lease_and_the_next_claim_is_attempt_2() {
    let app = spawn_app_with(|c| {
        c.lease_ttl_s = 0.6;
        c.heartbeat_every_s = 0.2;
        c.reaper_every_s = 0.1;
        c.retry_backoff_s = 0.0;
    })
    .await;
    app.create(&one_run_spec()).await;
    let worker = app.register("crashy").await;
    let first = app.claim(worker).await.unwrap();
    app.upload(&first, three_samples([5.0; 3])[..1].to_vec())
        .await
        .unwrap();

    // The worker "crashes": no more heartbeats. A long-poll claim gets the run back.
    let t0 = Instant::now();
    let second = app
        .client
        .claim(worker, 5.0)
        .await
        .unwrap()
        .expect("requeued run");
    assert!(t0.elapsed() < Duration::from_secs(4), "{:?}", t0.elapsed());
    assert_eq!((second.run_id, second.attempt), (first.run_id, 2));
    assert_ne!(second.lease_token, first.lease_token);
    assert!(
        app.heartbeat(&first, 0.5)
            .await
            .unwrap_err()
            .is_stale_lease()
    );

    let run = app.client.run(first.run_id).await.unwrap();
    assert_eq!(run.attempts_used, 2);
    assert_eq!(run.attempts[0].outcome, AttemptOutcome::Expired);
    assert_eq!(run.attempts[0].error.as_deref(), Some("lease expired"));
    assert_eq!(run.attempts[0].samples, 1);
    assert_eq!(run.attempts[1].outcome, AttemptOutcome::Running);
    // The time series is the new attempt's (empty so far).
    assert_eq!((run.current_attempt, run.samples), (Some(2), 0));

    // Let attempts 2 and 3 expire too: the run fails, naming the expired attempts.
    let third = app
        .client
        .claim(worker, 5.0)
        .await
        .unwrap()
        .expect("attempt 3");
    assert_eq!(third.attempt, 3);
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let run = app.client.run(first.run_id).await.unwrap();
        if run.state == RunState::Failed {
            let err = run.error.unwrap();
            assert!(err.contains("attempts 1, 2, 3"), "{err}");
            break;
        }
        assert!(Instant::now() < deadline, "run never failed: {run:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let view = app.client.sweep(third.sweep_id).await.unwrap();
    assert_eq!((view.state, view.counts.failed), (SweepState::Completed, 1));
}

#[tokio::test]
async fn infrastructure_failures_are_retried_after_backoff_and_divergence_is_not() {
    let app = spawn_app_with(|c| c.retry_backoff_s = 0.3).await;
    let sweep = app.create(&spec(1)).await;
    let worker = app.register("w").await;
    let fail = |lease: &raftsweep_api::types::Lease, class| FailRun {
        lease_token: lease.lease_token.clone(),
        class,
        error: "disk full".into(),
    };
    let a = app.claim(worker).await.unwrap();
    let r = app
        .client
        .fail(a.run_id, &fail(&a, FailureClass::Infrastructure))
        .await
        .unwrap();
    assert_eq!(r.state, RunState::RetryWait);
    let b = app.claim(worker).await.unwrap();
    assert_ne!(b.run_id, a.run_id, "the failed run waits out its backoff");
    let r = app
        .client
        .fail(b.run_id, &fail(&b, FailureClass::Divergence))
        .await
        .unwrap();
    assert_eq!(r.state, RunState::Failed);

    let again = app
        .client
        .claim(worker, 3.0)
        .await
        .unwrap()
        .expect("retry after backoff");
    assert_eq!((again.run_id, again.attempt), (a.run_id, 2));
    let run = app.client.run(b.run_id).await.unwrap();
    assert_eq!(run.attempts[0].error_class, Some(FailureClass::Divergence));
    assert!(run.error.unwrap().contains("disk full"));

    // Retry puts the failed run back with a fresh budget, keeping its history.
    let reply = app.client.sweep_action(sweep.id, "retry").await.unwrap();
    assert_eq!(reply.runs_changed, 1);
    let run = app.client.run(b.run_id).await.unwrap();
    assert_eq!(
        (run.state, run.attempts_used, run.attempts.len()),
        (RunState::Queued, 0, 1)
    );
    let c = app.claim(worker).await.unwrap();
    assert_eq!((c.run_id, c.attempt), (b.run_id, 2));
}

#[tokio::test]
async fn release_requeues_the_run_without_spending_an_attempt() {
    let app = spawn_app().await;
    app.create(&one_run_spec()).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    let r = app
        .client
        .release(
            lease.run_id,
            &ReleaseRun {
                lease_token: lease.lease_token.clone(),
                reason: "SIGTERM".into(),
            },
        )
        .await
        .unwrap();
    assert_eq!(r.state, RunState::Queued);
    let run = app.client.run(lease.run_id).await.unwrap();
    assert_eq!(run.attempts_used, 0);
    assert_eq!(run.attempts[0].outcome, AttemptOutcome::Released);
    assert_eq!(run.attempts[0].error.as_deref(), Some("SIGTERM"));
    let again = app.claim(worker).await.unwrap();
    assert_eq!(again.attempt, 2);
    let run = app.client.run(lease.run_id).await.unwrap();
    assert_eq!(run.attempts_used, 1);
}

#[tokio::test]
async fn a_waiting_claim_is_woken_by_a_new_sweep() {
    let app = spawn_app().await;
    let worker = app.register("w").await;
    let client = app.client.clone();
    let t0 = Instant::now();
    let waiting = tokio::spawn(async move { client.claim(worker, 10.0).await });
    tokio::time::sleep(Duration::from_millis(300)).await;
    app.create(&one_run_spec()).await;
    let lease = waiting.await.unwrap().unwrap().expect("woken with a run");
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    assert_eq!(lease.attempt, 1);

    // Nothing left: the claim waits its (capped) time and answers 204.
    let t0 = Instant::now();
    assert!(app.client.claim(worker, 0.3).await.unwrap().is_none());
    assert!(t0.elapsed() >= Duration::from_millis(250));
    let err = app.client.claim(777, 0.0).await.unwrap_err();
    assert_eq!(err.status(), Some(404));
}

#[tokio::test]
async fn heartbeats_with_nonsense_progress_are_422() {
    let app = spawn_app().await;
    app.create(&one_run_spec()).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    let r = app
        .http
        .post(app.url(&format!("/runs/{}/heartbeat", lease.run_id)))
        .json(&json!({"lease_token": lease.lease_token, "progress": {"t_s": "soon"}}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 422);
    let p: raftsweep_api::Problem = r.json().await.unwrap();
    assert!(p.errors[0].field.starts_with("/progress"), "{p:?}");
    let hb = Heartbeat {
        lease_token: lease.lease_token.clone(),
        progress: Progress {
            t_s: -1.0,
            ..Progress::default()
        },
    };
    let err = app.client.heartbeat(lease.run_id, &hb).await.unwrap_err();
    assert_eq!(err.status(), Some(422));
}
