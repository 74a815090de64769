//! Lease tokens: the fencing tokens a worker must present on every write about a run.

use std::fmt;

/// A random 128-bit token (a v4 UUID in its 32-hex-digit simple form), new per claim.
///
/// A worker whose lease was taken back (expired, the run re-claimed) still holds its old
/// token; every write it attempts then fails the token comparison and changes nothing.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct LeaseToken(String);

impl LeaseToken {
    /// A fresh random token.
    pub fn generate() -> Self {
        Self(uuid::Uuid::new_v4().simple().to_string())
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for LeaseToken {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_32_hex_digits_and_differ() {
        let a = LeaseToken::generate();
        let b = LeaseToken::generate();
        assert_eq!(a.as_str().len(), 32);
        assert!(a.as_str().chars().all(|c| c.is_ascii_hexdigit()));
        assert_ne!(a, b);
    }
}
