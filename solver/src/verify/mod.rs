//! Verification cases of docs/verification.md: exact solutions, convergence tables and the
//! observed rates, shared by the tests and by `raftsweep-sim verify` ([`suite`]).

pub mod advected_ch;
pub mod coupled;
pub mod exact;
pub mod lb;
pub mod stokes;
mod stokes_data;
pub mod suite;
pub mod table;

pub use table::{ConvergenceTable, Row};
