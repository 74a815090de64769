//! End-to-end test support: the load generator (`raftsweep-loadgen`) and its simulated
//! workers, which the browser test also uses to fill a big sweep.
pub mod loadgen;
