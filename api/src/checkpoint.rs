//! The checkpoint exchange of the worker protocol: the bytes travel as
//! `application/octet-stream`, what describes them as headers.
//!
//! `PUT /runs/{id}/checkpoint` carries the lease token, the simulated time, the number
//! of samples before the checkpoint and the SHA-256 of the body; the server stores the
//! bytes only if the hash matches and every sample before it is stored.
//! `GET /runs/{id}/checkpoint` (lease token header) returns the bytes with their hash.
//! Rejected: base64 inside JSON, a third larger and parsed whole in memory.

use sha2::{Digest, Sha256};

/// The lease token of the run the checkpoint belongs to.
pub const LEASE_TOKEN_HEADER: &str = "raftsweep-lease-token";
/// SHA-256 of the body, lowercase hex.
pub const SHA256_HEADER: &str = "raftsweep-checkpoint-sha256";
/// Simulated time of the checkpoint (s).
pub const T_HEADER: &str = "raftsweep-checkpoint-t";
/// Samples before the checkpoint.
pub const OUTPUTS_HEADER: &str = "raftsweep-checkpoint-outputs";

/// SHA-256 of `bytes` as lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// `digest` as lowercase hex, the form of [`SHA256_HEADER`] (for a hash computed as the
/// bytes arrive, with `sha2::Sha256::update`).
pub fn hex(digest: &[u8]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_hash_is_sha256_in_lowercase_hex() {
        assert_eq!(
            super::sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
