//! Calibrations as a user meets them: the `raftsweep` CLI (`calibrate --watch`,
//! `calibration ID` with its table and actions, `calibrations`) and the dashboard's
//! calibration page (the objective chart, the points table, the best point's envelope
//! against the target), each against a real server with two in-process workers.

use crate::dashboard::{click_confirmed, js, open_browser, until};
use crate::helpers::*;
use fantoccini::Locator;
use raftsweep_api::calibration::{CalibrationState, CalibrationView};
use serde_json::{Value, json};
use std::process::{Command, Output};
use std::time::Duration;

/// A calibration over D of one level-1 `ch` cell to t = 1 s, 2 seeds per point, 4
/// points two at a time, scored against energies given inline (the means of seeds 101
/// and 102 at D = 1e-5 cm²/s; the machinery is tested here, not the recovery).
fn spec(name: &str) -> Value {
    json!({
        "name": name,
        "base": {
            "composition": "1:1:15",
            "eta_lo_pa_s_m": [3e-8],
            "eta_ld_pa_s_m": [3e-9],
            "line_tension_pn": [1.4],
            "solver": {"model": "ch", "level": 1, "t_final_s": 1, "output_times_s": [0.1, 0.2, 0.5, 1]}
        },
        "free": [{"param": "diffusivity_cm2_s", "min": 1e-6, "max": 1e-4}],
        "seeds_per_point": 3,
        "budget": {"points": 4},
        "batch": 2,
        "target": {
            "metric": "energy_ch",
            "observations": [
                {"t_s": 0.1, "value": 0.0585}, {"t_s": 0.2, "value": 0.0568},
                {"t_s": 0.5, "value": 0.0548}, {"t_s": 1, "value": 0.0528}
            ]
        }
    })
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).to_string()
}

#[tokio::test]
async fn the_cli_starts_watches_shows_and_controls_a_calibration() {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(
        dir.path(),
        ServerOptions {
            local_workers: 2,
            ..Default::default()
        },
    );
    let file = dir.path().join("calibration.json");
    std::fs::write(&file, spec("cli calibration").to_string()).unwrap();
    let file = file.to_str().unwrap();

    // A bad field: one line naming it, exit 2, nothing created.
    let bad = dir.path().join("bad.json");
    let mut doc = spec("bad");
    doc["free"][0]["min"] = json!(0);
    std::fs::write(&bad, doc.to_string()).unwrap();
    let refused = raftsweep(&server, &["calibrate", bad.to_str().unwrap()]);
    assert_eq!(refused.status.code(), Some(2), "{}", text(&refused));
    let err = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(err.lines().count(), 1, "{}", text(&refused));
    assert!(
        err.starts_with("error: /free/0/min: "),
        "{}",
        text(&refused)
    );

    // Started and followed to the end (the bar is hidden without a terminal: a line
    // per change), then the table.
    let run = tokio::task::spawn_blocking({
        let server_address = server.address.clone();
        let file = file.to_string();
        move || {
            Command::new(bin("raftsweep"))
                .args(["--server", &server_address, "calibrate", &file, "--watch"])
                .output()
                .expect("run raftsweep")
        }
    });
    let watched = tokio::time::timeout(Duration::from_secs(600), run)
        .await
        .unwrap_or_else(|_| panic!("calibrate --watch did not end\n{}", server.logs()))
        .unwrap();
    assert!(
        watched.status.success(),
        "{}\n{}",
        text(&watched),
        server.logs()
    );
    let out = stdout(&watched);
    let id: i64 = out
        .strip_prefix("calibration ")
        .and_then(|r| r.split_whitespace().next())
        .and_then(|w| w.parse().ok())
        .unwrap_or_else(|| panic!("no calibration id in {out:?}"));
    assert!(
        out.contains("varies:    D (cm²/s) from 1e-6 to 1e-4 (log)\n"),
        "{out}"
    );
    assert!(
        out.contains("seeds:     3 per point (seeds 1–3)\n"),
        "{out}"
    );
    assert!(out.contains("budget:    4 points, 2 at a time\n"), "{out}");
    let view: CalibrationView = server.client.calibration(id).await.unwrap();
    assert_eq!(view.state, CalibrationState::Completed, "{view:?}");
    assert!(
        out.contains(&format!(
            "queued:    point 1 → sweep {}, point 2 → sweep {}\n",
            view.points[0].sweep_id, view.points[1].sweep_id
        )),
        "{out}"
    );
    assert!(out.contains("completed: 4/4 points evaluated"), "{out}");
    assert!(
        out.contains(&format!("calibration {id} (cli calibration): completed\n")),
        "{out}"
    );

    // The table: a row per point with its sweep, D, J ± SE and seeds; the best marked.
    let shown = raftsweep(&server, &["calibration", &id.to_string()]);
    assert!(shown.status.success(), "{}", text(&shown));
    let table = stdout(&shown);
    eprintln!("raftsweep calibration {id}:\n{table}");
    let lines: Vec<&str> = table.lines().collect();
    let header = lines
        .iter()
        .position(|l| l.starts_with("point  sweep  D (cm²/s)  state"))
        .unwrap_or_else(|| panic!("no table header in\n{table}"));
    assert!(
        lines[header].split_whitespace().eq([
            "point", "sweep", "D", "(cm²/s)", "state", "J", "±", "SE", "CRPS", "speed", "inside",
            "seeds", "region"
        ]),
        "{table}"
    );
    let rows = &lines[header + 1..header + 5];
    let best = view.best.expect("a best point");
    let region = view.region.as_ref().expect("a region");
    for (row, p) in rows.iter().zip(&view.points) {
        let f: Vec<&str> = row.split_whitespace().collect();
        assert_eq!(f[0], p.index.to_string(), "{row}");
        assert_eq!(f[1], p.sweep_id.to_string(), "{row}");
        assert_eq!(f[3], "evaluated", "{row}");
        assert_eq!(f[5], "±", "{row}");
        let unmarked = row
            .trim_end_matches("* best")
            .trim_end_matches('*')
            .trim_end();
        assert!(unmarked.ends_with("  3"), "seeds: {row}");
        let d: f64 = f[2].parse().unwrap();
        assert!((d / p.x[0] - 1.0).abs() < 1e-3, "{row} against {}", p.x[0]);
        let j: f64 = f[4].parse().unwrap();
        let want = p.objective.unwrap();
        assert!((j / want - 1.0).abs() < 1e-3, "{row} against J = {want}");
        assert_eq!(row.ends_with("* best"), p.index == best, "{row}");
        assert_eq!(
            row.ends_with('*') || row.ends_with("* best"),
            p.in_region,
            "{row}"
        );
    }
    assert!(
        lines[header + 5].starts_with("* in the confidence region"),
        "{table}"
    );
    assert!(
        table.contains(&format!(
            "best:      point {best} (sweep {}): D = ",
            view.points[best as usize - 1].sweep_id
        )),
        "{table}"
    );
    assert!(
        table.contains(&format!(
            "region:    {} of 4 evaluated points",
            region.members.len()
        )),
        "{table}"
    );
    assert!(table.contains("           D (cm²/s) from "), "{table}");
    assert!(table.contains("objective: J = "), "{table}");

    // --json is the server's view.
    let json = raftsweep(&server, &["calibration", &id.to_string(), "--json"]);
    let back: CalibrationView = serde_json::from_slice(&json.stdout).expect("the view as JSON");
    assert_eq!(back, view);

    let listed = raftsweep(&server, &["calibrations"]);
    assert!(listed.status.success(), "{}", text(&listed));
    let list = stdout(&listed);
    let row = list
        .lines()
        .find(|l| l.trim_start().starts_with(&format!("{id} ")))
        .unwrap_or_else(|| panic!("calibration {id} not listed:\n{list}"));
    assert!(
        row.contains(" completed ") && row.contains(" 4/4 ") && row.contains("D="),
        "{row}"
    );
    assert!(row.ends_with("diffusivity_cm2_s  cli calibration"), "{row}");

    // Actions: pausing a completed calibration is refused in one line; a bigger budget
    // runs it again; cancel stops it; exclusive flags are refused by the parser.
    let id = id.to_string();
    let paused = raftsweep(&server, &["calibration", &id, "--pause"]);
    assert_eq!(paused.status.code(), Some(1), "{}", text(&paused));
    assert_eq!(
        String::from_utf8_lossy(&paused.stderr),
        format!("error: 409 Conflict: calibration {id} is completed; cannot pause\n")
    );
    let grown = raftsweep(&server, &["calibration", &id, "--budget", "5"]);
    assert!(grown.status.success(), "{}", text(&grown));
    assert!(
        stdout(&grown).starts_with(&format!("calibration {id}: budget now 5 points; running (")),
        "{}",
        text(&grown)
    );
    let fewer = raftsweep(&server, &["calibration", &id, "--budget", "2"]);
    assert_eq!(fewer.status.code(), Some(2), "{}", text(&fewer));
    assert!(
        String::from_utf8_lossy(&fewer.stderr).contains("/points: 2 is below the"),
        "{}",
        text(&fewer)
    );
    let cancelled = raftsweep(&server, &["calibration", &id, "--cancel"]);
    assert!(cancelled.status.success(), "{}", text(&cancelled));
    assert!(
        stdout(&cancelled).starts_with(&format!("calibration {id} is now cancelled (")),
        "{}",
        text(&cancelled)
    );
    let both = raftsweep(&server, &["calibration", &id, "--pause", "--cancel"]);
    assert_eq!(both.status.code(), Some(2), "{}", text(&both));
    let missing = raftsweep(&server, &["calibration", "999"]);
    assert_eq!(missing.status.code(), Some(1), "{}", text(&missing));
    assert_eq!(
        String::from_utf8_lossy(&missing.stderr),
        "error: 404 Not found: no calibration 999\n"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn the_dashboard_shows_a_calibrations_objective_points_and_best_envelope() {
    let dir = tempfile::tempdir().unwrap();
    let Some((_driver, browser)) = open_browser(&dir.path().join("profile")).await else {
        return;
    };
    let server = spawn_server(
        dir.path(),
        ServerOptions {
            local_workers: 2,
            ..Default::default()
        },
    );
    let c = &server.client;
    let cal = c
        .create_calibration(&spec("page calibration"))
        .await
        .unwrap();
    let view = wait_for_calibration(c, cal.id, Duration::from_secs(600), || server.logs()).await;
    let best = view.best.expect("a best point");
    let region = view.region.clone().expect("a region");

    // The home page lists it; its link opens the calibration page.
    browser.goto(&format!("{}/", server.address)).await.unwrap();
    let link = browser
        .wait()
        .at_most(Duration::from_secs(30))
        .for_element(Locator::Css(&format!(
            "#calibrations tr[data-id='{}'] a",
            cal.id
        )))
        .await
        .expect("the calibration in the list");
    let listed = js(
        &browser,
        &format!(
            "return [...document.querySelectorAll(\"#calibrations tr[data-id='{}'] td\")].map((t) => t.textContent)",
            cal.id
        ),
    )
    .await;
    assert_eq!(listed[2], "completed", "{listed}");
    assert_eq!(listed[4], "4 / 4", "{listed}");
    link.click().await.unwrap();
    until(
        &browser,
        "the calibration page",
        Duration::from_secs(30),
        "return document.body.dataset.calibration && window.raftsweep.bestEnvelope",
    )
    .await;

    // The objective chart: one canvas, a value and an error per point, the best and the
    // running best as the API has them.
    let fig = js(&browser, "return window.raftsweep.objective").await;
    assert_eq!(
        (
            &fig["points"],
            &fig["evaluated"],
            &fig["drawn"],
            &fig["best"]
        ),
        (&json!(4), &json!(4), &json!(true), &json!(best)),
        "{fig}"
    );
    assert_eq!(fig["region"], json!(region.members), "{fig}");
    let objectives: Vec<f64> = view.points.iter().map(|p| p.objective.unwrap()).collect();
    let errors: Vec<Option<f64>> = view.points.iter().map(|p| p.std_error).collect();
    assert_eq!(fig["j"], json!(objectives), "{fig}");
    assert_eq!(fig["se"], json!(errors), "{fig}");
    let running: Vec<f64> = objectives
        .iter()
        .scan(f64::INFINITY, |low, &j| {
            *low = low.min(j);
            Some(*low)
        })
        .collect();
    assert_eq!(fig["runningBest"], json!(running), "{fig}");
    assert_eq!(
        js(
            &browser,
            "return document.querySelectorAll('#objective canvas').length"
        )
        .await,
        json!(1)
    );

    // The points table: a row per point linking to its sweep, the best marked once and
    // the region's other members marked as such.
    let rows = js(
        &browser,
        "return [...document.querySelectorAll('#points tbody tr')].map((r) => \
         [Number(r.dataset.id), r.querySelector('a').getAttribute('href'), \
          !!r.querySelector('.mark.best'), !!r.querySelector('.mark.region')])",
    )
    .await;
    let expected: Vec<Value> = view
        .points
        .iter()
        .map(|p| {
            json!([
                p.index,
                format!("/sweeps/{}", p.sweep_id),
                p.index == best,
                p.in_region && p.index != best
            ])
        })
        .collect();
    assert_eq!(rows, json!(expected));
    let bounds = js(
        &browser,
        "return document.querySelectorAll('#region-bounds tbody tr').length",
    )
    .await;
    assert_eq!(bounds, json!(1));

    // The best point's envelope: its sweep's statistics of the metric with the target's
    // observations on top.
    let env = js(&browser, "return window.raftsweep.bestEnvelope").await;
    let best_sweep = view.points[best as usize - 1].sweep_id;
    assert_eq!(
        (&env["sweep_id"], &env["metric"], &env["observations"]),
        (&json!(best_sweep), &json!("energy_ch"), &json!(4)),
        "{env}"
    );
    let stats = c.stats_of(best_sweep, &["energy_ch"]).await.unwrap();
    let x: Vec<f64> = serde_json::from_value(env["x"].clone()).unwrap();
    let cell = &env["cells"][0];
    assert_eq!(env["cells"].as_array().map(Vec::len), Some(1), "{env}");
    for p in &stats.cells[0].points {
        let i = x
            .iter()
            .position(|&t| t == p.t_s)
            .expect("output time on the axis");
        let s = p.metrics["energy_ch"];
        assert_eq!(cell["mean"][i].as_f64(), Some(s.mean), "t = {}", p.t_s);
        assert_eq!(cell["low"][i].as_f64(), Some(s.min), "t = {}", p.t_s);
        assert_eq!(cell["high"][i].as_f64(), Some(s.max), "t = {}", p.t_s);
    }
    assert_eq!(
        js(
            &browser,
            "return document.querySelectorAll('#best-envelope canvas').length"
        )
        .await,
        json!(1)
    );
    // Completed: nothing to pause, resume or cancel.
    let disabled = js(
        &browser,
        "return ['pause', 'resume', 'cancel'].map((a) => document.getElementById(`action-${a}`).disabled)",
    )
    .await;
    assert_eq!(disabled, json!([true, true, true]));
    if let Ok(path) = std::env::var("RAFTSWEEP_CALIBRATION_SCREENSHOT") {
        std::fs::write(&path, browser.screenshot().await.unwrap()).unwrap();
        eprintln!("calibration page screenshot: {path}");
    }

    // A bigger budget runs it again: the page follows it and cancels it.
    c.calibration_budget(
        cal.id,
        &raftsweep_api::calibration::Budget {
            points: Some(10),
            core_hours: None,
        },
    )
    .await
    .unwrap();
    browser.refresh().await.unwrap();
    click_confirmed(&browser, "action-cancel").await;
    until(
        &browser,
        "the cancelled badge",
        Duration::from_secs(30),
        "return document.querySelector('h1 .state.cancelled')",
    )
    .await;
    assert_eq!(
        c.calibration(cal.id).await.unwrap().state,
        CalibrationState::Cancelled
    );
    let _ = browser.close().await;
}

#[tokio::test]
async fn the_dashboard_shows_each_compositions_envelope_of_a_calibration_on_two() {
    let dir = tempfile::tempdir().unwrap();
    let Some((_driver, browser)) = open_browser(&dir.path().join("profile")).await else {
        return;
    };
    let server = spawn_server(
        dir.path(),
        ServerOptions {
            local_workers: 2,
            ..Default::default()
        },
    );
    let c = &server.client;
    let mut doc = spec("two compositions");
    doc["base"].as_object_mut().unwrap().remove("composition");
    doc["compositions"] = json!(["1:1:15", "1:2:25"]);
    doc["budget"] = json!({"points": 2});
    doc["target"]["observations"] = json!([
        {"t_s": 0.1, "value": 0.0585, "composition": "1:1:15"},
        {"t_s": 0.5, "value": 0.0548, "composition": "1:1:15"},
        {"t_s": 1, "value": 0.0528, "composition": "1:1:15"},
        {"t_s": 1, "value": 0.04, "composition": "1:2:25"}
    ]);
    let cal = c.create_calibration(&doc).await.unwrap();
    let view = wait_for_calibration(c, cal.id, Duration::from_secs(600), || server.logs()).await;
    let best = view.points[view.best.expect("a best point") as usize - 1].clone();
    assert_eq!(best.sweep_ids.len(), 2, "{best:?}");

    browser
        .goto(&format!("{}/calibrations/{}", server.address, cal.id))
        .await
        .unwrap();
    until(
        &browser,
        "the calibration page",
        Duration::from_secs(30),
        "return document.body.dataset.calibration && window.raftsweep.bestEnvelope",
    )
    .await;
    // Every point's row links to both of its sweeps.
    let links = js(
        &browser,
        "return [...document.querySelectorAll('#points tbody tr')].map((r) => \
         [...r.querySelectorAll('td:nth-child(2) a')].map((a) => a.getAttribute('href')))",
    )
    .await;
    let expected: Vec<Vec<String>> = view
        .points
        .iter()
        .map(|p| p.sweep_ids.iter().map(|s| format!("/sweeps/{s}")).collect())
        .collect();
    assert_eq!(links, json!(expected));
    // The envelope shows the first composition's sweep with its own three observations,
    // and the second's with its one after the selector changes.
    let env = js(&browser, "return window.raftsweep.bestEnvelope").await;
    assert_eq!(
        (&env["sweep_id"], &env["composition"], &env["observations"]),
        (&json!(best.sweep_ids[0]), &json!("1:1:15"), &json!(3)),
        "{env}"
    );
    js(
        &browser,
        "const s = document.getElementById('envelope-composition'); s.value = '1'; \
         s.dispatchEvent(new Event('change')); return s.options.length",
    )
    .await;
    until(
        &browser,
        "the second composition's envelope",
        Duration::from_secs(30),
        "return window.raftsweep.bestEnvelope.composition === '1:2:25'",
    )
    .await;
    let env = js(&browser, "return window.raftsweep.bestEnvelope").await;
    assert_eq!(
        (&env["sweep_id"], &env["observations"]),
        (&json!(best.sweep_ids[1]), &json!(1)),
        "{env}"
    );
    let note = js(
        &browser,
        "return document.getElementById('best-envelope-note').textContent",
    )
    .await;
    assert!(note.as_str().unwrap_or("").contains("on 1:2:25"), "{note}");
    let _ = browser.close().await;
}
