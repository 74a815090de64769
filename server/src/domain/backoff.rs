//! Retry backoff: exponential in the retry number, capped.

use std::time::Duration;

/// Longest backoff before a retry, whatever the attempt number.
pub const MAX_RETRY_BACKOFF_S: f64 = 300.0;

/// The wait before retry `k` (k = 1 after the first failed attempt):
/// base · 2^(k−1), at most [`MAX_RETRY_BACKOFF_S`]. `k = 0` is treated as 1.
pub fn retry_backoff(base: Duration, k: u32) -> Duration {
    let exponent = k.saturating_sub(1).min(62) as i32;
    let s = base.as_secs_f64() * 2f64.powi(exponent);
    Duration::from_secs_f64(s.min(MAX_RETRY_BACKOFF_S))
}

/// [`retry_backoff`] in whole milliseconds.
pub fn retry_backoff_ms(base: Duration, k: u32) -> i64 {
    retry_backoff(base, k).as_millis() as i64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_per_retry_from_the_base() {
        let base = Duration::from_secs(5);
        assert_eq!(retry_backoff(base, 1), Duration::from_secs(5));
        assert_eq!(retry_backoff(base, 2), Duration::from_secs(10));
        assert_eq!(retry_backoff(base, 3), Duration::from_secs(20));
        assert_eq!(retry_backoff(base, 0), Duration::from_secs(5));
    }

    #[test]
    fn backoff_is_capped_at_five_minutes() {
        let base = Duration::from_secs(5);
        assert_eq!(retry_backoff(base, 7), Duration::from_secs(300));
        assert_eq!(retry_backoff(base, 1000), Duration::from_secs(300));
        assert_eq!(retry_backoff(Duration::ZERO, 9), Duration::ZERO);
        assert_eq!(retry_backoff_ms(Duration::from_millis(250), 3), 1000);
    }
}
