//! Run snapshots through the service: a leased worker uploads the PNG and VTU of each
//! snapshot time; readers list and download them (a reused run shows its source's); bad
//! uploads are refused before their body, and replaced files are collected.

use crate::helpers::*;
use raftsweep_api::types::RunState;
use serde_json::json;

fn snapshot_spec() -> serde_json::Value {
    let mut s = one_run_spec();
    s["solver"]["snapshot_times_s"] = json!([0.5, 1.0]);
    s
}

#[tokio::test]
async fn a_leased_worker_uploads_snapshots_that_readers_list_and_download() {
    let app = spawn_app().await;
    let sweep = app.create(&snapshot_spec()).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    assert_eq!(lease.config.snapshot_times_s, [0.5, 1.0]);
    let png = b"\x89PNG\r\n\x1a\nnot really an image".to_vec();
    let vtu = b"<?xml version=\"1.0\"?>\n<VTKFile/>\n".to_vec();
    let c = &app.client;
    let v = c
        .upload_snapshot(lease.run_id, &lease.lease_token, 1, "png", png.clone())
        .await
        .unwrap();
    assert_eq!(
        (v.index, v.t_s, v.png_bytes, v.vtu_bytes),
        (1, 1.0, Some(png.len() as u64), None)
    );
    c.upload_snapshot(lease.run_id, &lease.lease_token, 1, "vtu", vtu.clone())
        .await
        .unwrap();
    // A second upload of the same file replaces the first (whose file goes at once); a
    // file no row names (an upload cut off) is the reaper's.
    c.upload_snapshot(lease.run_id, &lease.lease_token, 1, "png", png.clone())
        .await
        .unwrap();
    let dir = app.state.db.snapshots.dir().to_path_buf();
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 2);
    std::fs::write(
        dir.join(format!("run-{}-0abc.png", lease.run_id)),
        b"cut off",
    )
    .unwrap();
    let removed = raftsweep_server::reaper::collect_snapshot_files(&app.state)
        .await
        .unwrap();
    assert_eq!(removed, 1);
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 2);

    let list = c.snapshots(lease.run_id).await.unwrap();
    assert_eq!(list.snapshot_times_s, [0.5, 1.0]);
    assert_eq!(list.snapshots.len(), 1);
    let s = &list.snapshots[0];
    assert_eq!(
        s.png.as_deref(),
        Some(format!("/api/v1/runs/{}/snapshots/1/png", lease.run_id).as_str())
    );
    assert_eq!(c.snapshot_file(lease.run_id, 1, "png").await.unwrap(), png);
    assert_eq!(c.snapshot_file(lease.run_id, 1, "vtu").await.unwrap(), vtu);
    let r = app
        .http
        .get(app.url(&format!("/runs/{}/snapshots/1/png", lease.run_id)))
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["content-type"], "image/png");

    // Refusals: no such index, kind or file; a stale lease; too large.
    let e = c
        .upload_snapshot(lease.run_id, &lease.lease_token, 2, "png", png.clone())
        .await
        .unwrap_err();
    assert_eq!(
        (problem_status(&e), problem_fields(&e)),
        (422, vec!["index".to_string()])
    );
    let e = c
        .upload_snapshot(lease.run_id, &lease.lease_token, 0, "jpg", png.clone())
        .await
        .unwrap_err();
    assert_eq!(
        (problem_status(&e), problem_fields(&e)),
        (422, vec!["kind".to_string()])
    );
    let e = c
        .upload_snapshot(lease.run_id, "not-the-lease", 0, "png", png.clone())
        .await
        .unwrap_err();
    assert_eq!(problem_status(&e), 409);
    let big = vec![0u8; (raftsweep_server::routes::workers::SNAPSHOT_PNG_LIMIT + 1) as usize];
    let e = c
        .upload_snapshot(lease.run_id, &lease.lease_token, 0, "png", big)
        .await
        .unwrap_err();
    assert_eq!(problem_status(&e), 413);
    let e = c.snapshot_file(lease.run_id, 0, "png").await.unwrap_err();
    assert_eq!(problem_status(&e), 404);

    // The run completes; the same run again is reused and shows the same snapshots.
    app.upload(&lease, counted_samples(&[4, 3, 2]))
        .await
        .unwrap();
    app.complete(&lease, 3).await;
    let again = app.create(&snapshot_spec()).await;
    assert_eq!(again.counts.reused, 1);
    let reused = app.client.all_runs(again.id, None).await.unwrap();
    assert_eq!(reused[0].state, RunState::Reused);
    let list = c.snapshots(reused[0].id).await.unwrap();
    assert_eq!(list.snapshots.len(), 1);
    assert_eq!(c.snapshot_file(reused[0].id, 1, "vtu").await.unwrap(), vtu);
    assert!(sweep.id != again.id);
}

#[tokio::test]
async fn a_sweep_asking_for_more_than_sixteen_snapshots_per_run_is_refused() {
    let app = spawn_app().await;
    let mut s = one_run_spec();
    let times: Vec<f64> = (1..=17).map(|i| f64::from(i) / 17.0).collect();
    s["solver"]["snapshot_times_s"] = json!(times);
    let e = app.client.create_sweep(&s, None).await.unwrap_err();
    assert_eq!(problem_fields(&e), ["/solver/snapshot_times_s"]);
}
