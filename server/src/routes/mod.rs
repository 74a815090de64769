//! HTTP routes, one module per resource, each with its `router()` (the application
//! merges them into one router). Handlers extract and check the request, ask
//! [`crate::domain`] what should happen, call [`crate::store`] inside one transaction
//! and map the rows to [`raftsweep_api::types`].

pub mod contrasts;
pub mod exports;
pub mod observations;
pub mod ops;
pub mod runs;
pub mod sweeps;
pub mod workers;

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
