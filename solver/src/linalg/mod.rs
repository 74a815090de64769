//! Sparse linear algebra on fixed patterns (docs/numerics.md, “Preconditioning and solves”), one concept per file:
//!
//! - [`sparse`]: CSC patterns and matrices, and the block patterns of coupled systems;
//! - [`factor`]: [`SymmetricFactor`], faer's supernodal Cholesky machinery with the
//!   symbolic analysis done once per pattern and numeric refactorization ($LL^\top$ or
//!   $LDL^\top$) whenever the values change; solves and refactorizations never allocate;
//! - [`gmres`]: restarted, right-preconditioned [`Gmres`] with a preallocated Krylov
//!   basis, used with a stale factorization as preconditioner;
//! - [`renewal`]: when to renew such a stale factorization;
//! - [`reduce`]: deterministic reductions, summed in fixed chunks so that results do not
//!   depend on the number of threads (docs/verification.md, determinism).
//!
//! Nothing here knows about meshes or elements: `assembly` fills these matrices.

pub mod factor;
pub mod gmres;
pub mod reduce;
pub mod renewal;
pub mod sparse;

pub use factor::{FactorError, Precision, SolveScratch, SymmetricFactor};
pub use gmres::{Gmres, SolveStats};
pub use reduce::{axpy, deterministic_sum, dot, norm};
pub use renewal::{FactorRenewal, factorization_price};
pub use sparse::{BlockPattern, Pattern, SparseMatrix};

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::sync::Arc;

    /// The 1D Laplacian plus identity on a path graph, as a pattern.
    pub(crate) fn path_matrix(n: usize, diag: f64) -> SparseMatrix {
        let mut col_ptr = vec![0u32];
        let mut row_idx = vec![];
        let mut values = vec![];
        for j in 0..n {
            for i in j.saturating_sub(1)..(j + 2).min(n) {
                row_idx.push(i as u32);
                values.push(if i == j { diag } else { -1.0 });
            }
            col_ptr.push(row_idx.len() as u32);
        }
        let pattern = Arc::new(Pattern::from_csc(n, col_ptr, row_idx));
        SparseMatrix { pattern, values }
    }

    /// max_i |a_i − b_i|.
    pub(crate) fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    }
}
