//! Per-tet kernels of the P2–P1 (Taylor–Hood) surface Stokes forms of `model::stokes`
//! (docs/numerics.md, “Quadrature and stabilization”), on one active tet's cached cut geometry; row = test, column =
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

/// Doubles per tet of the compact viscous data ([`StokesForms::viscous_data`]): the 20
/// cubic moments ∫ λ_i λ_m λ_n and the 40 projected gradient coefficients v_am.
pub const VISCOUS_DATA: usize = 20 + 120;

/// Index of the cubic moment of (i, m, n) in any order, among the 20 sorted triples.
#[inline]
fn cubic_index(i: usize, m: usize, n: usize) -> usize {
    let mut t = [i, m, n];
    t.sort_unstable();
    let [a, b, c] = t;
    // Triples a ≤ b ≤ c < 4 in lexicographic order.
    const START: [usize; 4] = [0, 10, 16, 19];
    const ROW: [[usize; 4]; 4] = [[0, 4, 7, 9], [0, 0, 3, 5], [0, 0, 0, 2], [0, 0, 0, 0]];
    START[a] + ROW[a][b] + (c - b)
}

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

    /// The compact viscous data of tet t (layout of [`VISCOUS_DATA`]): the P2 gradients are
    /// linear in λ, ∇φ_a = Σ_m λ_m G_am (vertex i: G_im = (4δ_im − 1)∇λ_i; edge (i, j):
    /// G_em = 4(δ_jm ∇λ_i + δ_im ∇λ_j)), so q_a = P_h∇φ_a = Σ_m λ_m v_am with
    /// v_am = P_h G_am, and the viscous element matrix for ν = Σ_i ν_i λ_i needs only the
    /// cubic moments ∫ λ_i λ_m λ_n and the v_am ([`viscous_from_data`]): 140 doubles per
    /// tet, and the same matrix as quadrature up to round-off (the integrands are
    /// polynomials the facet rule integrates exactly). Rejected: the element matrices'
    /// four vertex moments (1,860 doubles per tet), whose reading bounded the assembly
    /// by memory bandwidth (docs/performance.md).
    pub fn viscous_data(&self, t: usize, data: &mut [f64]) {
        let cut = self.cut;
        data[..VISCOUS_DATA].iter_mut().for_each(|d| *d = 0.0);
        for q in cut.quad.range(t) {
            let w = cut.quad.weight[q];
            let l = cut.quad.lambda[q];
            for i in 0..4 {
                for m in i..4 {
                    for n in m..4 {
                        data[cubic_index(i, m, n)] += w * l[i] * l[m] * l[n];
                    }
                }
            }
        }
        let ph = tangential_projector(&cut.normal_h[t]);
        let g = cut.grad[t].map(|g| ph * g);
        let mut put = |a: usize, m: usize, v: Vector3<f64>| {
            for k in 0..3 {
                data[20 + 12 * a + 3 * m + k] = v[k];
            }
        };
        for i in 0..4 {
            for m in 0..4 {
                let f = if i == m { 3.0 } else { -1.0 };
                put(i, m, g[i] * f);
            }
        }
        for (e, &(i, j)) in crate::space::TET_EDGES.iter().enumerate() {
            for m in 0..4 {
                let mut v = Vector3::zeros();
                if m == j {
                    v += g[i] * 4.0;
                }
                if m == i {
                    v += g[j] * 4.0;
                }
                put(4 + e, m, v);
            }
        }
    }

    /// The transport coupling of the coupled NSCH step (`model::coupled`):
    /// g[i][3a + k] = Σ_q w_q c*(x_q) φ_a(x_q) (P_h∇λ_i)_k, so that (c* u, ∇_Γ λ_i) =
    /// Σ_{a,k} g[i][3a + k] u_{a,k} for the P1 test function λ_i, and its transpose is
    /// the Korteweg force (c*∇_Γ μ, v) on the velocity test functions. The projection is
    /// the facet normal's, as in `assembly::local::transport`.
    pub fn transport_coupling(
        &self,
        t: usize,
        c_star: &impl Fn(usize) -> f64,
        g: &mut [[f64; 30]; 4],
    ) {
        let cut = self.cut;
        let ph = tangential_projector(&cut.normal_h[t]);
        let grad: [Vector3<f64>; 4] = cut.grad[t].map(|g| ph * g);
        *g = [[0.0; 30]; 4];
        for q in cut.quad.range(t) {
            let wc = cut.quad.weight[q] * c_star(q);
            if wc == 0.0 {
                continue;
            }
            let nv = p2::values(&cut.quad.lambda[q]);
            for (i, gi) in grad.iter().enumerate() {
                for a in 0..10 {
                    let f = wc * nv[a];
                    for k in 0..3 {
                        g[i][3 * a + k] += f * gi[k];
                    }
                }
            }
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

/// The viscous element matrix (2ν E_h(u), E_h(v)) for ν = Σ_i ν_i λ_i from one tet's
/// compact data ([`StokesForms::viscous_data`]) and facet projector `ph`: with
/// Q_mn = Σ_i ν_i ∫λ_iλ_mλ_n and u_an = Σ_m Q_nm v_am, entry ((a, k), (b, k')) is
/// P_kk' Σ_n u_an·v_bn + Σ_n (v_bn)_k (u_an)_k'. Visits each entry (r, s) with r ≤ s of
/// the 30×30 velocity block once.
#[inline]
pub fn viscous_from_data(
    data: &[f64],
    nu: &[f64; 4],
    ph: &nalgebra::Matrix3<f64>,
    mut visit: impl FnMut(usize, usize, f64),
) {
    let mut q = [[0.0; 4]; 4];
    for m in 0..4 {
        for n in m..4 {
            let v = (0..4)
                .map(|i| nu[i] * data[cubic_index(i, m, n)])
                .sum::<f64>();
            q[m][n] = v;
            q[n][m] = v;
        }
    }
    let v = |a: usize, m: usize| {
        let o = 20 + 12 * a + 3 * m;
        Vector3::new(data[o], data[o + 1], data[o + 2])
    };
    let mut vs = [[Vector3::zeros(); 4]; 10];
    let mut us = [[Vector3::zeros(); 4]; 10];
    for a in 0..10 {
        for m in 0..4 {
            vs[a][m] = v(a, m);
        }
        for n in 0..4 {
            us[a][n] = (0..4).map(|m| vs[a][m] * q[n][m]).sum();
        }
    }
    for a in 0..10 {
        for b in a..10 {
            let mut s = 0.0;
            let mut nmat = nalgebra::Matrix3::zeros();
            for n in 0..4 {
                s += us[a][n].dot(&vs[b][n]);
                nmat += vs[b][n] * us[a][n].transpose();
            }
            for k in 0..3 {
                let k0 = if a == b { k } else { 0 };
                for kk in k0..3 {
                    visit(3 * a + k, 3 * b + kk, ph[(k, kk)] * s + nmat[(k, kk)]);
                }
            }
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
