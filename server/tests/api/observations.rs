//! Observations beside a sweep, the envelope comparison, and the dashboard's pages.

use crate::helpers::*;
use serde_json::{Value, json};

/// The 2-cell × 3-seed sweep with cell 0's seeds fed domain counts [10, 5, 2],
/// [12, 7, 3] and [14, 9, 4] at t = 0, 0.5, 1 s (all completed); cell 1 stays empty.
/// The cell ids of both cells.
async fn counted_sweep(app: &TestApp) -> (i64, String, String) {
    let sweep = app.create(&spec(3)).await;
    let worker = app.register("w").await;
    for counts in [[10, 5, 2], [12, 7, 3], [14, 9, 4]] {
        let lease = claim_cell(app, worker, 1e-8).await;
        app.upload(&lease, counted_samples(&counts)).await.unwrap();
        app.complete(&lease, 3).await;
    }
    let stats = app.client.stats(sweep.id).await.unwrap();
    (
        sweep.id,
        stats.cells[0].cell_id.clone(),
        stats.cells[1].cell_id.clone(),
    )
}

async fn post_csv(app: &TestApp, id: i64, body: &str, query: &str) -> (u16, Value) {
    let r = app
        .http
        .post(app.url(&format!("/sweeps/{id}/observations{query}")))
        .header("Content-Type", "text/csv")
        .body(body.to_string())
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

#[tokio::test]
async fn observations_are_compared_with_the_envelope_held_from_each_output_time() {
    let app = spawn_app().await;
    let (id, c0, c1) = counted_sweep(&app).await;
    let csv = format!(
        "t_s,metric,value,cell_id,label\n\
         0.25,domain_count,8,{c0},v1\n\
         0.5,domain_count,4,{c0},v1\n\
         1,domain_count,3,{c0},v2\n\
         2,domain_count,3,{c0},v2\n\
         0.5,perimeter_R,1.5,,v2\n"
    );
    let (status, body) = post_csv(&app, id, &csv, "").await;
    assert_eq!(status, 201, "{body}");
    assert_eq!(body["stored"], 5);

    let env = app.client.envelope(id, "domain_count", None).await.unwrap();
    assert_eq!(env.rows.len(), 4, "{:?}", env.rows);
    // t = 0.25, between t = 0 (10, 12, 14) and t = 0.5 (5, 7, 9): the band holds t = 0's,
    // so 8 is outside, as the figure draws it (a line between the two would hold it).
    let r = &env.rows[0];
    assert_eq!((r.min, r.mean, r.max), (Some(10.0), Some(12.0), Some(14.0)));
    assert_eq!((r.n_seeds, r.inside), (3, Some(false)));
    assert_eq!(r.cell_id, c0);
    // t = 0.5: 4 is below the minimum 5.
    assert_eq!(
        (env.rows[1].min, env.rows[1].inside),
        (Some(5.0), Some(false))
    );
    // t = 1: 3 lies in [2, 4]; t = 2 is after the last output, not compared.
    assert_eq!(env.rows[2].inside, Some(true));
    assert_eq!((env.rows[3].inside, env.rows[3].min), (None, None));
    assert_eq!(
        (env.overall.compared, env.overall.inside),
        (3, 1),
        "{:?}",
        env.overall
    );
    assert_eq!(env.overall.fraction, Some(1.0 / 3.0));
    let v1 = env.by_label.iter().find(|l| l.key.as_deref() == Some("v1"));
    assert_eq!(v1.map(|l| (l.compared, l.inside)), Some((2, 0)));
    assert!(env.interpolation.starts_with("step-wise"));

    // An observation without a cell is compared with every cell; cell 1 has no
    // statistics, so its row is not compared.
    let env = app.client.envelope(id, "perimeter_R", None).await.unwrap();
    assert_eq!(env.rows.len(), 2);
    assert_eq!(
        env.rows
            .iter()
            .map(|r| r.cell_id.as_str())
            .collect::<Vec<_>>(),
        [c0.as_str(), c1.as_str()]
    );
    assert_eq!(env.rows[1].inside, None);
    // Only cell 1: the cell-0 observations are left out.
    let env = app
        .client
        .envelope(id, "domain_count", Some(&c1))
        .await
        .unwrap();
    assert!(env.rows.is_empty());

    // The CSV form has one line per row.
    let text = app
        .http
        .get(app.url(&format!("/sweeps/{id}/envelope.csv?metric=domain_count")))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines[0],
        "observation_id,cell_id,label,metric,t_s,value,n_seeds,min,mean,max,inside"
    );
    assert_eq!(lines.len(), 5);
    assert!(
        lines[1].ends_with(&format!(",{c0},v1,domain_count,0.25,8,3,10,12,14,false")),
        "{}",
        lines[1]
    );
    assert!(lines[4].ends_with(",2,3,0,,,,"), "{}", lines[4]);
}

#[tokio::test]
async fn bad_rows_get_422_naming_line_or_pointer_and_column_and_nothing_is_stored() {
    let app = spawn_app().await;
    let (id, c0, _) = counted_sweep(&app).await;
    let csv = format!(
        "t_s,metric,value,cell_id\n\
         0.5,domain_count,4,{c0}\n\
         -1,domain_count,four,\n\
         1,domains,3,nope\n"
    );
    let (status, body) = post_csv(&app, id, &csv, "").await;
    assert_eq!(status, 422, "{body}");
    let fields: Vec<&str> = body["errors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["field"].as_str().unwrap())
        .collect();
    assert_eq!(
        fields,
        [
            "line 3/t_s",
            "line 3/value",
            "line 4/metric",
            "line 4/cell_id"
        ]
    );
    let (status, list) = app.get_json(&format!("/sweeps/{id}/observations")).await;
    assert_eq!(status, 200);
    assert_eq!(list["observations"].as_array().unwrap().len(), 0);

    let r = app
        .http
        .post(app.url(&format!("/sweeps/{id}/observations")))
        .json(&json!([
            {"t_s": 0.5, "metric": "domain_count", "value": 4},
            {"t_s": 0.5, "metric": "energy", "value": 4},
            {"t_s": 0.5, "metric": "domain_count", "value": null}
        ]))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 422);
    let body: Value = r.json().await.unwrap();
    let fields: Vec<&str> = body["errors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["field"].as_str().unwrap())
        .collect();
    assert_eq!(fields, ["/1/metric", "/2/value"], "{body}");

    // Neither CSV nor JSON; an unknown sweep.
    let r = app
        .http
        .post(app.url(&format!("/sweeps/{id}/observations")))
        .header("Content-Type", "text/plain")
        .body("t_s,metric,value\n1,domain_count,2\n")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 400);
    assert_eq!(
        r.headers()["content-type"].to_str().unwrap(),
        "application/problem+json"
    );
    let (status, _) = post_csv(&app, 999, "t_s,metric,value\n1,domain_count,2\n", "").await;
    assert_eq!(status, 404);
    let (status, list) = app.get_json(&format!("/sweeps/{id}/observations")).await;
    assert_eq!(
        (status, list["observations"].as_array().unwrap().len()),
        (200, 0)
    );
}

#[tokio::test]
async fn replace_and_delete_by_label() {
    let app = spawn_app().await;
    let (id, _, _) = counted_sweep(&app).await;
    let rows = "t_s,metric,value,label\n0,domain_count,11,a\n0.5,domain_count,6,b\n";
    assert_eq!(post_csv(&app, id, rows, "").await.0, 201);
    // The same file again would count each measurement twice: refused, row by row,
    // and nothing stored.
    let (status, body) = post_csv(&app, id, rows, "").await;
    assert_eq!(status, 422, "{body}");
    assert_eq!(body["errors"][0]["field"], "line 2", "{body}");
    assert_eq!(body["errors"][1]["field"], "line 3", "{body}");
    assert!(
        body["errors"][0]["reason"]
            .as_str()
            .is_some_and(|r| r.contains("replace=true")),
        "{body}"
    );
    // Other measurements (one shares a time and label, with another value) are new.
    let more = "t_s,metric,value,label\n0,domain_count,12,a\n1,domain_count,3,b\n";
    assert_eq!(post_csv(&app, id, more, "").await.0, 201);
    let list = app.client.observations(id).await.unwrap();
    assert_eq!(list.observations.len(), 4);
    let (status, body) = post_csv(&app, id, rows, "?replace=true").await;
    assert_eq!(
        (status, &body["stored"], &body["deleted"]),
        (201, &json!(2), &json!(4))
    );
    let gone = app.client.delete_observations(id, Some("a")).await.unwrap();
    assert_eq!(gone.deleted, 1);
    let list = app.client.observations(id).await.unwrap();
    assert_eq!(list.observations.len(), 1);
    assert_eq!(list.observations[0].label.as_deref(), Some("b"));
    assert_eq!(list.observations[0].cell_id, None);
}

#[tokio::test]
async fn stats_of_one_metric_keep_only_that_metric_and_unknown_metrics_are_named() {
    let app = spawn_app().await;
    let (id, _, _) = counted_sweep(&app).await;
    let stats = app.client.stats_of(id, &["domain_count"]).await.unwrap();
    assert_eq!(stats.metrics.len(), raftsweep_api::columns::metrics().len());
    let p = &stats.cells[0].points[1];
    assert_eq!(p.metrics.keys().collect::<Vec<_>>(), ["domain_count"]);
    assert_eq!(
        (p.metrics["domain_count"].min, p.metrics["domain_count"].max),
        (5.0, 9.0)
    );
    let (status, body) = app
        .get_json(&format!("/sweeps/{id}/stats?metric=domain_count,energy"))
        .await;
    assert_eq!(status, 422);
    assert_eq!(body["errors"][0]["field"], "metric");
    let (status, body) = app
        .get_json(&format!("/sweeps/{id}/envelope?metric=energy"))
        .await;
    assert_eq!(
        (status, &body["errors"][0]["field"]),
        (422, &json!("metric"))
    );
}

#[tokio::test]
async fn the_dashboard_pages_and_assets_are_served_from_the_binary() {
    let app = spawn_app().await;
    for path in ["/", "/sweeps/1", "/runs/3"] {
        let r = app
            .http
            .get(format!("{}{path}", app.address))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 200, "{path}");
        assert_eq!(
            r.headers()["content-type"].to_str().unwrap(),
            "text/html; charset=utf-8"
        );
        assert!(
            r.headers()["content-security-policy"]
                .to_str()
                .unwrap()
                .starts_with("default-src 'self'")
        );
        assert!(r.text().await.unwrap().contains("/ui/app.js"));
    }
    let js = app
        .http
        .get(format!("{}/ui/uPlot.iife.min.js", app.address))
        .send()
        .await
        .unwrap();
    assert_eq!(js.status().as_u16(), 200);
    let etag = js.headers()["etag"].to_str().unwrap().to_string();
    assert!(js.text().await.unwrap().contains("uPlot"));
    let again = app
        .http
        .get(format!("{}/ui/uPlot.iife.min.js", app.address))
        .header("If-None-Match", &etag)
        .send()
        .await
        .unwrap();
    assert_eq!(again.status().as_u16(), 304);
    let missing = app
        .http
        .get(format!("{}/ui/nope.js", app.address))
        .send()
        .await
        .unwrap();
    assert_eq!(missing.status().as_u16(), 404);
    assert_eq!(
        missing.headers()["content-type"].to_str().unwrap(),
        "application/problem+json"
    );
}

/// The fair CRPS of an ensemble against y (the formula of docs/service.md, "Scores").
fn fair_crps(x: &[f64], y: f64) -> f64 {
    let m = x.len() as f64;
    let skill = x.iter().map(|a| (a - y).abs()).sum::<f64>() / m;
    let pairs: f64 = x
        .iter()
        .flat_map(|a| x.iter().map(move |b| (a - b).abs()))
        .sum();
    skill - pairs / (2.0 * m * (m - 1.0))
}

#[tokio::test]
async fn cells_are_ranked_by_the_fair_crps_of_their_seeds_against_the_observations() {
    let app = spawn_app().await;
    let sweep = app.create(&spec(3)).await;
    let worker = app.register("w").await;
    // Cell 0's seeds count [10, 5, 2], [12, 7, 3], [14, 9, 4]; cell 1's all [20, 15, 10].
    let mut cell0 = vec![[10, 5, 2], [12, 7, 3], [14, 9, 4]].into_iter();
    while let Some(lease) = app.claim(worker).await {
        let counts = if lease.config.eta_lo_pa_s_m == 1e-8 {
            cell0.next().unwrap()
        } else {
            [20, 15, 10]
        };
        app.upload(&lease, counted_samples(&counts)).await.unwrap();
        app.complete(&lease, 3).await;
    }
    let (s0, s1) = {
        let stats = app.client.stats(sweep.id).await.unwrap();
        (
            stats.cells[0].cell_id.clone(),
            stats.cells[1].cell_id.clone(),
        )
    };
    // Observations at t = 0.5 (7) and 0.75 (held from 0.5: 6), tied to no cell; one at
    // t = 5, after the last output (not compared).
    let (status, body) = post_csv(
        &app,
        sweep.id,
        "t_s,metric,value\n0.5,domain_count,7\n0.75,domain_count,6\n5,domain_count,1\n",
        "",
    )
    .await;
    assert_eq!(status, 201, "{body}");
    let scores = app
        .client
        .scores(sweep.id, "domain_count", raftsweep_api::types::Pool::Sweep)
        .await
        .unwrap();
    assert_eq!(scores.cells.len(), 2);
    let (best, worst) = (&scores.cells[0], &scores.cells[1]);
    assert_eq!((best.rank, best.cell_id.as_str()), (1, s0.as_str()));
    assert_eq!((worst.rank, worst.cell_id.as_str()), (2, s1.as_str()));
    let expected0 = (fair_crps(&[5.0, 7.0, 9.0], 7.0) + fair_crps(&[5.0, 7.0, 9.0], 6.0)) / 2.0;
    assert!((best.crps - expected0).abs() < 1e-12, "{best:?}");
    assert_eq!((best.compared, best.seeds, best.inside), (2, 3, 2));
    // Cell 1: every seed 15, so the score is the distance, with no seed noise.
    assert!((worst.crps - (8.0 + 9.0) / 2.0).abs() < 1e-12, "{worst:?}");
    assert_eq!(worst.std_error, Some(0.0));
    assert!(best.std_error.is_some_and(|e| e > 0.0));
    assert_eq!(worst.fraction_inside, 0.0);
    let (status, body) = app
        .get_json(&format!("/sweeps/{}/scores?metric=speed", sweep.id))
        .await;
    assert_eq!(status, 422);
    assert_eq!(body["errors"][0]["field"], "metric");
}
