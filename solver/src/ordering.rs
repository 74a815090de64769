//! Fill-reducing orderings for the sparse factorizations (solver.md §7).
//!
//! faer orders with AMD only; METIS nested dissection (vendored C, through
//! `metis-sys`) cuts the fill of band matrices, which are thin 3D shells with 2D-like
//! separators, and with it the cost of every factorization and preconditioner solve.

use crate::linalg::Pattern;

pub use raftsweep_contract::discretization::Ordering;

/// METIS_NodeND on the graph of a symmetric pattern (diagonal ignored); returns
/// `perm` with `perm[new] = old`. The seed is fixed, so the ordering (and with it every
/// result) is reproducible.
pub fn nested_dissection(p: &Pattern) -> Vec<u32> {
    let n = p.n;
    let mut xadj: Vec<i32> = Vec::with_capacity(n + 1);
    let mut adjncy: Vec<i32> = Vec::with_capacity(p.nnz());
    xadj.push(0);
    for j in 0..n {
        for k in p.col_ptr[j] as usize..p.col_ptr[j + 1] as usize {
            let i = p.row_idx[k] as usize;
            if i != j {
                adjncy.push(i as i32);
            }
        }
        xadj.push(adjncy.len() as i32);
    }
    let mut nvtxs = n as i32;
    let mut options = [0i32; metis_sys::METIS_NOPTIONS as usize];
    let mut perm = vec![0i32; n];
    let mut iperm = vec![0i32; n];
    // SAFETY: METIS reads the CSR graph (xadj of length n+1, adjncy of length xadj[n])
    // and writes n entries into perm and iperm; all buffers have those sizes.
    let status = unsafe {
        metis_sys::METIS_SetDefaultOptions(options.as_mut_ptr());
        options[metis_sys::moptions_et_METIS_OPTION_SEED as usize] = 1;
        options[metis_sys::moptions_et_METIS_OPTION_NUMBERING as usize] = 0;
        metis_sys::METIS_NodeND(
            &mut nvtxs,
            xadj.as_mut_ptr(),
            adjncy.as_mut_ptr(),
            std::ptr::null_mut(),
            options.as_mut_ptr(),
            perm.as_mut_ptr(),
            iperm.as_mut_ptr(),
        )
    };
    assert_eq!(
        status,
        metis_sys::rstatus_et_METIS_OK,
        "METIS_NodeND failed"
    );
    perm.into_iter().map(|v| v as u32).collect()
}

/// AMD (faer) on a symmetric pattern; `perm[new] = old`.
pub fn amd(p: &Pattern) -> Vec<u32> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    let n = p.n;
    let mut perm = vec![0u32; n];
    let mut inv = vec![0u32; n];
    let mut buf = MemBuffer::new(faer::sparse::linalg::amd::order_scratch::<u32>(n, p.nnz()));
    faer::sparse::linalg::amd::order(
        &mut perm,
        &mut inv,
        p.symbolic(),
        Default::default(),
        MemStack::new(&mut buf),
    )
    .expect("AMD ordering");
    perm
}

/// The ordering of a pattern by the chosen method.
pub fn order(p: &Pattern, method: Ordering) -> Vec<u32> {
    match method {
        Ordering::Amd => amd(p),
        Ordering::NestedDissection => nested_dissection(p),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::discretization::SurfaceP1;
    use crate::levelset::Sphere;

    #[test]
    fn both_orderings_are_permutations() {
        let fe = SurfaceP1::new(3, Sphere::unit());
        for m in [Ordering::Amd, Ordering::NestedDissection] {
            let mut p = order(&fe.assembler.pattern, m);
            p.sort_unstable();
            assert!(p.iter().enumerate().all(|(i, &v)| v as usize == i), "{m:?}");
        }
    }
}
