//! `GET /sweeps/{id}/figure.svg` and `figure.png`: the envelope figure of a sweep, the
//! one `raftsweep plot` writes (both build it with `raftsweep_viz::sweep`), so the
//! dashboard's download button gives a paper the same figure as the CLI.
//! Rejected: exporting the dashboard's canvas, whose fonts, sizes and legend depend on
//! the browser and differ from the CLI's figure.

use crate::error::ApiError;
use crate::extract::{AppPath, AppQuery};
use crate::queries::figure;
use crate::queries::stats::{compute_stats, known_metric, pool_param};
use crate::state::AppState;
use crate::store;
use axum::Router;
use axum::extract::State;
use axum::response::Response;
use axum::routing::get;
use raftsweep_api::Problem;
use raftsweep_api::types::Observation;
use raftsweep_viz::sweep::FigureOptions;
use serde::Deserialize;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/sweeps/{id}/figure.svg", get(figure_svg))
        .route("/sweeps/{id}/figure.png", get(figure_png))
}

/// Most cells listed in `cells`.
const MAX_CELLS: usize = 1000;

/// `?metric=&band=&axis=&cells=&observations=&pool=&title=&scale=`.
#[derive(Debug, Default, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct FigureQuery {
    /// The metric drawn (default `domain_count`).
    pub metric: Option<String>,
    /// `minmax` (default): the band spans the seeds' min to max; `std`: mean ± std.
    pub band: Option<String>,
    /// `linear` (default) or `symlog`: linear below the first output time and
    /// logarithmic above.
    pub axis: Option<String>,
    /// Only these cells (comma-separated cell ids).
    pub cells: Option<String>,
    /// Draw the sweep's observations of the metric as markers (default false).
    pub observations: Option<bool>,
    /// `sweep` (default) or `identity` (each cell pooled across sweeps).
    pub pool: Option<String>,
    /// A title over the chart (at most 200 characters).
    pub title: Option<String>,
    /// PNG only: pixels per SVG pixel, 0.5 to 8 (default 2: 1440 × 880). Read as text so
    /// that a value that is no number is named.
    pub scale: Option<String>,
}

impl FigureQuery {
    /// The figure's options, each parameter checked and named when wrong.
    fn options(&self) -> Result<FigureOptions, ApiError> {
        let metric = known_metric(self.metric.as_deref().unwrap_or("domain_count"))?;
        let std_band = match self.band.as_deref() {
            None | Some("minmax") => false,
            Some("std") => true,
            Some(other) => {
                return Err(ApiError::field(
                    "band",
                    format!("must be minmax or std, got {other:?}"),
                ));
            }
        };
        let log_x = match self.axis.as_deref() {
            None | Some("linear") => false,
            Some("symlog") => true,
            Some(other) => {
                return Err(ApiError::field(
                    "axis",
                    format!("must be linear or symlog, got {other:?}"),
                ));
            }
        };
        let cells: Vec<String> = self
            .cells
            .as_deref()
            .unwrap_or("")
            .split(',')
            .map(str::trim)
            .filter(|c| !c.is_empty())
            .map(String::from)
            .collect();
        if cells.len() > MAX_CELLS {
            return Err(ApiError::field(
                "cells",
                format!("at most {MAX_CELLS} cells, got {}", cells.len()),
            ));
        }
        let title = figure::title(self.title.as_deref())?;
        Ok(FigureOptions {
            metric: metric.to_string(),
            std_band,
            log_x,
            cells,
            title,
        })
    }

    fn scale(&self) -> Result<f64, ApiError> {
        figure::scale(self.scale.as_deref())
    }
}

/// The envelope figure as SVG (720 × 440).
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/figure.svg", tag = "exports",
    params(("id" = i64, Path, description = "Sweep id"), FigureQuery),
    responses(
        (status = 200, description = "image/svg+xml", content_type = "image/svg+xml"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "No statistics to draw yet", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "A bad parameter or an unknown cell", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn figure_svg(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppQuery(q): AppQuery<FigureQuery>,
) -> Result<Response, ApiError> {
    let opts = q.options()?;
    let fig = build(&state, id, &q, &opts).await?;
    let svg = raftsweep_viz::envelope::svg(&fig).map_err(figure::nothing_to_draw)?;
    Ok(figure::image(
        svg.into_bytes(),
        "image/svg+xml",
        &format!("sweep-{id}-figure.svg"),
    ))
}

/// The envelope figure as PNG (the SVG's 720 × 440 pixels times `scale`).
#[utoipa::path(
    get, path = "/api/v1/sweeps/{id}/figure.png", tag = "exports",
    params(("id" = i64, Path, description = "Sweep id"), FigureQuery),
    responses(
        (status = 200, description = "image/png", content_type = "image/png"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "No statistics to draw yet", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "A bad parameter or an unknown cell", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn figure_png(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppQuery(q): AppQuery<FigureQuery>,
) -> Result<Response, ApiError> {
    let opts = q.options()?;
    let scale = q.scale()?;
    let fig = build(&state, id, &q, &opts).await?;
    // Rasterizing takes tens of milliseconds at scale 2: off the request threads.
    let png = tokio::task::spawn_blocking(move || raftsweep_viz::envelope::png(&fig, scale))
        .await
        .map_err(|e| ApiError::Internal(anyhow::Error::new(e).context("drawing the figure")))?
        .map_err(figure::nothing_to_draw)?;
    Ok(figure::image(
        png,
        "image/png",
        &format!("sweep-{id}-figure.png"),
    ))
}

/// The figure of sweep `id` from its statistics of the metric (and its observations).
async fn build(
    state: &AppState,
    id: i64,
    q: &FigureQuery,
    opts: &FigureOptions,
) -> Result<raftsweep_viz::envelope::Figure, ApiError> {
    let pool = pool_param(q.pool.as_deref())?;
    let metric = known_metric(&opts.metric)?;
    let (stats, _) = compute_stats(state, id, Some(vec![metric]), pool).await?;
    let observations: Vec<Observation> = if q.observations.unwrap_or(false) {
        let mut conn = state.db.reader.acquire().await?;
        store::observations::list_observations(&mut conn, id, Some(metric))
            .await?
            .into_iter()
            .map(Observation::from)
            .collect()
    } else {
        Vec::new()
    };
    raftsweep_viz::sweep::figure(&stats, &observations, opts)
        .map_err(|e| ApiError::field("cells", e.to_string()))
}
