//! Growing a sweep: the seeds an extension adds. A sweep's seeds only grow, so every
//! run already computed keeps its place in the statistics and the new runs join them.
//!
//! A total adds consecutive seeds after the largest one used, as a spec's `count`
//! numbers them, so "3 seeds, then 10" gives the same seeds 1–10 as a sweep of 10 from
//! the start (and, runs being reproducible, the same numbers). Rejected: a total that
//! counts on from the number of seeds, which would repeat a seed of a sweep whose seeds
//! were listed by hand.

use raftsweep_api::FieldError;
use raftsweep_api::types::AddSeeds;
use std::collections::HashSet;

/// Most seeds a sweep may have, as in a spec.
pub const MAX_SEEDS: u64 = 1_000_000;

/// The seeds `request` adds to a sweep with seeds `existing` (in the order they will
/// run); empty when it asks for nothing new.
pub fn seeds_to_add(existing: &[u64], request: &AddSeeds) -> Result<Vec<u64>, Vec<FieldError>> {
    let err = |field: &str, reason: String| vec![FieldError::new(field, reason)];
    match (request.total, &request.seeds) {
        (Some(_), Some(_)) => Err(err(
            "/total",
            "give either total or seeds, not both".to_string(),
        )),
        (None, None) => Err(err(
            "/total",
            "is required (or seeds: a list of seeds to add)".to_string(),
        )),
        (Some(total), None) => {
            let have = existing.len() as u64;
            if total > MAX_SEEDS {
                return Err(err(
                    "/total",
                    format!("must be at most {MAX_SEEDS}, got {total}"),
                ));
            }
            if total < have {
                return Err(err(
                    "/total",
                    format!(
                        "the sweep has {have} seeds already and seeds are never removed; got {total}"
                    ),
                ));
            }
            let after = existing.iter().copied().max();
            let first = match after {
                None => 1,
                Some(max) => max
                    .checked_add(1)
                    .ok_or_else(|| err("/total", format!("no seed follows the largest, {max}")))?,
            };
            let count = total - have;
            if count > 0 && first.checked_add(count - 1).is_none() {
                return Err(err(
                    "/total",
                    format!("{count} seeds after {first} overflow a 64-bit seed"),
                ));
            }
            Ok((0..count).map(|i| first + i).collect())
        }
        (None, Some(list)) => {
            if list.is_empty() {
                return Err(err("/seeds", "must not be empty".to_string()));
            }
            if list.len() as u64 > MAX_SEEDS {
                return Err(err(
                    "/seeds",
                    format!("may list at most {MAX_SEEDS} seeds, got {}", list.len()),
                ));
            }
            let have: HashSet<u64> = existing.iter().copied().collect();
            let mut seen = HashSet::with_capacity(list.len());
            let mut errors = Vec::new();
            let mut new = Vec::new();
            for (i, &seed) in list.iter().enumerate() {
                if !seen.insert(seed) {
                    errors.push(FieldError::new(
                        format!("/seeds/{i}"),
                        format!("seed {seed} is listed twice"),
                    ));
                } else if !have.contains(&seed) {
                    new.push(seed);
                }
            }
            if !errors.is_empty() {
                return Err(errors);
            }
            if existing.len() + new.len() > MAX_SEEDS as usize {
                return Err(err(
                    "/seeds",
                    format!("a sweep may have at most {MAX_SEEDS} seeds"),
                ));
            }
            Ok(new)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn total(n: u64) -> AddSeeds {
        AddSeeds {
            total: Some(n),
            seeds: None,
        }
    }

    fn list(seeds: &[u64]) -> AddSeeds {
        AddSeeds {
            total: None,
            seeds: Some(seeds.to_vec()),
        }
    }

    fn fields(e: Vec<FieldError>) -> Vec<String> {
        e.into_iter().map(|e| e.field).collect()
    }

    #[test]
    fn a_total_continues_after_the_largest_seed() {
        assert_eq!(
            seeds_to_add(&[1, 2, 3], &total(10)).unwrap(),
            (4..=10).collect::<Vec<_>>()
        );
        // Seeds listed by hand: the new ones follow the largest, never repeat one.
        assert_eq!(seeds_to_add(&[7, 3], &total(4)).unwrap(), [8, 9]);
        assert_eq!(
            seeds_to_add(&[1, 2, 3], &total(3)).unwrap(),
            Vec::<u64>::new()
        );
    }

    #[test]
    fn a_list_adds_what_is_new_and_repeating_it_adds_nothing() {
        assert_eq!(seeds_to_add(&[1, 2], &list(&[2, 5, 4])).unwrap(), [5, 4]);
        assert_eq!(
            seeds_to_add(&[1, 2, 5, 4], &list(&[2, 5, 4])).unwrap(),
            Vec::<u64>::new()
        );
    }

    #[test]
    fn bad_requests_name_their_field() {
        assert_eq!(
            fields(seeds_to_add(&[1, 2, 3], &total(2)).unwrap_err()),
            ["/total"]
        );
        assert_eq!(
            fields(seeds_to_add(&[1], &AddSeeds::default()).unwrap_err()),
            ["/total"]
        );
        let both = AddSeeds {
            total: Some(3),
            seeds: Some(vec![4]),
        };
        assert_eq!(fields(seeds_to_add(&[1], &both).unwrap_err()), ["/total"]);
        assert_eq!(
            fields(seeds_to_add(&[1], &list(&[])).unwrap_err()),
            ["/seeds"]
        );
        assert_eq!(
            fields(seeds_to_add(&[1], &list(&[4, 6, 4])).unwrap_err()),
            ["/seeds/2"]
        );
        assert_eq!(
            fields(seeds_to_add(&[u64::MAX], &total(2)).unwrap_err()),
            ["/total"]
        );
        assert_eq!(
            fields(seeds_to_add(&[u64::MAX - 1], &total(3)).unwrap_err()),
            ["/total"]
        );
        assert_eq!(
            fields(seeds_to_add(&[], &total(MAX_SEEDS + 1)).unwrap_err()),
            ["/total"]
        );
    }
}
