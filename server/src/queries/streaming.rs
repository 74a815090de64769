//! Streamed replies: a CSV attachment fed by a producer task through a bounded channel,
//! so a large export's memory stays flat and a slow client only slows its producer.
//! Downloads read through their own pool ([`crate::store::Db::exports`]), at most
//! [`DownloadSlots::PER_CLIENT`] at once per client address, and a client that stops
//! reading is dropped after [`crate::csv_out::STALL_TIMEOUT`].

use crate::csv_out::{ChunkWriter, Disconnected, TEXT_CSV};
use crate::error::ApiError;
use axum::body::Body;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use bytes::Bytes;
use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::{Arc, Mutex};
use tokio::sync::mpsc;

/// Downloads in progress per client address.
#[derive(Debug, Default)]
pub struct DownloadSlots {
    open: Mutex<HashMap<IpAddr, usize>>,
}

impl DownloadSlots {
    /// Most downloads one client address may have open at once: a browser fetching a
    /// CSV while the dashboard polls, or a script downloading two files.
    pub const PER_CLIENT: usize = 2;

    /// A slot for a download from `peer` (always, when the peer is unknown), or 429.
    pub fn take(
        self: &Arc<Self>,
        peer: Option<SocketAddr>,
    ) -> Result<Option<DownloadSlot>, ApiError> {
        let Some(ip) = peer.map(|p| p.ip()) else {
            return Ok(None);
        };
        let mut open = self.lock();
        let n = open.entry(ip).or_insert(0);
        if *n >= Self::PER_CLIENT {
            return Err(ApiError::TooManyRequests(format!(
                "{ip} already has {} downloads open; wait for one to finish",
                Self::PER_CLIENT
            )));
        }
        *n += 1;
        Ok(Some(DownloadSlot {
            slots: self.clone(),
            ip,
        }))
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<IpAddr, usize>> {
        // The map holds counts only; a panicking holder leaves them usable.
        self.open.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// One open download; freed when dropped (the producer ended).
#[derive(Debug)]
pub struct DownloadSlot {
    slots: Arc<DownloadSlots>,
    ip: IpAddr,
}

impl Drop for DownloadSlot {
    fn drop(&mut self) {
        let mut open = self.slots.lock();
        if let Some(n) = open.get_mut(&self.ip) {
            *n -= 1;
            if *n == 0 {
                open.remove(&self.ip);
            }
        }
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_client_gets_two_downloads_and_others_are_unaffected() {
        let slots = Arc::new(DownloadSlots::default());
        let a: SocketAddr = "10.0.0.1:5000".parse().unwrap();
        let b: SocketAddr = "10.0.0.2:5000".parse().unwrap();
        let first = slots.take(Some(a)).unwrap();
        let _second = slots.take(Some(a)).unwrap();
        let e = slots.take(Some(a)).unwrap_err();
        assert_eq!(e.status().as_u16(), 429);
        assert!(slots.take(Some(b)).unwrap().is_some());
        drop(first);
        assert!(slots.take(Some(a)).unwrap().is_some());
        assert!(
            slots.take(None).unwrap().is_none(),
            "an unknown peer is not limited"
        );
    }
}
