//! `figure.svg` and `figure.png`: the envelope figure of `raftsweep plot`, served for
//! the dashboard's download button, and its bad parameters.

use crate::helpers::*;
use serde_json::Value;

async fn get(app: &TestApp, path: &str) -> (u16, String, Vec<u8>) {
    let r = app.http.get(app.url(path)).send().await.unwrap();
    let status = r.status().as_u16();
    let kind = r
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default()
        .to_string();
    (status, kind, r.bytes().await.unwrap().to_vec())
}

fn field(body: &[u8]) -> String {
    let v: Value = serde_json::from_slice(body).unwrap();
    v["errors"][0]["field"]
        .as_str()
        .unwrap_or_default()
        .to_string()
}

#[tokio::test]
async fn the_figure_names_what_varies_draws_observations_and_comes_as_svg_or_png() {
    let app = spawn_app().await;
    let sweep = app.create(&spec(2)).await;
    // Nothing computed yet: nothing to draw.
    let (status, kind, _) = get(&app, &format!("/sweeps/{}/figure.svg", sweep.id)).await;
    assert_eq!((status, kind.as_str()), (409, "application/problem+json"));
    let worker = app.register("w").await;
    while let Some(lease) = app.claim(worker).await {
        app.upload(&lease, counted_samples(&[10, 5, 2]))
            .await
            .unwrap();
        app.complete(&lease, 3).await;
    }
    let r = app
        .http
        .post(app.url(&format!("/sweeps/{}/observations", sweep.id)))
        .header("Content-Type", "text/csv")
        .body("t_s,metric,value,label\n0.5,domain_count,6,vesicle 1\n")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 201);

    let path = format!(
        "/sweeps/{}/figure.svg?metric=domain_count&axis=symlog&observations=true&title=Two%20viscosities",
        sweep.id
    );
    let (status, kind, body) = get(&app, &path).await;
    assert_eq!((status, kind.as_str()), (200, "image/svg+xml"));
    let svg = String::from_utf8(body).unwrap();
    for text in [
        "η_lo = 1e-8 Pa·s·m, n = 2",
        "η_lo = 2e-8 Pa·s·m, n = 2",
        "all cells: ch, level 2, k = 1, η_ld",
        "observed: vesicle 1",
        "Two viscosities",
        "logarithmic above",
    ] {
        assert!(svg.contains(text), "{text} not in the figure");
    }
    // One cell: the other's label is gone.
    let cells = app.client.cells(sweep.id).await.unwrap().cells;
    let (_, _, body) = get(
        &app,
        &format!("/sweeps/{}/figure.svg?cells={}", sweep.id, cells[1].cell_id),
    )
    .await;
    let one = String::from_utf8(body).unwrap();
    assert!(!one.contains("η_lo = 1e-8") && one.contains("η_lo = 2e-8"));

    // PNG: 720 × 440 pixels times the scale (IHDR width and height).
    for (scale, w, h) in [(None, 1440, 880), (Some(1.0), 720, 440)] {
        let q = scale.map_or(String::new(), |s| format!("?scale={s}"));
        let (status, kind, png) = get(&app, &format!("/sweeps/{}/figure.png{q}", sweep.id)).await;
        assert_eq!((status, kind.as_str()), (200, "image/png"));
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let dim = |at: usize| u32::from_be_bytes(png[at..at + 4].try_into().unwrap());
        assert_eq!((dim(16), dim(20)), (w, h));
    }

    // Each bad parameter is named.
    for (query, name) in [
        ("band=wide", "band"),
        ("axis=log", "axis"),
        ("metric=speed", "metric"),
        ("pool=all", "pool"),
        ("cells=0123456789abcdef", "cells"),
        ("scale=20", "scale"),
    ] {
        let ext = if name == "scale" { "png" } else { "svg" };
        let (status, kind, body) =
            get(&app, &format!("/sweeps/{}/figure.{ext}?{query}", sweep.id)).await;
        assert_eq!(
            (status, kind.as_str()),
            (422, "application/problem+json"),
            "{query}"
        );
        assert_eq!(field(&body), name, "{query}");
    }
    let (status, _, _) = get(&app, "/sweeps/999/figure.svg").await;
    assert_eq!(status, 404);
}
