//! Health, readiness, metrics and the OpenAPI document.

use crate::helpers::*;

#[tokio::test]
async fn health_readiness_metrics_and_openapi_answer() {
    let app = spawn_app().await;
    assert_eq!(app.client.health().await.unwrap().status, "ok");
    assert_eq!(app.client.ready().await.unwrap().status, "ready");

    app.create(&one_run_spec()).await;
    let second = app.create(&spec(1)).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    app.heartbeat(&lease, 0.1).await.unwrap();
    let mut stale = lease.clone();
    stale.lease_token = "x".into();
    assert!(
        app.heartbeat(&stale, 0.1)
            .await
            .unwrap_err()
            .is_stale_lease()
    );

    let text = app
        .http
        .get(format!("{}/metrics", app.address))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let second_queued = format!(
        "raftsweep_sweep_runs{{sweep=\"{}\",state=\"queued\"}} 2",
        second.id
    );
    for line in [
        "raftsweep_claims_total 1",
        "raftsweep_heartbeats_total 1",
        "raftsweep_stale_lease_rejections_total 1",
        "raftsweep_runs{state=\"running\"} 1",
        "raftsweep_workers 1",
        "raftsweep_workers_last_minute 1",
        // What an autoscaler reads: the first sweep's run is running, the second's two
        // are queued.
        "raftsweep_sweep_runs{sweep=\"1\",state=\"running\"} 1",
        "raftsweep_sweep_runs{sweep=\"1\",state=\"queued\"} 0",
        second_queued.as_str(),
        "raftsweep_claim_wait_seconds_count 1",
        "raftsweep_claims_empty_total 0",
    ] {
        assert!(text.lines().any(|l| l == line), "{line} not in\n{text}");
    }
    assert!(text.contains("raftsweep_http_requests_total{class=\"4xx\"}"));
    let oldest: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("raftsweep_oldest_claimable_run_seconds "))
        .and_then(|v| v.parse().ok())
        .expect("the oldest claimable run's age");
    assert!((0.0..60.0).contains(&oldest), "{oldest}");

    let (status, doc) = app.get_json("/openapi.json").await;
    assert_eq!(status, 200);
    assert!(doc["paths"]["/api/v1/sweeps/{id}/stats"]["get"].is_object());
    assert!(doc["components"]["schemas"]["Lease"].is_object());
}

#[tokio::test]
async fn readiness_fails_when_the_database_is_gone() {
    let app = spawn_app().await;
    app.state.db.reader.close().await;
    let err = app.client.ready().await.unwrap_err();
    assert_eq!(err.status(), Some(503));
}
