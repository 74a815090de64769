//! Creating, listing and reading sweeps.

use crate::helpers::*;
use raftsweep_api::ClientError;
use raftsweep_api::types::{RunState, SweepState};
use serde_json::json;

#[tokio::test]
async fn creating_a_sweep_returns_201_with_its_location_and_queued_runs() {
    let app = spawn_app().await;
    let resp = app
        .http
        .post(app.url("/sweeps"))
        .json(&spec(3))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status().as_u16(), 201);
    let location = resp.headers()["location"].to_str().unwrap().to_string();
    let view: raftsweep_api::types::SweepView = resp.json().await.unwrap();
    assert_eq!(location, format!("/api/v1/sweeps/{}", view.id));
    assert_eq!((view.cells, view.runs, view.counts.queued), (2, 6, 6));
    assert_eq!(view.state, SweepState::Active);
    assert_eq!((view.progress, view.eta_s), (0.0, None));
    assert_eq!(view.spec, spec(3));
    assert_eq!(view.normalized.seeds, vec![1, 2, 3]);
    assert!(view.created_at.ends_with('Z'));

    let again = app.client.sweep(view.id).await.unwrap();
    assert_eq!(again, view);
    let runs = app.client.all_runs(view.id, None).await.unwrap();
    assert_eq!(runs.len(), 6);
    assert!(runs.windows(2).all(|w| w[0].id < w[1].id));
    assert!(runs.iter().all(|r| r.state == RunState::Queued));
    assert_eq!(runs[0].eta_lo_pa_s_m, 1e-8);
    assert_eq!(runs[5].eta_lo_pa_s_m, 2e-8);
    assert_eq!(runs[0].progress.t_final_s, 1.0);
}

#[tokio::test]
async fn an_invalid_spec_gets_422_naming_every_bad_field_and_creates_nothing() {
    let app = spawn_app().await;
    let bad = json!({"composition": "1:1:15", "temperature_c": 40, "seeds": [1, 1],
                     "solver": {"level": 12}});
    let err = app.client.create_sweep(&bad, None).await.unwrap_err();
    let ClientError::Problem(p) = err else {
        panic!("{err:?}")
    };
    assert_eq!((p.status, p.kind.as_str()), (422, "/problems/validation"));
    let fields: Vec<&str> = p.errors.iter().map(|e| e.field.as_str()).collect();
    for f in ["/temperature_c", "/seeds/1", "/solver/level"] {
        assert!(fields.contains(&f), "{f} not in {fields:?}");
    }
    let dup = json!({"composition": "1:1:15", "eta_lo_pa_s_m": [1e-8, 1e-8]});
    let err = app.client.create_sweep(&dup, None).await.unwrap_err();
    let ClientError::Problem(p) = err else {
        panic!("{err:?}")
    };
    assert_eq!(p.errors[0].field, "/eta_lo_pa_s_m/1");
    let page = app.client.list_sweeps(None, 10).await.unwrap();
    assert!(page.items.is_empty());
}

#[tokio::test]
async fn a_sweep_over_the_run_limit_is_refused() {
    let app = spawn_app_with(|c| c.max_runs_per_sweep = 5).await;
    let err = app.client.create_sweep(&spec(3), None).await.unwrap_err();
    assert_eq!(err.status(), Some(422));
}

#[tokio::test]
async fn malformed_bodies_get_problem_documents_not_plain_text() {
    let app = spawn_app().await;
    let r = app
        .http
        .post(app.url("/sweeps"))
        .header("content-type", "application/json")
        .body("{not json")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 400);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let p: raftsweep_api::Problem = r.json().await.unwrap();
    assert_eq!(p.kind, "/problems/bad-request");

    let r = app
        .http
        .post(app.url("/sweeps"))
        .body(spec(1).to_string())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 400);
    assert_eq!(r.headers()["content-type"], "application/problem+json");

    let big = json!({"composition": "1:1:15", "name": "x".repeat(1536 * 1024)});
    let r = app
        .http
        .post(app.url("/sweeps"))
        .json(&big)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 413);

    let (status, body) = app.get_json("/sweeps/abc").await;
    assert_eq!((status, body["status"].as_u64()), (404, Some(404)));
    let (status, _) = app.get_json("/no/such/route").await;
    assert_eq!(status, 404);
}

#[tokio::test]
async fn an_idempotency_key_returns_the_first_sweep_and_refuses_a_different_body() {
    let app = spawn_app().await;
    let first = app
        .client
        .create_sweep(&spec(2), Some("key-1"))
        .await
        .unwrap();
    // Same document with its keys in another order and other spacing.
    let reordered: serde_json::Value =
        serde_json::from_str(&serde_json::to_string_pretty(&spec(2)).unwrap()).unwrap();
    let r = app
        .http
        .post(app.url("/sweeps"))
        .header("Idempotency-Key", "key-1")
        .json(&reordered)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let again: raftsweep_api::types::SweepView = r.json().await.unwrap();
    assert_eq!(again.id, first.id);

    let err = app
        .client
        .create_sweep(&spec(3), Some("key-1"))
        .await
        .unwrap_err();
    let ClientError::Problem(p) = err else {
        panic!("{err:?}")
    };
    assert_eq!(
        (p.status, p.errors[0].field.as_str()),
        (422, "Idempotency-Key")
    );
    let page = app.client.list_sweeps(None, 10).await.unwrap();
    assert_eq!(page.items.len(), 1);
}

#[tokio::test]
async fn sweeps_are_listed_newest_first_in_cursor_pages() {
    let app = spawn_app().await;
    let mut ids = Vec::new();
    for _ in 0..5 {
        ids.push(app.create(&one_run_spec()).await.id);
    }
    let p1 = app.client.list_sweeps(None, 2).await.unwrap();
    let p2 = app
        .client
        .list_sweeps(p1.next_cursor.as_deref(), 2)
        .await
        .unwrap();
    let p3 = app
        .client
        .list_sweeps(p2.next_cursor.as_deref(), 2)
        .await
        .unwrap();
    let seen: Vec<i64> = [&p1, &p2, &p3]
        .iter()
        .flat_map(|p| p.items.iter().map(|s| s.id))
        .collect();
    ids.reverse();
    assert_eq!(seen, ids);
    assert!(p3.next_cursor.is_none());
    assert_eq!(p1.items[0].runs, 1);
    assert_eq!(p1.items[0].counts.queued, 1);

    for (q, field) in [
        ("limit=0", "limit"),
        ("limit=501", "limit"),
        ("cursor=zz", "cursor"),
    ] {
        let (status, body) = app.get_json(&format!("/sweeps?{q}")).await;
        assert_eq!(status, 422, "{q}");
        assert_eq!(body["errors"][0]["field"], field, "{q}");
    }
    let (status, body) = app
        .get_json(&format!("/sweeps/{}/runs?state=done", ids[0]))
        .await;
    assert_eq!(
        (status, body["errors"][0]["field"].as_str()),
        (422, Some("state"))
    );
}

#[tokio::test]
async fn an_unknown_sweep_is_404() {
    let app = spawn_app().await;
    let err = app.client.sweep(999).await.unwrap_err();
    assert_eq!(err.status(), Some(404));
    assert_eq!(app.client.stats(999).await.unwrap_err().status(), Some(404));
    let err = app
        .client
        .download(999, raftsweep_api::client::Download::Timeseries)
        .await
        .unwrap_err();
    assert_eq!(err.status(), Some(404));
}

#[tokio::test]
async fn an_acknowledged_sweep_survives_a_restart() {
    let app = spawn_app().await;
    let view = app.create(&spec(2)).await;
    let app = app.restart().await;
    let again = app.client.sweep(view.id).await.unwrap();
    assert_eq!((again.id, again.runs, again.counts.queued), (view.id, 4, 4));
}

/// Claims and completes every claimable run (3 outputs each); the seeds run.
async fn finish_all(app: &TestApp, worker: i64) -> Vec<u64> {
    let mut seeds = Vec::new();
    while let Some(lease) = app.claim(worker).await {
        seeds.push(lease.config.seed);
        app.upload(&lease, counted_samples(&[5, 4, 3]))
            .await
            .unwrap();
        app.complete(&lease, 3).await;
    }
    seeds.sort_unstable();
    seeds
}

/// Claims and completes every claimable run; (seed, η_lo) in the order claimed.
async fn claim_order(app: &TestApp, worker: i64) -> Vec<(u64, f64)> {
    let mut order = Vec::new();
    while let Some(lease) = app.claim(worker).await {
        order.push((lease.config.seed, lease.config.eta_lo_pa_s_m));
        app.upload(&lease, counted_samples(&[5, 4, 3]))
            .await
            .unwrap();
        app.complete(&lease, 3).await;
    }
    order
}

#[tokio::test]
async fn runs_are_claimed_seed_by_seed_across_the_cells() {
    use raftsweep_api::types::AddSeeds;
    let app = spawn_app().await;
    let sweep = app.create(&spec(2)).await;
    let worker = app.register("w").await;
    let mut order = claim_order(&app, worker).await;
    // Every cell's seed 1 before any cell's seed 2, and the seeds added later the same way.
    let grow = AddSeeds {
        total: None,
        seeds: Some(vec![5, 4]),
    };
    app.client.add_seeds(sweep.id, &grow).await.unwrap();
    order.extend(claim_order(&app, worker).await);
    assert_eq!(
        order,
        [
            (1, 1e-8),
            (1, 2e-8),
            (2, 1e-8),
            (2, 2e-8),
            (5, 1e-8),
            (5, 2e-8),
            (4, 1e-8),
            (4, 2e-8)
        ]
    );
}

#[tokio::test]
async fn seeds_added_to_a_finished_sweep_run_and_join_its_statistics() {
    use raftsweep_api::types::AddSeeds;
    let app = spawn_app().await;
    let sweep = app.create(&spec(1)).await;
    let worker = app.register("w").await;
    assert_eq!(finish_all(&app, worker).await, [1, 1]);
    assert_eq!(
        app.client.sweep(sweep.id).await.unwrap().state,
        SweepState::Completed
    );
    let hours = sweep.normalized.estimate.unwrap().core_hours;

    // From 1 seed to 3: two more runs per cell, and the finished sweep reopens.
    let to_three = AddSeeds {
        total: Some(3),
        seeds: None,
    };
    let reply = app.client.add_seeds(sweep.id, &to_three).await.unwrap();
    assert_eq!(reply.runs_changed, 4);
    assert_eq!(reply.sweep.state, SweepState::Active);
    assert_eq!(reply.sweep.normalized.seeds, [1, 2, 3]);
    assert_eq!((reply.sweep.runs, reply.sweep.counts.queued), (6, 4));
    let grown = reply.sweep.normalized.estimate.unwrap().core_hours;
    assert!((grown / hours - 3.0).abs() < 1e-12, "{hours} → {grown}");
    assert_eq!(finish_all(&app, worker).await, [2, 2, 3, 3]);
    assert_eq!(
        app.client.sweep(sweep.id).await.unwrap().state,
        SweepState::Completed
    );
    let stats = app.client.stats(sweep.id).await.unwrap();
    for cell in &stats.cells {
        assert_eq!(cell.seeds_succeeded, 3, "{}", cell.cell_id);
    }

    // Asking again adds nothing and leaves the sweep as it is.
    let again = app.client.add_seeds(sweep.id, &to_three).await.unwrap();
    assert_eq!(again.runs_changed, 0);
    assert_eq!(again.sweep.state, SweepState::Completed);
    // A list adds the seeds it does not have.
    let listed = AddSeeds {
        total: None,
        seeds: Some(vec![3, 9]),
    };
    let reply = app.client.add_seeds(sweep.id, &listed).await.unwrap();
    assert_eq!(reply.runs_changed, 2);
    assert_eq!(reply.sweep.normalized.seeds, [1, 2, 3, 9]);
    assert_eq!(finish_all(&app, worker).await, [9, 9]);

    // Refusals name the field, or say why the sweep cannot grow.
    let fewer = AddSeeds {
        total: Some(2),
        seeds: None,
    };
    let e = app.client.add_seeds(sweep.id, &fewer).await.unwrap_err();
    assert_eq!(
        (problem_status(&e), problem_fields(&e)),
        (422, vec!["/total".to_string()])
    );
    let r = app
        .http
        .post(app.url(&format!("/sweeps/{}/seeds", sweep.id)))
        .json(&json!({"count": 3}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 422);
    let body = r.text().await.unwrap();
    assert!(body.contains("count"), "{body}");
    let e = app.client.add_seeds(999, &to_three).await.unwrap_err();
    assert_eq!(problem_status(&e), 404);
    // (Computed again, not served from the runs above: a sweep with runs to cancel.)
    let mut fresh = spec(1);
    fresh["reuse"] = json!(false);
    let other = app.create(&fresh).await;
    let cancelled = app.client.sweep_action(other.id, "cancel").await.unwrap();
    assert_eq!(
        cancelled.sweep.progress, 0.0,
        "cancelled before any run: nothing done, not 100 %"
    );
    let e = app.client.add_seeds(other.id, &to_three).await.unwrap_err();
    assert_eq!(problem_status(&e), 409);
}
