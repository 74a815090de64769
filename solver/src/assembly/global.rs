//! Element coupling patterns, scatter maps and colour-parallel assembly into the fixed
//! patterns of `linalg::sparse`.

use crate::linalg::{Pattern, SparseMatrix, deterministic_sum};
use crate::mesh::BandMesh;
use crate::space::DofMap;
use rayon::prelude::*;
use std::sync::Arc;

/// The coupling pattern of a space with `N` DOFs per tet ((i, j) is present iff some
/// active tet holds both) and its scatter map: `scatter[N² t + N i + j]` is the index
/// into the values of entry (dof_i, dof_j) of tet t, so refilling values is a pure
/// scatter with no search.
fn element_pattern<const N: usize, D: DofMap<N>>(space: &D, n_tets: usize) -> (Pattern, Vec<u32>) {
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
                    let col =
                        &row_idx[col_ptr[j as usize] as usize..col_ptr[j as usize + 1] as usize];
                    let k = col.binary_search(&i).expect("entry in pattern");
                    s[N * a + b] = col_ptr[j as usize] + k as u32;
                }
            }
            s
        })
        .collect();
    (Pattern::from_csc(n, col_ptr, row_idx), scatter)
}

/// Parallel, colour-by-colour scatter of per-tet kernels into a fixed pattern.
pub struct Assembler<const N: usize = 4> {
    pub pattern: Arc<Pattern>,
    /// Per tet, the position in the values of each local (i, j) entry.
    scatter: Vec<u32>,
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
        let (pattern, scatter) = element_pattern(space, mesh.n_tets());
        let dofs = (0..mesh.n_tets()).map(|t| space.tet_dofs(t)).collect();
        Self {
            pattern: Arc::new(pattern),
            scatter,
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

    /// `scatter()[N² t + N i + j]`: position in the values of local entry (i, j) of tet t.
    ///
    /// # Panics
    /// After [`Self::release_scatter`] until [`Self::rebuild_scatter`].
    pub fn scatter(&self) -> &[u32] {
        assert!(self.has_maps(), "the scatter map was released");
        &self.scatter
    }

    /// Frees the scatter map (N² indices per tet; for the Stokes system the largest map
    /// of the set-up) and the element pattern (kept as an empty pattern of as many
    /// columns) for a caller that assembles through maps of its own from then on.
    pub fn release_scatter(&mut self) {
        if self.scatter.is_empty() {
            return;
        }
        self.scatter = Vec::new();
        let n = self.pattern.n;
        self.pattern = Arc::new(Pattern::empty(n));
    }

    /// Makes the element pattern and the scatter map again after
    /// [`Self::release_scatter`] (`space` the one this assembler was made for).
    pub fn rebuild_scatter<D: DofMap<N>>(&mut self, space: &D) {
        if self.scatter.is_empty() && !self.dofs.is_empty() {
            let (pattern, scatter) = element_pattern(space, self.dofs.len());
            self.pattern = Arc::new(pattern);
            self.scatter = scatter;
        }
    }

    /// Whether the pattern and scatter map are present (not released).
    pub fn has_maps(&self) -> bool {
        !self.scatter.is_empty() || self.dofs.is_empty()
    }

    pub fn new_matrix(&self) -> SparseMatrix {
        SparseMatrix::zeros(self.pattern.clone())
    }

    /// Runs `f(t)` for every tet, cells of one colour in parallel, so that `f` may write
    /// to entries touching the tet's DOFs without races.
    pub(crate) fn for_each_tet_coloured(&self, f: impl Fn(usize) + Sync) {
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
        let scatter = self.scatter();
        self.for_each_tet_coloured(|t| {
            let mut local = [[0.0; N]; N];
            kernel(t, &mut local);
            let s = &scatter[t * N * N..(t + 1) * N * N];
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
        unsafe { self.add_matrix_and_vector(&mut a.values, self.scatter(), b, kernel) };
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
        deterministic_sum(self.n_tets(), kernel)
    }
}
