//! The subcommands against a fake server (axum on a free port).

use super::*;
use axum::Json;
use axum::extract::{Path as UrlPath, Query, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use raftsweep_api::calibration::{
    CalibrationList, CalibrationPoint, CalibrationProgress, CalibrationSpec, CalibrationState,
    CalibrationSummary, CalibrationView, ConfidenceRegion,
};
use raftsweep_api::client::Download;
use raftsweep_api::spec::{Limits, Sweep};
use raftsweep_api::types::{
    ActionReply, CellStats, Envelope, EnvelopeRow, InsideFraction, Observation, ObservationList,
    ObservationsChanged, Page, Progress, StateCounts, StatsPoint, Summary, SweepStats,
};
use raftsweep_api::types::{
    Contrast, ContrastMethod, ContrastPoint, ContrastSide, ContrastSummary, SummaryWindow,
};
use raftsweep_api::types::{Pool, RunState, RunSummaryView, SweepState, SweepSummary, SweepView};
use raftsweep_api::{FieldError, Problem};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

#[derive(Default)]
struct Seen {
    idempotency_keys: Vec<String>,
    sweep_polls: u32,
}
type Shared = Arc<Mutex<Seen>>;

fn spec() -> Value {
    json!({
        "name": "quick",
        "composition": "1:1:15",
        "temperature_c": 25,
        "eta_lo_pa_s_m": {"min": 1e-8, "max": 5e-8, "steps": 2},
        "eta_ld_pa_s_m": [3e-9],
        "line_tension_pn": [1.4],
        "seeds": {"count": 3, "start": 1},
        "solver": {"model": "ch", "level": 3, "t_final_s": 10, "output_every_s": 0.5}
    })
}

fn view(state: SweepState, counts: StateCounts) -> SweepView {
    let normalized = Sweep::parse(&spec(), &Limits::default()).unwrap();
    SweepView {
        id: 3,
        name: "quick".into(),
        state,
        created_at: "2026-12-01T10:00:00Z".into(),
        updated_at: "2026-12-01T10:05:00Z".into(),
        created_by: None,
        spec: spec(),
        normalized,
        cells: 2,
        runs: 6,
        counts,
        progress: 0.5,
        eta_s: Some(200.0),
        warnings: vec!["η_lo 1e-8 is below the published range".into()],
        calibration: None,
    }
}

async fn create(State(s): State<Shared>, headers: HeaderMap, Json(body): Json<Value>) -> Response {
    if let Some(k) = headers.get("idempotency-key").and_then(|v| v.to_str().ok()) {
        s.lock().unwrap().idempotency_keys.push(k.to_string());
    }
    if body.get("eta_lo_pa_s_m").and_then(|v| v.get("min")) == Some(&json!(-1)) {
        let p = Problem {
            kind: "/problems/validation".into(),
            title: "Validation failed".into(),
            status: 422,
            detail: None,
            errors: vec![FieldError::new(
                "/eta_lo_pa_s_m/min",
                "must be positive, got -1",
            )],
        };
        return (StatusCode::UNPROCESSABLE_ENTITY, Json(p)).into_response();
    }
    let v = view(
        SweepState::Active,
        StateCounts {
            queued: 6,
            ..Default::default()
        },
    );
    (StatusCode::CREATED, Json(v)).into_response()
}

/// The fake servers' 404 problem.
fn not_found(detail: String) -> Response {
    let p = Problem {
        kind: "/problems/not-found".into(),
        title: "Not Found".into(),
        status: 404,
        detail: Some(detail),
        errors: vec![],
    };
    (StatusCode::NOT_FOUND, Json(p)).into_response()
}

async fn sweep(State(s): State<Shared>, UrlPath(id): UrlPath<i64>) -> Response {
    if id != 3 {
        return not_found(format!("no sweep {id}"));
    }
    let polls = {
        let mut seen = s.lock().unwrap();
        seen.sweep_polls += 1;
        seen.sweep_polls
    };
    let v = if polls == 1 {
        view(
            SweepState::Active,
            StateCounts {
                queued: 3,
                running: 1,
                succeeded: 2,
                ..Default::default()
            },
        )
    } else {
        let mut v = view(
            SweepState::Completed,
            StateCounts {
                succeeded: 5,
                failed: 1,
                ..Default::default()
            },
        );
        v.progress = 1.0;
        v.eta_s = None;
        v
    };
    Json(v).into_response()
}

fn run_row(id: i64, state: RunState, error: Option<&str>) -> RunSummaryView {
    RunSummaryView {
        id,
        cell_id: "c1".into(),
        seed: id as u64,
        state,
        model: raftsweep_api::Model::Ch,
        level: 3,
        line_tension_scale: 1.0,
        potential_root: 0.5,
        eta_lo_pa_s_m: 1e-8,
        eta_ld_pa_s_m: 3e-9,
        line_tension_pn: 1.4,
        progress: Progress {
            t_s: 2.5,
            t_final_s: 10.0,
            steps: 100,
            wall_s: 1.0,
        },
        attempts_used: 1,
        reused_from: None,
        domain_count: Some(12),
        error: error.map(String::from),
    }
}

async fn runs_page(
    Query(q): Query<std::collections::HashMap<String, String>>,
) -> Json<Page<RunSummaryView>> {
    let all = vec![
        run_row(11, RunState::Running, None),
        run_row(
            12,
            RunState::Failed,
            Some("solver diverged at t = 0.1 s: NaN"),
        ),
    ];
    let wanted = q.get("state").and_then(|s| s.parse::<RunState>().ok());
    Json(Page {
        items: all
            .into_iter()
            .filter(|r| wanted.is_none_or(|w| r.state == w))
            .collect(),
        next_cursor: None,
    })
}

async fn list_page() -> Json<Page<SweepSummary>> {
    let v = view(
        SweepState::Active,
        StateCounts {
            succeeded: 2,
            queued: 4,
            ..Default::default()
        },
    );
    Json(Page {
        items: vec![SweepSummary {
            id: v.id,
            name: v.name,
            state: v.state,
            created_at: v.created_at,
            composition: v.normalized.composition.name.clone(),
            model: vec![v.normalized.solver.model],
            level: vec![v.normalized.solver.level],
            runs: v.runs,
            counts: v.counts,
            progress: 0.3333,
            eta_s: v.eta_s,
        }],
        next_cursor: None,
    })
}

const CSV: &str = "run_id,seed,error\n11,1,\n12,2,\"diverged\nat t = 0.1\"\n";

async fn results_csv() -> Response {
    ([("content-type", "text/csv")], CSV).into_response()
}

async fn pause() -> Json<ActionReply> {
    let v = view(
        SweepState::Paused,
        StateCounts {
            queued: 3,
            running: 1,
            succeeded: 2,
            ..Default::default()
        },
    );
    Json(ActionReply {
        sweep: v,
        runs_changed: 3,
    })
}

/// Two cells (η_lo 1e-8 and 5e-8) of three seeds at t = 0, 1, 10 s.
async fn stats(Query(q): Query<std::collections::HashMap<String, String>>) -> Response {
    let metric = q.get("metric").cloned().unwrap_or_default();
    let cell = |id: &str, eta_lo: f64, shift: f64| CellStats {
        cell_id: id.into(),
        identity: format!("identity-{id}"),
        model: raftsweep_api::Model::Nsch,
        level: 3,
        line_tension_scale: 1.0,
        potential_root: 0.5,
        eta_lo_pa_s_m: eta_lo,
        eta_ld_pa_s_m: 3e-9,
        line_tension_pn: 1.4,
        seeds_total: 3,
        seeds_succeeded: 3,
        points: [0.0, 1.0, 10.0]
            .iter()
            .enumerate()
            .map(|(i, &t)| StatsPoint {
                output_index: i as u32,
                t_s: t,
                n_seeds: 3,
                metrics: [(
                    metric.clone(),
                    Summary {
                        mean: 40.0 / (1.0 + t) + shift,
                        min: 36.0 / (1.0 + t) + shift,
                        max: 44.0 / (1.0 + t) + shift,
                        std: Some(2.0),
                    },
                )]
                .into(),
            })
            .collect(),
    };
    Json(SweepStats {
        sweep_id: 3,
        pool: raftsweep_api::types::Pool::Sweep,
        metrics: vec![metric.clone()],
        cells: vec![cell("c1", 1e-8, 0.0), cell("c2", 5e-8, 1.0)],
    })
    .into_response()
}

/// Accepts a CSV body unless a row holds `bad`, which is refused as the server
/// does (a 422 naming the row and column).
async fn post_observations(body: String) -> Response {
    if let Some(row) = body.lines().position(|l| l.contains("bad")) {
        let p = Problem {
            kind: "/problems/validation".into(),
            title: "Validation failed".into(),
            status: 422,
            detail: None,
            errors: vec![FieldError::new(
                format!("/rows/{row}/value"),
                "must be a number, got \"bad\"",
            )],
        };
        return (StatusCode::UNPROCESSABLE_ENTITY, Json(p)).into_response();
    }
    Json(ObservationsChanged {
        sweep_id: 3,
        stored: body.lines().count() as u64 - 1,
        deleted: 0,
    })
    .into_response()
}

fn observation(id: i64, t_s: f64, value: f64, label: &str) -> Observation {
    Observation {
        id,
        t_s,
        metric: "domain_count".into(),
        value,
        cell_id: None,
        label: Some(label.into()),
    }
}

async fn observations() -> Json<ObservationList> {
    Json(ObservationList {
        sweep_id: 3,
        observations: vec![
            observation(1, 1.0, 21.0, "vesicle 1"),
            observation(2, 10.0, 9.0, "vesicle 1"),
            observation(3, 10.0, 2.0, "vesicle 2"),
        ],
    })
}

async fn envelope_reply() -> Json<Envelope> {
    let row = |id: i64, t_s: f64, value: f64, inside: Option<bool>, label: &str| EnvelopeRow {
        observation_id: id,
        t_s,
        value,
        label: Some(label.into()),
        cell_id: "c1".into(),
        n_seeds: 3,
        min: inside.map(|_| 18.0),
        mean: inside.map(|_| 20.0),
        max: inside.map(|_| 22.0),
        inside,
    };
    let frac = |key: Option<&str>, compared: u64, inside: u64| InsideFraction {
        key: key.map(String::from),
        compared,
        inside,
        fraction: (compared > 0).then(|| inside as f64 / compared as f64),
    };
    Json(Envelope {
        sweep_id: 3,
        metric: "domain_count".into(),
        interpolation: "step-wise: the earlier output time's statistics".into(),
        rows: vec![
            row(1, 1.0, 21.0, Some(true), "vesicle 1"),
            row(2, 10.0, 9.0, Some(false), "vesicle 1"),
            row(3, 400.0, 2.0, None, "vesicle 2"),
        ],
        overall: frac(None, 2, 1),
        by_label: vec![frac(Some("vesicle 1"), 2, 1), frac(Some("vesicle 2"), 0, 0)],
        by_cell: vec![frac(Some("c1"), 2, 1)],
    })
}

async fn fake() -> (Ctx, Shared) {
    let seen: Shared = Arc::default();
    let app = axum::Router::new()
        .route("/api/v1/sweeps/{id}/stats", get(stats))
        .route(
            "/api/v1/sweeps/{id}/observations",
            post(post_observations).get(observations),
        )
        .route("/api/v1/sweeps/{id}/envelope", get(envelope_reply))
        .route("/api/v1/sweeps", post(create).get(list_page))
        .route("/api/v1/sweeps/{id}", get(sweep))
        .route("/api/v1/sweeps/{id}/runs", get(runs_page))
        .route("/api/v1/sweeps/{id}/results.csv", get(results_csv))
        .route("/api/v1/sweeps/{id}/pause", post(pause))
        .with_state(seen.clone());
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move { axum::serve(listener, app).await.unwrap() });
    (Ctx::new(&format!("http://{addr}"), None).unwrap(), seen)
}

fn write_spec(dir: &tempfile::TempDir, doc: &str) -> PathBuf {
    let p = dir.path().join("sweep.json");
    std::fs::write(&p, doc).unwrap();
    p
}

#[tokio::test]
async fn submit_prints_the_sweep_its_warnings_and_what_to_do_next() {
    let (ctx, seen) = fake().await;
    let dir = tempfile::tempdir().unwrap();
    let file = write_spec(&dir, &spec().to_string());
    let mut out = Vec::new();
    submit(&ctx, &file, None, &mut out).await.unwrap();
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "sweep 3 created: 6 runs in 2 cells");
    assert!(
        lines[1].starts_with("estimated cost: ") && lines[1].contains("core-hours"),
        "{text}"
    );
    assert_eq!(lines[2], "warning: η_lo 1e-8 is below the published range");
    assert!(lines[3].contains("status 3 --watch"), "{text}");
    assert!(
        lines[4].contains("download 3 --what results --out results.csv"),
        "{text}"
    );
    // Not the default server: the hints carry --server.
    assert!(lines[3].contains("--server http://127.0.0.1:"), "{text}");
    let keys = &seen.lock().unwrap().idempotency_keys;
    assert_eq!(keys.len(), 1);
    assert!(uuid::Uuid::parse_str(&keys[0]).is_ok(), "{keys:?}");
}

#[tokio::test]
async fn submit_sends_the_given_idempotency_key() {
    let (ctx, seen) = fake().await;
    let dir = tempfile::tempdir().unwrap();
    let file = write_spec(&dir, &spec().to_string());
    submit(&ctx, &file, Some("my-key".into()), &mut Vec::new())
        .await
        .unwrap();
    assert_eq!(seen.lock().unwrap().idempotency_keys, vec!["my-key"]);
}

#[tokio::test]
async fn a_rejected_spec_prints_one_line_per_field_and_exits_2() {
    let (ctx, _) = fake().await;
    let dir = tempfile::tempdir().unwrap();
    let mut doc = spec();
    doc["eta_lo_pa_s_m"]["min"] = json!(-1);
    let file = write_spec(&dir, &doc.to_string());
    let e = submit(&ctx, &file, None, &mut Vec::new())
        .await
        .unwrap_err();
    assert_eq!(
        e.lines,
        vec!["error: /eta_lo_pa_s_m/min: must be positive, got -1"]
    );
    assert_eq!(e.code, 2);
}

#[tokio::test]
async fn a_file_that_is_not_json_is_named_and_exits_2() {
    let (ctx, _) = fake().await;
    let dir = tempfile::tempdir().unwrap();
    let file = write_spec(&dir, "{\"name\": ");
    let e = submit(&ctx, &file, None, &mut Vec::new())
        .await
        .unwrap_err();
    assert_eq!(e.code, 2);
    assert_eq!(e.lines.len(), 1);
    assert!(
        e.lines[0].starts_with(&format!("error: {}: invalid JSON: ", file.display())),
        "{:?}",
        e.lines
    );
    let missing = dir.path().join("nope.json");
    let e = submit(&ctx, &missing, None, &mut Vec::new())
        .await
        .unwrap_err();
    assert_eq!(e.code, 2);
    assert!(e.lines[0].starts_with(&format!("error: {}: ", missing.display())));
}

#[tokio::test]
async fn status_prints_counts_progress_and_eta() {
    let (ctx, _) = fake().await;
    let mut out = Vec::new();
    status(&ctx, 3, false, &mut out).await.unwrap();
    let text = String::from_utf8(out).unwrap();
    assert!(text.starts_with("sweep 3 (quick): active\n"), "{text}");
    assert!(text.contains("runs:     6 in 2 cells\n"), "{text}");
    assert!(
        text.contains(
            "states:   queued 3 · running 1 · retry_wait 0 · succeeded 2 · failed 0 · cancelled 0\n"
        ),
        "{text}"
    );
    assert!(text.contains("progress: 50.0 %\n"), "{text}");
    assert!(text.contains("eta:      3m 20s\n"), "{text}");
}

#[tokio::test]
async fn an_unknown_sweep_is_a_404_and_exits_1() {
    let (ctx, _) = fake().await;
    let e = status(&ctx, 99, false, &mut Vec::new()).await.unwrap_err();
    assert_eq!(e.lines, vec!["error: 404 Not Found: no sweep 99"]);
    assert_eq!(e.code, 1);
}

#[tokio::test]
async fn watch_polls_until_the_sweep_is_completed_then_prints_the_final_status() {
    let (ctx, seen) = fake().await;
    let mut out = Vec::new();
    status(&ctx, 3, true, &mut out).await.unwrap();
    let text = String::from_utf8(out).unwrap();
    assert_eq!(seen.lock().unwrap().sweep_polls, 2);
    // Without a terminal the bar is hidden and each new state is printed as a line;
    // the position is the server's progress (0.5) of the 6 runs.
    assert!(text.contains("active: 3.0/6 runs"), "{text}");
    assert!(text.contains("sweep 3 (quick): completed\n"), "{text}");
    assert!(text.contains("eta:      -\n"), "{text}");
}

#[tokio::test]
async fn runs_prints_a_table_with_parameters_progress_and_errors() {
    let (ctx, _) = fake().await;
    let mut out = Vec::new();
    runs(&ctx, 3, None, &mut out).await.unwrap();
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3, "{text}");
    assert_eq!(
        lines[0],
        "run  seed  η_lo (Pa·s·m)  η_ld (Pa·s·m)  σ_γ (pN)  state    t_s/t_final  attempts  error"
    );
    assert_eq!(
        lines[2],
        " 12    12           1e-8           3e-9       1.4  failed        2.5/10         1  solver diverged at t = 0.1 s: NaN"
    );
    // What varies is shown, and only that: two models of one composition.
    let mut nsch = run_row(13, RunState::Queued, None);
    nsch.model = raftsweep_api::Model::Nsch;
    let text = runs_table(&[run_row(11, RunState::Running, None), nsch]).render();
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines[0].starts_with("run  seed  model  state"), "{text}");
    assert!(lines[2].contains(" nsch "), "{text}");
}

#[tokio::test]
async fn list_prints_one_line_per_sweep() {
    let (ctx, _) = fake().await;
    let mut out = Vec::new();
    list(&ctx, 50, &mut out).await.unwrap();
    let text = String::from_utf8(out).unwrap();
    assert_eq!(
        text,
        "id  state   runs  done  failed  progress  created               name\n \
         3  active     6     2       0    33.3 %  2026-12-01T10:00:00Z  quick\n"
    );
}

#[tokio::test]
async fn download_streams_into_a_part_file_and_renames_it() {
    let (ctx, _) = fake().await;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("results.csv");
    let mut out = Vec::new();
    download(&ctx, 3, Download::Results, &path, &mut out)
        .await
        .unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), CSV);
    assert!(!part_path(&path).exists());
    let text = String::from_utf8(out).unwrap();
    assert_eq!(
        text,
        format!("wrote {} bytes, 2 rows to {}\n", CSV.len(), path.display())
    );
}

#[tokio::test]
async fn a_failed_download_leaves_no_file_behind() {
    let (ctx, _) = fake().await;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("stats.csv");
    // The fake has no stats route: a 404 before anything is written.
    let e = download(&ctx, 3, Download::Stats, &path, &mut Vec::new())
        .await
        .unwrap_err();
    assert_eq!(e.code, 1);
    assert!(!path.exists() && !part_path(&path).exists());
}

#[tokio::test]
async fn pause_prints_the_new_state_and_runs_changed() {
    let (ctx, _) = fake().await;
    let mut out = Vec::new();
    action(&ctx, 3, Action::Pause, &mut out).await.unwrap();
    assert_eq!(
        String::from_utf8(out).unwrap(),
        "sweep 3 is now paused; 3 runs changed\n1 running runs stop at their next heartbeat\n"
    );
}

#[tokio::test]
async fn stats_prints_what_varies_and_the_statistics_at_the_chosen_output() {
    let (ctx, _) = fake().await;
    let mut out = Vec::new();
    super::stats(&ctx, 3, "domain_count", Some(5.0), Pool::Sweep, &mut out)
        .await
        .unwrap();
    let text = String::from_utf8(out).unwrap();
    assert!(
        text.starts_with(
            "domain_count across seeds per cell, at the last output at or before t = 5 s\n"
        ),
        "{text}"
    );
    // Only η_lo varies: one parameter column, the rest in the caption line.
    let header = text.lines().nth(1).unwrap();
    assert!(
        header.contains("η_lo (Pa·s·m)") && !header.contains("σ_γ"),
        "{header}"
    );
    // Held at t = 1 (the last output at or before 5 s): mean 40/2 = 20 and 21.
    let c2 = text.lines().find(|l| l.starts_with("c2")).unwrap();
    let fields: Vec<&str> = c2.split_whitespace().collect();
    assert_eq!(
        fields[1..],
        ["5e-8", "1", "3", "21", "2", "19", "23"],
        "{c2}"
    );
    assert!(
        text.contains("all cells: model nsch, level 3, k 1,"),
        "{text}"
    );

    let mut out = Vec::new();
    super::stats(&ctx, 3, "domain_count", None, Pool::Sweep, &mut out)
        .await
        .unwrap();
    let text = String::from_utf8(out).unwrap();
    let c1 = text.lines().find(|l| l.starts_with("c1")).unwrap();
    assert!(c1.contains(" 10 "), "the last output, t = 10 s: {c1}");
}

#[test]
fn the_part_file_sits_beside_the_target() {
    assert_eq!(
        part_path(Path::new("out/results.csv")),
        Path::new("out/results.csv.part")
    );
}

#[test]
fn the_default_server_needs_no_flag_in_hints() {
    assert_eq!(Ctx::new(DEFAULT_SERVER, None).unwrap().server_flag, "");
    assert_eq!(
        Ctx::new("http://h:1", None).unwrap().server_flag,
        "--server http://h:1 "
    );
}

#[tokio::test]
async fn observe_reports_what_was_stored_and_names_the_file_in_row_errors() {
    let (ctx, _) = fake().await;
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("counts.csv");
    std::fs::write(
        &good,
        "t_s,metric,value\n1,domain_count,21\n10,domain_count,9\n",
    )
    .unwrap();
    let mut out = Vec::new();
    observe(&ctx, 3, &good, false, &mut out).await.unwrap();
    let text = String::from_utf8(out).unwrap();
    assert!(
        text.starts_with("stored 2 observations for sweep 3; compare them with: raftsweep --server http://127.0.0.1:"),
        "{text}"
    );
    assert!(text.ends_with("envelope 3\n"), "{text}");
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "t_s,metric,value\n1,domain_count,bad\n").unwrap();
    let e = observe(&ctx, 3, &bad, false, &mut Vec::new())
        .await
        .unwrap_err();
    assert_eq!(
        e.lines,
        vec![format!(
            "error: {}: /rows/1/value: must be a number, got \"bad\"",
            bad.display()
        )]
    );
    assert_eq!(e.code, 2);
    let e = observe(
        &ctx,
        3,
        &dir.path().join("none.csv"),
        false,
        &mut Vec::new(),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code, 2);
    assert!(e.lines[0].contains("none.csv"), "{:?}", e.lines);
}

#[tokio::test]
async fn envelope_prints_a_row_per_observation_and_the_fraction_inside() {
    let (ctx, _) = fake().await;
    let mut out = Vec::new();
    envelope(&ctx, 3, "domain_count", None, Pool::Sweep, &mut out)
        .await
        .unwrap();
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines[0].split_whitespace().eq([
        "t_s", "observed", "min", "mean", "max", "seeds", "inside", "label", "cell"
    ]));
    assert!(
        lines[1].contains("yes") && lines[2].contains(" no "),
        "{text}"
    );
    assert!(lines[3].contains("not compared"), "{text}");
    assert!(
        text.contains("domain_count: 1 of 2 (50.0 %) inside the cross-seed [min, max]\n"),
        "{text}"
    );
    assert!(
        text.contains("  label vesicle 1: 1 of 2 (50.0 %)\n"),
        "{text}"
    );
    assert!(
        text.contains("  label vesicle 2: none compared\n"),
        "{text}"
    );
    assert!(
        text.contains("1 outside the computed output times, not compared\n"),
        "{text}"
    );
    assert!(text.ends_with("interpolation: step-wise: the earlier output time's statistics\n"));
}

fn plot_request(cells: &[&str]) -> PlotRequest {
    PlotRequest {
        pool: Pool::Sweep,
        metric: "domain_count".into(),
        std_band: false,
        log_x: true,
        cells: cells.iter().map(|c| c.to_string()).collect(),
        observations: true,
        title: None,
        png_scale: 2.0,
    }
}

#[tokio::test]
async fn plot_writes_a_band_per_cell_with_the_observations_as_svg_and_png() {
    let (ctx, _) = fake().await;
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("fig.svg");
    let mut out = Vec::new();
    plot(&ctx, 3, &plot_request(&[]), &svg, &mut out)
        .await
        .unwrap();
    let text = String::from_utf8(out).unwrap();
    assert_eq!(
        text,
        format!(
            "wrote {} (2 cells, 3 observations)\n1 of 2 observation–cell pairs inside the cross-seed [min, max] (50.0 %)\n",
            svg.display()
        )
    );
    let doc = std::fs::read_to_string(&svg).unwrap();
    assert_eq!(doc.matches("<polygon").count(), 2, "one band per cell");
    assert!(
        doc.contains(
            "η_lo = 1e-8 Pa·s·m, n = 3 (mean, min–max band, each held to the next output)"
        ),
        "{doc}"
    );
    assert!(doc.contains("observed: vesicle 2"));
    // Only the chosen cell.
    plot(&ctx, 3, &plot_request(&["c2"]), &svg, &mut Vec::new())
        .await
        .unwrap();
    let doc = std::fs::read_to_string(&svg).unwrap();
    assert_eq!(doc.matches("<polygon").count(), 1);
    let png = dir.path().join("fig.PNG");
    plot(&ctx, 3, &plot_request(&[]), &png, &mut Vec::new())
        .await
        .unwrap();
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    // IHDR: width and height, big-endian, at bytes 16..24.
    let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
    assert_eq!((be(16), be(20)), (1440, 880));
}

#[tokio::test]
async fn plot_refuses_an_unknown_cell_format_or_scale_before_writing() {
    let (ctx, _) = fake().await;
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("fig.svg");
    let e = plot(&ctx, 3, &plot_request(&["c9"]), &svg, &mut Vec::new())
        .await
        .unwrap_err();
    assert_eq!(
        e.lines,
        vec!["error: --cells: sweep 3 has no cell c9; its cells: c1, c2"]
    );
    assert_eq!(e.code, 2);
    let pdf = dir.path().join("fig.pdf");
    let e = plot(&ctx, 3, &plot_request(&[]), &pdf, &mut Vec::new())
        .await
        .unwrap_err();
    assert_eq!(e.code, 2);
    assert!(
        e.lines[0].ends_with("name the figure *.svg or *.png"),
        "{:?}",
        e.lines
    );
    let mut huge = plot_request(&[]);
    huge.png_scale = 100.0;
    let e = plot(&ctx, 3, &huge, &dir.path().join("fig.png"), &mut Vec::new())
        .await
        .unwrap_err();
    assert_eq!(
        e.lines,
        vec!["error: --scale: must lie in [0.5, 8], got 100"]
    );
    assert!(std::fs::read_dir(dir.path()).unwrap().next().is_none());
}

#[test]
fn cell_labels_name_the_parameters_that_vary_or_all_for_one_cell() {
    use raftsweep_api::params::cell_labels;
    let cell = |eta_lo: f64, sigma: f64| CellStats {
        cell_id: "c".into(),
        identity: "i".into(),
        model: raftsweep_api::Model::Nsch,
        level: 3,
        line_tension_scale: 1.0,
        potential_root: 0.5,
        eta_lo_pa_s_m: eta_lo,
        eta_ld_pa_s_m: 3e-9,
        line_tension_pn: sigma,
        seeds_total: 1,
        seeds_succeeded: 1,
        points: vec![],
    };
    let (a, b, c) = (cell(1e-8, 1.4), cell(5e-8, 1.4), cell(5e-8, 2.0));
    assert_eq!(
        cell_labels(&[&a, &b]),
        vec!["η_lo = 1e-8 Pa·s·m, n = 1", "η_lo = 5e-8 Pa·s·m, n = 1"]
    );
    assert_eq!(
        cell_labels(&[&a, &c])[1],
        "η_lo = 5e-8 Pa·s·m, σ_γ = 2 pN, n = 1"
    );
    assert_eq!(
        cell_labels(&[&a]),
        vec!["η_lo = 1e-8 Pa·s·m, η_ld = 3e-9 Pa·s·m, σ_γ = 1.4 pN, n = 1"]
    );
    // A model axis is named (and only it, when nothing else varies).
    let mut ch = a.clone();
    ch.model = raftsweep_api::Model::Ch;
    ch.seeds_succeeded = 10;
    assert_eq!(cell_labels(&[&a, &ch]), vec!["nsch, n = 1", "ch, n = 10"]);
}

#[test]
fn fit_ranking_lists_the_servers_ranking_with_what_varies_and_the_error() {
    use raftsweep_api::types::{CellScore, Pool, Scores};
    let cell = |rank: u32, id: &str, eta_lo: f64, crps: f64, se: Option<f64>| CellScore {
        rank,
        cell_id: id.into(),
        model: raftsweep_api::Model::Nsch,
        level: 3,
        line_tension_scale: 1.0,
        potential_root: 0.5,
        eta_lo_pa_s_m: eta_lo,
        eta_ld_pa_s_m: 3e-9,
        line_tension_pn: 1.4,
        compared: 2,
        seeds: 3,
        crps,
        std_error: se,
        inside: 1,
        fraction_inside: 0.5,
    };
    let scores = Scores {
        sweep_id: 3,
        metric: "domain_count".into(),
        pool: Pool::Sweep,
        score: "fair CRPS".into(),
        cells: vec![
            cell(1, "near", 3e-8, 0.4166666, Some(0.123456)),
            cell(2, "far", 1e-8, 3.5, None),
        ],
    };
    let text = super::analysis::fit_ranking(&scores);
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines[1].starts_with("cells ranked by fit"), "{text}");
    assert!(
        lines[2]
            .split("  ")
            .map(str::trim)
            .filter(|h| !h.is_empty())
            .eq([
                "rank",
                "cell",
                "η_lo (Pa·s·m)",
                "crps",
                "± se",
                "seeds",
                "inside",
                "fraction"
            ]),
        "{text}"
    );
    assert!(
        lines[3].contains("near") && lines[3].contains("0.417") && lines[3].contains("0.123"),
        "{text}"
    );
    assert!(
        lines[4].contains("far") && lines[4].contains("3.5") && lines[4].contains(" - "),
        "{text}"
    );
    // One cell: nothing to rank.
    let one = Scores {
        cells: scores.cells[..1].to_vec(),
        ..scores.clone()
    };
    assert_eq!(super::analysis::fit_ranking(&one), "");
}

// ---- calibrations ----

/// What the calibrations fake saw: polls of `GET /calibrations/3`, budget bodies.
#[derive(Default)]
struct CalSeen {
    polls: u32,
    budgets: Vec<Value>,
}
type CalShared = Arc<Mutex<CalSeen>>;

fn calibration_spec() -> Value {
    json!({
        "name": "D from energies",
        "base": {"composition": "1:1:15", "solver": {"model": "ch", "level": 1, "t_final_s": 2}},
        "free": [
            {"param": "diffusivity_cm2_s", "min": 1e-6, "max": 1e-4},
            {"param": "line_tension_scale", "min": 1, "max": 424, "scale": "linear"}
        ],
        "seeds_per_point": 3,
        "budget": {"points": 4, "core_hours": 2},
        "batch": 2,
        "target": {"metric": "energy_ch", "observations": [{"t_s": 1, "value": 0.5}, {"t_s": 2, "value": 0.4}]}
    })
}

fn point(index: u32, x: [f64; 2], state: &str, j: Option<(f64, f64)>) -> CalibrationPoint {
    CalibrationPoint {
        index,
        sweep_id: 10 + i64::from(index),
        sweep_ids: vec![10 + i64::from(index)],
        x: x.to_vec(),
        state: state.into(),
        objective: j.map(|j| j.0),
        std_error: j.map(|j| j.1),
        crps: j.map(|j| j.0),
        speed_term: None,
        ordering_term: None,
        fraction_inside: j.map(|_| 0.5),
        seeds: j.map(|_| 2),
        in_region: false,
    }
}

/// Calibration 3: two points queued (`running`), or four with point 2 best and
/// points 2 and 4 in the region (`completed`).
fn calibration_view(state: CalibrationState) -> CalibrationView {
    let spec: CalibrationSpec = serde_json::from_value(calibration_spec()).unwrap();
    let calibration = spec.validate(vec![]).unwrap();
    let mut v = CalibrationView {
        id: 3,
        name: "D from energies".into(),
        state,
        created_at: "2026-12-01T10:00:00Z".into(),
        updated_at: "2026-12-01T10:05:00Z".into(),
        calibration,
        progress: CalibrationProgress {
            issued: 2,
            evaluated: 0,
            failed: 0,
            pending: 2,
            core_hours_issued: 0.0123456,
        },
        objective: "J = mean fair CRPS; lower is better".into(),
        points: vec![
            point(1, [1.2345678e-5, 212.5], "pending", None),
            point(2, [3.0e-6, 17.04], "pending", None),
        ],
        best: None,
        region: None,
        note: None,
    };
    if state == CalibrationState::Completed {
        v.points = vec![
            point(
                1,
                [1.2345678e-5, 212.5],
                "evaluated",
                Some((0.08123, 0.004)),
            ),
            point(2, [3.0e-6, 17.04], "evaluated", Some((0.012345, 0.00201))),
            point(3, [9.87e-5, 400.0], "failed", None),
            point(4, [2.5e-6, 33.3333], "evaluated", Some((0.0141, 0.0032))),
        ];
        v.points[1].in_region = true;
        v.points[3].in_region = true;
        v.progress = CalibrationProgress {
            issued: 4,
            evaluated: 3,
            failed: 1,
            pending: 0,
            core_hours_issued: 0.0246912,
        };
        v.best = Some(2);
        v.region = Some(ConfidenceRegion {
            rule: "within 2·√(SE² + SE_best²) of the best".into(),
            members: vec![2, 4],
            lower: vec![2.5e-6, 17.04],
            upper: vec![3.0e-6, 33.3333],
        });
    }
    v
}

async fn create_calibration(Json(body): Json<Value>) -> Response {
    if body["free"][0]["min"] == json!(0) {
        let p = Problem {
            kind: "/problems/validation".into(),
            title: "Validation failed".into(),
            status: 422,
            detail: None,
            errors: vec![FieldError::new(
                "/free/0/min",
                "must be positive on a log scale, got 0",
            )],
        };
        return (StatusCode::UNPROCESSABLE_ENTITY, Json(p)).into_response();
    }
    (
        StatusCode::CREATED,
        Json(calibration_view(CalibrationState::Running)),
    )
        .into_response()
}

/// Running at the first poll, completed from the second.
async fn get_calibration(State(s): State<CalShared>, UrlPath(id): UrlPath<i64>) -> Response {
    if id != 3 {
        return not_found(format!("no calibration {id}"));
    }
    let polls = {
        let mut seen = s.lock().unwrap();
        seen.polls += 1;
        seen.polls
    };
    let state = if polls == 1 {
        CalibrationState::Running
    } else {
        CalibrationState::Completed
    };
    Json(calibration_view(state)).into_response()
}

async fn pause_calibration() -> Response {
    let mut v = calibration_view(CalibrationState::Running);
    v.state = CalibrationState::Paused;
    Json(v).into_response()
}

async fn cancel_calibration() -> Response {
    let p = Problem {
        kind: "/problems/conflict".into(),
        title: "Conflict".into(),
        status: 409,
        detail: Some("calibration 3 is completed; cannot cancel".into()),
        errors: vec![],
    };
    (StatusCode::CONFLICT, Json(p)).into_response()
}

async fn calibration_budget(State(s): State<CalShared>, Json(body): Json<Value>) -> Response {
    s.lock().unwrap().budgets.push(body.clone());
    let mut v = calibration_view(CalibrationState::Completed);
    v.state = CalibrationState::Running;
    v.calibration.budget = serde_json::from_value(body).unwrap();
    Json(v).into_response()
}

async fn calibration_list() -> Json<CalibrationList> {
    let done = calibration_view(CalibrationState::Completed);
    let fresh = calibration_view(CalibrationState::Running);
    let summary = |v: &CalibrationView, id: i64, best: Option<usize>| CalibrationSummary {
        id,
        name: v.name.clone(),
        state: v.state,
        created_at: v.created_at.clone(),
        free: v.calibration.free.iter().map(|f| f.param).collect(),
        budget: v.calibration.budget.clone(),
        progress: v.progress.clone(),
        best_x: best.map(|i| v.points[i].x.clone()),
        best_objective: best.and_then(|i| v.points[i].objective),
    };
    Json(CalibrationList {
        calibrations: vec![summary(&fresh, 4, None), summary(&done, 3, Some(1))],
    })
}

async fn calibration_fake() -> (Ctx, CalShared) {
    let seen: CalShared = Arc::default();
    let app = axum::Router::new()
        .route(
            "/api/v1/calibrations",
            post(create_calibration).get(calibration_list),
        )
        .route("/api/v1/calibrations/{id}", get(get_calibration))
        .route("/api/v1/calibrations/{id}/pause", post(pause_calibration))
        .route("/api/v1/calibrations/{id}/cancel", post(cancel_calibration))
        .route("/api/v1/calibrations/{id}/budget", post(calibration_budget))
        .with_state(seen.clone());
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move { axum::serve(listener, app).await.unwrap() });
    (Ctx::new(&format!("http://{addr}"), None).unwrap(), seen)
}

#[test]
fn calibration_numbers_keep_four_significant_digits() {
    assert_eq!(sig4(1.2345678e-5), "1.235e-5");
    assert_eq!(sig4(0.012344), "0.01234");
    assert_eq!(sig4(0.0123456), "0.01235");
    assert_eq!(sig4(212.5), "212.5");
    assert_eq!(sig4(33.3333), "33.33");
    assert_eq!(sig4(424.0), "424");
    assert_eq!(sig4(123456.0), "123500");
    assert_eq!(sig4(3e-6), "3e-6");
    assert_eq!(sig4(0.0), "0");
    assert_eq!(sig4(f64::NAN), "-");
}

#[tokio::test]
async fn calibrate_prints_what_varies_the_seeds_the_budget_and_the_points_queued() {
    let (ctx, _) = calibration_fake().await;
    let dir = tempfile::tempdir().unwrap();
    let file = write_spec(&dir, &calibration_spec().to_string());
    let mut out = Vec::new();
    calibrate(&ctx, &file, false, &mut out).await.unwrap();
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines[..7],
        [
            "calibration 3 created: D from energies",
            "varies:    D (cm²/s) from 1e-6 to 1e-4 (log)",
            "           k from 1 to 424 (linear)",
            "seeds:     3 per point (seeds 1–3)",
            "budget:    4 points or 2 core-hours, whichever first, 2 at a time",
            "target:    energy_ch, 2 observations",
            "queued:    point 1 → sweep 11, point 2 → sweep 12",
        ],
        "{text}"
    );
    assert!(
        lines[7].starts_with("watch it:  raftsweep --server http://127.0.0.1:")
            && lines[7].ends_with(" calibration 3 --watch"),
        "{text}"
    );
}

#[tokio::test]
async fn a_rejected_calibration_names_the_field_and_exits_2() {
    let (ctx, _) = calibration_fake().await;
    let dir = tempfile::tempdir().unwrap();
    let mut doc = calibration_spec();
    doc["free"][0]["min"] = json!(0);
    let file = write_spec(&dir, &doc.to_string());
    let e = calibrate(&ctx, &file, false, &mut Vec::new())
        .await
        .unwrap_err();
    assert_eq!(
        e.lines,
        vec!["error: /free/0/min: must be positive on a log scale, got 0"]
    );
    assert_eq!(e.code, 2);
    let bad = write_spec(&dir, "{\"base\": ");
    let e = calibrate(&ctx, &bad, false, &mut Vec::new())
        .await
        .unwrap_err();
    assert_eq!((e.code, e.lines.len()), (2, 1));
    assert!(e.lines[0].contains("invalid JSON"), "{:?}", e.lines);
}

#[test]
fn the_points_table_marks_the_best_and_the_region() {
    let text = points_table(&calibration_view(CalibrationState::Completed)).render();
    assert_eq!(
        text,
        "point  sweep  D (cm²/s)      k  state                 J ± SE     CRPS  speed  inside  seeds  region\n\
         \x20   1     11   1.235e-5  212.5  evaluated    0.08123 ± 0.004  0.08123      -  50.0 %      2\n\
         \x20   2     12       3e-6  17.04  evaluated  0.01235 ± 0.00201  0.01235      -  50.0 %      2  * best\n\
         \x20   3     13    9.87e-5    400  failed                     -        -      -       -      -\n\
         \x20   4     14     2.5e-6  33.33  evaluated    0.0141 ± 0.0032   0.0141      -  50.0 %      2  *\n"
    );
}

#[tokio::test]
async fn calibration_prints_the_points_the_best_point_the_region_and_the_rule() {
    let (ctx, seen) = calibration_fake().await;
    seen.lock().unwrap().polls = 1; // answered completed
    let mut out = Vec::new();
    show_calibration(&ctx, 3, false, false, &mut out)
        .await
        .unwrap();
    let text = String::from_utf8(out).unwrap();
    assert!(
        text.starts_with(
            "calibration 3 (D from energies): completed\n\
             varies:    D (cm²/s) from 1e-6 to 1e-4 (log)\n\
             \x20          k from 1 to 424 (linear)\n\
             points:    3 evaluated, 1 failed, 0 pending of 4 issued; budget 4 points or 2 core-hours, whichever first; 0.02469 core-hours issued\n"
        ),
        "{text}"
    );
    assert_eq!(
        text.lines().filter(|l| l.contains(" evaluated  ")).count(),
        3
    );
    assert!(
        text.contains(
            "best:      point 2 (sweep 12): D = 3e-6, k = 17.04; J = 0.01235 ± 0.00201\n\
             region:    2 of 3 evaluated points (2, 4)\n\
             \x20          D (cm²/s) from 2.5e-6 to 3e-6\n\
             \x20          k from 17.04 to 33.33\n\
             \x20          rule: within 2·√(SE² + SE_best²) of the best\n"
        ),
        "{text}"
    );
    assert!(
        text.ends_with("objective: J = mean fair CRPS; lower is better\n"),
        "{text}"
    );
    assert!(!text.contains("note:"), "{text}");

    // --json: the view itself.
    let mut out = Vec::new();
    show_calibration(&ctx, 3, true, false, &mut out)
        .await
        .unwrap();
    let back: CalibrationView = serde_json::from_slice(&out).unwrap();
    assert_eq!(back, calibration_view(CalibrationState::Completed));

    let e = show_calibration(&ctx, 9, false, false, &mut Vec::new())
        .await
        .unwrap_err();
    assert_eq!(
        (e.lines, e.code),
        (
            vec!["error: 404 Not Found: no calibration 9".to_string()],
            1
        )
    );
}

#[tokio::test]
async fn calibrate_watch_polls_until_completed_then_prints_the_points() {
    let (ctx, seen) = calibration_fake().await;
    let dir = tempfile::tempdir().unwrap();
    let file = write_spec(&dir, &calibration_spec().to_string());
    let mut out = Vec::new();
    calibrate(&ctx, &file, true, &mut out).await.unwrap();
    let text = String::from_utf8(out).unwrap();
    assert_eq!(seen.lock().unwrap().polls, 2);
    // Without a terminal the bar is hidden and each new line is printed.
    assert!(
        text.contains("running: 0/4 points evaluated · 2 pending\n"),
        "{text}"
    );
    assert!(
        text.contains(
            "completed: 4/4 points evaluated (1 failed) · 0 pending · best J 0.01235 ± 0.00201\n"
        ),
        "{text}"
    );
    assert!(!text.contains("watch it:"), "{text}");
    assert!(
        text.contains("calibration 3 (D from energies): completed\n"),
        "{text}"
    );
}

#[tokio::test]
async fn calibration_actions_print_the_new_state_and_a_budget_keeps_the_other_limit() {
    let (ctx, seen) = calibration_fake().await;
    let mut out = Vec::new();
    calibration_action(&ctx, 3, CalibrationAction::Pause, false, &mut out)
        .await
        .unwrap();
    assert_eq!(
        String::from_utf8(out).unwrap(),
        "calibration 3 is now paused (0 of 2 issued points evaluated, 2 pending)\n"
    );
    let e = calibration_action(&ctx, 3, CalibrationAction::Cancel, false, &mut Vec::new())
        .await
        .unwrap_err();
    assert_eq!(
        (e.lines, e.code),
        (
            vec!["error: 409 Conflict: calibration 3 is completed; cannot cancel".to_string()],
            1
        )
    );
    let mut out = Vec::new();
    let more = CalibrationAction::Budget {
        points: Some(8),
        core_hours: None,
    };
    calibration_action(&ctx, 3, more, false, &mut out)
        .await
        .unwrap();
    assert_eq!(
        String::from_utf8(out).unwrap(),
        "calibration 3: budget now 8 points or 2 core-hours, whichever first; running (3 of 4 issued points evaluated, 0 pending)\n"
    );
    let hours = CalibrationAction::Budget {
        points: None,
        core_hours: Some(5.5),
    };
    calibration_action(&ctx, 3, hours, false, &mut Vec::new())
        .await
        .unwrap();
    assert_eq!(
        seen.lock().unwrap().budgets,
        vec![
            json!({"points": 8, "core_hours": 2.0}),
            json!({"points": 4, "core_hours": 5.5})
        ]
    );
}

#[tokio::test]
async fn calibrations_lists_progress_and_the_best_point() {
    let (ctx, _) = calibration_fake().await;
    let mut out = Vec::new();
    list_calibrations(&ctx, &mut out).await.unwrap();
    assert_eq!(
        String::from_utf8(out).unwrap(),
        "id  state      evaluated/issued   best J  best x           free                                   name\n \
         4  running                 0/2        -                   diffusivity_cm2_s, line_tension_scale  D from energies\n \
         3  completed               3/4  0.01235  D=3e-6, k=17.04  diffusivity_cm2_s, line_tension_scale  D from energies\n"
    );
}

// ---- contrast --window ----

type ContrastQueries = Arc<Mutex<Vec<std::collections::HashMap<String, String>>>>;

const CELL_A: &str = "00000000000000aa";
const CELL_B: &str = "00000000000000bb";

fn contrast_summary_of(q: &std::collections::HashMap<String, String>) -> Option<ContrastSummary> {
    let (from_s, to_s) = (q.get("from_s")?.parse().ok()?, q.get("to_s")?.parse().ok()?);
    let margin: Option<f64> = q.get("margin").and_then(|m| m.parse().ok());
    Some(ContrastSummary {
        from_s,
        to_s,
        n: 10,
        n_a: 10,
        n_b: 10,
        left_out: 0,
        mean_a: 7.2,
        mean_b: 7.6,
        difference: -0.4,
        ci_low: Some(-0.912),
        ci_high: Some(0.1124),
        df: Some(9.0),
        all_equal: false,
        p_permutation: 0.1875,
        permutations: 1024,
        exact: true,
        margin,
        p_tost: margin.map(|_| 0.0312),
        equivalent: margin.map(|_| true),
        method: "paired: the difference a − b of each seed's time average (n = 10)".into(),
    })
}

async fn contrasts_reply(
    State(seen): State<ContrastQueries>,
    Query(q): Query<std::collections::HashMap<String, String>>,
) -> Response {
    seen.lock().unwrap().push(q.clone());
    if q.get("margin").is_some_and(|m| m.starts_with('-')) {
        let p = Problem {
            kind: "/problems/validation".into(),
            title: "Validation failed".into(),
            status: 422,
            detail: None,
            errors: vec![FieldError::new(
                "margin",
                "must be a positive number, at most 1e12: the equivalence margin δ in the metric's units, got \"-1\"",
            )],
        };
        return (StatusCode::UNPROCESSABLE_ENTITY, Json(p)).into_response();
    }
    let side = |cell: &str| ContrastSide {
        sweep_id: 3,
        cell_id: cell.into(),
        label: format!("cell {cell}"),
    };
    Json(Contrast {
        metric: "domain_count".into(),
        a: side(CELL_A),
        b: side(CELL_B),
        method: ContrastMethod::Paired,
        pool: Pool::Sweep,
        method_reason: "the cells share initial conditions and 10 seeds".into(),
        confidence: 0.95,
        alignment: "output times present in both cells".into(),
        unmatched_times: 0,
        points: vec![ContrastPoint {
            t_s: 40.0,
            n_a: 10,
            n_b: 10,
            mean_a: 7.0,
            mean_b: 7.5,
            difference: -0.5,
            ci_low: Some(-1.0),
            ci_high: Some(0.0),
            df: Some(9.0),
        }],
        summary: contrast_summary_of(&q),
    })
    .into_response()
}

async fn contrast_fake() -> (Ctx, ContrastQueries) {
    let seen: ContrastQueries = Arc::default();
    let app = axum::Router::new()
        .route("/api/v1/sweeps/{id}/contrasts", get(contrasts_reply))
        .with_state(seen.clone());
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move { axum::serve(listener, app).await.unwrap() });
    (Ctx::new(&format!("http://{addr}"), None).unwrap(), seen)
}

fn contrast_request(window: Option<SummaryWindow>) -> ContrastRequest<'static> {
    ContrastRequest {
        metric: "domain_count",
        a: CELL_A,
        b: CELL_B,
        b_sweep: None,
        pool: Pool::Sweep,
        window,
    }
}

#[test]
fn a_window_is_two_times_the_second_after_the_first() {
    assert_eq!(parse_window("40:135"), Ok((40.0, 135.0)));
    assert_eq!(parse_window(" 0.5 : 1e2 "), Ok((0.5, 100.0)));
    for bad in ["40", "40:", "a:b", "40:inf", "40-135"] {
        let e = parse_window(bad).unwrap_err();
        assert!(e.contains("expected FROM:TO"), "{bad}: {e}");
    }
    assert!(
        parse_window("135:40")
            .unwrap_err()
            .contains("must be after")
    );
}

#[tokio::test]
async fn contrast_with_a_window_prints_one_summary_line() {
    let (ctx, seen) = contrast_fake().await;
    let w = SummaryWindow {
        from_s: 40.0,
        to_s: 135.0,
        margin: Some(0.5),
    };
    let mut out = Vec::new();
    contrast(&ctx, 3, &contrast_request(Some(w)), &mut out)
        .await
        .unwrap();
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "domain_count of a − b", "{text}");
    assert_eq!(
        lines[4],
        "time-averaged domain_count over [40, 135] s: a − b = -0.4 [-0.912, 0.112] (paired, n = 10); \
         sign-flip permutation p = 0.19 (exact, 1024 of 1024); TOST at ±0.5: p = 0.031, equivalent",
        "{text}"
    );
    assert!(lines[5].starts_with("  paired: the difference"), "{text}");
    assert!(
        !text.contains("output times have a 95 % interval"),
        "no table: {text}"
    );
    let q = seen.lock().unwrap()[0].clone();
    assert_eq!(
        (
            q["from_s"].as_str(),
            q["to_s"].as_str(),
            q["margin"].as_str()
        ),
        ("40", "135", "0.5")
    );
    // Without a window: the table, and no window asked for.
    let mut out = Vec::new();
    contrast(&ctx, 3, &contrast_request(None), &mut out)
        .await
        .unwrap();
    let text = String::from_utf8(out).unwrap();
    assert!(
        text.contains("0 of 1 output times have a 95 % interval"),
        "{text}"
    );
    assert!(!seen.lock().unwrap()[1].contains_key("from_s"));
    // A bad margin: the server's reason, naming the field.
    let bad = SummaryWindow {
        margin: Some(-1.0),
        ..w
    };
    let e = contrast(&ctx, 3, &contrast_request(Some(bad)), &mut Vec::new())
        .await
        .unwrap_err();
    assert_eq!(e.code, 2);
    assert!(
        e.lines[0].starts_with("error: margin: must be a positive number"),
        "{:?}",
        e.lines
    );
}

#[test]
fn the_summary_line_says_when_all_seeds_agree_and_when_it_sampled() {
    let mut s = contrast_summary_of(&std::collections::HashMap::from([
        ("from_s".to_string(), "0".to_string()),
        ("to_s".to_string(), "10".to_string()),
        ("margin".to_string(), "0.5".to_string()),
    ]))
    .unwrap();
    s.all_equal = true;
    s.difference = -1.0;
    (s.ci_low, s.ci_high, s.df, s.p_tost, s.equivalent) = (None, None, None, None, Some(false));
    s.p_permutation = 2.0 / 1024.0;
    assert_eq!(
        summary_line("domain_count", ContrastMethod::Paired, &s),
        "time-averaged domain_count over [0, 10] s: all 10 seeds differ by exactly -1 (paired); \
         sign-flip permutation p = 0.002 (exact, 1024 of 1024); TOST at ±0.5: not equivalent \
         (no spread: |a − b| ≥ 0.5)\n"
    );
    s.all_equal = false;
    (s.n, s.n_a, s.n_b, s.margin) = (25, 12, 13, None);
    (s.ci_low, s.ci_high) = (Some(-2.0), Some(0.5));
    (s.exact, s.permutations, s.p_permutation) = (false, 100_000, 0.2345);
    assert_eq!(
        summary_line("domain_count", ContrastMethod::Welch, &s),
        "time-averaged domain_count over [0, 10] s: a − b = -1 [-2, 0.5] (welch, n_a = 12, n_b = 13); \
         two-sample permutation p = 0.23 (Monte Carlo, 100000 random splits)\n"
    );
}

#[test]
fn a_calibration_on_two_compositions_names_them_and_every_sweep_of_a_point() {
    let mut doc = calibration_spec();
    doc["base"].as_object_mut().unwrap().remove("composition");
    doc["compositions"] = json!(["1:1:15", "1:2:25"]);
    doc["target"]["observations"] = json!([
        {"t_s": 1, "value": 0.5, "composition": "1:1:15"},
        {"t_s": 2, "value": 0.4, "composition": "1:1:15"},
        {"t_s": 2, "value": 0.3, "composition": "1:2:25"}
    ]);
    let spec: CalibrationSpec = serde_json::from_value(doc).unwrap();
    let mut v = calibration_view(CalibrationState::Completed);
    v.calibration = spec.validate(vec![]).unwrap();
    for p in &mut v.points {
        p.sweep_ids = vec![p.sweep_id, p.sweep_id + 100];
    }
    let text = calibration_text(&v);
    for want in [
        "on:        1:1:15, 1:2:25 (one sweep each per point)\n",
        "target:    energy_ch, 3 observations (1:1:15: 2, 1:2:25: 1)\n",
        "best:      point 2 (sweeps 12, 112): ",
    ] {
        assert!(text.contains(want), "{want:?} not in\n{text}");
    }
    let table = points_table(&v).render();
    assert!(
        table.lines().nth(2).unwrap().contains(" 12,112 "),
        "{table}"
    );
}

#[test]
fn a_calibration_with_an_ordering_says_it_and_shows_the_ordering_term() {
    let mut doc = calibration_spec();
    doc["base"].as_object_mut().unwrap().remove("composition");
    doc["compositions"] = json!(["1:1:15", "1:2:25"]);
    doc["target"] = json!({
        "metric": "domain_count",
        "orderings": [{"lower": "1:1:15", "higher": "1:2:25", "from_s": 40, "to_s": 135}],
        "ordering_weight": 0.5
    });
    doc["base"]["solver"]["t_final_s"] = json!(150);
    let spec: CalibrationSpec = serde_json::from_value(doc).unwrap();
    let mut v = calibration_view(CalibrationState::Completed);
    v.calibration = spec.validate(vec![]).unwrap();
    v.points[1].ordering_term = Some(0.3125);
    let text = calibration_text(&v);
    let want = "\n           ordering: 1:1:15 below 1:2:25 over [40, 135] s (weight 0.5)\n";
    assert!(text.contains(want), "{want:?} not in\n{text}");
    let table = points_table(&v).render();
    let head = table.lines().next().unwrap();
    assert!(head.contains(" order "), "{table}");
    assert!(
        table.lines().nth(2).unwrap().contains(" 0.3125 "),
        "{table}"
    );
    // Without orderings there is no such column.
    let plain = points_table(&calibration_view(CalibrationState::Completed)).render();
    assert!(
        !plain.lines().next().unwrap().contains(" order "),
        "{plain}"
    );
}

#[test]
fn speeds_scored_by_the_crps_of_their_logs_say_so_and_a_start_is_shown() {
    let mut doc = calibration_spec();
    doc["target"] = json!({
        "speeds": [{"t_s": 5, "max_speed_um_s": 0.02}, {"t_s": 9, "max_speed_um_s": 0.01}],
        "speed_score": "crps_log"
    });
    let spec: CalibrationSpec = serde_json::from_value(doc.clone()).unwrap();
    let mut v = calibration_view(CalibrationState::Completed);
    v.calibration = spec.validate(vec![]).unwrap();
    let text = calibration_text(&v);
    let want = "2 speeds (weight 1, scored by the CRPS of ln v)";
    assert!(
        text.contains(want),
        "{want:?} not in
{text}"
    );
    assert!(!created_text(&v, "", true).contains("start:"));
    doc["target"]["speed_score"] = json!("squared_log");
    doc["start"] = json!([[1e-5, 10], [2e-5, 20]]);
    let spec: CalibrationSpec = serde_json::from_value(doc).unwrap();
    v.calibration = spec.validate(vec![]).unwrap();
    let text = calibration_text(&v);
    assert!(text.contains("2 speeds (weight 1)\n"), "{text}");
    let created = created_text(&v, "", true);
    assert!(
        created.contains("start:     2 given points first\n"),
        "{created}"
    );
}
