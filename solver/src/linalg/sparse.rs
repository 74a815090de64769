//! Compressed sparse column storage with a fixed pattern (docs/numerics.md, “Preconditioning and solves”: a matrix keeps
//! one pattern for the whole run).
//!
//! A 4 × 4 symmetric matrix with entries (0,0), (1,0), (0,1), (1,1), (2,2), (3,2),
//! (2,3), (3,3) is stored column by column, rows sorted inside a column:
//!
//! ```text
//! col_ptr = [0, 2, 4, 6, 8]
//! row_idx = [0, 1,  0, 1,  2, 3,  2, 3]
//! values  = [a, b,  b, c,  d, e,  e, f]
//! ```
//!
//! Both triangles are stored, so column j is also row j and a product is one
//! independent dot product per output entry. [`BlockPattern`] derives the patterns of
//! coupled systems (interleaved unknowns, Lagrange multipliers) from an element pattern
//! and remembers where every element entry went, so refilling values is a scatter.

use super::reduce::deterministic_sum;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use rayon::prelude::*;
use std::ops::Range;
use std::sync::Arc;

/// A square CSC pattern, rows sorted inside each column.
#[derive(Debug)]
pub struct Pattern {
    pub n: usize,
    pub col_ptr: Vec<u32>,
    pub row_idx: Vec<u32>,
}

impl Pattern {
    /// A pattern given as CSC arrays.
    pub fn from_csc(n: usize, col_ptr: Vec<u32>, row_idx: Vec<u32>) -> Self {
        Self {
            n,
            col_ptr,
            row_idx,
        }
    }

    /// n columns and no entries (a released pattern that keeps its size).
    pub fn empty(n: usize) -> Self {
        Self::from_csc(n, vec![0; n + 1], Vec::new())
    }

    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// Index of entry (i, j) in the values, if present.
    pub fn find(&self, i: usize, j: usize) -> Option<usize> {
        let (s, e) = (self.col_ptr[j] as usize, self.col_ptr[j + 1] as usize);
        self.row_idx[s..e]
            .binary_search(&(i as u32))
            .ok()
            .map(|k| s + k)
    }

    pub fn symbolic(&self) -> SymbolicSparseColMatRef<'_, u32> {
        SymbolicSparseColMatRef::new_checked(self.n, self.n, &self.col_ptr, None, &self.row_idx)
    }
}

/// The pattern of a coupled system derived from a base pattern P (n × n):
///
/// - every entry (i, j) of P becomes a dense b × b block, rows b·i + r of columns
///   b·j + s (r, s < b): unknowns interleaved per node, as (c, μ) in `model::ch`;
/// - then one bordering row and column per range in `borders` (Lagrange multipliers,
///   as in `model::stokes`): border m is unknown b·n + m, couples to the block
///   unknowns in `borders[m]` and has a diagonal entry.
///
/// Layout (what the models rely on): a block column holds its block rows in base
/// order, then the rows of the borders that contain it, in border order; border
/// column m holds the rows of its range, then its diagonal.
pub struct BlockPattern {
    pub pattern: Pattern,
    /// b, the block size.
    pub block: usize,
    /// Position in the values of block entry (r, s) of base entry k, at index
    /// b²·k + b·s + r.
    pub block_entry: Vec<u32>,
}

impl BlockPattern {
    pub fn new(base: &Pattern, block: usize, borders: &[Range<usize>]) -> Self {
        let (n, b) = (base.n, block);
        let n_block = b * n;
        let n_total = n_block + borders.len();
        let border_nnz: usize = borders.iter().map(|r| 2 * r.len() + 1).sum();
        let mut col_ptr = Vec::with_capacity(n_total + 1);
        let mut row_idx = Vec::with_capacity(b * b * base.nnz() + border_nnz);
        let mut block_entry = vec![0u32; b * b * base.nnz()];
        col_ptr.push(0u32);
        for j in 0..n {
            let (start, end) = (base.col_ptr[j] as usize, base.col_ptr[j + 1] as usize);
            for s in 0..b {
                for k in start..end {
                    let i = base.row_idx[k] as usize;
                    for r in 0..b {
                        block_entry[b * b * k + b * s + r] = row_idx.len() as u32;
                        row_idx.push((b * i + r) as u32);
                    }
                }
                let column = b * j + s;
                for (m, range) in borders.iter().enumerate() {
                    if range.contains(&column) {
                        row_idx.push((n_block + m) as u32);
                    }
                }
                col_ptr.push(row_idx.len() as u32);
            }
        }
        for (m, range) in borders.iter().enumerate() {
            row_idx.extend(range.clone().map(|i| i as u32));
            row_idx.push((n_block + m) as u32);
            col_ptr.push(row_idx.len() as u32);
        }
        Self {
            pattern: Pattern::from_csc(n_total, col_ptr, row_idx),
            block,
            block_entry,
        }
    }

    /// Positions of the b² block entries of base entry k (index b·s + r).
    pub fn blocks(&self) -> std::slice::ChunksExact<'_, u32> {
        self.block_entry.chunks_exact(self.block * self.block)
    }
}

/// A sparse matrix: shared pattern plus values.
#[derive(Clone, Debug)]
pub struct SparseMatrix {
    pub pattern: Arc<Pattern>,
    pub values: Vec<f64>,
}

impl SparseMatrix {
    pub fn zeros(pattern: Arc<Pattern>) -> Self {
        let values = vec![0.0; pattern.nnz()];
        Self { pattern, values }
    }

    pub fn n(&self) -> usize {
        self.pattern.n
    }

    pub fn as_faer(&self) -> SparseColMatRef<'_, u32, f64> {
        SparseColMatRef::new(self.pattern.symbolic(), &self.values)
    }

    /// y = A x for a symmetric A: column j of the CSC storage is row j, so every output
    /// entry is an independent dot product (parallel, no write conflicts).
    pub fn mul_symmetric(&self, x: &[f64], y: &mut [f64]) {
        let p = &*self.pattern;
        y.par_iter_mut()
            .with_min_len(1024)
            .enumerate()
            .for_each(|(j, yj)| {
                let (s, e) = (p.col_ptr[j] as usize, p.col_ptr[j + 1] as usize);
                let mut acc = 0.0;
                for k in s..e {
                    acc += self.values[k] * x[p.row_idx[k] as usize];
                }
                *yj = acc;
            });
    }

    /// xᵀ A x for symmetric A.
    pub fn quadratic_form(&self, x: &[f64]) -> f64 {
        let p = &*self.pattern;
        deterministic_sum(p.n, |j| {
            let (s, e) = (p.col_ptr[j] as usize, p.col_ptr[j + 1] as usize);
            let mut acc = 0.0;
            for k in s..e {
                acc += self.values[k] * x[p.row_idx[k] as usize];
            }
            acc * x[j]
        })
    }

    /// Entry (i, j), zero outside the pattern.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.pattern.find(i, j).map_or(0.0, |k| self.values[k])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pattern of a path graph on n nodes (tridiagonal).
    fn path(n: usize) -> Pattern {
        let mut col_ptr = vec![0u32];
        let mut row_idx = vec![];
        for j in 0..n {
            row_idx.extend((j.saturating_sub(1)..(j + 2).min(n)).map(|i| i as u32));
            col_ptr.push(row_idx.len() as u32);
        }
        Pattern::from_csc(n, col_ptr, row_idx)
    }

    /// Every block entry lands on its own (row, column), and the borders couple
    /// exactly their ranges.
    #[test]
    fn a_block_pattern_places_every_block_entry_and_border_where_it_belongs() {
        let base = path(5);
        let bp = BlockPattern::new(&base, 2, &[0..4, 6..10]);
        let p = &bp.pattern;
        assert_eq!(p.n, 12);
        for j in 0..base.n {
            for k in base.col_ptr[j] as usize..base.col_ptr[j + 1] as usize {
                let i = base.row_idx[k] as usize;
                for (rs, &pos) in bp.blocks().nth(k).unwrap().iter().enumerate() {
                    let (r, s) = (rs % 2, rs / 2);
                    assert_eq!(p.find(2 * i + r, 2 * j + s), Some(pos as usize));
                }
            }
        }
        for (m, range) in [0..4, 6..10].into_iter().enumerate() {
            for i in 0..10 {
                let coupled = range.contains(&i);
                assert_eq!(p.find(i, 10 + m).is_some(), coupled);
                assert_eq!(p.find(10 + m, i).is_some(), coupled);
            }
            assert!(p.find(10 + m, 10 + m).is_some());
        }
        assert_eq!(p.nnz(), 4 * base.nnz() + 2 * (2 * 4 + 1));
    }
}
