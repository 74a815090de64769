//! What a worker may report for a run: the run's output schedule (the times its stored
//! configuration gives, `RunConfig::output_times`) decides which samples exist.
//!
//! A sample is accepted only at an index of the schedule, at exactly that output time
//! (the solver lands on output times, it never interpolates), with finite values of the
//! right sign; `complete` needs every index. Rejected: trusting the worker's own count,
//! which let a run succeed with no samples or with thousands of made-up ones.

use raftsweep_api::problem::FieldError;
use raftsweep_api::types::SampleRecord;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Largest value a sample's real field may have. No observable of a run on the unit
/// sphere comes near it, and below it the statistics' sums of squares cannot overflow
/// (so a statistic is never infinite in JSON or CSV).
pub const MAX_VALUE: f64 = 1e100;

/// A run's output times, in s, increasing.
pub type Schedule = Arc<[f64]>;

/// The first problem with `rec` as sample `k` of a batch (named `/samples/k/…`), or
/// `None` if the schedule has it and its values are plausible. The pointer is built only
/// for a problem: this runs on every uploaded sample.
pub fn check_sample(schedule: &[f64], rec: &SampleRecord, k: usize) -> Option<FieldError> {
    let pointer = || format!("/samples/{k}");
    let i = rec.output_index as usize;
    let Some(&t) = schedule.get(i) else {
        return Some(FieldError::new(
            format!("{}/output_index", pointer()),
            format!(
                "the run has {} output times (indices 0..={}), got {i}",
                schedule.len(),
                schedule.len().saturating_sub(1)
            ),
        ));
    };
    let s = &rec.sample;
    if s.t_s != t {
        return Some(FieldError::new(
            format!("{}/t_s", pointer()),
            format!("output {i} is at t = {t} s, the sample says {}", s.t_s),
        ));
    }
    let non_negative = [
        ("dt_s", s.dt_s),
        ("area_fraction", s.area_fraction),
        ("perimeter_R", s.perimeter_r),
        ("isoline_length_R", s.isoline_length_r),
        ("wall_s", s.wall_s),
        ("max_speed_um_s", s.max_speed_um_s),
        ("kinetic_energy", s.kinetic_energy),
        ("normal_velocity_l2", s.normal_velocity_l2),
        ("divergence_l2", s.divergence_l2),
    ];
    for (name, x) in non_negative {
        if !(0.0..=MAX_VALUE).contains(&x) {
            return Some(FieldError::new(
                format!("{}/{name}", pointer()),
                format!("must be a number in [0, {MAX_VALUE:e}], got {x}"),
            ));
        }
    }
    // The bulk energy may be negative: a potential whose wells differ in depth
    // (`potential_root` ≠ ½) has f0(1) = (2a − 1)/12.
    for (name, x) in [("energy_ch", s.energy_ch), ("energy_total", s.energy_total)] {
        if !(-MAX_VALUE..=MAX_VALUE).contains(&x) {
            return Some(FieldError::new(
                format!("{}/{name}", pointer()),
                format!("must be a number in [-{MAX_VALUE:e}, {MAX_VALUE:e}], got {x}"),
            ));
        }
    }
    if s.area_fraction > 1.0 {
        return Some(FieldError::new(
            format!("{}/area_fraction", pointer()),
            format!("must be at most 1, got {}", s.area_fraction),
        ));
    }
    None
}

/// Schedules of the cells of recently written runs (every run of a cell has the
/// cell's output times), so a batch of samples is checked without reading and parsing
/// the cell again. Bounded in count and in bytes: cleared when it would grow past
/// [`ScheduleCache::CAPACITY`] cells or [`ScheduleCache::MAX_BYTES`] (a schedule may
/// hold 100,000 times, so a count alone allowed most of a gigabyte).
#[derive(Debug, Default)]
pub struct ScheduleCache {
    cells: Mutex<Entries>,
}

#[derive(Debug, Default)]
struct Entries {
    by_cell: HashMap<i64, Schedule>,
    bytes: usize,
}

impl ScheduleCache {
    pub const CAPACITY: usize = 1024;
    pub const MAX_BYTES: usize = 32 << 20;

    /// The cached schedule of `key`.
    pub fn get(&self, key: i64) -> Option<Schedule> {
        self.lock().by_cell.get(&key).cloned()
    }

    /// Caches `times` as the schedule of `key` (forgetting every entry when full).
    pub fn insert(&self, key: i64, times: Vec<f64>) -> Schedule {
        let schedule: Schedule = times.into();
        let size = std::mem::size_of_val(&*schedule);
        let mut entries = self.lock();
        if entries.by_cell.len() >= Self::CAPACITY || entries.bytes + size > Self::MAX_BYTES {
            entries.by_cell.clear();
            entries.bytes = 0;
        }
        if let Some(old) = entries.by_cell.insert(key, schedule.clone()) {
            entries.bytes -= std::mem::size_of_val(&*old);
        }
        entries.bytes += size;
        schedule
    }

    /// Bytes of output times held.
    pub fn bytes(&self) -> usize {
        self.lock().bytes
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Entries> {
        // The map holds no invariant a panicking holder could break.
        self.cells.lock().unwrap_or_else(|p| p.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use raftsweep_api::Sample;

    fn rec(output_index: u32, t_s: f64) -> SampleRecord {
        SampleRecord {
            output_index,
            sample: Sample {
                t_s,
                area_fraction: 0.29,
                ..Sample::default()
            },
        }
    }

    #[test]
    fn the_cache_never_holds_more_than_its_bytes() {
        let cache = ScheduleCache::default();
        let big = ScheduleCache::MAX_BYTES / 8 / 10;
        for cell in 0..1000 {
            cache.insert(cell, vec![0.0; big]);
            assert!(cache.bytes() <= ScheduleCache::MAX_BYTES);
        }
        assert!(cache.get(999).is_some());
        cache.insert(999, vec![1.0; 3]);
        assert_eq!(cache.get(999).unwrap().len(), 3);
    }

    #[test]
    fn only_the_schedules_indices_at_their_exact_times_are_accepted() {
        let schedule = [0.0, 0.5, 1.0];
        assert_eq!(check_sample(&schedule, &rec(1, 0.5), 0), None);
        let e = check_sample(&schedule, &rec(4_294_967_295, 0.5), 0).unwrap();
        assert_eq!(e.field, "/samples/0/output_index");
        let e = check_sample(&schedule, &rec(2, 0.999), 1).unwrap();
        assert_eq!(e.field, "/samples/1/t_s");
        assert!(e.reason.contains("t = 1 s"), "{}", e.reason);
    }

    #[test]
    fn negative_huge_or_impossible_values_are_named() {
        let schedule = [0.0, 1.0];
        let mut r = rec(1, 1.0);
        r.sample.energy_ch = -1e308;
        let e = check_sample(&schedule, &r, 0).unwrap();
        assert_eq!(e.field, "/samples/0/energy_ch");
        let mut r = rec(1, 1.0);
        r.sample.kinetic_energy = -1e-3;
        let e = check_sample(&schedule, &r, 0).unwrap();
        assert_eq!(e.field, "/samples/0/kinetic_energy");
        // A biased potential's energy is negative, and plausible.
        let mut r = rec(1, 1.0);
        r.sample.energy_ch = -0.2;
        r.sample.energy_total = -0.2;
        assert!(check_sample(&schedule, &r, 0).is_none());
        let mut r = rec(1, 1.0);
        r.sample.area_fraction = 1.5;
        let e = check_sample(&schedule, &r, 0).unwrap();
        assert_eq!(e.field, "/samples/0/area_fraction");
    }

    #[test]
    fn the_cache_returns_what_was_inserted_and_stays_bounded() {
        let cache = ScheduleCache::default();
        assert!(cache.get(7).is_none());
        cache.insert(7, vec![0.0, 1.0]);
        assert_eq!(&cache.get(7).unwrap()[..], &[0.0, 1.0]);
        for id in 0..(ScheduleCache::CAPACITY as i64 + 5) {
            cache.insert(id, vec![0.0]);
        }
        assert!(cache.lock().by_cell.len() <= ScheduleCache::CAPACITY);
    }
}
