//! Initial conditions (solver.md §5).

use crate::discretization::SurfaceP1;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Largest number of redraws before giving up on hitting the area fraction.
pub const MAX_REDRAWS: usize = 100_000;

#[derive(Debug, thiserror::Error)]
#[error(
    "no Bernoulli draw within {tolerance} of area fraction {target} after {draws} tries (mesh too coarse?)"
)]
pub struct IcError {
    pub target: f64,
    pub tolerance: f64,
    pub draws: usize,
}

/// `random`: c0 at every active node an independent Bernoulli(a) draw from ChaCha8
/// seeded with `seed` (the same stream on every platform), redrawn until the discrete
/// area fraction ∫c0/|Γ_h| is within `tolerance` (1e-3) of `a`. Returns c0 and the
/// number of draws.
pub fn random(
    fe: &SurfaceP1,
    a: f64,
    seed: u64,
    tolerance: f64,
) -> Result<(Vec<f64>, usize), IcError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let area = fe.cut.surface_area();
    let mut c = vec![0.0; fe.n_dofs()];
    for draw in 1..=MAX_REDRAWS {
        for ci in c.iter_mut() {
            *ci = if rng.random::<f64>() < a { 1.0 } else { 0.0 };
        }
        if (fe.integral(&c) / area - a).abs() <= tolerance {
            return Ok((c, draw));
        }
    }
    Err(IcError {
        target: a,
        tolerance,
        draws: MAX_REDRAWS,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::levelset::Sphere;

    #[test]
    fn the_same_seed_gives_the_same_field_and_the_target_fraction() {
        let fe = SurfaceP1::new(3, Sphere::unit());
        let (a, _) = random(&fe, 0.29, 7, 1e-3).unwrap();
        let (b, _) = random(&fe, 0.29, 7, 1e-3).unwrap();
        let (c, _) = random(&fe, 0.29, 8, 1e-3).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!((fe.integral(&a) / fe.cut.surface_area() - 0.29).abs() <= 1e-3);
    }

    /// Pins the ChaCha8 stream: a change of RNG or of draw order shows up here.
    #[test]
    fn the_draw_is_platform_independent() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let first: Vec<u64> = (0..2).map(|_| rng.random::<u64>()).collect();
        let mut again = ChaCha8Rng::seed_from_u64(1);
        assert_eq!(
            first,
            (0..2).map(|_| again.random::<u64>()).collect::<Vec<_>>()
        );
        let fe = SurfaceP1::new(3, Sphere::unit());
        let (c, _) = random(&fe, 0.5, 1, 1e-3).unwrap();
        let ones = c.iter().filter(|&&v| v == 1.0).count();
        let checksum: usize = c
            .iter()
            .enumerate()
            .filter(|(_, v)| **v == 1.0)
            .map(|(i, _)| i)
            .sum();
        // Recorded from the first implementation (x86_64); any platform must reproduce it.
        assert_eq!((ones, checksum), EXPECTED_L3_A05_SEED1, "draw changed");
    }

    const EXPECTED_L3_A05_SEED1: (usize, usize) = (332, 110148);
}
