//! A whole sweep through real processes: submit, two remote workers, downloads.

use crate::helpers::*;
use raftsweep_api::client::Download;
use raftsweep_api::columns;
use raftsweep_api::types::RunState;
use std::collections::{BTreeMap, HashSet};
use std::time::Duration;

fn read_csv(text: &str) -> (Vec<String>, Vec<BTreeMap<String, String>>) {
    let mut r = csv::Reader::from_reader(text.as_bytes());
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let rows = r
        .records()
        .map(|rec| {
            let rec = rec.unwrap();
            header
                .iter()
                .cloned()
                .zip(rec.iter().map(String::from))
                .collect()
        })
        .collect();
    (header, rows)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1e-300)
}

#[tokio::test(flavor = "multi_thread")]
async fn a_sweep_of_two_cells_by_three_seeds_completes_on_two_remote_workers_and_stats_match_the_timeseries()
 {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(dir.path(), ServerOptions::default());
    let w1 = spawn_worker(dir.path(), &server.address, "w1", &[]);
    let w2 = spawn_worker(dir.path(), &server.address, "w2", &[]);
    let c = &server.client;
    wait_for_workers(&server, 2).await;

    let sweep = c
        .create_sweep(&small_sweep(2, 3, 1, 2.0, 0.25), None)
        .await
        .unwrap();
    assert_eq!((sweep.cells, sweep.runs), (2, 6));
    // CH has no flow: a sweep over η warns that its cells will not differ.
    assert!(
        sweep.warnings.iter().any(|w| w.contains("no flow")),
        "{:?}",
        sweep.warnings
    );

    let done = wait_for_completion(
        "the sweep to complete",
        c,
        sweep.id,
        Duration::from_secs(180),
        || format!("{}\n{}\n{}", server.logs(), w1.logs(), w2.logs()),
    )
    .await;
    assert_eq!(done.counts.succeeded, 6, "{:?}", done.counts);
    assert_eq!(done.progress, 1.0);
    // Everything lives in one SQLite file (plus its WAL) in the test's directory.
    assert!(std::fs::metadata(&server.db_path).unwrap().len() > 0);

    // Both workers took part, and each run needed exactly one attempt.
    let runs = c.all_runs(sweep.id, None).await.unwrap();
    let mut workers = HashSet::new();
    for r in &runs {
        assert_eq!(r.state, RunState::Succeeded);
        let view = c.run(r.id).await.unwrap();
        assert_eq!(view.attempts.len(), 1, "{:?}", view.attempts);
        workers.insert(view.attempts[0].worker_name.clone());
        assert!(view.provenance.is_some());
    }
    assert_eq!(workers.len(), 2, "runs went to {workers:?}");

    // timeseries.csv: 6 runs × 9 outputs (t = 0, 0.25, …, 2), parameters first.
    let (header, ts) = read_csv(
        &c.download_text(sweep.id, Download::Timeseries)
            .await
            .unwrap(),
    );
    assert_eq!(header, columns::timeseries_header());
    assert_eq!(ts.len(), 6 * 9);

    // stats.csv equals statistics recomputed here from timeseries.csv.
    let mut groups: BTreeMap<(String, u32), Vec<&BTreeMap<String, String>>> = BTreeMap::new();
    for row in &ts {
        let key = (row["cell_id"].clone(), row["output_index"].parse().unwrap());
        groups.entry(key).or_default().push(row);
    }
    let (sheader, stats) = read_csv(&c.download_text(sweep.id, Download::Stats).await.unwrap());
    assert_eq!(sheader, columns::stats_header());
    assert_eq!(stats.len(), groups.len());
    assert_eq!(stats.len(), 2 * 9);
    for s in &stats {
        let key = (
            s["cell_id"].clone(),
            s["output_index"].parse::<u32>().unwrap(),
        );
        let rows = &groups[&key];
        assert_eq!(s["n_seeds"].parse::<usize>().unwrap(), rows.len());
        assert_eq!(rows.len(), 3);
        for m in columns::metrics() {
            let x: Vec<f64> = rows.iter().map(|r| r[m].parse().unwrap()).collect();
            let n = x.len() as f64;
            let mean = x.iter().sum::<f64>() / n;
            let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
            let min = x.iter().copied().fold(f64::INFINITY, f64::min);
            let max = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let get = |stat: &str| s[&format!("{m}_{stat}")].parse::<f64>().unwrap();
            assert!(
                close(get("mean"), mean),
                "{m} mean {} vs {mean}",
                get("mean")
            );
            assert_eq!(get("min"), min, "{m} min");
            assert_eq!(get("max"), max, "{m} max");
            let std = get("std");
            assert!(
                (std - var.sqrt()).abs() <= 1e-9 * (mean.abs() + var.sqrt()) + 1e-300,
                "{m} std {std} vs {}",
                var.sqrt()
            );
        }
    }

    // The JSON statistics agree with the CSV.
    let json = c.stats(sweep.id).await.unwrap();
    assert_eq!(json.cells.len(), 2);
    assert!(
        json.cells
            .iter()
            .all(|cell| cell.points.len() == 9 && cell.seeds_succeeded == 3)
    );

    // results.csv: one row per run.
    let (rheader, results) = read_csv(&c.download_text(sweep.id, Download::Results).await.unwrap());
    assert_eq!(rheader, columns::results_header());
    assert_eq!(results.len(), 6);
    assert!(
        results
            .iter()
            .all(|r| r["state"] == "succeeded" && r["outputs"] == "9")
    );
}
