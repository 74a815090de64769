//! Global sparsity pattern, scatter maps and colour-parallel assembly.

use crate::mesh::BandMesh;
use crate::space::DofMap;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use rayon::prelude::*;
use std::sync::Arc;

/// A square CSC pattern (sorted rows per column) with, for every tet, the position of
/// each local (i, j) entry: refilling values is a pure scatter with no search.
#[derive(Debug)]
pub struct Pattern {
    pub n: usize,
    pub col_ptr: Vec<u32>,
    pub row_idx: Vec<u32>,
    /// `scatter[stride t + N i + j]` = index into the values of entry (dof_i, dof_j) of
    /// tet t, for N DOFs per tet and stride = N² (empty for patterns built otherwise).
    pub scatter: Vec<u32>,
    pub stride: usize,
}

impl Pattern {
    /// The coupling pattern of a P1 space: (i, j) is present iff some active tet holds both.
    pub fn new<const N: usize, D: DofMap<N>>(space: &D, n_tets: usize) -> Self {
        let n = space.n_dofs();
        let mut pairs: Vec<u64> = Vec::with_capacity(N * N * n_tets);
        for t in 0..n_tets {
            let d = space.tet_dofs(t);
            for &j in &d {
                for &i in &d {
                    pairs.push(((j as u64) << 32) | i as u64);
                }
            }
        }
        pairs.par_sort_unstable();
        pairs.dedup();
        let mut col_ptr = vec![0u32; n + 1];
        let mut row_idx = Vec::with_capacity(pairs.len());
        for &p in &pairs {
            col_ptr[(p >> 32) as usize + 1] += 1;
            row_idx.push(p as u32);
        }
        for j in 0..n {
            col_ptr[j + 1] += col_ptr[j];
        }
        let scatter: Vec<u32> = (0..n_tets)
            .into_par_iter()
            .flat_map_iter(|t| {
                let d = space.tet_dofs(t);
                let mut s = vec![0u32; N * N];
                for (a, &i) in d.iter().enumerate() {
                    for (b, &j) in d.iter().enumerate() {
                        let col = &row_idx
                            [col_ptr[j as usize] as usize..col_ptr[j as usize + 1] as usize];
                        let k = col.binary_search(&i).expect("entry in pattern");
                        s[N * a + b] = col_ptr[j as usize] + k as u32;
                    }
                }
                s
            })
            .collect();
        Self {
            n,
            col_ptr,
            row_idx,
            scatter,
            stride: N * N,
        }
    }

    /// A pattern given directly as CSC arrays (no per-tet scatter), e.g. block or
    /// extended systems built from an element pattern.
    pub fn from_csc(n: usize, col_ptr: Vec<u32>, row_idx: Vec<u32>) -> Self {
        Self {
            n,
            col_ptr,
            row_idx,
            scatter: vec![],
            stride: 0,
        }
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
        crate::linalg::deterministic_sum(p.n, |j| {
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

/// Parallel, colour-by-colour scatter of per-tet kernels into a fixed pattern.
pub struct Assembler<const N: usize = 4> {
    pub pattern: Arc<Pattern>,
    dofs: Vec<[u32; N]>,
    cell_start: Vec<u32>,
    colours: [Vec<u32>; 8],
}

/// A raw pointer that may cross threads; writes through it are made race-free by the
/// colouring (see [`Assembler`]).
#[derive(Clone, Copy)]
struct SharedMut(*mut f64);
unsafe impl Send for SharedMut {}
unsafe impl Sync for SharedMut {}

impl<const N: usize> Assembler<N> {
    pub fn new<D: DofMap<N>>(mesh: &BandMesh, space: &D) -> Self {
        let pattern = Arc::new(Pattern::new(space, mesh.n_tets()));
        let dofs = (0..mesh.n_tets()).map(|t| space.tet_dofs(t)).collect();
        Self {
            pattern,
            dofs,
            cell_start: mesh.cell_start.clone(),
            colours: mesh.cells_by_colour(),
        }
    }

    pub fn n_dofs(&self) -> usize {
        self.pattern.n
    }

    pub fn n_tets(&self) -> usize {
        self.dofs.len()
    }

    pub fn tet_dofs(&self, t: usize) -> [u32; N] {
        self.dofs[t]
    }

    pub fn new_matrix(&self) -> SparseMatrix {
        SparseMatrix::zeros(self.pattern.clone())
    }

    /// Runs `f(t)` for every tet, cells of one colour in parallel, so that `f` may write
    /// to entries touching the tet's DOFs without races.
    fn for_each_tet_coloured(&self, f: impl Fn(usize) + Sync) {
        for cells in &self.colours {
            cells.par_iter().with_min_len(64).for_each(|&c| {
                let (s, e) = (self.cell_start[c as usize], self.cell_start[c as usize + 1]);
                for t in s..e {
                    f(t as usize);
                }
            });
        }
    }

    /// A ← Σ_T kernel(T), where `kernel(t, &mut local)` fills the 4×4 element matrix
    /// `local[i][j]` (row i = test function, column j = trial function).
    pub fn assemble_matrix(
        &self,
        a: &mut SparseMatrix,
        kernel: impl Fn(usize, &mut [[f64; N]; N]) + Sync,
    ) {
        assert!(
            Arc::ptr_eq(&a.pattern, &self.pattern),
            "matrix from another pattern"
        );
        a.values.par_iter_mut().for_each(|v| *v = 0.0);
        let ptr = SharedMut(a.values.as_mut_ptr());
        let pattern = &*self.pattern;
        self.for_each_tet_coloured(|t| {
            let mut local = [[0.0; N]; N];
            kernel(t, &mut local);
            let s = &pattern.scatter[t * N * N..(t + 1) * N * N];
            let p = ptr;
            for i in 0..N {
                for j in 0..N {
                    // SAFETY: within one colour no two tasks touch a common DOF, hence no
                    // common (i, j) entry; `s` indexes inside `a.values` by construction.
                    unsafe { *p.0.add(s[N * i + j] as usize) += local[i][j] };
                }
            }
        });
    }

    /// A ← Σ_T and b ← Σ_T in one pass over the tets, for kernels that share their
    /// quadrature-point work (e.g. the mobility matrix and the f0' load both need c*).
    pub fn assemble_matrix_and_vector(
        &self,
        a: &mut SparseMatrix,
        b: &mut [f64],
        kernel: impl Fn(usize, &mut [[f64; N]; N], &mut [f64; N]) + Sync,
    ) {
        assert!(
            Arc::ptr_eq(&a.pattern, &self.pattern),
            "matrix from another pattern"
        );
        a.values.par_iter_mut().for_each(|v| *v = 0.0);
        b.par_iter_mut().for_each(|v| *v = 0.0);
        // SAFETY: the pattern's scatter indexes its own values, one entry per DOF pair.
        unsafe { self.add_matrix_and_vector(&mut a.values, &self.pattern.scatter, b, kernel) };
    }

    /// values += Σ_T kernel(T) and b += Σ_T, entry (i, j) of tet t going to
    /// `values[scatter[N² t + N i + j]]`: the pattern's own scatter, or a map into a
    /// larger matrix that contains this pattern (so that no copy is needed).
    ///
    /// # Panics
    /// If `scatter` or `b` has the wrong length.
    ///
    /// # Safety
    /// Every scatter index must lie inside `values` (checked in debug builds), and
    /// entries of two tets may share an index only if they couple the same DOF pair.
    pub unsafe fn add_matrix_and_vector(
        &self,
        values: &mut [f64],
        scatter: &[u32],
        b: &mut [f64],
        kernel: impl Fn(usize, &mut [[f64; N]; N], &mut [f64; N]) + Sync,
    ) {
        assert_eq!(b.len(), self.n_dofs());
        assert_eq!(scatter.len(), N * N * self.n_tets());
        debug_assert!(scatter.iter().all(|&k| (k as usize) < values.len()));
        let pa = SharedMut(values.as_mut_ptr());
        let pb = SharedMut(b.as_mut_ptr());
        self.for_each_tet_coloured(|t| {
            let (mut la, mut lb) = ([[0.0; N]; N], [0.0; N]);
            kernel(t, &mut la, &mut lb);
            let s = &scatter[t * N * N..(t + 1) * N * N];
            let (pa, pb) = (pa, pb);
            for i in 0..N {
                // SAFETY: as in `assemble_matrix`; the scatter maps distinct DOF pairs to
                // distinct entries, so the colouring keeps the writes disjoint.
                unsafe { *pb.0.add(self.dofs[t][i] as usize) += lb[i] };
                for j in 0..N {
                    unsafe { *pa.0.add(s[N * i + j] as usize) += la[i][j] };
                }
            }
        });
    }

    /// b ← Σ_T kernel(T), where `kernel(t, &mut local)` fills the 4 local entries.
    pub fn assemble_vector(&self, b: &mut [f64], kernel: impl Fn(usize, &mut [f64; N]) + Sync) {
        assert_eq!(b.len(), self.n_dofs());
        b.par_iter_mut().for_each(|v| *v = 0.0);
        let ptr = SharedMut(b.as_mut_ptr());
        self.for_each_tet_coloured(|t| {
            let mut local = [0.0; N];
            kernel(t, &mut local);
            let p = ptr;
            for (i, d) in self.dofs[t].iter().enumerate() {
                // SAFETY: as in `assemble_matrix`, colours keep DOF sets disjoint.
                unsafe { *p.0.add(*d as usize) += local[i] };
            }
        });
    }

    /// Σ_T kernel(T) for a scalar functional (energies, norms, observables); the
    /// summation order is fixed, so results do not depend on the thread count.
    pub fn integrate(&self, kernel: impl Fn(usize) -> f64 + Sync) -> f64 {
        crate::linalg::deterministic_sum(self.n_tets(), kernel)
    }
}
