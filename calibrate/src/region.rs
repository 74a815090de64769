//! The confidence region of a calibration: the best evaluated point and every point the
//! seed noise cannot tell from it.
//!
//! With J the objective and SE its jackknife standard error across seeds, point i is a
//! member when J_i − J_best ≤ z·√(SE_i² + SE_best²) (z = 2 by default, [`DEFAULT_Z`]; a
//! missing SE counts as 0, so a one-seed point joins only on a tie). The region's box is
//! the members' per-parameter [min, max]: the parameter ranges the measurements do not
//! rule out, among those tried. It can only be as fine as the points evaluated near the
//! optimum, which is why the optimizer concentrates there. Points with a non-finite
//! objective take no part. Rejected: a box from the GP surrogate's own confidence band,
//! which is only as honest as the GP's fit of the noise, where this uses the noise
//! measured at each point.

use serde::Serialize;

use crate::propose::Evaluated;

/// The z of [`region`] by default: about 95 % for a normal difference.
pub const DEFAULT_Z: f64 = 2.0;

/// The best point and those statistically tied with it, by index into `evaluated`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Region {
    pub best: usize,
    /// Increasing indices, `best` included.
    pub members: Vec<usize>,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
}

/// The best evaluated point (lowest objective) and the points the seed noise cannot tell
/// from it: J_i − J_best ≤ z·sqrt(SE_i² + SE_best²) (a missing SE counts as 0, z = 2 by
/// default); lower/upper are the members' per-parameter min/max. None when `evaluated` is
/// empty (or no objective is finite). The first of equal objectives is the best.
pub fn region(evaluated: &[Evaluated], z: f64) -> Option<Region> {
    let se = |e: &Evaluated| e.std_error.filter(|s| s.is_finite()).unwrap_or(0.0);
    let best = evaluated
        .iter()
        .enumerate()
        .filter(|(_, e)| e.objective.is_finite())
        .min_by(|a, b| a.1.objective.total_cmp(&b.1.objective))?
        .0;
    let b = &evaluated[best];
    let members: Vec<usize> = evaluated
        .iter()
        .enumerate()
        .filter(|(i, e)| {
            *i == best
                || (e.objective.is_finite()
                    && e.objective - b.objective <= z * (se(e).powi(2) + se(b).powi(2)).sqrt())
        })
        .map(|(i, _)| i)
        .collect();
    let dim = b.x.len();
    let mut lower = vec![f64::INFINITY; dim];
    let mut upper = vec![f64::NEG_INFINITY; dim];
    for &i in &members {
        for (j, &v) in evaluated[i].x.iter().take(dim).enumerate() {
            lower[j] = lower[j].min(v);
            upper[j] = upper[j].max(v);
        }
    }
    Some(Region {
        best,
        members,
        lower,
        upper,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn e(x: [f64; 2], objective: f64, std_error: Option<f64>) -> Evaluated {
        Evaluated {
            x: x.to_vec(),
            objective,
            std_error,
        }
    }

    #[test]
    fn the_region_holds_the_points_within_the_noise_of_the_best() {
        let pts = [
            e([10.0, 1e-5], 1.0, Some(0.3)),
            // 1.8 − 1.0 = 0.8 ≤ 2·√(0.3² + 0.4²) = 1.0: a member.
            e([20.0, 2e-5], 1.8, Some(0.4)),
            // 1.3 − 1.0 = 0.3 ≤ 2·√(0² + 0.3²) = 0.6 (its missing SE counts as 0): a member.
            e([5.0, 3e-5], 1.3, None),
            // 2.5 − 1.0 = 1.5 > 2·√(0.5² + 0.3²) = 1.166: out.
            e([100.0, 1e-6], 2.5, Some(0.5)),
            // 1.7 − 1.0 = 0.7 > 2·0.3 = 0.6: out.
            e([1.0, 1e-4], 1.7, Some(0.0)),
            // Non-finite objectives never join.
            e([400.0, 1e-4], f64::NAN, Some(0.1)),
            e([0.5, 1e-4], 0.9, None),
        ];
        // Without the last point the best is index 0.
        let r = region(&pts[..6], DEFAULT_Z).unwrap();
        assert_eq!(r.best, 0);
        assert_eq!(r.members, vec![0, 1, 2]);
        assert_eq!(r.lower, vec![5.0, 1e-5]);
        assert_eq!(r.upper, vec![20.0, 3e-5]);
        // With it: best 6 (0.9, no SE); 0: 0.1 ≤ 2·0.3; 2: 0.4 > 0; 1: 0.9 > 0.8; 4: 0.8 > 0.
        let r = region(&pts, DEFAULT_Z).unwrap();
        assert_eq!((r.best, r.members.clone()), (6, vec![0, 6]));
        assert_eq!((r.lower, r.upper), (vec![0.5, 1e-5], vec![10.0, 1e-4]));
        // z = 0: only ties.
        assert_eq!(region(&pts[..6], 0.0).unwrap().members, vec![0]);
        assert_eq!(region(&[], DEFAULT_Z), None);
        assert_eq!(region(&pts[5..6], DEFAULT_Z), None);
    }
}
