//! The C allocator's setting for runs: glibc's mmap threshold held at its initial
//! 128 KiB. By default glibc raises the threshold each time a large block is freed (up
//! to 32 MB), after which blocks of that size come from the heap, whose fragmentation
//! added 20 to 70 MB to the level-5 peak, moving with the code's layout and the number
//! of threads. Held fixed, every block from 128 KiB up is mapped and returned whole: the
//! level-5 peak is then the memory the run holds (docs/performance.md, "Memory").
//! Rejected: a different allocator crate, which changes every allocation's cost for the
//! sake of the few large ones.

/// Holds the mmap threshold fixed; call first in `main`, before any thread starts. A
/// no-op off glibc. Returns whether the setting was taken.
pub fn hold_mmap_threshold() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallopt only sets an allocator parameter; called before other
        // threads exist.
        unsafe { libc::mallopt(libc::M_MMAP_THRESHOLD, 128 * 1024) == 1 }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

#[cfg(all(test, target_os = "linux", target_env = "gnu"))]
mod tests {
    #[test]
    fn glibc_takes_the_threshold() {
        assert!(super::hold_mmap_threshold());
    }
}
