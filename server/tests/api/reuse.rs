//! Cell identities across sweeps: results reused instead of computed again (and not
//! across solver versions, nor when the spec says `"reuse": false`), and cells pooled
//! across sweeps by identity, each seed counted once.

use crate::helpers::*;
use raftsweep_api::client::Download;
use raftsweep_api::types::{AddSeeds, Pool, RunState, SweepState};
use serde_json::{Value, json};

/// The counts of seed `seed` at t = 0, 0.5, 1 s: distinct per seed, so a mean says which
/// seeds it holds.
fn seed_counts(seed: u64) -> [u32; 3] {
    [20, 10 + seed as u32, 2 + seed as u32]
}

/// Claims and completes every queued run; the seeds computed, in claim order.
async fn feed(app: &TestApp) -> Vec<u64> {
    let worker = app.register("w").await;
    let mut seeds = Vec::new();
    while let Some(lease) = app.claim(worker).await {
        seeds.push(lease.config.seed);
        app.upload(&lease, counted_samples(&seed_counts(lease.config.seed)))
            .await
            .unwrap();
        app.complete(&lease, 3).await;
    }
    seeds
}

fn spec_with_seeds(seeds: Value) -> Value {
    let mut s = spec(1);
    s["seeds"] = seeds;
    s
}

/// The cross-seed mean of the domain count at t = 0.5 s of each cell, and its n.
fn half_time_means(stats: &raftsweep_api::types::SweepStats) -> Vec<(f64, u64)> {
    stats
        .cells
        .iter()
        .map(|c| {
            let p = &c.points[1];
            (p.metrics["domain_count"].mean, p.n_seeds)
        })
        .collect()
}

#[tokio::test]
async fn a_sweep_repeated_with_two_more_seeds_computes_only_the_new_runs() {
    let app = spawn_app().await;
    let first = app.create(&spec(2)).await;
    assert_eq!(first.counts.reused, 0);
    let mut computed = feed(&app).await;
    computed.sort_unstable();
    assert_eq!(computed, [1, 1, 2, 2]);

    // The same two cells with four seeds: seeds 1 and 2 are served from the first sweep.
    let again = app.create(&spec(4)).await;
    assert_eq!(again.runs, 8);
    assert_eq!((again.counts.reused, again.counts.queued), (4, 4));
    let e = again.normalized.estimate.expect("an estimate");
    assert_eq!(e.reused_runs, 4);
    assert!(
        (e.reused_core_hours - e.core_hours / 2.0).abs() < 1e-12 * e.core_hours,
        "{e:?}"
    );
    let mut computed = feed(&app).await;
    computed.sort_unstable();
    assert_eq!(computed, [3, 3, 4, 4], "only the new seeds are computed");

    let view = app.client.sweep(again.id).await.unwrap();
    assert_eq!(view.state, SweepState::Completed);
    assert_eq!((view.counts.succeeded, view.counts.reused), (4, 4));
    // The statistics hold all four seeds: mean of 11, 12, 13, 14 at t = 0.5 s.
    let stats = app.client.stats(again.id).await.unwrap();
    assert_eq!(half_time_means(&stats), vec![(12.5, 4), (12.5, 4)]);
    assert!(stats.cells.iter().all(|c| c.seeds_succeeded == 4));

    // A reused run names its source and shows the source's samples as its own.
    let runs = app.client.all_runs(again.id, None).await.unwrap();
    let reused: Vec<_> = runs
        .iter()
        .filter(|r| r.state == RunState::Reused)
        .collect();
    assert_eq!(reused.len(), 4);
    let r = reused[0];
    let source = r.reused_from.expect("reused_from");
    let src = app.client.run(source).await.unwrap();
    assert_eq!(
        (src.sweep_id, src.seed, src.cell_id.as_str()),
        (first.id, r.seed, r.cell_id.as_str())
    );
    let run = app.client.run(r.id).await.unwrap();
    assert_eq!(run.reused_from, Some(source));
    assert!(run.attempts.is_empty() && run.attempts_used == 0);
    assert_eq!(run.samples, 3);
    assert_eq!(run.provenance, src.provenance);
    let series = app.client.timeseries(r.id).await.unwrap();
    let counts: Vec<u32> = series
        .samples
        .iter()
        .map(|s| s.sample.domain_count)
        .collect();
    assert_eq!(counts, seed_counts(r.seed));
    // The state filter and the CSV exports know the state.
    let page = app
        .client
        .sweep_runs(again.id, Some(RunState::Reused), None, 100)
        .await
        .unwrap();
    assert_eq!(page.items.len(), 4);
    let results = app
        .client
        .download_text(again.id, Download::Results)
        .await
        .unwrap();
    assert_eq!(results.matches(",reused,").count(), 4, "{results}");
    // Each reused row spent nothing itself and names the run that computed it.
    let header: Vec<&str> = results.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (run_id, wall, from) = (col("run_id"), col("wall_s"), col("reused_from"));
    for line in results.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let id: i64 = f[run_id].parse().unwrap();
        match runs.iter().find(|r| r.id == id).unwrap().reused_from {
            Some(source) => {
                assert_eq!(
                    (f[wall], f[from]),
                    ("0", source.to_string().as_str()),
                    "{line}"
                )
            }
            None => assert_eq!(f[from], "", "{line}"),
        }
    }
    let timeseries = app
        .client
        .download_text(again.id, Download::Timeseries)
        .await
        .unwrap();
    assert_eq!(timeseries.lines().count(), 1 + 8 * 3);

    // The same sweep a third time is served whole: completed at once, nothing queued.
    let third = app.create(&spec(4)).await;
    assert_eq!(third.state, SweepState::Completed);
    assert_eq!(third.progress, 1.0, "a sweep served whole is done");
    assert_eq!(view.progress, 1.0);
    assert_eq!(third.counts.reused, 8);
    assert!(app.claim(app.register("idle").await).await.is_none());

    // Seeds added to a finished sweep are reused too when they are stored.
    let small = app.create(&spec(1)).await;
    assert_eq!(small.state, SweepState::Completed);
    let grown = app
        .client
        .add_seeds(
            small.id,
            &AddSeeds {
                total: Some(4),
                seeds: None,
            },
        )
        .await
        .unwrap();
    assert_eq!(grown.sweep.state, SweepState::Completed);
    assert_eq!((grown.sweep.counts.reused, grown.runs_changed), (8, 6));
}

#[tokio::test]
async fn reuse_false_or_a_changed_solver_version_computes_everything_again() {
    let app = spawn_app().await;
    app.create(&spec(2)).await;
    assert_eq!(feed(&app).await.len(), 4);

    let mut doc = spec(2);
    doc["reuse"] = json!(false);
    let fresh = app.create(&doc).await;
    assert_eq!((fresh.counts.reused, fresh.counts.queued), (0, 4));
    assert_eq!(fresh.normalized.estimate.unwrap().reused_runs, 0);
    assert_eq!(feed(&app).await.len(), 4);

    // Results computed by another solver version (a database from an older release):
    // none is reused.
    sqlx::query(
        "UPDATE runs SET summary_json = json_set(summary_json, '$.solver_version', '0.0.1')",
    )
    .execute(&app.state.db.writer)
    .await
    .unwrap();
    let upgraded = app.create(&spec(2)).await;
    assert_eq!((upgraded.counts.reused, upgraded.counts.queued), (0, 4));

    // `reuse` must be a boolean, named when it is not.
    let mut bad = spec(2);
    bad["reuse"] = json!("no");
    let e = app.client.create_sweep(&bad, None).await.unwrap_err();
    assert_eq!(problem_fields(&e), ["/reuse"]);
}

#[tokio::test]
async fn cells_pool_across_sweeps_by_identity_counting_each_seed_once() {
    let app = spawn_app().await;
    let a = app.create(&spec_with_seeds(json!([1, 2]))).await;
    feed(&app).await;
    let b = app.create(&spec_with_seeds(json!([3, 4]))).await;
    feed(&app).await;
    // Seeds 1 and 2 again, reused from sweep a: pooled, they are not counted twice.
    let c = app.create(&spec_with_seeds(json!([1, 2]))).await;
    assert_eq!(c.counts.reused, 4);

    let own = app
        .client
        .stats_pooled(a.id, &["domain_count"], Pool::Sweep)
        .await
        .unwrap();
    assert_eq!(half_time_means(&own), vec![(11.5, 2), (11.5, 2)]);
    for id in [a.id, b.id, c.id] {
        let pooled = app
            .client
            .stats_pooled(id, &["domain_count"], Pool::Identity)
            .await
            .unwrap();
        assert_eq!(pooled.pool, Pool::Identity);
        assert_eq!(
            half_time_means(&pooled),
            vec![(12.5, 4), (12.5, 4)],
            "sweep {id}"
        );
        assert!(
            pooled
                .cells
                .iter()
                .all(|c| (c.seeds_total, c.seeds_succeeded) == (4, 4))
        );
        assert_eq!(pooled.cells[0].identity, own.cells[0].identity);
    }
    assert_ne!(own.cells[0].identity, own.cells[1].identity);

    // A contrast of the two cells of sweep a, pooled: four seeds a side, paired.
    let cells = app.client.cells(a.id).await.unwrap().cells;
    let contrast = app
        .client
        .contrast_pooled(
            a.id,
            "domain_count",
            &cells[0].cell_id,
            &cells[1].cell_id,
            None,
            Pool::Identity,
        )
        .await
        .unwrap();
    assert_eq!(contrast.pool, Pool::Identity);
    assert_eq!(contrast.points[1].n_a, 4, "{contrast:?}");

    // The CSV and an unknown pool.
    let (status, body) = app
        .get_json(&format!("/sweeps/{}/stats?pool=everything", a.id))
        .await;
    assert_eq!(status, 422);
    assert_eq!(body["errors"][0]["field"], "pool", "{body}");
    let r = app
        .http
        .get(app.url(&format!("/sweeps/{}/stats.csv?pool=identity", a.id)))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let csv = r.text().await.unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let n = header.iter().position(|h| *h == "n_seeds").unwrap();
    assert!(
        csv.lines()
            .skip(1)
            .all(|l| l.split(',').nth(n) == Some("4")),
        "{csv}"
    );
}
