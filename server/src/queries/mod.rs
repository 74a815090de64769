//! Queries and replies that several routes share: a sweep's cells and statistics
//! ([`stats`]), streamed CSV replies ([`streaming`]), and the JSON columns' codecs. Routes
//! call these; no route imports another.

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
