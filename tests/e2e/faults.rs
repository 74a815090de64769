//! Crashes: a worker or the server killed with SIGKILL mid-run, and a run that
//! crashes its worker process.

use crate::helpers::*;
use raftsweep_api::types::{AttemptOutcome, FailureClass, RunState};
use std::collections::HashSet;
use std::time::Duration;

#[tokio::test(flavor = "multi_thread")]
async fn a_worker_killed_mid_run_is_reclaimed_and_finished_by_another_without_duplicate_samples() {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(dir.path(), ServerOptions::fast_leases());
    let c = &server.client;
    // One run of a few seconds with many outputs.
    let sweep = c
        .create_sweep(&small_sweep(1, 1, 3, 20.0, 0.25), None)
        .await
        .unwrap();
    let mut a = spawn_worker(dir.path(), &server.address, "doomed", &[]);
    let run_id = c.all_runs(sweep.id, None).await.unwrap()[0].id;

    // Kill the worker once some samples have arrived but the run is not done.
    wait_for(
        "the first worker to upload samples",
        Duration::from_secs(120),
        || async {
            let r = c.run(run_id).await.ok()?;
            (r.state == RunState::Running && r.samples >= 3).then_some(())
        },
        || format!("{}\n{}", server.logs(), a.logs()),
    )
    .await;
    a.kill9();
    let b = spawn_worker(dir.path(), &server.address, "rescuer", &[]);

    let done = wait_for_completion(
        "the run to be finished by the second worker",
        c,
        sweep.id,
        Duration::from_secs(180),
        || format!("{}\n{}", server.logs(), b.logs()),
    )
    .await;
    assert_eq!(done.counts.succeeded, 1);

    // Invariants, not exact attempt counts: on a loaded machine the rescuer may
    // lose a lease too, and that attempt must then be expired, never counted.
    let run = c.run(run_id).await.unwrap();
    let (lost, won) = (&run.attempts[0], &run.attempts[run.attempts.len() - 1]);
    assert_eq!(
        (lost.worker_name.as_str(), lost.outcome),
        ("doomed", AttemptOutcome::Expired),
        "{:?}",
        run.attempts
    );
    assert!(lost.samples >= 3);
    assert_eq!(
        (won.worker_name.as_str(), won.outcome),
        ("rescuer", AttemptOutcome::Succeeded),
        "{:?}",
        run.attempts
    );
    let successes = run
        .attempts
        .iter()
        .filter(|a| a.outcome == AttemptOutcome::Succeeded)
        .count();
    assert_eq!(successes, 1, "{:?}", run.attempts);
    for between in &run.attempts[1..run.attempts.len() - 1] {
        assert_eq!(
            (between.worker_name.as_str(), between.outcome),
            ("rescuer", AttemptOutcome::Expired),
            "{:?}",
            run.attempts
        );
    }
    assert_eq!(run.attempts_used as usize, run.attempts.len());

    // The time series is the winning attempt's: every output exactly once, in order.
    let ts = c.timeseries(run_id).await.unwrap();
    assert_eq!(ts.attempt, Some(won.attempt));
    assert_eq!(ts.samples.len(), 81);
    assert_every_output_once(c, run_id, 81).await;
    let csv = c.timeseries_csv(run_id).await.unwrap();
    assert_eq!(csv.lines().count(), 82);
}

#[tokio::test(flavor = "multi_thread")]
async fn the_server_killed_mid_sweep_and_restarted_loses_nothing_and_the_sweep_completes() {
    let dir = tempfile::tempdir().unwrap();
    let listen = format!("127.0.0.1:{}", free_port());
    let opts = || ServerOptions {
        listen: listen.clone(),
        extra: &["--lease-ttl-s", "20", "--heartbeat-every-s", "0.5"],
        ..Default::default()
    };
    let mut server = spawn_server(dir.path(), opts());
    let c = server.client.clone();
    let sweep = c
        .create_sweep(&small_sweep(2, 3, 3, 6.0, 0.25), None)
        .await
        .unwrap();
    let w1 = spawn_worker(dir.path(), &server.address, "w1", &[]);
    let w2 = spawn_worker(dir.path(), &server.address, "w2", &[]);

    // Wait until at least one run has finished and another is part-way.
    let acknowledged = wait_for(
        "a finished run and samples of a running one",
        Duration::from_secs(180),
        || async {
            let runs = c.all_runs(sweep.id, None).await.ok()?;
            let done: Vec<i64> = runs
                .iter()
                .filter(|r| r.state == RunState::Succeeded)
                .map(|r| r.id)
                .collect();
            let running = runs
                .iter()
                .any(|r| r.state == RunState::Running && r.progress.t_s > 0.0);
            (!done.is_empty() && running).then_some(done)
        },
        || format!("{}\n{}\n{}", server.logs(), w1.logs(), w2.logs()),
    )
    .await;
    let mut before = Vec::new();
    for id in &acknowledged {
        before.push((c.run(*id).await.unwrap(), c.timeseries(*id).await.unwrap()));
    }
    server.kill9();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let server = spawn_server(dir.path(), opts());

    let done = wait_for_completion(
        "the sweep to complete after the restart",
        &c,
        sweep.id,
        Duration::from_secs(240),
        || format!("{}\n{}\n{}", server.logs(), w1.logs(), w2.logs()),
    )
    .await;
    assert_eq!(done.counts.succeeded, 6, "{:?}", done.counts);
    assert_eq!(done.runs, 6);
    // What was acknowledged before the crash is unchanged.
    for (run, ts) in before {
        assert_eq!(c.run(run.id).await.unwrap(), run);
        assert_eq!(c.timeseries(run.id).await.unwrap(), ts);
    }
    // Every run's series is complete and free of duplicates.
    for r in c.all_runs(sweep.id, None).await.unwrap() {
        let ts = c.timeseries(r.id).await.unwrap();
        let idx: HashSet<u32> = ts.samples.iter().map(|s| s.output_index).collect();
        assert_eq!((ts.samples.len(), idx.len()), (25, 25), "run {}", r.id);
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_worker_stopped_with_sigterm_checkpoints_and_releases_its_run_and_the_next_resumes_it() {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(dir.path(), ServerOptions::default());
    let c = &server.client;
    let sweep = c
        .create_sweep(&small_sweep(1, 1, 3, 20.0, 0.25), None)
        .await
        .unwrap();
    let mut w = spawn_worker(dir.path(), &server.address, "leaving", &[]);
    let run_id = c.all_runs(sweep.id, None).await.unwrap()[0].id;
    wait_for(
        "the worker to be part-way through the run",
        Duration::from_secs(120),
        || async {
            let r = c.run(run_id).await.ok()?;
            (r.state == RunState::Running && r.samples >= 2).then_some(())
        },
        || format!("{}\n{}", server.logs(), w.logs()),
    )
    .await;
    let status = w.terminate();
    assert!(status.success(), "worker exit {status:?}\n{}", w.logs());
    // The release happened before the worker exited, after a checkpoint.
    let run = c.run(run_id).await.unwrap();
    assert_eq!(run.state, RunState::Queued, "{}", w.logs());
    assert_eq!(run.attempts_used, 0);
    assert_eq!(run.attempts.len(), 1);
    assert_eq!(run.attempts[0].outcome, AttemptOutcome::Released);
    let cp = run.checkpoint.expect("checkpointed on the way out");
    assert!(cp.outputs >= 2 && cp.t_s > 0.0, "{cp:?}");

    // The next worker resumes the run from where it stopped.
    let next = spawn_worker(dir.path(), &server.address, "next", &[]);
    wait_for_completion(
        "the next worker to finish the run",
        c,
        sweep.id,
        Duration::from_secs(180),
        || format!("{}\n{}", server.logs(), next.logs()),
    )
    .await;
    let run = c.run(run_id).await.unwrap();
    assert_eq!(
        run.attempts.len(),
        2,
        "{:?}\n{}\n{}",
        run.attempts,
        server.logs(),
        next.logs()
    );
    assert_eq!(run.attempts[1].resumed_from_t_s, Some(cp.t_s));
    assert_every_output_once(c, run_id, 81).await;
}

/// Sends `signal` (`-ABRT`, `-KILL`) to the worker proper under `w`'s supervisor once
/// there is exactly one; its pid.
async fn crash_worker_process(w: &TestWorker, signal: &str, not: Option<u32>) -> u32 {
    let pid = worker_process(w, not).await;
    send_signal(signal, pid);
    pid
}

/// The one worker process under `w`'s supervisor, once there is one other than `not`.
async fn worker_process(w: &TestWorker, not: Option<u32>) -> u32 {
    wait_for(
        "the supervisor's worker process",
        Duration::from_secs(60),
        || async {
            let kids = w.children();
            (kids.len() == 1 && Some(kids[0]) != not).then(|| kids[0])
        },
        || w.logs(),
    )
    .await
}

/// One run on a server with fast leases, and a supervised worker to run it.
struct OneRun {
    server: TestServer,
    w: TestWorker,
    run_id: i64,
    _dir: tempfile::TempDir,
}

/// A sweep of one run from `spec`, and the worker `name` started after it.
async fn one_run(spec: serde_json::Value, name: &str) -> OneRun {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(dir.path(), ServerOptions::fast_leases());
    let sweep = server.client.create_sweep(&spec, None).await.unwrap();
    let run_id = server.client.all_runs(sweep.id, None).await.unwrap()[0].id;
    let w = spawn_worker(dir.path(), &server.address, name, &[]);
    OneRun {
        server,
        w,
        run_id,
        _dir: dir,
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn sigterm_during_a_runs_set_up_releases_the_run_however_often_it_comes() {
    // A run's first steps compute METIS orderings, and METIS installs a SIGTERM handler
    // of its own while it runs; a SIGTERM taken by that handler used to segfault the
    // worker (seen under Slurm, which signals every process of a job step). A signal
    // every 2 ms for 1.5 s after the claim lands inside those calls.
    let mut spec = small_sweep(1, 1, 3, 400.0, 0.25);
    spec["solver"]["model"] = serde_json::json!("nsch");
    let OneRun {
        server,
        mut w,
        run_id,
        _dir,
    } = one_run(spec, "signalled").await;
    let c = &server.client;
    let child = worker_process(&w, None).await;
    // Polled every 2 ms (wait_for's 100 ms would miss the start of the set-up).
    let claimed = std::time::Instant::now();
    while c
        .run(run_id)
        .await
        .is_ok_and(|r| r.state != RunState::Running)
    {
        assert!(claimed.elapsed() < Duration::from_secs(60), "{}", w.logs());
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let storm = std::time::Instant::now();
    let mut sent = 0;
    // Until the worker process has released the run and exited.
    while storm.elapsed() < Duration::from_millis(1500) && try_signal("-TERM", child) {
        sent += 1;
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let run = wait_for(
        "the run to be given back",
        Duration::from_secs(60),
        || async {
            let r = c.run(run_id).await.ok()?;
            (r.state != RunState::Running).then_some(r)
        },
        || format!("{}\n{}", server.logs(), w.logs()),
    )
    .await;
    assert_eq!(
        (run.state, run.attempts_used, run.attempts[0].outcome),
        (RunState::Queued, 0, AttemptOutcome::Released),
        "after {sent} SIGTERMs: {:?}\n{}",
        run.attempts,
        w.logs()
    );
    // The worker process stopped cleanly, and with it the supervisor.
    let status = tokio::task::block_in_place(|| w.wait());
    assert!(status.success(), "{status:?}\n{}", w.logs());
    assert!(!w.logs().contains("died of"), "{}", w.logs());
}

#[tokio::test(flavor = "multi_thread")]
async fn a_worker_process_killed_while_it_releases_its_run_has_the_run_released_by_its_supervisor()
{
    let OneRun {
        server,
        mut w,
        run_id,
        _dir,
    } = one_run(small_sweep(1, 1, 3, 400.0, 0.25), "interrupted").await;
    let c = &server.client;
    let child = worker_process(&w, None).await;
    wait_for(
        "the run to be part-way",
        Duration::from_secs(120),
        || async {
            let r = c.run(run_id).await.ok()?;
            (r.state == RunState::Running && r.samples >= 2).then_some(())
        },
        || format!("{}\n{}", server.logs(), w.logs()),
    )
    .await;
    // The server pauses, so the release cannot go through; the worker is asked to stop
    // and, while it waits for the server, its process is killed.
    send_signal("-STOP", server.pid());
    send_signal("-TERM", w.pid());
    wait_for(
        "the worker process to stop its solver",
        Duration::from_secs(30),
        || async { w.logs().contains("stopping the solver").then_some(()) },
        || w.logs(),
    )
    .await;
    send_signal("-KILL", child);
    wait_for(
        "the solver process to die",
        Duration::from_secs(30),
        || async { process_gone(child).then_some(()) },
        || w.logs(),
    )
    .await;
    send_signal("-CONT", server.pid());
    let status = tokio::task::block_in_place(|| w.wait());
    assert_eq!(status.code(), Some(128 + 9), "{}", w.logs());
    let run = c.run(run_id).await.unwrap();
    let last = run.attempts.last().unwrap();
    assert_eq!(
        (run.state, run.attempts_used, last.outcome),
        (RunState::Queued, 0, AttemptOutcome::Released),
        "{:?}\n{}",
        run.attempts,
        w.logs()
    );
    assert!(
        last.error.as_deref().is_some_and(|e| e.contains("SIGKILL")),
        "{last:?}"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_run_that_crashes_its_worker_process_is_retried_once_not_max_attempts_times() {
    let mut spec = small_sweep(1, 1, 3, 400.0, 0.25);
    spec["max_attempts"] = serde_json::json!(5);
    let OneRun {
        server,
        mut w,
        run_id,
        _dir,
    } = one_run(spec, "fragile").await;
    let c = &server.client;
    let running = |attempt: u32| {
        move || async move {
            let r = c.run(run_id).await.ok()?;
            (r.state == RunState::Running && r.current_attempt == Some(attempt) && r.samples >= 1)
                .then_some(())
        }
    };

    // The first crash (an abort, as on a failed allocation) is reported at once and the
    // run is retried: the supervisor starts a new worker process, which claims it again.
    // (Not a SIGSEGV sent by kill: Rust's stack-overflow handler survives one that is
    // not a real fault.)
    wait_for(
        "attempt 1 to run",
        Duration::from_secs(120),
        running(1),
        || format!("{}\n{}", server.logs(), w.logs()),
    )
    .await;
    let first = crash_worker_process(&w, "-ABRT", None).await;
    wait_for(
        "attempt 2 to run",
        Duration::from_secs(120),
        running(2),
        || format!("{}\n{}", server.logs(), w.logs()),
    )
    .await;
    let run = c.run(run_id).await.unwrap();
    let a1 = &run.attempts[0];
    assert_eq!(
        (a1.outcome, a1.error_class),
        (AttemptOutcome::Failed, Some(FailureClass::Crashed)),
        "{:?}",
        run.attempts
    );
    assert!(
        a1.error.as_deref().is_some_and(|e| e.contains("SIGABRT")),
        "{a1:?}"
    );

    // The second (SIGKILL, as the kernel's out-of-memory killer sends) fails the run,
    // with 3 of its 5 attempts unspent.
    crash_worker_process(&w, "-KILL", Some(first)).await;
    let run = wait_for(
        "the run to fail",
        Duration::from_secs(60),
        || async {
            let r = c.run(run_id).await.ok()?;
            (r.state == RunState::Failed).then_some(r)
        },
        || format!("{}\n{}", server.logs(), w.logs()),
    )
    .await;
    assert_eq!(run.attempts_used, 2, "{:?}", run.attempts);
    assert_eq!(
        count_attempts(&run, |a| a.error_class == Some(FailureClass::Crashed)),
        2
    );
    assert!(
        run.error
            .as_deref()
            .is_some_and(|e| e.contains("SIGKILL") && e.contains("not retried")),
        "{:?}",
        run.error
    );
    // The worker itself lives on and still stops cleanly.
    assert!(w.is_running(), "{}", w.logs());
    assert!(w.terminate().success(), "{}", w.logs());
}
