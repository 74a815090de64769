//! Fill-reducing orderings for the sparse factorizations (docs/numerics.md, “Preconditioning and solves”).
//!
//! faer orders with AMD only; METIS nested dissection (vendored C, through
//! `metis-sys`) cuts the fill of band matrices, which are thin 3D shells with 2D-like
//! separators, and with it the cost of every factorization and preconditioner solve.

use crate::linalg::Pattern;

pub use raftsweep_contract::discretization::Ordering;

/// METIS_NodeND on the graph of a symmetric pattern (diagonal ignored); returns
/// `perm` with `perm[new] = old`. The seed is fixed, so the ordering (and with it every
/// result) is reproducible. Calls are serialized and keep the process's signal
/// handlers (see [`MetisCall`]).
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
    let call = MetisCall::enter();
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
    drop(call);
    assert_eq!(
        status,
        metis_sys::rstatus_et_METIS_OK,
        "METIS_NodeND failed"
    );
    perm.into_iter().map(|v| v as u32).collect()
}

/// One METIS call at a time, with the process's SIGTERM and SIGABRT handlers as they
/// were before it.
///
/// Every METIS API function runs GKlib's `gk_sigtrap`: it installs a process-wide
/// handler for SIGTERM and SIGABRT that `longjmp`s to a jump buffer of the calling
/// thread, and on return restores the handler it saved in a *thread-local*. Two calls
/// on two threads (two runs of one worker, or the server's in-process workers)
/// interleave those saves, leave GKlib's handler installed for good, and the next
/// SIGTERM (a graceful shutdown) jumps through another thread's stale buffer: a
/// segmentation fault instead of a release of the runs. Concurrent calls also share
/// METIS's process-global random generator, so the same graph got different orderings
/// (and a run different round-off) depending on what ran beside it. Hence a
/// process-wide lock, and
/// the dispositions saved and restored with `sigaction` (flags and mask included, which
/// GKlib's `signal` calls drop). A SIGTERM that arrives during the call itself (tens of
/// milliseconds, once per pattern at a run's start) would still meet GKlib's handler, so
/// every binary that runs the solver blocks SIGTERM and SIGINT in every thread and
/// takes them with `sigwait` (`signals`). Rejected: AMD only, which costs
/// the factorizations the fill that nested dissection saves (docs/numerics.md,
/// "Preconditioning and solves").
struct MetisCall {
    _lock: std::sync::MutexGuard<'static, ()>,
    #[cfg(unix)]
    saved: [(libc::c_int, libc::sigaction); 2],
}

static METIS_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

impl MetisCall {
    fn enter() -> Self {
        // A panic inside a previous call poisons nothing that matters: the lock guards
        // no data, only the order of calls.
        let lock = METIS_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        Self {
            _lock: lock,
            #[cfg(unix)]
            saved: [libc::SIGTERM, libc::SIGABRT].map(|sig| (sig, current_action(sig))),
        }
    }
}

/// The disposition of `sig`, read without changing it.
#[cfg(unix)]
fn current_action(sig: libc::c_int) -> libc::sigaction {
    // SAFETY: a zeroed sigaction is a valid out-parameter; a null `act` only reads.
    unsafe {
        let mut old: libc::sigaction = std::mem::zeroed();
        libc::sigaction(sig, std::ptr::null(), &mut old);
        old
    }
}

impl Drop for MetisCall {
    fn drop(&mut self) {
        #[cfg(unix)]
        for (sig, action) in &self.saved {
            // SAFETY: `action` was read by sigaction for this signal and is reinstated
            // unchanged.
            unsafe {
                libc::sigaction(*sig, action, std::ptr::null_mut());
            }
        }
    }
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

    extern "C" fn on_term(_: libc::c_int) {}

    /// Concurrent METIS calls give the ordering of a lone call and leave the SIGTERM
    /// handler that was installed before them (without the lock, both failed within a
    /// few rounds).
    #[test]
    fn concurrent_nested_dissections_keep_the_sigterm_handler() {
        let fe = SurfaceP1::new(3, Sphere::unit());
        let pattern = &fe.assembler.pattern;
        // Other tests of this binary order patterns too: install and read the handler
        // under the lock, when no METIS call is in flight.
        let handler = || {
            let _quiet = METIS_LOCK.lock().unwrap_or_else(|e| e.into_inner());
            current_action(libc::SIGTERM).sa_sigaction
        };
        {
            let _quiet = METIS_LOCK.lock().unwrap_or_else(|e| e.into_inner());
            // SAFETY: installs a handler that does nothing; the test process is not sent
            // SIGTERM.
            unsafe {
                let mut act: libc::sigaction = std::mem::zeroed();
                act.sa_sigaction = on_term as extern "C" fn(libc::c_int) as usize;
                libc::sigaction(libc::SIGTERM, &act, std::ptr::null_mut());
            }
        }
        let expected = nested_dissection(pattern);
        for _ in 0..20 {
            std::thread::scope(|s| {
                let runs: Vec<_> = (0..4)
                    .map(|_| s.spawn(|| nested_dissection(pattern)))
                    .collect();
                for r in runs {
                    assert_eq!(r.join().expect("METIS thread"), expected);
                }
            });
            assert_eq!(
                handler(),
                on_term as extern "C" fn(libc::c_int) as usize,
                "the SIGTERM handler was replaced"
            );
        }
    }
}
