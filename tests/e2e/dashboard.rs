//! The dashboard in a real headless Chromium, driven over WebDriver (chromedriver):
//! the sweeps page, a sweep's envelope figure checked against `GET /stats`, the
//! observation markers and the fraction inside, cancel from the page, the slice figure
//! fetched with a token and shown from memory, and the time a cold page load of a
//! 20-cell × 10-seed × 1,000-output sweep takes to draw its figure (printed, not
//! asserted).
//!
//! Needs the Debian packages `chromium` and `chromium-driver` (`.ci/run` installs
//! them). Without them the test says so and passes, unless `RAFTSWEEP_REQUIRE_BROWSER=1`
//! (set by CI), where it fails. `RAFTSWEEP_SCREENSHOT=FILE.png` keeps the sweep page's
//! screenshot (the README's picture).

use crate::helpers::*;
use fantoccini::{Client as Browser, ClientBuilder, Locator};
use raftsweep_api::Client;
use raftsweep_api::types::{SweepState, SweepStats};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";

/// chromedriver on a free port, killed on drop.
pub(crate) struct Driver {
    child: Child,
    port: u16,
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// chromedriver and a browser session, or `None` (with a note) when the packages are
/// missing and the browser is not required.
pub(crate) async fn open_browser(profile: &Path) -> Option<(Driver, Browser)> {
    let driver = std::env::var("RAFTSWEEP_CHROMEDRIVER").unwrap_or_else(|_| CHROMEDRIVER.into());
    let chromium = std::env::var("RAFTSWEEP_CHROMIUM").unwrap_or_else(|_| CHROMIUM.into());
    if !Path::new(&driver).exists() || !Path::new(&chromium).exists() {
        let required = std::env::var("RAFTSWEEP_REQUIRE_BROWSER").is_ok_and(|v| v == "1");
        assert!(
            !required,
            "RAFTSWEEP_REQUIRE_BROWSER=1 but {driver} or {chromium} is missing \
             (Debian: apt-get install chromium chromium-driver)"
        );
        eprintln!(
            "note: browser test skipped: {driver} or {chromium} is missing \
             (Debian: apt-get install chromium chromium-driver)"
        );
        return None;
    }
    let port = free_port();
    let child = Command::new(&driver)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start chromedriver");
    let driver = Driver { child, port };
    let deadline = Instant::now() + Duration::from_secs(30);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            Instant::now() < deadline,
            "chromedriver did not listen on {port}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        json!({
            "binary": chromium,
            // Headless as root in a sandbox-less container, and no background traffic
            // (this machine's network is closed).
            "args": [
                "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--no-first-run", "--disable-quic",
                "--window-size=1400,1200",
                format!("--user-data-dir={}", profile.display()),
            ],
        }),
    );
    let browser = ClientBuilder::rustls()
        .expect("TLS roots")
        .capabilities(caps)
        .connect(&format!("http://127.0.0.1:{}", driver.port))
        .await
        .expect("a WebDriver session");
    Some((driver, browser))
}

/// Waits for the button `id` to be enabled, clicks it and accepts its confirmation (the
/// dashboard asks before cancelling).
pub(crate) async fn click_confirmed(browser: &Browser, id: &str) {
    until(
        browser,
        &format!("an enabled {id} button"),
        Duration::from_secs(30),
        &format!("const b = document.getElementById('{id}'); return b && !b.disabled"),
    )
    .await;
    browser
        .find(Locator::Id(id))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    browser.accept_alert().await.expect("the confirmation");
}

/// Runs `script` (a function body) in the page and returns its value.
pub(crate) async fn js(b: &Browser, script: &str) -> Value {
    b.execute(script, vec![]).await.expect("script")
}

/// Waits until `script` returns something truthy; returns it.
pub(crate) async fn until(b: &Browser, what: &str, timeout: Duration, script: &str) -> Value {
    let deadline = Instant::now() + timeout;
    loop {
        let v = js(b, script).await;
        if !(v.is_null() || v == json!(false) || v == json!(0) || v == json!("")) {
            return v;
        }
        if Instant::now() > deadline {
            let error = js(b, "return document.getElementById('app').innerText").await;
            panic!("timed out after {timeout:?} waiting for {what}; page:\n{error}");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The figure's cells agree with `GET /stats` at every output time: one mean, low and
/// high series per cell, the values equal to the statistics.
fn check_figure_against_stats(fig: &Value, stats: &SweepStats) {
    let x: Vec<f64> = serde_json::from_value(fig["x"].clone()).expect("figure x");
    let cells = fig["cells"].as_array().expect("figure cells");
    assert_eq!(cells.len(), stats.cells.len(), "one series per cell");
    assert_eq!(fig["bands"], json!(stats.cells.len()), "one band per cell");
    let mut checked = 0;
    for (cell, expected) in cells.iter().zip(&stats.cells) {
        assert_eq!(cell["cell_id"], json!(expected.cell_id));
        for p in &expected.points {
            let i = x
                .iter()
                .position(|&t| t == p.t_s)
                .unwrap_or_else(|| panic!("t = {} not on the figure's axis", p.t_s));
            let s = p.metrics["domain_count"];
            assert_eq!(
                cell["mean"][i].as_f64(),
                Some(s.mean),
                "mean at t = {}",
                p.t_s
            );
            assert_eq!(cell["low"][i].as_f64(), Some(s.min), "min at t = {}", p.t_s);
            assert_eq!(
                cell["high"][i].as_f64(),
                Some(s.max),
                "max at t = {}",
                p.t_s
            );
            checked += 1;
        }
    }
    assert!(checked >= 2 * 5, "checked {checked} points");
}

#[tokio::test(flavor = "multi_thread")]
async fn the_dashboard_draws_the_envelope_with_observations_and_cancels_from_the_page() {
    let dir = tempfile::tempdir().unwrap();
    let Some((_driver, browser)) = open_browser(&dir.path().join("profile")).await else {
        return;
    };
    let server = spawn_server(
        dir.path(),
        ServerOptions {
            local_workers: 2,
            ..Default::default()
        },
    );
    let c = &server.client;
    // 2 cells × 2 seeds on level 2, t = 0 … 1 s every 0.25 s.
    let done = c
        .create_sweep(&small_sweep(2, 2, 2, 1.0, 0.25), None)
        .await
        .unwrap();
    wait_for_completion(
        "the small sweep",
        c,
        done.id,
        Duration::from_secs(300),
        || server.logs(),
    )
    .await;
    let stats = c.stats(done.id).await.unwrap();
    let first = &stats.cells[0];
    let at = |t: f64| {
        first
            .points
            .iter()
            .find(|p| p.t_s == t)
            .expect("output")
            .metrics["domain_count"]
    };
    // One observation on the minimum (inside), one above the maximum (outside), one
    // tied to no cell (compared with both).
    let csv = format!(
        "t_s,metric,value,cell_id,label\n0.5,domain_count,{},{},vesicle 1\n\
         0.5,domain_count,{},{},vesicle 1\n0.75,domain_count,{},,vesicle 2\n",
        at(0.5).min,
        first.cell_id,
        at(0.5).max + 5.0,
        first.cell_id,
        at(0.75).max
    );
    let stored = c
        .post_observations(done.id, csv, true, false)
        .await
        .unwrap();
    assert_eq!(stored.stored, 3);
    let envelope = c.envelope(done.id, "domain_count", None).await.unwrap();

    // The sweeps page lists it; its link opens the sweep page.
    browser.goto(&format!("{}/", server.address)).await.unwrap();
    let link = browser
        .wait()
        .at_most(Duration::from_secs(30))
        .for_element(Locator::Css(&format!(
            "#sweeps tr[data-id='{}'] a",
            done.id
        )))
        .await
        .expect("the sweep in the list");
    link.click().await.unwrap();
    until(
        &browser,
        "the figure",
        Duration::from_secs(30),
        "return document.body.dataset.figure",
    )
    .await;
    let fig = js(&browser, "return window.raftsweep.figure").await;
    assert_eq!(fig["metric"], "domain_count");
    // The metric menu: physical observables first, the solver's diagnostics apart.
    let groups = js(
        &browser,
        "return [...document.querySelectorAll('#metric optgroup')].map((g) => \
         [g.label, [...g.children].map((o) => o.value)])",
    )
    .await;
    assert_eq!(groups[0][0], "physical observables", "{groups}");
    assert_eq!(groups[1][0], "solver diagnostics", "{groups}");
    let in_group = |k: usize, m: &str| {
        groups[k][1]
            .as_array()
            .is_some_and(|a| a.contains(&json!(m)))
    };
    assert!(
        in_group(0, "domain_count") && in_group(0, "perimeter_R"),
        "{groups}"
    );
    assert!(
        in_group(1, "wall_s") && in_group(1, "dt_s") && !in_group(0, "wall_s"),
        "{groups}"
    );
    check_figure_against_stats(&fig, &stats);
    // The log-time axis has ticks between 0 and the end, not only at whole decades
    // (outputs every 0.25 s to 1 s: 0, 0.2, 0.5, 1).
    assert_eq!(fig["axis"], "symlog");
    assert_eq!(fig["xTicks"], json!([0, 0.2, 0.5, 1]), "{}", fig["xTicks"]);
    // Three series per cell (mean, min, max) and one marker series per label.
    assert_eq!(fig["series"], json!(2 * 3 + 2), "{fig}");
    assert_eq!(fig["observations"], json!(3));
    let inside = browser
        .find(Locator::Id("inside-fraction"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let o = &envelope.overall;
    assert!(
        inside.starts_with(&format!(
            "{} of {} observation–cell pairs",
            o.inside, o.compared
        )),
        "{inside}"
    );
    // vesicle 1: the minimum (inside) and above the maximum (outside) of cell 0;
    // vesicle 2 on cell 0's maximum (inside) and against cell 1's band.
    let second = stats.cells[1]
        .points
        .iter()
        .find(|p| p.t_s == 0.75)
        .expect("output")
        .metrics["domain_count"];
    let v2 = at(0.75).max;
    let expected = 2 + u64::from(second.min <= v2 && v2 <= second.max);
    assert_eq!((o.compared, o.inside), (4, expected), "{:?}", envelope.rows);
    // The cells ranked by fit: both scored (the observation tied to no cell meets cell
    // 1 too), as the server ranks them (lowest CRPS first).
    let ranking = js(
        &browser,
        "return [...document.querySelectorAll('#fit-ranking tbody tr')].map((r) => \
         Number(r.children[2].textContent))",
    )
    .await;
    let scores = c
        .scores(done.id, "domain_count", raftsweep_api::types::Pool::Sweep)
        .await
        .unwrap();
    let crps: Vec<f64> = scores.cells.iter().map(|s| s.crps).collect();
    let shown: Vec<f64> = ranking
        .as_array()
        .expect("ranking rows")
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(shown.len(), 2, "{ranking}");
    assert!(shown[0] <= shown[1], "{ranking}");
    for (a, b) in shown.iter().zip(&crps) {
        assert!(
            (a - b).abs() <= 1e-3 * b.abs().max(1.0),
            "{ranking} against {crps:?}"
        );
    }
    // The download links give the server's rendering of this figure (the CLI's).
    let got = js(
        &browser,
        "const a = document.getElementById('figure-svg'); \
         return fetch(a.href).then(async (r) => [a.href, r.status, \
           r.headers.get('content-type'), (await r.text()).includes('observed: vesicle 1')])",
    )
    .await;
    assert_eq!(got[1], json!(200), "{got}");
    assert_eq!(got[2], "image/svg+xml", "{got}");
    assert_eq!(got[3], json!(true), "{got}");
    assert!(
        got[0]
            .as_str()
            .is_some_and(|h| h.contains("axis=symlog") && h.contains("observations=true")),
        "{got}"
    );
    let png = js(
        &browser,
        "return fetch(document.getElementById('figure-png').href).then((r) => \
         [r.status, r.headers.get('content-type')])",
    )
    .await;
    assert_eq!(png, json!([200, "image/png"]));
    // The canvas was drawn: uPlot puts one per chart.
    assert_eq!(
        js(
            &browser,
            "return document.querySelectorAll('#figure canvas').length"
        )
        .await,
        json!(1)
    );
    // The contrast of the two cells: `ch` has no flow, so cells that differ only in
    // η_lo give the same counts per seed, a paired difference of exactly zero.
    until(
        &browser,
        "the contrast",
        Duration::from_secs(30),
        "return window.raftsweep.contrast",
    )
    .await;
    let contrast = js(&browser, "return window.raftsweep.contrast").await;
    assert_eq!(contrast["method"], "paired", "{contrast}");
    assert_eq!(contrast["excluding"], json!(0), "{contrast}");
    assert_eq!(contrast["summary"], Value::Null, "no window, no summary");
    // A window and a margin give the summary contrast: every seed's difference is 0,
    // so there is no interval, and 0 lies within ±0.5.
    js(
        &browser,
        "for (const [id, v] of [['summary-from', '0.25'], ['summary-to', '1'], ['summary-margin', '0.5']]) { \
           const i = document.getElementById(id); i.value = v; i.dispatchEvent(new Event('change')); } \
         return true",
    )
    .await;
    let summary = until(
        &browser,
        "the summary contrast",
        Duration::from_secs(30),
        "const c = window.raftsweep.contrast; \
         return c && c.summary && c.summary.margin === 0.5 ? c.summary : null",
    )
    .await;
    assert_eq!(summary["all_equal"], json!(true), "{summary}");
    assert_eq!(summary["difference"].as_f64(), Some(0.0), "{summary}");
    assert_eq!(summary["equivalent"], json!(true), "{summary}");
    assert_eq!(summary["n"], json!(2), "{summary}");
    let text = js(
        &browser,
        "return document.getElementById('summary-text').textContent",
    )
    .await;
    assert!(
        text.as_str()
            .is_some_and(|t| t.contains("over 0.25–1 s: a − b = 0")
                && t.contains("no interval")
                && t.contains("equivalent within ±0.5")),
        "{text}"
    );
    assert!(
        js(&browser, "return location.search")
            .await
            .as_str()
            .is_some_and(|q| q.contains("from=0.25")
                && q.contains("to=1")
                && q.contains("margin=0.5")),
        "the window is kept in the URL"
    );
    assert_eq!(
        js(
            &browser,
            "return document.querySelectorAll('#contrast canvas').length"
        )
        .await,
        json!(1)
    );
    assert_eq!(
        js(
            &browser,
            "return document.querySelectorAll('#cells tbody tr').length"
        )
        .await,
        json!(2)
    );
    // The sweep's warnings (no flow in `ch`; temperature without inertia), one per line.
    assert_eq!(
        js(
            &browser,
            "return document.querySelectorAll('#warnings li').length"
        )
        .await,
        json!(2)
    );
    let shot = browser.screenshot().await.unwrap();
    let path = std::env::var("RAFTSWEEP_SCREENSHOT")
        .map(PathBuf::from)
        .unwrap_or_else(|_| dir.path().join("sweep.png"));
    std::fs::write(&path, &shot).unwrap();
    eprintln!(
        "sweep page screenshot: {} ({} bytes)",
        path.display(),
        shot.len()
    );

    // The figure's choices live in the URL: a link opens the same figure, and a change
    // is written back.
    let cells = &stats.cells;
    browser
        .goto(&format!(
            "{}/sweeps/{}?metric=perimeter_R&axis=linear&band=std&obs=0&a={}&b={}",
            server.address, done.id, cells[1].cell_id, cells[0].cell_id
        ))
        .await
        .unwrap();
    until(
        &browser,
        "the linked figure",
        Duration::from_secs(30),
        "return window.raftsweep.figure && window.raftsweep.figure.metric === 'perimeter_R'",
    )
    .await;
    let chosen = js(
        &browser,
        "return ['metric', 'axis', 'band', 'contrast-a', 'contrast-b'].map((id) => \
         document.getElementById(id).value).concat([document.getElementById('show-observations').checked])",
    )
    .await;
    assert_eq!(
        chosen,
        json!([
            "perimeter_R",
            "linear",
            "std",
            cells[1].cell_id,
            cells[0].cell_id,
            false
        ])
    );
    js(
        &browser,
        "const m = document.getElementById('metric'); m.value = 'domain_count'; \
         m.dispatchEvent(new Event('change')); return true",
    )
    .await;
    let search = js(&browser, "return location.search").await;
    assert!(
        search
            .as_str()
            .is_some_and(|q| q.contains("metric=domain_count")
                && q.contains("axis=linear")
                && q.contains("obs=0")),
        "{search}"
    );

    // The same sweep again is served from the stored results: a reused run's page names
    // the run that computed it.
    let again = c
        .create_sweep(&small_sweep(2, 2, 2, 1.0, 0.25), None)
        .await
        .unwrap();
    assert_eq!(
        (again.state, again.counts.reused),
        (SweepState::Completed, 4)
    );
    let reused = c.all_runs(again.id, None).await.unwrap();
    let source = reused[0].reused_from.expect("reused_from");
    browser
        .goto(&format!("{}/runs/{}", server.address, reused[0].id))
        .await
        .unwrap();
    let text = until(
        &browser,
        "the reused-from link",
        Duration::from_secs(30),
        "const a = document.getElementById('reused-from'); return a && a.getAttribute('href')",
    )
    .await;
    assert_eq!(text, json!(format!("/runs/{source}")));

    // Cancel from the page: a sweep long enough to be running.
    let long = c
        .create_sweep(&small_sweep(1, 2, 3, 1000.0, 100.0), None)
        .await
        .unwrap();
    browser
        .goto(&format!("{}/sweeps/{}", server.address, long.id))
        .await
        .unwrap();
    click_confirmed(&browser, "action-cancel").await;
    wait_for(
        "the cancelled state",
        Duration::from_secs(30),
        || async {
            let s = c.sweep(long.id).await.ok()?;
            (s.state == SweepState::Cancelled).then_some(())
        },
        || server.logs(),
    )
    .await;
    until(
        &browser,
        "the cancelled badge",
        Duration::from_secs(10),
        "return document.querySelector('h1 .state.cancelled')",
    )
    .await;
    let _ = browser.close().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn a_twenty_cell_ten_seed_thousand_output_sweep_draws_its_figure_on_a_cold_load() {
    let dir = tempfile::tempdir().unwrap();
    let Some((_driver, browser)) = open_browser(&dir.path().join("profile")).await else {
        return;
    };
    let server = spawn_server(dir.path(), ServerOptions::default());
    let c: &Client = &server.client;
    let eta: Vec<f64> = (1..=20).map(|i| 1e-9 * f64::from(i)).collect();
    let sweep = c
        .create_sweep(
            &json!({
                "name": "figure load",
                "composition": "1:1:15",
                "eta_lo_pa_s_m": eta,
                "seeds": {"count": 10, "start": 1},
                "solver": {"model": "ch", "level": 2, "t_final_s": 999, "output_every_s": 1}
            }),
            None,
        )
        .await
        .unwrap();
    let rows = raftsweep_e2e::loadgen::csv::fill_with_synthetic_samples(c, 1000, 1000, 2)
        .await
        .unwrap();
    assert_eq!(rows, 200 * 1000);
    browser
        .goto(&format!("{}/sweeps/{}", server.address, sweep.id))
        .await
        .unwrap();
    until(
        &browser,
        "the figure",
        Duration::from_secs(120),
        "return document.body.dataset.figure",
    )
    .await;
    let fig = js(&browser, "return window.raftsweep.figure").await;
    assert_eq!(fig["cells"].as_array().map(Vec::len), Some(20));
    assert_eq!(fig["x"].as_array().map(Vec::len), Some(1000));
    let ms = fig["drawnAtMs"].as_f64().unwrap();
    let timing = js(
        &browser,
        "const n = performance.getEntriesByType('navigation')[0]; \
         const s = performance.getEntriesByType('resource').find(r => r.name.includes('/stats?')); \
         return {dom: n.domContentLoadedEventEnd, stats: s ? s.duration : null, \
                 bytes: s ? s.transferSize : null}",
    )
    .await;
    eprintln!(
        "figure of 20 cells × 10 seeds × 1,000 outputs: drawn {ms:.0} ms after navigation \
         (page ready {:.0} ms; GET /stats?metric=domain_count {:.0} ms, {} bytes)",
        timing["dom"].as_f64().unwrap_or(f64::NAN),
        timing["stats"].as_f64().unwrap_or(f64::NAN),
        timing["bytes"]
    );
    let _ = browser.close().await;
}

/// Polls until the page shows a JavaScript prompt or alert; its text.
async fn wait_for_prompt(b: &Browser, what: &str) -> String {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Ok(text) = b.get_alert_text().await {
            return text;
        }
        assert!(Instant::now() < deadline, "no prompt for {what}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn on_a_server_with_tokens_the_dashboard_asks_once_and_its_csv_links_download() {
    let dir = tempfile::tempdir().unwrap();
    let Some((_driver, browser)) = open_browser(&dir.path().join("profile")).await else {
        return;
    };
    let db = dir.path().join("raftsweep.db");
    let submit = create_token(&db, "submit", "alice");
    let read = create_token(&db, "read", "viewer");
    let server = spawn_server(
        dir.path(),
        ServerOptions {
            local_workers: 2,
            ..Default::default()
        },
    );
    let c = Client::with_token(&server.address, Some(&submit)).unwrap();
    let sweep = c
        .create_sweep(&small_sweep(1, 1, 2, 0.5, 0.25), None)
        .await
        .unwrap();
    wait_for_completion("the sweep", &c, sweep.id, Duration::from_secs(300), || {
        server.logs()
    })
    .await;
    let expected = c
        .download_text(sweep.id, raftsweep_api::client::Download::Results)
        .await
        .unwrap();

    // The page's first calls are refused: it asks for the token once, for all of them.
    let page = format!("{}/sweeps/{}", server.address, sweep.id);
    browser.goto(&page).await.unwrap();
    let asked = wait_for_prompt(&browser, "the token").await;
    assert!(asked.contains("needs a token"), "{asked}");
    browser.send_alert_text(&read).await.unwrap();
    browser.accept_alert().await.unwrap();
    until(
        &browser,
        "the figure",
        Duration::from_secs(30),
        "return document.body.dataset.figure",
    )
    .await;

    // A CSV link fetches the file with the token and saves it: the bytes are recorded
    // where the page hands them to the browser, and the click on the saved copy must
    // reach the browser (a listener added after the page's sees whether it was
    // prevented).
    js(
        &browser,
        "window.saved = []; window.blobClicks = []; const make = URL.createObjectURL.bind(URL); \
         URL.createObjectURL = (b) => { b.text().then((t) => window.saved.push(t)); \
         return make(b); }; \
         document.addEventListener('click', (e) => { const a = e.target.closest('a'); \
         if (a && a.href.startsWith('blob:')) window.blobClicks.push(e.defaultPrevented); }); \
         return true",
    )
    .await;
    browser
        .find(Locator::LinkText("results.csv"))
        .await
        .expect("the results.csv link")
        .click()
        .await
        .unwrap();
    let saved = until(
        &browser,
        "results.csv saved",
        Duration::from_secs(30),
        "return window.saved.length > 0 && window.saved[0]",
    )
    .await;
    assert_eq!(saved.as_str(), Some(expected.as_str()));
    let clicks = js(&browser, "return window.blobClicks").await;
    assert_eq!(
        clicks,
        json!([false]),
        "the saved copy's click reached the browser"
    );
    assert!(
        browser.get_alert_text().await.is_err(),
        "no second prompt and no error"
    );

    // Without a token, a dismissed prompt leaves a message that says what to do.
    js(&browser, "sessionStorage.clear(); return true").await;
    browser.goto(&page).await.unwrap();
    wait_for_prompt(&browser, "the token again").await;
    browser.dismiss_alert().await.unwrap();
    let message = until(
        &browser,
        "the message",
        Duration::from_secs(30),
        "const e = document.getElementById('page-error'); return e && e.innerText",
    )
    .await;
    assert!(
        message
            .as_str()
            .is_some_and(|m| m.contains("needs a token") && m.contains("reload the page")),
        "{message}"
    );
    let _ = browser.close().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn the_dashboard_shows_the_outcome_against_a_parameter_fetched_with_the_token() {
    let dir = tempfile::tempdir().unwrap();
    let Some((_driver, browser)) = open_browser(&dir.path().join("profile")).await else {
        return;
    };
    let db = dir.path().join("raftsweep.db");
    let submit = create_token(&db, "submit", "alice");
    let read = create_token(&db, "read", "viewer");
    let server = spawn_server(
        dir.path(),
        ServerOptions {
            local_workers: 2,
            ..Default::default()
        },
    );
    let c = Client::with_token(&server.address, Some(&submit)).unwrap();
    // 2 cells (η_lo) × 1 seed on level 2, t = 0 … 0.5 s.
    let sweep = c
        .create_sweep(&small_sweep(2, 1, 2, 0.5, 0.25), None)
        .await
        .unwrap();
    wait_for_completion("the sweep", &c, sweep.id, Duration::from_secs(300), || {
        server.logs()
    })
    .await;
    browser
        .goto(&format!("{}/sweeps/{}", server.address, sweep.id))
        .await
        .unwrap();
    wait_for_prompt(&browser, "the token").await;
    browser.send_alert_text(&read).await.unwrap();
    browser.accept_alert().await.unwrap();

    // The server's slice, fetched with the token and shown from a blob: URL (which the
    // page's Content-Security-Policy must allow for the image to load).
    let slice = until(
        &browser,
        "the slice",
        Duration::from_secs(30),
        "const s = window.raftsweep.slice; const i = document.getElementById('slice-img'); \
         return s && i.complete && i.naturalWidth > 0 && s",
    )
    .await;
    assert_eq!(
        (&slice["param"], &slice["y"], &slice["points"], &slice["at"]),
        (&json!("eta_lo"), &json!("metric"), &json!(2), &json!("0.5")),
        "{slice}"
    );
    let shown = js(
        &browser,
        "const i = document.getElementById('slice-img'); \
         return [i.src.startsWith('blob:'), i.naturalWidth, i.naturalHeight, \
                 document.getElementById('slice').hidden, \
                 [...document.getElementById('slice-param').options].map((o) => o.value), \
                 document.getElementById('slice-svg').getAttribute('href')]",
    )
    .await;
    assert_eq!(
        shown.as_array().map(|a| &a[..5]),
        Some(
            &[
                json!(true),
                json!(720),
                json!(440),
                json!(false),
                json!(["eta_lo"])
            ][..]
        ),
        "{shown}"
    );
    assert!(
        shown[5]
            .as_str()
            .is_some_and(|h| h.contains("slice.svg?param=eta_lo&metric=domain_count")),
        "{shown}"
    );

    // The fraction inside: none without observations (the server's reason shown), then
    // one point per cell for an observation tied to no cell.
    let choose_inside = "const s = document.getElementById('slice-y'); s.value = 'inside'; \
         s.dispatchEvent(new Event('change')); return Number(document.body.dataset.slice)";
    let before = js(&browser, choose_inside).await.as_u64().unwrap();
    let none = until(
        &browser,
        "the empty fraction inside",
        Duration::from_secs(30),
        &format!("return Number(document.body.dataset.slice) > {before} && window.raftsweep.slice"),
    )
    .await;
    assert_eq!(
        (&none["y"], &none["points"]),
        (&json!("inside"), &json!(0)),
        "{none}"
    );
    assert!(
        none["error"]
            .as_str()
            .is_some_and(|e| e.contains("no observations")),
        "{none}"
    );
    let note = js(
        &browser,
        "return document.getElementById('slice-note').textContent",
    )
    .await;
    assert!(
        note.as_str().is_some_and(|n| n.contains("no observations")),
        "{note}"
    );
    c.post_observations(
        sweep.id,
        "t_s,metric,value\n0.25,domain_count,3\n".into(),
        true,
        false,
    )
    .await
    .unwrap();
    let before = js(&browser, choose_inside).await.as_u64().unwrap();
    let inside = until(
        &browser,
        "the fraction inside",
        Duration::from_secs(30),
        &format!(
            "const i = document.getElementById('slice-img'); \
             return Number(document.body.dataset.slice) > {before} && !i.hidden && i.complete \
             && window.raftsweep.slice"
        ),
    )
    .await;
    assert_eq!(inside["points"], json!(2), "{inside}");
    assert!(browser.get_alert_text().await.is_err(), "no second prompt");
    // The slice's choices are in the URL: a reload shows the same slice.
    let search = js(&browser, "return location.search").await;
    assert!(
        search
            .as_str()
            .is_some_and(|q| q.contains("slice=eta_lo") && q.contains("slice_y=inside")),
        "{search}"
    );
    browser.refresh().await.unwrap();
    let reloaded = until(
        &browser,
        "the slice after a reload",
        Duration::from_secs(30),
        "const s = window.raftsweep && window.raftsweep.slice; return s && s.y === 'inside' && s",
    )
    .await;
    assert_eq!(reloaded["points"], json!(2), "{reloaded}");
    let _ = browser.close().await;
}
