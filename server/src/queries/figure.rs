//! What the figure routes (`figure.svg`, `slice.svg` and their PNGs) share: the checks
//! of their common query parameters, each naming its field, and the image reply.

use crate::error::ApiError;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};

/// Longest title drawn.
pub const MAX_TITLE_CHARS: usize = 200;
/// Longest value of the other parameters (a key, a metric, a number).
pub const MAX_VALUE_CHARS: usize = 64;

/// `value` of field `name`, trimmed, none when empty, at most [`MAX_VALUE_CHARS`] long
/// (a longer one is not a value any field takes, and is not echoed).
pub fn bounded<'a>(name: &str, value: Option<&'a str>) -> Result<Option<&'a str>, ApiError> {
    match value.map(str::trim).filter(|v| !v.is_empty()) {
        Some(v) if v.chars().count() > MAX_VALUE_CHARS => Err(ApiError::field(
            name,
            format!("at most {MAX_VALUE_CHARS} characters"),
        )),
        v => Ok(v),
    }
}

/// A number field: finite, in `range`.
pub fn number(
    name: &str,
    value: Option<&str>,
    range: std::ops::RangeInclusive<f64>,
) -> Result<Option<f64>, ApiError> {
    let Some(text) = bounded(name, value)? else {
        return Ok(None);
    };
    match text.parse::<f64>() {
        Ok(x) if x.is_finite() && range.contains(&x) => Ok(Some(x)),
        _ => Err(ApiError::field(
            name,
            format!(
                "must be a number in [{}, {}], got {text:?}",
                range.start(),
                range.end()
            ),
        )),
    }
}

/// `scale` of a PNG: pixels per SVG pixel, 0.5 to 8, default 2.
pub fn scale(value: Option<&str>) -> Result<f64, ApiError> {
    Ok(number("scale", value, 0.5..=8.0)?.unwrap_or(2.0))
}

/// The title over the chart: none when blank, at most [`MAX_TITLE_CHARS`], no control
/// characters.
pub fn title(value: Option<&str>) -> Result<Option<String>, ApiError> {
    let title = value.filter(|t| !t.trim().is_empty());
    if let Some(t) = title
        && (t.chars().count() > MAX_TITLE_CHARS || t.chars().any(char::is_control))
    {
        return Err(ApiError::field(
            "title",
            format!("at most {MAX_TITLE_CHARS} characters, no control characters"),
        ));
    }
    Ok(title.map(String::from))
}

/// Nothing the drawing can place (no run has reported an output yet): 409.
pub fn nothing_to_draw(e: raftsweep_viz::ToolError) -> ApiError {
    ApiError::Conflict(e.to_string())
}

/// An image reply shown inline, saved as `file_name`.
pub fn image(body: Vec<u8>, content_type: &'static str, file_name: &str) -> Response {
    let mut resp = body.into_response();
    let headers = resp.headers_mut();
    headers.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    if let Ok(v) = HeaderValue::from_str(&format!("inline; filename=\"{file_name}\"")) {
        headers.insert(header::CONTENT_DISPOSITION, v);
    }
    resp
}
