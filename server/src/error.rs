//! `ApiError`: every error a handler returns, as an `application/problem+json` reply
//! (RFC 9457) in the shape of [`raftsweep_api::Problem`].
//!
//! Each variant's doc names its status and problem `type`. A 500 logs its cause chain
//! and answers generically.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use raftsweep_api::problem::{FieldError, PROBLEM_JSON, Problem};

/// Most field errors one 422 lists (the detail gives the total): a body of 80,000
/// unknown keys must not answer with 80,000 entries.
pub const MAX_REPORTED_ERRORS: usize = 100;

/// Problem type of a stale lease (fencing).
pub const STALE_LEASE: &str = "/problems/stale-lease";

#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// 422 `/problems/validation`: the request is well-formed but some fields are wrong;
    /// `errors` names each.
    #[error("validation failed: {0:?}")]
    Validation(Vec<FieldError>),
    /// 400 `/problems/bad-request`: the body is not JSON, or not sent as JSON.
    #[error("bad request: {0}")]
    BadRequest(String),
    /// 401 `/problems/unauthorized`: no token, or an unknown or revoked one.
    #[error("unauthorized: {0}")]
    Unauthorized(String),
    /// 403 `/problems/forbidden`: the token's role (or owner) does not allow this.
    #[error("forbidden: {0}")]
    Forbidden(String),
    /// 404 `/problems/not-found`.
    #[error("not found: {0}")]
    NotFound(String),
    /// 409 `/problems/stale-lease`: the lease token is not the run's current one, or the
    /// run is no longer running; nothing was changed.
    #[error("stale lease on run {run_id}")]
    StaleLease { run_id: i64 },
    /// 409 `/problems/conflict`: the resource's state does not allow the action.
    #[error("conflict: {0}")]
    Conflict(String),
    /// 413 `/problems/payload-too-large`.
    #[error("payload too large: {0}")]
    PayloadTooLarge(String),
    /// 503 `/problems/unavailable` with `Retry-After`: a dependency (the database)
    /// does not answer, or every connection of a pool is busy.
    #[error("unavailable: {0}")]
    Unavailable(String),
    /// 429 `/problems/too-many-requests` with `Retry-After`: this client already has as
    /// many downloads open as one client may.
    #[error("too many requests: {0}")]
    TooManyRequests(String),
    /// 408 `/problems/timeout`: the request did not complete within its route's time.
    #[error("timeout: {0}")]
    Timeout(String),
    /// 500 `/problems/internal`: a bug or an I/O failure; logged with its causes.
    #[error(transparent)]
    Internal(#[from] anyhow::Error),
}

impl From<sqlx::Error> for ApiError {
    /// A pool with every connection busy is load, not a bug: 503 with `Retry-After`.
    fn from(e: sqlx::Error) -> Self {
        match e {
            sqlx::Error::PoolTimedOut => ApiError::Unavailable(
                "every database connection for this kind of request is busy; retry shortly".into(),
            ),
            e => ApiError::Internal(anyhow::Error::new(e).context("database")),
        }
    }
}

/// Seconds a 503 asks the client to wait (`Retry-After`).
pub const RETRY_AFTER_S: u32 = 2;

/// Longest detail, field or reason a problem document repeats: they may quote what the
/// client sent, and a reply must not be a multiple of its request.
pub const MAX_PROBLEM_TEXT: usize = 1000;

/// Bytes of field errors one 422 lists at most (with [`MAX_REPORTED_ERRORS`]): the
/// reply stays under 64 KiB whatever was sent.
pub const MAX_REPORTED_BYTES: usize = 32 * 1024;

/// The field errors a 422 lists: each clipped to [`MAX_PROBLEM_TEXT`], in order, until
/// [`MAX_REPORTED_ERRORS`] or [`MAX_REPORTED_BYTES`].
fn reported_errors(errors: &[FieldError]) -> Vec<FieldError> {
    let clip = |s: &str| crate::text::clip(s, MAX_PROBLEM_TEXT);
    let mut bytes = 0;
    errors
        .iter()
        .take(MAX_REPORTED_ERRORS)
        .map(|e| FieldError::new(clip(&e.field), clip(&e.reason)))
        .take_while(|e| {
            bytes += e.field.len() + e.reason.len() + 32;
            bytes <= MAX_REPORTED_BYTES
        })
        .collect()
}

impl ApiError {
    /// A 422 about one field.
    pub fn field(field: impl Into<String>, reason: impl Into<String>) -> Self {
        ApiError::Validation(vec![FieldError::new(field, reason)])
    }

    pub fn status(&self) -> StatusCode {
        match self {
            ApiError::Validation(_) => StatusCode::UNPROCESSABLE_ENTITY,
            ApiError::BadRequest(_) => StatusCode::BAD_REQUEST,
            ApiError::Unauthorized(_) => StatusCode::UNAUTHORIZED,
            ApiError::Forbidden(_) => StatusCode::FORBIDDEN,
            ApiError::NotFound(_) => StatusCode::NOT_FOUND,
            ApiError::StaleLease { .. } | ApiError::Conflict(_) => StatusCode::CONFLICT,
            ApiError::PayloadTooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::Unavailable(_) => StatusCode::SERVICE_UNAVAILABLE,
            ApiError::Timeout(_) => StatusCode::REQUEST_TIMEOUT,
            ApiError::TooManyRequests(_) => StatusCode::TOO_MANY_REQUESTS,
            ApiError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    /// The problem document.
    pub fn problem(&self) -> Problem {
        let (kind, title, detail, errors) = match self {
            ApiError::Validation(errors) => {
                let listed = reported_errors(errors);
                let detail = if listed.len() < errors.len() {
                    format!(
                        "{} fields failed validation; the first {} are listed",
                        errors.len(),
                        listed.len()
                    )
                } else {
                    format!(
                        "{} field{} failed validation",
                        errors.len(),
                        if errors.len() == 1 { "" } else { "s" }
                    )
                };
                (
                    "/problems/validation",
                    "Invalid request",
                    Some(detail),
                    listed,
                )
            }
            ApiError::BadRequest(d) => (
                "/problems/bad-request",
                "Bad request",
                Some(d.clone()),
                vec![],
            ),
            ApiError::Unauthorized(d) => (
                "/problems/unauthorized",
                "Unauthorized",
                Some(d.clone()),
                vec![],
            ),
            ApiError::Forbidden(d) => ("/problems/forbidden", "Forbidden", Some(d.clone()), vec![]),
            ApiError::NotFound(d) => ("/problems/not-found", "Not found", Some(d.clone()), vec![]),
            ApiError::StaleLease { run_id } => (
                STALE_LEASE,
                "Stale lease",
                Some(format!(
                    "the lease token is not the current lease of run {run_id} (expired, \
                     taken back or ended); nothing was changed"
                )),
                vec![],
            ),
            ApiError::Conflict(d) => ("/problems/conflict", "Conflict", Some(d.clone()), vec![]),
            ApiError::PayloadTooLarge(d) => (
                "/problems/payload-too-large",
                "Payload too large",
                Some(d.clone()),
                vec![],
            ),
            ApiError::Unavailable(d) => (
                "/problems/unavailable",
                "Unavailable",
                Some(d.clone()),
                vec![],
            ),
            ApiError::Timeout(d) => ("/problems/timeout", "Timeout", Some(d.clone()), vec![]),
            ApiError::TooManyRequests(d) => (
                "/problems/too-many-requests",
                "Too many requests",
                Some(d.clone()),
                vec![],
            ),
            ApiError::Internal(_) => (
                "/problems/internal",
                "Internal server error",
                Some("the server failed to handle the request; see its log".into()),
                vec![],
            ),
        };
        Problem {
            kind: kind.into(),
            title: title.into(),
            status: self.status().as_u16(),
            detail: detail.map(|d| crate::text::clip(&d, MAX_PROBLEM_TEXT)),
            errors,
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        match &self {
            ApiError::Internal(e) => tracing::error!(error = ?e, "request failed"),
            ApiError::Unavailable(d) => tracing::warn!(detail = %d, "unavailable"),
            _ => {
                tracing::debug!(error = %crate::text::for_log(&self.to_string()), "request refused")
            }
        }
        let mut resp = problem_response(&self.problem());
        match self {
            ApiError::Unauthorized(_) => {
                resp.headers_mut().insert(
                    header::WWW_AUTHENTICATE,
                    HeaderValue::from_static("Bearer realm=\"raftsweep\""),
                );
            }
            ApiError::Unavailable(_) | ApiError::TooManyRequests(_) => {
                resp.headers_mut()
                    .insert(header::RETRY_AFTER, HeaderValue::from(RETRY_AFTER_S));
            }
            _ => {}
        }
        resp
    }
}

/// A problem document as a response with its status and media type.
pub fn problem_response(p: &Problem) -> Response {
    let status = StatusCode::from_u16(p.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
    let body = serde_json::to_vec(p).unwrap_or_else(|_| b"{}".to_vec());
    let mut resp = (status, body).into_response();
    resp.headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
    resp
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_problems_carry_their_fields() {
        let e = ApiError::field("/solver/level", "must be in 1..=7, got 12");
        let p = e.problem();
        assert_eq!((p.status, p.kind.as_str()), (422, "/problems/validation"));
        assert_eq!(p.errors[0].field, "/solver/level");
        let p = ApiError::StaleLease { run_id: 3 }.problem();
        assert_eq!((p.status, p.kind.as_str()), (409, STALE_LEASE));
    }

    #[test]
    fn a_validation_problem_lists_at_most_the_first_hundred_fields() {
        let errors = (0..80_000)
            .map(|i| FieldError::new(format!("/k{i}"), "unknown field"))
            .collect();
        let p = ApiError::Validation(errors).problem();
        assert_eq!(p.errors.len(), MAX_REPORTED_ERRORS);
        assert_eq!(p.errors[0].field, "/k0");
        let detail = p.detail.unwrap();
        assert!(
            detail.starts_with("80000 fields failed validation"),
            "{detail}"
        );
    }

    #[test]
    fn a_problem_quotes_at_most_a_bounded_text() {
        let long = "x".repeat(100_000);
        let p = ApiError::field(long.clone(), long.clone()).problem();
        assert!(p.errors[0].field.len() <= MAX_PROBLEM_TEXT + 40);
        assert!(p.errors[0].reason.len() <= MAX_PROBLEM_TEXT + 40);
        let body = serde_json::to_vec(
            &ApiError::Validation(
                (0..10_000)
                    .map(|_| FieldError::new(long.clone(), long.clone()))
                    .collect(),
            )
            .problem(),
        )
        .unwrap();
        assert!(body.len() < 64 * 1024, "{} bytes", body.len());
    }

    #[test]
    fn a_busy_pool_is_a_503_with_retry_after() {
        let resp = ApiError::from(sqlx::Error::PoolTimedOut).into_response();
        assert_eq!(resp.status(), StatusCode::SERVICE_UNAVAILABLE);
        assert_eq!(resp.headers()[header::RETRY_AFTER], "2");
    }

    #[test]
    fn internal_errors_do_not_leak_their_cause() {
        let e = ApiError::Internal(anyhow::anyhow!("secret path /etc/x"));
        let p = e.problem();
        assert_eq!(p.status, 500);
        assert!(!p.detail.unwrap().contains("secret"));
    }
}
