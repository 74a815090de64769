//! A calibration through the service with real workers: observations made by the
//! product itself at a known diffusivity, a calibration over D that queues its points
//! as ordinary sweeps, scores them when they finish, proposes more until the budget is
//! spent, and survives a server restart mid-way. Its recovery power is tested on the
//! stand-in solver (`raftsweep-calibrate`); this test checks the machinery.

use crate::helpers::*;
use raftsweep_api::calibration::{Budget, CalibrationState};
use serde_json::json;
use std::time::Duration;

/// A one-cell `ch` sweep at level 1 to 2 s (seconds per run in a debug build).
fn base() -> serde_json::Value {
    json!({
        "composition": "1:1:15",
        "eta_lo_pa_s_m": [3e-8],
        "eta_ld_pa_s_m": [3e-9],
        "line_tension_pn": [1.4],
        "solver": {"model": "ch", "level": 1, "t_final_s": 2, "output_times_s": [0.05, 0.1, 0.2, 0.5, 1, 2]}
    })
}

#[tokio::test]
async fn a_calibration_queues_scores_and_proposes_points_until_its_budget_across_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = spawn_server(
        dir.path(),
        ServerOptions {
            local_workers: 2,
            ..Default::default()
        },
    );
    let c = server.client.clone();

    // The truth: D = 1e-5 cm²/s, seeds 101–103 (the calibration uses 1–2); its mean
    // energy by output time is the target.
    let mut truth = base();
    truth["solver"]["diffusivity_cm2_s"] = json!(1e-5);
    truth["seeds"] = json!({"count": 3, "start": 101});
    let t = c.create_sweep(&truth, None).await.unwrap();
    wait_for_completion(
        "the truth sweep",
        &c,
        t.id,
        Duration::from_secs(300),
        || server.logs(),
    )
    .await;
    let stats = c.stats_of(t.id, &["energy_ch"]).await.unwrap();
    let observations: Vec<serde_json::Value> = stats.cells[0]
        .points
        .iter()
        .filter(|p| p.t_s > 0.0)
        .map(|p| json!({"t_s": p.t_s, "metric": "energy_ch", "value": p.metrics["energy_ch"].mean}))
        .collect();
    assert!(observations.len() >= 5, "{observations:?}");
    c.post_observations(t.id, json!(observations).to_string(), false, false)
        .await
        .unwrap();

    // Bad input is refused with the field named.
    let mut bad = json!({
        "base": base(),
        "free": [{"param": "diffusivity_cm2_s", "min": 0, "max": 1e-4}],
        "budget": {"points": 8},
        "target": {"sweep_id": t.id, "metric": "energy_ch"}
    });
    let e = c.create_calibration(&bad).await.unwrap_err().to_string();
    assert!(e.contains("/free/0/min"), "{e}");
    bad["free"][0]["min"] = json!(1e-6);
    bad["base"]["eta_lo_pa_s_m"] = json!([1e-8, 3e-8]);
    let e = c.create_calibration(&bad).await.unwrap_err().to_string();
    assert!(e.contains("/base") && e.contains("2 cells"), "{e}");
    bad["base"] = base();
    bad["target"]["sweep_id"] = json!(999);
    let e = c.create_calibration(&bad).await.unwrap_err().to_string();
    assert!(
        e.contains("/target/sweep_id") && e.contains("no sweep 999"),
        "{e}"
    );

    let spec = json!({
        "name": "D from energies",
        "base": base(),
        "free": [{"param": "diffusivity_cm2_s", "min": 1e-6, "max": 1e-4}],
        "seeds_per_point": 3,
        "budget": {"points": 7},
        "batch": 3,
        "target": {"sweep_id": t.id, "metric": "energy_ch"}
    });
    let cal = c.create_calibration(&spec).await.unwrap();
    assert_eq!(cal.state, CalibrationState::Running);
    // The first batch is queued at once, as ordinary sweeps of one cell × 2 seeds.
    assert_eq!(cal.progress.issued, 3, "{cal:?}");
    let first = c.sweep(cal.points[0].sweep_id).await.unwrap();
    assert_eq!(first.name, "D from energies · point 1");
    assert_eq!((first.cells, first.runs), (1, 3));
    let back = first
        .calibration
        .expect("a point's sweep names its calibration");
    assert_eq!((back.calibration_id, back.point), (cal.id, 1));

    // Pause stops the proposals and pauses the points' sweeps; resume undoes it.
    let paused = c.calibration_action(cal.id, "pause").await.unwrap();
    assert_eq!(paused.state, CalibrationState::Paused);
    let e = c.calibration_action(cal.id, "pause").await.unwrap_err();
    assert_eq!(e.status(), Some(409));
    c.calibration_action(cal.id, "resume").await.unwrap();

    // Restart the server once some point is scored: nothing is lost or proposed twice.
    let scored = wait_for(
        "a scored point",
        Duration::from_secs(300),
        || async {
            let v = c.calibration(cal.id).await.ok()?;
            (v.progress.evaluated >= 1).then_some(v)
        },
        || server.logs(),
    )
    .await;
    server.kill9();
    let server = spawn_server(
        dir.path(),
        ServerOptions {
            local_workers: 2,
            ..Default::default()
        },
    );
    let c = server.client.clone();
    let after = c.calibration(cal.id).await.unwrap();
    assert!(after.progress.issued >= scored.progress.issued);
    for (a, b) in scored.points.iter().zip(&after.points) {
        assert_eq!((a.index, a.sweep_id, &a.x), (b.index, b.sweep_id, &b.x));
    }

    let done = wait_for_calibration(&c, cal.id, Duration::from_secs(600), || server.logs()).await;
    assert_eq!(done.progress.issued, 7, "{done:?}");
    assert_eq!(done.points.len(), 7);
    let mut xs: Vec<f64> = done.points.iter().map(|p| p.x[0]).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    assert_eq!(xs.len(), 7, "a point was proposed twice: {xs:?}");
    for p in &done.points {
        assert_eq!(p.state, "evaluated", "{p:?}\n{}", server.logs());
        assert!((1e-6..=1e-4).contains(&p.x[0]));
        assert!(p.objective.unwrap() >= 0.0 && p.std_error.is_some() && p.seeds == Some(3));
    }
    let best = done.best.unwrap();
    let min = done
        .points
        .iter()
        .filter_map(|p| p.objective)
        .fold(f64::INFINITY, f64::min);
    assert_eq!(done.points[best as usize - 1].objective, Some(min));
    let region = done.region.unwrap();
    assert!(region.members.contains(&best));
    assert!(region.lower[0] <= done.points[best as usize - 1].x[0]);

    // A completed calibration grows with its budget; a smaller one is refused.
    let e = c
        .calibration_budget(
            cal.id,
            &Budget {
                points: Some(3),
                core_hours: None,
            },
        )
        .await
        .unwrap_err()
        .to_string();
    assert!(e.contains("below the 7 points"), "{e}");
    let grown = c
        .calibration_budget(
            cal.id,
            &Budget {
                points: Some(8),
                core_hours: None,
            },
        )
        .await
        .unwrap();
    assert_eq!(grown.state, CalibrationState::Running);
    let cancelled = c.calibration_action(cal.id, "cancel").await.unwrap();
    assert_eq!(cancelled.state, CalibrationState::Cancelled);
    let list = c.calibrations().await.unwrap();
    assert_eq!(list.calibrations[0].id, cal.id);
    assert_eq!(list.calibrations[0].best_objective, Some(min));
}
