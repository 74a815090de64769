//! `raftsweep-loadgen`: many simulated workers against a real `raftsweep-server` over
//! loopback, then a bulk insert and a `timeseries.csv` stream (see the binary's `--help`).
//!
//! No solver runs: each simulated worker is a tokio task that registers, claims one
//! run, then heartbeats and uploads synthetic samples on the period the server asks
//! for. All tasks share one [`raftsweep_api::Client`], that is one reqwest connection
//! pool (unbounded idle connections per host), so the number of open connections
//! follows the number of requests in flight.

pub mod csv;
pub mod readers;
pub mod report;
pub mod server;
pub mod stats;
pub mod workers;

use raftsweep_api::Sample;
use raftsweep_api::types::RegisterWorker;
use std::path::PathBuf;

/// Everything a load run needs, resolved from the command line.
#[derive(Clone, Debug)]
pub struct Config {
    pub server_bin: PathBuf,
    pub server_log_dir: Option<PathBuf>,
    /// Worker counts, one worker phase each (a fresh server per count).
    pub workers: Vec<usize>,
    pub duration_s: f64,
    pub heartbeat_every_s: f64,
    pub samples_per_batch: usize,
    /// Sample rows to hold before streaming `timeseries.csv` (0 skips the CSV phase).
    pub csv_rows: u64,
    pub csv_outputs_per_run: u32,
    pub csv_batch: usize,
    pub bulk_uploaders: usize,
    /// Reading clients during each worker phase's steady state (0: none).
    pub readers: usize,
}

impl Config {
    /// A lease long enough that nothing expires while the generator is between phases.
    pub fn lease_ttl_s(&self) -> f64 {
        (self.heartbeat_every_s * 6.0).max(300.0)
    }

    pub fn server_options(&self, label: &str, max_runs: usize) -> server::ServerOptions {
        server::ServerOptions {
            lease_ttl_s: self.lease_ttl_s(),
            heartbeat_every_s: self.heartbeat_every_s,
            max_poll_s: 5.0,
            max_runs_per_sweep: max_runs.max(10_000),
            log: self
                .server_log_dir
                .as_ref()
                .map(|d| d.join(format!("server-{label}.log"))),
        }
    }
}

/// A sweep of `runs` runs (one cell, `runs` seeds) whose output schedule has exactly
/// `outputs` entries: t = 0, 1, …, outputs − 1 s. Nothing is solved; level 2 keeps the
/// configuration small on the wire.
pub fn sweep_spec(name: &str, runs: usize, outputs: u32) -> serde_json::Value {
    let outputs = outputs.max(2);
    serde_json::json!({
        "name": name,
        "composition": "1:1:15",
        "seeds": {"count": runs, "start": 1},
        "max_runs": runs,
        "solver": {
            "model": "ch",
            "level": 2,
            "t_final_s": f64::from(outputs - 1),
            "output_every_s": 1.0
        }
    })
}

/// The registration body of simulated worker `i`.
pub fn registration(kind: &str, i: usize) -> RegisterWorker {
    RegisterWorker {
        name: format!("loadgen-{kind}-{i}"),
        host: "loadgen".to_string(),
        concurrency: 1,
        version: env!("CARGO_PKG_VERSION").to_string(),
    }
}

/// A plausible sample at output `index` of run `run_id`: full-precision floats, so
/// rows are as long as a solver's (shortest round-trip formatting needs ~17 digits).
pub fn synthetic_sample(run_id: i64, index: u32) -> Sample {
    let mut h = splitmix64((run_id as u64) << 32 | u64::from(index));
    let mut unit = || {
        h = splitmix64(h);
        (h >> 11) as f64 / (1u64 << 53) as f64
    };
    let t_s = f64::from(index);
    let decay = (-(t_s + 1.0).ln() / 3.0).exp();
    let energy_ch = 0.83 * decay * (1.0 + 1e-3 * unit());
    // The flow of an `nsch` run: speeds and kinetic energy die down with the coarsening,
    // and the flow is re-solved on about every other step.
    let kinetic_energy = 2e-5 * decay * decay * (1.0 + unit());
    let stokes_solves = u64::from(index) * 4;
    Sample {
        t_s,
        dt_s: 1e-3 * (1.0 + unit()),
        step: u64::from(index) * 7,
        rejected_steps: (unit() * 3.0) as u64,
        area_fraction: 0.29 + 1e-13 * unit(),
        perimeter_r: 180.0 * decay + unit(),
        isoline_length_r: 180.0 * decay + unit(),
        domains_lo: (572.0 * decay) as u32 + 1,
        domains_ld: (29.0 * decay) as u32 + 1,
        domain_count: (601.0 * decay) as u32 + 2,
        energy_ch,
        krylov_iters: 10 + (unit() * 40.0) as u64,
        wall_s: 1e-2 * t_s * (1.0 + unit()),
        max_speed_um_s: 0.4 * decay * (1.0 + unit()),
        kinetic_energy,
        energy_total: 1.6 * energy_ch + kinetic_energy,
        normal_velocity_l2: 3e-6 * (1.0 + unit()),
        divergence_l2: 2e-4 * decay * (1.0 + unit()),
        stokes_solves,
        stokes_iters: stokes_solves * 25 + (unit() * 25.0) as u64,
    }
}

/// Stafford's mix13 finalizer (SplitMix64): a cheap, well-spread hash.
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Fraction of a period by which worker `i` is offset: the golden-ratio sequence, so
/// any number of workers is spread evenly over the period, deterministically.
pub fn start_offset(i: usize) -> f64 {
    (i as f64 * 0.618_033_988_749_894_9).fract()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn start_offsets_cover_the_period_evenly() {
        let mut bins = [0usize; 10];
        for i in 0..1000 {
            let f = start_offset(i);
            assert!((0.0..1.0).contains(&f));
            bins[(f * 10.0) as usize] += 1;
        }
        assert!(bins.iter().all(|&b| (95..=105).contains(&b)), "{bins:?}");
    }

    #[test]
    fn a_sweep_spec_has_the_outputs_it_promises() {
        let doc = sweep_spec("t", 3, 1000);
        let s = raftsweep_api::spec::Sweep::parse(&doc, &Default::default()).unwrap();
        assert_eq!(s.seeds.len(), 3);
        assert_eq!(s.solver.output_times().len(), 1000);
    }
}
