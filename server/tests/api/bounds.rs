//! What a careless or hostile client cannot do: specs that would take a worker down,
//! samples outside a run's schedule, completions that skip outputs, heartbeats that
//! rewrite the run, unbounded registrations and query parameters that are ignored.

use crate::helpers::*;
use raftsweep_api::ClientError;
use raftsweep_api::types::{
    CompleteRun, FailRun, FailureClass, Heartbeat, Progress, RegisterWorker, RunState,
};
use serde_json::{Value, json};

#[tokio::test]
async fn specs_that_would_exhaust_a_worker_are_refused_with_the_field_named() {
    let app = spawn_app().await;
    let cases: [(Value, &str); 6] = [
        (json!({"output_every_s": 1e-9}), "/solver/output_every_s"),
        (json!({"t_final_s": 1e308}), "/solver/t_final_s"),
        (json!({"threads": 65535}), "/solver/threads"),
        (json!({"model": "nsch", "level": 7}), "/solver/level"),
        (
            json!({"dt_min_s": 1e-7, "dt_max_s": 1e-7, "dt_initial_s": 1e-7}),
            "/solver/dt_max_s",
        ),
        (json!({"max_wall_s": 0}), "/solver/max_wall_s"),
    ];
    for (solver, field) in cases {
        let spec = json!({"composition": "1:1:15", "seeds": [1], "solver": solver});
        let e = app.client.create_sweep(&spec, None).await.unwrap_err();
        assert_eq!(problem_status(&e), 422, "{solver}");
        assert!(
            problem_fields(&e).contains(&field.to_string()),
            "{solver}: {e:?}"
        );
    }
    // Level 7 without flow fits (0.18 GB × 4.3² per level above 5).
    let spec = json!({"composition": "1:1:15", "seeds": [1],
                      "solver": {"model": "ch", "level": 7, "t_final_s": 1}});
    app.client.create_sweep(&spec, None).await.unwrap();
}

#[tokio::test]
async fn a_sweep_is_stored_once_per_cell_and_one_that_would_store_too_much_is_refused() {
    let app = spawn_app().await;
    // 4,000 seeds of a long output grid: one copy of the configuration, not 4,000.
    let times: Vec<f64> = (1..=20_000).map(|i| f64::from(i) * 1e-3).collect();
    let spec = json!({"composition": "1:1:15", "seeds": {"count": 4000},
                      "solver": {"t_final_s": 25, "output_times_s": times}});
    let body = serde_json::to_vec(&spec).unwrap().len();
    let sweep = app.client.create_sweep(&spec, None).await.unwrap();
    assert_eq!(sweep.runs, 4000);
    let stored: i64 = sqlx::query_scalar(
        "SELECT (SELECT SUM(LENGTH(cell_json)) FROM cells WHERE sweep_id = ?1)
              + (SELECT LENGTH(spec_json) + LENGTH(normalized_json) FROM sweeps WHERE id = ?1)",
    )
    .bind(sweep.id)
    .fetch_one(&app.state.db.reader)
    .await
    .unwrap();
    assert!(
        stored < 4 * body as i64,
        "{stored} bytes stored for a {body}-byte spec"
    );
    // The whole database, runs included, is a few copies of the spec, not 4,000: a
    // configuration per run would make it 4,000 times the grid.
    let db_bytes: i64 = sqlx::query_scalar(
        "SELECT page_count * page_size FROM pragma_page_count(), pragma_page_size()",
    )
    .fetch_one(&app.state.db.reader)
    .await
    .unwrap();
    assert!(
        db_bytes < 20 * body as i64,
        "a {db_bytes}-byte database for a {body}-byte spec"
    );
    // The same grid over 1,000 cells would store well over 64 MiB: refused, the grid named.
    let spec = json!({"composition": "1:1:15", "seeds": [1],
                      "eta_lo_pa_s_m": {"min": 1e-8, "max": 5e-8, "steps": 1000},
                      "solver": {"t_final_s": 25, "output_times_s": times}});
    let e = app.client.create_sweep(&spec, None).await.unwrap_err();
    assert_eq!(problem_status(&e), 422);
    assert!(
        problem_fields(&e).contains(&"/solver/output_times_s".to_string()),
        "{e:?}"
    );
}

#[tokio::test]
async fn a_huge_list_of_bad_seeds_answers_with_the_first_hundred_problems() {
    let app = spawn_app().await;
    let seeds: Vec<i64> = (0..50_000).map(|i| -i - 1).collect();
    let spec = json!({"composition": "1:1:15", "seeds": seeds});
    let e = app.client.create_sweep(&spec, None).await.unwrap_err();
    let ClientError::Problem(p) = &e else {
        panic!("{e:?}")
    };
    assert_eq!(p.errors.len(), 100);
    assert!(
        p.detail
            .as_deref()
            .is_some_and(|d| d.starts_with("50000 fields")),
        "{:?}",
        p.detail
    );
}

#[tokio::test]
async fn samples_outside_the_schedule_are_refused_and_complete_needs_every_output() {
    let app = spawn_app().await;
    app.create(&one_run_spec()).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();

    // The schedule is t = 0, 0.5, 1 s.
    let mut wrong_index = sample(4_294_967_295, 0.5, 1.0, 3);
    let e = app
        .upload(&lease, vec![wrong_index.clone()])
        .await
        .unwrap_err();
    assert_eq!(problem_fields(&e), ["/samples/0/output_index"]);
    wrong_index.output_index = 1;
    wrong_index.sample.t_s = -0.5;
    let e = app
        .upload(&lease, vec![sample(0, 0.0, 1.0, 3), wrong_index])
        .await
        .unwrap_err();
    assert_eq!(problem_fields(&e), ["/samples/1/t_s"]);
    let mut huge = sample(2, 1.0, 1.0, 3);
    huge.sample.energy_ch = -1e308;
    let e = app.upload(&lease, vec![huge]).await.unwrap_err();
    assert_eq!(problem_fields(&e), ["/samples/0/energy_ch"]);
    // A refused batch stores nothing, not even its good samples.
    let series = app.client.timeseries(lease.run_id).await.unwrap();
    assert!(series.samples.is_empty());

    // Completing with none, or with the worker's own smaller count, is refused.
    let complete = |outputs| CompleteRun {
        lease_token: lease.lease_token.clone(),
        outputs,
        summary: json!({}),
    };
    let e = app
        .client
        .complete(lease.run_id, &complete(0))
        .await
        .unwrap_err();
    assert_eq!(problem_fields(&e), ["/outputs"]);
    app.upload(&lease, three_samples([1.0; 3])[..2].to_vec())
        .await
        .unwrap();
    let e = app
        .client
        .complete(lease.run_id, &complete(3))
        .await
        .unwrap_err();
    assert!(
        format!("{e:?}").contains("2 of the run's 3 samples"),
        "{e:?}"
    );
    app.upload(&lease, three_samples([1.0; 3])).await.unwrap();
    app.complete(&lease, 3).await;
    let run = app.client.run(lease.run_id).await.unwrap();
    assert_eq!(run.state, RunState::Succeeded);
}

#[tokio::test]
async fn a_heartbeat_cannot_change_the_runs_final_time() {
    let app = spawn_app().await;
    app.create(&one_run_spec()).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    app.client
        .heartbeat(
            lease.run_id,
            &Heartbeat {
                lease_token: lease.lease_token.clone(),
                progress: Progress {
                    t_s: 7.0,
                    t_final_s: 0.0,
                    steps: 3,
                    wall_s: 0.1,
                },
            },
        )
        .await
        .unwrap();
    let (_, run) = app.get_json(&format!("/runs/{}", lease.run_id)).await;
    assert_eq!(run["progress"]["t_final_s"], 1.0, "{run}");
    assert_eq!(run["progress"]["t_s"], 1.0, "clipped to t_final: {run}");
}

#[tokio::test]
async fn registrations_are_bounded_and_cannot_carry_control_characters() {
    let app = spawn_app().await;
    let reg = |name: &str, host: String, version: &str, concurrency| RegisterWorker {
        name: name.into(),
        host,
        concurrency,
        version: version.into(),
    };
    let e = app
        .client
        .register(&reg("w", "h".repeat(1_500_000), "0", 1))
        .await
        .unwrap_err();
    assert_eq!(problem_fields(&e), ["/host"]);
    let e = app
        .client
        .register(&reg("w\nlevel=ERROR forged", "h".into(), "0", 0))
        .await
        .unwrap_err();
    assert_eq!(problem_fields(&e), ["/name", "/concurrency"]);
    app.client
        .register(&reg("w", "node-1.cluster".into(), "0.1.0", 2))
        .await
        .unwrap();
}

#[tokio::test]
async fn sweeps_filter_by_state_and_name_and_unknown_parameters_are_refused() {
    let app = spawn_app().await;
    let mut a = one_run_spec();
    a["name"] = json!("Alpha study");
    let a = app.create(&a).await;
    let mut b = one_run_spec();
    b["name"] = json!("beta");
    let b = app.create(&b).await;
    app.client.sweep_action(b.id, "cancel").await.unwrap();

    let ids = |v: &Value| -> Vec<i64> {
        v["items"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| i["id"].as_i64().unwrap())
            .collect()
    };
    let (s, v) = app.get_json("/sweeps?state=cancelled").await;
    assert_eq!((s, ids(&v)), (200, vec![b.id]));
    let (s, v) = app.get_json("/sweeps?name=ALPHA").await;
    assert_eq!((s, ids(&v)), (200, vec![a.id]));
    let (s, v) = app.get_json("/sweeps?state=done").await;
    assert_eq!(s, 422, "{v}");
    let (s, v) = app.get_json("/sweeps?sate=cancelled").await;
    assert_eq!(s, 400, "{v}");
    assert!(v["detail"].as_str().unwrap().contains("sate"), "{v}");
    let (s, _) = app
        .get_json(&format!("/sweeps/{}/runs?limit=5&colour=red", a.id))
        .await;
    assert_eq!(s, 400);
}

#[tokio::test]
async fn a_run_past_its_wall_clock_limit_fails_without_a_retry() {
    let app = spawn_app().await;
    app.create(&one_run_spec()).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    let reply = app
        .client
        .fail(
            lease.run_id,
            &FailRun {
                lease_token: lease.lease_token.clone(),
                class: FailureClass::WallLimit,
                error: "wall-clock limit reached at t = 0.2 s".into(),
            },
        )
        .await
        .unwrap();
    assert_eq!(reply.state, RunState::Failed);
    let run = app.client.run(lease.run_id).await.unwrap();
    assert_eq!(run.attempts[0].error_class, Some(FailureClass::WallLimit));
}
