//! What to evaluate next: a space-filling start, then Gaussian-process Bayesian
//! optimization, ask-and-tell, so the service can keep several points in flight.
//!
//! Everything runs in the unit cube of [`Space`]. The start is a maximin Latin hypercube
//! of [`initial_design_size`] = max(5, 2d + 1) rows (5 for one or two parameters, 7 for
//! three): the best of [`LHS_CANDIDATES`] jittered hypercubes drawn from `seed` by their
//! smallest pairwise distance, row i being the i-th point ever issued (evaluated +
//! pending), so a restarted service re-issues the same start. 2d + 1 rather than the
//! usual 10d because each point costs hours of solver time and the objective is smooth
//! in log coordinates; 5 at least so that the first GP sees more than a line.
//!
//! Once the start has been issued, proposals wait (an empty Vec) until [`MIN_EVALUATED`]
//! = 3 points have a finite objective, then come from egobox's `EgorServiceBuilder` +
//! `suggest`: a GP (constant mean, Matérn 5/2 kernel, hyperparameters by likelihood)
//! fitted to ln J of the evaluated points, and log expected improvement maximized for a
//! batch with egobox's q-EI (`configure_qei(batch)`, `QEiStrategy::ConstantLiarMinimum`).
//! Points still being evaluated enter the fit as "constant liars" at the best objective
//! observed (Ginsbourger et al. 2010): the expected improvement vanishes around them, so a
//! batch in flight is not proposed again, and a liar is optimistic, so the search near a
//! promising pending point moves on rather than piling up. Three and not the whole start
//! because the service keeps its workers busy: with a batch of 4 and a start of 5 the last
//! start row and the first model-based points go out while the stragglers finish.
//!
//! Three choices measured on the stand-in (`calibrate-bench`, k and D free; success = best
//! within ×1.5 of the truth and the truth in the region):
//! - ln J, not J: J spans 0.5 (the seed-noise floor) to 40 far away, and a stationary GP
//!   of J spends its length scale on the far slopes; success rose from 13 to 25 of 36
//!   runs (6 truths × 6 optimizer seeds, squared-exponential kernel, whole-cube batches).
//! - Each batch of n is split: ⌈n/2⌉ points from the whole cube, then ⌊n/2⌋ from the box of
//!   half-width [`LOCAL_RADIUS`] around the best point (unit coordinates), the first half
//!   pending as liars; one point at a time alternates by the number of points issued. A
//!   stationary GP's variance makes a whole-cube batch spend up to a third of the budget
//!   on the cube's faces, while the region needs points around the optimum on every side.
//! - Matérn 5/2 rather than the squared exponential, which is too smooth for the kinks the
//!   rounded counts put in J. Over 40 runs (8 truths × 5 seeds): whole-cube batches 55 %
//!   (squared exponential) and 70 % (Matérn), split batches 78 % and 85 %.
//!
//! The search stays global through the first half of each batch and the liars. Rejected:
//! one q-EI batch of n over the whole cube (the 55–70 %); a trust region that shrinks on
//! success (TREGO), which `suggest` does not run and which would need state between calls.
//!
//! Guarantees: a proposal is inside the bounds and more than [`DUPLICATE_TOL`] (max norm,
//! unit coordinates) from every evaluated, pending and other proposed point. An egobox
//! proposal that is not is nudged (a seeded random step of 0.01–0.2) or, failing that,
//! replaced by the farthest of [`FALLBACK_CANDIDATES`] seeded random points from all
//! others; so are missing points when egobox returns fewer than asked. Equal inputs and
//! `seed` give equal outputs (egobox is seeded from `seed` and the number of points).
//! Duplicate evaluated points (within the tolerance, e.g. one point re-run with more
//! seeds) enter the fit once, at their mean objective, since an interpolating GP cannot
//! take two values at one x; points with a non-finite objective enter it not at all but
//! still count as issued and are never proposed again. egobox errors and panics become
//! [`ProposeError::Optimizer`]. Rejected: expected improvement with re-sampling of noisy
//! points (the noise is handled by the seeds and the region, not the optimizer);
//! Kriging-believer liars, which trust a GP fitted to a handful of points (8 of 36 runs
//! succeeded with them).

use std::panic::{AssertUnwindSafe, catch_unwind};

use egobox_ego::{
    CorrelationSpec, EgorServiceBuilder, InfillStrategy, QEiStrategy, RegressionSpec, RuntimeFlags,
};
use ndarray::Array2;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::space::{Space, SpaceError};

/// An evaluated point.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluated {
    /// Physical values, one per bound.
    pub x: Vec<f64>,
    pub objective: f64,
    pub std_error: Option<f64>,
}

/// Why no proposal could be made.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ProposeError {
    #[error(transparent)]
    Space(#[from] SpaceError),
    #[error("{which} point {index} has {got} values for {expected} parameters")]
    Dimension {
        which: &'static str,
        index: usize,
        got: usize,
        expected: usize,
    },
    #[error("the Bayesian optimizer failed: {0}")]
    Optimizer(String),
}

/// Two points closer than this in every unit coordinate are the same point.
pub const DUPLICATE_TOL: f64 = 1e-6;
/// Finite objectives needed before the model-based proposals.
pub const MIN_EVALUATED: usize = 3;
/// Latin hypercubes drawn for the maximin choice of the start.
pub const LHS_CANDIDATES: usize = 64;
/// Half-width, in unit coordinates, of the box around the best point searched by the
/// local half of each batch.
pub const LOCAL_RADIUS: f64 = 0.1;
/// Random points behind a fallback proposal.
pub const FALLBACK_CANDIDATES: usize = 512;

/// How many points the space-filling start has before the model-based proposals:
/// max(5, 2d + 1).
pub fn initial_design_size(dim: usize) -> usize {
    (2 * dim + 1).max(5)
}

/// SplitMix64's finalizer: decorrelates seeds derived from one another.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The start of a calibration in unit coordinates: the maximin one of
/// [`LHS_CANDIDATES`] jittered Latin hypercubes of `initial_design_size(dim)` rows.
pub fn initial_design(dim: usize, seed: u64) -> Vec<Vec<f64>> {
    let n = initial_design_size(dim);
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed ^ 0x4C48_5300));
    let mut best: (f64, Vec<Vec<f64>>) = (f64::NEG_INFINITY, Vec::new());
    for _ in 0..LHS_CANDIDATES {
        let mut rows = vec![vec![0.0; dim]; n];
        for j in 0..dim {
            // A Fisher–Yates permutation of the strata.
            let mut strata: Vec<usize> = (0..n).collect();
            for i in (1..n).rev() {
                strata.swap(i, rng.random_range(0..=i));
            }
            for (row, s) in rows.iter_mut().zip(strata) {
                row[j] = (s as f64 + rng.random::<f64>()) / n as f64;
            }
        }
        let mut spread = f64::INFINITY;
        for (i, a) in rows.iter().enumerate() {
            for b in &rows[i + 1..] {
                spread = spread.min(distance(a, b));
            }
        }
        if spread > best.0 {
            best = (spread, rows);
        }
    }
    best.1
}

/// The Euclidean distance of two unit points.
fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Whether `u` is within [`DUPLICATE_TOL`] of one of `others` in every coordinate.
fn is_duplicate(u: &[f64], others: &[Vec<f64>]) -> bool {
    others
        .iter()
        .any(|o| o.iter().zip(u).all(|(a, b)| (a - b).abs() <= DUPLICATE_TOL))
}

/// `u` if it is new, else a nearby new point, else the farthest new random point; `None`
/// only when the cube is saturated.
fn fresh(u: Vec<f64>, taken: &[Vec<f64>], rng: &mut ChaCha8Rng) -> Option<Vec<f64>> {
    if !is_duplicate(&u, taken) {
        return Some(u);
    }
    for attempt in 0..20 {
        let radius = 0.01 * (1.0 + attempt as f64);
        let v: Vec<f64> = u
            .iter()
            .map(|x| (x + radius * (2.0 * rng.random::<f64>() - 1.0)).clamp(0.0, 1.0))
            .collect();
        if !is_duplicate(&v, taken) {
            return Some(v);
        }
    }
    farthest(u.len(), taken, rng)
}

/// The farthest of [`FALLBACK_CANDIDATES`] random unit points from `taken`, if new.
fn farthest(dim: usize, taken: &[Vec<f64>], rng: &mut ChaCha8Rng) -> Option<Vec<f64>> {
    let mut best: Option<(f64, Vec<f64>)> = None;
    for _ in 0..FALLBACK_CANDIDATES {
        let c: Vec<f64> = (0..dim).map(|_| rng.random::<f64>()).collect();
        let d = taken
            .iter()
            .map(|t| distance(&c, t))
            .fold(f64::INFINITY, f64::min);
        if best.as_ref().is_none_or(|b| d > b.0) {
            best = Some((d, c));
        }
    }
    best.map(|b| b.1).filter(|c| !is_duplicate(c, taken))
}

fn check_dims(
    which: &'static str,
    points: impl Iterator<Item = usize>,
    expected: usize,
) -> Result<(), ProposeError> {
    for (index, got) in points.enumerate() {
        if got != expected {
            return Err(ProposeError::Dimension {
                which,
                index,
                got,
                expected,
            });
        }
    }
    Ok(())
}

/// What the GP models: ln(J − J_min + s), s = J_min when J_min > 0 (plain ln J, the
/// usual case since both terms of the objective are non-negative), else a thousandth of
/// the range (at least 1e-12).
fn log_transform(ys: &[f64]) -> Vec<f64> {
    let (lo, hi) = ys
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &y| {
            (a.min(y), b.max(y))
        });
    let s = if lo > 0.0 {
        lo
    } else {
        (1e-3 * (hi - lo)).max(1e-12)
    };
    ys.iter().map(|y| (y - lo + s).ln()).collect()
}

/// The GP's training data in unit coordinates: the finite evaluated points (duplicates
/// merged at their mean objective), then the pending ones at the best objective.
fn training_data(evaluated: &[(Vec<f64>, f64)], pending: &[Vec<f64>]) -> (Vec<Vec<f64>>, Vec<f64>) {
    let mut xs: Vec<Vec<f64>> = Vec::new();
    let mut sums: Vec<(f64, f64)> = Vec::new();
    for (u, y) in evaluated {
        match xs
            .iter()
            .position(|x| x.iter().zip(u).all(|(a, b)| (a - b).abs() <= DUPLICATE_TOL))
        {
            Some(i) => {
                sums[i].0 += y;
                sums[i].1 += 1.0;
            }
            None => {
                xs.push(u.clone());
                sums.push((*y, 1.0));
            }
        }
    }
    let mut ys = log_transform(&sums.iter().map(|(s, n)| s / n).collect::<Vec<_>>());
    let liar = ys.iter().copied().fold(f64::INFINITY, f64::min);
    for u in pending {
        if !is_duplicate(u, &xs) {
            xs.push(u.clone());
            ys.push(liar);
        }
    }
    (xs, ys)
}

/// `q` points from egobox given the training data (unit coordinates), possibly fewer.
fn suggest(
    xs: &[Vec<f64>],
    ys: &[f64],
    q: usize,
    seed: u64,
    limits: &[(f64, f64)],
) -> Result<Vec<Vec<f64>>, ProposeError> {
    let dim = xs.first().map_or(0, Vec::len);
    if limits.len() != dim {
        return Err(ProposeError::Optimizer(format!(
            "{} bounds for {dim} parameters",
            limits.len()
        )));
    }
    let flat: Vec<f64> = xs.iter().flatten().copied().collect();
    let x = Array2::from_shape_vec((xs.len(), dim), flat)
        .map_err(|e| ProposeError::Optimizer(e.to_string()))?;
    let y = Array2::from_shape_vec((ys.len(), 1), ys.to_vec())
        .map_err(|e| ProposeError::Optimizer(e.to_string()))?;
    let mut xlimits = Array2::zeros((dim, 2));
    for (j, &(lo, hi)) in limits.iter().enumerate() {
        xlimits[[j, 0]] = lo;
        xlimits[[j, 1]] = hi;
    }
    let run = || {
        let egor = EgorServiceBuilder::optimize()
            .configure(|c| {
                c.configure_gp(|gp| {
                    gp.regression_spec(RegressionSpec::CONSTANT)
                        .correlation_spec(CorrelationSpec::MATERN52)
                })
                .infill_strategy(InfillStrategy::LogEI)
                .configure_qei(|qei| qei.batch(q).strategy(QEiStrategy::ConstantLiarMinimum))
                .runtime_flags(RuntimeFlags::none())
                .seed(seed)
            })
            .min_within(&xlimits)
            .map_err(|e| ProposeError::Optimizer(e.to_string()))?;
        Ok::<_, ProposeError>(egor.suggest(&x, &y))
    };
    let out = catch_unwind(AssertUnwindSafe(run)).map_err(|panic| {
        let msg = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "panic".to_string());
        ProposeError::Optimizer(format!("egobox panicked: {msg}"))
    })??;
    if out.ncols() != dim {
        return Err(ProposeError::Optimizer(format!(
            "egobox returned points of {} values for {dim} parameters",
            out.ncols()
        )));
    }
    Ok(out.rows().into_iter().map(|r| r.to_vec()).collect())
}

/// Up to `n` new points (physical values) to evaluate next, given the evaluated points
/// and those still being evaluated (`pending`); see the module documentation. Fewer than
/// `n` while waiting for the start to be evaluated (none at all then, unless rows of the
/// start remain to be issued).
pub fn propose(
    space: &Space,
    evaluated: &[Evaluated],
    pending: &[Vec<f64>],
    n: usize,
    seed: u64,
) -> Result<Vec<Vec<f64>>, ProposeError> {
    space.validate()?;
    let dim = space.dim();
    check_dims("evaluated", evaluated.iter().map(|e| e.x.len()), dim)?;
    check_dims("pending", pending.iter().map(Vec::len), dim)?;
    if n == 0 {
        return Ok(Vec::new());
    }
    let finite: Vec<(Vec<f64>, f64)> = evaluated
        .iter()
        .filter(|e| e.objective.is_finite())
        .map(|e| (space.to_unit(&e.x), e.objective))
        .collect();
    let mut taken: Vec<Vec<f64>> = evaluated
        .iter()
        .map(|e| space.to_unit(&e.x))
        .chain(pending.iter().map(|p| space.to_unit(p)))
        .collect();
    let issued = taken.len();
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed ^ mix(issued as u64)));
    let mut out: Vec<Vec<f64>> = Vec::new();

    // The start.
    let size = initial_design_size(dim);
    if issued < size {
        for row in initial_design(dim, seed).into_iter().skip(issued).take(n) {
            if let Some(u) = fresh(row, &taken, &mut rng) {
                taken.push(u.clone());
                out.push(u);
            }
        }
    }

    // The model-based proposals, with every not-yet-evaluated point as a liar.
    if out.len() < n && finite.len() >= MIN_EVALUATED {
        let q = n - out.len();
        // Half the batch (rounded up) over the whole cube, the rest around the best;
        // one at a time, alternately by the number of points issued.
        let (global, local) = if q == 1 {
            if issued % 2 == 0 { (1, 0) } else { (0, 1) }
        } else {
            (q.div_ceil(2), q / 2)
        };
        let best = finite
            .iter()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|b| b.0.clone())
            .unwrap_or_else(|| vec![0.5; dim]);
        for (count, around_best) in [(global, false), (local, true)] {
            if count == 0 {
                continue;
            }
            let limits: Vec<(f64, f64)> = if around_best {
                best.iter()
                    .map(|c| ((c - LOCAL_RADIUS).max(0.0), (c + LOCAL_RADIUS).min(1.0)))
                    .collect()
            } else {
                vec![(0.0, 1.0); dim]
            };
            // Every point not yet evaluated, this call's earlier picks included, as a liar.
            let liars: Vec<Vec<f64>> = taken[evaluated.len()..].to_vec();
            let (xs, ys) = training_data(&finite, &liars);
            let egobox_seed = mix(seed ^ mix(0xE60B_0000 ^ issued as u64) ^ u64::from(around_best));
            for u in suggest(&xs, &ys, count, egobox_seed, &limits)?
                .into_iter()
                .take(count)
            {
                if u.iter().any(|v| !v.is_finite()) {
                    continue;
                }
                let u: Vec<f64> = u.iter().map(|v| v.clamp(0.0, 1.0)).collect();
                if let Some(u) = fresh(u, &taken, &mut rng) {
                    taken.push(u.clone());
                    out.push(u);
                }
            }
        }
        while out.len() < n {
            match farthest(dim, &taken, &mut rng) {
                Some(u) => {
                    taken.push(u.clone());
                    out.push(u);
                }
                None => break,
            }
        }
    }
    Ok(out.iter().map(|u| space.from_unit(u)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::space::{Bound, Scale};

    fn space2() -> Space {
        Space {
            bounds: vec![
                Bound {
                    min: 1.0,
                    max: 424.0,
                    scale: Scale::Log,
                },
                Bound {
                    min: -1.0,
                    max: 1.0,
                    scale: Scale::Linear,
                },
            ],
        }
    }

    fn inside(space: &Space, x: &[f64]) -> bool {
        x.len() == space.dim() && space.bounds.iter().zip(x).all(|(b, v)| b.contains(*v))
    }

    fn distinct(points: &[Vec<f64>], space: &Space) -> bool {
        let u: Vec<Vec<f64>> = points.iter().map(|p| space.to_unit(p)).collect();
        (0..u.len()).all(|i| !is_duplicate(&u[i], &u[i + 1..]))
    }

    /// A smooth bowl in unit coordinates with its minimum at (0.3, 0.6).
    fn bowl(space: &Space, x: &[f64]) -> f64 {
        let u = space.to_unit(x);
        0.1 + (u[0] - 0.3).powi(2) + 2.0 * (u[1] - 0.6).powi(2)
    }

    fn evaluate(space: &Space, xs: &[Vec<f64>]) -> Vec<Evaluated> {
        xs.iter()
            .map(|x| Evaluated {
                x: x.clone(),
                objective: bowl(space, x),
                std_error: None,
            })
            .collect()
    }

    #[test]
    fn the_start_is_a_seeded_latin_hypercube_issued_row_by_row() {
        let s = space2();
        assert_eq!(initial_design_size(1), 5);
        assert_eq!(initial_design_size(2), 5);
        assert_eq!(initial_design_size(3), 7);
        let all = propose(&s, &[], &[], 9, 7).unwrap();
        // Only the start's 5 rows: nothing is evaluated yet.
        assert_eq!(all.len(), 5);
        assert_eq!(all, propose(&s, &[], &[], 5, 7).unwrap());
        assert!(all.iter().all(|x| inside(&s, x)));
        assert_ne!(all, propose(&s, &[], &[], 5, 8).unwrap());
        // One point per stratum of width 1/5 in each coordinate.
        for j in 0..2 {
            let mut strata: Vec<usize> = all
                .iter()
                .map(|x| ((s.to_unit(x)[j] * 5.0).floor() as usize).min(4))
                .collect();
            strata.sort_unstable();
            assert_eq!(strata, vec![0, 1, 2, 3, 4]);
        }
        // Row i is the i-th point issued, whether it was pending or evaluated.
        let first = propose(&s, &[], &[], 2, 7).unwrap();
        assert_eq!(first, all[..2]);
        let evaluated = evaluate(&s, &first[..1]);
        let next = propose(&s, &evaluated, &first[1..], 2, 7).unwrap();
        assert_eq!(next, all[2..4]);
        // The start issued and fewer than 3 evaluated: wait.
        let evaluated = evaluate(&s, &all[..2]);
        assert_eq!(
            propose(&s, &evaluated, &all[2..], 4, 7).unwrap(),
            Vec::<Vec<f64>>::new()
        );
        // A row that would repeat a point already issued is moved.
        let taken = vec![all[1].clone()];
        let moved = propose(&s, &[], &taken, 1, 7).unwrap();
        assert_eq!(moved.len(), 1);
        assert!(distinct(&[taken[0].clone(), moved[0].clone()], &s));
        assert_eq!(propose(&s, &[], &[], 0, 7).unwrap(), Vec::<Vec<f64>>::new());
    }

    #[test]
    fn batches_are_distinct_in_bounds_and_avoid_pending_points() {
        let s = space2();
        let start = propose(&s, &[], &[], 5, 3).unwrap();
        let evaluated = evaluate(&s, &start[..4]);
        let pending = vec![start[4].clone(), vec![30.0, 0.2]];
        let batch = propose(&s, &evaluated, &pending, 4, 3).unwrap();
        assert_eq!(batch.len(), 4);
        assert!(batch.iter().all(|x| inside(&s, x)));
        let mut all: Vec<Vec<f64>> = evaluated.iter().map(|e| e.x.clone()).collect();
        all.extend(pending.iter().cloned());
        all.extend(batch.iter().cloned());
        assert!(distinct(&all, &s), "{all:?}");
        // Deterministic.
        assert_eq!(batch, propose(&s, &evaluated, &pending, 4, 3).unwrap());
        // The same batch with its points pending: four more, none repeated.
        let mut pending2 = pending.clone();
        pending2.extend(batch.iter().cloned());
        let more = propose(&s, &evaluated, &pending2, 4, 3).unwrap();
        assert_eq!(more.len(), 4);
        all.extend(more.iter().cloned());
        assert!(distinct(&all, &s));
        assert!(more.iter().all(|x| inside(&s, x)));
        // A point evaluated twice (re-run with more seeds) and a non-finite objective.
        let mut twice = evaluated.clone();
        twice.push(Evaluated {
            objective: twice[0].objective + 0.01,
            ..twice[0].clone()
        });
        twice.push(Evaluated {
            x: vec![2.0, -0.5],
            objective: f64::NAN,
            std_error: None,
        });
        let p = propose(&s, &twice, &[], 3, 3).unwrap();
        // Every point but the repeated one.
        let mut all: Vec<Vec<f64>> = twice.iter().map(|e| e.x.clone()).collect();
        all.remove(evaluated.len());
        all.extend(p.iter().cloned());
        assert_eq!(p.len(), 3);
        assert!(distinct(&all, &s));
    }

    #[test]
    fn bad_inputs_are_errors_not_panics() {
        let s = space2();
        let e = propose(&s, &[], &[vec![1.0]], 1, 0).unwrap_err();
        assert!(matches!(
            e,
            ProposeError::Dimension {
                which: "pending",
                ..
            }
        ));
        let bad = Space {
            bounds: vec![Bound {
                min: 0.0,
                max: 1.0,
                scale: Scale::Log,
            }],
        };
        assert!(matches!(
            propose(&bad, &[], &[], 1, 0),
            Err(ProposeError::Space(_))
        ));
        // egobox's own failures come back as errors.
        let xs = vec![vec![0.1, 0.2], vec![0.5, 0.5], vec![0.9, 0.1]];
        let r = suggest(&xs, &[0.0, 1.0], 1, 0, &[(0.0, 1.0); 2]);
        assert!(matches!(r, Err(ProposeError::Optimizer(_))));
    }

    #[test]
    fn a_smooth_one_dimensional_function_is_minimized_in_15_evaluations() {
        let s = Space {
            bounds: vec![Bound {
                min: 1.0,
                max: 424.0,
                scale: Scale::Log,
            }],
        };
        let f = |x: &[f64]| (x[0].log10() - 1.0).powi(2);
        let optimum = 1.0 / 424f64.log10();
        let mut evaluated: Vec<Evaluated> = Vec::new();
        while evaluated.len() < 15 {
            let next = propose(&s, &evaluated, &[], 1, 11).unwrap();
            assert_eq!(next.len(), 1);
            for x in next {
                assert!(inside(&s, &x));
                evaluated.push(Evaluated {
                    objective: f(&x),
                    x,
                    std_error: None,
                });
            }
        }
        let best = evaluated
            .iter()
            .min_by(|a, b| a.objective.total_cmp(&b.objective))
            .unwrap();
        let u = s.to_unit(&best.x)[0];
        assert!(
            (u - optimum).abs() < 0.05,
            "best at u = {u}, optimum {optimum}"
        );
    }
}
