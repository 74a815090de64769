//! Calibrations: creating one, its view, its actions, and the step that scores the
//! points whose sweeps finished and proposes the next ones (run by [`crate::calibrator`]
//! and right after creation).
//!
//! A point is an ordinary sweep of one cell × the calibration's seeds, one per
//! composition when the calibration lists several; its objective is
//! `raftsweep_calibrate::objective` over the cells' per-seed series once every sweep is
//! done, each composition's targets against its own cell. Proposals come from `raftsweep_calibrate::propose` (a seeded Latin hypercube,
//! then Gaussian-process Bayesian optimization with the points in flight held at the
//! best value so far), a function of the stored points and the calibration's seed: a
//! restarted server proposes what the stopped one would have. The point row and its
//! sweeps are inserted in one transaction.

use crate::domain::time::{now_ms, rfc3339};
use crate::error::ApiError;
use crate::queries::create::{Prepared, insert_sweep, prepare};
use crate::queries::stats::fold_cell_seeds;
use crate::queries::{from_json, to_json};
use crate::state::AppState;
use crate::store;
use crate::store::calibrations::{CalibrationRow, Outcome, PointRow};
use raftsweep_api::FieldError;
use raftsweep_api::calibration::{
    Budget, Calibration, CalibrationList, CalibrationPoint, CalibrationProgress, CalibrationSpec,
    CalibrationState, CalibrationSummary, ConfidenceRegion, Scale, SpeedScore, TargetValue,
    check_budget,
};
use raftsweep_api::columns;
use raftsweep_api::types::{Pool, SweepState};
use raftsweep_calibrate::objective::{self, Group, Terms, objective_of_groups};
use raftsweep_calibrate::ordering::Ordering;
use raftsweep_calibrate::propose::{Evaluated, propose};
use raftsweep_calibrate::region::region;
use raftsweep_calibrate::score::SeedValues;
use raftsweep_calibrate::space::{Bound, Space};
use sqlx::Acquire;

/// The objective, in words (the views carry it), with the speeds' score of `score`.
pub fn objective_rule(score: SpeedScore) -> String {
    let speeds = match score {
        SpeedScore::SquaredLog => "the seeds' mean (ln v/v_obs)²",
        SpeedScore::CrpsLog => "the fair CRPS of the seeds' ln v against ln v_obs",
    };
    format!(
        "J = mean fair CRPS of the seeds' values against the observations (each seed's value held from its last output; each observation against its own composition's cell) + speed_weight × mean over target speeds of {speeds} + ordering_weight × mean over target orderings of the discordance of the two compositions' window-averaged seeds (1 − AUC: 0 in order, ½ indistinguishable, 1 reversed); lower is better; its standard error is the jackknife across seeds"
    )
}

/// The calibrate crate's score of a spec's choice.
fn speed_score(score: SpeedScore) -> objective::SpeedScore {
    match score {
        SpeedScore::SquaredLog => objective::SpeedScore::SquaredLog,
        SpeedScore::CrpsLog => objective::SpeedScore::CrpsLog,
    }
}

/// The confidence region's z: members are within z·√(SE_i² + SE_best²) of the best.
pub const REGION_Z: f64 = 2.0;

/// The region's rule, in words.
pub fn region_rule() -> String {
    format!(
        "the evaluated points whose objective is within {REGION_Z}·√(SE² + SE_best²) of the best's: the seed noise cannot tell them from it"
    )
}

/// Checks a calibration specification whole (its fields, the target sweep, and the base
/// as a sweep at the box's corners and centre, one cell each) and stores it running.
pub async fn create(
    state: &AppState,
    spec: CalibrationSpec,
    created_by: Option<&str>,
) -> Result<i64, ApiError> {
    let spec_json = to_json("calibration spec", &spec)?;
    let mut from_sweep = Vec::new();
    let sweeps = spec.target_sweeps();
    let labels = spec.composition_labels();
    let metric = spec.target.metric.as_deref().unwrap_or("domain_count");
    let cell = spec.target.cell_id.as_deref();
    // Bounded before any read: validation refuses more, with the field named.
    for (i, &sweep_id) in sweeps
        .iter()
        .enumerate()
        .take(raftsweep_api::calibration::MAX_TARGET_SWEEPS)
    {
        let at = if spec.target.sweep_id == Some(sweep_id) {
            "/target/sweep_id".to_string()
        } else {
            let j = spec.target.sweep_ids.iter().position(|&s| s == sweep_id);
            format!("/target/sweep_ids/{}", j.unwrap_or(i))
        };
        let mut conn = state.db.reader.acquire().await?;
        let Some(composition) = store::sweeps::composition_name(&mut conn, sweep_id).await? else {
            return Err(ApiError::field(&at, format!("no sweep {sweep_id}")));
        };
        let tag = if labels.is_empty() {
            None
        } else if labels.contains(&composition) {
            Some(composition)
        } else {
            return Err(ApiError::field(
                &at,
                format!(
                    "sweep {sweep_id} is of composition {composition}, not one of the calibration's compositions {}",
                    labels.join(", ")
                ),
            ));
        };
        let before = from_sweep.len();
        from_sweep.extend(
            store::observations::list_observations(&mut conn, sweep_id, Some(metric))
                .await?
                .into_iter()
                .filter(|o| match (cell, o.cell_key.as_deref()) {
                    (Some(want), Some(k)) => want == k,
                    _ => true,
                })
                .map(|o| TargetValue {
                    t_s: o.t_s,
                    value: o.value,
                    composition: tag.clone(),
                }),
        );
        if from_sweep.len() == before && spec.target.observations.is_empty() {
            return Err(ApiError::field(
                &at,
                format!("sweep {sweep_id} has no observations of {metric}"),
            ));
        }
    }
    let cal = spec.validate(from_sweep).map_err(ApiError::Validation)?;
    let limits = state.config.sweep_limits();
    let corners = [
        cal.free.iter().map(|p| p.min).collect::<Vec<_>>(),
        cal.centre(),
        cal.free.iter().map(|p| p.max).collect(),
    ];
    for x in &corners {
        for (p, _) in prepare_point(&cal, 0, x, &limits)? {
            if p.cells.len() != 1 {
                return Err(ApiError::field(
                    "/base",
                    format!(
                        "expands to {} cells; a calibration's point is one cell per composition: give one value for each axis (model, level, viscosities, line tension, scale)",
                        p.cells.len()
                    ),
                ));
            }
        }
    }
    let normalized = to_json("calibration", &cal)?;
    let now = now_ms();
    let mut tx = state.db.writer.begin().await?;
    let id = store::calibrations::insert_calibration(
        &mut tx,
        &cal.name,
        &spec_json,
        &normalized,
        created_by,
        now,
    )
    .await?;
    tx.commit().await?;
    tracing::info!(calibration_id = id, name = %crate::text::for_log(&cal.name), free = cal.free.len(), "calibration created");
    Ok(id)
}

/// Point `index`'s sweeps (one per composition), each checked as `POST /sweeps` checks
/// one, with its document's request hash; errors point into `/base` (a free
/// parameter's bound when it is the one refused, `/compositions/i` when only that
/// composition's sweep is).
fn prepare_point(
    cal: &Calibration,
    index: u32,
    x: &[f64],
    limits: &raftsweep_api::spec::Limits,
) -> Result<Vec<(Prepared, String)>, ApiError> {
    let docs = cal.point_specs(index, x);
    let labels = cal.composition_labels();
    let listed = !cal.compositions.is_empty();
    let mut out = Vec::with_capacity(docs.len());
    for (part, doc) in docs.iter().enumerate() {
        let hash = crate::domain::sweep::request_hash(doc);
        // With several compositions, say which one's sweep was refused.
        let of = match labels.get(part) {
            Some(Some(label)) if docs.len() > 1 => format!(" (composition {label})"),
            _ => String::new(),
        };
        let prepared = prepare(doc, limits).map_err(|e| match e {
            ApiError::Validation(errors) => ApiError::Validation(
                errors
                    .into_iter()
                    .map(|f| {
                        let free = cal.free.iter().position(|p| {
                            let name = p.param.as_str();
                            f.field.starts_with(&format!("/{name}"))
                                || f.field == format!("/solver/{name}")
                        });
                        match free {
                            Some(i) => FieldError::new(
                                format!("/free/{i}"),
                                format!("at {}{of}: {}", x[i], f.reason),
                            ),
                            None if listed && f.field.starts_with("/composition") => {
                                let rest = &f.field["/composition".len()..];
                                FieldError::new(format!("/compositions/{part}{rest}"), f.reason)
                            }
                            None => FieldError::new(
                                format!("/base{}", f.field),
                                format!("{}{of}", f.reason),
                            ),
                        }
                    })
                    .collect(),
            ),
            other => other,
        })?;
        out.push((prepared, hash));
    }
    Ok(out)
}

fn space(cal: &Calibration) -> Space {
    Space {
        bounds: cal
            .free
            .iter()
            .map(|p| Bound {
                min: p.min,
                max: p.max,
                scale: match p.scale {
                    Scale::Log => raftsweep_calibrate::space::Scale::Log,
                    Scale::Linear => raftsweep_calibrate::space::Scale::Linear,
                },
            })
            .collect(),
    }
}

async fn read(
    state: &AppState,
    id: i64,
) -> Result<(CalibrationRow, Calibration, Vec<PointRow>), ApiError> {
    let mut tx = state.db.reader.begin().await?;
    let row = store::calibrations::get_calibration(&mut tx, id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no calibration {id}")))?;
    let points = store::calibrations::list_points(&mut tx, id).await?;
    tx.commit().await?;
    let cal: Calibration = from_json("calibration", &row.normalized_json)?;
    Ok((row, cal, points))
}

fn point_x(p: &PointRow) -> Result<Vec<f64>, ApiError> {
    from_json("point", &p.x_json)
}

fn point_sweeps(p: &PointRow) -> Result<Vec<i64>, ApiError> {
    from_json("point sweeps", &p.sweep_ids_json)
}

/// The scored points by index. A failed point has a NaN objective: it counts as issued
/// for the optimizer (the start's next row) and is never proposed again, but takes no
/// part in the fit or the region.
fn evaluated(points: &[PointRow]) -> Result<Vec<(u32, Evaluated)>, ApiError> {
    let mut out = Vec::new();
    for p in points.iter().filter(|p| p.outcome.is_some()) {
        out.push((
            p.point_index as u32,
            Evaluated {
                x: point_x(p)?,
                objective: p.objective.unwrap_or(f64::NAN),
                std_error: p.std_error,
            },
        ));
    }
    Ok(out)
}

fn progress(points: &[PointRow]) -> CalibrationProgress {
    let count = |f: &dyn Fn(&PointRow) -> bool| points.iter().filter(|p| f(p)).count() as u32;
    CalibrationProgress {
        issued: points.len() as u32,
        evaluated: count(&|p| p.outcome.as_deref() == Some("evaluated")),
        failed: count(&|p| p.outcome.as_deref() == Some("failed")),
        pending: count(&|p| p.outcome.is_none()),
        core_hours_issued: points.iter().map(|p| p.core_hours).sum(),
    }
}

/// `GET /calibrations/{id}`.
pub async fn view(
    state: &AppState,
    id: i64,
) -> Result<raftsweep_api::calibration::CalibrationView, ApiError> {
    let (row, cal, points) = read(state, id).await?;
    let scored = evaluated(&points)?;
    let ev: Vec<Evaluated> = scored.iter().map(|(_, e)| e.clone()).collect();
    let reg = region(&ev, REGION_Z);
    let members: Vec<u32> = reg
        .as_ref()
        .map(|r| r.members.iter().map(|&i| scored[i].0).collect())
        .unwrap_or_default();
    let mut out = Vec::with_capacity(points.len());
    for p in &points {
        let index = p.point_index as u32;
        let state = match p.outcome.as_deref() {
            Some(o) => o.to_string(),
            None if p.cancelled > 0 => "cancelled".into(),
            None => "pending".into(),
        };
        out.push(CalibrationPoint {
            index: index + 1,
            sweep_id: p.sweep_id,
            sweep_ids: point_sweeps(p)?,
            x: point_x(p)?,
            state,
            objective: p.objective,
            std_error: p.std_error,
            crps: p.crps,
            speed_term: p.speed_term,
            ordering_term: p.ordering_term,
            fraction_inside: match (p.inside, p.observations_compared.or(p.compared)) {
                (Some(i), Some(c)) if c > 0 => Some(i as f64 / c as f64),
                _ => None,
            },
            seeds: p.seeds.map(|s| s.max(0) as u64),
            in_region: members.contains(&index),
        });
    }
    Ok(raftsweep_api::calibration::CalibrationView {
        id,
        name: row.name,
        state: row.state,
        created_at: rfc3339(row.created_at_ms),
        updated_at: rfc3339(row.updated_at_ms),
        progress: progress(&points),
        objective: objective_rule(cal.speed_score),
        points: out,
        best: reg.as_ref().map(|r| scored[r.best].0 + 1),
        region: reg.map(|r| ConfidenceRegion {
            rule: region_rule(),
            members: members.iter().map(|i| i + 1).collect(),
            lower: r.lower,
            upper: r.upper,
        }),
        note: row.note,
        calibration: cal,
    })
}

/// `GET /calibrations`: the newest 200.
pub async fn list(state: &AppState) -> Result<CalibrationList, ApiError> {
    let mut tx = state.db.reader.begin().await?;
    let rows = store::calibrations::list_calibrations(&mut tx, 200).await?;
    let mut out = Vec::with_capacity(rows.len());
    for row in rows {
        let points = store::calibrations::list_points(&mut tx, row.id).await?;
        let cal: Calibration = from_json("calibration", &row.normalized_json)?;
        let best = points
            .iter()
            .filter(|p| p.objective.is_some())
            .min_by(|a, b| {
                a.objective
                    .unwrap_or(f64::INFINITY)
                    .total_cmp(&b.objective.unwrap_or(f64::INFINITY))
            });
        out.push(CalibrationSummary {
            id: row.id,
            name: row.name,
            state: row.state,
            created_at: rfc3339(row.created_at_ms),
            free: cal.free.iter().map(|p| p.param).collect(),
            budget: cal.budget.clone(),
            progress: progress(&points),
            best_x: best.map(point_x).transpose()?,
            best_objective: best.and_then(|p| p.objective),
        });
    }
    tx.commit().await?;
    Ok(CalibrationList { calibrations: out })
}

/// What a calibration action does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    Pause,
    Resume,
    Cancel,
}

/// Pause (no new points; the points' sweeps paused), resume, or cancel (the points'
/// unfinished sweeps cancelled). 409 when the state does not allow it.
pub async fn act(state: &AppState, id: i64, action: Action) -> Result<(), ApiError> {
    use CalibrationState as S;
    let now = now_ms();
    let mut tx = state.db.writer.begin().await?;
    let row = store::calibrations::get_calibration(&mut tx, id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no calibration {id}")))?;
    let to = match (action, row.state) {
        (Action::Pause, S::Running) => S::Paused,
        (Action::Resume, S::Paused) => S::Running,
        (Action::Cancel, S::Running | S::Paused) => S::Cancelled,
        (_, from) => {
            return Err(ApiError::Conflict(format!(
                "calibration {id} is {}; cannot {}",
                from.as_str(),
                match action {
                    Action::Pause => "pause",
                    Action::Resume => "resume",
                    Action::Cancel => "cancel",
                }
            )));
        }
    };
    store::calibrations::set_state(&mut tx, id, to, now).await?;
    let mut wake = false;
    for p in store::calibrations::list_points(&mut tx, id).await? {
        if p.outcome.is_some() {
            continue;
        }
        for sweep_id in point_sweeps(&p)? {
            let from = store::sweeps::get_sweep_state(&mut tx, sweep_id).await?;
            match (action, from) {
                (Action::Pause, Some(SweepState::Active)) => {
                    store::sweeps::set_sweep_state(&mut tx, sweep_id, SweepState::Paused, now)
                        .await?;
                }
                (Action::Resume, Some(SweepState::Paused)) => {
                    store::sweeps::set_sweep_state(&mut tx, sweep_id, SweepState::Active, now)
                        .await?;
                    wake = true;
                }
                (Action::Cancel, Some(SweepState::Active | SweepState::Paused)) => {
                    store::sweeps::set_sweep_state(&mut tx, sweep_id, SweepState::Cancelled, now)
                        .await?;
                    store::runs::cancel_pending_runs(&mut tx, sweep_id, now).await?;
                }
                _ => {}
            }
        }
    }
    tx.commit().await?;
    if wake {
        state.wake_claimers();
    }
    tracing::info!(
        calibration_id = id,
        ?action,
        to = to.as_str(),
        "calibration action"
    );
    Ok(())
}

/// `POST /calibrations/{id}/budget`: new totals (not below what was issued); a
/// completed calibration runs again.
pub async fn extend(state: &AppState, id: i64, budget: Budget) -> Result<(), ApiError> {
    let mut e = Vec::new();
    check_budget(&budget, "", &mut e);
    if !e.is_empty() {
        return Err(ApiError::Validation(e));
    }
    let now = now_ms();
    let mut tx = state.db.writer.begin().await?;
    let row = store::calibrations::get_calibration(&mut tx, id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no calibration {id}")))?;
    if row.state == CalibrationState::Cancelled {
        return Err(ApiError::Conflict(format!(
            "calibration {id} is cancelled; its budget cannot grow"
        )));
    }
    let points = store::calibrations::list_points(&mut tx, id).await?;
    let p = progress(&points);
    if let Some(n) = budget.points
        && n < p.issued
    {
        return Err(ApiError::field(
            "/points",
            format!("{n} is below the {} points already issued", p.issued),
        ));
    }
    let mut cal: Calibration = from_json("calibration", &row.normalized_json)?;
    cal.budget = budget;
    store::calibrations::set_normalized_json(&mut tx, id, &to_json("calibration", &cal)?, now)
        .await?;
    if row.state == CalibrationState::Completed {
        store::calibrations::set_state(&mut tx, id, CalibrationState::Running, now).await?;
    }
    tx.commit().await?;
    Ok(())
}

/// Whether the budget allows another point costing `next_core_hours`.
fn budget_allows(cal: &Calibration, p: &CalibrationProgress, next_core_hours: f64) -> bool {
    cal.budget.points.is_none_or(|n| p.issued < n)
        && cal
            .budget
            .core_hours
            .is_none_or(|h| p.core_hours_issued + next_core_hours <= h)
}

/// A point's objective from its sweeps' cells (one per composition), each
/// composition's targets against its own cell's seeds.
async fn score_point(
    state: &AppState,
    cal: &Calibration,
    sweep_ids: &[i64],
) -> Result<Outcome, ApiError> {
    let metric: &'static str = columns::metrics()
        .into_iter()
        .find(|m| *m == cal.metric)
        .ok_or_else(|| {
            ApiError::Internal(anyhow::anyhow!("unknown stored metric {}", cal.metric))
        })?;
    let push = |v: &mut SeedValues, seed, t, x| v.push(seed, t, x);
    // Per part: (metric series, speed series, observations, target speeds).
    let mut parts = Vec::with_capacity(sweep_ids.len());
    let mut seeds = 0;
    for (part, &sweep_id) in sweep_ids.iter().enumerate() {
        let cell_row = {
            let mut conn = state.db.reader.acquire().await?;
            store::cells::list_cells(&mut conn, sweep_id).await?
        };
        let (observations, speeds_target) = cal.target_of(part);
        let Some(cell) = cell_row.first() else {
            // Kept as an empty part, so that the parts stay in the compositions' order
            // the orderings index.
            parts.push((
                SeedValues::default(),
                SeedValues::default(),
                observations,
                speeds_target,
            ));
            continue;
        };
        let values = fold_cell_seeds(state, cell.id, metric, Pool::Sweep, push).await?;
        let speeds = if speeds_target.is_empty() {
            SeedValues::default()
        } else {
            fold_cell_seeds(state, cell.id, "max_speed_um_s", Pool::Sweep, push).await?
        };
        seeds = seeds.max(values.seeds());
        parts.push((values, speeds, observations, speeds_target));
    }
    let groups: Vec<Group> = parts
        .iter()
        .map(|(metric, speeds, observations, target_speeds)| Group {
            metric,
            speeds,
            observations,
            target_speeds,
        })
        .collect();
    let orderings: Vec<Ordering> = cal
        .ordering_parts()
        .into_iter()
        .map(|(lower, higher, from_s, to_s)| Ordering {
            lower,
            higher,
            from_s,
            to_s,
        })
        .collect();
    let terms = Terms {
        speed_weight: cal.speed_weight,
        speed_score: speed_score(cal.speed_score),
        orderings: &orderings,
        ordering_weight: cal.ordering_weight,
    };
    Ok(match objective_of_groups(&groups, &terms) {
        Some(o) => Outcome {
            objective: Some(o.value),
            std_error: o.std_error,
            crps: o.crps,
            speed_term: o.speed_term,
            ordering_term: o.ordering_term,
            compared: Some(o.compared),
            observations_compared: Some(o.observations_compared),
            inside: Some(o.inside),
            seeds: Some(o.seeds),
        },
        None => Outcome {
            seeds: Some(seeds as u64),
            ..Outcome::default()
        },
    })
}

/// One step of a running calibration: score the points whose sweeps are done, propose
/// and queue new points up to the batch and the budget, and complete it when the budget
/// is spent and every point scored. Returns how many points it queued.
pub async fn advance(state: &AppState, id: i64) -> Result<u32, ApiError> {
    let (row, cal, mut points) = read(state, id).await?;
    let mut scored_any = false;
    for p in points
        .iter()
        .filter(|p| p.outcome.is_none() && p.unfinished == 0)
    {
        let outcome = score_point(state, &cal, &point_sweeps(p)?).await?;
        let mut conn = state.db.writer.acquire().await?;
        store::calibrations::set_outcome(&mut conn, id, p.point_index, &outcome, now_ms()).await?;
        tracing::info!(calibration_id = id, point = p.point_index + 1, objective = ?outcome.objective, "calibration point scored");
        scored_any = true;
    }
    // Only a running calibration proposes; a paused or cancelled one is only scored.
    if row.state != CalibrationState::Running {
        return Ok(0);
    }
    if scored_any {
        points = read(state, id).await?.2;
    }
    let prog = progress(&points);
    let room = cal.batch.saturating_sub(prog.pending);
    let left = cal
        .budget
        .points
        .map_or(u32::MAX, |n| n.saturating_sub(prog.issued));
    if !budget_allows(&cal, &prog, 0.0) {
        if prog.pending == 0 {
            complete(state, id, prog.issued).await?;
        }
        return Ok(0);
    }
    let n = room.min(left);
    if n == 0 {
        return Ok(0);
    }
    let scored: Vec<Evaluated> = evaluated(&points)?.into_iter().map(|(_, e)| e).collect();
    let mut pending: Vec<Vec<f64>> = points
        .iter()
        .filter(|p| p.outcome.is_none())
        .map(point_x)
        .collect::<Result<_, _>>()?;
    // The user's start first, in its order; the optimizer proposes the rest.
    let given: Vec<Vec<f64>> = cal
        .start
        .iter()
        .skip(prog.issued as usize)
        .take(n as usize)
        .cloned()
        .collect();
    pending.extend(given.iter().cloned());
    let rest = n as usize - given.len();
    let sp = space(&cal);
    let seed = cal.seed;
    let proposed = tokio::task::spawn_blocking(move || {
        if rest == 0 {
            return Ok(Vec::new());
        }
        propose(&sp, &scored, &pending, rest, seed)
    })
    .await
    .map_err(|e| ApiError::Internal(anyhow::Error::new(e).context("proposing points")))?;
    let proposed = match proposed {
        Ok(p) => given.into_iter().chain(p).collect::<Vec<_>>(),
        Err(e) => {
            let note = format!("proposing points failed (retried each second): {e}");
            let mut conn = state.db.writer.acquire().await?;
            store::calibrations::set_note(&mut conn, id, Some(&note), now_ms()).await?;
            return Err(ApiError::Internal(anyhow::anyhow!(note)));
        }
    };
    if proposed.is_empty() {
        return Ok(0);
    }
    let limits = state.config.sweep_limits();
    let mut prepared = Vec::with_capacity(proposed.len());
    for (i, x) in proposed.iter().enumerate() {
        let index = prog.issued + i as u32;
        prepared.push((
            index,
            to_json("point", x)?,
            prepare_point(&cal, index, x, &limits)?,
        ));
    }
    let now = now_ms();
    let mut tx = state.db.writer.begin().await?;
    // The state may have changed while the optimizer ran.
    let current = store::calibrations::get_calibration(&mut tx, id).await?;
    if current.map(|c| c.state) != Some(CalibrationState::Running) {
        return Ok(0);
    }
    let mut spent = prog.clone();
    let mut computed = 0;
    let mut queued = 0;
    for (index, x_json, sweeps) in &prepared {
        // A point is charged the estimate of the runs it queues; which of its runs are
        // served from stored results is known only once its sweeps are inserted, so each
        // point goes in under a savepoint that is rolled back if it overdraws the budget.
        let mut point = tx.begin().await?;
        let mut sweep_ids = Vec::with_capacity(sweeps.len());
        let mut hours = 0.0;
        let mut point_computed = 0;
        for (p, hash) in sweeps {
            // The points are the calibration's creator's sweeps.
            let inserted =
                insert_sweep(&mut point, p, None, hash, row.created_by.as_deref(), now).await?;
            sweep_ids.push(inserted.sweep_id);
            point_computed += inserted.queued.computed;
            hours += inserted
                .estimate
                .map_or(0.0, |e| (e.core_hours - e.reused_core_hours).max(0.0));
        }
        if !budget_allows(&cal, &spent, hours) {
            point.rollback().await?;
            break;
        }
        store::calibrations::insert_point(&mut point, id, *index, &sweep_ids, x_json, hours)
            .await?;
        point.commit().await?;
        spent.issued += 1;
        spent.core_hours_issued += hours;
        computed += point_computed;
        queued += 1;
    }
    if queued > 0 {
        store::calibrations::set_note(&mut tx, id, None, now).await?;
    }
    tx.commit().await?;
    if queued == 0 {
        // The core-hours left do not buy another point.
        if prog.pending == 0 {
            complete(state, id, prog.issued).await?;
        }
        return Ok(0);
    }
    if computed > 0 {
        state.wake_claimers();
    }
    tracing::info!(
        calibration_id = id,
        points = queued,
        "calibration points queued"
    );
    Ok(queued)
}

async fn complete(state: &AppState, id: i64, points: u32) -> Result<(), ApiError> {
    let mut conn = state.db.writer.acquire().await?;
    if store::calibrations::complete_if_running(&mut conn, id, now_ms()).await? {
        tracing::info!(calibration_id = id, points, "calibration completed");
    }
    Ok(())
}
