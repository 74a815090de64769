//! Bearer secrets: how a token is made and the only form the database keeps. Apart from
//! [`crate::auth`] (which checks requests) so that the state, the token CLI and the
//! checks share them without depending on the middleware.

/// A new secret: `rst_` and 64 hex digits, two v4 UUIDs from the operating system's
/// generator (244 random bits).
pub fn generate_token() -> String {
    let a = uuid::Uuid::new_v4().simple().to_string();
    let b = uuid::Uuid::new_v4().simple().to_string();
    format!("rst_{a}{b}")
}

/// The stored form of a token: its SHA-256 in lowercase hex.
pub fn hash_token(token: &str) -> String {
    raftsweep_api::checkpoint::sha256_hex(token.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_random_and_stored_hashed() {
        let (a, b) = (generate_token(), generate_token());
        assert_ne!(a, b);
        assert_eq!(a.len(), 68);
        assert_eq!(hash_token(&a).len(), 64);
        assert_ne!(hash_token(&a), a);
        assert_eq!(hash_token(&a), hash_token(&a));
    }
}
