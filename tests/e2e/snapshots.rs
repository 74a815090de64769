//! Snapshots through the service with a real worker: at each snapshot time of an `nsch`
//! run the worker renders the field (colour bar, time label) and uploads the PNG and
//! the VTU; the server lists and serves them, and the run's page shows them.

use crate::helpers::*;
use serde_json::json;
use std::time::Duration;

#[tokio::test]
async fn a_worker_uploads_a_rendered_png_and_the_vtu_of_each_snapshot_time() {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(
        dir.path(),
        ServerOptions {
            local_workers: 1,
            ..Default::default()
        },
    );
    let c = &server.client;
    let mut spec = small_sweep(1, 1, 2, 1.0, 0.25);
    spec["solver"]["model"] = json!("nsch");
    spec["solver"]["snapshot_times_s"] = json!([0.5, 1.0]);
    let sweep = c.create_sweep(&spec, None).await.unwrap();
    wait_for_completion(
        "the snapshot sweep",
        c,
        sweep.id,
        Duration::from_secs(300),
        || server.logs(),
    )
    .await;
    let run = c.all_runs(sweep.id, None).await.unwrap()[0].id;
    let list = c.snapshots(run).await.unwrap();
    let times: Vec<f64> = list.snapshots.iter().map(|s| s.t_s).collect();
    assert_eq!(times, [0.5, 1.0], "{list:?}\n{}", server.logs());
    for s in &list.snapshots {
        let png = c.snapshot_file(run, s.index, "png").await.unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let dim = |at: usize| u32::from_be_bytes(png[at..at + 4].try_into().unwrap());
        assert_eq!((dim(16), dim(20)), (640, 640));
        assert_eq!(s.png_bytes, Some(png.len() as u64));
        let vtu = c.snapshot_file(run, s.index, "vtu").await.unwrap();
        let text = String::from_utf8(vtu).unwrap();
        assert!(text.starts_with("<?xml") && text.contains("<VTKFile type=\"UnstructuredGrid\""));
        // c, μ and the flow (nsch) are in it.
        for name in ["Name=\"c\"", "Name=\"mu\"", "Name=\"u\""] {
            assert!(text.contains(name), "{name} missing");
        }
    }

    // The run's page shows both pictures, loaded.
    let Some((_driver, browser)) =
        crate::dashboard::open_browser(&dir.path().join("profile")).await
    else {
        return;
    };
    browser
        .goto(&format!("{}/runs/{run}", server.address))
        .await
        .unwrap();
    crate::dashboard::until(
        &browser,
        "the snapshots on the run page",
        Duration::from_secs(30),
        "const imgs = [...document.querySelectorAll('#snapshots img')]; \
         return imgs.length === 2 && imgs.every((i) => i.complete && i.naturalWidth === 640)",
    )
    .await;
    let captions = crate::dashboard::js(
        &browser,
        "return [...document.querySelectorAll('#snapshots figcaption')].map((f) => f.textContent)",
    )
    .await;
    assert!(
        captions[0]
            .as_str()
            .is_some_and(|c| c.starts_with("t = 0.5 s") && c.contains("VTU")),
        "{captions}"
    );
    let _ = browser.close().await;
}
