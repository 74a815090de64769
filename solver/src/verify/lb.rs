//! Laplace–Beltrami verification (docs/verification.md): −Δ_Γ u + u = f on the unit sphere,
//! P1 TraceFEM with normal-gradient stabilization,
//!
//!   find u_h ∈ V_h: (∇_Γ u_h, ∇_Γ v) + (u_h, v) + ρ s(u_h, v) = (f^e, v)  ∀ v ∈ V_h,
//!
//! with ρ = h. Expected: L2 error O(h²), H1 error O(h) (Olshanskii & Reusken 2017, §5).

use super::exact::SurfaceSolution;
use super::table::{ConvergenceTable, Row};
use crate::assembly::local;
use crate::cut::tangential;
use crate::discretization::SurfaceP1;
use crate::levelset::Sphere;
use crate::linalg::SymmetricFactor;
use faer::Par;
use std::time::Instant;

/// Errors of one solve.
pub struct LbResult {
    pub h: f64,
    pub dofs: usize,
    pub l2: f64,
    pub h1: f64,
    pub assemble_ms: f64,
    pub solve_ms: f64,
}

/// Solves the Laplace–Beltrami problem at `level` on `sphere` (radius 1) and measures
/// the errors against `exact` extended along normals.
pub fn solve(level: u32, sphere: Sphere, exact: &dyn SurfaceSolution) -> LbResult {
    assert!(
        (sphere.radius - 1.0).abs() < 1e-14,
        "exact solutions live on the unit sphere"
    );
    let t0 = Instant::now();
    let fe = SurfaceP1::new(level, sphere);
    let centre = sphere.centre();
    let unit = |x: &nalgebra::Vector3<f64>| (x - centre).normalize();
    let a = fe.combine(1.0, 1.0, fe.h());
    let mut b = vec![0.0; fe.n_dofs()];
    let asm = &fe.assembler;
    asm.assemble_vector(&mut b, |t, l| {
        local::load(&fe.cut, t, |q| exact.rhs(&unit(&fe.cut.quad.x[q])), l)
    });
    let assemble_ms = t0.elapsed().as_secs_f64() * 1e3;
    let t1 = Instant::now();
    let mut factor =
        SymmetricFactor::new(a.pattern.symbolic(), None, Par::Seq).expect("symbolic analysis");
    factor
        .refactor_llt(&a)
        .expect("Laplace–Beltrami matrix is SPD");
    factor.solve_in_place(&mut b);
    let solve_ms = t1.elapsed().as_secs_f64() * 1e3;
    let u = b;

    let cut = &fe.cut;
    let l2 = asm
        .integrate(|t| {
            let d = asm.tet_dofs(t);
            cut.quad
                .range(t)
                .map(|q| {
                    let e = local::interpolate(cut, &d, q, &u) - exact.value(&unit(&cut.quad.x[q]));
                    cut.quad.weight[q] * e * e
                })
                .sum()
        })
        .sqrt();
    let h1 = asm
        .integrate(|t| {
            let d = asm.tet_dofs(t);
            let g = local::gradient(cut, &d, t, &u);
            cut.quad
                .range(t)
                .map(|q| {
                    let x = cut.quad.x[q];
                    let n = cut.quad.normal[q];
                    let gh = tangential(&n, &g);
                    let ge = exact.surface_grad(&unit(&x)) / (x - centre).norm();
                    cut.quad.weight[q] * (gh - ge).norm_squared()
                })
                .sum()
        })
        .sqrt();
    LbResult {
        h: fe.h(),
        dofs: fe.n_dofs(),
        l2,
        h1,
        assemble_ms,
        solve_ms,
    }
}

/// The convergence table over `levels`.
pub fn table(
    levels: std::ops::RangeInclusive<u32>,
    sphere: Sphere,
    exact: &dyn SurfaceSolution,
    name: &str,
) -> ConvergenceTable {
    let expected = [("L2", 1.8, 2.2), ("H1", 0.9, 1.3)];
    tabulate(
        name,
        &expected,
        levels.map(|level| (level, solve(level, sphere, exact))),
    )
}

/// One table row per (level, result).
fn tabulate(
    name: &str,
    expected: &[(&str, f64, f64)],
    results: impl Iterator<Item = (u32, LbResult)>,
) -> ConvergenceTable {
    let mut table = ConvergenceTable::new(name, "h", expected);
    for (level, r) in results {
        table.rows.push(Row {
            level,
            h: r.h,
            dofs: r.dofs,
            errors: vec![("L2".into(), r.l2), ("H1".into(), r.h1)],
            iterations: 1,
            t_ms: r.assemble_ms + r.solve_ms,
        });
    }
    table
}

/// The same problem in the P2 trace space (on the same piecewise planar Γ_h, so the
/// O(h²) geometry error caps both rates at 2: L2 stays at 2 and H1 improves from 1 to 2).
pub fn solve_p2(level: u32, sphere: Sphere, exact: &dyn SurfaceSolution) -> LbResult {
    use crate::assembly::{Assembler, p2 as k2};
    use crate::cut::CutMesh;
    use crate::mesh::BandMesh;
    use crate::space::{DofMap, P2};
    assert!(
        (sphere.radius - 1.0).abs() < 1e-14,
        "exact solutions live on the unit sphere"
    );
    let t0 = Instant::now();
    let mesh = BandMesh::new(level, &sphere);
    let cut = CutMesh::new(&mesh, &sphere);
    let space = P2::new(&mesh);
    let asm: Assembler<10> = Assembler::new(&mesh, &space);
    let centre = sphere.centre();
    let unit = |x: &nalgebra::Vector3<f64>| (x - centre).normalize();
    // ρ = h as for P1 (ρ = 1/h gave the same rates once the stiffness used P_h).
    let rho = mesh.h;
    let mut a = asm.new_matrix();
    asm.assemble_matrix(&mut a, |t, l| {
        let (mut m, mut k, mut s) = ([[0.0; 10]; 10], [[0.0; 10]; 10], [[0.0; 10]; 10]);
        k2::mass(&cut, t, &mut m);
        k2::stiffness(&cut, t, &mut k);
        k2::normal_gradient(&mesh, &cut, t, &mut s);
        for i in 0..10 {
            for j in 0..10 {
                l[i][j] = m[i][j] + k[i][j] + rho * s[i][j];
            }
        }
    });
    let mut b = vec![0.0; space.n_dofs()];
    asm.assemble_vector(&mut b, |t, l| {
        k2::load(&cut, t, |q| exact.rhs(&unit(&cut.quad.x[q])), l)
    });
    let assemble_ms = t0.elapsed().as_secs_f64() * 1e3;
    let t1 = Instant::now();
    let perm = crate::ordering::nested_dissection(&a.pattern);
    let mut factor = SymmetricFactor::new(a.pattern.symbolic(), Some(&perm), Par::Seq)
        .expect("symbolic analysis");
    factor
        .refactor_llt(&a)
        .expect("P2 Laplace–Beltrami matrix is SPD");
    factor.solve_in_place(&mut b);
    let solve_ms = t1.elapsed().as_secs_f64() * 1e3;
    let u = b;
    let (l2, h1) = {
        let e = |t: usize| {
            let d = asm.tet_dofs(t);
            cut.quad
                .range(t)
                .map(|q| {
                    let x = cut.quad.x[q];
                    // H1 error as ‖∇_{Γ_h}(u_h − u^e)‖ with the facet normal n_h
                    // (Reusken, IMA J. Numer. Anal. 35 (2015)).
                    let n = cut.normal_h[t];
                    let (v, g) = k2::evaluate(&cut, &d, t, q, &u);
                    let ge = exact.surface_grad(&unit(&x)) / (x - centre).norm();
                    let (gh, ge) = (tangential(&n, &g), tangential(&n, &ge));
                    let w = cut.quad.weight[q];
                    (
                        w * (v - exact.value(&unit(&x))).powi(2),
                        w * (gh - ge).norm_squared(),
                    )
                })
                .fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1))
        };
        let l2 = asm.integrate(|t| e(t).0).sqrt();
        let h1 = asm.integrate(|t| e(t).1).sqrt();
        (l2, h1)
    };
    LbResult {
        h: mesh.h,
        dofs: space.n_dofs(),
        l2,
        h1,
        assemble_ms,
        solve_ms,
    }
}

/// The P2 convergence table over `levels`.
pub fn table_p2(
    levels: std::ops::RangeInclusive<u32>,
    sphere: Sphere,
    exact: &dyn SurfaceSolution,
    name: &str,
) -> ConvergenceTable {
    let expected = [("L2", 1.8, 2.3), ("H1", 1.8, 2.3)];
    tabulate(
        name,
        &expected,
        levels.map(|level| (level, solve_p2(level, sphere, exact))),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::verify::exact::{LbHarmonic, LbXy};

    fn check(t: &ConvergenceTable) {
        println!("{}", t.to_markdown());
        for (k, (lo, hi)) in [(0, (1.8, 2.3)), (1, (0.9, 1.4))] {
            let rates = t.rates(k);
            let last = *rates.last().unwrap();
            assert!((lo..hi).contains(&last), "{}\n{rates:?}", t.to_markdown());
        }
    }

    #[test]
    fn p1_converges_at_rate_two_in_l2_and_one_in_h1() {
        check(&table(2..=5, Sphere::unit(), &LbXy, "lb-xy"));
    }

    #[test]
    fn p2_converges_at_rate_two_in_l2_and_h1_on_the_planar_surface() {
        let t = table_p2(2..=4, Sphere::unit(), &LbHarmonic { l: 3 }, "lb-p2");
        println!("{}", t.to_markdown());
        for k in 0..2 {
            let r = *t.rates(k).last().unwrap();
            assert!((1.8..2.4).contains(&r), "{}", t.to_markdown());
        }
    }

    #[test]
    fn rates_hold_with_the_centre_moved_off_the_grid_lines() {
        let sphere = Sphere {
            centre: [0.0731, -0.0459, 0.0267],
            radius: 1.0,
        };
        check(&table(
            2..=5,
            sphere,
            &LbHarmonic { l: 3 },
            "lb-harmonic3-shifted",
        ));
    }
}
