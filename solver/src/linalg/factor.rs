//! Sparse symmetric factorizations on a fixed pattern, the faer way: symbolic analysis
//! (ordering, elimination tree, supernodes) once per pattern, numeric refactorization
//! ($LL^\top$ or $LDL^\top$) whenever the values change, solves with workspace sized at
//! construction, so that neither solves nor refactorizations allocate.
//!
//! The numeric factorization reads A's triangle in the factor's ordering. That permuted
//! triangle's pattern is made once, with the position in A of each of its entries, and
//! each refactorization only gathers the values into it (in the factor's precision).
//! Rejected: faer's one-call numeric factorization, which permutes the whole of A into
//! its workspace at every call, values and indices, and so holds a second copy of A
//! beside the factor at the run's peak of memory (docs/performance.md, “Memory”).

use super::sparse::SparseMatrix;
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::ldlt::factor::LdltRegularization;
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LdltRef, LltRef, SymbolicCholesky, SymbolicCholeskyRaw,
    SymmetricOrdering, factorize_symbolic_cholesky, simplicial, supernodal,
};
use faer::sparse::utils::{permute_self_adjoint_scratch, permute_self_adjoint_to_unsorted};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::traits::RealField;
use faer::{Conj, MatMut, Par, Side};

/// Why a factorization failed, and where.
#[derive(Debug, thiserror::Error)]
pub enum FactorError {
    #[error("matrix is not positive definite (pivot {index})")]
    NotPositive { index: usize },
    #[error("zero pivot at {index} in LDLᵀ")]
    ZeroPivot { index: usize },
    #[error("symbolic analysis failed: {0}")]
    Symbolic(String),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    None,
    Llt,
    Ldlt,
}

pub use raftsweep_contract::discretization::Precision;

/// A symbolic Cholesky analysis of one pattern plus the numeric values of its latest
/// factorization.
pub struct SymmetricFactor {
    symbolic: SymbolicCholesky<u32>,
    /// The factor in f64 (empty in single precision).
    values: Vec<f64>,
    /// The factor in f32 (empty in double precision).
    values32: Vec<f32>,
    /// A's triangle in the factor's ordering, as the numeric factorization reads it.
    permuted: Permuted,
    /// Its values in the factor's precision, gathered from A at each refactorization.
    matrix64: Vec<f64>,
    matrix32: Vec<f32>,
    precision: Precision,
    kind: Kind,
    /// Expected pivot signs, in the permuted order, for LDLᵀ of quasi-definite
    /// matrices (faer's dynamic regularization fixes a pivot of the wrong sign or size).
    signs: Option<Vec<i8>>,
    buffer: MemBuffer,
    own_scratch: Option<SolveScratch>,
    par: Par,
    pub n_factorizations: usize,
}

impl SymmetricFactor {
    /// Symbolic analysis with faer's AMD ordering, or a caller-supplied permutation
    /// (`perm[new] = old`); solves in f64.
    pub fn new(
        pattern: SymbolicSparseColMatRef<'_, u32>,
        perm: Option<&[u32]>,
        par: Par,
    ) -> Result<Self, FactorError> {
        Self::with_precision(pattern, perm, par, Precision::Double)
    }

    /// As [`Self::new`], factoring and solving in the given precision. In single
    /// precision the factor is computed in f32: a third of the memory of an f64 factor
    /// with an f32 copy for the solves, and a third to a half less factorization time
    /// (the supernodal updates at twice the SIMD width). Rejected: that rounded copy, which
    /// holds both factors (docs/numerics.md, “Preconditioning and solves”).
    pub fn with_precision(
        pattern: SymbolicSparseColMatRef<'_, u32>,
        perm: Option<&[u32]>,
        par: Par,
        precision: Precision,
    ) -> Result<Self, FactorError> {
        let single = precision == Precision::Single;
        let n = pattern.nrows();
        let inv: Vec<u32>;
        let ordering = match perm {
            None => SymmetricOrdering::Amd,
            Some(p) => {
                let mut v = vec![0u32; n];
                for (new, &old) in p.iter().enumerate() {
                    v[old as usize] = new as u32;
                }
                inv = v;
                SymmetricOrdering::Custom(faer::perm::PermRef::new_checked(p, &inv, n))
            }
        };
        let symbolic = factorize_symbolic_cholesky(
            pattern,
            Side::Lower,
            ordering,
            CholeskySymbolicParams::default(),
        )
        .map_err(|e| FactorError::Symbolic(format!("{e:?}")))?;
        let req = if single {
            numeric_scratch::<f32>(&symbolic, par)
        } else {
            numeric_scratch::<f64>(&symbolic, par)
        };
        let permuted = Permuted::new(pattern, &symbolic);
        let len = symbolic.len_val();
        let mut this = Self {
            symbolic,
            values: if single { vec![] } else { vec![0.0; len] },
            values32: if single { vec![0.0; len] } else { vec![] },
            matrix64: if single {
                vec![]
            } else {
                vec![0.0; permuted.from.len()]
            },
            matrix32: if single {
                vec![0.0; permuted.from.len()]
            } else {
                vec![]
            },
            permuted,
            precision,
            kind: Kind::None,
            signs: None,
            buffer: MemBuffer::new(req),
            own_scratch: None,
            par,
            n_factorizations: 0,
        };
        this.own_scratch = Some(this.new_scratch());
        Ok(this)
    }

    pub fn n(&self) -> usize {
        self.symbolic.nrows()
    }

    /// Nonzeros of the factor L.
    pub fn factor_nnz(&self) -> usize {
        self.symbolic.len_val()
    }

    /// Floating-point operations of one numeric factorization and of one solve, from
    /// the symbolic structure alone: per supernode of w columns with r rows below its
    /// diagonal block, w³/3 + r w² + r² w to factor it and update its ancestors, and
    /// 2 w² + 4 r w to apply it forward and backward (simplicial: c² and 4c per
    /// column of c nonzeros). Deterministic, unlike timers, so decisions taken from
    /// them do not depend on the machine's load.
    pub fn flops(&self) -> (f64, f64) {
        let (mut factor, mut solve) = (0.0, 0.0);
        match self.symbolic.raw() {
            SymbolicCholeskyRaw::Supernodal(sn) => {
                let rows = sn.col_ptr_for_row_idx();
                for (s, (b, e)) in sn
                    .supernode_begin()
                    .iter()
                    .zip(sn.supernode_end())
                    .enumerate()
                {
                    let w = (e - b) as f64;
                    let r = (rows[s + 1] - rows[s]) as f64;
                    factor += w * w * w / 3.0 + r * w * w + r * r * w;
                    solve += 2.0 * w * w + 4.0 * r * w;
                }
            }
            SymbolicCholeskyRaw::Simplicial(sp) => {
                for c in sp.col_ptr().windows(2) {
                    let c = (c[1] - c[0]) as f64;
                    factor += c * c;
                    solve += 4.0 * c;
                }
            }
        }
        (factor, solve)
    }

    /// Numeric $A = LL^\top$ (A symmetric positive definite; lower triangle read).
    pub fn refactor_llt(&mut self, a: &SparseMatrix) -> Result<(), FactorError> {
        self.refactor(a, Numeric::Llt)
    }

    /// Numeric $A = LDL^\top$ without pivoting. `signs[i]` (in the original numbering)
    /// gives the expected sign of pivot i for a quasi-definite A; pivots of the wrong sign
    /// or below `epsilon` in magnitude are replaced by ±`delta`.
    pub fn refactor_ldlt(
        &mut self,
        a: &SparseMatrix,
        signs: Option<&[i8]>,
        epsilon: f64,
        delta: f64,
    ) -> Result<(), FactorError> {
        self.signs = signs.map(|s| match self.symbolic.perm() {
            Some(p) => p.arrays().0.iter().map(|&old| s[old as usize]).collect(),
            None => s.to_vec(),
        });
        self.refactor(a, Numeric::Ldlt { epsilon, delta })
    }

    /// The numeric factorization in the factor's precision, of A's values gathered into
    /// the permuted triangle.
    fn refactor(&mut self, a: &SparseMatrix, how: Numeric) -> Result<(), FactorError> {
        assert_eq!(
            a.values.len(),
            self.permuted.a_nnz,
            "matrix of another pattern"
        );
        self.kind = Kind::None;
        let stack = MemStack::new(&mut self.buffer);
        let signs = self.signs.as_deref();
        let p = &self.permuted;
        match self.precision {
            Precision::Single => {
                p.gather(&a.values, &mut self.matrix32, |v| v as f32);
                factor_numeric(
                    &self.symbolic,
                    &mut self.values32,
                    p.matrix(&self.matrix32),
                    how,
                    signs,
                    |v| v as f32,
                    self.par,
                    stack,
                )
            }
            Precision::Double => {
                p.gather(&a.values, &mut self.matrix64, |v| v);
                factor_numeric(
                    &self.symbolic,
                    &mut self.values,
                    p.matrix(&self.matrix64),
                    how,
                    signs,
                    |v| v,
                    self.par,
                    stack,
                )
            }
        }?;
        self.kind = match how {
            Numeric::Llt => Kind::Llt,
            Numeric::Ldlt { .. } => Kind::Ldlt,
        };
        self.n_factorizations += 1;
        Ok(())
    }

    /// Workspace for [`Self::solve_with`], so that several threads can solve with one
    /// factorization at the same time.
    pub fn new_scratch(&self) -> SolveScratch {
        let buffer = match self.precision {
            Precision::Double => self.symbolic.solve_in_place_scratch::<f64>(1, self.par),
            Precision::Single => self.symbolic.solve_in_place_scratch::<f32>(1, self.par),
        };
        let x32 = match self.precision {
            Precision::Double => vec![],
            Precision::Single => vec![0.0; self.n()],
        };
        SolveScratch {
            buffer: MemBuffer::new(buffer),
            x32,
        }
    }

    /// x ← A⁻¹ x with caller-owned workspace (shared factor, read-only).
    ///
    /// # Panics
    /// If nothing has been factorized yet or `x` has the wrong length.
    pub fn solve_with(&self, x: &mut [f64], scratch: &mut SolveScratch) {
        assert_eq!(x.len(), self.n());
        let n = self.n();
        let stack = MemStack::new(&mut scratch.buffer);
        match self.precision {
            Precision::Double => {
                let rhs = MatMut::from_column_major_slice_mut(x, n, 1);
                match self.kind {
                    Kind::Llt => LltRef::new(&self.symbolic, &self.values)
                        .solve_in_place_with_conj(Conj::No, rhs, self.par, stack),
                    Kind::Ldlt => LdltRef::new(&self.symbolic, &self.values)
                        .solve_in_place_with_conj(Conj::No, rhs, self.par, stack),
                    Kind::None => panic!("solve before a successful factorization"),
                }
            }
            Precision::Single => {
                for (d, s) in scratch.x32.iter_mut().zip(x.iter()) {
                    *d = *s as f32;
                }
                let rhs = MatMut::from_column_major_slice_mut(&mut scratch.x32, n, 1);
                match self.kind {
                    Kind::Llt => LltRef::new(&self.symbolic, &self.values32)
                        .solve_in_place_with_conj(Conj::No, rhs, self.par, stack),
                    Kind::Ldlt => LdltRef::new(&self.symbolic, &self.values32)
                        .solve_in_place_with_conj(Conj::No, rhs, self.par, stack),
                    Kind::None => panic!("solve before a successful factorization"),
                }
                for (d, s) in x.iter_mut().zip(&scratch.x32) {
                    *d = f64::from(*s);
                }
            }
        }
    }

    /// x ← A⁻¹ x with the factor's own workspace.
    pub fn solve_in_place(&mut self, x: &mut [f64]) {
        let mut scratch = self.own_scratch.take().expect("own scratch present");
        self.solve_with(x, &mut scratch);
        self.own_scratch = Some(scratch);
    }
}

/// What a numeric factorization computes: LLᵀ, or LDLᵀ with faer's dynamic
/// regularization (pivots below `epsilon` or of the wrong expected sign become ±`delta`).
#[derive(Clone, Copy)]
enum Numeric {
    Llt,
    Ldlt { epsilon: f64, delta: f64 },
}

/// A's triangle in the factor's ordering (lower for a supernodal factor, upper for a
/// simplicial one, as faer's numeric factorizations read them), with the position in A's
/// values of each entry.
struct Permuted {
    n: usize,
    a_nnz: usize,
    col_ptr: Vec<u32>,
    row_idx: Vec<u32>,
    from: Vec<u32>,
}

impl Permuted {
    /// Permutes A's lower triangle once with the positions as values: what lands at
    /// entry k is the position it came from (exact in f64 for any pattern below 2⁵³).
    fn new(pattern: SymbolicSparseColMatRef<'_, u32>, symbolic: &SymbolicCholesky<u32>) -> Self {
        let n = pattern.nrows();
        let a_nnz = pattern.row_idx().len();
        let positions: Vec<f64> = (0..a_nnz).map(|k| k as f64).collect();
        let a = SparseColMatRef::new(pattern, &positions);
        let identity: Vec<u32> = (0..n as u32).collect();
        let perm = symbolic
            .perm()
            .unwrap_or(faer::perm::PermRef::new_checked(&identity, &identity, n));
        let out_side = match symbolic.raw() {
            SymbolicCholeskyRaw::Supernodal(_) => Side::Lower,
            SymbolicCholeskyRaw::Simplicial(_) => Side::Upper,
        };
        let mut values = vec![0.0; a_nnz];
        let mut col_ptr = vec![0u32; n + 1];
        let mut row_idx = vec![0u32; a_nnz];
        let mut buffer = MemBuffer::new(permute_self_adjoint_scratch::<u32>(n));
        let nnz = {
            let t = permute_self_adjoint_to_unsorted(
                &mut values,
                &mut col_ptr,
                &mut row_idx,
                a,
                perm,
                Side::Lower,
                out_side,
                MemStack::new(&mut buffer),
            );
            t.compute_nnz()
        };
        row_idx.truncate(nnz);
        row_idx.shrink_to_fit();
        let from = values[..nnz].iter().map(|&v| v as u32).collect();
        Self {
            n,
            a_nnz,
            col_ptr,
            row_idx,
            from,
        }
    }

    /// `out[k] ← cast(a[from[k]])`.
    fn gather<T>(&self, a: &[f64], out: &mut [T], cast: impl Fn(f64) -> T) {
        for (o, &k) in out.iter_mut().zip(&self.from) {
            *o = cast(a[k as usize]);
        }
    }

    fn matrix<'m, T>(&'m self, values: &'m [T]) -> SparseColMatRef<'m, u32, T> {
        // SAFETY: the pattern came out of faer's permutation of a valid pattern: column
        // pointers non-decreasing and ending at the entries' count, row indices < n
        // (unsorted within a column, as faer's own factorizations take them).
        let symbolic = unsafe {
            SymbolicSparseColMatRef::new_unchecked(
                self.n,
                self.n,
                &self.col_ptr,
                None,
                &self.row_idx,
            )
        };
        SparseColMatRef::new(symbolic, values)
    }
}

/// The workspace of either numeric factorization in arithmetic T, for a matrix already
/// in the factor's ordering.
fn numeric_scratch<T: RealField>(symbolic: &SymbolicCholesky<u32>, par: Par) -> StackReq {
    match symbolic.raw() {
        SymbolicCholeskyRaw::Supernodal(sn) => StackReq::any_of(&[
            supernodal::factorize_supernodal_numeric_llt_scratch::<u32, T>(
                sn,
                par,
                Default::default(),
            ),
            supernodal::factorize_supernodal_numeric_ldlt_scratch::<u32, T>(
                sn,
                par,
                Default::default(),
            ),
        ]),
        SymbolicCholeskyRaw::Simplicial(_) => {
            simplicial::factorize_simplicial_numeric_ldlt_scratch::<u32, T>(symbolic.nrows())
        }
    }
}

/// The numeric factorization `how` into `l` of `a`, A's triangle in the factor's
/// ordering, in the arithmetic T of its values (`cast` brings the f64 regularization
/// constants to T; `signs` are in the factor's ordering).
#[allow(clippy::too_many_arguments)]
fn factor_numeric<T: RealField>(
    symbolic: &SymbolicCholesky<u32>,
    l: &mut [T],
    a: SparseColMatRef<'_, u32, T>,
    how: Numeric,
    signs: Option<&[i8]>,
    cast: impl Fn(f64) -> T,
    par: Par,
    stack: &mut MemStack,
) -> Result<(), FactorError> {
    let not_positive = |e: faer::linalg::cholesky::llt::factor::LltError| match e {
        faer::linalg::cholesky::llt::factor::LltError::NonPositivePivot { index } => {
            FactorError::NotPositive { index }
        }
    };
    let zero_pivot = |e: faer::linalg::cholesky::ldlt::factor::LdltError| match e {
        faer::linalg::cholesky::ldlt::factor::LdltError::ZeroPivot { index } => {
            FactorError::ZeroPivot { index }
        }
    };
    match (how, symbolic.raw()) {
        (Numeric::Llt, SymbolicCholeskyRaw::Supernodal(sn)) => {
            supernodal::factorize_supernodal_numeric_llt(
                l,
                a,
                LltRegularization::default(),
                sn,
                par,
                stack,
                Default::default(),
            )
            .map(|_| ())
            .map_err(not_positive)
        }
        (Numeric::Llt, SymbolicCholeskyRaw::Simplicial(sp)) => {
            simplicial::factorize_simplicial_numeric_llt(
                l,
                a,
                LltRegularization::default(),
                sp,
                stack,
            )
            .map(|_| ())
            .map_err(not_positive)
        }
        (Numeric::Ldlt { epsilon, delta }, raw) => {
            let regularization = LdltRegularization {
                dynamic_regularization_signs: signs,
                dynamic_regularization_delta: cast(delta),
                dynamic_regularization_epsilon: cast(epsilon),
            };
            match raw {
                SymbolicCholeskyRaw::Supernodal(sn) => {
                    supernodal::factorize_supernodal_numeric_ldlt(
                        l,
                        a,
                        regularization,
                        sn,
                        par,
                        stack,
                        Default::default(),
                    )
                    .map(|_| ())
                }
                SymbolicCholeskyRaw::Simplicial(sp) => {
                    simplicial::factorize_simplicial_numeric_ldlt(l, a, regularization, sp, stack)
                        .map(|_| ())
                }
            }
            .map_err(zero_pivot)
        }
    }
}

/// Solve workspace of one thread.
pub struct SolveScratch {
    buffer: MemBuffer,
    x32: Vec<f32>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::sparse::Pattern;
    use crate::linalg::tests::{max_abs_diff, path_matrix};
    use std::sync::Arc;

    /// A dense pattern costs n³/3 flops to factor and 2n² to solve; a path, O(n).
    #[test]
    fn flops_follow_the_factor_structure() {
        let n = 60;
        let col_ptr: Vec<u32> = (0..=n).map(|j| (j * n) as u32).collect();
        let row_idx: Vec<u32> = (0..n * n).map(|k| (k % n) as u32).collect();
        let dense = Pattern::from_csc(n, col_ptr, row_idx);
        let f = SymmetricFactor::new(dense.symbolic(), None, Par::Seq).unwrap();
        let (factor, solve) = f.flops();
        let nf = n as f64;
        assert!(
            (factor / (nf * nf * nf / 3.0) - 1.0).abs() < 0.05,
            "{factor}"
        );
        assert!((solve / (2.0 * nf * nf) - 1.0).abs() < 0.05, "{solve}");
        let path = path_matrix(1000, 3.0);
        let f = SymmetricFactor::new(path.pattern.symbolic(), None, Par::Seq).unwrap();
        let (factor, solve) = f.flops();
        assert!(factor > 1000.0 && factor < 10_000.0, "{factor}");
        assert!(solve > 4000.0 && solve < 20_000.0, "{solve}");
    }

    #[test]
    fn cholesky_solves_and_refactors_on_the_same_symbolic_analysis() {
        let n = 50;
        let mut a = path_matrix(n, 3.0);
        let mut f = SymmetricFactor::new(a.pattern.symbolic(), None, Par::Seq).unwrap();
        for diag in [3.0, 5.0] {
            a.values
                .iter_mut()
                .zip(path_matrix(n, diag).values)
                .for_each(|(v, w)| *v = w);
            f.refactor_llt(&a).unwrap();
            let x_true: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
            let mut b = vec![0.0; n];
            a.mul_symmetric(&x_true, &mut b);
            f.solve_in_place(&mut b);
            let err = max_abs_diff(&b, &x_true);
            assert!(err < 1e-12, "{err}");
        }
        assert_eq!(f.n_factorizations, 2);
    }

    /// In single precision the factor is computed in f32 (no f64 copy is kept) and
    /// solves to f32 accuracy; a wrong-sign pivot is still reported.
    #[test]
    fn a_single_precision_factor_is_computed_in_f32() {
        let n = 200;
        let a = path_matrix(n, 3.0);
        let mut f = SymmetricFactor::with_precision(
            a.pattern.symbolic(),
            None,
            Par::Seq,
            Precision::Single,
        )
        .unwrap();
        assert!(f.values.is_empty() && f.values32.len() == f.factor_nnz());
        f.refactor_llt(&a).unwrap();
        let x_true: Vec<f64> = (0..n).map(|i| (0.1 * i as f64).cos()).collect();
        let mut b = vec![0.0; n];
        a.mul_symmetric(&x_true, &mut b);
        f.solve_in_place(&mut b);
        let err = max_abs_diff(&b, &x_true);
        assert!(err < 1e-5 && err > 1e-12, "{err}");
        let mut bad = SymmetricFactor::with_precision(
            a.pattern.symbolic(),
            None,
            Par::Seq,
            Precision::Single,
        )
        .unwrap();
        assert!(matches!(
            bad.refactor_llt(&path_matrix(n, 1.0)),
            Err(FactorError::NotPositive { .. })
        ));
    }

    /// A quasi-definite saddle matrix [[L + I, I], [I, −I]] of a 3D grid Laplacian L on
    /// m³ nodes, node-interleaved (x_i, y_i), in CSC with both triangles.
    fn grid_saddle(m: usize) -> SparseMatrix {
        let n = m * m * m;
        let mut columns: Vec<Vec<(u32, f64)>> = vec![Vec::new(); 2 * n];
        for j in 0..n {
            let c = [j % m, (j / m) % m, j / (m * m)];
            let mut nb = vec![];
            for (axis, stride) in [1, m, m * m].into_iter().enumerate() {
                if c[axis] > 0 {
                    nb.push(j - stride);
                }
                if c[axis] + 1 < m {
                    nb.push(j + stride);
                }
            }
            let deg = nb.len() as f64;
            columns[2 * j].push((2 * j as u32, deg + 1.0));
            for &i in &nb {
                columns[2 * j].push((2 * i as u32, -1.0));
            }
            columns[2 * j].push((2 * j as u32 + 1, 1.0));
            columns[2 * j + 1].push((2 * j as u32, 1.0));
            columns[2 * j + 1].push((2 * j as u32 + 1, -1.0));
        }
        let (mut col_ptr, mut row_idx, mut values) = (vec![0u32], vec![], vec![]);
        for mut col in columns {
            col.sort_by_key(|e| e.0);
            for (i, v) in col {
                row_idx.push(i);
                values.push(v);
            }
            col_ptr.push(row_idx.len() as u32);
        }
        let pattern = Arc::new(Pattern::from_csc(2 * n, col_ptr, row_idx));
        SparseMatrix { pattern, values }
    }

    /// The numeric factorization of the gathered, permuted triangle solves a
    /// quasi-definite system, in both precisions, for a simplicial and a supernodal
    /// symbolic analysis, with the AMD ordering and the expected pivot signs.
    #[test]
    fn an_ldlt_of_the_permuted_triangle_solves() {
        let mut kinds = vec![];
        for m in [3, 16] {
            let a = grid_saddle(m);
            let n = a.pattern.n;
            let signs: Vec<i8> = (0..n).map(|i| if i % 2 == 0 { 1 } else { -1 }).collect();
            let x_true: Vec<f64> = (0..n).map(|i| (0.01 * i as f64).sin()).collect();
            let mut b = vec![0.0; n];
            a.mul_symmetric(&x_true, &mut b);
            for (precision, tol) in [(Precision::Double, 1e-10), (Precision::Single, 1e-3)] {
                let mut f = SymmetricFactor::with_precision(
                    a.pattern.symbolic(),
                    None,
                    Par::Seq,
                    precision,
                )
                .unwrap();
                kinds.push(matches!(
                    f.symbolic.raw(),
                    SymbolicCholeskyRaw::Supernodal(_)
                ));
                f.refactor_ldlt(&a, Some(&signs), 0.0, 1e-8).unwrap();
                let mut x = b.clone();
                f.solve_in_place(&mut x);
                let err = max_abs_diff(&x, &x_true);
                assert!(err < tol, "m = {m}, {precision:?}: {err}");
            }
        }
        assert_eq!(
            kinds,
            [false, false, true, true],
            "both symbolic kinds tested"
        );
    }

    #[test]
    fn a_matrix_that_is_not_positive_definite_is_reported() {
        let a = path_matrix(10, 1.0); // eigenvalues 1 − 2cos(kπ/11) < 0 for some k
        let mut f = SymmetricFactor::new(a.pattern.symbolic(), None, Par::Seq).unwrap();
        assert!(matches!(
            f.refactor_llt(&a),
            Err(FactorError::NotPositive { .. })
        ));
    }
}
