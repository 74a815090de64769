//! Per-tet kernels of the P2–P1 (Taylor–Hood) surface Stokes forms of `model::stokes`
//! (solver.md §3), on one active tet's cached cut geometry; row = test, column =
//! trial, local DOFs in the [`TaylorHood`] order (3 velocity components per P2 DOF,
//! index 3a + k, then the 4 pressure DOFs at 30 + i):
//!
//!   a(u, v) = (2ν E_h(u), E_h(v)) + α(u, v) + τ(u·n, v·n) + ρ_u Σ_i s(u_i, v_i),
//!   b(v, q) = (v, ∇_{Γ_h} q),   −ρ_p s(p, q),
//!
//! with E_h(u) = P_h sym(∇u) P_h from the discrete facet normal, the tangential penalty
//! with the exact normal and s the normal-gradient band form. Surface integrals use the
//! degree-5 facet rule (exact for P2·P2 on flat facets), band integrals the degree-2
//! tet rule.

use super::p2 as k2;
use crate::cut::{CutMesh, tangential_projector};
use crate::mesh::BandMesh;
use crate::space::{DofMap, TaylorHood, p2};
use nalgebra::Vector3;

/// Upper-triangle entries of the 30×30 velocity block, times the four vertex weights:
/// the length of one tet's viscous moments ([`StokesForms::viscous_moments`]).
pub const MOMENTS: usize = 4 * 465;

/// The coefficients of the element forms (module docs) on the tets of one mesh.
#[derive(Clone, Copy)]
pub struct StokesForms<'a> {
    pub mesh: &'a BandMesh,
    pub cut: &'a CutMesh,
    /// Tangential penalty τ = c_τ h⁻².
    pub tau: f64,
    /// Velocity band stabilization weight ρ_u = h⁻¹.
    pub rho_u: f64,
    /// Pressure band stabilization weight ρ_p = h.
    pub rho_p: f64,
    /// Zeroth-order coefficient α.
    pub alpha: f64,
}

impl StokesForms<'_> {
    /// τ(u·n, v·n) + α(u, v) + b(v, p) + b(u, q) and the velocity and pressure band
    /// stabilizations: the forms that do not depend on the phase field.
    pub fn data_independent(&self, t: usize, l: &mut [[f64; 34]; 34]) {
        let cut = self.cut;
        let ph = tangential_projector(&cut.normal_h[t]);
        let g1 = &cut.grad[t];
        let grad_q: [Vector3<f64>; 4] = g1.map(|g| ph * g);
        for q in cut.quad.range(t) {
            let w = cut.quad.weight[q];
            let n = cut.quad.normal[q];
            let nv = p2::values(&cut.quad.lambda[q]);
            for ai in 0..10 {
                for k in 0..3 {
                    let r = 3 * ai + k;
                    for bi in 0..10 {
                        let vv = w * nv[ai] * nv[bi];
                        for m in 0..3 {
                            let mass = if k == m { self.alpha } else { 0.0 };
                            l[r][3 * bi + m] += vv * (mass + self.tau * n[k] * n[m]);
                        }
                    }
                    // b(v, p) = (v, ∇_{Γ_h} p)
                    for i in 0..4 {
                        let bval = w * nv[ai] * grad_q[i][k];
                        l[r][30 + i] += bval;
                        l[30 + i][r] += bval;
                    }
                }
            }
        }
        // Velocity band stabilization, componentwise.
        let mut s2 = [[0.0; 10]; 10];
        k2::normal_gradient(self.mesh, cut, t, &mut s2);
        for ai in 0..10 {
            for bi in 0..10 {
                for k in 0..3 {
                    l[3 * ai + k][3 * bi + k] += self.rho_u * s2[ai][bi];
                }
            }
        }
        // Pressure band stabilization −ρ_p ∫_T (n·∇p)(n·∇q).
        let nt = &cut.normal_moment[t];
        for i in 0..4 {
            for j in 0..4 {
                l[30 + i][30 + j] -= self.rho_p * g1[i].dot(&(nt * g1[j]));
            }
        }
    }

    /// 2(E_h φ_a e_k, E_h φ_b e_m) = (P_h)_km (q_a·q_b) + (q_b)_k (q_a)_m at point q,
    /// q_a = P_h ∇φ_a, for the 30 velocity functions, passed to `visit(r, s, value)`.
    fn strain_products(&self, t: usize, q: usize, mut visit: impl FnMut(usize, usize, f64)) {
        let ph = tangential_projector(&self.cut.normal_h[t]);
        let qa: [Vector3<f64>; 10] =
            p2::gradients(&self.cut.quad.lambda[q], &self.cut.grad[t]).map(|g| ph * g);
        for ai in 0..10 {
            for k in 0..3 {
                for bi in 0..10 {
                    let qq = qa[ai].dot(&qa[bi]);
                    for m in 0..3 {
                        visit(
                            3 * ai + k,
                            3 * bi + m,
                            ph[(k, m)] * qq + qa[bi][k] * qa[ai][m],
                        );
                    }
                }
            }
        }
    }

    /// (2ν E_h(u), E_h(v)) + (m u, v) with ν and m given at the quadrature points.
    pub fn viscous(
        &self,
        t: usize,
        viscosity: &impl Fn(usize) -> f64,
        mass: &impl Fn(usize) -> f64,
        l: &mut [[f64; 34]; 34],
    ) {
        for q in self.cut.quad.range(t) {
            let w = self.cut.quad.weight[q];
            let wn = w * viscosity(q);
            self.strain_products(t, q, |r, s, v| l[r][s] += wn * v);
            let m = mass(q);
            if m != 0.0 {
                let nv = p2::values(&self.cut.quad.lambda[q]);
                for ai in 0..10 {
                    for bi in 0..10 {
                        for k in 0..3 {
                            l[3 * ai + k][3 * bi + k] += w * m * nv[ai] * nv[bi];
                        }
                    }
                }
            }
        }
    }

    /// The viscous moments W_i = Σ_q w_q λ_i(x_q) 2(E_h φ, E_h φ)(x_q) of tet t, so that
    /// for ν = Σ_i λ_i ν_i the viscous element matrix is Σ_i ν_i W_i
    /// ([`viscous_from_moments`]). Layout: for r ≤ s < 30 (row-major, k-th such pair)
    /// and vertex i, `W_i[r][s]` at `4k + i`.
    ///
    /// # Panics
    /// If `moments` is shorter than [`MOMENTS`].
    pub fn viscous_moments(&self, t: usize, moments: &mut [f64]) {
        for q in self.cut.quad.range(t) {
            let w = self.cut.quad.weight[q];
            let lam = self.cut.quad.lambda[q];
            self.strain_products(t, q, |r, s, v| {
                if s >= r {
                    let k = r * 30 - r * (r + 1) / 2 + s;
                    for i in 0..4 {
                        moments[4 * k + i] += w * lam[i] * v;
                    }
                }
            });
        }
    }

    /// (f, v) − (g, q) with f and g given at the quadrature points.
    pub fn load(
        &self,
        t: usize,
        force: &impl Fn(usize) -> Vector3<f64>,
        divergence: &impl Fn(usize) -> f64,
        rhs: &mut [f64; 34],
    ) {
        for q in self.cut.quad.range(t) {
            let w = self.cut.quad.weight[q];
            let lam = &self.cut.quad.lambda[q];
            let nv = p2::values(lam);
            let f = force(q);
            let g = divergence(q);
            for ai in 0..10 {
                for k in 0..3 {
                    rhs[3 * ai + k] += w * nv[ai] * f[k];
                }
            }
            for i in 0..4 {
                rhs[30 + i] -= w * g * lam[i];
            }
        }
    }
}

/// The viscous element matrix Σ_i ν_i W_i from one tet's moments (layout of
/// [`StokesForms::viscous_moments`]) and the viscosity ν_i at its four vertices.
///
/// # Panics
/// If `moments` is shorter than [`MOMENTS`].
#[inline]
pub fn viscous_from_moments(moments: &[f64], nu: &[f64; 4], l: &mut [[f64; 34]; 34]) {
    let mut k = 0;
    for r in 0..30 {
        for s in r..30 {
            let m = &moments[4 * k..4 * k + 4];
            let v = nu[0] * m[0] + nu[1] * m[1] + nu[2] * m[2] + nu[3] * m[3];
            l[r][s] = v;
            l[s][r] = v;
            k += 1;
        }
    }
}

/// The rows of the null-mode constraints over all tets: ∫_{Γ_h} φ_j e_k · (e_i × n) for
/// the three rigid rotations (velocity unknowns) and ∫_{Γ_h} ψ_j for the pressure mean.
pub fn constraint_rows(space: &TaylorHood, cut: &CutMesh) -> [Vec<f64>; 4] {
    let n_fe = space.n_dofs();
    let mut constraints: [Vec<f64>; 4] = std::array::from_fn(|_| vec![0.0; n_fe]);
    for t in 0..cut.n_tets() {
        let d = space.tet_dofs(t);
        for q in cut.quad.range(t) {
            let w = cut.quad.weight[q];
            let n = cut.quad.normal[q];
            let v = p2::values(&cut.quad.lambda[q]);
            for m in 0..3 {
                let k = Vector3::ith(m, 1.0).cross(&n);
                for a in 0..10 {
                    for c in 0..3 {
                        constraints[m][d[3 * a + c] as usize] += w * v[a] * k[c];
                    }
                }
            }
            for i in 0..4 {
                constraints[3][d[30 + i] as usize] += w * cut.quad.lambda[q][i];
            }
        }
    }
    constraints
}
