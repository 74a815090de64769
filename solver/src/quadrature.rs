//! Quadrature rules on the reference triangle and tetrahedron, named by their
//! exactness degree (the fenris convention).
//!
//! Points are barycentric coordinates; weights sum to 1 (multiply by the measure).

/// A rule with barycentric points on a simplex with `N` vertices.
pub struct Rule<const N: usize> {
    pub points: &'static [[f64; N]],
    pub weights: &'static [f64],
}

const A1: f64 = 0.059_715_871_789_770;
const B1: f64 = 0.470_142_064_105_115;
const A2: f64 = 0.797_426_985_353_087;
const B2: f64 = 0.101_286_507_323_456;
const W0: f64 = 0.225;
const W1: f64 = 0.132_394_152_788_506;
const W2: f64 = 0.125_939_180_544_827;

/// Dunavant's 7-point rule, exact for polynomials of degree 5 on triangles
/// (D. A. Dunavant, IJNME 21 (1985) 1129, Table 5). Used on every Γ_h facet so that
/// products of two P2 functions are integrated exactly (docs/numerics.md, “Quadrature and stabilization”).
pub const TRI_DEGREE_5: Rule<3> = Rule {
    points: &[
        [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0],
        [A1, B1, B1],
        [B1, A1, B1],
        [B1, B1, A1],
        [A2, B2, B2],
        [B2, A2, B2],
        [B2, B2, A2],
    ],
    weights: &[W0, W1, W1, W1, W2, W2, W2],
};

const TA: f64 = 0.585_410_196_624_968_5;
const TB: f64 = 0.138_196_601_125_010_5;

/// The 4-point rule exact for degree 2 on tetrahedra (Keast 1986, rule 2). Enough for
/// the P1 normal-gradient stabilization, whose integrand n nᵀ is smooth.
pub const TET_DEGREE_2: Rule<4> = Rule {
    points: &[
        [TA, TB, TB, TB],
        [TB, TA, TB, TB],
        [TB, TB, TA, TB],
        [TB, TB, TB, TA],
    ],
    weights: &[0.25, 0.25, 0.25, 0.25],
};

#[cfg(test)]
mod tests {
    use super::*;

    /// ∫_T λ₁^a λ₂^b λ₃^c = 2 a! b! c! / (a+b+c+2)! · |T|.
    fn exact_tri(a: u32, b: u32, c: u32) -> f64 {
        let f = |n: u32| (1..=n).map(f64::from).product::<f64>();
        2.0 * f(a) * f(b) * f(c) / f(a + b + c + 2)
    }

    #[test]
    fn triangle_rule_integrates_all_degree_5_monomials_exactly() {
        for a in 0..=5 {
            for b in 0..=5 - a {
                for c in 0..=5 - a - b {
                    let q: f64 = TRI_DEGREE_5
                        .points
                        .iter()
                        .zip(TRI_DEGREE_5.weights)
                        .map(|(p, w)| {
                            w * p[0].powi(a as i32) * p[1].powi(b as i32) * p[2].powi(c as i32)
                        })
                        .sum();
                    // Reference measure is 1/2 in the formula's normalisation.
                    assert!(
                        (q - exact_tri(a, b, c) / exact_tri(0, 0, 0)).abs() < 1e-13,
                        "{a}{b}{c}"
                    );
                }
            }
        }
    }

    #[test]
    fn tetrahedron_rule_integrates_degree_2_exactly() {
        // ∫ λ_i² = 2·3!/5! |T| = |T|/10, ∫ λ_i λ_j = |T|/20.
        let sq: f64 = TET_DEGREE_2
            .points
            .iter()
            .zip(TET_DEGREE_2.weights)
            .map(|(p, w)| w * p[0] * p[0])
            .sum();
        let mix: f64 = TET_DEGREE_2
            .points
            .iter()
            .zip(TET_DEGREE_2.weights)
            .map(|(p, w)| w * p[0] * p[1])
            .sum();
        assert!((sq - 0.1).abs() < 1e-14 && (mix - 0.05).abs() < 1e-14);
    }
}
