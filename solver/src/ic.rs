//! Initial conditions (docs/numerics.md, “Initial conditions and observables”).

use crate::discretization::SurfaceP1;
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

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

    /// Pins the ChaCha8 stream and the draw (values recorded on x86_64): a change of
    /// RNG, of its version or of the draw order shows up here.
    #[test]
    fn the_draw_is_platform_independent() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let first = rng.random::<u64>();
        assert_eq!(first, EXPECTED_FIRST_U64_SEED1, "ChaCha8 stream changed");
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

    const EXPECTED_FIRST_U64_SEED1: u64 = 7424550030962593201;
    const EXPECTED_L3_A05_SEED1: (usize, usize) = (332, 110148);
}

/// Centres of `k` symmetric rafts on the unit sphere: the octahedron (6), the
/// tricapped triangular prism (9, the Tammes configuration: prism height chosen to
/// maximise the smallest separation) and the icosahedron (12).
pub fn raft_centres(k: u32) -> Option<Vec<Vector3<f64>>> {
    match k {
        6 => Some(
            [
                [1.0, 0.0, 0.0],
                [-1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, -1.0, 0.0],
                [0.0, 0.0, 1.0],
                [0.0, 0.0, -1.0],
            ]
            .map(Vector3::from)
            .to_vec(),
        ),
        9 => {
            let points = |alpha: f64| {
                let mut p = Vec::with_capacity(9);
                for j in 0..3 {
                    let az = f64::from(j) * 2.0 * PI / 3.0;
                    for z in [alpha.cos(), -alpha.cos()] {
                        p.push(Vector3::new(
                            az.cos() * alpha.sin(),
                            az.sin() * alpha.sin(),
                            z,
                        ));
                    }
                    let cap = az + PI / 3.0;
                    p.push(Vector3::new(cap.cos(), cap.sin(), 0.0));
                }
                p
            };
            // Polar angle α of the prism vertices: grid search of the smallest separation.
            let best = (1..2000)
                .map(|i| f64::from(i) * (PI / 2.0) / 2000.0)
                .max_by(|a, b| min_separation(&points(*a)).total_cmp(&min_separation(&points(*b))))
                .expect("non-empty search");
            Some(points(best))
        }
        12 => {
            let g = (1.0 + 5f64.sqrt()) / 2.0;
            let mut p = Vec::with_capacity(12);
            for s1 in [1.0, -1.0] {
                for s2 in [1.0, -1.0] {
                    p.push(Vector3::new(0.0, s1, s2 * g).normalize());
                    p.push(Vector3::new(s1, s2 * g, 0.0).normalize());
                    p.push(Vector3::new(s2 * g, 0.0, s1).normalize());
                }
            }
            Some(p)
        }
        _ => None,
    }
}

/// Smallest angle between two of the points (radians).
pub fn min_separation(p: &[Vector3<f64>]) -> f64 {
    let mut best = PI;
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            best = best.min(p[i].dot(&p[j]).clamp(-1.0, 1.0).acos());
        }
    }
    best
}

/// Why rafts cannot be placed.
#[derive(Debug, thiserror::Error)]
pub enum RaftsError {
    #[error("k = {0} rafts are not available (use 6, 9 or 12)")]
    UnsupportedCount(u32),
    #[error("{k} rafts of total area fraction {a} would overlap (largest possible: {max:.3})")]
    Overlap { k: u32, a: f64, max: f64 },
}

/// `rafts`: k preformed l_o domains centred on a symmetric configuration, each a
/// geodesic disc with the equilibrium profile c = ½(1 + tanh((θ_r − θ)/(2√2 ε̂))) in
/// the angle θ from its centre; the radius θ_r is found by bisection so that the
/// discrete ∫c/|Γ_h| equals `a` (to 1e-9).
pub fn rafts(fe: &SurfaceP1, k: u32, a: f64, eps: f64) -> Result<Vec<f64>, RaftsError> {
    let centres = raft_centres(k).ok_or(RaftsError::UnsupportedCount(k))?;
    // Caps of radius θ_r cover k·2π(1 − cos θ_r); they must stay apart by a few ε̂.
    let max_radius = 0.5 * min_separation(&centres) - 3.0 * eps;
    let max_fraction = f64::from(k) * (1.0 - max_radius.cos()) / 2.0;
    if a >= max_fraction {
        return Err(RaftsError::Overlap {
            k,
            a,
            max: max_fraction,
        });
    }
    let field = |radius: f64| -> Vec<f64> {
        let w = 2.0 * 2f64.sqrt() * eps;
        fe.mesh
            .vertices
            .iter()
            .map(|x| {
                let y = x.normalize();
                let theta = centres
                    .iter()
                    .map(|c| c.dot(&y).clamp(-1.0, 1.0).acos())
                    .fold(PI, f64::min);
                0.5 * (1.0 + ((radius - theta) / w).tanh())
            })
            .collect()
    };
    let area = fe.cut.surface_area();
    let (mut lo, mut hi) = (0.0, max_radius + 2.0 * eps);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if fe.integral(&field(mid)) / area < a {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-12 {
            break;
        }
    }
    Ok(field(0.5 * (lo + hi)))
}

#[cfg(test)]
mod raft_tests {
    use super::*;
    use crate::levelset::Sphere;
    use crate::observables::Observer;

    #[test]
    fn raft_centres_are_unit_vectors_with_the_known_separations() {
        let deg = |r: f64| r.to_degrees();
        assert!((deg(min_separation(&raft_centres(6).unwrap())) - 90.0).abs() < 1e-9);
        assert!((deg(min_separation(&raft_centres(12).unwrap())) - 63.4349).abs() < 1e-3);
        // Tammes N = 9: the optimal separation is 70.53°.
        assert!((deg(min_separation(&raft_centres(9).unwrap())) - 70.53).abs() < 0.1);
        for k in [6, 9, 12] {
            let c = raft_centres(k).unwrap();
            assert_eq!(c.len(), k as usize);
            assert!(c.iter().all(|p| (p.norm() - 1.0).abs() < 1e-12));
        }
    }

    #[test]
    fn rafts_hit_the_area_fraction_and_count_as_k_domains() {
        let fe = SurfaceP1::new(4, Sphere::unit());
        let obs = Observer::new(&fe, 0.0);
        for (k, a) in [(6, 0.65), (9, 0.5), (12, 0.64)] {
            let c = rafts(&fe, k, a, 0.02).unwrap();
            assert!((obs.area_fraction(&fe, &c) - a).abs() < 1e-8, "k = {k}");
            assert_eq!(obs.domains(&fe, &c).lo, k, "k = {k}");
        }
        assert!(matches!(
            rafts(&fe, 6, 0.95, 0.02),
            Err(RaftsError::Overlap { .. })
        ));
        assert!(matches!(
            rafts(&fe, 7, 0.5, 0.02),
            Err(RaftsError::UnsupportedCount(7))
        ));
    }
}
