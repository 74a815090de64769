//! Assembly of trace FE forms into sparse matrices with a fixed pattern.
//!
//! The kernels see one tet's cached cut geometry and fill a caller-provided buffer:
//! `local` the P1 forms (4×4), `p2` the scalar P2 forms (10×10), `stokes` the
//! Taylor–Hood forms of the surface Stokes problem (34×34). `global` builds the pattern
//! once and scatters local buffers into it in parallel, colour by colour (cells of one
//! parity colour share no vertex, so writes never race).

pub mod global;
pub mod local;
pub mod p2;
pub mod stokes;

pub use global::Assembler;
