//! Leases fence workers: a write with a token that is no longer the run's is refused
//! with 409 and changes nothing.

use crate::helpers::*;
use raftsweep_api::Sample;
use raftsweep_api::types::*;

/// The sample at output `i` of the sweep's schedule (every 0.5 s).
fn record(i: u32) -> SampleRecord {
    SampleRecord {
        output_index: i,
        sample: Sample {
            t_s: 0.5 * f64::from(i),
            area_fraction: 0.29,
            ..Default::default()
        },
    }
}

#[tokio::test]
async fn a_stale_lease_token_gets_409_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(dir.path(), ServerOptions::default());
    let c = &server.client;
    let sweep = c
        .create_sweep(&small_sweep(1, 1, 1, 1.0, 0.5), None)
        .await
        .unwrap();
    assert_eq!(sweep.runs, 1);
    let me = c
        .register(&RegisterWorker {
            name: "by-hand".into(),
            host: "test".into(),
            concurrency: 1,
            version: "0".into(),
        })
        .await
        .unwrap();
    let first = c
        .claim(me.worker_id, 5.0)
        .await
        .unwrap()
        .expect("a run to claim");
    assert_eq!(first.attempt, 1);
    let batch = |lease: &Lease, from: u32, to: u32| SampleBatch {
        lease_token: lease.lease_token.clone(),
        attempt: lease.attempt,
        samples: (from..to).map(record).collect(),
    };
    let ok = c
        .upload_samples(first.run_id, &batch(&first, 0, 2))
        .await
        .unwrap();
    assert_eq!((ok.inserted, ok.duplicates), (2, 0));
    // A retried upload is idempotent.
    let again = c
        .upload_samples(first.run_id, &batch(&first, 0, 2))
        .await
        .unwrap();
    assert_eq!((again.inserted, again.duplicates), (0, 2));

    // Give the run back; the old token is now stale.
    c.release(
        first.run_id,
        &ReleaseRun {
            lease_token: first.lease_token.clone(),
            reason: "test".into(),
        },
    )
    .await
    .unwrap();
    let second = c
        .claim(me.worker_id, 5.0)
        .await
        .unwrap()
        .expect("the run again");
    assert_eq!(second.run_id, first.run_id);
    assert_ne!(second.lease_token, first.lease_token);
    let before = c.run(first.run_id).await.unwrap();

    let hb = Heartbeat {
        lease_token: first.lease_token.clone(),
        progress: Progress::default(),
    };
    let writes = [
        c.heartbeat(first.run_id, &hb).await.map(|_| ()),
        c.upload_samples(first.run_id, &batch(&first, 2, 4))
            .await
            .map(|_| ()),
        c.complete(
            first.run_id,
            &CompleteRun {
                lease_token: first.lease_token.clone(),
                outputs: 2,
                summary: serde_json::json!({}),
            },
        )
        .await
        .map(|_| ()),
        c.fail(
            first.run_id,
            &FailRun {
                lease_token: first.lease_token.clone(),
                class: FailureClass::Infrastructure,
                error: "stale".into(),
            },
        )
        .await
        .map(|_| ()),
    ];
    for w in writes {
        let e = w.expect_err("a stale token must be refused");
        assert_eq!(e.status(), Some(409), "{e}");
    }
    let after = c.run(first.run_id).await.unwrap();
    assert_eq!(before, after, "a refused write changed the run");
    assert_eq!(after.state, RunState::Running);
    assert_eq!(after.current_attempt, Some(2));
    // Released attempts do not count against max_attempts.
    assert_eq!(after.attempts_used, 1);
    assert_eq!(after.attempts[0].outcome, AttemptOutcome::Released);
    assert_eq!(after.attempts[0].samples, 2);
    // The time series shows the current attempt, which has no samples yet.
    assert!(c.timeseries(first.run_id).await.unwrap().samples.is_empty());
}
