//! A target ordering: "composition A has fewer domains than composition B over the
//! window [t₀, t₁]", the form a published claim about two compositions takes when no
//! count of either is given (the seed paper: 1:1:15 coarsens faster than 1:2:25 over
//! the microscopy window).
//!
//! Each seed is reduced to its time average over the window (the value held from each
//! output to the next, as the summary contrasts average it: [`held_average`]), and the
//! term is the discordance of the two compositions' seeds,
//!
//!   D = (1/(n_A n_B)) Σᵢ Σⱼ ( [aᵢ > bⱼ] + ½ [aᵢ = bⱼ] ) = 1 − AUC,
//!
//! the probability that a random seed of A does not have fewer domains than a random
//! seed of B (Mann–Whitney): 0 when every seed of A lies below every seed of B, ½ when
//! the two cannot be told apart, 1 when the order is reversed. A rank statistic, so it
//! suits integer counts, is bounded (one reversed ordering costs at most 1, about one
//! domain of CRPS), and stays defined when the seeds agree. Rejected: the t statistic
//! of the difference, undefined when every seed agrees and unbounded, so it rewards a
//! point for separating the compositions far beyond what the claim says; and a hinge
//! on the difference of the means, which ignores the seed spread.

use crate::score::SeedValues;

/// Relative tolerance within which two window averages tie (outputs held over the same
/// window give bitwise-equal averages when the counts are equal, up to rounding).
const TIE: f64 = 1e-12;

/// A target ordering between two of a point's groups (compositions), by index.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ordering {
    /// The group expected to have the smaller window average.
    pub lower: usize,
    /// The group expected to have the larger one.
    pub higher: usize,
    pub from_s: f64,
    pub to_s: f64,
}

/// (1/(to − from)) ∫ held(t) dt over [from_s, to_s], held(t) the value of the last
/// output at or before t, from one seed's `outputs` (time, value) in time order; `None`
/// unless an output lies at or before `from_s` and one at or after `to_s` (times equal
/// to within 1e-9 relative count as equal).
pub fn held_average(outputs: &[(f64, f64)], from_s: f64, to_s: f64) -> Option<f64> {
    let same = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0);
    let at_or_before = |t: f64, x: f64| t <= x || same(t, x);
    let start = outputs
        .iter()
        .rposition(|&(t, _)| at_or_before(t, from_s))?;
    if !outputs.iter().any(|&(t, _)| at_or_before(to_s, t)) {
        return None;
    }
    let mut integral = 0.0;
    for (k, &(t, x)) in outputs.iter().enumerate().skip(start) {
        // The first value holds from the window's start (its output at or before it).
        let lo = if k == start { from_s } else { t };
        if lo >= to_s {
            break;
        }
        let hi = outputs.get(k + 1).map_or(to_s, |next| next.0.min(to_s));
        integral += x * (hi - lo).max(0.0);
    }
    Some(integral / (to_s - from_s))
}

/// D = P(a > b) + ½ P(a = b) over all pairs of `lower` × `higher`; `None` when either
/// is empty.
pub fn discordance(lower: &[f64], higher: &[f64]) -> Option<f64> {
    if lower.is_empty() || higher.is_empty() {
        return None;
    }
    let mut d = 0.0;
    for &a in lower {
        for &b in higher {
            if (a - b).abs() <= TIE * a.abs().max(b.abs()).max(1.0) {
                d += 0.5;
            } else if a > b {
                d += 1.0;
            }
        }
    }
    Some(d / (lower.len() * higher.len()) as f64)
}

/// Each seed's window average (leaving out seed `without`), the seeds whose outputs do
/// not cover the window left out.
fn averages(values: &SeedValues, o: &Ordering, without: Option<u64>) -> Vec<f64> {
    values
        .series()
        .filter(|(seed, _)| Some(*seed) != without)
        .filter_map(|(_, s)| held_average(s, o.from_s, o.to_s))
        .collect()
}

/// The sum of the discordances of the orderings that both groups' seeds cover (leaving
/// out seed `without` in both), and how many those are. `metric` gives each group's
/// series of the ordered metric.
pub(crate) fn ordering_sum(
    metric: &[&SeedValues],
    orderings: &[Ordering],
    without: Option<u64>,
) -> (f64, u64) {
    let (mut sum, mut n) = (0.0, 0u64);
    for o in orderings {
        let (Some(a), Some(b)) = (metric.get(o.lower), metric.get(o.higher)) else {
            continue;
        };
        if let Some(d) = discordance(&averages(a, o, without), &averages(b, o, without)) {
            sum += d;
            n += 1;
        }
    }
    (sum, n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_held_average_integrates_the_value_held_from_each_output() {
        let outputs = [(0.0, 6.0), (2.0, 4.0), (3.0, 3.0), (6.0, 1.0)];
        // [1, 5]: 6 on [1, 2), 4 on [2, 3), 3 on [3, 5): (6 + 4 + 6)/4.
        assert_eq!(held_average(&outputs, 1.0, 5.0), Some(4.0));
        // The window's ends on outputs.
        assert_eq!(held_average(&outputs, 2.0, 6.0), Some((4.0 + 9.0) / 4.0));
        // Not covered: nothing at or before the start, or at or after the end.
        assert_eq!(held_average(&outputs[1..], 1.0, 5.0), None);
        assert_eq!(held_average(&outputs[..3], 1.0, 5.0), None);
        // An end a rounding away from an output counts as on it.
        assert!(held_average(&outputs[..3], 1.0, 3.0 + 1e-12).is_some());
    }

    #[test]
    fn the_discordance_counts_reversed_pairs_and_half_the_ties() {
        assert_eq!(discordance(&[1.0, 2.0], &[3.0, 4.0]), Some(0.0));
        assert_eq!(discordance(&[3.0, 4.0], &[1.0, 2.0]), Some(1.0));
        // Pairs (1,2) (1,3) (3,2) (3,3): 0, 0, 1, ½ → 1.5/4.
        assert_eq!(discordance(&[1.0, 3.0], &[2.0, 3.0]), Some(0.375));
        assert_eq!(discordance(&[2.0; 3], &[2.0; 4]), Some(0.5));
        assert_eq!(discordance(&[], &[1.0]), None);
        // Swapping the sides gives 1 − D.
        let (a, b) = ([1.0, 2.5, 4.0], [2.0, 2.5, 3.0, 5.0]);
        let (d, r) = (discordance(&a, &b).unwrap(), discordance(&b, &a).unwrap());
        assert!((d + r - 1.0).abs() < 1e-15);
    }

    #[test]
    fn an_ordering_compares_window_averages_and_leaves_a_seed_out_of_both_groups() {
        let mut a = SeedValues::default();
        let mut b = SeedValues::default();
        // Window [1, 3]; outputs at 0, 2, 4. A: seeds average 4, 3, 6; B: 5, 5, 2.
        for (seed, va, vb) in [
            (1, [4.0, 4.0, 0.0], [5.0, 5.0, 0.0]),
            (2, [2.0, 4.0, 0.0], [6.0, 4.0, 0.0]),
            (3, [6.0, 6.0, 0.0], [2.0, 2.0, 0.0]),
        ] {
            for (i, (x, y)) in va.iter().zip(vb).enumerate() {
                a.push(seed, 2.0 * i as f64, *x);
                b.push(seed, 2.0 * i as f64, y);
            }
        }
        let o = [Ordering {
            lower: 0,
            higher: 1,
            from_s: 1.0,
            to_s: 3.0,
        }];
        // Pairs of {4, 3, 6} × {5, 5, 2}: a > b in (4,2), (3,2), (6,5), (6,5), (6,2): 5/9.
        let (d, n) = ordering_sum(&[&a, &b], &o, None);
        assert_eq!(n, 1);
        assert!((d - 5.0 / 9.0).abs() < 1e-15);
        // Without seed 3 in either group: {4, 3} × {5, 5}: 0.
        assert_eq!(ordering_sum(&[&a, &b], &o, Some(3)), (0.0, 1));
        // A window no seed covers, or a group that is not there, is not compared.
        let late = [Ordering {
            from_s: 1.0,
            to_s: 9.0,
            ..o[0]
        }];
        assert_eq!(ordering_sum(&[&a, &b], &late, None), (0.0, 0));
        assert_eq!(ordering_sum(&[&a], &o, None), (0.0, 0));
    }
}
