//! Runs resume from checkpoints: a worker killed with SIGKILL mid-run leaves a
//! checkpoint, and the next attempt continues from it to the same time series, bit for
//! bit, as a run that was never interrupted (the SIGTERM path: faults.rs).

use crate::helpers::*;
use raftsweep_api::Client;
use raftsweep_api::types::{AttemptOutcome, RunState, SampleRecord};
use std::time::Duration;

/// One seed of 1:1:15 at level 3 with and without flow, 3 s in 12 outputs.
fn both_models(name: &str) -> serde_json::Value {
    serde_json::json!({
        "name": name,
        "composition": "1:1:15",
        "temperature_c": 25,
        "eta_lo_pa_s_m": [3e-8],
        "eta_ld_pa_s_m": [3e-9],
        "line_tension_pn": [1.4],
        "model": ["ch", "nsch"],
        "seeds": [1],
        "solver": {"level": 3, "t_final_s": 3, "output_every_s": 0.25, "threads": 1}
    })
}

/// Every column of two series but the wall time, bit for bit.
fn assert_same_series(what: &str, a: &[SampleRecord], b: &[SampleRecord]) {
    assert_eq!(a.len(), b.len(), "{what}: sample counts");
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x.output_index, y.output_index, "{what}");
        let (u, v) = (x.sample.values(), y.sample.values());
        for (k, name) in raftsweep_api::Sample::COLUMNS.iter().enumerate() {
            if *name == "wall_s" {
                continue;
            }
            assert!(
                u[k].to_bits() == v[k].to_bits(),
                "{what}: {name} at t = {}: {} vs {}",
                x.sample.t_s,
                u[k],
                v[k]
            );
        }
    }
}

/// The series of each cell of a sweep with one seed, by cell id.
async fn series_by_cell(c: &Client, sweep: i64) -> Vec<(String, Vec<SampleRecord>)> {
    let mut out = Vec::new();
    for r in c.all_runs(sweep, None).await.unwrap() {
        out.push((r.cell_id.clone(), c.timeseries(r.id).await.unwrap().samples));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

#[tokio::test(flavor = "multi_thread")]
async fn runs_killed_mid_way_resume_from_their_checkpoints_to_the_uninterrupted_series() {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(dir.path(), ServerOptions::fast_leases());
    let c = &server.client;
    let sweep = c
        .create_sweep(&both_models("interrupted"), None)
        .await
        .unwrap();
    let mut doomed = spawn_worker(
        dir.path(),
        &server.address,
        "doomed",
        &["--concurrency", "2", "--checkpoint-every-s", "0.3"],
    );
    // Both runs part-way, each with a checkpoint stored.
    let at = wait_for(
        "both runs to store a checkpoint",
        Duration::from_secs(180),
        || async {
            let mut at = Vec::new();
            for r in c.all_runs(sweep.id, None).await.ok()? {
                let run = c.run(r.id).await.ok()?;
                let cp = run.checkpoint.filter(|_| run.state == RunState::Running)?;
                at.push((run.id, cp.t_s));
            }
            Some(at)
        },
        || format!("{}\n{}", server.logs(), doomed.logs()),
    )
    .await;
    doomed.kill9();
    let rescuer = spawn_worker(dir.path(), &server.address, "rescuer", &[]);
    wait_for_completion(
        "the rescuer to finish both runs",
        c,
        sweep.id,
        Duration::from_secs(240),
        || format!("{}\n{}", server.logs(), rescuer.logs()),
    )
    .await;
    for (run_id, t_s) in &at {
        let run = c.run(*run_id).await.unwrap();
        assert_eq!(
            run.state,
            RunState::Succeeded,
            "{:?}\n{}",
            run.attempts,
            rescuer.logs()
        );
        assert_eq!(run.checkpoint, None, "collected after success");
        let won = run.attempts.last().unwrap();
        assert_eq!(
            (won.worker_name.as_str(), won.outcome),
            ("rescuer", AttemptOutcome::Succeeded)
        );
        let from = won.resumed_from_t_s.expect("the rescuer resumed");
        assert!(from >= *t_s && from < 3.0, "resumed from {from}, saw {t_s}");
        assert_eq!(run.attempts[0].outcome, AttemptOutcome::Expired);
    }

    // The same sweep again, never interrupted.
    let reference = c
        .create_sweep(&both_models("reference"), None)
        .await
        .unwrap();
    wait_for_completion(
        "the uninterrupted reference",
        c,
        reference.id,
        Duration::from_secs(240),
        || format!("{}\n{}", server.logs(), rescuer.logs()),
    )
    .await;
    let (got, want) = (
        series_by_cell(c, sweep.id).await,
        series_by_cell(c, reference.id).await,
    );
    assert_eq!(got.len(), 2);
    for ((cell, a), (_, b)) in got.iter().zip(&want) {
        assert_eq!(a.len(), 13, "{cell}: every output exactly once");
        assert_same_series(cell, a, b);
    }
}
