//! Checkpoints: stored only with a matching hash and every sample before them, offered
//! with the next lease, their samples carried into the attempt that resumes, and
//! dropped once the run succeeds.

use crate::helpers::*;
use raftsweep_api::checkpoint::sha256_hex;
use raftsweep_api::types::{CheckpointUpload, Lease, ReleaseRun, RunState};

fn meta(lease: &Lease, t_s: f64, outputs: u32) -> CheckpointUpload {
    CheckpointUpload {
        lease_token: lease.lease_token.clone(),
        t_s,
        outputs,
    }
}

/// A checkpoint PUT with headers as given (the client would compute the hash itself).
async fn put_raw(
    app: &TestApp,
    lease: &Lease,
    sha: &str,
    t: &str,
    body: Vec<u8>,
) -> reqwest::Response {
    app.http
        .put(app.url(&format!("/runs/{}/checkpoint", lease.run_id)))
        .header("raftsweep-lease-token", &lease.lease_token)
        .header("raftsweep-checkpoint-sha256", sha)
        .header("raftsweep-checkpoint-t", t)
        .header("raftsweep-checkpoint-outputs", "2")
        .body(body)
        .send()
        .await
        .unwrap()
}

/// The checkpoint files beside the database, and their bytes.
fn checkpoint_files(app: &TestApp) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(app.state.db.checkpoints.dir())
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            let name = e.file_name().into_string().unwrap();
            (name, std::fs::read(e.path()).unwrap())
        })
        .collect();
    files.sort();
    files
}

async fn stored_checkpoints(app: &TestApp) -> i64 {
    sqlx::query_scalar("SELECT COUNT(*) FROM checkpoints")
        .fetch_one(&app.state.db.writer)
        .await
        .unwrap()
}

#[tokio::test]
async fn a_checkpoint_is_resumed_by_the_next_attempt_with_the_samples_before_it() {
    let app = spawn_app().await;
    app.create(&one_run_spec()).await;
    let worker = app.register("w").await;
    let first = app.claim(worker).await.unwrap();
    assert_eq!(first.checkpoint, None, "a fresh run has none");
    let bytes = b"RSCP-not-really-but-opaque-to-the-server".to_vec();

    // Before its samples are stored: refused, naming the count.
    let e = app
        .client
        .upload_checkpoint(first.run_id, &meta(&first, 0.5, 2), bytes.clone())
        .await
        .unwrap_err();
    assert_eq!(problem_status(&e), 422);
    assert_eq!(problem_fields(&e), ["raftsweep-checkpoint-outputs"]);
    app.upload(&first, counted_samples(&[9, 8])).await.unwrap();

    // More outputs than the run has.
    let e = app
        .client
        .upload_checkpoint(first.run_id, &meta(&first, 0.5, 4), bytes.clone())
        .await
        .unwrap_err();
    assert_eq!(problem_fields(&e), ["raftsweep-checkpoint-outputs"]);

    // A body that does not match its hash.
    let r = put_raw(
        &app,
        &first,
        &sha256_hex(b"other bytes"),
        "0.5",
        bytes.clone(),
    )
    .await;
    assert_eq!(r.status().as_u16(), 422);
    let body: serde_json::Value = r.json().await.unwrap();
    assert_eq!(body["errors"][0]["field"], "raftsweep-checkpoint-sha256");
    assert_eq!(
        checkpoint_files(&app),
        [],
        "a refused upload leaves no file"
    );

    // A header that is not a number.
    let r = put_raw(&app, &first, &sha256_hex(&bytes), "soon", bytes.clone()).await;
    assert_eq!(r.status().as_u16(), 422);

    let stored = app
        .client
        .upload_checkpoint(first.run_id, &meta(&first, 0.6, 2), bytes.clone())
        .await
        .unwrap();
    assert_eq!((stored.outputs, stored.t_s, stored.attempt), (2, 0.6, 1));
    assert_eq!(stored.sha256, sha256_hex(&bytes));
    // The bytes are in one file beside the database, which the row names.
    let files = checkpoint_files(&app);
    assert_eq!(files.len(), 1);
    assert_eq!(files[0].1, bytes);
    let named: Option<String> = sqlx::query_scalar("SELECT file FROM checkpoints")
        .fetch_one(&app.state.db.writer)
        .await
        .unwrap();
    assert_eq!(named.as_deref(), Some(files[0].0.as_str()));

    // A stale token can neither store nor read one.
    let mut stale = first.clone();
    stale.lease_token = "not-the-token".into();
    let e = app
        .client
        .upload_checkpoint(first.run_id, &meta(&stale, 0.6, 2), bytes.clone())
        .await
        .unwrap_err();
    assert_eq!(problem_status(&e), 409);
    let e = app
        .client
        .download_checkpoint(first.run_id, "not-the-token")
        .await
        .unwrap_err();
    assert_eq!(problem_status(&e), 409);

    // The worker gives the run back; the next lease offers the checkpoint.
    app.client
        .release(
            first.run_id,
            &ReleaseRun {
                lease_token: first.lease_token.clone(),
                reason: "worker shutting down".into(),
            },
        )
        .await
        .unwrap();
    let second = app.claim(worker).await.unwrap();
    assert_eq!(second.attempt, 2);
    let offered = second
        .checkpoint
        .clone()
        .expect("the checkpoint is offered");
    assert_eq!((offered.attempt, offered.outputs, offered.t_s), (1, 2, 0.6));
    assert_eq!(offered.size_bytes, bytes.len() as u64);
    let (got, sha) = app
        .client
        .download_checkpoint(second.run_id, &second.lease_token)
        .await
        .unwrap();
    assert_eq!((got, sha), (bytes.clone(), offered.sha256.clone()));
    let e = app
        .client
        .download_checkpoint(second.run_id, &first.lease_token)
        .await
        .unwrap_err();
    assert_eq!(problem_status(&e), 409, "the old lease reads nothing");

    let run = app.client.run(second.run_id).await.unwrap();
    assert_eq!(run.attempts[1].resumed_from_t_s, Some(0.6));
    assert_eq!(run.attempts[0].resumed_from_t_s, None);
    assert_eq!(
        run.attempts[1].samples, 2,
        "the samples before it carried over"
    );

    // The resumed attempt sends the rest; complete sees every output.
    app.upload(&second, counted_samples(&[9, 8, 7])[2..].to_vec())
        .await
        .unwrap();
    app.complete(&second, 3).await;
    let run = app.client.run(second.run_id).await.unwrap();
    assert_eq!(run.state, RunState::Succeeded);
    let series = app.client.timeseries(second.run_id).await.unwrap();
    let counts: Vec<u32> = series
        .samples
        .iter()
        .map(|s| s.sample.domain_count)
        .collect();
    assert_eq!(counts, [9, 8, 7]);
    assert_eq!(stored_checkpoints(&app).await, 0, "dropped after success");
    raftsweep_server::reaper::collect_checkpoints(&app.state)
        .await
        .unwrap();
    assert_eq!(checkpoint_files(&app), [], "its file removed by the reaper");
}

#[tokio::test]
async fn a_newer_checkpoint_replaces_the_file_of_the_one_before() {
    let app = spawn_app().await;
    app.create(&one_run_spec()).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    app.upload(&lease, counted_samples(&[5, 4])).await.unwrap();
    for (t, bytes) in [(0.1, vec![1u8; 3000]), (0.2, vec![2u8; 5000])] {
        app.client
            .upload_checkpoint(lease.run_id, &meta(&lease, t, 2), bytes.clone())
            .await
            .unwrap();
        let files = checkpoint_files(&app);
        assert_eq!(files.len(), 1, "only the latest is kept");
        assert_eq!(files[0].1, bytes);
    }
    let (got, sha) = app
        .client
        .download_checkpoint(lease.run_id, &lease.lease_token)
        .await
        .unwrap();
    assert_eq!((got, sha), (vec![2u8; 5000], sha256_hex(&[2u8; 5000])));
}

#[tokio::test]
async fn an_upload_cut_off_midway_leaves_nothing_and_a_stray_file_is_collected() {
    use tokio::io::AsyncWriteExt;
    let app = spawn_app().await;
    app.create(&one_run_spec()).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    // Half of a declared megabyte, then the connection closes.
    let host = app.address.trim_start_matches("http://");
    let mut socket = tokio::net::TcpStream::connect(host).await.unwrap();
    let head = format!(
        "PUT /api/v1/runs/{}/checkpoint HTTP/1.1\r\nHost: x\r\nContent-Length: 1000000\r\n\
         raftsweep-lease-token: {}\r\nraftsweep-checkpoint-sha256: {}\r\n\
         raftsweep-checkpoint-t: 0.1\r\nraftsweep-checkpoint-outputs: 0\r\n\r\n",
        lease.run_id,
        lease.lease_token,
        "0".repeat(64)
    );
    socket.write_all(head.as_bytes()).await.unwrap();
    socket.write_all(&[7u8; 500_000]).await.unwrap();
    // The file exists while the body arrives …
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    while checkpoint_files(&app).is_empty() {
        assert!(
            std::time::Instant::now() < deadline,
            "no file while uploading"
        );
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }
    // … and no reaper pass takes it for an orphan while it is under way.
    raftsweep_server::reaper::collect_checkpoints(&app.state)
        .await
        .unwrap();
    assert_eq!(checkpoint_files(&app).len(), 1);
    drop(socket);
    while !checkpoint_files(&app).is_empty() {
        assert!(
            std::time::Instant::now() < deadline,
            "the cut-off upload's file stayed"
        );
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }
    assert_eq!(stored_checkpoints(&app).await, 0);

    // A file no row names (as a crash between writing and committing leaves one) goes
    // at the next reaper pass; files that are not the server's stay.
    let dir = app.state.db.checkpoints.dir().to_path_buf();
    std::fs::write(dir.join("run-1-00ff.ckpt"), b"stray").unwrap();
    std::fs::write(dir.join("README"), b"mine").unwrap();
    let removed = raftsweep_server::reaper::collect_checkpoints(&app.state)
        .await
        .unwrap();
    assert_eq!(removed, 1);
    assert_eq!(
        checkpoint_files(&app),
        [("README".to_string(), b"mine".to_vec())]
    );
}

#[tokio::test]
async fn the_checkpoint_of_a_cancelled_run_is_collected() {
    let app = spawn_app().await;
    let sweep = app.create(&one_run_spec()).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    app.upload(&lease, counted_samples(&[3])).await.unwrap();
    app.client
        .upload_checkpoint(lease.run_id, &meta(&lease, 0.1, 1), vec![1, 2, 3])
        .await
        .unwrap();
    assert_eq!(stored_checkpoints(&app).await, 1);
    assert_eq!(checkpoint_files(&app).len(), 1);
    app.client.sweep_action(sweep.id, "cancel").await.unwrap();
    app.client
        .release(
            lease.run_id,
            &ReleaseRun {
                lease_token: lease.lease_token.clone(),
                reason: "cancelled".into(),
            },
        )
        .await
        .unwrap();
    raftsweep_server::reaper::collect_checkpoints(&app.state)
        .await
        .unwrap();
    assert_eq!(stored_checkpoints(&app).await, 0);
    assert_eq!(checkpoint_files(&app), []);
}
