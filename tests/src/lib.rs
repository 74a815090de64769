//! End-to-end tests and the load generator (being written).
