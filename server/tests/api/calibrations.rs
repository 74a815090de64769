//! A calibration over two compositions: each point is one sweep per composition, each
//! composition's observations are scored against its own cell, and the point is scored
//! only once both sweeps are done (the test acts as the worker; the calibration step is
//! called directly, as the calibrator calls it each second).

use crate::helpers::*;
use raftsweep_server::queries::calibration::advance;
use serde_json::{Value, json};

/// The 1:1:15 area fraction (its runs report 4 domains at t = 1 s; 1:2:25's report 2).
fn counts_of(area_fraction: f64) -> [u32; 3] {
    if area_fraction < 0.5 {
        [9, 6, 4]
    } else {
        [9, 4, 2]
    }
}

/// A one-run `ch` sweep of `composition` holding the observation `domains` at t = 1 s.
async fn observed(app: &TestApp, composition: &str, domains: u32) -> i64 {
    let s = app
        .create(&json!({
            "name": format!("microscopy of {composition}"),
            "composition": composition,
            "eta_lo_pa_s_m": [1e-8],
            "eta_ld_pa_s_m": [3e-9],
            "seeds": [1],
            "solver": {"model": "ch", "level": 2, "t_final_s": 1, "output_every_s": 0.5}
        }))
        .await;
    let body = json!([{"t_s": 1.0, "metric": "domain_count", "value": domains}]).to_string();
    app.client
        .post_observations(s.id, body, false, false)
        .await
        .unwrap();
    s.id
}

fn spec(targets: &[i64], points: u32) -> Value {
    json!({
        "name": "two compositions",
        "base": {
            "eta_lo_pa_s_m": [1e-8],
            "eta_ld_pa_s_m": [3e-9],
            "solver": {"model": "ch", "level": 2, "t_final_s": 1, "output_every_s": 0.5}
        },
        "compositions": ["1:1:15", "1:2:25"],
        "free": [{"param": "diffusivity_cm2_s", "min": 1e-6, "max": 1e-4}],
        "seeds_per_point": 3,
        "budget": {"points": points},
        "batch": 1,
        "target": {"sweep_ids": targets}
    })
}

/// Runs every queued run of `sweep` as a worker would, with [`counts_of`] its domains.
async fn run_sweep(app: &TestApp, worker: i64, sweep: i64) {
    let mut done = 0;
    while let Some(lease) = app.claim(worker).await {
        assert_eq!(lease.sweep_id, sweep, "runs are claimed sweep by sweep");
        app.upload(
            &lease,
            counted_samples(&counts_of(lease.config.area_fraction)),
        )
        .await
        .unwrap();
        app.complete(&lease, 3).await;
        done += 1;
        if done == 3 {
            break;
        }
    }
    assert_eq!(done, 3);
}

#[tokio::test]
async fn a_point_on_two_compositions_is_two_sweeps_scored_together_against_each_ones_observations()
{
    let app = spawn_app().await;
    let a = observed(&app, "1:1:15", 4).await;
    let b = observed(&app, "1:2:25", 2).await;
    // The observation sweeps' own runs are out of the way first.
    let worker = app.register("w").await;
    for _ in 0..2 {
        let lease = app.claim(worker).await.unwrap();
        app.upload(&lease, counted_samples(&[1, 1, 1]))
            .await
            .unwrap();
        app.complete(&lease, 3).await;
    }

    // Refusals name their field.
    let mut bad = spec(&[a, b], 1);
    bad["base"]["composition"] = json!("1:1:15");
    bad["target"]["observations"] = json!([{"t_s": 1, "value": 3}]);
    let e = app.client.create_calibration(&bad).await.unwrap_err();
    let fields = problem_fields(&e);
    for want in ["/base/composition", "/target/observations/0/composition"] {
        assert!(fields.iter().any(|f| f == want), "{want} not in {fields:?}");
    }
    let mut only_one = spec(&[a, b], 1);
    only_one["compositions"] = json!(["1:1:15"]);
    let e = app.client.create_calibration(&only_one).await.unwrap_err();
    assert_eq!(problem_fields(&e), vec!["/target/sweep_ids/1".to_string()]);
    assert!(e.to_string().contains("1:2:25"), "{e}");

    let mut explicit = spec(&[], 1);
    explicit["compositions"] =
        json!([{"area_fraction": 2, "rho_lo_g_mol_a2": 1, "rho_ld_g_mol_a2": 1}]);
    explicit["target"] = json!({"observations": [{"t_s": 1, "value": 3}]});
    // An explicit composition has no published line tension to default to.
    explicit["base"]["line_tension_pn"] = json!([1.4]);
    let e = app.client.create_calibration(&explicit).await.unwrap_err();
    assert_eq!(
        problem_fields(&e),
        vec!["/compositions/0/area_fraction".to_string()]
    );

    let cal = app
        .client
        .create_calibration(&spec(&[a, b], 1))
        .await
        .unwrap();
    assert_eq!(cal.calibration.target_sweep_ids, vec![a, b]);
    let tags: Vec<Option<&str>> = cal
        .calibration
        .observations
        .iter()
        .map(|o| o.composition.as_deref())
        .collect();
    assert_eq!(tags, vec![Some("1:1:15"), Some("1:2:25")]);
    assert_eq!(cal.points.len(), 1);
    let point = &cal.points[0];
    assert_eq!(point.sweep_ids.len(), 2, "{point:?}");
    assert_eq!(point.sweep_id, point.sweep_ids[0]);
    for (sweep, composition) in point.sweep_ids.iter().zip(["1:1:15", "1:2:25"]) {
        let s = app.client.sweep(*sweep).await.unwrap();
        assert_eq!(s.normalized.composition.name, composition);
        assert_eq!(
            s.name,
            format!("two compositions · point 1 · {composition}")
        );
        assert_eq!((s.cells, s.runs), (1, 3));
        let back = s.calibration.expect("each sweep names its point");
        assert_eq!((back.calibration_id, back.point), (cal.id, 1));
    }

    // One sweep done: the point waits for the other.
    run_sweep(&app, worker, point.sweep_ids[0]).await;
    advance(&app.state, cal.id).await.unwrap();
    let v = app.client.calibration(cal.id).await.unwrap();
    assert_eq!(v.points[0].state, "pending");

    // Both done: each composition's seeds hit its own observation, so J = 0 exactly
    // (all of them against either observation would not).
    run_sweep(&app, worker, point.sweep_ids[1]).await;
    advance(&app.state, cal.id).await.unwrap();
    let v = app.client.calibration(cal.id).await.unwrap();
    let p = &v.points[0];
    assert_eq!(p.state, "evaluated", "{p:?}");
    assert_eq!(p.objective, Some(0.0), "{p:?}");
    assert_eq!((p.fraction_inside, p.seeds), (Some(1.0), Some(3)));

    // Cancelling a calibration cancels every sweep of its pending point (computed
    // again: the same point's results would otherwise be reused at once).
    let mut again = spec(&[a, b], 1);
    again["base"]["reuse"] = json!(false);
    let other = app.client.create_calibration(&again).await.unwrap();
    let sweeps = other.points[0].sweep_ids.clone();
    assert_eq!(sweeps.len(), 2);
    app.client
        .calibration_action(other.id, "cancel")
        .await
        .unwrap();
    for s in sweeps {
        let view = app.client.sweep(s).await.unwrap();
        assert_eq!(view.state, raftsweep_api::types::SweepState::Cancelled);
    }
    advance(&app.state, other.id).await.unwrap();
    let v = app.client.calibration(other.id).await.unwrap();
    assert_eq!(v.points[0].state, "failed", "{:?}", v.points[0]);
}

#[tokio::test]
async fn an_ordering_of_the_two_compositions_is_scored_by_the_discordance_of_their_seeds() {
    let app = spawn_app().await;
    let ordering = |lower: &str, higher: &str, from_s: f64, to_s: f64| json!({"lower": lower, "higher": higher, "from_s": from_s, "to_s": to_s});
    let mut s = spec(&[], 1);
    s["target"] = json!({
        // 1:2:25 holds 4 domains over [0.5, 1) s and 1:1:15 6; both 9 over [0, 0.5).
        "orderings": [
            ordering("1:2:25", "1:1:15", 0.5, 1.0),
            ordering("1:1:15", "1:2:25", 0.5, 1.0),
            ordering("1:1:15", "1:2:25", 0.0, 0.5)
        ],
        "ordering_weight": 2
    });
    // A window past the runs' end is refused, naming it.
    let mut late = s.clone();
    late["target"]["orderings"][0]["to_s"] = json!(5);
    let e = app.client.create_calibration(&late).await.unwrap_err();
    assert_eq!(
        problem_fields(&e),
        vec!["/target/orderings/0/to_s".to_string()]
    );

    let cal = app.client.create_calibration(&s).await.unwrap();
    assert_eq!(cal.calibration.orderings.len(), 3);
    let worker = app.register("w").await;
    for sweep in cal.points[0].sweep_ids.clone() {
        run_sweep(&app, worker, sweep).await;
    }
    advance(&app.state, cal.id).await.unwrap();
    let v = app.client.calibration(cal.id).await.unwrap();
    let p = &v.points[0];
    assert_eq!(p.state, "evaluated", "{p:?}");
    // In order: 0; reversed: 1; tied: ½. Their mean ½, weighted by 2.
    assert_eq!(p.ordering_term, Some(0.5), "{p:?}");
    assert_eq!(p.objective, Some(1.0), "{p:?}");
    assert_eq!((p.crps, p.speed_term), (None, None));
    // No observation was compared: no envelope fraction to report.
    assert_eq!(p.fraction_inside, None, "{p:?}");
    assert!(v.objective.contains("ordering_weight"), "{}", v.objective);
}

/// The speeds of seed `seed` at t = 0, 0.5, 1 s: seeds 1 and 2 at the measured
/// 0.01 µm/s, seed 3 caught in a merger at 1 µm/s.
fn merger_speeds(seed: u64) -> Vec<raftsweep_api::types::SampleRecord> {
    let v = if seed == 3 { 1.0 } else { 0.01 };
    let mut samples = counted_samples(&[9, 6, 4]);
    for s in &mut samples {
        s.sample.max_speed_um_s = v;
    }
    samples
}

#[tokio::test]
async fn a_given_start_scores_stored_runs_again_by_the_crps_of_their_log_speeds() {
    let app = spawn_app().await;
    let mut squared = spec(&[], 1);
    squared.as_object_mut().unwrap().remove("compositions");
    squared["base"]["composition"] = json!("1:1:15");
    squared["target"] = json!({"speeds": [{"t_s": 1.0, "max_speed_um_s": 0.01}]});
    let mut crps = squared.clone();
    crps["name"] = json!("the same, by the CRPS of ln v");
    crps["target"]["speed_score"] = json!("crps_log");
    // An unknown score is refused.
    let mut unknown = squared.clone();
    unknown["target"]["speed_score"] = json!("absolute");
    let e = app.client.create_calibration(&unknown).await.unwrap_err();
    assert_eq!(problem_status(&e), 422, "{e:?}");
    assert_eq!(problem_fields(&e), vec!["/target/speed_score".to_string()]);

    let first = app.client.create_calibration(&squared).await.unwrap();
    let worker = app.register("w").await;
    let mut done = 0;
    while let Some(lease) = app.claim(worker).await {
        app.upload(&lease, merger_speeds(lease.config.seed))
            .await
            .unwrap();
        app.complete(&lease, 3).await;
        done += 1;
    }
    assert_eq!(done, 3);
    advance(&app.state, first.id).await.unwrap();
    let a = app.client.calibration(first.id).await.unwrap();
    // (0 + 0 + ln(100)²)/3: the one seed decides the term.
    let l = 100f64.ln();
    let term = a.points[0].speed_term.unwrap();
    assert!((term - l * l / 3.0).abs() < 1e-9, "{term}");
    assert!(a.objective.contains("(ln v/v_obs)²"), "{}", a.objective);

    // The same point again, given as the start of a calibration whose own start would
    // differ (another optimizer seed), scored by the fair CRPS of ln v: its runs are
    // served from the first calibration's, and the term is
    // ln(100)/3 − (4 ln(100))/(2·3·2) = 0.
    crps["seed"] = json!(9);
    crps["start"] = json!([first.points[0].x]);
    let mut outside = crps.clone();
    outside["start"] = json!([[1e-3]]);
    let e = app.client.create_calibration(&outside).await.unwrap_err();
    assert_eq!(problem_fields(&e), vec!["/start/0/0".to_string()]);
    // A point whose runs are all served from stored ones costs no core-hours, so a
    // budget smaller than one computed point still buys it.
    let cost = a.progress.core_hours_issued;
    assert!(cost > 0.0, "{:?}", a.progress);
    crps["budget"] = json!({"points": 1, "core_hours": cost / 2.0});
    let second = app.client.create_calibration(&crps).await.unwrap();
    assert_eq!(second.points.len(), 1, "{:?}", second.progress);
    assert_eq!(second.points[0].x, first.points[0].x);
    assert_eq!(second.progress.core_hours_issued, 0.0);
    assert!(app.claim(worker).await.is_none(), "every run was reused");
    advance(&app.state, second.id).await.unwrap();
    let b = app.client.calibration(second.id).await.unwrap();
    assert_eq!(b.points[0].state, "evaluated", "{:?}", b.points[0]);
    assert!(
        b.points[0].speed_term.unwrap().abs() < 1e-12,
        "{:?}",
        b.points[0]
    );
    assert!(
        b.objective.contains("CRPS of the seeds' ln v"),
        "{}",
        b.objective
    );
}
