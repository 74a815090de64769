//! Per-tet P1 kernels (docs/numerics.md, “Quadrature and stabilization”). Each fills a caller-provided buffer from the
//! cached cut geometry of one active tet T; integrals are over Γ_h ∩ T unless marked
//! band (over T itself).
//!
//! P1 gradients are constant on T, so every surface stiffness-type form is a triple
//! product ∇λ_iᵀ W ∇λ_j with a 3×3 moment W, and costs 16 small dot products once W is
//! known. Only forms whose coefficient varies (the mobility) sum W over quadrature
//! points at assembly time.

use crate::cut::{CutMesh, tangential, tangential_projector};
use nalgebra::{Matrix3, Vector3};

/// local[i][j] = ∇λ_iᵀ W ∇λ_j.
#[inline]
fn triple(grad: &[Vector3<f64>; 4], w: &Matrix3<f64>, local: &mut [[f64; 4]; 4]) {
    let wg = grad.map(|g| w * g);
    for i in 0..4 {
        for j in 0..4 {
            local[i][j] = grad[i].dot(&wg[j]);
        }
    }
}

/// Mass (u, v)_{Γ_h}: Σ_q w_q λ_i λ_j (degree-5 rule, exact for P1·P1).
pub fn mass(cut: &CutMesh, t: usize, local: &mut [[f64; 4]; 4]) {
    *local = [[0.0; 4]; 4];
    for q in cut.quad.range(t) {
        let (w, l) = (cut.quad.weight[q], &cut.quad.lambda[q]);
        for i in 0..4 {
            for j in 0..4 {
                local[i][j] += w * l[i] * l[j];
            }
        }
    }
}

/// Stiffness (∇_Γu, ∇_Γv)_{Γ_h} with ∇_Γ = P∇, P = I − n nᵀ: ∇λ_iᵀ S_T ∇λ_j.
pub fn stiffness(cut: &CutMesh, t: usize, local: &mut [[f64; 4]; 4]) {
    triple(&cut.grad[t], &cut.tangential_moment[t], local);
}

/// Weighted stiffness (a ∇_Γu, ∇_Γv)_{Γ_h} with a coefficient known at the quadrature
/// points, e.g. the degenerate mobility a = D̂ m(c*): ∇λ_iᵀ (Σ_q w_q a_q P_q) ∇λ_j.
pub fn weighted_stiffness(
    cut: &CutMesh,
    t: usize,
    coefficient: impl Fn(usize) -> f64,
    local: &mut [[f64; 4]; 4],
) {
    let mut w = Matrix3::zeros();
    for q in cut.quad.range(t) {
        let a = coefficient(q) * cut.quad.weight[q];
        if a != 0.0 {
            w += a * tangential_projector(&cut.quad.normal[q]);
        }
    }
    triple(&cut.grad[t], &w, local);
}

/// The coefficients of the c*-dependent Cahn–Hilliard forms: D̂ and the constitutive
/// functions m(c) and f0'(c) (`model::constitutive`), passed as functions so that the
/// kernel is monomorphized around them.
pub struct ChCoefficients<M, F> {
    pub diffusivity: f64,
    pub mobility: M,
    pub f0_prime: F,
}

/// The two c*-dependent terms of a Cahn–Hilliard step in one pass over the quadrature
/// points: the degenerate stiffness (D̂ m(c*) ∇_Γμ, ∇_Γv) into `local` and the load
/// (f0'(c*), v) into `load`, with c* the P1 field `c_star` (degree-5 rule).
pub fn mobility_and_potential(
    cut: &CutMesh,
    t: usize,
    dofs: &[u32; 4],
    c_star: &[f64],
    coefficients: &ChCoefficients<impl Fn(f64) -> f64, impl Fn(f64) -> f64>,
    local: &mut [[f64; 4]; 4],
    load: &mut [f64; 4],
) {
    let d_hat = coefficients.diffusivity;
    let (mobility, f0_prime) = (&coefficients.mobility, &coefficients.f0_prime);
    let cs = dofs.map(|d| c_star[d as usize]);
    // W = Σ_q w_q a_q (I − n nᵀ), accumulated as trace part and symmetric n nᵀ part.
    let (mut trace, mut nn) = (0.0, [0.0; 6]);
    *load = [0.0; 4];
    for q in cut.quad.range(t) {
        let l = &cut.quad.lambda[q];
        let w = cut.quad.weight[q];
        let c = l[0] * cs[0] + l[1] * cs[1] + l[2] * cs[2] + l[3] * cs[3];
        let a = w * d_hat * mobility(c);
        let f = w * f0_prime(c);
        for i in 0..4 {
            load[i] += f * l[i];
        }
        if a != 0.0 {
            let n = &cut.quad.normal[q];
            trace += a;
            nn[0] += a * n.x * n.x;
            nn[1] += a * n.x * n.y;
            nn[2] += a * n.x * n.z;
            nn[3] += a * n.y * n.y;
            nn[4] += a * n.y * n.z;
            nn[5] += a * n.z * n.z;
        }
    }
    let w = Matrix3::new(
        trace - nn[0],
        -nn[1],
        -nn[2],
        -nn[1],
        trace - nn[3],
        -nn[4],
        -nn[2],
        -nn[4],
        trace - nn[5],
    );
    triple(&cut.grad[t], &w, local);
}

/// Adds w·(u, v)_{Γ_h ∩ T} for a weight w constant on T (the |P∇c*|²-weighted mass of
/// the semi-implicit flow coupling).
pub fn add_weighted_mass(cut: &CutMesh, t: usize, w: f64, local: &mut [[f64; 4]; 4]) {
    let mut m = [[0.0; 4]; 4];
    mass(cut, t, &mut m);
    for (li, mi) in local.iter_mut().zip(&m) {
        for (a, b) in li.iter_mut().zip(mi) {
            *a += w * b;
        }
    }
}

/// Adds w·(u_h, v)_{Γ_h ∩ T} for a weight w constant on T and the P1 field with nodal
/// values `u` on T (the explicit half of the semi-implicit flow coupling).
pub fn add_weighted_mass_action(
    cut: &CutMesh,
    t: usize,
    w: f64,
    u: &[f64; 4],
    local: &mut [f64; 4],
) {
    let mut m = [[0.0; 4]; 4];
    mass(cut, t, &mut m);
    for (li, mi) in local.iter_mut().zip(&m) {
        *li += w * (0..4).map(|j| mi[j] * u[j]).sum::<f64>();
    }
}

/// Normal-gradient volume stabilization ∫_T (n·∇u)(n·∇v) dx: ∇λ_iᵀ N_T ∇λ_j.
/// Consistent for solutions extended constantly along normals (Grande, Lehrenfeld,
/// Reusken, SINUM 56 (2018)); the caller applies the weight ρ ~ h.
pub fn normal_gradient(cut: &CutMesh, t: usize, local: &mut [[f64; 4]; 4]) {
    triple(&cut.grad[t], &cut.normal_moment[t], local);
}

/// Load (f, v)_{Γ_h} for f known at the quadrature points.
pub fn load(cut: &CutMesh, t: usize, f: impl Fn(usize) -> f64, local: &mut [f64; 4]) {
    *local = [0.0; 4];
    for q in cut.quad.range(t) {
        let wf = cut.quad.weight[q] * f(q);
        for (i, li) in cut.quad.lambda[q].iter().enumerate() {
            local[i] += wf * li;
        }
    }
}

/// Conservative transport, weak form (c P_h u, ∇_{Γ_h} v)_{Γ_h} = −(div_{Γ_h}(c P_h u), v);
/// `flux(q)` returns c u at quadrature point q. Testing with v = 1 gives 0, so the total
/// ∫c is conserved for any discrete c and u.
///
/// The projection uses the discrete normal n_h of the facet. Rejected: the exact
/// normal, with which a velocity tangent to Γ but not to Γ_h picks up the derivative of
/// the test function across the band, (u·n_h)(n_h·∇v) = O(1) for band functions, which
/// the ~h-weighted normal-gradient stabilization cannot control: the advected
/// verification case then stops converging at O(h). See docs/numerics.md, section
/// “Mesh, level set and cut”.
pub fn transport(
    cut: &CutMesh,
    t: usize,
    flux: impl Fn(usize) -> Vector3<f64>,
    local: &mut [f64; 4],
) {
    let grad = &cut.grad[t];
    let n = &cut.normal_h[t];
    *local = [0.0; 4];
    for q in cut.quad.range(t) {
        let f = flux(q) * cut.quad.weight[q];
        // (c u)·P∇λ_i = (P c u)·∇λ_i
        let pf = tangential(n, &f);
        for i in 0..4 {
            local[i] += pf.dot(&grad[i]);
        }
    }
}

/// Value of a P1 field at surface quadrature point q of tet t.
#[inline]
pub fn interpolate(cut: &CutMesh, dofs: &[u32; 4], q: usize, u: &[f64]) -> f64 {
    let l = &cut.quad.lambda[q];
    l[0] * u[dofs[0] as usize]
        + l[1] * u[dofs[1] as usize]
        + l[2] * u[dofs[2] as usize]
        + l[3] * u[dofs[3] as usize]
}

/// ∇ of a P1 field on tet t (constant).
#[inline]
pub fn gradient(cut: &CutMesh, dofs: &[u32; 4], t: usize, u: &[f64]) -> Vector3<f64> {
    let g = &cut.grad[t];
    g[0] * u[dofs[0] as usize]
        + g[1] * u[dofs[1] as usize]
        + g[2] * u[dofs[2] as usize]
        + g[3] * u[dofs[3] as usize]
}

/// The surface gradient P_h∇u of a P1 field on tet t (constant; P_h from the facet
/// normal).
#[inline]
pub fn surface_gradient(cut: &CutMesh, dofs: &[u32; 4], t: usize, u: &[f64]) -> Vector3<f64> {
    tangential(&cut.normal_h[t], &gradient(cut, dofs, t, u))
}
