//! Comparing results with each other and with measurements: `observe`, `envelope`,
//! `cells`, `stats`, `contrast`.

use super::{Ctx, emit};
use crate::error::CliError;
use crate::format::{self, Align, Table};
use raftsweep_api::params::{self, CellParams};
use raftsweep_api::types::{
    Contrast, ContrastMethod, ContrastSummary, Envelope, Pool, Scores, SummaryWindow,
};
use std::io::Write;
use std::path::Path;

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
    pool: Pool,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let env = ctx
        .client
        .envelope_pooled(id, metric, cell, pool)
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
    let mut text = envelope_report(&env);
    if env.by_cell.len() > 1 {
        let scores = ctx
            .client
            .scores(id, metric, pool)
            .await
            .map_err(|e| ctx.err(&e))?;
        text.push_str(&fit_ranking(&scores));
    }
    emit(out, &text)
}

/// The cells ranked by fit to the observations: the server's ranking by the mean fair
/// CRPS of each cell's seeds (lower is better; ± its jackknife error across seeds),
/// with the fraction inside the band beside it. Rejected: ranking by the fraction
/// inside, which rewards a wide band.
pub fn fit_ranking(scores: &Scores) -> String {
    if scores.cells.len() < 2 {
        return String::new();
    }
    let params: Vec<CellParams> = scores.cells.iter().map(CellParams::from).collect();
    let varying = raftsweep_api::params::varying(&params);
    let mut columns = vec![("rank", Align::Right), ("cell", Align::Left)];
    columns.extend(varying.iter().map(|p| (p.header(), Align::Right)));
    columns.extend([
        ("crps", Align::Right),
        ("± se", Align::Right),
        ("seeds", Align::Right),
        ("inside", Align::Right),
        ("fraction", Align::Right),
    ]);
    let mut t = Table::new(&columns);
    for (c, cp) in scores.cells.iter().zip(&params) {
        let mut row = vec![c.rank.to_string(), c.cell_id.clone()];
        row.extend(varying.iter().map(|p| p.value(cp)));
        row.extend([
            format::number(sig3(c.crps)),
            c.std_error
                .map_or("-".to_string(), |e| format::number(sig3(e))),
            c.seeds.to_string(),
            format!("{} of {}", c.inside, c.compared),
            format::percent(c.fraction_inside),
        ]);
        t.row(row);
    }
    format!(
        "\ncells ranked by fit to the observations of {} (mean fair CRPS of the seeds, lower is better; ± its error across seeds):\n{}",
        scores.metric,
        t.render()
    )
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
    // The potential's root only when some cell's well is not the symmetric one.
    let biased = list
        .cells
        .iter()
        .any(|c| c.potential_root != raftsweep_api::SYMMETRIC_POTENTIAL_ROOT);
    let mut columns = vec![
        ("cell", Align::Left),
        ("model", Align::Left),
        ("level", Align::Right),
        ("k", Align::Right),
    ];
    if biased {
        columns.push(("a", Align::Right));
    }
    columns.extend([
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
    let mut t = Table::new(&columns);
    let sig = |x: f64| format::number(sig3(x));
    for c in &list.cells {
        let d = &c.dimensionless;
        let mut row = vec![
            c.cell_id.clone(),
            c.model.as_str().to_string(),
            c.level.to_string(),
            sig(c.line_tension_scale),
        ];
        if biased {
            row.push(format::number(c.potential_root));
        }
        row.extend([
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
        t.row(row);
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
    pub pool: Pool,
    /// `--window FROM:TO [--margin D]`: the summary contrast instead of the table.
    pub window: Option<SummaryWindow>,
}

/// `--window FROM:TO`: two times in s, the second after the first.
pub fn parse_window(text: &str) -> Result<(f64, f64), String> {
    let bad = || format!("expected FROM:TO in seconds, e.g. 40:135, got {text:?}");
    let (from, to) = text.split_once(':').ok_or_else(bad)?;
    let number = |t: &str| t.trim().parse::<f64>().ok().filter(|x| x.is_finite());
    let (Some(from), Some(to)) = (number(from), number(to)) else {
        return Err(bad());
    };
    if !(to > from) {
        return Err(format!("the end {to} must be after the start {from}"));
    }
    Ok((from, to))
}

/// `contrast ID --a CELL --b CELL [--b-sweep ID] [--metric M]`: a − b per output time
/// with its 95 % interval, and whether it excludes zero; with `--window FROM:TO
/// [--margin D]` the summary contrast of the seeds' time averages over the window
/// instead.
pub async fn contrast(
    ctx: &Ctx,
    id: i64,
    req: &ContrastRequest<'_>,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let a = cell_id(ctx, id, "--a", req.a).await?;
    let b = cell_id(ctx, req.b_sweep.unwrap_or(id), "--b", req.b).await?;
    if let Some(window) = req.window {
        let c = ctx
            .client
            .contrast_summary(id, req.metric, &a, &b, req.b_sweep, req.pool, window)
            .await
            .map_err(|e| ctx.err(&e))?;
        return emit(out, &summary_report(&c));
    }
    let c = ctx
        .client
        .contrast_pooled(id, req.metric, &a, &b, req.b_sweep, req.pool)
        .await
        .map_err(|e| ctx.err(&e))?;
    emit(out, &contrast_report(&c))
}

/// The cell id that `selector` names in sweep `id` (an id as it is; else what varies,
/// resolved against the sweep's cells).
async fn cell_id(ctx: &Ctx, id: i64, flag: &str, selector: &str) -> Result<String, CliError> {
    let looks_like_id = selector.len() == 16 && selector.bytes().all(|b| b.is_ascii_hexdigit());
    if looks_like_id {
        return Ok(selector.to_string());
    }
    let cells = ctx.client.cells(id).await.map_err(|e| ctx.err(&e))?;
    crate::selector::resolve(&cells.cells, selector)
        .map_err(|why| CliError::usage(format!("{flag}: {why}")))
}

/// `stats ID [--metric M] [--at T]`: per cell, the parameters that vary and the
/// statistics across seeds at the last output time (at or before T).
pub async fn stats(
    ctx: &Ctx,
    id: i64,
    metric: &str,
    at: Option<f64>,
    pool: Pool,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let stats = ctx
        .client
        .stats_pooled(id, &[metric], pool)
        .await
        .map_err(|e| ctx.err(&e))?;
    emit(out, &stats_report(&stats, metric, at))
}

/// The text of `stats`.
pub fn stats_report(
    stats: &raftsweep_api::types::SweepStats,
    metric: &str,
    at: Option<f64>,
) -> String {
    let cells = &stats.cells;
    let params: Vec<CellParams> = cells.iter().map(CellParams::from).collect();
    let varying = raftsweep_api::params::varying(&params);
    let mut columns = vec![("cell", Align::Left)];
    columns.extend(varying.iter().map(|p| (p.header(), Align::Right)));
    columns.extend([
        ("t_s", Align::Right),
        ("n_seeds", Align::Right),
        ("mean", Align::Right),
        ("std", Align::Right),
        ("min", Align::Right),
        ("max", Align::Right),
    ]);
    let mut t = Table::new(&columns);
    for (c, cp) in cells.iter().zip(&params) {
        let point = c
            .points
            .iter()
            .rfind(|p| at.is_none_or(|t| p.t_s <= t) && p.metrics.contains_key(metric));
        let mut row = vec![c.cell_id.clone()];
        row.extend(varying.iter().map(|p| p.value(cp)));
        match point.and_then(|p| p.metrics.get(metric).map(|s| (p, s))) {
            Some((p, s)) => row.extend([
                format::time_s(p.t_s),
                p.n_seeds.to_string(),
                format::number(sig3(s.mean)),
                s.std.map_or("-".to_string(), |x| format::number(sig3(x))),
                format::number(sig3(s.min)),
                format::number(sig3(s.max)),
            ]),
            None => row.extend(["-", "0", "-", "-", "-", "-"].map(String::from)),
        }
        t.row(row);
    }
    let when = match at {
        Some(t) => format!("the last output at or before t = {} s", format::time_s(t)),
        None => "the last output".to_string(),
    };
    let mut text = format!("{metric} across seeds per cell, at {when}\n");
    text.push_str(&t.render());
    if let Some(c) = params.first()
        && !varying.is_empty()
    {
        let fixed: Vec<String> = params::fixed(&params, &varying)
            .into_iter()
            .map(|p| format!("{} {}", p.header(), p.value(c)))
            .collect();
        if !fixed.is_empty() {
            text.push_str(&format!("all cells: {}\n", fixed.join(", ")));
        }
    }
    text
}

/// The first lines of `contrast`: what is compared, and how.
fn contrast_heading(c: &Contrast) -> String {
    format!(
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
    )
}

/// `x` rounded to two significant digits, as text (p-values).
fn p_value(p: f64) -> String {
    if p == 0.0 || !p.is_finite() {
        return format::number(p);
    }
    let scale = 10f64.powi(1 - p.abs().log10().floor() as i32);
    format::number((p * scale).round() / scale)
}

/// The summary block of `contrast --window`: one line with the difference, its
/// interval, the permutation test and the equivalence test, then the rule.
pub fn summary_line(metric: &str, method: ContrastMethod, s: &ContrastSummary) -> String {
    let num = |x: f64| format::number(sig3(x));
    let who = match method {
        ContrastMethod::Paired => format!("paired, n = {}", s.n),
        ContrastMethod::Welch => format!("welch, n_a = {}, n_b = {}", s.n_a, s.n_b),
    };
    let mut line = format!(
        "time-averaged {metric} over [{}, {}] s: ",
        format::time_s(s.from_s),
        format::time_s(s.to_s)
    );
    if s.all_equal {
        line.push_str(&match method {
            ContrastMethod::Paired => format!(
                "all {} seeds differ by exactly {} ({})",
                s.n,
                num(s.difference),
                method.as_str()
            ),
            ContrastMethod::Welch => format!(
                "all {} seeds of a and {} of b differ by exactly {} ({})",
                s.n_a,
                s.n_b,
                num(s.difference),
                method.as_str()
            ),
        });
    } else {
        let ci = match (s.ci_low, s.ci_high) {
            (Some(lo), Some(hi)) => format!(" [{}, {}]", num(lo), num(hi)),
            _ => String::new(),
        };
        let no_ci = if ci.is_empty() { "; no interval" } else { "" };
        line.push_str(&format!("a − b = {}{ci} ({who}{no_ci})", num(s.difference)));
    }
    let kind = match method {
        ContrastMethod::Paired => "sign-flip",
        ContrastMethod::Welch => "two-sample",
    };
    let how = if s.exact {
        format!("exact, {} of {}", s.permutations, s.permutations)
    } else {
        let what = match method {
            ContrastMethod::Paired => "random sign flips",
            ContrastMethod::Welch => "random splits",
        };
        format!("Monte Carlo, {} {what}", s.permutations)
    };
    line.push_str(&format!(
        "; {kind} permutation p = {} ({how})",
        p_value(s.p_permutation)
    ));
    if let Some(delta) = s.margin {
        let verdict = |eq: bool| if eq { "equivalent" } else { "not equivalent" };
        let d = format::number(delta);
        line.push_str(&match (s.p_tost, s.equivalent) {
            (Some(p), Some(eq)) => {
                format!("; TOST at ±{d}: p = {}, {}", p_value(p), verdict(eq))
            }
            (None, Some(eq)) => format!(
                "; TOST at ±{d}: {} (no spread: |a − b| {} {d})",
                verdict(eq),
                if eq { "<" } else { "≥" }
            ),
            _ => format!("; TOST at ±{d}: not tested (fewer than two seeds)"),
        });
    }
    line.push('\n');
    line
}

/// The text of `contrast --window`: what is compared, then the summary block.
pub fn summary_report(c: &Contrast) -> String {
    let mut text = contrast_heading(c);
    match &c.summary {
        Some(s) => {
            text.push_str(&summary_line(&c.metric, c.method, s));
            text.push_str(&format!("  {}\n", s.method));
        }
        None => text.push_str("the server sent no summary (an older server?)\n"),
    }
    text
}

/// The text of `contrast`.
pub fn contrast_report(c: &Contrast) -> String {
    let mut text = contrast_heading(c);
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
