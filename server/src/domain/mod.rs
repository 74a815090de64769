//! The service's rules, free of HTTP and SQL: lease tokens, state transitions, retry
//! backoff, progress and ETA, bearer secrets, cross-seed statistics, contrasts between cells, listing
//! cursors, idempotency, the output schedule a worker's samples must match, observation rows and their comparison with the envelope.
//!
//! Routes convert requests into these types and ask these functions what should
//! happen; the store then writes it.

pub mod backoff;
pub mod contrast;
pub mod envelope;
pub mod lease;
pub mod observations;
pub mod page;
pub mod progress;
pub mod schedule;
pub mod secret;
pub mod seeds;
pub mod states;
pub mod stats;
pub mod summary;
pub mod sweep;
pub mod time;
