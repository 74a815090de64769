//! A sweep's cells and the comparison of two of them: `GET /sweeps/{id}/cells` (the
//! parameters and dimensionless numbers of each cell) and `GET /sweeps/{id}/contrasts`
//! (cell a − cell b of one metric over time with 95 % intervals,
//! [`crate::domain::contrast`]), also as `contrasts.csv`. Cell b may belong to another
//! sweep (`b_sweep`), e.g. the other composition. With a window (`from_s`, `to_s`) and
//! optionally an equivalence margin (`margin`), the reply also carries the summary
//! contrast of the seeds' time averages over it ([`crate::domain::summary`]), and
//! `contrasts.csv` is that summary's one row.

use crate::csv_out;
use crate::domain::contrast::{self, ALIGNMENT, CONFIDENCE, SeedSeries, same_time};
use crate::domain::summary::{self, Window};
use crate::error::ApiError;
use crate::extract::{AppPath, AppQuery};
use crate::queries::figure::number;
use crate::queries::from_json;
use crate::queries::stats::{fold_cell_seeds, known_metric, pool_param, sweep_cells};
use crate::queries::streaming::csv_response;
use crate::state::AppState;
use crate::store;
use crate::store::cells::CellRow;
use axum::Router;
use axum::body::Body;
use axum::extract::State;
use axum::routing::get;
use raftsweep_api::spec::Cell;
use raftsweep_api::types::{
    CellList, CellView, Contrast, ContrastMethod, ContrastSide, ContrastSummary,
};
use raftsweep_api::{Dimensionless, Problem};
use serde::Deserialize;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/sweeps/{id}/cells", get(list_cells))
        .route("/sweeps/{id}/contrasts", get(get_contrast))
        .route("/sweeps/{id}/contrasts.csv", get(contrast_csv))
}

/// The sweep's cells in product order, each with its runs and dimensionless numbers.
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/cells", tag = "exports",
    params(("id" = i64, Path, description = "Sweep id")),
    responses(
        (status = 200, body = CellList),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn list_cells(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
) -> Result<axum::Json<CellList>, ApiError> {
    let mut tx = state.db.reader.begin().await?;
    let rows = sweep_cells(&mut tx, id).await?;
    let counts: std::collections::HashMap<i64, (i64, i64)> =
        store::cells::cell_run_counts(&mut tx, id)
            .await?
            .into_iter()
            .map(|(cell, total, succeeded)| (cell, (total, succeeded)))
            .collect();
    tx.commit().await?;
    let cells = rows
        .iter()
        .map(|r| {
            let cell: Cell = from_json("cell", &r.cell_json)?;
            let (runs, succeeded) = counts.get(&r.id).copied().unwrap_or((0, 0));
            Ok(CellView {
                cell_id: r.cell_key.clone(),
                position: u32::try_from(r.position).unwrap_or(0),
                model: cell.solver.model,
                level: cell.solver.level,
                line_tension_scale: cell.solver.line_tension_k(),
                potential_root: cell.solver.potential_root,
                eta_lo_pa_s_m: cell.eta_lo_pa_s_m,
                eta_ld_pa_s_m: cell.eta_ld_pa_s_m,
                line_tension_pn: cell.line_tension_pn,
                area_fraction: cell.composition.area_fraction,
                runs: runs.max(0) as u64,
                runs_succeeded: succeeded.max(0) as u64,
                dimensionless: Dimensionless::of(&cell.solver),
            })
        })
        .collect::<Result<Vec<_>, ApiError>>()?;
    Ok(axum::Json(CellList {
        sweep_id: id,
        cells,
    }))
}

/// `GET /sweeps/{id}/contrasts?metric=&a=&b=&b_sweep=&pool=&from_s=&to_s=&margin=`.
#[derive(Debug, Default, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct ContrastQuery {
    /// The metric compared (default `domain_count`).
    pub metric: Option<String>,
    /// Cell a, of sweep `id`.
    pub a: Option<String>,
    /// Cell b, of sweep `b_sweep` (default: the same sweep).
    pub b: Option<String>,
    /// The sweep of cell b.
    pub b_sweep: Option<i64>,
    /// `sweep` (default): each cell's own runs; `identity`: every sweep's runs of a cell
    /// with the same identity, one per seed.
    pub pool: Option<String>,
    /// Start of the summary's window, in s (with `to_s`): each seed's time average over
    /// [from_s, to_s] is compared ([`ContrastSummary`]). At or after both cells' first
    /// output. Read as text so that a value that is no number is named.
    #[param(value_type = Option<f64>)]
    pub from_s: Option<String>,
    /// End of the summary's window, in s (with `from_s`), after `from_s` and at or before
    /// both cells' last output.
    #[param(value_type = Option<f64>)]
    pub to_s: Option<String>,
    /// The equivalence margin δ of the summary, in the metric's units (> 0; needs the
    /// window): two one-sided t tests of |a − b| < δ.
    #[param(value_type = Option<f64>)]
    pub margin: Option<String>,
}

/// Latest window end taken (s): far beyond any run, small enough to print.
const MAX_WINDOW_S: f64 = 1e12;

/// The summary the query asks for: its window and margin.
#[derive(Clone, Copy, Debug, PartialEq)]
struct SummaryAsk {
    window: Window,
    margin: Option<f64>,
}

impl ContrastQuery {
    /// The window and margin, checked as numbers: none without `from_s` and `to_s`;
    /// one without the other, a margin without a window, `to_s` not after `from_s` or a
    /// margin not positive is a 422 naming the field.
    fn summary_ask(&self) -> Result<Option<SummaryAsk>, ApiError> {
        let from = number("from_s", self.from_s.as_deref(), 0.0..=MAX_WINDOW_S)?;
        let to = number("to_s", self.to_s.as_deref(), 0.0..=MAX_WINDOW_S)?;
        let margin = match number("margin", self.margin.as_deref(), 0.0..=MAX_WINDOW_S) {
            Ok(Some(m)) if m > 0.0 => Some(m),
            Ok(None) => None,
            Ok(Some(_)) | Err(_) => {
                return Err(ApiError::field(
                    "margin",
                    format!(
                        "must be a positive number, at most {MAX_WINDOW_S:e}: the equivalence \
                         margin δ in the metric's units, got {:?}",
                        self.margin.as_deref().unwrap_or_default()
                    ),
                ));
            }
        };
        match (from, to) {
            (None, None) => match margin {
                Some(_) => Err(ApiError::field(
                    "margin",
                    "needs a window: give from_s and to_s, the times averaged over",
                )),
                None => Ok(None),
            },
            (Some(_), None) => Err(ApiError::field("to_s", "is required with from_s")),
            (None, Some(_)) => Err(ApiError::field("from_s", "is required with to_s")),
            (Some(from_s), Some(to_s)) if !(to_s > from_s) => Err(ApiError::field(
                "to_s",
                format!("must be after from_s = {from_s}, got {to_s}"),
            )),
            (Some(from_s), Some(to_s)) => Ok(Some(SummaryAsk {
                window: Window { from_s, to_s },
                margin,
            })),
        }
    }
}

/// A 422 unless the window lies inside the output times of cell `side`: at or after its
/// first output and at or before its last (so far).
fn window_inside(side: &str, s: &SeedSeries, w: Window) -> Result<(), ApiError> {
    let (Some(first), Some(last)) = (s.points.first(), s.points.last()) else {
        return Err(ApiError::field(
            "from_s",
            format!("cell {side} has no output yet to average over"),
        ));
    };
    let (first, last) = (first.0, last.0);
    if w.from_s < first && !same_time(w.from_s, first) {
        return Err(ApiError::field(
            "from_s",
            format!(
                "is before the first output of cell {side} (t = {first} s): the window must lie inside the output times"
            ),
        ));
    }
    if w.to_s > last && !same_time(w.to_s, last) {
        return Err(ApiError::field(
            "to_s",
            format!(
                "is after the last output of cell {side} so far (t = {last} s): the window must lie inside the output times"
            ),
        ));
    }
    Ok(())
}

/// One side: the sweep's cell with that key, or a 422 naming the query field and the
/// cells there are.
async fn side(
    conn: &mut sqlx::SqliteConnection,
    sweep_id: i64,
    field: &str,
    key: Option<&str>,
) -> Result<(CellRow, Cell), ApiError> {
    let rows = sweep_cells(conn, sweep_id).await?;
    let Some(key) = key else {
        return Err(ApiError::field(
            field,
            "is required: a cell id (see GET /sweeps/{id}/cells)",
        ));
    };
    let Some(row) = rows.iter().find(|r| r.cell_key == key) else {
        let known: Vec<&str> = rows.iter().map(|r| r.cell_key.as_str()).collect();
        return Err(ApiError::field(
            field,
            format!(
                "sweep {sweep_id} has no cell {key:?}; its cells: {}",
                crate::text::list(&known)
            ),
        ));
    };
    let cell = from_json("cell", &row.cell_json)?;
    Ok((row.clone(), cell))
}

async fn compute_contrast(
    state: &AppState,
    id: i64,
    q: &ContrastQuery,
) -> Result<Contrast, ApiError> {
    let metric = known_metric(q.metric.as_deref().unwrap_or("domain_count"))?;
    let b_sweep = q.b_sweep.unwrap_or(id);
    let pool = pool_param(q.pool.as_deref())?;
    let ask = q.summary_ask()?;
    let mut conn = state.db.reader.acquire().await?;
    let (a_row, a_cell) = side(&mut conn, id, "a", q.a.as_deref()).await?;
    let (b_row, b_cell) = side(&mut conn, b_sweep, "b", q.b.as_deref()).await?;
    drop(conn);
    let push = |s: &mut SeedSeries, seed, t, x| s.push(t, seed, x);
    let a = fold_cell_seeds(state, a_row.id, metric, pool, push).await?;
    let b = fold_cell_seeds(state, b_row.id, metric, pool, push).await?;
    let same_c0 = a_cell.shares_initial_condition(&b_cell);
    let (method, method_reason) = match contrast::pairing(same_c0, &a, &b) {
        contrast::Pairing::Paired { common, left_out } => (
            ContrastMethod::Paired,
            format!(
                "the cells share initial conditions (area fraction, level, initial condition, \
                 size, interface width) and {common} seeds: differences per seed{}",
                if left_out > 0 {
                    format!(", over those {common} ({left_out} seeds of one cell only left out)")
                } else {
                    String::new()
                }
            ),
        ),
        contrast::Pairing::Welch {
            same_c0: true,
            common,
        } => (
            ContrastMethod::Welch,
            format!(
                "the cells share initial conditions but {} seeds, too few to pair: \
                 independent samples",
                if common == 0 {
                    "no".to_string()
                } else {
                    format!("only {common} of their")
                }
            ),
        ),
        contrast::Pairing::Welch { same_c0: false, .. } => {
            let why = if a_cell.solver.area_fraction != b_cell.solver.area_fraction {
                "area fractions differ"
            } else if a_cell.solver.level != b_cell.solver.level {
                "mesh levels differ"
            } else {
                "initial conditions differ"
            };
            (
                ContrastMethod::Welch,
                format!("{why}, so the same seed draws a different c⁰: independent samples"),
            )
        }
    };
    let (points, unmatched) = contrast::contrast(&a, &b, method);
    if points.is_empty() && !a.points.is_empty() && !b.points.is_empty() && unmatched > 0 {
        return Err(ApiError::field(
            "b",
            "the two cells share no output time; give both sweeps the same output_times_s or output_every_s",
        ));
    }
    let summary = match ask {
        Some(ask) => Some(summarize(a, b, method, ask).await?),
        None => None,
    };
    Ok(Contrast {
        metric: metric.to_string(),
        pool,
        a: ContrastSide {
            sweep_id: id,
            cell_id: a_row.cell_key,
            label: a_cell.label(),
        },
        b: ContrastSide {
            sweep_id: b_sweep,
            cell_id: b_row.cell_key,
            label: b_cell.label(),
        },
        method,
        method_reason,
        confidence: CONFIDENCE,
        alignment: ALIGNMENT.to_string(),
        unmatched_times: unmatched,
        points,
        summary,
    })
}

/// The summary contrast of `a` and `b` over the asked window, off the async threads (a
/// Monte Carlo over thousands of seeds takes a second).
async fn summarize(
    a: SeedSeries,
    b: SeedSeries,
    method: ContrastMethod,
    ask: SummaryAsk,
) -> Result<ContrastSummary, ApiError> {
    window_inside("a", &a, ask.window)?;
    window_inside("b", &b, ask.window)?;
    tokio::task::spawn_blocking(move || {
        let (a, b) = (
            summary::seed_averages(&a, ask.window),
            summary::seed_averages(&b, ask.window),
        );
        summary::summarize(&a, &b, method, ask.window, ask.margin)
    })
    .await
    .map_err(|e| ApiError::Internal(anyhow::Error::new(e).context("summary contrast")))?
    .map_err(|summary::NoSeeds(why)| ApiError::field("to_s", why))
}

/// Cell a minus cell b of one metric at every output time both have: the difference of
/// the means with a 95 % confidence interval, paired by seed when the cells share
/// initial conditions and at least two seeds, Welch otherwise (two sweeps of disjoint
/// seeds included). With `from_s` and `to_s`, also `summary`: each seed's time average
/// over the window, a permutation test and a t interval of their difference, and with
/// `margin` an equivalence test.
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/contrasts", tag = "exports",
    params(("id" = i64, Path, description = "Sweep of cell a"), ContrastQuery),
    responses(
        (status = 200, body = Contrast),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Unknown metric or cell, no common output time, or a bad window or margin (outside the output times, no seed covering it)", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_contrast(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppQuery(q): AppQuery<ContrastQuery>,
) -> Result<axum::Json<Contrast>, ApiError> {
    Ok(axum::Json(compute_contrast(&state, id, &q).await?))
}

/// The header of `contrasts.csv`.
pub const CONTRAST_COLUMNS: [&str; 15] = [
    "metric",
    "a_sweep_id",
    "a_cell_id",
    "b_sweep_id",
    "b_cell_id",
    "method",
    "t_s",
    "n_a",
    "n_b",
    "mean_a",
    "mean_b",
    "difference",
    "ci_low",
    "ci_high",
    "df",
];

/// The header of `contrasts.csv` with a window: the summary's one row.
pub const SUMMARY_COLUMNS: [&str; 26] = [
    "metric",
    "a_sweep_id",
    "a_cell_id",
    "b_sweep_id",
    "b_cell_id",
    "method",
    "from_s",
    "to_s",
    "n",
    "n_a",
    "n_b",
    "left_out",
    "mean_a",
    "mean_b",
    "difference",
    "ci_low",
    "ci_high",
    "df",
    "all_equal",
    "p_permutation",
    "permutations",
    "exact",
    "margin",
    "p_tost",
    "equivalent",
    "summary_method",
];

/// [`get_contrast`] as CSV: one row per output time; with a window, the summary's one
/// row instead ([`SUMMARY_COLUMNS`]).
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/contrasts.csv", tag = "exports",
    params(("id" = i64, Path, description = "Sweep of cell a"), ContrastQuery),
    responses(
        (status = 200, description = "text/csv: metric, a_sweep_id, a_cell_id, b_sweep_id, b_cell_id, method, t_s, n_a, n_b, mean_a, mean_b, difference, ci_low, ci_high, df; with from_s and to_s the summary's one row: metric, a_sweep_id, a_cell_id, b_sweep_id, b_cell_id, method, from_s, to_s, n, n_a, n_b, left_out, mean_a, mean_b, difference, ci_low, ci_high, df, all_equal, p_permutation, permutations, exact, margin, p_tost, equivalent, summary_method", content_type = "text/csv"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 422, body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn contrast_csv(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppQuery(q): AppQuery<ContrastQuery>,
) -> Result<axum::response::Response, ApiError> {
    let c = compute_contrast(&state, id, &q).await?;
    let mut b = Vec::new();
    if let Some(s) = &c.summary {
        csv_out::push_header(&mut b, &SUMMARY_COLUMNS.map(String::from));
        push_sides(&mut b, &c);
        summary_row(&mut b, s);
        return Ok(csv_response(Body::from(b), id, "contrasts.csv"));
    }
    csv_out::push_header(&mut b, &CONTRAST_COLUMNS.map(String::from));
    for p in &c.points {
        push_sides(&mut b, &c);
        csv_out::push_number(&mut b, p.t_s);
        for n in [p.n_a, p.n_b] {
            b.push(b',');
            csv_out::push_int(&mut b, n);
        }
        for x in [p.mean_a, p.mean_b, p.difference] {
            b.push(b',');
            csv_out::push_number(&mut b, x);
        }
        for x in [p.ci_low, p.ci_high, p.df] {
            b.push(b',');
            if let Some(x) = x {
                csv_out::push_number(&mut b, x);
            }
        }
        csv_out::end_row(&mut b);
    }
    Ok(csv_response(Body::from(b), id, "contrasts.csv"))
}

/// The first six columns of both CSV shapes, and the comma after them.
fn push_sides(b: &mut Vec<u8>, c: &Contrast) {
    csv_out::push_text(b, &c.metric);
    b.push(b',');
    csv_out::push_int(b, c.a.sweep_id);
    b.push(b',');
    csv_out::push_text(b, &c.a.cell_id);
    b.push(b',');
    csv_out::push_int(b, c.b.sweep_id);
    b.push(b',');
    csv_out::push_text(b, &c.b.cell_id);
    b.push(b',');
    csv_out::push_text(b, c.method.as_str());
    b.push(b',');
}

/// The summary's columns after [`push_sides`], with the row's end.
fn summary_row(b: &mut Vec<u8>, s: &ContrastSummary) {
    let opt = |b: &mut Vec<u8>, x: Option<f64>| {
        b.push(b',');
        if let Some(x) = x {
            csv_out::push_number(b, x);
        }
    };
    let flag = |b: &mut Vec<u8>, x: Option<bool>| {
        b.push(b',');
        if let Some(x) = x {
            b.extend_from_slice(if x { b"true" } else { b"false" });
        }
    };
    csv_out::push_number(b, s.from_s);
    opt(b, Some(s.to_s));
    for n in [s.n, s.n_a, s.n_b, s.left_out] {
        b.push(b',');
        csv_out::push_int(b, n);
    }
    for x in [s.mean_a, s.mean_b, s.difference] {
        opt(b, Some(x));
    }
    for x in [s.ci_low, s.ci_high, s.df] {
        opt(b, x);
    }
    flag(b, Some(s.all_equal));
    opt(b, Some(s.p_permutation));
    b.push(b',');
    csv_out::push_int(b, s.permutations);
    flag(b, Some(s.exact));
    opt(b, s.margin);
    opt(b, s.p_tost);
    flag(b, s.equivalent);
    b.push(b',');
    csv_out::push_text(b, &s.method);
    csv_out::end_row(b);
}
