//! Column orders of the CSV downloads (service.md, "CSV"): RFC 4180, a header row,
//! units in the names, the JSON field names, parameters first, one stable order.
//! Numbers use [`number`] (shortest round-trip).

use raftsweep_contract::Sample;

pub use raftsweep_contract::number::{number, write_number};

/// Parameters of a run, first in `results.csv` and `timeseries.csv`.
pub const RUN_PARAMS: [&str; 13] = [
    "sweep_id",
    "run_id",
    "cell_id",
    "seed",
    "composition",
    "temperature_c",
    "initial_area_fraction",
    "rho_lo_g_mol_a2",
    "rho_ld_g_mol_a2",
    "eta_lo_pa_s_m",
    "eta_ld_pa_s_m",
    "line_tension_pn",
    "model",
];

/// Parameters of a cell, first in `stats.csv` (RUN_PARAMS without run and seed).
pub const CELL_PARAMS: [&str; 11] = [
    "sweep_id",
    "cell_id",
    "composition",
    "temperature_c",
    "initial_area_fraction",
    "rho_lo_g_mol_a2",
    "rho_ld_g_mol_a2",
    "eta_lo_pa_s_m",
    "eta_ld_pa_s_m",
    "line_tension_pn",
    "model",
];

/// The mesh level, the line-tension scale k and the bulk potential's middle root a
/// (0.5: the symmetric well) follow the parameters in every file, so that runs that
/// differ only in the solver's model options are told apart in a download.
pub const LEVEL: [&str; 3] = ["level", "line_tension_scale", "potential_root"];

/// Outcome columns of `results.csv`, after the parameters and `level`; the final
/// sample's metrics follow them (prefixed `final_`). `wall_s` is what this run spent:
/// 0 for a reused run, whose `reused_from` names the run that computed its result (and
/// whose `final_wall_s` is that run's).
pub const RESULT_OUTCOME: [&str; 6] = [
    "state",
    "attempts_used",
    "outputs",
    "wall_s",
    "error",
    "reused_from",
];

/// Metrics summarized across seeds: every time-series column except `t_s`.
pub fn metrics() -> Vec<&'static str> {
    Sample::COLUMNS
        .iter()
        .copied()
        .filter(|c| *c != "t_s")
        .collect()
}

/// Statistics per metric in `stats.csv`, in this order: `{metric}_{stat}`.
pub const STATS: [&str; 4] = ["mean", "min", "max", "std"];

/// The full header of `timeseries.csv`.
pub fn timeseries_header() -> Vec<String> {
    RUN_PARAMS
        .iter()
        .chain(LEVEL.iter())
        .chain(["output_index"].iter())
        .chain(Sample::COLUMNS.iter())
        .map(|s| s.to_string())
        .collect()
}

/// The full header of `results.csv`.
pub fn results_header() -> Vec<String> {
    RUN_PARAMS
        .iter()
        .chain(LEVEL.iter())
        .chain(RESULT_OUTCOME.iter())
        .map(|s| s.to_string())
        .chain(metrics().into_iter().map(|m| format!("final_{m}")))
        .collect()
}

/// The full header of `stats.csv`.
pub fn stats_header() -> Vec<String> {
    let mut h: Vec<String> = CELL_PARAMS
        .iter()
        .chain(LEVEL.iter())
        .chain(["output_index", "t_s", "n_seeds"].iter())
        .map(|s| s.to_string())
        .collect();
    for m in metrics() {
        for s in STATS {
            h.push(format!("{m}_{s}"));
        }
    }
    h
}

/// The value of metric `name` in `sample` (`None` for an unknown name).
pub fn metric(sample: &Sample, name: &str) -> Option<f64> {
    let i = Sample::COLUMNS.iter().position(|c| *c == name)?;
    Some(sample.values()[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_parameters_are_the_run_parameters_without_run_and_seed() {
        let derived: Vec<&str> = RUN_PARAMS
            .iter()
            .copied()
            .filter(|c| !matches!(*c, "run_id" | "seed"))
            .collect();
        assert_eq!(derived, CELL_PARAMS);
    }

    #[test]
    fn metric_reads_the_named_field() {
        let s = Sample {
            perimeter_r: 2.5,
            domains_ld: 7,
            ..Default::default()
        };
        assert_eq!(metric(&s, "perimeter_R"), Some(2.5));
        assert_eq!(metric(&s, "domains_ld"), Some(7.0));
        assert_eq!(metric(&s, "nope"), None);
    }

    #[test]
    fn every_metric_has_an_accessor_and_headers_are_unique() {
        let s = Sample::default();
        for m in Sample::COLUMNS {
            assert!(metric(&s, m).is_some(), "{m}");
        }
        for h in [timeseries_header(), results_header(), stats_header()] {
            let mut sorted = h.clone();
            sorted.sort();
            sorted.dedup();
            assert_eq!(sorted.len(), h.len());
        }
    }
}
