//! Deterministic reductions: every sum runs over fixed chunks in a fixed order, so the
//! rounding, and with it every result, does not depend on the number of threads
//! (docs/verification.md, determinism).

use rayon::prelude::*;

const CHUNK: usize = 4096;

/// Σ_{i<n} f(i), summed in fixed chunks (parallel over chunks, sequential inside and
/// across them), so the rounding does not depend on the thread count.
pub fn deterministic_sum(n: usize, f: impl Fn(usize) -> f64 + Sync) -> f64 {
    if n <= CHUNK {
        return (0..n).map(f).sum();
    }
    let n_chunks = n.div_ceil(CHUNK);
    let partial: Vec<f64> = (0..n_chunks)
        .into_par_iter()
        .map(|c| (c * CHUNK..((c + 1) * CHUNK).min(n)).map(&f).sum())
        .collect();
    partial.iter().sum()
}

pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    deterministic_sum(a.len(), |i| a[i] * b[i])
}

pub fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// y ← y + a x
pub fn axpy(a: f64, x: &[f64], y: &mut [f64]) {
    y.par_iter_mut()
        .with_min_len(CHUNK)
        .zip(x)
        .for_each(|(y, x)| *y += a * x);
}
