//! The model axis, the cells listing and contrasts between cells (paired within a
//! composition, Welch across compositions), JSON and CSV, the summary contrast over a
//! window, and their bad inputs.

use crate::helpers::*;
use raftsweep_api::Model;
use raftsweep_api::types::{ContrastMethod, Pool, SummaryWindow};
use serde_json::{Value, json};

/// `nsch` and `ch` cells of one composition, three seeds, outputs at t = 0, 0.5, 1 s.
fn model_spec(composition: &str, models: Value) -> Value {
    json!({
        "name": "flow or not",
        "composition": composition,
        "model": models,
        "seeds": [1, 2, 3],
        "solver": {"level": 2, "t_final_s": 1, "output_every_s": 0.5}
    })
}

/// Domain counts at t = 0, 0.5, 1 s of seed `seed` of each model.
fn counts(model: Model, seed: u32) -> [u32; 3] {
    let half = match model {
        Model::Nsch => [6, 9, 13][seed as usize - 1],
        Model::Ch => [5, 7, 10][seed as usize - 1],
    };
    [20, half, 2 + seed]
}

/// Claims and completes every run of the server's queue with [`counts`] (`ch_half`
/// overrides the ch counts at t = 0.5).
async fn feed(app: &TestApp, ch_half: Option<[u32; 3]>) {
    let worker = app.register("w").await;
    while let Some(lease) = app.claim(worker).await {
        let seed = lease.config.seed as u32;
        let mut c = counts(lease.config.model, seed);
        if let (Model::Ch, Some(h)) = (lease.config.model, ch_half) {
            c[1] = h[seed as usize - 1];
        }
        app.upload(&lease, counted_samples(&c)).await.unwrap();
        app.complete(&lease, 3).await;
    }
}

#[tokio::test]
async fn a_model_axis_makes_one_cell_per_model_with_the_same_seeds() {
    let app = spawn_app().await;
    let sweep = app
        .create(&model_spec("1:1:15", json!(["nsch", "ch"])))
        .await;
    assert_eq!((sweep.cells, sweep.runs), (2, 6));
    assert_eq!(sweep.normalized.model, vec![Model::Nsch, Model::Ch]);
    let cells = app.client.cells(sweep.id).await.unwrap().cells;
    assert_eq!(cells.len(), 2);
    assert_eq!((cells[0].model, cells[1].model), (Model::Nsch, Model::Ch));
    assert_eq!((cells[0].level, cells[0].runs), (2, 3));
    // The dimensionless numbers of the published 1:1:15 cell at level 2: Pe ≈ 1.5e-3,
    // ε/h = 0.02 · 8 · 0.3.
    let d = cells[0].dimensionless;
    assert!((d.peclet - 1.4975e-3).abs() < 1e-6, "{}", d.peclet);
    assert!((d.epsilon_over_h - 0.048).abs() < 1e-12);
    let runs = app.client.all_runs(sweep.id, None).await.unwrap();
    assert_eq!(
        runs.iter().filter(|r| r.model == Model::Ch).count(),
        3,
        "{runs:?}"
    );
    // The axis is given once: in the solver object too is an error naming it.
    let mut doc = model_spec("1:1:15", json!("ch"));
    doc["solver"]["model"] = json!("nsch");
    let r = app
        .http
        .post(app.url("/sweeps"))
        .json(&doc)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 422);
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["errors"][0]["field"], "/solver/model", "{body}");
}

#[tokio::test]
async fn paired_contrasts_difference_the_seeds_and_welch_compares_compositions() {
    let app = spawn_app().await;
    let one = app
        .create(&model_spec("1:1:15", json!(["nsch", "ch"])))
        .await;
    let other = app.create(&model_spec("1:2:25", json!("ch"))).await;
    feed(&app, None).await;
    let cells = app.client.cells(one.id).await.unwrap().cells;
    let (nsch, ch) = (&cells[0].cell_id, &cells[1].cell_id);

    // nsch − ch at t = 0.5: differences 1, 2, 3 → 2 ± t₂ · 1/√3.
    let c = app
        .client
        .contrast(one.id, "domain_count", nsch, ch, None)
        .await
        .unwrap();
    assert_eq!(c.method, ContrastMethod::Paired);
    assert_eq!((c.points.len(), c.unmatched_times), (3, 0));
    let p = &c.points[1];
    assert_eq!((p.t_s, p.n_a, p.n_b, p.difference), (0.5, 3, 3, 2.0));
    let half = 4.302_653 / 3f64.sqrt();
    assert!((p.ci_low.unwrap() - (2.0 - half)).abs() < 1e-5, "{p:?}");
    assert!((p.ci_high.unwrap() - (2.0 + half)).abs() < 1e-5, "{p:?}");
    assert_eq!(p.df, Some(2.0));
    // Equal counts differ by exactly zero.
    assert_eq!(
        (c.points[0].difference, c.points[0].ci_low),
        (0.0, Some(0.0))
    );
    assert!(c.a.label.contains("nsch, level 2"), "{}", c.a.label);

    // Across compositions the same seed draws another c⁰: Welch. 1:2:25 ch at 0.5 is
    // 5, 7, 10 as well, against nsch's 6, 9, 13.
    let b_cell = app.client.cells(other.id).await.unwrap().cells[0]
        .cell_id
        .clone();
    let w = app
        .client
        .contrast(one.id, "domain_count", nsch, &b_cell, Some(other.id))
        .await
        .unwrap();
    assert_eq!(w.method, ContrastMethod::Welch);
    assert!(
        w.method_reason.starts_with("area fractions differ"),
        "{}",
        w.method_reason
    );
    let q = &w.points[1];
    let (ma, va): (f64, f64) = (28.0 / 3.0, 37.0 / 3.0);
    let (mb, vb): (f64, f64) = (22.0 / 3.0, 19.0 / 3.0);
    assert!((q.difference - (ma - mb)).abs() < 1e-12);
    let (qa, qb) = (va / 3.0, vb / 3.0);
    let nu = (qa + qb).powi(2) / (qa * qa / 2.0 + qb * qb / 2.0);
    assert!((q.df.unwrap() - nu).abs() < 1e-9, "{q:?}");
    assert!(q.ci_low.unwrap() < q.difference && q.difference < q.ci_high.unwrap());

    // CSV: a header and one row per time.
    let r = app
        .http
        .get(app.url(&format!("/sweeps/{}/contrasts.csv?a={nsch}&b={ch}", one.id)))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let text = r.text().await.unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines[0].starts_with("metric,a_sweep_id,a_cell_id,b_sweep_id,b_cell_id,method,t_s"));
    assert_eq!(lines.len(), 4);
    assert!(lines[2].contains(",paired,0.5,3,3,"), "{}", lines[2]);
}

#[tokio::test]
async fn a_bad_contrast_query_names_the_field() {
    let app = spawn_app().await;
    let one = app
        .create(&model_spec("1:1:15", json!(["nsch", "ch"])))
        .await;
    let cells = app.client.cells(one.id).await.unwrap().cells;
    let a = &cells[0].cell_id;
    for (query, field, says) in [
        (format!("a={a}"), "b", "is required"),
        (format!("a=nope&b={a}"), "a", "has no cell \"nope\""),
        (
            format!("a={a}&b={a}&metric=colour"),
            "metric",
            "unknown metric",
        ),
    ] {
        let (status, body) = app
            .get_json(&format!("/sweeps/{}/contrasts?{query}", one.id))
            .await;
        assert_eq!(status, 422, "{query}: {body}");
        assert_eq!(body["errors"][0]["field"], field, "{body}");
        let reason = body["errors"][0]["reason"].as_str().unwrap_or_default();
        assert!(reason.contains(says), "{reason}");
    }
    let (status, _) = app
        .get_json(&format!(
            "/sweeps/{}/contrasts?a={a}&b={a}&b_sweep=99",
            one.id
        ))
        .await;
    assert_eq!(status, 404);
    let (status, _) = app.get_json("/sweeps/99/cells").await;
    assert_eq!(status, 404);
}

#[tokio::test]
async fn the_same_cell_in_two_sweeps_pairs_the_seeds_they_share_and_welch_compares_disjoint_ones() {
    let app = spawn_app().await;
    let mut doc = model_spec("1:1:15", json!("ch"));
    let first = app.create(&doc).await;
    doc["seeds"] = json!([4, 5, 6]);
    let disjoint = app.create(&doc).await;
    doc["seeds"] = json!([2, 3, 4, 5]);
    let overlapping = app.create(&doc).await;
    let worker = app.register("w").await;
    // Counts at t = 0.5 of seed s: 4 + s in every sweep (same seed, same run).
    while let Some(lease) = app.claim(worker).await {
        let s = lease.config.seed as u32;
        app.upload(&lease, counted_samples(&[20, 4 + s, 2]))
            .await
            .unwrap();
        app.complete(&lease, 3).await;
    }
    let cell = |id| {
        let app = &app;
        async move { app.client.cells(id).await.unwrap().cells[0].cell_id.clone() }
    };
    let (a, b, c) = (
        cell(first.id).await,
        cell(disjoint.id).await,
        cell(overlapping.id).await,
    );

    // Seeds 1–3 against 4–6: nothing to pair, so Welch over all six, never an empty table.
    let w = app
        .client
        .contrast(first.id, "domain_count", &a, &b, Some(disjoint.id))
        .await
        .unwrap();
    assert_eq!(w.method, ContrastMethod::Welch);
    assert!(w.method_reason.contains("no seeds"), "{}", w.method_reason);
    assert_eq!(w.points.len(), 3);
    let p = &w.points[1];
    assert_eq!((p.n_a, p.n_b, p.mean_a, p.mean_b), (3, 3, 6.0, 9.0));
    assert_eq!(p.difference, -3.0);
    assert!(p.ci_low.unwrap() < -3.0 && -3.0 < p.ci_high.unwrap());

    // Seeds 1–3 against 2–5: paired over seeds 2 and 3, whose runs are the same, so
    // the difference is exactly zero.
    let paired = app
        .client
        .contrast(first.id, "domain_count", &a, &c, Some(overlapping.id))
        .await
        .unwrap();
    assert_eq!(paired.method, ContrastMethod::Paired);
    assert!(
        paired
            .method_reason
            .contains("3 seeds of one cell only left out"),
        "{}",
        paired.method_reason
    );
    let q = &paired.points[1];
    assert_eq!((q.n_a, q.n_b, q.difference), (2, 2, 0.0));
}

#[tokio::test]
async fn a_window_adds_the_summary_contrast_of_the_seeds_time_averages() {
    let app = spawn_app().await;
    let one = app
        .create(&model_spec("1:1:15", json!(["nsch", "ch"])))
        .await;
    feed(&app, None).await;
    let cells = app.client.cells(one.id).await.unwrap().cells;
    let (nsch, ch) = (&cells[0].cell_id, &cells[1].cell_id);
    let window = |from_s, to_s, margin| SummaryWindow {
        from_s,
        to_s,
        margin,
    };
    let summary = |w| {
        let app = &app;
        async move {
            app.client
                .contrast_summary(one.id, "domain_count", nsch, ch, None, Pool::Sweep, w)
                .await
        }
    };

    // Over [0.25, 1]: 20 held on [0.25, 0.5), the t = 0.5 count on [0.5, 1); the seeds'
    // differences are (0.5/0.75)·(1, 2, 3) = 2/3, 4/3, 2.
    let c = summary(window(0.25, 1.0, Some(5.0))).await.unwrap();
    assert_eq!(c.points.len(), 3, "the per-time contrast is unchanged");
    let s = c.summary.expect("a summary");
    assert_eq!((s.from_s, s.to_s, s.n, s.left_out), (0.25, 1.0, 3, 0));
    assert!((s.difference - 4.0 / 3.0).abs() < 1e-12, "{s:?}");
    assert!(!s.all_equal);
    // All three positive: 2 of the 8 sign assignments.
    assert_eq!((s.p_permutation, s.permutations, s.exact), (0.25, 8, true));
    // s_d = 2/3, se = (2/3)/√3 on 2 df, t₀.₉₇₅,₂ = 4.302653.
    let se = (2.0 / 3.0) / 3f64.sqrt();
    assert!((s.ci_low.unwrap() - (4.0 / 3.0 - 4.302_653 * se)).abs() < 1e-5);
    assert!((s.ci_high.unwrap() - (4.0 / 3.0 + 4.302_653 * se)).abs() < 1e-5);
    assert_eq!(s.df, Some(2.0));
    // TOST at ±5 on 2 df, whose distribution function is ½ + t/(2√(2 + t²)).
    let cdf = |t: f64| 0.5 + t / (2.0 * (2.0 + t * t).sqrt());
    let d = 4.0 / 3.0;
    let p_tost = (1.0 - cdf((d + 5.0) / se)).max(cdf((d - 5.0) / se));
    assert!((s.p_tost.unwrap() - p_tost).abs() < 1e-9, "{s:?} {p_tost}");
    assert_eq!((s.margin, s.equivalent), (Some(5.0), Some(p_tost < 0.05)));
    assert!(s.method.starts_with("paired"), "{}", s.method);

    // Over [0, 0.25] every seed holds its initial 20 in both cells: no spread, no
    // interval, and equivalent within any margin.
    let s = summary(window(0.0, 0.25, Some(0.5)))
        .await
        .unwrap()
        .summary
        .unwrap();
    assert!(s.all_equal, "{s:?}");
    assert_eq!((s.difference, s.ci_low, s.ci_high), (0.0, None, None));
    assert_eq!(
        (s.p_permutation, s.p_tost, s.equivalent),
        (1.0, None, Some(true))
    );

    // Without a window there is no summary field at all.
    let (status, body) = app
        .get_json(&format!("/sweeps/{}/contrasts?a={nsch}&b={ch}", one.id))
        .await;
    assert_eq!(status, 200);
    assert!(body.get("summary").is_none(), "{body}");

    // The CSV with a window is the summary's one row.
    let text = app
        .http
        .get(app.url(&format!(
            "/sweeps/{}/contrasts.csv?a={nsch}&b={ch}&from_s=0.25&to_s=1",
            one.id
        )))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 2, "{text}");
    assert!(
        lines[0]
            .starts_with("metric,a_sweep_id,a_cell_id,b_sweep_id,b_cell_id,method,from_s,to_s,n,"),
        "{}",
        lines[0]
    );
    assert!(lines[1].contains(",paired,0.25,1,3,3,3,0,"), "{}", lines[1]);

    // The OpenAPI document shows the summary.
    let (_, doc) = app.get_json("/openapi.json").await;
    assert!(doc["components"]["schemas"]["ContrastSummary"].is_object());
    let props = &doc["components"]["schemas"]["Contrast"]["properties"];
    assert!(props["summary"].is_object(), "{props}");
}

#[tokio::test]
async fn a_bad_window_or_margin_names_the_field() {
    let app = spawn_app().await;
    let one = app
        .create(&model_spec("1:1:15", json!(["nsch", "ch"])))
        .await;
    feed(&app, None).await;
    let cells = app.client.cells(one.id).await.unwrap().cells;
    let (a, b) = (&cells[0].cell_id, &cells[1].cell_id);
    for (query, field, says) in [
        ("from_s=abc&to_s=1", "from_s", "must be a number"),
        ("from_s=0", "to_s", "is required with from_s"),
        ("to_s=1", "from_s", "is required with to_s"),
        ("from_s=-1&to_s=1", "from_s", "must be a number in [0,"),
        ("from_s=0&to_s=inf", "to_s", "must be a number"),
        ("from_s=0.5&to_s=0.5", "to_s", "must be after from_s"),
        ("from_s=0.5&to_s=0.25", "to_s", "must be after from_s"),
        ("from_s=0&to_s=2", "to_s", "after the last output of cell a"),
        (
            "from_s=0&to_s=1&margin=0",
            "margin",
            "must be a positive number",
        ),
        (
            "from_s=0&to_s=1&margin=-1",
            "margin",
            "must be a positive number",
        ),
        (
            "from_s=0&to_s=1&margin=NaN",
            "margin",
            "must be a positive number",
        ),
        ("from_s=0&to_s=1&margin=1e13", "margin", "at most 1e12"),
        ("margin=1", "margin", "needs a window"),
    ] {
        for file in ["contrasts", "contrasts.csv"] {
            let (status, body) = app
                .get_json(&format!("/sweeps/{}/{file}?a={a}&b={b}&{query}", one.id))
                .await;
            assert_eq!(status, 422, "{query}: {body}");
            assert_eq!(body["errors"][0]["field"], field, "{query}: {body}");
            let reason = body["errors"][0]["reason"].as_str().unwrap_or_default();
            assert!(reason.contains(says), "{query}: {reason}");
        }
    }
}

#[tokio::test]
async fn seeds_that_have_not_reached_the_window_end_are_left_out() {
    let app = spawn_app().await;
    let one = app
        .create(&model_spec("1:1:15", json!(["nsch", "ch"])))
        .await;
    let worker = app.register("w").await;
    // Every run but nsch seed 3 completes; that one has uploaded t = 0 and 0.5 only.
    while let Some(lease) = app.claim(worker).await {
        let seed = lease.config.seed as u32;
        let c = counts(lease.config.model, seed);
        if lease.config.model == Model::Nsch && seed == 3 {
            app.upload(&lease, counted_samples(&c[..2])).await.unwrap();
            continue;
        }
        app.upload(&lease, counted_samples(&c)).await.unwrap();
        app.complete(&lease, 3).await;
    }
    let cells = app.client.cells(one.id).await.unwrap().cells;
    let (nsch, ch) = (&cells[0].cell_id, &cells[1].cell_id);
    let w = SummaryWindow {
        from_s: 0.25,
        to_s: 1.0,
        margin: None,
    };
    let s = app
        .client
        .contrast_summary(one.id, "domain_count", nsch, ch, None, Pool::Sweep, w)
        .await
        .unwrap()
        .summary
        .unwrap();
    // Paired over seeds 1 and 2; seed 3 of nsch not at t = 1, so ch's seed 3 is
    // unpaired: two left out.
    assert_eq!((s.n, s.left_out), (2, 2), "{s:?}");
    assert!((s.difference - 1.0).abs() < 1e-12, "(2/3 + 4/3)/2: {s:?}");
    assert!(
        s.method.contains("1 without outputs over the whole window")
            && s.method.contains("1 without a partner"),
        "{}",
        s.method
    );
}
