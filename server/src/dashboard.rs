//! The web dashboard: `/` (sweeps and calibrations), `/sweeps/{id}` (a sweep: figure,
//! observations, runs, spec), `/runs/{id}` (a run) and `/calibrations/{id}` (a
//! calibration: its points, best point and region), drawn in the browser from the JSON
//! API.
//!
//! Every asset is compiled into the binary (`include_str!`), so the dashboard works on
//! an air-gapped cluster: no CDN, no network at runtime. The charts are uPlot (vendored
//! from its npm package with its licence, `assets/vendor/uplot/`): 50 kB, canvas-drawn
//! (tens of thousands of points stay fast), with asinh ("symlog") and log axes and
//! bands between series. Rejected: a build step (npm, a bundler) in the Rust build, and
//! server-drawn SVG, which cannot refresh or hover without reloading.
//!
//! Pages carry a Content-Security-Policy that allows scripts from this origin only.
//! Assets are revalidated with an ETag (a hash of their bytes) and answered 304 when
//! unchanged.

use crate::state::AppState;
use axum::Router;
use axum::extract::Path;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use sha2::{Digest, Sha256};
use std::sync::OnceLock;

/// The page shell: every route of the dashboard serves it and `app.js` draws the page
/// its path names.
const INDEX_HTML: &str = include_str!("../assets/index.html");

/// The embedded assets under `/ui/`: name, media type, bytes.
const ASSETS: [(&str, &str, &str); 4] = [
    (
        "app.js",
        "text/javascript; charset=utf-8",
        include_str!("../assets/app.js"),
    ),
    (
        "app.css",
        "text/css; charset=utf-8",
        include_str!("../assets/app.css"),
    ),
    (
        "uPlot.iife.min.js",
        "text/javascript; charset=utf-8",
        include_str!("../assets/vendor/uplot/uPlot.iife.min.js"),
    ),
    (
        "uPlot.min.css",
        "text/css; charset=utf-8",
        include_str!("../assets/vendor/uplot/uPlot.min.css"),
    ),
];

/// The vendored uPlot release.
pub const UPLOT_VERSION: &str = "1.6.32";

/// Scripts, styles, images and fetches from this origin only; no frames. Images also
/// from `blob:`: the slice figure is fetched with the token and shown from memory (an
/// `<img>` runs no script inside the SVG).
const CSP: &str = "default-src 'self'; img-src 'self' data: blob:; \
                   style-src 'self' 'unsafe-inline'; \
                   frame-ancestors 'none'; base-uri 'none'; form-action 'none'";

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/", get(page))
        .route("/sweeps/{id}", get(page))
        .route("/runs/{id}", get(page))
        .route("/calibrations/{id}", get(page))
        .route("/ui/{file}", get(asset))
}

/// The ETag of each asset and of the page, computed once.
fn etags() -> &'static Vec<String> {
    static TAGS: OnceLock<Vec<String>> = OnceLock::new();
    TAGS.get_or_init(|| {
        ASSETS
            .iter()
            .map(|(_, _, body)| *body)
            .chain([INDEX_HTML])
            .map(|body| {
                let digest = Sha256::digest(body.as_bytes());
                let hex: String = digest[..8].iter().map(|b| format!("{b:02x}")).collect();
                format!("\"{hex}\"")
            })
            .collect()
    })
}

/// `body` with its type and ETag, or 304 when the client holds this version.
fn cached(req: &HeaderMap, media: &'static str, etag: &str, body: &'static str) -> Response {
    let fresh = req
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim() == etag));
    let mut resp = if fresh {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        body.into_response()
    };
    let h = resp.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(media));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CSP),
    );
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    if let Ok(v) = HeaderValue::from_str(etag) {
        h.insert(header::ETAG, v);
    }
    resp
}

async fn page(headers: HeaderMap) -> Response {
    let tag = &etags()[ASSETS.len()];
    cached(&headers, "text/html; charset=utf-8", tag, INDEX_HTML)
}

async fn asset(Path(file): Path<String>, headers: HeaderMap) -> Response {
    match ASSETS.iter().position(|(name, _, _)| *name == file) {
        Some(i) => {
            let (_, media, body) = ASSETS[i];
            cached(&headers, media, &etags()[i], body)
        }
        None => {
            crate::error::ApiError::NotFound(format!("no dashboard asset {file:?}")).into_response()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_asset_the_page_names_is_served() {
        for (name, _, _) in ASSETS {
            assert!(
                INDEX_HTML.contains(&format!("/ui/{name}")),
                "index.html does not load {name}"
            );
        }
        assert!(
            ASSETS[2].2.starts_with(&format!(
                "/*! https://github.com/leeoniya/uPlot (v{UPLOT_VERSION}) */"
            )),
            "the vendored uPlot is not the release named"
        );
    }

    #[test]
    fn etags_differ_per_asset() {
        let tags = etags();
        assert_eq!(tags.len(), ASSETS.len() + 1);
        let mut sorted = tags.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), tags.len());
    }
}
