//! A model comparison through real processes: a sweep with `model` as an axis runs on a
//! remote worker, and the contrast of its two cells comes back paired by seed, over HTTP
//! and from the CLI.

use crate::helpers::*;
use raftsweep_api::Model;
use raftsweep_api::types::ContrastMethod;
use std::process::Command;
use std::time::Duration;

#[tokio::test(flavor = "multi_thread")]
async fn nsch_against_ch_is_paired_by_seed_and_starts_from_the_same_initial_condition() {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(dir.path(), ServerOptions::default());
    let worker = spawn_worker(dir.path(), &server.address, "w", &[]);
    let c = &server.client;
    wait_for_workers(&server, 1).await;
    let spec = serde_json::json!({
        "name": "flow or not",
        "composition": "1:1:15",
        "model": ["nsch", "ch"],
        "seeds": [1, 2, 3],
        "solver": {"level": 2, "t_final_s": 0.5, "output_every_s": 0.25}
    });
    let sweep = c.create_sweep(&spec, None).await.unwrap();
    assert_eq!((sweep.cells, sweep.runs), (2, 6));
    let done = wait_for_completion(
        "the model sweep to complete",
        c,
        sweep.id,
        Duration::from_secs(300),
        || format!("{}\n{}", server.logs(), worker.logs()),
    )
    .await;
    assert_eq!(done.counts.succeeded, 6, "{:?}", done.counts);

    let cells = c.cells(sweep.id).await.unwrap().cells;
    assert_eq!((cells[0].model, cells[1].model), (Model::Nsch, Model::Ch));
    let c0 = c
        .contrast(
            sweep.id,
            "domain_count",
            &cells[0].cell_id,
            &cells[1].cell_id,
            None,
        )
        .await
        .unwrap();
    assert_eq!(c0.method, ContrastMethod::Paired, "{}", c0.method_reason);
    assert_eq!(c0.points.len(), 3, "t = 0, 0.25, 0.5");
    // One seed draws one c⁰ for both models: at t = 0 they differ by exactly zero.
    let p0 = &c0.points[0];
    assert_eq!((p0.t_s, p0.n_a, p0.difference), (0.0, 3, 0.0));
    assert_eq!((p0.ci_low, p0.ci_high), (Some(0.0), Some(0.0)));
    // The means are those of the per-cell statistics.
    let stats = c.stats_of(sweep.id, &["domain_count"]).await.unwrap();
    for (k, p) in c0.points.iter().enumerate() {
        let mean = |cell: usize| stats.cells[cell].points[k].metrics["domain_count"].mean;
        assert!((p.mean_a - mean(0)).abs() < 1e-12 && (p.mean_b - mean(1)).abs() < 1e-12);
    }

    // The run's provenance carries the dimensionless numbers the run detail shows.
    let runs = c.all_runs(sweep.id, None).await.unwrap();
    let nsch_run = runs.iter().find(|r| r.model == Model::Nsch).unwrap();
    let view = c.run(nsch_run.id).await.unwrap();
    let recorded = &view.provenance.as_ref().unwrap()["dimensionless"];
    assert_eq!(recorded["peclet"].as_f64(), Some(view.dimensionless.peclet));
    assert!(view.dimensionless.peclet > 0.0);

    // The same from the command line.
    let out = Command::new(bin("raftsweep"))
        .args([
            "--server",
            &server.address,
            "contrast",
            &sweep.id.to_string(),
        ])
        // The cells named by what varies between them, not by id.
        .args(["--a", "nsch", "--b", "ch"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("paired: the cells share initial conditions") && text.contains("and 3 seeds"),
        "{text}"
    );
    assert!(
        text.contains(&format!("a: sweep {} cell {}", sweep.id, cells[0].cell_id)),
        "{text}"
    );
    assert!(
        text.contains("of 3 output times have a 95 % interval"),
        "{text}"
    );
    let out = Command::new(bin("raftsweep"))
        .args(["--server", &server.address, "cells", &sweep.id.to_string()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.lines().next().unwrap_or_default().contains("Pe"),
        "{text}"
    );
    assert_eq!(
        text.lines()
            .filter(|l| l.contains(&cells[1].cell_id))
            .count(),
        1
    );
}
