//! Sweeps: `submit`, `status` (with `--watch`), `list`, `runs`, and the actions
//! `cancel`, `pause`, `resume`, `retry`.

use super::{Ctx, emit};
use crate::error::CliError;
use crate::format::{self, Align, Table};
use raftsweep_api::ClientError;
use raftsweep_api::params::CellParams;
use raftsweep_api::types::{
    AddSeeds, RunState, RunSummaryView, SweepState, SweepSummary, SweepView,
};
use std::io::Write;
use std::path::Path;
use std::time::Duration;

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
        if e.reused_runs > 0 {
            text += &format!(
                "reused: {} of {} runs served from stored results ({} core-hours not spent again); {} to compute\n",
                e.reused_runs,
                sweep.runs,
                format::time_s(e.reused_core_hours),
                sweep.runs.saturating_sub(e.reused_runs),
            );
        }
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
    super::watch(
        ctx,
        out,
        "{spinner} [{elapsed_precise}] {wide_bar} {percent:>3}% {msg}",
        || ctx.client.sweep(id),
        |sweep: &SweepView, bar| {
            let len = sweep.runs.max(1) * SCALE;
            let done = sweep.progress * sweep.runs as f64;
            bar.set_length(len);
            bar.set_position(((done * SCALE as f64).round() as u64).min(len));
            let ended = matches!(sweep.state, SweepState::Completed | SweepState::Cancelled);
            (watch_line(sweep, done), ended)
        },
    )
    .await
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

/// The table of `runs`: each run with the parameters that vary between the runs listed
/// (model, level, k, η_lo, η_ld, σ_γ; the three physical ones when none does), so an
/// nsch-against-ch sweep shows its models from the first listing.
pub fn runs_table(items: &[RunSummaryView]) -> Table {
    let params: Vec<CellParams> = items.iter().map(CellParams::from).collect();
    let shown = raftsweep_api::params::shown(&params);
    let mut columns = vec![("run", Align::Right), ("seed", Align::Right)];
    columns.extend(shown.iter().map(|p| (p.header(), Align::Right)));
    columns.extend([
        ("state", Align::Left),
        ("t_s/t_final", Align::Right),
        ("attempts", Align::Right),
        ("error", Align::Left),
    ]);
    let mut t = Table::new(&columns);
    for (r, c) in items.iter().zip(&params) {
        let mut row = vec![r.id.to_string(), r.seed.to_string()];
        row.extend(shown.iter().map(|p| p.value(c)));
        row.extend([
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
        t.row(row);
    }
    t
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

/// `extend ID --seeds N | --add LIST`: adds seeds to every cell; prints the seeds and
/// runs added and the sweep's state.
pub async fn extend(
    ctx: &Ctx,
    id: i64,
    total: Option<u64>,
    add: Vec<u64>,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let request = AddSeeds {
        total,
        seeds: (total.is_none()).then_some(add),
    };
    let before = ctx.client.sweep(id).await.map_err(|e| ctx.err(&e))?;
    let reply = ctx
        .client
        .add_seeds(id, &request)
        .await
        .map_err(|e| ctx.err(&e))?;
    let (had, has) = (
        before.normalized.seeds.len(),
        reply.sweep.normalized.seeds.len(),
    );
    let text = if reply.runs_changed == 0 {
        format!("sweep {id} already has those seeds ({has}); nothing added\n")
    } else {
        let added = has - had;
        format!(
            "sweep {id}: {added} seed{} added ({had} → {has}), {} runs queued; the sweep is {}\n",
            if added == 1 { "" } else { "s" },
            reply.runs_changed,
            reply.sweep.state.as_str()
        )
    };
    emit(out, &text)
}
