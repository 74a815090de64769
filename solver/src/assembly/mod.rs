//! Assembly of trace FE forms into sparse matrices with a fixed pattern.
//!
//! `local` holds the per-tet kernels (they see one tet's cached cut geometry and fill a
//! 4×4 buffer); `global` builds the pattern once and scatters local buffers into it in
//! parallel, colour by colour (cells of one parity colour share no vertex, so writes
//! never race).

pub mod global;
pub mod local;
pub mod p2;

pub use global::{Assembler, Pattern, SparseMatrix};
