//! Restarted GMRES(m), right preconditioned, with the Krylov basis grown on demand and
//! kept; used with a stale factorization as the preconditioner (docs/numerics.md,
//! “Preconditioning and solves”).

use super::reduce::{axpy, dot, norm};
use rayon::prelude::*;

/// Outcome of an iterative solve.
#[derive(Clone, Copy, Debug, Default)]
pub struct SolveStats {
    pub iterations: usize,
    pub relative_residual: f64,
    pub converged: bool,
}

/// Restarted GMRES(m), right preconditioned: solves A x = b via A P⁻¹ y = b, x = P⁻¹ y,
/// so the residual it minimises is the true one. The Krylov vectors are allocated when a
/// cycle first reaches them and kept for later solves: solves that converge in a few
/// iterations (the usual case with a fresh factor) hold a few vectors, not 2m + 1 (at
/// level 5, 30 vectors of the coupled system are 100 MB). Rejected: the whole basis up
/// front, which made it a tenth of the run's peak memory.
pub struct Gmres {
    n: usize,
    restart: usize,
    basis: Vec<Vec<f64>>,
    z: Vec<Vec<f64>>,
    h: Vec<Vec<f64>>,
    cs: Vec<f64>,
    sn: Vec<f64>,
    g: Vec<f64>,
    y: Vec<f64>,
    r: Vec<f64>,
}

impl Gmres {
    pub fn new(n: usize, restart: usize) -> Self {
        Self {
            n,
            restart,
            basis: vec![vec![0.0; n]],
            z: Vec::new(),
            h: vec![vec![0.0; restart]; restart + 1],
            cs: vec![0.0; restart],
            sn: vec![0.0; restart],
            g: vec![0.0; restart + 1],
            y: vec![0.0; restart],
            r: vec![0.0; n],
        }
    }

    /// Solves `apply(x) = b` starting from the given `x`, with `precondition(v)`
    /// replacing v by P⁻¹ v, to ‖b − A x‖ ≤ rtol ‖b‖ (or `max_iter` iterations).
    pub fn solve(
        &mut self,
        apply: impl FnMut(&[f64], &mut [f64]),
        precondition: impl FnMut(&mut [f64]),
        b: &[f64],
        x: &mut [f64],
        rtol: f64,
        max_iter: usize,
    ) -> SolveStats {
        self.solve_from(apply, precondition, b, x, None, rtol, max_iter)
    }

    /// As [`Self::solve`], given the initial residual b − A x when the caller has it
    /// (it saves one product with A).
    #[allow(clippy::too_many_arguments)]
    pub fn solve_from(
        &mut self,
        mut apply: impl FnMut(&[f64], &mut [f64]),
        mut precondition: impl FnMut(&mut [f64]),
        b: &[f64],
        x: &mut [f64],
        mut initial_residual: Option<&[f64]>,
        rtol: f64,
        max_iter: usize,
    ) -> SolveStats {
        let bnorm = norm(b).max(f64::MIN_POSITIVE);
        let mut total = 0;
        loop {
            // r = b − A x
            match initial_residual.take() {
                Some(r0) => self.r.copy_from_slice(r0),
                None => {
                    apply(x, &mut self.r);
                    self.r.par_iter_mut().zip(b).for_each(|(r, b)| *r = b - *r);
                }
            }
            let beta = norm(&self.r);
            if beta <= rtol * bnorm || total >= max_iter {
                return SolveStats {
                    iterations: total,
                    relative_residual: beta / bnorm,
                    converged: beta <= rtol * bnorm,
                };
            }
            self.basis[0]
                .par_iter_mut()
                .zip(&self.r)
                .for_each(|(v, r)| *v = r / beta);
            self.g.iter_mut().for_each(|g| *g = 0.0);
            self.g[0] = beta;
            let mut k_done = 0;
            for k in 0..self.restart {
                if total >= max_iter {
                    break;
                }
                total += 1;
                if self.z.len() == k {
                    self.z.push(vec![0.0; self.n]);
                    self.basis.push(vec![0.0; self.n]);
                }
                // z_k = P⁻¹ v_k ; w = A z_k
                let (head, tail) = self.basis.split_at_mut(k + 1);
                self.z[k].copy_from_slice(&head[k]);
                precondition(&mut self.z[k]);
                let w = &mut tail[0];
                apply(&self.z[k], w);
                // Modified Gram–Schmidt.
                for (i, vi) in head.iter().enumerate() {
                    let hik = dot(w, vi);
                    self.h[i][k] = hik;
                    axpy(-hik, vi, w);
                }
                let hk1 = norm(w);
                self.h[k + 1][k] = hk1;
                if hk1 > 0.0 {
                    w.par_iter_mut().for_each(|v| *v /= hk1);
                }
                // Apply previous Givens rotations, then a new one.
                for i in 0..k {
                    let t = self.cs[i] * self.h[i][k] + self.sn[i] * self.h[i + 1][k];
                    self.h[i + 1][k] = -self.sn[i] * self.h[i][k] + self.cs[i] * self.h[i + 1][k];
                    self.h[i][k] = t;
                }
                let (a, bb) = (self.h[k][k], self.h[k + 1][k]);
                let rho = a.hypot(bb);
                self.cs[k] = a / rho;
                self.sn[k] = bb / rho;
                self.h[k][k] = rho;
                self.h[k + 1][k] = 0.0;
                self.g[k + 1] = -self.sn[k] * self.g[k];
                self.g[k] *= self.cs[k];
                let residual = self.g[k + 1].abs();
                k_done = k + 1;
                if residual <= rtol * bnorm {
                    break;
                }
            }
            // Back substitution for y, then x += Σ y_i z_i.
            let y = &mut self.y[..k_done];
            for i in (0..k_done).rev() {
                let mut s = self.g[i];
                for j in i + 1..k_done {
                    s -= self.h[i][j] * y[j];
                }
                y[i] = s / self.h[i][i];
            }
            for (i, yi) in y.iter().enumerate() {
                axpy(*yi, &self.z[i], x);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::SymmetricFactor;
    use crate::linalg::tests::{max_abs_diff, path_matrix};
    use faer::Par;

    #[test]
    fn gmres_with_a_stale_factorization_converges_to_the_true_solution() {
        let n = 200;
        let a = path_matrix(n, 2.5);
        let mut p = SymmetricFactor::new(a.pattern.symbolic(), None, Par::Seq).unwrap();
        p.refactor_llt(&path_matrix(n, 3.0)).unwrap();
        let x_true: Vec<f64> = (0..n).map(|i| (0.1 * i as f64).cos()).collect();
        let mut b = vec![0.0; n];
        a.mul_symmetric(&x_true, &mut b);
        let mut x = vec![0.0; n];
        let mut g = Gmres::new(n, 20);
        let stats = g.solve(
            |v, w| a.mul_symmetric(v, w),
            |v| p.solve_in_place(v),
            &b,
            &mut x,
            1e-12,
            100,
        );
        assert!(stats.converged && stats.iterations < 20, "{stats:?}");
        // The basis grew to the iterations used, not to the restart length.
        assert_eq!(g.z.len(), stats.iterations);
        assert_eq!(g.basis.len(), stats.iterations + 1);
        let err = max_abs_diff(&x, &x_true);
        assert!(err < 1e-9, "{err}");
    }

    /// Given the initial residual, GMRES takes the same path with one product fewer.
    #[test]
    fn gmres_from_a_given_residual_saves_one_product() {
        let n = 120;
        let a = path_matrix(n, 2.5);
        let mut p = SymmetricFactor::new(a.pattern.symbolic(), None, Par::Seq).unwrap();
        p.refactor_llt(&path_matrix(n, 3.0)).unwrap();
        let b: Vec<f64> = (0..n).map(|i| (0.3 * i as f64).sin()).collect();
        let x0: Vec<f64> = (0..n).map(|i| 0.01 * i as f64).collect();
        let mut r0 = vec![0.0; n];
        a.mul_symmetric(&x0, &mut r0);
        r0.iter_mut().zip(&b).for_each(|(r, b)| *r = b - *r);
        let mut run = |given: Option<&[f64]>| {
            let (mut x, mut products) = (x0.clone(), 0);
            let mut g = Gmres::new(n, 20);
            let stats = g.solve_from(
                |v, w| {
                    products += 1;
                    a.mul_symmetric(v, w)
                },
                |v| p.solve_in_place(v),
                &b,
                &mut x,
                given,
                1e-10,
                100,
            );
            (x, products, stats)
        };
        let (x1, n1, s1) = run(None);
        let (x2, n2, s2) = run(Some(&r0));
        assert!(s1.converged && s2.converged);
        assert_eq!(s1.iterations, s2.iterations);
        assert_eq!(n2 + 1, n1);
        assert_eq!(x1, x2);
    }
}
