//! raftsweep-server (being written).
