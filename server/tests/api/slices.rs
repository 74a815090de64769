//! `slice.svg` and `slice.png`: an outcome against one parameter (the figure of
//! `raftsweep slice`), from known counts, and its bad parameters.

use crate::helpers::*;
use serde_json::Value;

struct Reply {
    status: u16,
    kind: String,
    points: Option<String>,
    at: Option<String>,
    body: Vec<u8>,
}

async fn get(app: &TestApp, path: &str) -> Reply {
    let r = app.http.get(app.url(path)).send().await.unwrap();
    let header = |name: &str| {
        r.headers()
            .get(name)
            .and_then(|v| v.to_str().ok())
            .map(String::from)
    };
    let (kind, points, at) = (
        header("content-type").unwrap_or_default(),
        header("raftsweep-slice-points"),
        header("raftsweep-slice-at-s"),
    );
    Reply {
        status: r.status().as_u16(),
        kind,
        points,
        at,
        body: r.bytes().await.unwrap().to_vec(),
    }
}

fn problem(body: &[u8]) -> (String, String) {
    let v: Value = serde_json::from_slice(body).unwrap();
    let text = |v: &Value| v.as_str().unwrap_or_default().to_string();
    (
        text(&v["errors"][0]["field"]),
        text(&v["errors"][0]["reason"]),
    )
}

/// The numbers in the attributes `names` of each `<tag>` drawn in the first series'
/// colour (its `colour_attr`), in the order drawn: `cx, cy` of a circle, the x, y pairs
/// of a polyline's `points`.
fn drawn(svg: &str, tag: &str, colour_attr: &str, names: &[&str]) -> Vec<Vec<f64>> {
    let attr = |e: &str, name: &str| -> String {
        e.split(&format!(" {name}=\""))
            .nth(1)
            .and_then(|v| v.split('"').next())
            .unwrap_or_default()
            .to_string()
    };
    svg.split(&format!("<{tag} "))
        .skip(1)
        .map(|e| format!(" {}", e.split("/>").next().unwrap_or_default()))
        .filter(|e| attr(e, colour_attr) == "#0072B2")
        .map(|e| {
            names
                .iter()
                .flat_map(|n| {
                    attr(&e, n)
                        .split([' ', ','])
                        .filter_map(|x| x.parse::<f64>().ok())
                        .collect::<Vec<_>>()
                })
                .collect()
        })
        .collect()
}

/// The domain counts of a run at t = 0, 0.5, 1 s: 30, then 10 + seed and 5 + seed for
/// η_lo = 1e-8, 20 + seed and 8 + seed for 2e-8.
fn counts(eta_lo: f64, seed: u64) -> [u32; 3] {
    let s = seed as u32;
    if eta_lo < 1.5e-8 {
        [30, 10 + s, 5 + s]
    } else {
        [30, 20 + s, 8 + s]
    }
}

#[tokio::test]
async fn the_slice_draws_each_cell_at_its_parameter_with_seed_bars_as_svg_or_png() {
    let app = spawn_app().await;
    let sweep = app.create(&spec(2)).await;
    let id = sweep.id;
    // Nothing computed yet: nothing to draw.
    let r = get(&app, &format!("/sweeps/{id}/slice.svg?param=eta_lo")).await;
    assert_eq!(
        (r.status, r.kind.as_str()),
        (409, "application/problem+json")
    );
    let worker = app.register("w").await;
    while let Some(lease) = app.claim(worker).await {
        let c = counts(lease.config.eta_lo_pa_s_m, lease.config.seed);
        app.upload(&lease, counted_samples(&c)).await.unwrap();
        app.complete(&lease, 3).await;
    }

    // The last output every cell has, t = 1 s: means 6.5 and 9.5 of seeds 1 and 2.
    let r = get(&app, &format!("/sweeps/{id}/slice.svg?param=eta_lo")).await;
    assert_eq!((r.status, r.kind.as_str()), (200, "image/svg+xml"));
    assert_eq!(
        (r.points.as_deref(), r.at.as_deref()),
        (Some("2"), Some("1"))
    );
    let svg = String::from_utf8(r.body).unwrap().replace('\n', "");
    for text in [
        ">1e-8<",
        ">2e-8<",
        "η_lo (Pa·s·m)",
        "domain_count at t = 1 s",
        "mean, bar: min–max across seeds",
        "all cells: ch, level 2, k = 1, η_ld",
    ] {
        assert!(svg.contains(text), "{text} not in the slice");
    }
    assert_eq!(svg.matches(">n = 2<").count(), 2, "n per point");
    // At 0.7 s: the output at 0.5 s (means 11.5 and 21.5), and the API's field name
    // as the parameter.
    let r = get(
        &app,
        &format!("/sweeps/{id}/slice.svg?param=eta_lo_pa_s_m&at=0.7&title=Viscosity"),
    )
    .await;
    assert_eq!((r.status, r.at.as_deref()), (200, Some("0.7")));
    let svg = String::from_utf8(r.body).unwrap();
    assert!(svg.contains("domain_count at t = 0.5 s") && svg.contains("Viscosity"));
    // The points where the counts put them: cell 2 (η_lo = 2e-8, right of cell 1) ten
    // units above cell 1, ten times its seed bar (max − min = 1), as long as its own.
    let points = drawn(&svg, "circle", "fill", &["cx", "cy"]);
    let bars: Vec<f64> = drawn(&svg, "polyline", "stroke", &["points"])
        .iter()
        .filter(|p| p.len() == 4 && p[0] == p[2])
        .map(|p| p[3] - p[1])
        .collect();
    assert_eq!(bars.len(), 2, "{bars:?}");
    assert!((bars[0] - bars[1]).abs() <= 1.0, "{bars:?}");
    let (a, b) = (&points[0], &points[1]);
    assert!(b[0] > a[0], "{points:?}");
    let rise = (a[1] - b[1]) / bars[0];
    assert!((9.0..=11.0).contains(&rise), "{rise}: {points:?} {bars:?}");
    // A parameter that does not vary, or the model, is refused naming those that vary.
    for (param, says) in [("k", "k does not vary"), ("model", "model is not numeric")] {
        let r = get(&app, &format!("/sweeps/{id}/slice.svg?param={param}")).await;
        assert_eq!(r.status, 422);
        let (field, reason) = problem(&r.body);
        assert_eq!(field, "param");
        assert!(
            reason.starts_with(says) && reason.ends_with("vary: eta_lo"),
            "{reason}"
        );
    }

    // PNG: 720 × 440 pixels times the scale, an RGB image that decodes.
    for (scale, w, h) in [(None, 1440, 880), (Some(1.0), 720, 440)] {
        let q = scale.map_or(String::new(), |s| format!("&scale={s}"));
        let r = get(&app, &format!("/sweeps/{id}/slice.png?param=eta_lo{q}")).await;
        assert_eq!((r.status, r.kind.as_str()), (200, "image/png"));
        let decoder = png::Decoder::new(std::io::Cursor::new(r.body));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (w, h));
    }

    // The fraction inside: none without observations, then one point per cell. 12 at
    // 0.5 s lies in cell 1's [11, 12] and outside cell 2's [21, 22]; 9 at 1 s outside
    // cell 1's [6, 7] and in cell 2's [9, 10].
    let inside = format!("/sweeps/{id}/slice.svg?param=eta_lo&y=inside");
    let r = get(&app, &inside).await;
    assert_eq!(r.status, 409);
    let v: Value = serde_json::from_slice(&r.body).unwrap();
    assert!(
        v["detail"]
            .as_str()
            .is_some_and(|d| d.contains("no observations")),
        "{v}"
    );
    let posted = app
        .http
        .post(app.url(&format!("/sweeps/{id}/observations")))
        .header("Content-Type", "text/csv")
        .body("t_s,metric,value\n0.5,domain_count,12\n1,domain_count,9\n")
        .send()
        .await
        .unwrap();
    assert_eq!(posted.status().as_u16(), 201);
    let r = get(&app, &inside).await;
    assert_eq!(
        (r.status, r.points.as_deref(), r.at),
        (200, Some("2"), None)
    );
    let svg = String::from_utf8(r.body).unwrap().replace('\n', "");
    assert_eq!(svg.matches(">1 of 2<").count(), 2, "{svg}");
    assert!(svg.contains("fraction of domain_count observations inside"));

    // Each bad parameter is named.
    let long = "x".repeat(100);
    for (query, name) in [
        ("", "param"),
        ("param=model", "param"),
        ("param=viscosity", "param"),
        (&format!("param={long}"), "param"),
        ("param=eta_lo&metric=speed", "metric"),
        ("param=eta_lo&at=-1", "at"),
        ("param=eta_lo&at=soon", "at"),
        ("param=eta_lo&at=inf", "at"),
        ("param=eta_lo&y=inside&at=1", "at"),
        ("param=eta_lo&y=median", "y"),
        ("param=eta_lo&pool=all", "pool"),
        ("param=eta_lo&scale=20", "scale"),
        ("param=eta_lo&scale=big", "scale"),
        (&format!("param=eta_lo&title={}", "t".repeat(201)), "title"),
    ] {
        let ext = if name == "scale" { "png" } else { "svg" };
        let r = get(&app, &format!("/sweeps/{id}/slice.{ext}?{query}")).await;
        assert_eq!(
            (r.status, r.kind.as_str()),
            (422, "application/problem+json"),
            "{query}"
        );
        assert_eq!(problem(&r.body).0, name, "{query}");
    }
    let r = get(
        &app,
        &format!("/sweeps/{id}/slice.svg?param=eta_lo&cells=a"),
    )
    .await;
    assert_eq!(r.status, 400, "an unknown query parameter");
    let r = get(&app, "/sweeps/999/slice.svg?param=eta_lo").await;
    assert_eq!(r.status, 404);
}
