//! Constitutive functions of the Cahn–Hilliard model (docs/numerics.md, “The model”): the double-well
//! bulk free energy f0, its derivative and the degenerate mobility m. Kernels receive
//! them as functions, so assembly knows the forms and the model knows the material.
//!
//! The bulk potential is a one-parameter family ([`Potential`], docs/numerics.md, “The
//! bulk potential”): f0'(c) = c(c − 1)(c − a) with the middle root a, the configuration's
//! `potential_root`. The default a = ½ is the symmetric well [`f0`], [`f0_prime`].

use raftsweep_contract::config::{SYMMETRIC_POTENTIAL_ROOT, potential_max_curvature};
use serde::Serialize;

/// Double-well f0(c) = c²(1−c)²/4 on [0, 1], extended outside by the C¹ convex
/// quadratics c²/4 (c < 0) and (c−1)²/4 (c > 1), matching f0'' = ½ at both wells.
/// Random initial data overshoot [0, 1]; the quartic would turn concave there.
/// ([`Potential::SYMMETRIC`]; its arithmetic is kept as it was before the family.)
#[inline]
pub fn f0(c: f64) -> f64 {
    if c < 0.0 {
        0.25 * c * c
    } else if c > 1.0 {
        0.25 * (c - 1.0) * (c - 1.0)
    } else {
        0.25 * c * c * (1.0 - c) * (1.0 - c)
    }
}

/// f0'(c) = c(1−c)(1−2c)/2 on [0, 1], linear outside (the derivative of [`f0`]).
#[inline]
pub fn f0_prime(c: f64) -> f64 {
    if c < 0.0 {
        0.5 * c
    } else if c > 1.0 {
        0.5 * (c - 1.0)
    } else {
        0.5 * c * (1.0 - c) * (1.0 - 2.0 * c)
    }
}

/// The bulk potential with middle root a = `root` of its derivative:
///
///   f0'(c) = c(c − 1)(c − a),   f0(c) = c⁴/4 − (1+a)c³/3 + a c²/2   on [0, 1],
///
/// so f0(0) = 0, f0(1) = (2a − 1)/12 and the wells at 0 and 1 have curvatures
/// f0''(0) = a and f0''(1) = 1 − a. Outside [0, 1] it is continued by the C¹ convex
/// quadratics a c²/2 (c < 0) and f0(1) + (1 − a)(c − 1)²/2 (c > 1), which match value,
/// slope and the wells' curvature, so f0'' is bounded by max(a, 1 − a) on ℝ
/// ([`Self::max_curvature`]). a = ½ ([`Self::SYMMETRIC`]) evaluates [`f0`] and
/// [`f0_prime`] themselves, bit for bit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Potential {
    pub root: f64,
}

impl Default for Potential {
    fn default() -> Self {
        Self::SYMMETRIC
    }
}

impl Potential {
    /// a = ½: f0 = c²(1−c)²/4.
    pub const SYMMETRIC: Self = Self {
        root: SYMMETRIC_POTENTIAL_ROOT,
    };

    /// The potential with middle root `root` (the configuration validates its range).
    pub fn new(root: f64) -> Self {
        Self { root }
    }

    fn is_symmetric(self) -> bool {
        self.root == SYMMETRIC_POTENTIAL_ROOT
    }

    /// f0(c), extended outside [0, 1] (type docs).
    #[inline]
    pub fn f0(self, c: f64) -> f64 {
        if self.is_symmetric() {
            return f0(c);
        }
        let a = self.root;
        if c < 0.0 {
            0.5 * a * c * c
        } else if c > 1.0 {
            let d = c - 1.0;
            self.f0_at_one() + 0.5 * (1.0 - a) * d * d
        } else {
            // c²(3c² − 4(1+a)c + 6a)/12
            c * c * ((3.0 * c - 4.0 * (1.0 + a)) * c + 6.0 * a) / 12.0
        }
    }

    /// f0'(c) = c(c − 1)(c − a) on [0, 1], linear outside (the derivative of
    /// [`Self::f0`]).
    #[inline]
    pub fn f0_prime(self, c: f64) -> f64 {
        if self.is_symmetric() {
            return f0_prime(c);
        }
        let a = self.root;
        if c < 0.0 {
            a * c
        } else if c > 1.0 {
            (1.0 - a) * (c - 1.0)
        } else {
            c * (c - 1.0) * (c - a)
        }
    }

    /// f0''(c) = 3c² − 2(1+a)c + a on [0, 1], a below and 1 − a above.
    pub fn f0_second(self, c: f64) -> f64 {
        let a = self.root;
        if c < 0.0 {
            a
        } else if c > 1.0 {
            1.0 - a
        } else {
            (3.0 * c - 2.0 * (1.0 + a)) * c + a
        }
    }

    /// f0(1) − f0(0) = (2a − 1)/12: negative (the l_o well at c = 1 deeper) for a < ½.
    pub fn f0_at_one(self) -> f64 {
        (2.0 * self.root - 1.0) / 12.0
    }

    /// max |f0''| over ℝ = max(a, 1 − a) (`raftsweep_contract::config::
    /// potential_max_curvature`): the Lipschitz constant of f0' that the linear
    /// stabilization β of the Cahn–Hilliard step must dominate (`model::ch`).
    pub fn max_curvature(self) -> f64 {
        potential_max_curvature(self.root)
    }
}

/// Degenerate mobility m(c) = max(c(1−c), 0).
#[inline]
pub fn mobility(c: f64) -> f64 {
    (c * (1.0 - c)).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn double_well_extension_is_c1_and_its_derivative_matches() {
        for c in [-0.3, 0.0, 0.2, 0.5, 0.9, 1.0, 1.4] {
            let d = 1e-6;
            let fd = (f0(c + d) - f0(c - d)) / (2.0 * d);
            assert!((fd - f0_prime(c)).abs() < 1e-8, "{c}");
        }
    }

    const ROOTS: [f64; 6] = [0.05, 0.125, 0.3, 0.5, 0.71, 0.95];
    const POINTS: [f64; 11] = [-0.7, -0.3, -1e-3, 0.1, 0.2, 0.45, 0.6, 0.9, 0.999, 1.2, 1.8];

    #[test]
    fn the_derivative_of_every_potential_is_its_f0_prime_and_f0_second() {
        for a in ROOTS {
            let p = Potential::new(a);
            for c in POINTS {
                let d = 1e-6;
                let fd = (p.f0(c + d) - p.f0(c - d)) / (2.0 * d);
                assert!((fd - p.f0_prime(c)).abs() < 1e-9, "a = {a}, c = {c}");
                let fd2 = (p.f0_prime(c + d) - p.f0_prime(c - d)) / (2.0 * d);
                assert!((fd2 - p.f0_second(c)).abs() < 1e-8, "a = {a}, c = {c}");
                assert!(
                    p.f0_second(c).abs() <= p.max_curvature(),
                    "a = {a}, c = {c}"
                );
            }
            // f0' = c(c − 1)(c − a): its roots.
            for r in [0.0, a, 1.0] {
                assert!(p.f0_prime(r).abs() < 1e-16, "a = {a}, root {r}");
            }
        }
    }

    #[test]
    fn every_potential_is_c1_at_both_wells_with_curvatures_a_and_one_minus_a() {
        for a in ROOTS {
            let p = Potential::new(a);
            // Each well, its curvature, and a point of the quadratic extension beyond it.
            for (x, curvature, beyond) in [(0.0, a, -0.1), (1.0, 1.0 - a, 1.1)] {
                for d in [1e-7, 1e-9] {
                    let (below, above) = (x - d, x + d);
                    assert!((p.f0(below) - p.f0(above)).abs() < 1e-12, "a = {a}, {x}");
                    assert!(
                        (p.f0_prime(below) - p.f0_prime(above)).abs() < 2.0 * d,
                        "a = {a}, {x}"
                    );
                }
                assert_eq!(p.f0_prime(x), 0.0, "a = {a}, {x}");
                assert_eq!(p.f0_second(beyond), curvature, "a = {a}, {x}");
                assert!((p.f0_second(x) - curvature).abs() < 1e-15, "a = {a}, {x}");
            }
            assert_eq!(p.f0(0.0), 0.0);
            assert!((p.f0(1.0) - p.f0_at_one()).abs() < 1e-15, "a = {a}");
        }
    }

    #[test]
    fn the_default_root_is_the_symmetric_well_bit_for_bit() {
        let p = Potential::default();
        assert_eq!(p, Potential::SYMMETRIC);
        assert_eq!(p.root, 0.5);
        let mut c = -2.0;
        while c <= 3.0 {
            assert_eq!(p.f0(c).to_bits(), f0(c).to_bits(), "{c}");
            assert_eq!(p.f0_prime(c).to_bits(), f0_prime(c).to_bits(), "{c}");
            c += 1.0 / 1024.0 + 1e-9;
        }
        assert_eq!(p.max_curvature(), 0.5);
        assert_eq!(p.f0_at_one(), 0.0);
        // The general formula agrees to rounding (its sum cancels near c = 1, which is
        // one reason the default keeps the factored form).
        let general = |c: f64| c * c * ((3.0 * c - 6.0) * c + 3.0) / 12.0;
        for c in POINTS.into_iter().filter(|c| (0.0..=1.0).contains(c)) {
            assert!((general(c) - f0(c)).abs() < 1e-15, "{c}");
        }
    }

    /// The DROPS variant a = c₀/4 = 0.125: wells at 0 and 1, the one at 1 deeper by
    /// (1 − 2a)/12 = 1/16, the barrier at c = a.
    #[test]
    fn the_biased_potential_has_its_wells_at_0_and_1_and_the_deeper_at_1() {
        let a = 0.125;
        let p = Potential::new(a);
        assert_eq!(p.f0(1.0) - p.f0(0.0), (2.0 * a - 1.0) / 12.0);
        assert_eq!(p.f0(1.0) - p.f0(0.0), -1.0 / 16.0);
        // Local minima at 0 and 1 (f0' changes sign from − to +), the maximum at a.
        let d = 1e-3;
        for x in [0.0, 1.0] {
            assert!(p.f0_prime(x - d) < 0.0 && p.f0_prime(x + d) > 0.0, "{x}");
            assert!(p.f0(x - d) > p.f0(x) && p.f0(x + d) > p.f0(x), "{x}");
            assert!(p.f0_second(x) > 0.0, "{x}");
        }
        assert!(p.f0_prime(a - d) > 0.0 && p.f0_prime(a + d) < 0.0);
        assert!(p.f0_second(a) < 0.0);
        // On a fine grid the global minimum is the well at 1, and f0 ≥ f0(0) below a.
        let grid: Vec<f64> = (0..=3000).map(|i| -1.0 + i as f64 * 1e-3).collect();
        assert!(grid.iter().all(|&c| p.f0(c) >= p.f0(1.0)));
        assert!(grid.iter().filter(|&&c| c <= a).all(|&c| p.f0(c) >= 0.0));
        assert_eq!(p.max_curvature(), 0.875);
    }

    #[test]
    fn the_mobility_vanishes_outside_the_two_phase_range() {
        assert_eq!(mobility(-0.1), 0.0);
        assert_eq!(mobility(1.2), 0.0);
        assert_eq!(mobility(0.5), 0.25);
    }
}
