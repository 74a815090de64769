//! Statistics across seeds and the CSV downloads.

use crate::helpers::*;
use raftsweep_api::client::Download;
use raftsweep_api::columns;
use raftsweep_api::types::Lease;
use serde_json::json;

/// Creates the 2-cell × 3-seed sweep and feeds cell 0's seeds the energies
/// `[3,2,1]`, `[5,4,3]`, `[7,6,5]` (completing the first two), leaving cell 1 empty.
async fn fed_sweep(app: &TestApp) -> (i64, Vec<Lease>) {
    let sweep = app.create(&spec(3)).await;
    let worker = app.register("w").await;
    let mut leases = Vec::new();
    for (k, e) in [[3.0, 2.0, 1.0], [5.0, 4.0, 3.0], [7.0, 6.0, 5.0]]
        .iter()
        .enumerate()
    {
        let lease = claim_cell(app, worker, 1e-8).await;
        app.upload(&lease, three_samples(*e)).await.unwrap();
        if k < 2 {
            app.complete(&lease, 3).await;
        }
        leases.push(lease);
    }
    (sweep.id, leases)
}

#[tokio::test]
async fn stats_are_mean_min_max_and_sample_std_across_seeds_live() {
    let app = spawn_app().await;
    let (id, _) = fed_sweep(&app).await;
    let stats = app.client.stats(id).await.unwrap();
    assert_eq!(stats.metrics, columns::metrics());
    assert_eq!(stats.cells.len(), 2);
    let c0 = &stats.cells[0];
    assert_eq!((c0.seeds_total, c0.seeds_succeeded), (3, 2));
    assert_eq!(c0.eta_lo_pa_s_m, 1e-8);
    assert_eq!(c0.points.len(), 3);
    // Output 1 (t = 0.5): energies 2, 4, 6 over two succeeded runs and one running.
    let p = &c0.points[1];
    assert_eq!((p.output_index, p.t_s, p.n_seeds), (1, 0.5, 3));
    let e = p.metrics["energy_ch"];
    assert_eq!((e.mean, e.min, e.max), (4.0, 2.0, 6.0));
    assert!((e.std.unwrap() - 2.0).abs() < 1e-12);
    assert_eq!(p.metrics["domains_lo"].mean, 5.0);
    assert_eq!(p.metrics["domains_lo"].std, Some(0.0));
    assert!(stats.cells[1].points.is_empty());
    assert_eq!(stats.cells[1].seeds_total, 3);

    let csv = app.client.download_text(id, Download::Stats).await.unwrap();
    let mut r = csv::Reader::from_reader(csv.as_bytes());
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(header, columns::stats_header());
    let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 3, "one row per cell per output index");
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    assert_eq!(&rows[1][col("energy_ch_mean")], "4");
    assert_eq!(&rows[1][col("energy_ch_std")], "2");
    assert_eq!(&rows[1][col("n_seeds")], "3");
    assert_eq!(&rows[1][col("composition")], "1:1:15");
    assert_eq!(&rows[1][col("eta_lo_pa_s_m")], "1e-8");
    assert_eq!(&rows[1][col("level")], "2");
    assert_eq!(&rows[0][col("model")], "ch");
}

#[tokio::test]
async fn a_new_attempt_replaces_the_old_one_in_the_stats() {
    let app = spawn_app().await;
    let sweep = app.create(&one_run_spec()).await;
    let worker = app.register("w").await;
    let a = app.claim(worker).await.unwrap();
    app.upload(&a, three_samples([9.0; 3])).await.unwrap();
    app.client
        .release(
            a.run_id,
            &raftsweep_api::types::ReleaseRun {
                lease_token: a.lease_token.clone(),
                reason: "shutdown".into(),
            },
        )
        .await
        .unwrap();
    // Released and queued, the run still shows what its attempt computed …
    let stats = app.client.stats(sweep.id).await.unwrap();
    assert_eq!(stats.cells[0].points.len(), 3);
    assert_eq!(stats.cells[0].points[2].metrics["energy_ch"].mean, 9.0);
    // … until the next attempt starts: then only that attempt's samples count.
    let b = app.claim(worker).await.unwrap();
    app.upload(&b, three_samples([1.0; 3])[..1].to_vec())
        .await
        .unwrap();
    let stats = app.client.stats(sweep.id).await.unwrap();
    let points = &stats.cells[0].points;
    assert_eq!(points.len(), 1);
    assert_eq!(
        (points[0].n_seeds, points[0].metrics["energy_ch"].mean),
        (1, 1.0)
    );
    assert_eq!(points[0].metrics["energy_ch"].std, None);
}

#[tokio::test]
async fn timeseries_csv_has_the_header_and_one_row_per_run_and_output() {
    let app = spawn_app().await;
    let (id, leases) = fed_sweep(&app).await;
    let text = app
        .client
        .download_text(id, Download::Timeseries)
        .await
        .unwrap();
    assert!(text.ends_with("\r\n"));
    let mut r = csv::Reader::from_reader(text.as_bytes());
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(header, columns::timeseries_header());
    let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 9);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    assert_eq!(&rows[0][col("run_id")], leases[0].run_id.to_string());
    assert_eq!(&rows[0][col("seed")], "1");
    assert_eq!(&rows[0][col("output_index")], "0");
    assert_eq!(&rows[2][col("t_s")], "1");
    assert_eq!(&rows[2][col("energy_ch")], "1");
    assert_eq!(&rows[3][col("energy_ch")], "5");
    assert_eq!(&rows[0][col("dt_s")], "0.001");
    assert_eq!(&rows[0][col("temperature_c")], "25");

    let resp = app.client.download(id, Download::Timeseries).await.unwrap();
    assert_eq!(resp.headers()["content-type"], "text/csv; charset=utf-8");
    let disposition = resp.headers()["content-disposition"].to_str().unwrap();
    assert!(disposition.starts_with("attachment"), "{disposition}");

    // One run's time series as CSV, with the same header, while it is running.
    let running = &leases[2];
    let csv1 = app.client.timeseries_csv(running.run_id).await.unwrap();
    let lines: Vec<&str> = csv1.lines().collect();
    assert_eq!(lines[0], columns::timeseries_header().join(","));
    assert_eq!(lines.len(), 4);
    let (status, _) = app
        .get_json(&format!("/runs/{}/timeseries?format=xml", running.run_id))
        .await;
    assert_eq!(status, 422);
}

#[tokio::test]
async fn results_csv_has_one_row_per_run_with_the_final_sample() {
    let app = spawn_app().await;
    let (id, leases) = fed_sweep(&app).await;
    let text = app
        .client
        .download_text(id, Download::Results)
        .await
        .unwrap();
    let mut r = csv::Reader::from_reader(text.as_bytes());
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(header, columns::results_header());
    let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 6);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    assert_eq!(&rows[0][col("run_id")], leases[0].run_id.to_string());
    assert_eq!(&rows[0][col("state")], "succeeded");
    assert_eq!(&rows[0][col("outputs")], "3");
    assert_eq!(&rows[0][col("final_energy_ch")], "1");
    assert_eq!(&rows[0][col("wall_s")], "0.30000000000000004");
    // Runs are queued seed by seed across the cells: cell 1's seeds 1 and 2 were
    // claimed on the way to cell 0's (running, no samples); cell 0's seed 3 runs.
    let states: Vec<&str> = rows.iter().map(|r| &r[col("state")]).collect();
    assert_eq!(
        states,
        [
            "succeeded",
            "running",
            "succeeded",
            "running",
            "running",
            "queued"
        ]
    );
    assert_eq!(&rows[4][col("final_energy_ch")], "5");
    assert_eq!(&rows[5][col("final_energy_ch")], "");
    assert_eq!(&rows[5][col("outputs")], "0");
    // The bulk potential's middle root: the symmetric well's.
    assert!(rows.iter().all(|r| &r[col("potential_root")] == "0.5"));
}

/// The values of the column `name` of a CSV download, row by row.
fn csv_column(text: &str, name: &str) -> Vec<String> {
    let mut r = csv::Reader::from_reader(text.as_bytes());
    let at = r
        .headers()
        .unwrap()
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"));
    r.records()
        .map(|row| row.unwrap()[at].to_string())
        .collect()
}

/// A sweep with the biased potential says so in every CSV file (runs that differ only
/// in it are told apart in a download).
#[tokio::test]
async fn every_csv_names_the_potential_root() {
    let app = spawn_app().await;
    let mut biased = spec(1);
    biased["solver"]["potential_root"] = json!(0.125);
    let sweep = app.create(&biased).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    app.upload(&lease, three_samples([3.0, 2.0, 1.0]))
        .await
        .unwrap();
    for what in [Download::Results, Download::Timeseries, Download::Stats] {
        let text = app.client.download_text(sweep.id, what).await.unwrap();
        let values = csv_column(&text, "potential_root");
        assert!(
            !values.is_empty() && values.iter().all(|v| v == "0.125"),
            "{what:?}: {values:?}"
        );
    }
}

/// A potential-root axis makes a cell per root, and every view of the sweep (runs,
/// cells, statistics, results.csv) names each cell's root.
#[tokio::test]
async fn a_potential_root_axis_is_named_in_every_view() {
    let app = spawn_app().await;
    let mut doc = spec(1);
    doc["eta_lo_pa_s_m"] = json!([1e-8]);
    doc["potential_root"] = json!([0.5, 0.125]);
    let sweep = app.create(&doc).await;
    let runs = app.client.all_runs(sweep.id, None).await.unwrap();
    let mut roots: Vec<f64> = runs.iter().map(|r| r.potential_root).collect();
    assert_eq!(roots, vec![0.5, 0.125]);
    let cells = app.client.cells(sweep.id).await.unwrap().cells;
    roots = cells.iter().map(|c| c.potential_root).collect();
    assert_eq!(roots, vec![0.5, 0.125]);
    let stats = app.client.stats(sweep.id).await.unwrap();
    roots = stats.cells.iter().map(|c| c.potential_root).collect();
    assert_eq!(roots, vec![0.5, 0.125]);
    let text = app
        .client
        .download_text(sweep.id, Download::Results)
        .await
        .unwrap();
    let column = csv_column(&text, "potential_root");
    assert_eq!(column, ["0.5", "0.125"]);
}

/// The flow observables of `Sample`, in `Sample::COLUMNS` order.
const FLOW_COLUMNS: [&str; 7] = [
    "max_speed_um_s",
    "kinetic_energy",
    "energy_total",
    "normal_velocity_l2",
    "divergence_l2",
    "stokes_solves",
    "stokes_iters",
];

#[tokio::test]
async fn flow_observables_round_trip_through_the_time_series_and_the_csv_downloads() {
    let app = spawn_app().await;
    let sweep = app.create(&one_run_spec()).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    let mut rec = sample(0, 0.0, 0.83, 12);
    rec.sample.max_speed_um_s = 0.4375;
    rec.sample.kinetic_energy = 1.25e-5;
    // Seventeen digits. (serde_json without its `float_roundtrip` feature misreads some
    // such values by one ulp, 1.3280125000000003 for one; this one it reads exactly.)
    rec.sample.energy_total = 1.3280125000000007;
    rec.sample.normal_velocity_l2 = 3.1e-7;
    rec.sample.divergence_l2 = 6.02e-4;
    rec.sample.stokes_solves = 17;
    // Beyond u32 and i32: the counters are u64 stored as SQLite INTEGERs.
    rec.sample.stokes_iters = 4_294_967_301;
    app.upload(&lease, vec![rec.clone()]).await.unwrap();

    // JSON: the typed client gets the sample back unchanged, under the field names.
    let ts = app.client.timeseries(lease.run_id).await.unwrap();
    assert_eq!(ts.samples, vec![rec.clone()]);
    let (status, json) = app
        .get_json(&format!("/runs/{}/timeseries", lease.run_id))
        .await;
    assert_eq!(status, 200);
    let s = &json["samples"][0];
    assert_eq!(s["max_speed_um_s"].as_f64(), Some(0.4375));
    assert_eq!(s["kinetic_energy"].as_f64(), Some(1.25e-5));
    assert_eq!(s["energy_total"].as_f64(), Some(1.3280125000000007));
    assert_eq!(s["normal_velocity_l2"].as_f64(), Some(3.1e-7));
    assert_eq!(s["divergence_l2"].as_f64(), Some(6.02e-4));
    assert_eq!(s["stokes_solves"].as_u64(), Some(17));
    assert_eq!(s["stokes_iters"].as_u64(), Some(4_294_967_301));

    // timeseries.csv: the seven columns end the header, in order, with the values.
    let text = app
        .client
        .download_text(sweep.id, Download::Timeseries)
        .await
        .unwrap();
    let mut r = csv::Reader::from_reader(text.as_bytes());
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(header, columns::timeseries_header());
    assert_eq!(header[header.len() - FLOW_COLUMNS.len()..], FLOW_COLUMNS);
    assert_eq!(header[header.len() - FLOW_COLUMNS.len() - 1], "wall_s");
    let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 1);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let expected = [
        "0.4375",
        "1.25e-5",
        "1.3280125000000007",
        "3.1e-7",
        "0.000602",
        "17",
        "4294967301",
    ];
    for (name, text) in FLOW_COLUMNS.iter().zip(expected) {
        assert_eq!(&rows[0][col(name)], text, "{name}");
        let x = columns::metric(&rec.sample, name).unwrap();
        assert_eq!(rows[0][col(name)].parse::<f64>().unwrap(), x, "{name}");
    }
    assert_eq!(&rows[0][col("energy_ch")], "0.83");

    // The run's own CSV has the same row.
    let one = app.client.timeseries_csv(lease.run_id).await.unwrap();
    let lines: Vec<&str> = one.lines().collect();
    assert_eq!(lines.len(), 2);
    let last_fields: Vec<&str> = lines[1].rsplit(',').take(7).collect();
    let mut want = expected;
    want.reverse();
    assert_eq!(last_fields, want);

    // They are metrics: results.csv has them as final_*, the statistics summarize them.
    let text = app
        .client
        .download_text(sweep.id, Download::Results)
        .await
        .unwrap();
    let mut r = csv::Reader::from_reader(text.as_bytes());
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    for (name, text) in FLOW_COLUMNS.iter().zip(expected) {
        assert_eq!(&rows[0][col(&format!("final_{name}"))], text, "{name}");
    }
    let stats = app.client.stats(sweep.id).await.unwrap();
    let p = &stats.cells[0].points[0];
    for name in FLOW_COLUMNS {
        assert!(stats.metrics.iter().any(|m| m == name), "{name}");
        let x = columns::metric(&rec.sample, name).unwrap();
        let m = p.metrics[name];
        assert_eq!((m.mean, m.min, m.max, m.std), (x, x, x, None), "{name}");
    }
    let text = app
        .client
        .download_text(sweep.id, Download::Stats)
        .await
        .unwrap();
    let mut r = csv::Reader::from_reader(text.as_bytes());
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    for (name, text) in FLOW_COLUMNS.iter().zip(expected) {
        assert_eq!(&rows[0][col(&format!("{name}_mean"))], text, "{name}");
        assert_eq!(&rows[0][col(&format!("{name}_std"))], "", "{name}");
    }
}

/// The timeseries.csv throughput target: 1,000,000 rows at ≥ 50 MB/s, streamed.
/// Run with `cargo test -p raftsweep-server --test api -- --ignored` (about 10 s).
#[tokio::test]
#[ignore = "benchmark: a million rows"]
async fn timeseries_csv_streams_a_million_rows_at_50_mb_per_s() {
    let app = spawn_app().await;
    let doc = json!({
        "composition": "1:1:15",
        "eta_lo_pa_s_m": {"min": 1e-8, "max": 5e-8, "steps": 10},
        "seeds": {"count": 100, "start": 1},
        "solver": {"level": 2, "t_final_s": 1, "output_every_s": 0.5}
    });
    let id = app.create(&doc).await.id;
    let w = &app.state.db.writer;
    let t0 = std::time::Instant::now();
    sqlx::query(
        "INSERT INTO workers (id, name, host, concurrency, version, registered_at_ms, last_seen_at_ms)
         VALUES (1000, 'bench', 'h', 1, 'v', 0, 0)",
    )
    .execute(w)
    .await
    .unwrap();
    sqlx::query(
        "INSERT INTO attempts (run_id, attempt, worker_id, started_at_ms, outcome)
         SELECT id, 1, 1000, 0, 'succeeded' FROM runs WHERE sweep_id = ?1",
    )
    .bind(id)
    .execute(w)
    .await
    .unwrap();
    sqlx::query(
        "UPDATE runs SET current_attempt = 1, attempts_used = 1, state = 'succeeded'
         WHERE sweep_id = ?1",
    )
    .bind(id)
    .execute(w)
    .await
    .unwrap();
    sqlx::query(
        "WITH RECURSIVE k(i) AS (SELECT 0 UNION ALL SELECT i + 1 FROM k WHERE i < 999)
         INSERT INTO samples
         SELECT r.id, 1, k.i, k.i * 0.5, 1e-3 * k.i + 1e-7, k.i * 10, 0, 0.29 + k.i * 1e-9,
                30.1 + k.i * 1e-3, 30.2 / (k.i + 1), 5, 1, 5, 0.123456789 * k.i, 1234,
                0.01 * k.i, 0.4 / (k.i + 1), 2e-5 / (k.i + 1), 0.2 * k.i + 1e-7, 3.1e-6,
                2e-4 / (k.i + 1), k.i * 4, k.i * 100
         FROM runs r, k WHERE r.sweep_id = ?1",
    )
    .bind(id)
    .execute(w)
    .await
    .unwrap();
    eprintln!("filled 1,000,000 samples in {:?}", t0.elapsed());

    let t0 = std::time::Instant::now();
    let mut resp = app.client.download(id, Download::Timeseries).await.unwrap();
    let (mut bytes, mut lines, mut largest) = (0usize, 0usize, 0usize);
    while let Some(chunk) = resp.chunk().await.unwrap() {
        bytes += chunk.len();
        largest = largest.max(chunk.len());
        lines += chunk.iter().filter(|b| **b == b'\n').count();
    }
    let secs = t0.elapsed().as_secs_f64();
    let mb_s = bytes as f64 / 1e6 / secs;
    eprintln!(
        "timeseries.csv: {lines} lines, {:.1} MB in {secs:.2} s = {mb_s:.0} MB/s (largest chunk {largest} B)",
        bytes as f64 / 1e6
    );
    assert_eq!(lines, 1_000_001);
    assert!(mb_s >= 50.0, "{mb_s:.1} MB/s");
    let peak = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmHWM")).map(String::from));
    eprintln!("peak memory: {peak:?}");

    let t0 = std::time::Instant::now();
    let stats = app.client.stats(id).await.unwrap();
    eprintln!("stats over 1,000,000 samples: {:?}", t0.elapsed());
    assert_eq!(stats.cells.len(), 10);
    assert_eq!(stats.cells[0].points.len(), 1000);
    assert_eq!(stats.cells[0].points[0].n_seeds, 100);
}
