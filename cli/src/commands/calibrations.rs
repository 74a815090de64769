//! Calibrations: `calibrate FILE [--watch]`, `calibration ID` (the points table, the
//! best point and the confidence region, or an action with `--pause`, `--resume`,
//! `--cancel`, `--budget N`, `--core-hours H`) and `calibrations`.

use super::{Ctx, emit};
use crate::error::CliError;
use crate::format::{self, Align, Table};
use raftsweep_api::calibration::{
    Budget, CalibrationList, CalibrationState, CalibrationView, FreeName, FreeParam, Scale,
    SpeedScore,
};
use std::io::Write;
use std::path::Path;

/// What `calibration ID` does besides showing the calibration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CalibrationAction {
    Pause,
    Resume,
    Cancel,
    /// New totals; a limit not given keeps its current value.
    Budget {
        points: Option<u32>,
        core_hours: Option<f64>,
    },
}

/// `calibrate FILE [--watch]`: POST the file as written.
///
/// Sent once: the calibrations endpoint takes no idempotency key, so retrying a lost
/// reply could start a second calibration.
pub async fn calibrate(
    ctx: &Ctx,
    file: &Path,
    watch: bool,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let shown = file.display();
    let text =
        std::fs::read_to_string(file).map_err(|e| CliError::usage(format!("{shown}: {e}")))?;
    let spec: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| CliError::usage(format!("{shown}: invalid JSON: {e}")))?;
    let view = ctx
        .client
        .create_calibration(&spec)
        .await
        .map_err(|e| ctx.err(&e))?;
    emit(out, &created_text(&view, &ctx.server_flag, watch))?;
    if watch {
        let done = watch_calibration(ctx, view.id, out).await?;
        emit(out, &calibration_text(&done))?;
    }
    Ok(())
}

/// `calibration ID [--json] [--watch]`.
pub async fn show_calibration(
    ctx: &Ctx,
    id: i64,
    json: bool,
    watch: bool,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let view = if watch {
        watch_calibration(ctx, id, out).await?
    } else {
        ctx.client.calibration(id).await.map_err(|e| ctx.err(&e))?
    };
    if json {
        return emit(out, &json_text(&view)?);
    }
    emit(out, &calibration_text(&view))
}

/// `calibration ID --pause|--resume|--cancel|--budget N [--core-hours H]`: prints the
/// new state (or the view with `--json`).
pub async fn calibration_action(
    ctx: &Ctx,
    id: i64,
    action: CalibrationAction,
    json: bool,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let view = match action {
        CalibrationAction::Pause => ctx.client.calibration_action(id, "pause").await,
        CalibrationAction::Resume => ctx.client.calibration_action(id, "resume").await,
        CalibrationAction::Cancel => ctx.client.calibration_action(id, "cancel").await,
        CalibrationAction::Budget { points, core_hours } => {
            // The server replaces the whole budget: fill in the limit not given, so
            // `--budget 40` does not silently drop a core-hour limit.
            let now = ctx.client.calibration(id).await.map_err(|e| ctx.err(&e))?;
            let budget = Budget {
                points: points.or(now.calibration.budget.points),
                core_hours: core_hours.or(now.calibration.budget.core_hours),
            };
            ctx.client.calibration_budget(id, &budget).await
        }
    }
    .map_err(|e| ctx.err(&e))?;
    if json {
        return emit(out, &json_text(&view)?);
    }
    emit(out, &action_text(&view, action))
}

/// `calibrations`: newest first, one line each.
pub async fn list_calibrations(ctx: &Ctx, out: &mut dyn Write) -> Result<(), CliError> {
    let list = ctx.client.calibrations().await.map_err(|e| ctx.err(&e))?;
    if list.calibrations.is_empty() {
        return emit(out, "no calibrations\n");
    }
    emit(out, &calibrations_table(&list).render())
}

fn json_text(view: &CalibrationView) -> Result<String, CliError> {
    serde_json::to_string_pretty(view)
        .map(|s| s + "\n")
        .map_err(|e| CliError::failure(format!("writing JSON: {e}")))
}

/// Polls every 2 s with a bar over the points scored (evaluated or failed) of the
/// budget's points until the calibration is completed or cancelled. Without a points
/// budget the bar's length is the points issued so far. While the server is
/// unreachable the bar says so and polling goes on.
async fn watch_calibration(
    ctx: &Ctx,
    id: i64,
    out: &mut dyn Write,
) -> Result<CalibrationView, CliError> {
    super::watch(
        ctx,
        out,
        "{spinner} [{elapsed_precise}] {wide_bar} {msg}",
        || ctx.client.calibration(id),
        |view: &CalibrationView, bar| {
            let (done, total) = scored_of(view);
            bar.set_length(u64::from(total.max(1)));
            bar.set_position(u64::from(done.min(total)));
            let ended = matches!(
                view.state,
                CalibrationState::Completed | CalibrationState::Cancelled
            );
            (calibration_watch_line(view), ended)
        },
    )
    .await
}

/// Points scored (evaluated or failed) and the points the budget allows (the points
/// issued when only core-hours bound it).
fn scored_of(view: &CalibrationView) -> (u32, u32) {
    let p = &view.progress;
    let done = p.evaluated + p.failed;
    let total = view
        .calibration
        .budget
        .points
        .unwrap_or(p.issued)
        .max(p.issued);
    (done, total)
}

/// One line of `--watch`: `running: 3/8 points evaluated · 2 pending · best J 0.1234 ± 0.01`.
pub fn calibration_watch_line(view: &CalibrationView) -> String {
    let (done, total) = scored_of(view);
    let p = &view.progress;
    let mut line = format!("{}: {done}/{total} points evaluated", view.state.as_str());
    if p.failed > 0 {
        line += &format!(" ({} failed)", p.failed);
    }
    line += &format!(" · {} pending", p.pending);
    if let Some(b) = best_point(view)
        && let Some(j) = b.objective
    {
        line += &format!(" · best J {}", j_text(j, b.std_error));
    }
    line
}

/// What `calibrate` prints once the calibration is created.
pub fn created_text(view: &CalibrationView, server_flag: &str, watching: bool) -> String {
    let c = &view.calibration;
    let mut text = format!("calibration {} created: {}\n", view.id, view.name);
    text += &varies_text(&c.free);
    text += &compositions_text(c);
    text += &format!(
        "seeds:     {} per point ({})\n",
        c.seeds_per_point,
        seed_range(c.first_seed, c.seeds_per_point)
    );
    text += &format!(
        "budget:    {}, {} at a time\n",
        budget_text(&c.budget),
        c.batch
    );
    if !c.start.is_empty() {
        text += &format!(
            "start:     {} given point{} first\n",
            c.start.len(),
            if c.start.len() == 1 { "" } else { "s" }
        );
    }
    text += &target_text(view);
    if view.points.is_empty() {
        text += "queued:    no points yet";
        if let Some(n) = &view.note {
            text += &format!(" ({n})");
        }
        text += "\n";
    } else {
        let queued: Vec<String> = view
            .points
            .iter()
            .map(|p| format!("point {} → {}", p.index, sweeps_of(p)))
            .collect();
        text += &format!("queued:    {}\n", queued.join(", "));
    }
    if !watching {
        text += &format!(
            "watch it:  raftsweep {server_flag}calibration {} --watch\n",
            view.id
        );
    }
    text
}

/// The whole of `calibration ID`: facts, the points table, the best point, the region,
/// the note and the objective's rule.
pub fn calibration_text(view: &CalibrationView) -> String {
    let c = &view.calibration;
    let p = &view.progress;
    let mut text = format!(
        "calibration {} ({}): {}\n",
        view.id,
        view.name,
        view.state.as_str()
    );
    text += &varies_text(&c.free);
    text += &compositions_text(c);
    text += &format!(
        "points:    {} evaluated, {} failed, {} pending of {} issued; budget {}; {} core-hours issued\n",
        p.evaluated,
        p.failed,
        p.pending,
        p.issued,
        budget_text(&c.budget),
        format::time_s(p.core_hours_issued)
    );
    text += &format!(
        "seeds:     {} per point ({})\n",
        c.seeds_per_point,
        seed_range(c.first_seed, c.seeds_per_point)
    );
    text += &target_text(view);
    if view.points.is_empty() {
        text += "no points yet\n";
    } else {
        text += "\n";
        text += &points_table(view).render();
        if view.region.is_some() {
            text += "* in the confidence region (the seed noise cannot tell it from the best)\n";
        }
        text += "\n";
    }
    if let Some(b) = best_point(view) {
        let values: Vec<String> = c
            .free
            .iter()
            .zip(&b.x)
            .map(|(f, &x)| format!("{} = {}", short_name(f.param), sig4(x)))
            .collect();
        text += &format!(
            "best:      point {} ({}): {}; J = {}\n",
            b.index,
            sweeps_of(b),
            values.join(", "),
            b.objective.map_or("-".into(), |j| j_text(j, b.std_error))
        );
    }
    if let Some(r) = &view.region {
        let members: Vec<String> = r.members.iter().map(u32::to_string).collect();
        text += &format!(
            "region:    {} of {} evaluated points ({})\n",
            r.members.len(),
            p.evaluated,
            members.join(", ")
        );
        for ((f, lo), hi) in c.free.iter().zip(&r.lower).zip(&r.upper) {
            text += &format!(
                "           {} from {} to {}\n",
                param_label(f.param),
                sig4(*lo),
                sig4(*hi)
            );
        }
        text += &format!("           rule: {}\n", r.rule);
    }
    if let Some(n) = &view.note {
        text += &format!("note:      {n}\n");
    }
    text += &format!("objective: {}\n", view.objective);
    text
}

/// The points: index, each free parameter, state, J ± SE, CRPS, speed term, the
/// ordering term (with target orderings), fraction inside, seeds, and `* best` / `*` for
/// the best point and the region's members.
pub fn points_table(view: &CalibrationView) -> Table {
    let free = &view.calibration.free;
    let ordered = !view.calibration.orderings.is_empty();
    let mut columns = vec![("point", Align::Right), ("sweep", Align::Right)];
    columns.extend(free.iter().map(|f| (param_label(f.param), Align::Right)));
    columns.extend([
        ("state", Align::Left),
        ("J ± SE", Align::Right),
        ("CRPS", Align::Right),
        ("speed", Align::Right),
    ]);
    if ordered {
        columns.push(("order", Align::Right));
    }
    columns.extend([
        ("inside", Align::Right),
        ("seeds", Align::Right),
        ("region", Align::Left),
    ]);
    let mut t = Table::new(&columns);
    let opt = |v: Option<f64>| v.map_or("-".to_string(), sig4);
    for p in &view.points {
        let mut row = vec![p.index.to_string(), sweep_numbers(p)];
        row.extend(p.x.iter().map(|&x| sig4(x)));
        row.extend([
            p.state.clone(),
            p.objective.map_or("-".into(), |j| j_text(j, p.std_error)),
            opt(p.crps),
            opt(p.speed_term),
        ]);
        if ordered {
            row.push(opt(p.ordering_term));
        }
        row.extend([
            p.fraction_inside.map_or("-".into(), format::percent),
            p.seeds.map_or("-".into(), |s| s.to_string()),
            if view.best == Some(p.index) {
                "* best".into()
            } else if p.in_region {
                "*".into()
            } else {
                String::new()
            },
        ]);
        t.row(row);
    }
    t
}

/// The table of `calibrations`.
pub fn calibrations_table(list: &CalibrationList) -> Table {
    let mut t = Table::new(&[
        ("id", Align::Right),
        ("state", Align::Left),
        ("evaluated/issued", Align::Right),
        ("best J", Align::Right),
        ("best x", Align::Left),
        ("free", Align::Left),
        ("name", Align::Left),
    ]);
    for c in &list.calibrations {
        let best_x = c.best_x.as_ref().map_or(String::new(), |x| {
            c.free
                .iter()
                .zip(x)
                .map(|(f, &v)| format!("{}={}", short_name(*f), sig4(v)))
                .collect::<Vec<_>>()
                .join(", ")
        });
        t.row(vec![
            c.id.to_string(),
            c.state.as_str().to_string(),
            format!("{}/{}", c.progress.evaluated, c.progress.issued),
            c.best_objective.map_or("-".into(), sig4),
            best_x,
            c.free
                .iter()
                .map(|f| f.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            c.name.clone(),
        ]);
    }
    t
}

/// The new state after an action, and where the calibration stands.
pub fn action_text(view: &CalibrationView, action: CalibrationAction) -> String {
    let p = &view.progress;
    let standing = format!(
        "{} of {} issued points evaluated, {} pending",
        p.evaluated, p.issued, p.pending
    );
    match action {
        CalibrationAction::Budget { .. } => format!(
            "calibration {}: budget now {}; {} ({standing})\n",
            view.id,
            budget_text(&view.calibration.budget),
            view.state.as_str()
        ),
        _ => format!(
            "calibration {} is now {} ({standing})\n",
            view.id,
            view.state.as_str()
        ),
    }
}

/// The best point, if any is scored.
fn best_point(view: &CalibrationView) -> Option<&raftsweep_api::calibration::CalibrationPoint> {
    let best = view.best?;
    view.points.iter().find(|p| p.index == best)
}

/// `varies:    D (cm²/s) from 1e-6 to 1e-4 (log)`, a line per free parameter.
fn varies_text(free: &[FreeParam]) -> String {
    let mut text = String::new();
    for (i, f) in free.iter().enumerate() {
        text += &format!(
            "{}{} from {} to {} ({})\n",
            if i == 0 { "varies:    " } else { "           " },
            param_label(f.param),
            sig4(f.min),
            sig4(f.max),
            match f.scale {
                Scale::Log => "log",
                Scale::Linear => "linear",
            }
        );
    }
    text
}

/// `on:        1:1:15, 1:2:25 (one sweep each per point)`, or nothing for a calibration
/// on its base's composition.
fn compositions_text(c: &raftsweep_api::calibration::Calibration) -> String {
    let labels: Vec<String> = c.composition_labels().into_iter().flatten().collect();
    match labels.len() {
        0 => String::new(),
        1 => format!("on:        {}\n", labels[0]),
        _ => format!(
            "on:        {} (one sweep each per point)\n",
            labels.join(", ")
        ),
    }
}

/// A point's sweep numbers, comma-separated (one per composition).
fn sweep_numbers(p: &raftsweep_api::calibration::CalibrationPoint) -> String {
    ids_joined(&point_sweeps(p), ",")
}

/// `sweep 12`, or `sweeps 12, 13` for a point on two compositions.
fn sweeps_of(p: &raftsweep_api::calibration::CalibrationPoint) -> String {
    sweeps_named(&point_sweeps(p))
}

/// A point's sweeps (a view from a server before `sweep_ids` names only `sweep_id`).
fn point_sweeps(p: &raftsweep_api::calibration::CalibrationPoint) -> Vec<i64> {
    if p.sweep_ids.is_empty() {
        vec![p.sweep_id]
    } else {
        p.sweep_ids.clone()
    }
}

fn ids_joined(ids: &[i64], separator: &str) -> String {
    let ids: Vec<String> = ids.iter().map(i64::to_string).collect();
    ids.join(separator)
}

/// `sweep 3` or `sweeps 3, 4`.
fn sweeps_named(ids: &[i64]) -> String {
    let s = if ids.len() == 1 { "" } else { "s" };
    format!("sweep{s} {}", ids_joined(ids, ", "))
}

/// `target:    energy_ch, 5 observations (from sweep 3), 2 speeds (weight 1)`.
fn target_text(view: &CalibrationView) -> String {
    let c = &view.calibration;
    let mut text = format!(
        "target:    {}, {} observation{}",
        c.metric,
        c.observations.len(),
        if c.observations.len() == 1 { "" } else { "s" }
    );
    match c.target_sweeps().as_slice() {
        [] => {}
        [s] => text += &format!(" (including sweep {s}'s)"),
        many => text += &format!(" (including those of {})", sweeps_named(many)),
    }
    let labels: Vec<String> = c.composition_labels().into_iter().flatten().collect();
    if labels.len() > 1 {
        let per: Vec<String> = labels
            .iter()
            .map(|l| {
                let n = c
                    .observations
                    .iter()
                    .filter(|o| o.composition.as_ref() == Some(l))
                    .count();
                format!("{l}: {n}")
            })
            .collect();
        text += &format!(" ({})", per.join(", "));
    }
    if !c.speeds.is_empty() {
        text += &format!(
            ", {} speed{} (weight {}{})",
            c.speeds.len(),
            if c.speeds.len() == 1 { "" } else { "s" },
            sig4(c.speed_weight),
            match c.speed_score {
                SpeedScore::SquaredLog => "",
                SpeedScore::CrpsLog => ", scored by the CRPS of ln v",
            }
        );
    }
    for o in &c.orderings {
        text += &format!(
            "\n           ordering: {} below {} over [{}, {}] s (weight {})",
            o.lower,
            o.higher,
            sig4(o.from_s),
            sig4(o.to_s),
            sig4(c.ordering_weight)
        );
    }
    text + "\n"
}

/// `1–5` (the seeds every point runs).
fn seed_range(first: u64, count: u32) -> String {
    let last = first + u64::from(count.max(1)) - 1;
    if last == first {
        format!("seed {first}")
    } else {
        format!("seeds {first}–{last}")
    }
}

/// `40 points`, `12 core-hours`, or `40 points or 12 core-hours, whichever first`.
pub fn budget_text(b: &Budget) -> String {
    let points = b
        .points
        .map(|p| format!("{p} point{}", if p == 1 { "" } else { "s" }));
    let hours = b.core_hours.map(|h| {
        let shown = format::time_s(h);
        let plural = if shown == "1" { "" } else { "s" };
        format!("{shown} core-hour{plural}")
    });
    match (points, hours) {
        (Some(p), Some(h)) => format!("{p} or {h}, whichever first"),
        (Some(one), None) | (None, Some(one)) => one,
        (None, None) => "none".into(),
    }
}

/// `0.1234 ± 0.01` (the SE left out when there is none).
fn j_text(j: f64, se: Option<f64>) -> String {
    match se {
        Some(se) => format!("{} ± {}", sig4(j), sig4(se)),
        None => sig4(j),
    }
}

/// A free parameter as a column title: its symbol and unit, as the sweep tables name
/// them.
pub fn param_label(p: FreeName) -> &'static str {
    match p {
        FreeName::LineTensionScale => "k",
        FreeName::DiffusivityCm2S => "D (cm²/s)",
        FreeName::EtaLoPaSM => "η_lo (Pa·s·m)",
        FreeName::EtaLdPaSM => "η_ld (Pa·s·m)",
        FreeName::LineTensionPn => "σ_γ (pN)",
    }
}

/// A free parameter's symbol alone (`D`, `η_lo`), for `name=value` lists.
fn short_name(p: FreeName) -> &'static str {
    match p {
        FreeName::LineTensionScale => "k",
        FreeName::DiffusivityCm2S => "D",
        FreeName::EtaLoPaSM => "η_lo",
        FreeName::EtaLdPaSM => "η_ld",
        FreeName::LineTensionPn => "σ_γ",
    }
}

/// A number to 4 significant digits, decimal when moderate and scientific when not:
/// `0.01235`, `1.023e-5`, `424`. Non-finite gives `-`.
pub fn sig4(x: f64) -> String {
    if !x.is_finite() {
        return "-".into();
    }
    let rounded: f64 = format!("{x:.3e}").parse().unwrap_or(x);
    format::number(rounded)
}
