//! Tokens with real processes: `raftsweep-server token create` on the database, a
//! server that then needs them, a worker with `--token-file`, the CLI with
//! `RAFTSWEEP_TOKEN`, and a server that refuses to listen beyond loopback without one.

use crate::helpers::*;
use raftsweep_api::Client;
use std::process::Command;
use std::time::Duration;

#[tokio::test]
async fn a_sweep_runs_end_to_end_with_tokens_and_nothing_runs_without() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("raftsweep.db");
    let submit = create_token(&db, "submit", "alice");
    let worker = create_token(&db, "worker", "node-1");
    let worker_file = dir.path().join("worker.tok");
    std::fs::write(&worker_file, format!("{worker}\n")).unwrap();

    let server = spawn_server(dir.path(), ServerOptions::default());
    // Without the token the CLI gets the 401 as one line and a non-zero exit.
    let out = Command::new(bin("raftsweep"))
        .args(["--server", &server.address, "list"])
        .env_remove("RAFTSWEEP_TOKEN")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.starts_with("error: 401 Unauthorized"), "{err}");

    let spec = dir.path().join("sweep.json");
    std::fs::write(&spec, small_sweep(1, 2, 2, 0.2, 0.1).to_string()).unwrap();
    let out = Command::new(bin("raftsweep"))
        .args(["--server", &server.address, "submit"])
        .arg(&spec)
        .env("RAFTSWEEP_TOKEN", &submit)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let mut w = spawn_worker(
        dir.path(),
        &server.address,
        "w1",
        &["--token-file", worker_file.to_str().unwrap()],
    );
    let client = Client::with_token(&server.address, Some(&submit)).unwrap();
    let view = wait_for_completion(
        "the sweep with tokens",
        &client,
        1,
        Duration::from_secs(120),
        || format!("{}\n{}", server.logs(), w.logs()),
    )
    .await;
    assert_eq!(view.counts.succeeded, 2);
    let runs = client.sweep_runs(1, None, None, 10).await.unwrap();
    let run = client.run(runs.items[0].id).await.unwrap();
    assert_eq!(run.attempts[0].worker_token.as_deref(), Some("node-1"));
    assert!(w.terminate().success());
}

#[tokio::test]
async fn a_server_beyond_loopback_without_tokens_exits_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(bin("raftsweep-server"))
        .arg("--db")
        .arg(dir.path().join("raftsweep.db"))
        .args(["--listen", "0.0.0.0:0", "--local-workers", "0"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    let last = err.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("error: refusing to listen on 0.0.0.0:") && last.contains("token create"),
        "{err}"
    );
}

/// `raftsweep-server token revoke NAME --db DB` while the server runs.
fn revoke_token(db: &std::path::Path, name: &str) {
    token_command(db, &["revoke", name]);
}

#[tokio::test]
async fn revoking_the_last_token_locks_a_running_server_instead_of_opening_it() {
    for listen in ["0.0.0.0:0", "127.0.0.1:0"] {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("raftsweep.db");
        let submit = create_token(&db, "submit", "alice");
        let server = spawn_server(
            dir.path(),
            ServerOptions {
                listen: listen.into(),
                ..Default::default()
            },
        );
        let client = Client::with_token(&server.address, Some(&submit)).unwrap();
        client
            .create_sweep(&small_sweep(1, 1, 1, 0.2, 0.1), None)
            .await
            .expect("the token works before it is revoked");

        revoke_token(&db, "alice");
        for (method, path) in [
            ("POST", "/api/v1/sweeps/1/cancel"),
            ("GET", "/api/v1/sweeps"),
            ("GET", "/api/v1/sweeps/1/stats"),
        ] {
            let (status, ctype, body) = raw_http(&server.address, method, path, "").await;
            assert_eq!(status, 401, "{listen}: anonymous {method} {path}: {body}");
            assert_eq!(ctype, "application/problem+json");
        }
        let e = client
            .sweep(1)
            .await
            .expect_err("a revoked token is refused");
        assert_eq!(e.status(), Some(401), "{listen}: {e}");
        // Nothing was cancelled by the refused request.
        let reader = create_token(&db, "read", "bob");
        let view = Client::with_token(&server.address, Some(&reader)).unwrap();
        assert_ne!(
            view.sweep(1).await.unwrap().state,
            raftsweep_api::types::SweepState::Cancelled
        );
    }
}
