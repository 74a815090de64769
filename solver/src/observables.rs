//! Observables of a phase field on Γ_h (docs/numerics.md, “Initial conditions and observables”).
//!
//! - area fraction ∫c / ∫1;
//! - perimeter, two ways: the published estimate p = 2π ∫ ε̂ |∇_Γ c|² (for an equilibrium
//!   tanh profile this is 2π/(6√2) ≈ 0.74 times the interface length), and the length of
//!   the c = ½ isoline of the P1 field, straight per facet;
//! - domain counts: connected components of {c > ½} (l_o) and {c < ½} (l_d) over the
//!   facets of Γ_h, a facet's phase taken from c at its centroid and facets adjacent
//!   through a shared edge (union–find); components smaller than a minimum area can be
//!   ignored; the minority phase's count is `domain_count`;
//! - Cahn–Hilliard energy E = ∫ f0(c) + ε̂²/2 |∇_Γ c|², f0 the run's bulk potential
//!   (`model::constitutive::Potential`).

use crate::assembly::local;
use crate::discretization::SurfaceP1;
use crate::model::constitutive::Potential;
use std::collections::HashMap;

pub use raftsweep_contract::sample::Sample;

/// Domain-count results.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DomainCounts {
    pub lo: u32,
    pub ld: u32,
}

/// Precomputed facet adjacency for the domain counts.
pub struct Observer {
    /// Pairs of facets sharing an edge of Γ_h.
    neighbours: Vec<(u32, u32)>,
    /// Ignore components with area (in R²) below this.
    pub min_domain_area: f64,
}

impl Observer {
    pub fn new(fe: &SurfaceP1, min_domain_area: f64) -> Self {
        let mut by_edge: HashMap<(u32, u32), u32> = HashMap::new();
        let mut neighbours = Vec::new();
        for (f, facet) in fe.cut.facets.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (facet.points[k], facet.points[(k + 1) % 3]);
                let key = (a.min(b), a.max(b));
                if let Some(g) = by_edge.remove(&key) {
                    neighbours.push((g, f as u32));
                } else {
                    by_edge.insert(key, f as u32);
                }
            }
        }
        Self {
            neighbours,
            min_domain_area,
        }
    }

    /// ∫c / ∫1 over Γ_h.
    pub fn area_fraction(&self, fe: &SurfaceP1, c: &[f64]) -> f64 {
        fe.integral(c) / fe.cut.surface_area()
    }

    /// Published perimeter estimate 2π ∫ ε̂ |∇_Γ c|², in units of R.
    pub fn perimeter(&self, fe: &SurfaceP1, c: &[f64], eps: f64) -> f64 {
        2.0 * std::f64::consts::PI * eps * fe.stiffness.quadratic_form(c)
    }

    /// Length of the c = ½ isoline of the P1 field (units of R).
    pub fn isoline_length(&self, fe: &SurfaceP1, c: &[f64]) -> f64 {
        let cut = &fe.cut;
        crate::linalg::deterministic_sum(cut.facets.len(), |f| {
            let facet = &cut.facets[f];
            let p = facet.points.map(|i| &cut.points[i as usize]);
            let v = p.map(|p| p.interpolate(c) - 0.5);
            let mut crossings = [nalgebra::Vector3::zeros(); 2];
            let mut n = 0;
            for k in 0..3 {
                let (a, b) = (k, (k + 1) % 3);
                if (v[a] >= 0.0) != (v[b] >= 0.0) && n < 2 {
                    let s = v[a] / (v[a] - v[b]);
                    crossings[n] = p[a].x * (1.0 - s) + p[b].x * s;
                    n += 1;
                }
            }
            if n == 2 {
                (crossings[0] - crossings[1]).norm()
            } else {
                0.0
            }
        })
    }

    /// Connected components of each phase over the facets.
    pub fn domains(&self, fe: &SurfaceP1, c: &[f64]) -> DomainCounts {
        let cut = &fe.cut;
        let n = cut.facets.len();
        let phase: Vec<bool> = cut
            .facets
            .iter()
            .map(|f| {
                f.points
                    .iter()
                    .map(|&i| cut.points[i as usize].interpolate(c))
                    .sum::<f64>()
                    / 3.0
                    > 0.5
            })
            .collect();
        let mut uf = UnionFind::new(n);
        for &(a, b) in &self.neighbours {
            if phase[a as usize] == phase[b as usize] {
                uf.union(a as usize, b as usize);
            }
        }
        let mut area: HashMap<usize, (bool, f64)> = HashMap::new();
        for (f, facet) in cut.facets.iter().enumerate() {
            let e = area.entry(uf.find(f)).or_insert((phase[f], 0.0));
            e.1 += facet.area;
        }
        let mut counts = DomainCounts::default();
        for (is_lo, a) in area.values() {
            if *a >= self.min_domain_area {
                if *is_lo {
                    counts.lo += 1;
                } else {
                    counts.ld += 1;
                }
            }
        }
        counts
    }
}

/// E_CH = ∫ f0(c) + ε̂²/2 |∇_Γ c|² of the symmetric well f0 = c²(1−c)²/4, extended
/// convexly outside [0, 1] ([`energy_with_potential`] with [`Potential::SYMMETRIC`]).
pub fn energy(fe: &SurfaceP1, c: &[f64], eps: f64) -> f64 {
    energy_with_potential(fe, c, eps, Potential::SYMMETRIC)
}

/// E_CH = ∫ f0(c) + ε̂²/2 |∇_Γ c|² of the bulk potential `potential` (extended convexly
/// outside [0, 1]): the energy the Cahn–Hilliard step with that potential dissipates.
pub fn energy_with_potential(fe: &SurfaceP1, c: &[f64], eps: f64, potential: Potential) -> f64 {
    let a = &fe.assembler;
    let bulk = a.integrate(|t| {
        let d = a.tet_dofs(t);
        fe.cut
            .quad
            .range(t)
            .map(|q| fe.cut.quad.weight[q] * potential.f0(local::interpolate(&fe.cut, &d, q, c)))
            .sum()
    });
    bulk + 0.5 * eps * eps * fe.stiffness.quadratic_form(c)
}

struct UnionFind {
    parent: Vec<u32>,
}

impl UnionFind {
    fn new(n: usize) -> Self {
        Self {
            parent: (0..n as u32).collect(),
        }
    }
    fn find(&mut self, mut x: usize) -> usize {
        while self.parent[x] as usize != x {
            let p = self.parent[x] as usize;
            self.parent[x] = self.parent[p];
            x = p;
        }
        x
    }
    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            self.parent[ra.max(rb)] = ra.min(rb) as u32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::levelset::Sphere;
    use std::f64::consts::PI;

    fn fe() -> SurfaceP1 {
        SurfaceP1::new(4, Sphere::unit())
    }

    #[test]
    fn a_polar_cap_is_one_domain_with_the_right_area_and_rim_length() {
        let fe = fe();
        let obs = Observer::new(&fe, 0.0);
        // c = 1 above z = 0.5: a cap of area 2π(1 − 0.5) = π, rim length 2π·sin(60°).
        let c: Vec<f64> = fe
            .mesh
            .vertices
            .iter()
            .map(|x| if x.z / x.norm() > 0.5 { 1.0 } else { 0.0 })
            .collect();
        assert_eq!(obs.domains(&fe, &c), DomainCounts { lo: 1, ld: 1 });
        let smooth: Vec<f64> = fe
            .mesh
            .vertices
            .iter()
            .map(|x| 0.5 + (x.z / x.norm() - 0.5))
            .collect();
        let len = obs.isoline_length(&fe, &smooth);
        let exact = 2.0 * PI * (3f64.sqrt() / 2.0);
        assert!((len - exact).abs() / exact < 0.01, "{len} vs {exact}");
        let af = obs.area_fraction(
            &fe,
            &smooth
                .iter()
                .map(|&v| if v > 0.5 { 1.0 } else { 0.0 })
                .collect::<Vec<_>>(),
        );
        assert!((af - 0.25).abs() < 0.05, "{af}");
    }

    #[test]
    fn six_caps_count_as_six_lo_domains_and_one_ld_domain() {
        let fe = fe();
        let dirs = crate::ic::raft_centres(6).unwrap();
        let c: Vec<f64> = fe
            .mesh
            .vertices
            .iter()
            .map(|x| {
                let y = x / x.norm();
                let near = dirs.iter().any(|d| y.dot(d) > 0.9);
                if near { 1.0 } else { 0.0 }
            })
            .collect();
        let obs = Observer::new(&fe, 0.0);
        assert_eq!(obs.domains(&fe, &c), DomainCounts { lo: 6, ld: 1 });
        // A minimum area larger than a cap (2π(1−0.9) ≈ 0.63) hides them all.
        let big = Observer::new(&fe, 1.0);
        assert_eq!(big.domains(&fe, &c).lo, 0);
    }
}
