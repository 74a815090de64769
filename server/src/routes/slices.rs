//! `GET /sweeps/{id}/slice.svg` and `slice.png`: an outcome against one parameter, the
//! figure `raftsweep slice` writes (both build it with `raftsweep_viz::slice`): per
//! cell the cross-seed mean of a metric at one time with the seeds' min–max, or the
//! fraction of the observations inside the cell's envelope, against η_lo, η_ld, σ_γ, k
//! or the level. Rejected: drawing it in the browser, which would give the dashboard
//! and the CLI two figures of one slice.

use crate::error::ApiError;
use crate::extract::{AppPath, AppQuery};
use crate::queries::envelope::envelope_and_stats;
use crate::queries::figure::{self, bounded, number};
use crate::queries::stats::{compute_stats, known_metric, pool_param};
use crate::state::AppState;
use axum::Router;
use axum::extract::State;
use axum::http::HeaderValue;
use axum::response::Response;
use axum::routing::get;
use raftsweep_api::Problem;
use raftsweep_api::params::Param;
use raftsweep_viz::slice::{SliceError, SliceFigure, SliceOptions, SliceY};
use serde::Deserialize;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/sweeps/{id}/slice.svg", get(slice_svg))
        .route("/sweeps/{id}/slice.png", get(slice_png))
}

/// Latest `at` taken (s): far beyond any run, small enough to print.
const MAX_AT_S: f64 = 1e12;

/// `?param=&metric=&at=&y=&pool=&title=&scale=`.
#[derive(Debug, Default, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct SliceQuery {
    /// Required: the x axis, `eta_lo`, `eta_ld`, `sigma`, `k`, `a` or `level` (or the
    /// field names `eta_lo_pa_s_m`, `eta_ld_pa_s_m`, `line_tension_pn`,
    /// `line_tension_scale`, `potential_root`); it must vary between the cells.
    pub param: Option<String>,
    /// The metric (default `domain_count`).
    pub metric: Option<String>,
    /// Seconds: each cell's last output at or before it (default: the last output time
    /// every cell has).
    #[param(value_type = Option<f64>)]
    pub at: Option<String>,
    /// `metric` (default): the cross-seed mean with the seeds' min–max; `inside`: the
    /// fraction of the sweep's observations of the metric inside each cell's envelope.
    pub y: Option<String>,
    /// `sweep` (default) or `identity` (each cell pooled across sweeps).
    pub pool: Option<String>,
    /// A title over the chart (at most 200 characters).
    pub title: Option<String>,
    /// PNG only: pixels per SVG pixel, 0.5 to 8 (default 2: 1440 × 880).
    #[param(value_type = Option<f64>)]
    pub scale: Option<String>,
}

/// The checked query.
struct Checked {
    opts: SliceOptions,
    metric: &'static str,
    pool: Option<String>,
}

impl SliceQuery {
    /// The slice's options, each parameter checked and named when wrong.
    fn checked(&self) -> Result<Checked, ApiError> {
        const NUMERIC: &str = "eta_lo, eta_ld, sigma, k, a or level";
        let param = match bounded("param", self.param.as_deref())? {
            None => {
                return Err(ApiError::field(
                    "param",
                    format!("required: the parameter on the x axis, {NUMERIC}"),
                ));
            }
            // `model` goes on to the figure, which names the numeric parameters that
            // vary in this sweep.
            Some(key) => match Param::from_key(key) {
                Some(p) => p,
                None => {
                    return Err(ApiError::field(
                        "param",
                        format!("unknown parameter {key:?}; one of {NUMERIC}"),
                    ));
                }
            },
        };
        let metric =
            known_metric(bounded("metric", self.metric.as_deref())?.unwrap_or("domain_count"))?;
        let at = number("at", self.at.as_deref(), 0.0..=MAX_AT_S)?;
        let y = match bounded("y", self.y.as_deref())? {
            None | Some("metric") => SliceY::Metric {
                name: metric.to_string(),
                at,
            },
            Some("inside") => {
                if at.is_some() {
                    return Err(ApiError::field(
                        "at",
                        "the fraction inside counts every observation; leave out at",
                    ));
                }
                SliceY::Inside
            }
            Some(other) => {
                return Err(ApiError::field(
                    "y",
                    format!("must be metric or inside, got {other:?}"),
                ));
            }
        };
        let pool = bounded("pool", self.pool.as_deref())?;
        pool_param(pool)?;
        let title = figure::title(self.title.as_deref())?;
        Ok(Checked {
            opts: SliceOptions { param, y, title },
            metric,
            pool: pool.map(String::from),
        })
    }

    fn scale(&self) -> Result<f64, ApiError> {
        figure::scale(self.scale.as_deref())
    }
}

/// The slice figure as SVG (720 × 440). `raftsweep-slice-points` says how many points
/// it draws, `raftsweep-slice-at-s` the time of a metric's statistics.
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/slice.svg", tag = "exports",
    params(("id" = i64, Path, description = "Sweep id"), SliceQuery),
    responses(
        (status = 200, description = "image/svg+xml", content_type = "image/svg+xml"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Nothing to draw: no statistics at that time, or no observation compared", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "A bad parameter, or one that does not vary between the cells", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn slice_svg(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppQuery(q): AppQuery<SliceQuery>,
) -> Result<Response, ApiError> {
    let checked = q.checked()?;
    let fig = build(&state, id, &checked).await?;
    let svg = raftsweep_viz::slice::svg(&fig).map_err(figure::nothing_to_draw)?;
    Ok(image(svg.into_bytes(), "image/svg+xml", id, "svg", &fig))
}

/// The slice figure as PNG (the SVG's 720 × 440 pixels times `scale`).
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/slice.png", tag = "exports",
    params(("id" = i64, Path, description = "Sweep id"), SliceQuery),
    responses(
        (status = 200, description = "image/png", content_type = "image/png"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Nothing to draw: no statistics at that time, or no observation compared", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "A bad parameter, or one that does not vary between the cells", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn slice_png(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppQuery(q): AppQuery<SliceQuery>,
) -> Result<Response, ApiError> {
    let checked = q.checked()?;
    let scale = q.scale()?;
    let fig = build(&state, id, &checked).await?;
    // Rasterizing takes tens of milliseconds at scale 2: off the request threads.
    let (png, fig) = tokio::task::spawn_blocking(move || {
        let png = raftsweep_viz::slice::png(&fig, scale);
        (png, fig)
    })
    .await
    .map_err(|e| ApiError::Internal(anyhow::Error::new(e).context("drawing the slice")))?;
    Ok(image(
        png.map_err(figure::nothing_to_draw)?,
        "image/png",
        id,
        "png",
        &fig,
    ))
}

/// The slice of sweep `id` from its statistics of the metric (and, for the fraction
/// inside, its envelope).
async fn build(state: &AppState, id: i64, q: &Checked) -> Result<SliceFigure, ApiError> {
    let pool = pool_param(q.pool.as_deref())?;
    let fig = match q.opts.y {
        SliceY::Metric { .. } => {
            let (stats, _) = compute_stats(state, id, Some(vec![q.metric]), pool).await?;
            raftsweep_viz::slice::figure(&stats, None, &q.opts)
        }
        SliceY::Inside => {
            let (env, stats) = envelope_and_stats(state, id, q.metric, None, pool).await?;
            raftsweep_viz::slice::figure(&stats, Some(&env), &q.opts)
        }
    };
    fig.map_err(|e| match e {
        SliceError::Nothing(m) => ApiError::Conflict(m),
        e => ApiError::field("param", e.to_string()),
    })
}

fn image(
    body: Vec<u8>,
    content_type: &'static str,
    id: i64,
    ext: &str,
    fig: &SliceFigure,
) -> Response {
    let name = format!("sweep-{id}-slice-{}.{ext}", fig.param.key());
    let mut resp = figure::image(body, content_type, &name);
    let headers = resp.headers_mut();
    headers.insert(
        "raftsweep-slice-points",
        HeaderValue::from(fig.points().count()),
    );
    if let Some(at) = fig.at_s
        && let Ok(v) = HeaderValue::from_str(&raftsweep_api::params::number(at))
    {
        headers.insert("raftsweep-slice-at-s", v);
    }
    resp
}
