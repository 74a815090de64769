//! Per-tet P2 kernels (10 DOFs per tet): the scalar building blocks of the flow
//! solver's velocity forms (docs/numerics.md, “Quadrature and stabilization”), checked on the Laplace–Beltrami problem.
//!
//! P2 gradients vary inside a tet, so every surface form loops over the cached Γ_h
//! quadrature points (Dunavant degree 5: exact for P2·P2 on flat facets); the band
//! stabilization uses the degree-2 tet rule, exact for (n·∇φ_a)(n·∇φ_b) up to the
//! variation of n.

use crate::cut::{CutMesh, tangential};
use crate::mesh::BandMesh;
use crate::quadrature::TET_DEGREE_2;
use crate::space::p2;
use nalgebra::{Matrix3, Vector3};

/// Mass (u, v)_{Γ_h}.
pub fn mass(cut: &CutMesh, t: usize, local: &mut [[f64; 10]; 10]) {
    *local = [[0.0; 10]; 10];
    for q in cut.quad.range(t) {
        let w = cut.quad.weight[q];
        let v = p2::values(&cut.quad.lambda[q]);
        for a in 0..10 {
            let wa = w * v[a];
            for b in 0..10 {
                local[a][b] += wa * v[b];
            }
        }
    }
}

/// Stiffness (∇_{Γ_h}u, ∇_{Γ_h}v)_{Γ_h} with ∇_{Γ_h} = P_h∇, P_h = I − n_h n_hᵀ.
///
/// The discrete normal makes the form depend on traces on Γ_h only. Rejected: the
/// exact normal, with which P∇u_h picks up (P n_h)(n_h·∇u_h), the O(h) tilt of Γ_h
/// times the band derivative of a P2 function, and the H1 error stops falling faster
/// than O(h). P1 fields, whose H1 error is O(h) anyway, still use the exact normal. See
/// docs/numerics.md, section “Mesh, level set and cut”.
pub fn stiffness(cut: &CutMesh, t: usize, local: &mut [[f64; 10]; 10]) {
    *local = [[0.0; 10]; 10];
    let n = &cut.normal_h[t];
    for q in cut.quad.range(t) {
        let w = cut.quad.weight[q];
        let g = p2::gradients(&cut.quad.lambda[q], &cut.grad[t]);
        let pg = g.map(|g| tangential(n, &g));
        for a in 0..10 {
            for b in 0..10 {
                local[a][b] += w * pg[a].dot(&pg[b]);
            }
        }
    }
}

/// Normal-gradient volume stabilization ∫_T (n·∇u)(n·∇v) dx (weight applied by the caller).
pub fn normal_gradient(mesh: &BandMesh, cut: &CutMesh, t: usize, local: &mut [[f64; 10]; 10]) {
    *local = [[0.0; 10]; 10];
    let x = mesh.tet_points(t);
    for (l, w) in TET_DEGREE_2.points.iter().zip(TET_DEGREE_2.weights) {
        let xq = x[0] * l[0] + x[1] * l[1] + x[2] * l[2] + x[3] * l[3];
        let n = cut.sphere.normal(&xq);
        let dn = p2::gradients(l, &cut.grad[t]).map(|g| n.dot(&g));
        let wq = w * cut.volume[t];
        for a in 0..10 {
            for b in 0..10 {
                local[a][b] += wq * dn[a] * dn[b];
            }
        }
    }
}

/// Load (f, v)_{Γ_h} for f known at the quadrature points.
pub fn load(cut: &CutMesh, t: usize, f: impl Fn(usize) -> f64, local: &mut [f64; 10]) {
    *local = [0.0; 10];
    for q in cut.quad.range(t) {
        let wf = cut.quad.weight[q] * f(q);
        for (a, v) in p2::values(&cut.quad.lambda[q]).iter().enumerate() {
            local[a] += wf * v;
        }
    }
}

/// Value and gradient of a P2 field at surface quadrature point q of tet t.
#[inline]
pub fn evaluate(
    cut: &CutMesh,
    dofs: &[u32; 10],
    t: usize,
    q: usize,
    u: &[f64],
) -> (f64, Vector3<f64>) {
    let l = &cut.quad.lambda[q];
    let v = p2::values(l);
    let g = p2::gradients(l, &cut.grad[t]);
    let mut val = 0.0;
    let mut grad = Vector3::zeros();
    for a in 0..10 {
        let ua = u[dofs[a] as usize];
        val += v[a] * ua;
        grad += g[a] * ua;
    }
    (val, grad)
}

/// Value u and gradient ∇u (entry (k, j) = ∂_j u_k) of a P2 vector field stored with
/// three components per P2 DOF, component k of DOF a at `dofs[3a + k]` (the velocity
/// layout of a Taylor–Hood tet), at barycentric coordinates `lambda` of a tet with
/// barycentric gradients `grad`.
#[inline]
pub fn evaluate_vector<const N: usize>(
    dofs: &[u32; N],
    lambda: &[f64; 4],
    grad: &[Vector3<f64>; 4],
    u: &[f64],
) -> (Vector3<f64>, Matrix3<f64>) {
    let nv = p2::values(lambda);
    let gv = p2::gradients(lambda, grad);
    let mut val = Vector3::<f64>::zeros();
    let mut gu = Matrix3::<f64>::zeros();
    for a in 0..10 {
        for k in 0..3 {
            let ua = u[dofs[3 * a + k] as usize];
            val[k] += nv[a] * ua;
            for j in 0..3 {
                gu[(k, j)] += gv[a][j] * ua;
            }
        }
    }
    (val, gu)
}
