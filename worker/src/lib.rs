//! raftsweep-worker (being written).
