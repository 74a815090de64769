//! Bearer tokens: 401 without one once any exists, 403 for the wrong role or another
//! token's worker, open health checks, revocation, and a server that refuses to listen
//! beyond loopback without tokens.

use crate::helpers::*;
use raftsweep_api::Client;
use raftsweep_api::types::{Heartbeat, Progress, RegisterWorker};
use raftsweep_server::config::TokenCommand;
use raftsweep_server::{Application, ServerConfig};
use std::path::Path;

/// `raftsweep-server token create` on `db`; the secret (the last line it prints).
async fn create_token(db: &Path, role: &str, name: &str) -> String {
    let mut out = Vec::new();
    raftsweep_server::tokens::run(
        TokenCommand::Create {
            db: db.to_path_buf(),
            role: role.into(),
            name: Some(name.into()),
        },
        &mut out,
    )
    .await
    .unwrap();
    let text = String::from_utf8(out).unwrap();
    text.lines().last().unwrap().to_string()
}

fn worker(name: &str) -> RegisterWorker {
    RegisterWorker {
        name: name.into(),
        host: "h".into(),
        concurrency: 1,
        version: "0".into(),
    }
}

#[tokio::test]
async fn once_a_token_exists_every_request_needs_one_with_the_right_role() {
    let app = spawn_app().await;
    let db = app.state.config.db.clone();
    let submit = create_token(&db, "submit", "alice").await;
    let read = create_token(&db, "read", "viewer").await;
    let node_a = create_token(&db, "worker", "node-a").await;
    let node_b = create_token(&db, "worker", "node-b").await;
    let with = |t: &str| Client::with_token(&app.address, Some(t)).unwrap();

    // Without a token, or with one the server does not know: 401, as problem+json.
    let r = app.http.get(app.url("/sweeps")).send().await.unwrap();
    assert_eq!(r.status(), 401);
    assert!(
        r.headers()["www-authenticate"]
            .to_str()
            .unwrap()
            .starts_with("Bearer")
    );
    assert_eq!(
        r.headers()["content-type"].to_str().unwrap(),
        "application/problem+json"
    );
    let e = with("rst_not-a-token")
        .list_sweeps(None, 10)
        .await
        .unwrap_err();
    assert_eq!(problem_status(&e), 401);
    // Health checks and the API's description stay open.
    for path in ["/healthz", "/readyz"] {
        let r = app.http.get(format!("{}{path}", app.address)).send().await;
        assert_eq!(r.unwrap().status(), 200, "{path}");
    }
    let r = app.http.get(app.url("/openapi.json")).send().await.unwrap();
    assert_eq!(r.status(), 200);

    // read may look but not submit; worker may not look; submit may do both.
    let e = with(&read)
        .create_sweep(&one_run_spec(), None)
        .await
        .unwrap_err();
    assert_eq!(problem_status(&e), 403);
    let sweep = with(&submit)
        .create_sweep(&one_run_spec(), None)
        .await
        .unwrap();
    // The sweep records the token that created it.
    assert_eq!(sweep.created_by.as_deref(), Some("alice"));
    assert_eq!(
        with(&read)
            .sweep(sweep.id)
            .await
            .unwrap()
            .created_by
            .as_deref(),
        Some("alice")
    );
    let e = with(&node_a).sweep(sweep.id).await.unwrap_err();
    assert_eq!(problem_status(&e), 403);
    let e = with(&submit).register(&worker("w")).await.unwrap_err();
    assert_eq!(
        problem_status(&e),
        403,
        "the worker protocol needs a worker token"
    );

    // A worker belongs to the token that registered it.
    let a = with(&node_a)
        .register(&worker("a"))
        .await
        .unwrap()
        .worker_id;
    let e = with(&node_b).claim(a, 0.0).await.unwrap_err();
    assert_eq!(
        problem_status(&e),
        403,
        "node-b claiming as node-a's worker"
    );
    let lease = with(&node_a).claim(a, 0.0).await.unwrap().unwrap();
    let hb = Heartbeat {
        lease_token: lease.lease_token.clone(),
        progress: Progress {
            t_s: 0.5,
            t_final_s: 1.0,
            steps: 1,
            wall_s: 0.1,
        },
    };
    let e = with(&node_b)
        .heartbeat(lease.run_id, &hb)
        .await
        .unwrap_err();
    assert_eq!(problem_status(&e), 403, "even with the right lease token");
    let e = with(&node_b)
        .upload_samples(
            lease.run_id,
            &raftsweep_api::types::SampleBatch {
                lease_token: lease.lease_token.clone(),
                attempt: lease.attempt,
                samples: three_samples([1.0; 3]),
            },
        )
        .await
        .unwrap_err();
    assert_eq!(problem_status(&e), 403);
    with(&node_a).heartbeat(lease.run_id, &hb).await.unwrap();
    let run = with(&read).run(lease.run_id).await.unwrap();
    assert_eq!(run.attempts[0].worker_token.as_deref(), Some("node-a"));

    // A revoked token is refused from then on.
    let mut out = Vec::new();
    raftsweep_server::tokens::run(
        TokenCommand::Revoke {
            db: db.clone(),
            name: "viewer".into(),
        },
        &mut out,
    )
    .await
    .unwrap();
    let e = with(&read).sweep(sweep.id).await.unwrap_err();
    assert_eq!(problem_status(&e), 401);
}

#[tokio::test]
async fn token_names_are_unique_and_roles_are_checked() {
    let app = spawn_app().await;
    let db = app.state.config.db.clone();
    create_token(&db, "read", "x").await;
    let mut out = Vec::new();
    let dup = raftsweep_server::tokens::run(
        TokenCommand::Create {
            db: db.clone(),
            role: "read".into(),
            name: Some("x".into()),
        },
        &mut out,
    )
    .await
    .unwrap_err();
    assert!(dup.to_string().contains("exists already"), "{dup}");
    let bad = raftsweep_server::tokens::run(
        TokenCommand::Create {
            db,
            role: "admin".into(),
            name: None,
        },
        &mut out,
    )
    .await
    .unwrap_err();
    assert!(bad.to_string().contains("--role"), "{bad}");
}

#[tokio::test]
async fn a_server_beyond_loopback_without_tokens_refuses_to_start() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("raftsweep.db");
    let mut config = ServerConfig::for_tests(&db);
    config.listen = "0.0.0.0:0".into();
    let e = Application::build(config.clone()).await.err().unwrap();
    let msg = format!("{e:#}");
    assert!(
        msg.contains("refusing to listen") && msg.contains("token create"),
        "{msg}"
    );

    let mut insecure = config.clone();
    insecure.insecure_no_auth = true;
    drop(Application::build(insecure).await.unwrap());

    create_token(&db, "submit", "ops").await;
    drop(Application::build(config).await.unwrap());
}
