//! Constitutive functions of the Cahn–Hilliard model (docs/numerics.md, “The model”): the double-well
//! bulk free energy f0, its derivative and the degenerate mobility m. Kernels receive
//! them as functions, so assembly knows the forms and the model knows the material.

/// Double-well f0(c) = c²(1−c)²/4 on [0, 1], extended outside by the C¹ convex
/// quadratics c²/4 (c < 0) and (c−1)²/4 (c > 1), matching f0'' = ½ at both wells.
/// Random initial data overshoot [0, 1]; the quartic would turn concave there.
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

    #[test]
    fn the_mobility_vanishes_outside_the_two_phase_range() {
        assert_eq!(mobility(-0.1), 0.0);
        assert_eq!(mobility(1.2), 0.0);
        assert_eq!(mobility(0.5), 0.25);
    }
}
