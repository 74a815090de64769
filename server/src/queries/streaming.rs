//! Streamed replies: a CSV attachment fed by a producer task through a bounded channel,
//! so a large export's memory stays flat and a slow client only slows its producer.

use crate::csv_out::{ChunkWriter, Disconnected, TEXT_CSV};
use axum::body::Body;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use bytes::Bytes;
use tokio::sync::mpsc;

/// A CSV attachment reply.
pub fn csv_response(body: Body, sweep_id: i64, file: &str) -> Response {
    let mut resp = body.into_response();
    let h = resp.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(TEXT_CSV));
    if let Ok(v) =
        HeaderValue::from_str(&format!("attachment; filename=\"sweep-{sweep_id}-{file}\""))
    {
        h.insert(header::CONTENT_DISPOSITION, v);
    }
    resp
}

/// A body fed by a producer task through a small bounded channel.
pub fn channel_body() -> (mpsc::Sender<Result<Bytes, std::io::Error>>, Body) {
    let (tx, rx) = mpsc::channel::<Result<Bytes, std::io::Error>>(4);
    let stream = futures_util::stream::unfold(rx, |mut rx| async move {
        rx.recv().await.map(|item| (item, rx))
    });
    (tx, Body::from_stream(stream))
}

/// Why an export stopped early.
pub enum ExportError {
    Disconnected,
    Failed(anyhow::Error),
}

impl From<Disconnected> for ExportError {
    fn from(_: Disconnected) -> Self {
        ExportError::Disconnected
    }
}

impl From<sqlx::Error> for ExportError {
    fn from(e: sqlx::Error) -> Self {
        ExportError::Failed(anyhow::Error::new(e).context("reading the export"))
    }
}

/// Ends a producer: flushes on success, aborts the body on failure.
pub async fn finish_export(
    mut w: ChunkWriter,
    r: Result<(), ExportError>,
    sweep_id: i64,
    file: &str,
) {
    let r = match r {
        Ok(()) => w.flush().await.map_err(ExportError::from),
        Err(e) => Err(e),
    };
    if let Some(e) = log_export(r, sweep_id, file) {
        w.fail(&e).await;
    }
}

/// [`finish_export`] on a blocking thread.
pub fn finish_export_blocking(
    mut w: ChunkWriter,
    r: Result<(), ExportError>,
    sweep_id: i64,
    file: &str,
) {
    let r = match r {
        Ok(()) => w.flush_blocking().map_err(ExportError::from),
        Err(e) => Err(e),
    };
    if let Some(e) = log_export(r, sweep_id, file) {
        w.fail_blocking(&e);
    }
}

/// Logs how an export ended; the error when the body must be aborted.
fn log_export(r: Result<(), ExportError>, id: i64, file: &str) -> Option<anyhow::Error> {
    match r {
        Ok(()) => tracing::debug!(id, file, "export sent"),
        Err(ExportError::Disconnected) => {
            tracing::info!(id, file, "export abandoned by the client")
        }
        Err(ExportError::Failed(e)) => {
            tracing::error!(id, file, error = ?e, "export failed");
            return Some(e);
        }
    }
    None
}
