//! `raftsweep-loadgen`: a load benchmark of `raftsweep-server` over loopback.
//!
//! For each worker count N it starts a fresh server (temporary SQLite file,
//! `--local-workers 0`), creates a sweep of N runs, lets N simulated workers register
//! and claim at once, then keeps them heartbeating and uploading sample batches for
//! `--duration-s`. Then, on another fresh server, it bulk-inserts `--csv-rows` sample
//! rows and streams `timeseries.csv` while sampling the server's resident memory.
//! It prints Markdown tables and exits 1 if any request failed.
//!
//! ```sh
//! cargo build --release --bins
//! cargo run --release -p raftsweep-e2e --bin raftsweep-loadgen -- --quick
//! cargo run --release -p raftsweep-e2e --bin raftsweep-loadgen -- --workers 100,1000 --json out/load.json
//! ```

use anyhow::Context;
use clap::Parser;
use raftsweep_e2e::loadgen::report::{self, Report};
use raftsweep_e2e::loadgen::{Config, csv, server, workers};
use std::path::PathBuf;

/// Load benchmark of raftsweep-server: simulated workers, bulk sample insert, CSV stream.
#[derive(Parser, Debug)]
#[command(name = "raftsweep-loadgen", version)]
struct Args {
    /// Worker counts to simulate, one phase each on a fresh server; 0 skips the worker
    /// phases [default: 100,1000; --quick: 20].
    #[arg(long, value_delimiter = ',')]
    workers: Vec<usize>,
    /// Length of the steady state (heartbeats + uploads) per worker count, in s
    /// [default: 60; --quick: 5].
    #[arg(long)]
    duration_s: Option<f64>,
    /// Heartbeat period of every simulated worker (also passed to the server), in s;
    /// each worker also uploads one sample batch per period [default: 10; --quick: 1].
    #[arg(long)]
    heartbeat_every_s: Option<f64>,
    /// Samples per steady-state upload.
    #[arg(long, default_value_t = 10)]
    samples_per_batch: usize,
    /// Sample rows to insert before streaming timeseries.csv; 0 skips the CSV phase
    /// [default: 1000000; --quick: 20000].
    #[arg(long)]
    csv_rows: Option<u64>,
    /// Outputs per run in the CSV phase (rows / this = runs).
    #[arg(long, default_value_t = 1000)]
    csv_outputs_per_run: u32,
    /// Samples per upload in the bulk insert.
    #[arg(long, default_value_t = 1000)]
    csv_batch: usize,
    /// Concurrent uploaders in the bulk insert.
    #[arg(long, default_value_t = 4)]
    bulk_uploaders: usize,
    /// Reading clients during each steady state, each from its own loopback address
    /// (stats, sweep list, dashboard page, timeseries.csv in turn); 0 runs none.
    #[arg(long, default_value_t = 0)]
    readers: usize,
    /// The server binary [default: raftsweep-server beside this executable].
    #[arg(long)]
    server_bin: Option<PathBuf>,
    /// Keep the servers' stderr logs in this directory (server-<phase>.log) instead of
    /// the temporary directory.
    #[arg(long)]
    server_log_dir: Option<PathBuf>,
    /// Also write every number as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// A smoke test that finishes in well under a minute (20 workers, 5 s, heartbeat
    /// 1 s, 20,000 CSV rows); explicit flags still win.
    #[arg(long)]
    quick: bool,
}

impl Args {
    fn config(&self) -> anyhow::Result<Config> {
        let server_bin = match &self.server_bin {
            Some(p) => p.clone(),
            None => server::find_server_bin()?,
        };
        let q = self.quick;
        let cfg = Config {
            server_bin,
            server_log_dir: self.server_log_dir.clone(),
            workers: if !self.workers.is_empty() {
                self.workers.iter().copied().filter(|&n| n > 0).collect()
            } else if q {
                vec![20]
            } else {
                vec![100, 1000]
            },
            duration_s: self.duration_s.unwrap_or(if q { 5.0 } else { 60.0 }),
            heartbeat_every_s: self.heartbeat_every_s.unwrap_or(if q { 1.0 } else { 10.0 }),
            samples_per_batch: self.samples_per_batch,
            csv_rows: self.csv_rows.unwrap_or(if q { 20_000 } else { 1_000_000 }),
            csv_outputs_per_run: self.csv_outputs_per_run,
            csv_batch: self.csv_batch,
            bulk_uploaders: self.bulk_uploaders,
            readers: self.readers,
        };
        anyhow::ensure!(
            cfg.duration_s > 0.0 && cfg.heartbeat_every_s > 0.0,
            "--duration-s and --heartbeat-every-s must be positive"
        );
        if let Some(d) = &cfg.server_log_dir {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        Ok(cfg)
    }
}

/// The command line as typed, quoted for a POSIX shell where needed.
fn command_line() -> String {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .map(|a| {
            if !a.is_empty()
                && a.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_.,/=:".contains(c))
            {
                a
            } else {
                format!("'{}'", a.replace('\'', r"'\''"))
            }
        })
        .collect();
    // The profile this binary was built with, so the line is what really ran.
    let release = if cfg!(debug_assertions) {
        ""
    } else {
        " --release"
    };
    let mut s = format!("cargo run{release} -p raftsweep-e2e --bin raftsweep-loadgen --");
    for a in args {
        s.push(' ');
        s.push_str(&a);
    }
    s
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let cfg = args.config()?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let load_avg_start = report::load_average();

    let mut worker_phases = Vec::new();
    let mut server_version = String::from("?");
    for &n in &cfg.workers {
        eprintln!(
            "loadgen: {n} workers: register + claim, then {} s of heartbeats every {} s ...",
            cfg.duration_s, cfg.heartbeat_every_s
        );
        let r = workers::run(&cfg, n)
            .await
            .with_context(|| format!("the {n}-worker phase"))?;
        eprintln!(
            "loadgen: {n} workers: {:.0} claims/s, heartbeat p99 {:.2} ms, upload p99 {:.2} ms, {} errors",
            r.claims_per_s, r.heartbeat.p99_ms, r.upload.p99_ms, r.errors.count
        );
        worker_phases.push(r);
    }
    let csv_phase = if cfg.csv_rows > 0 {
        eprintln!(
            "loadgen: CSV phase: inserting {} sample rows, then streaming timeseries.csv ...",
            cfg.csv_rows
        );
        let r = csv::run(&cfg).await.context("the CSV phase")?;
        eprintln!(
            "loadgen: CSV phase: {:.0} rows/s inserted, {:.1} MB/s streamed",
            r.bulk.rows_per_s, r.stream.mb_per_s
        );
        Some(r)
    } else {
        None
    };
    if let Some(v) = worker_phases
        .iter()
        .map(|w| &w.server_version)
        .chain(csv_phase.iter().map(|c| &c.server_version))
        .next()
    {
        server_version = v.clone();
    }

    let report = Report {
        command: command_line(),
        cores,
        load_avg_start,
        load_avg_end: report::load_average(),
        server_version,
        duration_s: cfg.duration_s,
        heartbeat_every_s: cfg.heartbeat_every_s,
        samples_per_batch: cfg.samples_per_batch,
        worker_phases,
        csv_phase,
    };
    println!("{}", report.markdown());
    if let Some(path) = &args.json {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
        eprintln!("loadgen: wrote {}", path.display());
    }
    let errors = report.total_errors();
    if errors > 0 {
        eprintln!("loadgen: {errors} requests failed (see the error list above)");
        std::process::exit(1);
    }
    Ok(())
}
