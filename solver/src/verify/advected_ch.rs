//! Advected Cahn–Hilliard with an exact solution (docs/verification.md).
//!
//! The rigid rotation u = ω(0, −z, y) about the x axis carries the tanh profile
//! c = g(ζ), g(ζ) = ½(1 + tanh(ζ/(2√2 ε̂))), ζ = z cos ωt − y sin ωt, exactly:
//! ∂t c + div_Γ(c u) = 0 (u is a divergence-free Killing field). The Cahn–Hilliard part
//! does not vanish on the sphere, so the matching source is
//!
//!   f = −div_Γ(D̂ m(c) ∇_Γ μ),  μ = f0'(g) − ε̂² Δ_Γ g = ε̂²(ζ² g'' + 2ζ g'),
//!
//! using ε̂² g'' = f0'(g) and, for functions of the height ζ on the unit sphere,
//! |∇_Γ ζ|² = 1 − ζ², Δ_Γ ζ = −2ζ, so div_Γ(F(ζ)∇_Γζ) = F'(ζ)(1 − ζ²) − 2ζ F(ζ).
//! With q = g(1 − g) and k = 1/(√2 ε̂): g' = kq, g'' = k²q(1−2g),
//! g''' = k³q[(1−2g)² − 2q], g'''' = k⁴q(1−2g)[(1−2g)² − 8q].

use super::table::{ConvergenceTable, Row};
use crate::discretization::{Discretization, SurfaceP1};
use crate::levelset::Sphere;
use crate::model::ch::{ChModel, ChParams, Scheme};
use nalgebra::Vector3;
use std::time::Instant;

/// The exact rotating-tanh solution and its data.
#[derive(Clone, Copy, Debug)]
pub struct RotatingTanh {
    pub eps: f64,
    pub diffusivity: f64,
    pub omega: f64,
}

impl RotatingTanh {
    fn zeta(&self, y: &Vector3<f64>, t: f64) -> f64 {
        let (s, c) = (self.omega * t).sin_cos();
        y.z * c - y.y * s
    }

    /// g and its first four derivatives at ζ.
    fn g(&self, zeta: f64) -> [f64; 5] {
        let k = 1.0 / (2f64.sqrt() * self.eps);
        let g = 0.5 * (1.0 + (zeta * k / 2.0).tanh());
        let q = g * (1.0 - g);
        let s = 1.0 - 2.0 * g;
        [
            g,
            k * q,
            k * k * q * s,
            k.powi(3) * q * (s * s - 2.0 * q),
            k.powi(4) * q * s * (s * s - 8.0 * q),
        ]
    }

    /// c(y, t) for y on the unit sphere.
    pub fn value(&self, y: &Vector3<f64>, t: f64) -> f64 {
        self.g(self.zeta(y, t))[0]
    }

    /// Chemical potential μ(y, t).
    pub fn mu(&self, y: &Vector3<f64>, t: f64) -> f64 {
        let z = self.zeta(y, t);
        let g = self.g(z);
        self.eps * self.eps * (z * z * g[2] + 2.0 * z * g[1])
    }

    /// The source f(y, t) = −div_Γ(D̂ m ∇_Γ μ).
    pub fn source(&self, y: &Vector3<f64>, t: f64) -> f64 {
        let z = self.zeta(y, t);
        let g = self.g(z);
        let e2 = self.eps * self.eps;
        let mu1 = e2 * (z * z * g[3] + 4.0 * z * g[2] + 2.0 * g[1]);
        let mu2 = e2 * (z * z * g[4] + 6.0 * z * g[3] + 6.0 * g[2]);
        let m = g[0] * (1.0 - g[0]);
        let m1 = (1.0 - 2.0 * g[0]) * g[1];
        let flux1 = m1 * mu1 + m * mu2;
        -self.diffusivity * (flux1 * (1.0 - z * z) - 2.0 * z * m * mu1)
    }

    pub fn velocity(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.omega * Vector3::new(0.0, -x.z, x.y)
    }
}

impl Default for RotatingTanh {
    /// ε̂ = 0.15 resolves the interface from level 3 on; D̂ = 0.1 and ω = 1 make the
    /// rotation and the Cahn–Hilliard flux both visible over t ∈ [0, 0.5].
    fn default() -> Self {
        Self {
            eps: 0.15,
            diffusivity: 0.1,
            omega: 1.0,
        }
    }
}

/// Result of one advected run.
pub struct AdvectedResult {
    pub h: f64,
    pub dofs: usize,
    pub l2: f64,
    pub steps: usize,
    pub krylov_iterations: u64,
    pub t_ms: f64,
}

/// Runs to `t_final` with `n_steps` fixed steps of `scheme` at `level`; returns the
/// L2(Γ_h) error of c against the exact solution.
pub fn run(
    exact: &RotatingTanh,
    level: u32,
    t_final: f64,
    n_steps: usize,
    scheme: Scheme,
) -> AdvectedResult {
    let t0 = Instant::now();
    let fe = SurfaceP1::new(level, Sphere::unit());
    let (c, krylov_iterations) = solve_fixed(&fe, exact, t_final, n_steps, scheme);
    AdvectedResult {
        h: fe.h(),
        dofs: fe.n_dofs(),
        l2: error_l2(&fe, &c, |y| exact.value(y, t_final)),
        steps: n_steps,
        krylov_iterations,
        t_ms: t0.elapsed().as_secs_f64() * 1e3,
    }
}

/// ‖u_h − u^e‖_{L2(Γ_h)} for u on the unit sphere at the origin.
pub fn error_l2(fe: &SurfaceP1, u: &[f64], exact: impl Fn(&Vector3<f64>) -> f64 + Sync) -> f64 {
    let cut = &fe.cut;
    let asm = &fe.assembler;
    asm.integrate(|t| {
        let d = asm.tet_dofs(t);
        cut.quad
            .range(t)
            .map(|q| {
                let e = crate::assembly::local::interpolate(cut, &d, q, u)
                    - exact(&cut.quad.x[q].normalize());
                cut.quad.weight[q] * e * e
            })
            .sum()
    })
    .sqrt()
}

/// Space convergence: BDF2 with a step small enough for the time error to be negligible.
pub fn space_table(
    exact: &RotatingTanh,
    levels: std::ops::RangeInclusive<u32>,
    t_final: f64,
    n_steps: usize,
) -> ConvergenceTable {
    let mut table = ConvergenceTable::new("advected-ch-space", "h", &[("L2", 1.8, 2.3)]);
    for level in levels {
        let r = run(exact, level, t_final, n_steps, Scheme::Bdf2 { r: 1.0 });
        table.rows.push(Row {
            level,
            h: r.h,
            dofs: r.dofs,
            errors: vec![("L2".into(), r.l2)],
            iterations: r.krylov_iterations as usize,
            t_ms: r.t_ms,
        });
    }
    table
}

/// Time convergence at a fixed level: the error against a reference solution with 8×
/// more steps on the same mesh isolates the time discretization (the exact solution
/// would add the fixed spatial error).
pub fn time_table(
    exact: &RotatingTanh,
    level: u32,
    t_final: f64,
    steps: &[usize],
    scheme: Scheme,
) -> ConvergenceTable {
    let name = match scheme {
        Scheme::Bdf1 => "advected-ch-time-bdf1",
        Scheme::Bdf2 { .. } => "advected-ch-time-bdf2",
    };
    let expected = match scheme {
        Scheme::Bdf1 => [("L2", 0.9, 1.2)],
        Scheme::Bdf2 { .. } => [("L2", 1.8, 2.3)],
    };
    let mut table = ConvergenceTable::new(name, "dt", &expected);
    let fe = SurfaceP1::new(level, Sphere::unit());
    let finest = *steps.iter().max().expect("at least one step count") * 8;
    let reference = solve_fixed(&fe, exact, t_final, finest, scheme).0;
    for &n in steps {
        let t0 = Instant::now();
        let (c, iters) = solve_fixed(&fe, exact, t_final, n, scheme);
        let diff: Vec<f64> = c.iter().zip(&reference).map(|(a, b)| a - b).collect();
        let e = fe.l2_norm(&diff);
        table.rows.push(Row {
            level,
            h: t_final / n as f64,
            dofs: fe.n_dofs(),
            errors: vec![("L2".into(), e)],
            iterations: iters as usize,
            t_ms: t0.elapsed().as_secs_f64() * 1e3,
        });
    }
    table
}

fn solve_fixed(
    fe: &SurfaceP1,
    exact: &RotatingTanh,
    t_final: f64,
    n: usize,
    scheme: Scheme,
) -> (Vec<f64>, u64) {
    let ex = *exact;
    let params = ChParams {
        eps: exact.eps,
        diffusivity: exact.diffusivity,
    };
    let mut model = ChModel::new(fe, params, Discretization::default())
        .with_velocity(|x| ex.velocity(x))
        .with_source(move |x, t| ex.source(&x.normalize(), t));
    let c0: Vec<f64> = fe
        .mesh
        .vertices
        .iter()
        .map(|x| exact.value(&x.normalize(), 0.0))
        .collect();
    let mut state = model.initial_state(c0);
    state.mu = fe
        .mesh
        .vertices
        .iter()
        .map(|x| exact.mu(&x.normalize(), 0.0))
        .collect();
    let tau = t_final / n as f64;
    for _ in 0..n {
        model.fixed_step(&mut state, tau, scheme);
    }
    (state.c, model.linear().krylov_iterations)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// f = −div_Γ(D̂ m ∇_Γ μ) against finite differences of the flux on the sphere.
    #[test]
    fn source_matches_the_divergence_of_the_exact_flux() {
        let ex = RotatingTanh::default();
        let t = 0.3;
        let flux = |y: Vector3<f64>| {
            // D̂ m(c) ∇_Γ μ with ∇_Γ μ by tangential central differences.
            let d = 1e-5;
            let (t1, t2) = crate::verify::exact::tangent_basis(&y);
            let mut g = Vector3::zeros();
            for tt in [t1, t2] {
                let p = (y + tt * d).normalize();
                let m = (y - tt * d).normalize();
                g += tt * (ex.mu(&p, t) - ex.mu(&m, t)) / (2.0 * d);
            }
            let c = ex.value(&y, t);
            g * ex.diffusivity * c * (1.0 - c)
        };
        for y in [
            Vector3::new(0.2f64, 0.3, 0.5),
            Vector3::new(-0.7, 0.1, -0.2),
            Vector3::new(0.1, -0.6, 0.3),
        ] {
            let y = y.normalize();
            let (t1, t2) = crate::verify::exact::tangent_basis(&y);
            let d = 1e-4;
            let mut div = 0.0;
            for tt in [t1, t2] {
                let p = (y + tt * d).normalize();
                let m = (y - tt * d).normalize();
                div += tt.dot(&(flux(p) - flux(m))) / (2.0 * d);
            }
            let f = ex.source(&y, t);
            assert!((f + div).abs() < 1e-5 * (1.0 + f.abs()), "{f} vs {}", -div);
        }
    }

    #[test]
    fn space_error_falls_at_rate_two() {
        let t = space_table(&RotatingTanh::default(), 2..=5, 0.25, 32);
        println!("{}", t.to_markdown());
        let r = *t.rates(0).last().unwrap();
        assert!((1.8..2.4).contains(&r), "{}", t.to_markdown());
    }

    #[test]
    fn bdf1_is_first_and_bdf2_second_order_in_time() {
        for (scheme, lo, hi) in [
            (Scheme::Bdf1, 0.9, 1.2),
            (Scheme::Bdf2 { r: 1.0 }, 1.8, 2.3),
        ] {
            let t = time_table(&RotatingTanh::default(), 3, 0.5, &[4, 8, 16, 32], scheme);
            println!("{}", t.to_markdown());
            let r = *t.rates(0).last().unwrap();
            assert!((lo..hi).contains(&r), "{}", t.to_markdown());
        }
    }
}
