//! The subcommands. Each writes its normal output to `out` (stdout) and returns a
//! [`CliError`] for `main` to print; progress bars draw on stderr.

use crate::error::CliError;
use crate::format::{self, Align, CsvCounter, Table};
use indicatif::{ProgressBar, ProgressStyle};
use raftsweep_api::client::Download;
use raftsweep_api::types::{
    Envelope, RunState, RunSummaryView, SweepState, SweepSummary, SweepView,
};
use raftsweep_api::{Client, ClientError};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;
use tokio::io::AsyncWriteExt;

/// The server URL used when none is given.
pub const DEFAULT_SERVER: &str = "http://127.0.0.1:8080";

/// What every command needs: the client and how to spell the server in hints.
pub struct Ctx {
    pub client: Client,
    /// `--server URL ` when the server is not the default, for the hints we print.
    pub server_flag: String,
}

impl Ctx {
    pub fn new(server: &str, token: Option<&str>) -> Result<Self, CliError> {
        let client =
            Client::with_token(server, token).map_err(|e| CliError::from_client(&e, server))?;
        let server_flag = if server.trim_end_matches('/') == DEFAULT_SERVER {
            String::new()
        } else {
            format!("--server {server} ")
        };
        Ok(Self {
            client,
            server_flag,
        })
    }

    fn err(&self, e: &ClientError) -> CliError {
        CliError::from_client(e, self.client.base())
    }
}

fn emit(out: &mut dyn Write, text: &str) -> Result<(), CliError> {
    out.write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .map_err(|e| CliError::failure(format!("writing output: {e}")))
}

/// `submit FILE`: POST the file as written.
///
/// The idempotency key defaults to a fresh UUID v4 per invocation, and the CLI itself
/// retries the POST with that same key when the reply is lost (a timeout, a dropped
/// connection, a 5xx), so one `submit` never creates two sweeps. A key derived from the
/// file's content would also dedupe deliberate re-submissions of the same file, which
/// a user may want (say, after deleting results); pass `--idempotency-key` to make
/// repeated invocations return the same sweep.
pub async fn submit(
    ctx: &Ctx,
    file: &Path,
    idempotency_key: Option<String>,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let shown = file.display();
    let text =
        std::fs::read_to_string(file).map_err(|e| CliError::usage(format!("{shown}: {e}")))?;
    let spec: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| CliError::usage(format!("{shown}: invalid JSON: {e}")))?;
    let key = idempotency_key.unwrap_or_else(|| uuid::Uuid::new_v4().to_string());
    let mut delay = Duration::from_secs(1);
    const TRIES: u32 = 4;
    let sweep = 'submit: {
        for attempt in 1..=TRIES {
            match ctx.client.create_sweep(&spec, Some(&key)).await {
                Ok(sweep) => break 'submit sweep,
                Err(e) if attempt < TRIES && may_have_arrived(&e) => {
                    tracing::warn!(error = %e, ?delay, "submit: no reply; retrying with the same idempotency key");
                    tokio::time::sleep(delay).await;
                    delay *= 2;
                }
                Err(e) => return Err(ctx.err(&e)),
            }
        }
        return Err(CliError::failure("submit: no reply from the server"));
    };
    let mut text = format!(
        "sweep {} created: {} runs in {} cells\n",
        sweep.id, sweep.runs, sweep.cells
    );
    if let Some(e) = &sweep.normalized.estimate {
        text += &format!(
            "estimated cost: {} core-hours, the longest run about {} on one thread\n",
            format::time_s(e.core_hours),
            format::duration_s(e.max_run_wall_s),
        );
    }
    for w in &sweep.warnings {
        text += &format!("warning: {w}\n");
    }
    let s = &ctx.server_flag;
    text += &format!(
        "watch it:     raftsweep {s}status {id} --watch\n\
         results:      raftsweep {s}download {id} --what results --out results.csv\n",
        id = sweep.id
    );
    emit(out, &text)
}

/// A failure after which the server may still have processed the request: worth
/// retrying with the same idempotency key. A refused connection never arrived.
fn may_have_arrived(e: &ClientError) -> bool {
    match e {
        ClientError::Transport(t) => !t.is_connect() && e.is_transient(),
        _ => e.is_transient(),
    }
}

/// `status ID [--watch]`.
pub async fn status(ctx: &Ctx, id: i64, watch: bool, out: &mut dyn Write) -> Result<(), CliError> {
    let sweep = if watch {
        watch_sweep(ctx, id, out).await?
    } else {
        ctx.client.sweep(id).await.map_err(|e| ctx.err(&e))?
    };
    emit(out, &format::status(&sweep))
}

/// Polls every 2 s with a progress bar until the sweep is completed or cancelled.
/// Position: the server's `progress` (finished runs plus the log-time fraction of running
/// ones, `Progress::fraction`) in runs. While the
/// server is unreachable the bar says so and polling goes on.
async fn watch_sweep(ctx: &Ctx, id: i64, out: &mut dyn Write) -> Result<SweepView, CliError> {
    const SCALE: u64 = 1000;
    let bar = ProgressBar::new(SCALE);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {wide_bar} {percent:>3}% {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.enable_steady_tick(Duration::from_millis(200));
    let mut last_line = String::new();
    loop {
        let polled = ctx.client.sweep(id).await;
        match polled {
            Ok(sweep) => {
                let len = sweep.runs.max(1) * SCALE;
                let done = sweep.progress * sweep.runs as f64;
                bar.set_length(len);
                bar.set_position(((done * SCALE as f64).round() as u64).min(len));
                let line = watch_line(&sweep, done);
                if bar.is_hidden() && line != last_line {
                    emit(out, &format!("{line}\n"))?;
                }
                bar.set_message(line.clone());
                last_line = line;
                if matches!(sweep.state, SweepState::Completed | SweepState::Cancelled) {
                    bar.finish_and_clear();
                    return Ok(sweep);
                }
            }
            Err(e) if e.is_transient() => {
                let why = ctx.err(&e).lines.join("; ");
                bar.set_message(format!("{} (retrying)", why.trim_start_matches("error: ")));
            }
            Err(e) => {
                bar.abandon();
                return Err(ctx.err(&e));
            }
        }
        tokio::time::sleep(Duration::from_secs(2)).await;
    }
}

/// One line of `--watch`: `12.4/40 runs · 12 succeeded, 2 running, 26 queued · eta 3m 20s`.
pub fn watch_line(sweep: &SweepView, done: f64) -> String {
    format!(
        "{}: {:.1}/{} runs · {} · eta {}",
        sweep.state.as_str(),
        done,
        sweep.runs,
        sweep.counts.summary(),
        format::eta(sweep)
    )
}

/// `list`: sweeps newest first, one line each.
pub async fn list(ctx: &Ctx, limit: u32, out: &mut dyn Write) -> Result<(), CliError> {
    let mut items: Vec<SweepSummary> = Vec::new();
    let mut cursor: Option<String> = None;
    while items.len() < limit as usize {
        let want = (limit as usize - items.len()).min(100) as u32;
        let page = ctx
            .client
            .list_sweeps(cursor.as_deref(), want)
            .await
            .map_err(|e| ctx.err(&e))?;
        let empty = page.items.is_empty();
        items.extend(page.items);
        match page.next_cursor {
            Some(c) if !empty => cursor = Some(c),
            _ => break,
        }
    }
    items.truncate(limit as usize);
    if items.is_empty() {
        return emit(out, "no sweeps\n");
    }
    emit(out, &sweeps_table(&items).render())
}

/// The table of `list`.
pub fn sweeps_table(items: &[SweepSummary]) -> Table {
    let mut t = Table::new(&[
        ("id", Align::Right),
        ("state", Align::Left),
        ("runs", Align::Right),
        ("done", Align::Right),
        ("failed", Align::Right),
        ("progress", Align::Right),
        ("created", Align::Left),
        ("name", Align::Left),
    ]);
    for s in items {
        t.row(vec![
            s.id.to_string(),
            s.state.as_str().to_string(),
            s.runs.to_string(),
            s.counts.finished().to_string(),
            s.counts.failed.to_string(),
            format::percent(s.progress),
            s.created_at.clone(),
            s.name.clone(),
        ]);
    }
    t
}

/// `runs ID [--state S]`: every run of the sweep (all pages) as a table.
pub async fn runs(
    ctx: &Ctx,
    id: i64,
    state: Option<RunState>,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let items = ctx
        .client
        .all_runs(id, state)
        .await
        .map_err(|e| ctx.err(&e))?;
    if items.is_empty() {
        let what = state.map_or(String::new(), |s| format!("{} ", s.as_str()));
        return emit(out, &format!("sweep {id} has no {what}runs\n"));
    }
    emit(out, &runs_table(&items).render())
}

/// The table of `runs`.
pub fn runs_table(items: &[RunSummaryView]) -> Table {
    let mut t = Table::new(&[
        ("run", Align::Right),
        ("seed", Align::Right),
        ("η_lo (Pa·s·m)", Align::Right),
        ("η_ld (Pa·s·m)", Align::Right),
        ("σ_γ (pN)", Align::Right),
        ("state", Align::Left),
        ("t_s/t_final", Align::Right),
        ("attempts", Align::Right),
        ("error", Align::Left),
    ]);
    for r in items {
        t.row(vec![
            r.id.to_string(),
            r.seed.to_string(),
            format::number(r.eta_lo_pa_s_m),
            format::number(r.eta_ld_pa_s_m),
            format::number(r.line_tension_pn),
            r.state.as_str().to_string(),
            format!(
                "{}/{}",
                format::time_s(r.progress.t_s),
                format::time_s(r.progress.t_final_s)
            ),
            r.attempts_used.to_string(),
            r.error
                .as_deref()
                .map_or(String::new(), |e| format::truncate(e, 80)),
        ]);
    }
    t
}

/// `download ID --what W --out FILE`: streams the CSV into `FILE.part`, then renames
/// it to FILE, so FILE is never half-written.
pub async fn download(
    ctx: &Ctx,
    id: i64,
    what: Download,
    path: &Path,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let resp = ctx
        .client
        .download(id, what)
        .await
        .map_err(|e| ctx.err(&e))?;
    let part = part_path(path);
    let result = stream_to(resp, &part).await;
    let counter = match result {
        Ok(c) => c,
        Err(e) => {
            let _ = tokio::fs::remove_file(&part).await;
            return Err(e);
        }
    };
    if let Err(e) = tokio::fs::rename(&part, path).await {
        let _ = tokio::fs::remove_file(&part).await;
        return Err(CliError::failure(format!("{}: {e}", path.display())));
    }
    emit(
        out,
        &format!(
            "wrote {} bytes, {} rows to {}\n",
            counter.bytes(),
            counter.rows(),
            path.display()
        ),
    )
}

/// `FILE.part` beside FILE.
pub fn part_path(path: &Path) -> PathBuf {
    let mut name = path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(".part");
    path.with_file_name(name)
}

async fn stream_to(mut resp: reqwest::Response, part: &Path) -> Result<CsvCounter, CliError> {
    let io = |e: std::io::Error| CliError::failure(format!("{}: {e}", part.display()));
    let mut file = tokio::fs::File::create(part).await.map_err(io)?;
    let mut counter = CsvCounter::default();
    loop {
        let chunk = resp.chunk().await.map_err(|e| {
            CliError::failure(format!(
                "download interrupted: {}",
                crate::error::root_cause(&e)
            ))
        })?;
        let Some(chunk) = chunk else { break };
        counter.feed(&chunk);
        file.write_all(&chunk).await.map_err(io)?;
    }
    file.flush().await.map_err(io)?;
    file.sync_all().await.map_err(io)?;
    Ok(counter)
}

/// The sweep actions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    Cancel,
    Pause,
    Resume,
    Retry,
}

impl Action {
    pub fn as_str(self) -> &'static str {
        match self {
            Action::Cancel => "cancel",
            Action::Pause => "pause",
            Action::Resume => "resume",
            Action::Retry => "retry",
        }
    }
}

/// `cancel|pause|resume|retry ID`: prints the new state and the runs changed.
pub async fn action(
    ctx: &Ctx,
    id: i64,
    action: Action,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let reply = ctx
        .client
        .sweep_action(id, action.as_str())
        .await
        .map_err(|e| ctx.err(&e))?;
    let mut text = format!(
        "sweep {id} is now {}; {} runs changed\n",
        reply.sweep.state.as_str(),
        reply.runs_changed
    );
    let running = reply.sweep.counts.running;
    if matches!(action, Action::Cancel | Action::Pause) && running > 0 {
        text += &format!("{running} running runs stop at their next heartbeat\n");
    }
    emit(out, &text)
}

/// `observe ID FILE [--replace]`: posts the file; the server checks every row and
/// stores all or nothing.
pub async fn observe(
    ctx: &Ctx,
    id: i64,
    file: &Path,
    replace: bool,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let shown = file.display();
    let body =
        std::fs::read_to_string(file).map_err(|e| CliError::usage(format!("{shown}: {e}")))?;
    let csv = file.extension().is_none_or(|e| e != "json");
    let r = ctx
        .client
        .post_observations(id, body, csv, replace)
        .await
        .map_err(|e| {
            let mut err = ctx.err(&e);
            for line in &mut err.lines {
                *line = line.replacen("error: ", &format!("error: {shown}: "), 1);
            }
            err
        })?;
    let replaced = if r.deleted > 0 {
        format!(" (replacing {})", r.deleted)
    } else {
        String::new()
    };
    emit(
        out,
        &format!(
            "stored {} observation{} for sweep {id}{replaced}; compare them with: raftsweep {}envelope {id}\n",
            r.stored,
            if r.stored == 1 { "" } else { "s" },
            ctx.server_flag
        ),
    )
}

/// `envelope ID [--metric M] [--cell C]`: one row per observation and cell compared,
/// then the fraction inside, overall and per label.
pub async fn envelope(
    ctx: &Ctx,
    id: i64,
    metric: &str,
    cell: Option<&str>,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let env = ctx
        .client
        .envelope(id, metric, cell)
        .await
        .map_err(|e| ctx.err(&e))?;
    if env.rows.is_empty() {
        return emit(
            out,
            &format!(
                "sweep {id} has no observations of {metric}; upload some with: raftsweep {}observe {id} FILE.csv\n",
                ctx.server_flag
            ),
        );
    }
    emit(out, &envelope_report(&env))
}

/// The table and the summary lines of `envelope`.
pub fn envelope_report(env: &Envelope) -> String {
    let mut t = Table::new(&[
        ("t_s", Align::Right),
        ("observed", Align::Right),
        ("min", Align::Right),
        ("mean", Align::Right),
        ("max", Align::Right),
        ("seeds", Align::Right),
        ("inside", Align::Left),
        ("label", Align::Left),
        ("cell", Align::Left),
    ]);
    let opt = |x: Option<f64>| x.map_or("-".to_string(), format::number);
    for r in &env.rows {
        t.row(vec![
            format::time_s(r.t_s),
            format::number(r.value),
            opt(r.min),
            opt(r.mean),
            opt(r.max),
            r.n_seeds.to_string(),
            match r.inside {
                Some(true) => "yes".into(),
                Some(false) => "no".into(),
                None => "not compared".into(),
            },
            r.label.clone().unwrap_or_default(),
            r.cell_id.clone(),
        ]);
    }
    let share = |f: &raftsweep_api::types::InsideFraction| match f.fraction {
        Some(x) => format!("{} of {} ({})", f.inside, f.compared, format::percent(x)),
        None => "none compared".to_string(),
    };
    let mut text = t.render();
    text.push_str(&format!(
        "{}: {} inside the cross-seed [min, max]\n",
        env.metric,
        share(&env.overall)
    ));
    for l in env.by_label.iter().filter(|l| l.key.is_some()) {
        text.push_str(&format!(
            "  label {}: {}\n",
            l.key.as_deref().unwrap_or_default(),
            share(l)
        ));
    }
    let skipped = env.rows.iter().filter(|r| r.inside.is_none()).count();
    if skipped > 0 {
        text.push_str(&format!(
            "{skipped} outside the computed output times, not compared\n"
        ));
    }
    text.push_str(&format!("interpolation: {}\n", env.interpolation));
    text
}

/// `cells ID`: each cell's parameters, runs and the dimensionless numbers that say
/// whether the flow can matter.
pub async fn cells(ctx: &Ctx, id: i64, out: &mut dyn Write) -> Result<(), CliError> {
    let list = ctx.client.cells(id).await.map_err(|e| ctx.err(&e))?;
    let mut t = Table::new(&[
        ("cell", Align::Left),
        ("model", Align::Left),
        ("level", Align::Right),
        ("k", Align::Right),
        ("η_lo (Pa·s·m)", Align::Right),
        ("η_ld (Pa·s·m)", Align::Right),
        ("σ_γ (pN)", Align::Right),
        ("runs", Align::Right),
        ("Pe", Align::Right),
        ("V (µm/s)", Align::Right),
        ("η_lo/η_ld", Align::Right),
        ("ε/R", Align::Right),
        ("ε/h", Align::Right),
    ]);
    let sig = |x: f64| format::number(sig3(x));
    for c in &list.cells {
        let d = &c.dimensionless;
        t.row(vec![
            c.cell_id.clone(),
            c.model.as_str().to_string(),
            c.level.to_string(),
            sig(c.line_tension_scale),
            format::number(c.eta_lo_pa_s_m),
            format::number(c.eta_ld_pa_s_m),
            format::number(c.line_tension_pn),
            format!("{}/{}", c.runs_succeeded, c.runs),
            sig(d.peclet),
            sig(d.velocity_scale_um_s),
            sig(d.viscosity_ratio),
            sig(d.cahn),
            sig(d.epsilon_over_h),
        ]);
    }
    let mut text = t.render();
    text.push_str(
        "Pe = V·R/D with V = σ_eff/η̄ the line-tension speed scale; runs succeeded/total\n",
    );
    emit(out, &text)
}

/// `x` rounded to three significant digits (for display only).
fn sig3(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let scale = 10f64.powi(2 - x.abs().log10().floor() as i32);
    (x * scale).round() / scale
}

/// What `contrast` compares.
pub struct ContrastRequest<'a> {
    pub metric: &'a str,
    pub a: &'a str,
    pub b: &'a str,
    pub b_sweep: Option<i64>,
}

/// `contrast ID --a CELL --b CELL [--b-sweep ID] [--metric M]`: a − b per output time
/// with its 95 % interval, and whether it excludes zero.
pub async fn contrast(
    ctx: &Ctx,
    id: i64,
    req: &ContrastRequest<'_>,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let c = ctx
        .client
        .contrast(id, req.metric, req.a, req.b, req.b_sweep)
        .await
        .map_err(|e| ctx.err(&e))?;
    emit(out, &contrast_report(&c))
}

/// The text of `contrast`.
pub fn contrast_report(c: &raftsweep_api::types::Contrast) -> String {
    let mut text = format!(
        "{} of a − b\n  a: sweep {} cell {} ({})\n  b: sweep {} cell {} ({})\n{}: {}\n",
        c.metric,
        c.a.sweep_id,
        c.a.cell_id,
        c.a.label,
        c.b.sweep_id,
        c.b.cell_id,
        c.b.label,
        c.method.as_str(),
        c.method_reason
    );
    let mut t = Table::new(&[
        ("t_s", Align::Right),
        ("n_a", Align::Right),
        ("n_b", Align::Right),
        ("mean_a", Align::Right),
        ("mean_b", Align::Right),
        ("a − b", Align::Right),
        ("95 % CI", Align::Left),
        ("", Align::Left),
    ]);
    let mut excluding = 0;
    for p in &c.points {
        let (ci, mark) = match (p.ci_low, p.ci_high) {
            (Some(lo), Some(hi)) => {
                let excl = lo > 0.0 || hi < 0.0;
                excluding += usize::from(excl);
                (
                    format!(
                        "[{}, {}]",
                        format::number(sig3(lo)),
                        format::number(sig3(hi))
                    ),
                    if excl { "≠ 0" } else { "" },
                )
            }
            _ => ("-".to_string(), ""),
        };
        t.row(vec![
            format::time_s(p.t_s),
            p.n_a.to_string(),
            p.n_b.to_string(),
            format::number(sig3(p.mean_a)),
            format::number(sig3(p.mean_b)),
            format::number(sig3(p.difference)),
            ci,
            mark.to_string(),
        ]);
    }
    text.push_str(&t.render());
    text.push_str(&format!(
        "{excluding} of {} output times have a 95 % interval that excludes 0",
        c.points.len()
    ));
    if c.unmatched_times > 0 {
        text.push_str(&format!(
            "; {} output times without a match left out",
            c.unmatched_times
        ));
    }
    text.push('\n');
    text
}

/// What `plot` draws.
pub struct PlotRequest {
    pub metric: String,
    pub std_band: bool,
    pub log_x: bool,
    pub cells: Vec<String>,
    pub observations: bool,
    pub title: Option<String>,
    /// Pixels per SVG pixel when the output is PNG.
    pub png_scale: f64,
}

/// The figure formats `plot` writes, by file extension.
#[derive(Clone, Copy, Debug, PartialEq)]
enum FigureFormat {
    Svg,
    Png,
}

impl FigureFormat {
    fn of(path: &Path) -> Result<Self, CliError> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("svg") => Ok(Self::Svg),
            Some("png") => Ok(Self::Png),
            _ => Err(CliError::usage(format!(
                "--out {}: name the figure *.svg or *.png",
                path.display()
            ))),
        }
    }
}

/// The parameters that differ between cells, as legend labels (`η_lo = 1e-8 Pa·s·m`);
/// all three when one cell is drawn.
pub fn cell_labels(cells: &[&raftsweep_api::types::CellStats]) -> Vec<String> {
    type Param = (
        &'static str,
        &'static str,
        fn(&raftsweep_api::types::CellStats) -> f64,
    );
    let params: [Param; 3] = [
        ("η_lo", "Pa·s·m", |c| c.eta_lo_pa_s_m),
        ("η_ld", "Pa·s·m", |c| c.eta_ld_pa_s_m),
        ("σ_γ", "pN", |c| c.line_tension_pn),
    ];
    let varying: Vec<&Param> = params
        .iter()
        .filter(|(_, _, get)| cells.iter().any(|c| get(c) != get(cells[0])))
        .collect();
    let shown: Vec<&Param> = if varying.is_empty() {
        params.iter().collect()
    } else {
        varying
    };
    cells
        .iter()
        .map(|c| {
            shown
                .iter()
                .map(|(name, unit, get)| format!("{name} = {} {unit}", format::number(get(c))))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .collect()
}

/// `plot ID --out FILE.svg|FILE.png`: the envelope figure from `GET /stats?metric=` (and
/// the observations), drawn by `raftsweep_viz::envelope`.
pub async fn plot(
    ctx: &Ctx,
    id: i64,
    req: &PlotRequest,
    path: &Path,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    use raftsweep_viz::envelope::{CellBand, Figure, Markers};
    let format = FigureFormat::of(path)?;
    if format == FigureFormat::Png && !(0.5..=8.0).contains(&req.png_scale) {
        return Err(CliError::usage(format!(
            "--scale: must lie in [0.5, 8], got {}",
            req.png_scale
        )));
    }
    let stats = ctx
        .client
        .stats_of(id, &[req.metric.as_str()])
        .await
        .map_err(|e| ctx.err(&e))?;
    let chosen: Vec<&raftsweep_api::types::CellStats> = stats
        .cells
        .iter()
        .filter(|c| req.cells.is_empty() || req.cells.contains(&c.cell_id))
        .collect();
    if let Some(missing) = req
        .cells
        .iter()
        .find(|k| !stats.cells.iter().any(|c| &c.cell_id == *k))
    {
        let known: Vec<&str> = stats.cells.iter().map(|c| c.cell_id.as_str()).collect();
        return Err(CliError::usage(format!(
            "--cells: sweep {id} has no cell {missing}; its cells: {}",
            known.join(", ")
        )));
    }
    let labels = cell_labels(&chosen);
    let cells = chosen
        .iter()
        .zip(labels)
        .map(|(c, label)| {
            let mut band = CellBand {
                label,
                t_s: vec![],
                mean: vec![],
                low: vec![],
                high: vec![],
            };
            for p in &c.points {
                let Some(s) = p.metrics.get(&req.metric) else {
                    continue;
                };
                let (lo, hi) = if req.std_band {
                    let sd = s.std.unwrap_or(0.0);
                    (s.mean - sd, s.mean + sd)
                } else {
                    (s.min, s.max)
                };
                band.t_s.push(p.t_s);
                band.mean.push(s.mean);
                band.low.push(lo);
                band.high.push(hi);
            }
            band
        })
        .collect();
    let mut markers: Vec<Markers> = Vec::new();
    let mut inside_line = String::new();
    if req.observations {
        let list = ctx.client.observations(id).await.map_err(|e| ctx.err(&e))?;
        for o in list.observations.iter().filter(|o| o.metric == req.metric) {
            let label = o
                .label
                .as_ref()
                .map_or("observed".to_string(), |l| format!("observed: {l}"));
            match markers.iter_mut().find(|m| m.label == label) {
                Some(m) => m.points.push((o.t_s, o.value)),
                None => markers.push(Markers {
                    label,
                    points: vec![(o.t_s, o.value)],
                }),
            }
        }
        let env = ctx
            .client
            .envelope(id, &req.metric, None)
            .await
            .map_err(|e| ctx.err(&e))?;
        if let Some(f) = env.overall.fraction {
            inside_line = format!(
                "{} of {} observation–cell pairs inside the cross-seed [min, max] ({})\n",
                env.overall.inside,
                env.overall.compared,
                format::percent(f)
            );
        }
    }
    let n_markers: usize = markers.iter().map(|m| m.points.len()).sum();
    let fig = Figure {
        metric: req.metric.clone(),
        band: if req.std_band {
            "mean ± std"
        } else {
            "min–max"
        }
        .into(),
        symlog_t: req.log_x,
        title: req.title.clone(),
        cells,
        markers,
    };
    let bytes = match format {
        FigureFormat::Svg => raftsweep_viz::envelope::svg(&fig).map(String::into_bytes),
        FigureFormat::Png => raftsweep_viz::envelope::png(&fig, req.png_scale),
    }
    .map_err(CliError::failure)?;
    std::fs::write(path, bytes)
        .map_err(|e| CliError::failure(format!("writing {}: {e}", path.display())))?;
    emit(
        out,
        &format!(
            "wrote {} ({} cell{}, {n_markers} observation{})\n{inside_line}",
            path.display(),
            fig.cells.len(),
            if fig.cells.len() == 1 { "" } else { "s" },
            if n_markers == 1 { "" } else { "s" },
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::Json;
    use axum::extract::{Path as UrlPath, Query, State};
    use axum::http::{HeaderMap, StatusCode};
    use axum::response::{IntoResponse, Response};
    use axum::routing::{get, post};
    use raftsweep_api::spec::{Limits, Sweep};
    use raftsweep_api::types::{
        ActionReply, CellStats, Envelope, EnvelopeRow, InsideFraction, Observation,
        ObservationList, ObservationsChanged, Page, Progress, StateCounts, StatsPoint, Summary,
        SweepStats,
    };
    use raftsweep_api::{FieldError, Problem};
    use serde_json::{Value, json};
    use std::sync::{Arc, Mutex};

    #[derive(Default)]
    struct Seen {
        idempotency_keys: Vec<String>,
        sweep_polls: u32,
    }
    type Shared = Arc<Mutex<Seen>>;

    fn spec() -> Value {
        json!({
            "name": "quick",
            "composition": "1:1:15",
            "temperature_c": 25,
            "eta_lo_pa_s_m": {"min": 1e-8, "max": 5e-8, "steps": 2},
            "eta_ld_pa_s_m": [3e-9],
            "line_tension_pn": [1.4],
            "seeds": {"count": 3, "start": 1},
            "solver": {"model": "ch", "level": 3, "t_final_s": 10, "output_every_s": 0.5}
        })
    }

    fn view(state: SweepState, counts: StateCounts) -> SweepView {
        let normalized = Sweep::parse(&spec(), &Limits::default()).unwrap();
        SweepView {
            id: 3,
            name: "quick".into(),
            state,
            created_at: "2026-12-01T10:00:00Z".into(),
            updated_at: "2026-12-01T10:05:00Z".into(),
            created_by: None,
            spec: spec(),
            normalized,
            cells: 2,
            runs: 6,
            counts,
            progress: 0.5,
            eta_s: Some(200.0),
            warnings: vec!["η_lo 1e-8 is below the published range".into()],
        }
    }

    async fn create(
        State(s): State<Shared>,
        headers: HeaderMap,
        Json(body): Json<Value>,
    ) -> Response {
        if let Some(k) = headers.get("idempotency-key").and_then(|v| v.to_str().ok()) {
            s.lock().unwrap().idempotency_keys.push(k.to_string());
        }
        if body.get("eta_lo_pa_s_m").and_then(|v| v.get("min")) == Some(&json!(-1)) {
            let p = Problem {
                kind: "/problems/validation".into(),
                title: "Validation failed".into(),
                status: 422,
                detail: None,
                errors: vec![FieldError::new(
                    "/eta_lo_pa_s_m/min",
                    "must be positive, got -1",
                )],
            };
            return (StatusCode::UNPROCESSABLE_ENTITY, Json(p)).into_response();
        }
        let v = view(
            SweepState::Active,
            StateCounts {
                queued: 6,
                ..Default::default()
            },
        );
        (StatusCode::CREATED, Json(v)).into_response()
    }

    async fn sweep(State(s): State<Shared>, UrlPath(id): UrlPath<i64>) -> Response {
        if id != 3 {
            let p = Problem {
                kind: "/problems/not-found".into(),
                title: "Not Found".into(),
                status: 404,
                detail: Some(format!("no sweep {id}")),
                errors: vec![],
            };
            return (StatusCode::NOT_FOUND, Json(p)).into_response();
        }
        let polls = {
            let mut seen = s.lock().unwrap();
            seen.sweep_polls += 1;
            seen.sweep_polls
        };
        let v = if polls == 1 {
            view(
                SweepState::Active,
                StateCounts {
                    queued: 3,
                    running: 1,
                    succeeded: 2,
                    ..Default::default()
                },
            )
        } else {
            let mut v = view(
                SweepState::Completed,
                StateCounts {
                    succeeded: 5,
                    failed: 1,
                    ..Default::default()
                },
            );
            v.progress = 1.0;
            v.eta_s = None;
            v
        };
        Json(v).into_response()
    }

    fn run_row(id: i64, state: RunState, error: Option<&str>) -> RunSummaryView {
        RunSummaryView {
            id,
            cell_id: "c1".into(),
            seed: id as u64,
            state,
            model: raftsweep_api::Model::Ch,
            level: 3,
            line_tension_scale: 1.0,
            eta_lo_pa_s_m: 1e-8,
            eta_ld_pa_s_m: 3e-9,
            line_tension_pn: 1.4,
            progress: Progress {
                t_s: 2.5,
                t_final_s: 10.0,
                steps: 100,
                wall_s: 1.0,
            },
            attempts_used: 1,
            domain_count: Some(12),
            error: error.map(String::from),
        }
    }

    async fn runs_page(
        Query(q): Query<std::collections::HashMap<String, String>>,
    ) -> Json<Page<RunSummaryView>> {
        let all = vec![
            run_row(11, RunState::Running, None),
            run_row(
                12,
                RunState::Failed,
                Some("solver diverged at t = 0.1 s: NaN"),
            ),
        ];
        let wanted = q.get("state").and_then(|s| s.parse::<RunState>().ok());
        Json(Page {
            items: all
                .into_iter()
                .filter(|r| wanted.is_none_or(|w| r.state == w))
                .collect(),
            next_cursor: None,
        })
    }

    async fn list_page() -> Json<Page<SweepSummary>> {
        let v = view(
            SweepState::Active,
            StateCounts {
                succeeded: 2,
                queued: 4,
                ..Default::default()
            },
        );
        Json(Page {
            items: vec![SweepSummary {
                id: v.id,
                name: v.name,
                state: v.state,
                created_at: v.created_at,
                composition: v.normalized.composition.name.clone(),
                model: vec![v.normalized.solver.model],
                level: vec![v.normalized.solver.level],
                runs: v.runs,
                counts: v.counts,
                progress: 0.3333,
                eta_s: v.eta_s,
            }],
            next_cursor: None,
        })
    }

    const CSV: &str = "run_id,seed,error\n11,1,\n12,2,\"diverged\nat t = 0.1\"\n";

    async fn results_csv() -> Response {
        ([("content-type", "text/csv")], CSV).into_response()
    }

    async fn pause() -> Json<ActionReply> {
        let v = view(
            SweepState::Paused,
            StateCounts {
                queued: 3,
                running: 1,
                succeeded: 2,
                ..Default::default()
            },
        );
        Json(ActionReply {
            sweep: v,
            runs_changed: 3,
        })
    }

    /// Two cells (η_lo 1e-8 and 5e-8) of three seeds at t = 0, 1, 10 s.
    async fn stats(Query(q): Query<std::collections::HashMap<String, String>>) -> Response {
        let metric = q.get("metric").cloned().unwrap_or_default();
        let cell = |id: &str, eta_lo: f64, shift: f64| CellStats {
            cell_id: id.into(),
            model: raftsweep_api::Model::Nsch,
            level: 3,
            line_tension_scale: 1.0,
            eta_lo_pa_s_m: eta_lo,
            eta_ld_pa_s_m: 3e-9,
            line_tension_pn: 1.4,
            seeds_total: 3,
            seeds_succeeded: 3,
            points: [0.0, 1.0, 10.0]
                .iter()
                .enumerate()
                .map(|(i, &t)| StatsPoint {
                    output_index: i as u32,
                    t_s: t,
                    n_seeds: 3,
                    metrics: [(
                        metric.clone(),
                        Summary {
                            mean: 40.0 / (1.0 + t) + shift,
                            min: 36.0 / (1.0 + t) + shift,
                            max: 44.0 / (1.0 + t) + shift,
                            std: Some(2.0),
                        },
                    )]
                    .into(),
                })
                .collect(),
        };
        Json(SweepStats {
            sweep_id: 3,
            metrics: vec![metric.clone()],
            cells: vec![cell("c1", 1e-8, 0.0), cell("c2", 5e-8, 1.0)],
        })
        .into_response()
    }

    /// Accepts a CSV body unless a row holds `bad`, which is refused as the server
    /// does (a 422 naming the row and column).
    async fn post_observations(body: String) -> Response {
        if let Some(row) = body.lines().position(|l| l.contains("bad")) {
            let p = Problem {
                kind: "/problems/validation".into(),
                title: "Validation failed".into(),
                status: 422,
                detail: None,
                errors: vec![FieldError::new(
                    format!("/rows/{row}/value"),
                    "must be a number, got \"bad\"",
                )],
            };
            return (StatusCode::UNPROCESSABLE_ENTITY, Json(p)).into_response();
        }
        Json(ObservationsChanged {
            sweep_id: 3,
            stored: body.lines().count() as u64 - 1,
            deleted: 0,
        })
        .into_response()
    }

    fn observation(id: i64, t_s: f64, value: f64, label: &str) -> Observation {
        Observation {
            id,
            t_s,
            metric: "domain_count".into(),
            value,
            cell_id: None,
            label: Some(label.into()),
        }
    }

    async fn observations() -> Json<ObservationList> {
        Json(ObservationList {
            sweep_id: 3,
            observations: vec![
                observation(1, 1.0, 21.0, "vesicle 1"),
                observation(2, 10.0, 9.0, "vesicle 1"),
                observation(3, 10.0, 2.0, "vesicle 2"),
            ],
        })
    }

    async fn envelope_reply() -> Json<Envelope> {
        let row = |id: i64, t_s: f64, value: f64, inside: Option<bool>, label: &str| EnvelopeRow {
            observation_id: id,
            t_s,
            value,
            label: Some(label.into()),
            cell_id: "c1".into(),
            n_seeds: 3,
            min: inside.map(|_| 18.0),
            mean: inside.map(|_| 20.0),
            max: inside.map(|_| 22.0),
            inside,
        };
        let frac = |key: Option<&str>, compared: u64, inside: u64| InsideFraction {
            key: key.map(String::from),
            compared,
            inside,
            fraction: (compared > 0).then(|| inside as f64 / compared as f64),
        };
        Json(Envelope {
            sweep_id: 3,
            metric: "domain_count".into(),
            interpolation: "linear in t between neighbouring output times".into(),
            rows: vec![
                row(1, 1.0, 21.0, Some(true), "vesicle 1"),
                row(2, 10.0, 9.0, Some(false), "vesicle 1"),
                row(3, 400.0, 2.0, None, "vesicle 2"),
            ],
            overall: frac(None, 2, 1),
            by_label: vec![frac(Some("vesicle 1"), 2, 1), frac(Some("vesicle 2"), 0, 0)],
            by_cell: vec![frac(Some("c1"), 2, 1)],
        })
    }

    async fn fake() -> (Ctx, Shared) {
        let seen: Shared = Arc::default();
        let app = axum::Router::new()
            .route("/api/v1/sweeps/{id}/stats", get(stats))
            .route(
                "/api/v1/sweeps/{id}/observations",
                post(post_observations).get(observations),
            )
            .route("/api/v1/sweeps/{id}/envelope", get(envelope_reply))
            .route("/api/v1/sweeps", post(create).get(list_page))
            .route("/api/v1/sweeps/{id}", get(sweep))
            .route("/api/v1/sweeps/{id}/runs", get(runs_page))
            .route("/api/v1/sweeps/{id}/results.csv", get(results_csv))
            .route("/api/v1/sweeps/{id}/pause", post(pause))
            .with_state(seen.clone());
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        tokio::spawn(async move { axum::serve(listener, app).await.unwrap() });
        (Ctx::new(&format!("http://{addr}"), None).unwrap(), seen)
    }

    fn write_spec(dir: &tempfile::TempDir, doc: &str) -> PathBuf {
        let p = dir.path().join("sweep.json");
        std::fs::write(&p, doc).unwrap();
        p
    }

    #[tokio::test]
    async fn submit_prints_the_sweep_its_warnings_and_what_to_do_next() {
        let (ctx, seen) = fake().await;
        let dir = tempfile::tempdir().unwrap();
        let file = write_spec(&dir, &spec().to_string());
        let mut out = Vec::new();
        submit(&ctx, &file, None, &mut out).await.unwrap();
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "sweep 3 created: 6 runs in 2 cells");
        assert!(
            lines[1].starts_with("estimated cost: ") && lines[1].contains("core-hours"),
            "{text}"
        );
        assert_eq!(lines[2], "warning: η_lo 1e-8 is below the published range");
        assert!(lines[3].contains("status 3 --watch"), "{text}");
        assert!(
            lines[4].contains("download 3 --what results --out results.csv"),
            "{text}"
        );
        // Not the default server: the hints carry --server.
        assert!(lines[3].contains("--server http://127.0.0.1:"), "{text}");
        let keys = &seen.lock().unwrap().idempotency_keys;
        assert_eq!(keys.len(), 1);
        assert!(uuid::Uuid::parse_str(&keys[0]).is_ok(), "{keys:?}");
    }

    #[tokio::test]
    async fn submit_sends_the_given_idempotency_key() {
        let (ctx, seen) = fake().await;
        let dir = tempfile::tempdir().unwrap();
        let file = write_spec(&dir, &spec().to_string());
        submit(&ctx, &file, Some("my-key".into()), &mut Vec::new())
            .await
            .unwrap();
        assert_eq!(seen.lock().unwrap().idempotency_keys, vec!["my-key"]);
    }

    #[tokio::test]
    async fn a_rejected_spec_prints_one_line_per_field_and_exits_2() {
        let (ctx, _) = fake().await;
        let dir = tempfile::tempdir().unwrap();
        let mut doc = spec();
        doc["eta_lo_pa_s_m"]["min"] = json!(-1);
        let file = write_spec(&dir, &doc.to_string());
        let e = submit(&ctx, &file, None, &mut Vec::new())
            .await
            .unwrap_err();
        assert_eq!(
            e.lines,
            vec!["error: /eta_lo_pa_s_m/min: must be positive, got -1"]
        );
        assert_eq!(e.code, 2);
    }

    #[tokio::test]
    async fn a_file_that_is_not_json_is_named_and_exits_2() {
        let (ctx, _) = fake().await;
        let dir = tempfile::tempdir().unwrap();
        let file = write_spec(&dir, "{\"name\": ");
        let e = submit(&ctx, &file, None, &mut Vec::new())
            .await
            .unwrap_err();
        assert_eq!(e.code, 2);
        assert_eq!(e.lines.len(), 1);
        assert!(
            e.lines[0].starts_with(&format!("error: {}: invalid JSON: ", file.display())),
            "{:?}",
            e.lines
        );
        let missing = dir.path().join("nope.json");
        let e = submit(&ctx, &missing, None, &mut Vec::new())
            .await
            .unwrap_err();
        assert_eq!(e.code, 2);
        assert!(e.lines[0].starts_with(&format!("error: {}: ", missing.display())));
    }

    #[tokio::test]
    async fn status_prints_counts_progress_and_eta() {
        let (ctx, _) = fake().await;
        let mut out = Vec::new();
        status(&ctx, 3, false, &mut out).await.unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(text.starts_with("sweep 3 (quick): active\n"), "{text}");
        assert!(text.contains("runs:     6 in 2 cells\n"), "{text}");
        assert!(
            text.contains("states:   queued 3 · running 1 · retry_wait 0 · succeeded 2 · failed 0 · cancelled 0\n"),
            "{text}"
        );
        assert!(text.contains("progress: 50.0 %\n"), "{text}");
        assert!(text.contains("eta:      3m 20s\n"), "{text}");
    }

    #[tokio::test]
    async fn an_unknown_sweep_is_a_404_and_exits_1() {
        let (ctx, _) = fake().await;
        let e = status(&ctx, 99, false, &mut Vec::new()).await.unwrap_err();
        assert_eq!(e.lines, vec!["error: 404 Not Found: no sweep 99"]);
        assert_eq!(e.code, 1);
    }

    #[tokio::test]
    async fn watch_polls_until_the_sweep_is_completed_then_prints_the_final_status() {
        let (ctx, seen) = fake().await;
        let mut out = Vec::new();
        status(&ctx, 3, true, &mut out).await.unwrap();
        let text = String::from_utf8(out).unwrap();
        assert_eq!(seen.lock().unwrap().sweep_polls, 2);
        // Without a terminal the bar is hidden and each new state is printed as a line;
        // the position is the server's progress (0.5) of the 6 runs.
        assert!(text.contains("active: 3.0/6 runs"), "{text}");
        assert!(text.contains("sweep 3 (quick): completed\n"), "{text}");
        assert!(text.contains("eta:      -\n"), "{text}");
    }

    #[tokio::test]
    async fn runs_prints_a_table_with_parameters_progress_and_errors() {
        let (ctx, _) = fake().await;
        let mut out = Vec::new();
        runs(&ctx, 3, None, &mut out).await.unwrap();
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3, "{text}");
        assert_eq!(
            lines[0],
            "run  seed  η_lo (Pa·s·m)  η_ld (Pa·s·m)  σ_γ (pN)  state    t_s/t_final  attempts  error"
        );
        assert_eq!(
            lines[2],
            " 12    12           1e-8           3e-9       1.4  failed        2.5/10         1  solver diverged at t = 0.1 s: NaN"
        );
    }

    #[tokio::test]
    async fn list_prints_one_line_per_sweep() {
        let (ctx, _) = fake().await;
        let mut out = Vec::new();
        list(&ctx, 50, &mut out).await.unwrap();
        let text = String::from_utf8(out).unwrap();
        assert_eq!(
            text,
            "id  state   runs  done  failed  progress  created               name\n \
             3  active     6     2       0    33.3 %  2026-12-01T10:00:00Z  quick\n"
        );
    }

    #[tokio::test]
    async fn download_streams_into_a_part_file_and_renames_it() {
        let (ctx, _) = fake().await;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("results.csv");
        let mut out = Vec::new();
        download(&ctx, 3, Download::Results, &path, &mut out)
            .await
            .unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), CSV);
        assert!(!part_path(&path).exists());
        let text = String::from_utf8(out).unwrap();
        assert_eq!(
            text,
            format!("wrote {} bytes, 2 rows to {}\n", CSV.len(), path.display())
        );
    }

    #[tokio::test]
    async fn a_failed_download_leaves_no_file_behind() {
        let (ctx, _) = fake().await;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("stats.csv");
        // The fake has no stats route: a 404 before anything is written.
        let e = download(&ctx, 3, Download::Stats, &path, &mut Vec::new())
            .await
            .unwrap_err();
        assert_eq!(e.code, 1);
        assert!(!path.exists() && !part_path(&path).exists());
    }

    #[tokio::test]
    async fn pause_prints_the_new_state_and_runs_changed() {
        let (ctx, _) = fake().await;
        let mut out = Vec::new();
        action(&ctx, 3, Action::Pause, &mut out).await.unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "sweep 3 is now paused; 3 runs changed\n1 running runs stop at their next heartbeat\n"
        );
    }

    #[test]
    fn the_part_file_sits_beside_the_target() {
        assert_eq!(
            part_path(Path::new("out/results.csv")),
            Path::new("out/results.csv.part")
        );
    }

    #[test]
    fn the_default_server_needs_no_flag_in_hints() {
        assert_eq!(Ctx::new(DEFAULT_SERVER, None).unwrap().server_flag, "");
        assert_eq!(
            Ctx::new("http://h:1", None).unwrap().server_flag,
            "--server http://h:1 "
        );
    }

    #[tokio::test]
    async fn observe_reports_what_was_stored_and_names_the_file_in_row_errors() {
        let (ctx, _) = fake().await;
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("counts.csv");
        std::fs::write(
            &good,
            "t_s,metric,value\n1,domain_count,21\n10,domain_count,9\n",
        )
        .unwrap();
        let mut out = Vec::new();
        observe(&ctx, 3, &good, false, &mut out).await.unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(
            text.starts_with("stored 2 observations for sweep 3; compare them with: raftsweep --server http://127.0.0.1:"),
            "{text}"
        );
        assert!(text.ends_with("envelope 3\n"), "{text}");
        let bad = dir.path().join("bad.csv");
        std::fs::write(&bad, "t_s,metric,value\n1,domain_count,bad\n").unwrap();
        let e = observe(&ctx, 3, &bad, false, &mut Vec::new())
            .await
            .unwrap_err();
        assert_eq!(
            e.lines,
            vec![format!(
                "error: {}: /rows/1/value: must be a number, got \"bad\"",
                bad.display()
            )]
        );
        assert_eq!(e.code, 2);
        let e = observe(
            &ctx,
            3,
            &dir.path().join("none.csv"),
            false,
            &mut Vec::new(),
        )
        .await
        .unwrap_err();
        assert_eq!(e.code, 2);
        assert!(e.lines[0].contains("none.csv"), "{:?}", e.lines);
    }

    #[tokio::test]
    async fn envelope_prints_a_row_per_observation_and_the_fraction_inside() {
        let (ctx, _) = fake().await;
        let mut out = Vec::new();
        envelope(&ctx, 3, "domain_count", None, &mut out)
            .await
            .unwrap();
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert!(lines[0].split_whitespace().eq([
            "t_s", "observed", "min", "mean", "max", "seeds", "inside", "label", "cell"
        ]));
        assert!(
            lines[1].contains("yes") && lines[2].contains(" no "),
            "{text}"
        );
        assert!(lines[3].contains("not compared"), "{text}");
        assert!(
            text.contains("domain_count: 1 of 2 (50.0 %) inside the cross-seed [min, max]\n"),
            "{text}"
        );
        assert!(
            text.contains("  label vesicle 1: 1 of 2 (50.0 %)\n"),
            "{text}"
        );
        assert!(
            text.contains("  label vesicle 2: none compared\n"),
            "{text}"
        );
        assert!(
            text.contains("1 outside the computed output times, not compared\n"),
            "{text}"
        );
        assert!(text.ends_with("interpolation: linear in t between neighbouring output times\n"));
    }

    fn plot_request(cells: &[&str]) -> PlotRequest {
        PlotRequest {
            metric: "domain_count".into(),
            std_band: false,
            log_x: true,
            cells: cells.iter().map(|c| c.to_string()).collect(),
            observations: true,
            title: None,
            png_scale: 2.0,
        }
    }

    #[tokio::test]
    async fn plot_writes_a_band_per_cell_with_the_observations_as_svg_and_png() {
        let (ctx, _) = fake().await;
        let dir = tempfile::tempdir().unwrap();
        let svg = dir.path().join("fig.svg");
        let mut out = Vec::new();
        plot(&ctx, 3, &plot_request(&[]), &svg, &mut out)
            .await
            .unwrap();
        let text = String::from_utf8(out).unwrap();
        assert_eq!(
            text,
            format!(
                "wrote {} (2 cells, 3 observations)\n1 of 2 observation–cell pairs inside the cross-seed [min, max] (50.0 %)\n",
                svg.display()
            )
        );
        let doc = std::fs::read_to_string(&svg).unwrap();
        assert_eq!(doc.matches("<polygon").count(), 2, "one band per cell");
        assert!(
            doc.contains("η_lo = 1e-8 Pa·s·m (mean, min–max band)"),
            "{doc}"
        );
        assert!(doc.contains("observed: vesicle 2"));
        // Only the chosen cell.
        plot(&ctx, 3, &plot_request(&["c2"]), &svg, &mut Vec::new())
            .await
            .unwrap();
        let doc = std::fs::read_to_string(&svg).unwrap();
        assert_eq!(doc.matches("<polygon").count(), 1);
        let png = dir.path().join("fig.PNG");
        plot(&ctx, 3, &plot_request(&[]), &png, &mut Vec::new())
            .await
            .unwrap();
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        // IHDR: width and height, big-endian, at bytes 16..24.
        let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
        assert_eq!((be(16), be(20)), (1440, 880));
    }

    #[tokio::test]
    async fn plot_refuses_an_unknown_cell_format_or_scale_before_writing() {
        let (ctx, _) = fake().await;
        let dir = tempfile::tempdir().unwrap();
        let svg = dir.path().join("fig.svg");
        let e = plot(&ctx, 3, &plot_request(&["c9"]), &svg, &mut Vec::new())
            .await
            .unwrap_err();
        assert_eq!(
            e.lines,
            vec!["error: --cells: sweep 3 has no cell c9; its cells: c1, c2"]
        );
        assert_eq!(e.code, 2);
        let pdf = dir.path().join("fig.pdf");
        let e = plot(&ctx, 3, &plot_request(&[]), &pdf, &mut Vec::new())
            .await
            .unwrap_err();
        assert_eq!(e.code, 2);
        assert!(
            e.lines[0].ends_with("name the figure *.svg or *.png"),
            "{:?}",
            e.lines
        );
        let mut huge = plot_request(&[]);
        huge.png_scale = 100.0;
        let e = plot(&ctx, 3, &huge, &dir.path().join("fig.png"), &mut Vec::new())
            .await
            .unwrap_err();
        assert_eq!(
            e.lines,
            vec!["error: --scale: must lie in [0.5, 8], got 100"]
        );
        assert!(std::fs::read_dir(dir.path()).unwrap().next().is_none());
    }

    #[test]
    fn cell_labels_name_the_parameters_that_vary_or_all_for_one_cell() {
        let cell = |eta_lo: f64, sigma: f64| CellStats {
            cell_id: "c".into(),
            model: raftsweep_api::Model::Nsch,
            level: 3,
            line_tension_scale: 1.0,
            eta_lo_pa_s_m: eta_lo,
            eta_ld_pa_s_m: 3e-9,
            line_tension_pn: sigma,
            seeds_total: 1,
            seeds_succeeded: 1,
            points: vec![],
        };
        let (a, b, c) = (cell(1e-8, 1.4), cell(5e-8, 1.4), cell(5e-8, 2.0));
        assert_eq!(
            cell_labels(&[&a, &b]),
            vec!["η_lo = 1e-8 Pa·s·m", "η_lo = 5e-8 Pa·s·m"]
        );
        assert_eq!(cell_labels(&[&a, &c])[1], "η_lo = 5e-8 Pa·s·m, σ_γ = 2 pN");
        assert_eq!(
            cell_labels(&[&a]),
            vec!["η_lo = 1e-8 Pa·s·m, η_ld = 3e-9 Pa·s·m, σ_γ = 1.4 pN"]
        );
    }
}
