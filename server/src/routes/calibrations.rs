//! `/calibrations`: create a calibration, list them, show one (its points, best and
//! confidence region), pause, resume, cancel, and grow its budget. The work is in
//! [`crate::queries::calibration`]; the points are ordinary sweeps.

use crate::auth::Caller;
use crate::error::ApiError;
use crate::extract::{AppJson, AppPath};
use crate::queries::calibration::{self, Action};
use crate::state::AppState;
use axum::Router;
use axum::extract::{Extension, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use raftsweep_api::Problem;
use raftsweep_api::calibration::{Budget, CalibrationList, CalibrationSpec, CalibrationView};

pub fn router() -> Router<AppState> {
    Router::new()
        .route(
            "/calibrations",
            post(create_calibration).get(list_calibrations),
        )
        .route("/calibrations/{id}", get(get_calibration))
        .route("/calibrations/{id}/pause", post(pause_calibration))
        .route("/calibrations/{id}/resume", post(resume_calibration))
        .route("/calibrations/{id}/cancel", post(cancel_calibration))
        .route("/calibrations/{id}/budget", post(extend_budget))
}

/// Start a calibration: the server proposes points (each an ordinary sweep of one cell
/// × `seeds_per_point` seeds), scores each against the target when its sweep is done,
/// and proposes the next ones until the budget is spent.
#[utoipa::path(
    post, path = "/api/v1/calibrations", tag = "calibrations",
    request_body(content = CalibrationSpec, description = "The calibration specification"),
    responses(
        (status = 201, description = "Created", body = CalibrationView,
         headers(("Location" = String, description = "/api/v1/calibrations/{id}"))),
        (status = 400, description = "Not JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid fields", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn create_calibration(
    State(state): State<AppState>,
    caller: Option<Extension<Caller>>,
    AppJson(spec): AppJson<CalibrationSpec>,
) -> Result<Response, ApiError> {
    let created_by = caller.as_ref().and_then(|Extension(c)| c.name());
    let id = calibration::create(&state, spec, created_by).await?;
    // The first points are queued now rather than at the calibrator's next tick.
    if let Err(e) = calibration::advance(&state, id).await {
        tracing::warn!(calibration_id = id, error = %e, "first calibration step failed");
    }
    let view = calibration::view(&state, id).await?;
    let location = format!("{}/calibrations/{id}", raftsweep_api::API_PREFIX);
    let mut resp = (StatusCode::CREATED, axum::Json(view)).into_response();
    if let Ok(v) = HeaderValue::from_str(&location) {
        resp.headers_mut().insert(header::LOCATION, v);
    }
    Ok(resp)
}

/// The newest 200 calibrations with their progress and best point.
#[utoipa::path(
    get, path = "/api/v1/calibrations", tag = "calibrations",
    responses((status = 200, body = CalibrationList))
)]
pub async fn list_calibrations(
    State(state): State<AppState>,
) -> Result<axum::Json<CalibrationList>, ApiError> {
    Ok(axum::Json(calibration::list(&state).await?))
}

/// A calibration: its points with their objective and seed noise, the best point and
/// the confidence region.
#[utoipa::path(
    get, path = "/api/v1/calibrations/{id}", tag = "calibrations",
    params(("id" = i64, Path, description = "Calibration id")),
    responses(
        (status = 200, body = CalibrationView),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_calibration(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
) -> Result<axum::Json<CalibrationView>, ApiError> {
    Ok(axum::Json(calibration::view(&state, id).await?))
}

async fn act(
    state: &AppState,
    id: i64,
    action: Action,
) -> Result<axum::Json<CalibrationView>, ApiError> {
    calibration::act(state, id, action).await?;
    Ok(axum::Json(calibration::view(state, id).await?))
}

/// Pause: no new points; the points' sweeps are paused.
#[utoipa::path(
    post, path = "/api/v1/calibrations/{id}/pause", tag = "calibrations",
    params(("id" = i64, Path, description = "Calibration id")),
    responses(
        (status = 200, body = CalibrationView),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not allowed in its state", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn pause_calibration(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
) -> Result<axum::Json<CalibrationView>, ApiError> {
    act(&state, id, Action::Pause).await
}

/// Resume a paused calibration and its points' sweeps.
#[utoipa::path(
    post, path = "/api/v1/calibrations/{id}/resume", tag = "calibrations",
    params(("id" = i64, Path, description = "Calibration id")),
    responses(
        (status = 200, body = CalibrationView),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not allowed in its state", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn resume_calibration(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
) -> Result<axum::Json<CalibrationView>, ApiError> {
    act(&state, id, Action::Resume).await
}

/// Cancel: no new points; the points' unfinished sweeps are cancelled.
#[utoipa::path(
    post, path = "/api/v1/calibrations/{id}/cancel", tag = "calibrations",
    params(("id" = i64, Path, description = "Calibration id")),
    responses(
        (status = 200, body = CalibrationView),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not allowed in its state", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn cancel_calibration(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
) -> Result<axum::Json<CalibrationView>, ApiError> {
    act(&state, id, Action::Cancel).await
}

/// Set a new budget (totals, not increments; not below the points issued). A completed
/// calibration runs again.
#[utoipa::path(
    post, path = "/api/v1/calibrations/{id}/budget", tag = "calibrations",
    params(("id" = i64, Path, description = "Calibration id")),
    request_body(content = Budget),
    responses(
        (status = 200, body = CalibrationView),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Cancelled", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid fields", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn extend_budget(
    State(state): State<AppState>,
    AppPath(id): AppPath<i64>,
    AppJson(budget): AppJson<Budget>,
) -> Result<axum::Json<CalibrationView>, ApiError> {
    calibration::extend(&state, id, budget).await?;
    Ok(axum::Json(calibration::view(&state, id).await?))
}
