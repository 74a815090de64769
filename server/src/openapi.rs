//! The OpenAPI description served at `/api/v1/openapi.json`, generated from the
//! handlers' `#[utoipa::path]` annotations and the `raftsweep-api` types' schemas.
//!
//! Its route lives here rather than in `routes::ops`: the document reads every route
//! module, so a route module serving it would make the two depend on each other.

use crate::routes::{
    calibrations, contrasts, exports, figures, observations, ops, runs, slices, sweeps, workers,
};
use crate::state::AppState;
use axum::Router;
use axum::routing::get;
use raftsweep_api::calibration::{
    Budget, Calibration, CalibrationList, CalibrationPoint, CalibrationProgress, CalibrationSpec,
    CalibrationState, CalibrationSummary, CalibrationView, ConfidenceRegion, FreeName, FreeParam,
    SpeedScore, TargetOrdering, TargetSpec, TargetSpeed, TargetValue,
};
use raftsweep_api::problem::{FieldError, Problem};
use raftsweep_api::spec::{
    Axis, Cell, Composition, CompositionSpec, Scale, Seeds, Sweep, SweepEstimate, SweepSpec,
};
use raftsweep_api::types::*;

/// Declares the bearer tokens (server/src/auth.rs): every operation takes one, and a
/// server without tokens takes requests without (the empty requirement).
struct BearerTokens;

impl utoipa::Modify for BearerTokens {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{
            HttpAuthScheme, HttpBuilder, SecurityRequirement, SecurityScheme,
        };
        let components = doc.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(
                HttpBuilder::new()
                    .scheme(HttpAuthScheme::Bearer)
                    .description(Some(
                        "A token from `raftsweep-server token create`: role read (GET), submit \
                         (read, and create and control sweeps) or worker (the worker protocol). \
                         401 without or with an unknown token once any exists, 403 with the \
                         wrong role or another token's worker.",
                    ))
                    .build(),
            ),
        );
        doc.security = Some(vec![
            SecurityRequirement::new("bearer", Vec::<String>::new()),
            SecurityRequirement::default(),
        ]);
    }
}

/// The problem replies every operation can give besides its own (server/src/error.rs):
/// 400 for a body that is not JSON or a query parameter the route does not know, 401
/// and 403 once tokens exist, 404 for an id that names nothing, 422 for a field that
/// fails validation. Declared once here instead of on each handler.
struct CommonProblems;

impl utoipa::Modify for CommonProblems {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::{Content, Ref, ResponseBuilder};
        let problem = |what: &str| {
            ResponseBuilder::new()
                .description(what)
                .content(
                    "application/problem+json",
                    Content::new(Some(Ref::from_schema_name("Problem"))),
                )
                .build()
        };
        for (path, item) in doc.paths.paths.iter_mut() {
            let open = path.ends_with("/openapi.json") || !path.starts_with("/api/");
            let names_something = path.contains('{');
            for op in [
                &mut item.get,
                &mut item.put,
                &mut item.post,
                &mut item.delete,
                &mut item.patch,
            ]
            .into_iter()
            .flatten()
            {
                let takes_input = op.request_body.is_some() || op.parameters.is_some();
                let mut add = |code: &str, what: &str| {
                    op.responses
                        .responses
                        .entry(code.to_string())
                        .or_insert_with(|| problem(what).into());
                };
                if takes_input {
                    add("400", "Malformed request (body, header or query)");
                    add("422", "A field fails validation");
                }
                if !open {
                    add("401", "No token, or an unknown one, while tokens exist");
                    add("403", "The token's role does not allow this");
                }
                if names_something {
                    add("404", "Nothing with this id");
                }
            }
        }
    }
}

#[derive(utoipa::OpenApi)]
#[openapi(
    modifiers(&BearerTokens, &CommonProblems),
    info(
        title = "raftsweep",
        description = "Parameter sweeps of a lipid-domain phase-field solver: sweeps, runs, \
                       workers, statistics and CSV exports. Errors are application/problem+json."
    ),
    paths(
        sweeps::create_sweep,
        sweeps::list_sweeps,
        sweeps::get_sweep,
        sweeps::cancel_sweep,
        sweeps::pause_sweep,
        sweeps::resume_sweep,
        sweeps::retry_sweep,
        sweeps::add_seeds,
        sweeps::list_sweep_runs,
        runs::get_run,
        runs::get_timeseries,
        runs::get_snapshots,
        runs::get_snapshot_file,
        exports::get_stats,
        exports::results_csv,
        exports::timeseries_csv,
        exports::stats_csv,
        figures::figure_svg,
        figures::figure_png,
        slices::slice_svg,
        slices::slice_png,
        contrasts::list_cells,
        contrasts::get_contrast,
        contrasts::contrast_csv,
        observations::post_observations,
        observations::list_observations,
        observations::delete_observations,
        observations::get_envelope,
        observations::envelope_csv,
        observations::get_scores,
        workers::register,
        workers::claim,
        workers::heartbeat,
        workers::upload_samples,
        workers::put_checkpoint,
        workers::get_checkpoint,
        workers::put_snapshot,
        workers::complete,
        workers::fail,
        workers::release,
        calibrations::create_calibration,
        calibrations::list_calibrations,
        calibrations::get_calibration,
        calibrations::pause_calibration,
        calibrations::resume_calibration,
        calibrations::cancel_calibration,
        calibrations::extend_budget,
        ops::healthz,
        ops::readyz,
        ops::metrics,
        openapi_json,
    ),
    components(schemas(
        Problem, FieldError, SweepSpec, Axis, Seeds, Scale, CompositionSpec, Composition, Sweep, SweepEstimate,
        Cell, SweepState, RunState, StateCounts, SweepView, PointOf, SweepSummary, ActionReply, AddSeeds, Progress,
        FailureClass, AttemptOutcome, AttemptView, RunView, RunSummaryView, SampleRecord,
        TimeSeries, Summary, StatsPoint, CellStats, SweepStats, RegisterWorker, WorkerRegistered,
        ClaimRequest, Lease, CheckpointInfo, Heartbeat, Command, HeartbeatReply, SampleBatch, SamplesAccepted,
        CompleteRun, FailRun, ReleaseRun, RunStateReply, Health, NewObservation, Observation,
        ObservationList, ObservationsChanged, EnvelopeRow, InsideFraction, Envelope, CellView,
        CellList, ContrastMethod, ContrastSide, ContrastPoint, Contrast, ContrastSummary, Pool,
        SnapshotView, SnapshotList, CellScore, Scores,
        CalibrationSpec, FreeParam, FreeName, Budget, TargetSpec, TargetValue, TargetSpeed, TargetOrdering, SpeedScore,
        Calibration, CalibrationState, CalibrationPoint, ConfidenceRegion, CalibrationProgress,
        CalibrationView, CalibrationSummary, CalibrationList,
    )),
    tags(
        (name = "sweeps", description = "Submit, follow and steer sweeps"),
        (name = "runs", description = "One run and its time series"),
        (name = "exports", description = "Cells, cross-seed statistics, contrasts between cells and CSV downloads"),
        (name = "observations", description = "Measured data beside a sweep, and the fraction inside the computed envelope"),
        (name = "calibrations", description = "Searches for the parameters that reproduce measurements, each point an ordinary sweep"),
        (name = "workers", description = "The worker protocol (lease-fenced)"),
        (name = "ops", description = "Health, readiness, metrics, this document"),
    )
)]
pub struct ApiDoc;

/// `/openapi.json`, to be nested under `/api/v1`.
pub fn router() -> Router<AppState> {
    Router::new().route("/openapi.json", get(openapi_json))
}

/// This document.
#[utoipa::path(
    get, path = "/api/v1/openapi.json", tag = "ops",
    responses((status = 200, description = "The OpenAPI 3.1 description of this API", content_type = "application/json"))
)]
pub async fn openapi_json() -> axum::Json<utoipa::openapi::OpenApi> {
    axum::Json(<ApiDoc as utoipa::OpenApi>::openapi())
}

#[cfg(test)]
mod tests {
    use super::*;
    use utoipa::OpenApi;

    #[test]
    fn the_document_lists_every_route() {
        let doc = ApiDoc::openapi();
        let paths: Vec<&str> = doc.paths.paths.keys().map(String::as_str).collect();
        for p in [
            "/api/v1/sweeps",
            "/api/v1/sweeps/{id}",
            "/api/v1/sweeps/{id}/cancel",
            "/api/v1/sweeps/{id}/runs",
            "/api/v1/sweeps/{id}/timeseries.csv",
            "/api/v1/runs/{id}/heartbeat",
            "/api/v1/workers/{id}/claim",
            "/readyz",
            "/api/v1/openapi.json",
        ] {
            assert!(paths.contains(&p), "{p} missing from {paths:?}");
        }
        let components = doc.components.unwrap();
        assert!(components.schemas.contains_key("SweepView"));
        assert!(components.security_schemes.contains_key("bearer"));
        assert_eq!(doc.security.map(|s| s.len()), Some(2));
    }

    /// Every `$ref` of a document, in document order.
    fn schema_refs(v: &serde_json::Value) -> Vec<&str> {
        match v {
            serde_json::Value::Object(m) => m
                .get("$ref")
                .and_then(|r| r.as_str())
                .into_iter()
                .chain(m.values().flat_map(schema_refs))
                .collect(),
            serde_json::Value::Array(a) => a.iter().flat_map(schema_refs).collect(),
            _ => Vec::new(),
        }
    }

    /// The `$ref`s of an OpenAPI document that name no schema of its components.
    fn dangling_refs(doc: &serde_json::Value) -> Vec<String> {
        schema_refs(doc)
            .into_iter()
            .filter(|r| {
                let name = r.strip_prefix("#/components/schemas/").unwrap_or(r);
                doc["components"]["schemas"].get(name).is_none()
            })
            .map(str::to_string)
            .collect()
    }

    /// A reference to a schema the document does not hold makes validators and client
    /// generators refuse the document.
    #[test]
    fn every_schema_reference_resolves() {
        let doc = serde_json::to_value(ApiDoc::openapi()).unwrap();
        let n = schema_refs(&doc).len();
        assert!(n > 50, "{n}");
        assert_eq!(dangling_refs(&doc), Vec::<String>::new());
        // The check finds them: the score's schema removed, both places that name it
        // (the spec's target and the stored calibration) dangle.
        let mut broken = doc.clone();
        broken["components"]["schemas"]
            .as_object_mut()
            .unwrap()
            .remove("SpeedScore");
        assert_eq!(
            dangling_refs(&broken),
            vec!["#/components/schemas/SpeedScore".to_string(); 2]
        );
    }

    /// A generated client reads `in` literally: a query parameter declared as a path
    /// parameter is an operation it cannot call.
    #[test]
    fn every_parameter_is_where_it_is_declared() {
        let doc = serde_json::to_value(ApiDoc::openapi()).unwrap();
        let mut operations = 0;
        for (path, ops) in doc["paths"].as_object().unwrap() {
            let mut in_template: Vec<&str> = path
                .split('{')
                .skip(1)
                .filter_map(|s| s.split_once('}').map(|(name, _)| name))
                .collect();
            in_template.sort_unstable();
            for (method, op) in ops.as_object().unwrap() {
                operations += 1;
                let params = op["parameters"].as_array().cloned().unwrap_or_default();
                let mut in_path: Vec<&str> = params
                    .iter()
                    .filter(|p| p["in"] == "path")
                    .map(|p| p["name"].as_str().unwrap())
                    .collect();
                in_path.sort_unstable();
                assert_eq!(in_path, in_template, "{method} {path}: path parameters");
                for p in &params {
                    let place = p["in"].as_str().unwrap();
                    assert!(
                        ["path", "query", "header"].contains(&place),
                        "{method} {path}: {p}"
                    );
                }
            }
        }
        assert!(operations >= 35, "{operations} operations");
    }
}
