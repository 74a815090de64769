//! The embedded default and the `raftsweep` CLI, as a user would type them.

use crate::helpers::*;

#[test]
fn the_quick_example_runs_on_in_process_workers_and_downloads_through_the_cli() {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(
        dir.path(),
        ServerOptions {
            local_workers: 2,
            ..Default::default()
        },
    );
    let example = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/quick.json");
    let submit = raftsweep(&server, &["submit", example]);
    assert!(submit.status.success(), "{}", text(&submit));
    let out = String::from_utf8_lossy(&submit.stdout).to_string();
    let id = out
        .split_whitespace()
        .skip_while(|w| *w != "sweep")
        .nth(1)
        .unwrap_or_else(|| panic!("no sweep id in {out:?}"))
        .to_string();

    let watch = raftsweep(&server, &["status", &id, "--watch"]);
    assert!(
        watch.status.success(),
        "{}\n{}",
        text(&watch),
        server.logs()
    );
    assert!(
        String::from_utf8_lossy(&watch.stdout).contains("completed"),
        "{}",
        text(&watch)
    );

    for (what, rows) in [("results", 6), ("timeseries", 6 * 21), ("stats", 2 * 21)] {
        let path = dir.path().join(format!("{what}.csv"));
        let dl = raftsweep(
            &server,
            &[
                "download",
                &id,
                "--what",
                what,
                "--out",
                path.to_str().unwrap(),
            ],
        );
        assert!(dl.status.success(), "{}", text(&dl));
        let body = std::fs::read_to_string(&path).unwrap();
        assert_eq!(body.lines().count(), rows + 1, "{what}: {body}");
    }

    // From 3 seeds to 4: two more runs, the sweep runs again and its files grow.
    let extend = raftsweep(&server, &["extend", &id, "--seeds", "4"]);
    assert!(extend.status.success(), "{}", text(&extend));
    assert!(
        String::from_utf8_lossy(&extend.stdout).contains("1 seed added (3 → 4), 2 runs queued"),
        "{}",
        text(&extend)
    );
    let watch = raftsweep(&server, &["status", &id, "--watch"]);
    assert!(watch.status.success(), "{}", text(&watch));
    let path = dir.path().join("results-4.csv");
    let dl = raftsweep(
        &server,
        &[
            "download",
            &id,
            "--what",
            "results",
            "--out",
            path.to_str().unwrap(),
        ],
    );
    assert!(dl.status.success(), "{}", text(&dl));
    assert_eq!(
        std::fs::read_to_string(&path).unwrap().lines().count(),
        8 + 1
    );
    let again = raftsweep(&server, &["extend", &id, "--seeds", "4"]);
    assert!(
        String::from_utf8_lossy(&again.stdout).contains("nothing added"),
        "{}",
        text(&again)
    );
    let fewer = raftsweep(&server, &["extend", &id, "--seeds", "2"]);
    assert_ne!(fewer.status.code(), Some(0), "{}", text(&fewer));
    assert!(
        String::from_utf8_lossy(&fewer.stderr).contains("/total"),
        "{}",
        text(&fewer)
    );

    // A bad spec: a non-zero exit and one readable line per bad field.
    let bad = dir.path().join("bad.json");
    std::fs::write(
        &bad,
        r#"{"composition": "1:1:15", "solver": {"level": 12}}"#,
    )
    .unwrap();
    let refused = raftsweep(&server, &["submit", bad.to_str().unwrap()]);
    assert_eq!(refused.status.code(), Some(2), "{}", text(&refused));
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("/solver/level"), "{}", text(&refused));
}
