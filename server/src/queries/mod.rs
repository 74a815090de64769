//! Queries and replies that several routes share: a sweep's cells and statistics
//! ([`stats`]), the envelope comparison ([`envelope`]), the figures' query checks and
//! image replies ([`figure`]), streamed CSV replies ([`streaming`]), the JSON columns'
//! codecs, and a
//! stored snapshot's view (the upload's reply and the run's listing). Routes
//! call these; no route imports another.

pub mod calibration;
pub mod create;
pub mod envelope;
pub mod figure;
pub mod stats;
pub mod streaming;

use crate::error::ApiError;

/// A 404 unless sweep `id` exists.
pub(crate) async fn ensure_sweep(
    conn: &mut sqlx::SqliteConnection,
    id: i64,
) -> Result<(), ApiError> {
    match crate::store::sweeps::get_sweep_state(conn, id).await? {
        Some(_) => Ok(()),
        None => Err(ApiError::NotFound(format!("no sweep {id}"))),
    }
}

/// Decodes a JSON column written by this server.
pub(crate) fn from_json<T: serde::de::DeserializeOwned>(
    what: &str,
    s: &str,
) -> Result<T, ApiError> {
    serde_json::from_str(s).map_err(|e| {
        ApiError::Internal(anyhow::Error::new(e).context(format!("decoding stored {what}")))
    })
}

/// Encodes a value for a JSON column.
pub(crate) fn to_json<T: serde::Serialize>(what: &str, v: &T) -> Result<String, ApiError> {
    serde_json::to_string(v)
        .map_err(|e| ApiError::Internal(anyhow::Error::new(e).context(format!("encoding {what}"))))
}

/// The view of a stored snapshot of run `run_id`.
pub(crate) fn snapshot_view(
    run_id: i64,
    r: &crate::store::snapshots::SnapshotRow,
) -> raftsweep_api::types::SnapshotView {
    let index = u32::try_from(r.snapshot_index).unwrap_or(0);
    let path = |kind: &str| {
        format!(
            "{}/runs/{run_id}/snapshots/{index}/{kind}",
            raftsweep_api::API_PREFIX
        )
    };
    raftsweep_api::types::SnapshotView {
        index,
        t_s: r.t_s,
        attempt: u32::try_from(r.attempt).unwrap_or(0),
        png_bytes: r.png_bytes.map(|b| b.max(0) as u64),
        png: r.png_file.as_ref().map(|_| path("png")),
        vtu_bytes: r.vtu_bytes.map(|b| b.max(0) as u64),
        vtu: r.vtu_file.as_ref().map(|_| path("vtu")),
    }
}
