//! `raftsweep`: submit parameter sweeps to a raftsweep server, follow them, and
//! download their results.

mod commands;
mod error;
mod format;
mod selector;
mod slurm;

use clap::{Parser, Subcommand, ValueEnum};
use commands::{Action, CalibrationAction, Ctx};
use error::CliError;
use raftsweep_api::client::Download;
use raftsweep_api::types::RunState;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

/// Parameter sweeps of the raftsweep lipid-domain solver.
#[derive(Parser, Debug)]
#[command(name = "raftsweep", version, about)]
struct Cli {
    /// Base URL of the raftsweep server.
    #[arg(long, global = true, env = "RAFTSWEEP_SERVER", default_value = commands::DEFAULT_SERVER)]
    server: String,
    /// Bearer token (role `read` to look, `submit` to create and control sweeps),
    /// needed once the server has tokens.
    #[arg(long, global = true, env = "RAFTSWEEP_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// File holding the token alone (instead of --token).
    #[arg(long, global = true, env = "RAFTSWEEP_TOKEN_FILE")]
    token_file: Option<std::path::PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run raftsweep on a Slurm cluster: write and submit an sbatch script.
    Slurm {
        #[command(subcommand)]
        job: SlurmJob,
    },
    /// Submit a sweep specification (a JSON file), exactly as written.
    Submit {
        /// The sweep specification.
        file: PathBuf,
        /// Make repeated submissions return the same sweep [default: a new UUID per
        /// invocation, reused when the CLI retries a lost reply].
        #[arg(long)]
        idempotency_key: Option<String>,
    },
    /// Show a sweep's runs per state, progress and ETA.
    Status {
        id: i64,
        /// Follow with a progress bar (polling every 2 s) until the sweep is completed
        /// or cancelled, then print the final status.
        #[arg(long)]
        watch: bool,
    },
    /// List sweeps, newest first.
    List {
        /// Show at most this many.
        #[arg(long, default_value_t = 50)]
        limit: u32,
    },
    /// List a sweep's runs: parameters, state, progress, attempts, error.
    Runs {
        id: i64,
        /// Only runs in this state (queued, running, retry_wait, succeeded, failed,
        /// cancelled).
        #[arg(long, value_parser = |s: &str| s.parse::<RunState>())]
        state: Option<RunState>,
    },
    /// Download a CSV export to a file (streamed; written to FILE.part, then renamed).
    Download {
        id: i64,
        /// Which export.
        #[arg(long, value_enum)]
        what: What,
        /// Where to write it.
        #[arg(long)]
        out: PathBuf,
    },
    /// Cancel a sweep: queued runs are cancelled, running ones stop at their next
    /// heartbeat.
    Cancel { id: i64 },
    /// Pause a sweep: running runs are stopped and requeued, nothing new starts.
    Pause { id: i64 },
    /// Resume a paused sweep.
    Resume { id: i64 },
    /// Requeue a sweep's failed runs.
    Retry { id: i64 },
    /// Add seeds to every cell of a sweep, finished or not (`--seeds 10`: bring it to
    /// 10 seeds; `--add 11,12`: add those); a completed sweep runs again for them.
    Extend {
        id: i64,
        /// The number of seeds the sweep should have.
        #[arg(long, conflicts_with = "add", required_unless_present = "add")]
        seeds: Option<u64>,
        /// Seeds to add, comma-separated.
        #[arg(long, value_delimiter = ',')]
        add: Vec<u64>,
    },
    /// Upload measured values (CSV with columns t_s, metric, value and optionally
    /// cell_id, label; or a JSON array of such objects) to compare with the sweep's
    /// envelope.
    Observe {
        id: i64,
        /// The file; `.json` is sent as JSON, anything else as CSV.
        file: PathBuf,
        /// Delete the sweep's observations first.
        #[arg(long)]
        replace: bool,
    },
    /// Draw a sweep's envelope figure as SVG or PNG: per cell the mean of a metric
    /// across seeds with its band over time, and the observations on top (the
    /// dashboard's figure, for papers).
    Plot {
        id: i64,
        /// The metric (a time-series column).
        #[arg(long, default_value = "domain_count")]
        metric: String,
        /// The band around the mean.
        #[arg(long, value_enum, default_value_t = Band::Minmax)]
        band: Band,
        /// Time axis linear below the first output time and logarithmic above (t = 0
        /// stays on it).
        #[arg(long)]
        log_x: bool,
        /// Only these cells (comma-separated cell ids).
        #[arg(long, value_delimiter = ',')]
        cells: Vec<String>,
        /// Draw the sweep's observations of the metric as markers, and print the
        /// fraction inside.
        #[arg(long)]
        observations: bool,
        /// Chart title.
        #[arg(long)]
        title: Option<String>,
        /// The file to write: *.svg, or *.png (a bitmap of the same figure).
        #[arg(long)]
        out: PathBuf,
        /// PNG only: pixels per SVG pixel (the SVG is 720 × 440; 2 gives 1440 × 880).
        #[arg(long, default_value_t = 2.0)]
        scale: f64,
        /// Pool each cell with the cells of the same identity (configuration and
        /// solver version) in every sweep: one run per seed.
        #[arg(long)]
        pool: bool,
    },
    /// Draw an outcome against one parameter as SVG or PNG: per cell the cross-seed mean
    /// of a metric at one time with the seeds' min–max (or the fraction of the
    /// observations inside the envelope) at its value of the parameter, one line per
    /// combination of the other parameters that vary; prints the points.
    Slice {
        id: i64,
        /// The x axis: eta_lo, eta_ld, sigma, k, a (the potential root) or level (it must vary between the
        /// cells).
        #[arg(long)]
        param: String,
        /// The metric (a time-series column).
        #[arg(long, default_value = "domain_count")]
        metric: String,
        /// The time in s: each cell's last output at or before it [default: the last
        /// output time every cell has].
        #[arg(long, conflicts_with = "inside")]
        at: Option<f64>,
        /// The fraction of the sweep's observations of the metric inside each cell's
        /// cross-seed [min, max] instead of the metric.
        #[arg(long)]
        inside: bool,
        /// Chart title.
        #[arg(long)]
        title: Option<String>,
        /// The file to write: *.svg, or *.png (a bitmap of the same figure).
        #[arg(long)]
        out: PathBuf,
        /// PNG only: pixels per SVG pixel (the SVG is 720 × 440; 2 gives 1440 × 880).
        #[arg(long, default_value_t = 2.0)]
        scale: f64,
        /// Pool each cell with the cells of the same identity (configuration and
        /// solver version) in every sweep: one run per seed.
        #[arg(long)]
        pool: bool,
    },
    /// List a sweep's cells: parameters, runs, and the dimensionless numbers that say
    /// whether the flow can matter (Péclet number, viscosity ratio, ε/R, ε/h).
    Cells { id: i64 },
    /// Compare two cells: a − b of a metric per output time with its 95 % confidence
    /// interval (paired by seed when the cells share initial conditions and seeds,
    /// Welch otherwise), or with --window one summary: the seeds' time averages over the
    /// window, tested by permutation, and with --margin for equivalence.
    Contrast {
        /// The sweep of cell a.
        id: i64,
        /// Cell a: its id from `raftsweep cells`, or what varies (`nsch`, `k=50`,
        /// `model=ch,eta_lo=2e-8`; keys model, level, k, a, eta_lo, eta_ld, sigma).
        #[arg(long)]
        a: String,
        /// Cell b, named the same ways (in `--b-sweep`'s cells).
        #[arg(long)]
        b: String,
        /// The sweep of cell b [default: the same sweep].
        #[arg(long)]
        b_sweep: Option<i64>,
        /// The metric compared.
        #[arg(long, default_value = "domain_count")]
        metric: String,
        /// Pool each cell with the cells of the same identity (configuration and
        /// solver version) in every sweep: one run per seed.
        #[arg(long)]
        pool: bool,
        /// One summary instead of the table: each seed's time average over FROM to TO
        /// seconds (the value held from each output to the next), the difference with a
        /// permutation test and a 95 % interval.
        #[arg(long, value_name = "FROM:TO", value_parser = commands::parse_window)]
        window: Option<(f64, f64)>,
        /// With --window: test equivalence within ±D, in the metric's units (two
        /// one-sided t tests at 5 %).
        #[arg(long, value_name = "D", requires = "window")]
        margin: Option<f64>,
    },
    /// Print the cross-seed statistics of a metric per cell at one output time (the
    /// last, or the last at or before `--at`), with the parameters that vary.
    Stats {
        id: i64,
        /// The metric (a time-series column).
        #[arg(long, default_value = "domain_count")]
        metric: String,
        /// The time in s: the statistics of the last output at or before it.
        #[arg(long)]
        at: Option<f64>,
        /// Pool each cell with the cells of the same identity (configuration and
        /// solver version) in every sweep: one run per seed.
        #[arg(long)]
        pool: bool,
    },
    /// Start a calibration (a JSON file, sent as written): the server searches the free
    /// parameters for the values that reproduce the target, each point a sweep of one
    /// cell × the seeds per point, until the budget is spent.
    Calibrate {
        /// The calibration specification.
        file: PathBuf,
        /// Follow with a progress bar over the points evaluated (polling every 2 s)
        /// until the calibration is completed or cancelled, then print its points.
        #[arg(long)]
        watch: bool,
    },
    /// Show a calibration: its points (J ± SE across seeds), the best point and the
    /// confidence region; or pause, resume, cancel it or set its budget.
    Calibration {
        id: i64,
        /// Print the server's view as JSON.
        #[arg(long)]
        json: bool,
        /// Follow with a progress bar until it is completed or cancelled.
        #[arg(long, conflicts_with_all = ["pause", "resume", "cancel", "budget", "core_hours"])]
        watch: bool,
        /// Propose no new points and pause the points' sweeps.
        #[arg(long, conflicts_with_all = ["resume", "cancel", "budget", "core_hours"])]
        pause: bool,
        /// Resume a paused calibration and its points' sweeps.
        #[arg(long, conflicts_with_all = ["cancel", "budget", "core_hours"])]
        resume: bool,
        /// Stop for good; the points' unfinished sweeps are cancelled.
        #[arg(long, conflicts_with_all = ["budget", "core_hours"])]
        cancel: bool,
        /// Set the total points budget (not below the points issued); a completed
        /// calibration runs again. The core-hour limit is kept unless given too.
        #[arg(long, value_name = "N")]
        budget: Option<u32>,
        /// Set the total core-hours budget (the points limit is kept unless given too).
        #[arg(long, value_name = "H", allow_negative_numbers = true)]
        core_hours: Option<f64>,
    },
    /// List calibrations, newest first: progress and best point.
    Calibrations,
    /// Print each observation against the cross-seed [min, max] of its cell at its
    /// time, the fraction inside, and the cells ranked by how well they fit.
    Envelope {
        id: i64,
        /// The metric compared.
        #[arg(long, default_value = "domain_count")]
        metric: String,
        /// Only this cell.
        #[arg(long)]
        cell: Option<String>,
        /// Pool each cell with the cells of the same identity (configuration and
        /// solver version) in every sweep: one run per seed.
        #[arg(long)]
        pool: bool,
    },
}

/// The band of `plot`.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum Band {
    /// min–max across seeds.
    Minmax,
    /// mean ± the sample standard deviation.
    Std,
}

/// The CSV exports.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum What {
    /// results.csv: one row per run.
    Results,
    /// timeseries.csv: one row per run per output time.
    Timeseries,
    /// stats.csv: one row per cell per output time.
    Stats,
}

#[derive(Subcommand, Debug)]
enum SlurmJob {
    /// Workers for the server at --server (reachable from the compute nodes), with the
    /// workers' token from --token-file (readable by you only).
    Workers {
        #[command(flatten)]
        alloc: AllocArgs,
        /// Where to write the script [default: raftsweep-workers.sbatch].
        #[arg(long)]
        script: Option<PathBuf>,
    },
    /// The whole service in one job: the server on the first node with its database
    /// and tokens in --dir (on a shared file system), the SPECs submitted, workers on
    /// every node; the server's URL goes to DIR/server-url.
    All {
        /// Sweep specifications to submit.
        #[arg(required = true)]
        specs: Vec<PathBuf>,
        /// Directory for the database, tokens, logs and server-url.
        #[arg(long)]
        dir: PathBuf,
        /// Port of the server on the first node.
        #[arg(long, default_value_t = 8080)]
        port: u16,
        #[command(flatten)]
        alloc: AllocArgs,
        /// Where to write the script [default: DIR/raftsweep-all.sbatch].
        #[arg(long)]
        script: Option<PathBuf>,
    },
}

/// What a Slurm job asks for, and how its workers run.
#[derive(clap::Args, Debug)]
struct AllocArgs {
    #[arg(long, default_value_t = 1)]
    nodes: u32,
    /// Workers (tasks) per node: one run each.
    #[arg(long, default_value_t = 1)]
    workers_per_node: u32,
    /// CPUs (solver threads) per worker.
    #[arg(long, default_value_t = 1)]
    cpus_per_worker: u32,
    #[arg(long)]
    partition: Option<String>,
    #[arg(long)]
    account: Option<String>,
    /// Time limit as sbatch takes it (04:00:00, 1-12:00:00) [default: the partition's].
    #[arg(long)]
    time: Option<String>,
    /// Seconds before the time limit at which workers checkpoint and release their runs.
    #[arg(long, default_value_t = 120)]
    signal_before_s: u32,
    /// Seconds of wall time between checkpoints of a run.
    #[arg(long, default_value_t = 300.0)]
    checkpoint_every_s: f64,
    /// Workers leave once no run has come for this many seconds (0: at the time limit).
    #[arg(long, default_value_t = 300.0)]
    exit_when_idle_s: f64,
    /// Print the script instead of submitting it.
    #[arg(long)]
    dry_run: bool,
    /// Have Slurm check the script (sbatch --test-only) instead of submitting it.
    #[arg(long, conflicts_with = "dry_run")]
    test_only: bool,
}

impl AllocArgs {
    fn allocation(&self, job_name: &str) -> slurm::Allocation {
        slurm::Allocation {
            nodes: self.nodes,
            workers_per_node: self.workers_per_node,
            cpus_per_worker: self.cpus_per_worker,
            partition: self.partition.clone(),
            account: self.account.clone(),
            time: self.time.clone(),
            signal_before_s: self.signal_before_s,
            checkpoint_every_s: self.checkpoint_every_s,
            exit_when_idle_s: self.exit_when_idle_s,
            job_name: job_name.to_string(),
        }
    }

    fn how(&self) -> slurm::Handover {
        if self.dry_run {
            slurm::Handover::DryRun
        } else if self.test_only {
            slurm::Handover::TestOnly
        } else {
            slurm::Handover::Sbatch
        }
    }
}

/// `raftsweep slurm …`: needs no server connection.
fn slurm_job(cli: &Cli, job: &SlurmJob) -> Result<String, CliError> {
    match job {
        SlurmJob::Workers { alloc, script } => {
            if cli.token.is_some() {
                return Err(CliError::usage(
                    "give the workers' token with --token-file (the script names the file, never the secret)",
                ));
            }
            let text = slurm::workers_script(&slurm::WorkersJob {
                server: cli.server.clone(),
                token_file: cli.token_file.clone(),
                alloc: alloc.allocation("raftsweep-workers"),
            })?;
            let path = script
                .clone()
                .unwrap_or_else(|| PathBuf::from("raftsweep-workers.sbatch"));
            slurm::submit(&text, &path, alloc.how())
        }
        SlurmJob::All {
            specs,
            dir,
            port,
            alloc,
            script,
        } => {
            let text = slurm::all_script(&slurm::AllJob {
                specs: specs.clone(),
                dir: dir.clone(),
                port: *port,
                alloc: alloc.allocation("raftsweep"),
            })?;
            if alloc.how() != slurm::Handover::DryRun {
                std::fs::create_dir_all(dir).map_err(|e| {
                    CliError::usage(format!("cannot create {}: {e}", dir.display()))
                })?;
            }
            let path = script
                .clone()
                .unwrap_or_else(|| dir.join("raftsweep-all.sbatch"));
            slurm::submit(&text, &path, alloc.how())
        }
    }
}

impl From<What> for Download {
    fn from(w: What) -> Self {
        match w {
            What::Results => Download::Results,
            What::Timeseries => Download::Timeseries,
            What::Stats => Download::Stats,
        }
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    let cli = Cli::parse();
    let runtime = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match runtime.block_on(dispatch(cli)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            for line in &e.lines {
                eprintln!("{line}");
            }
            ExitCode::from(e.code)
        }
    }
}

async fn dispatch(cli: Cli) -> Result<(), CliError> {
    if let Command::Slurm { job } = &cli.command {
        let text = slurm_job(&cli, job)?;
        println!("{}", text.trim_end());
        return Ok(());
    }
    let token = raftsweep_api::token::resolve(cli.token.clone(), cli.token_file.as_deref())
        .map_err(CliError::usage)?;
    let ctx = Ctx::new(&cli.server, token.as_deref())?;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    match cli.command {
        Command::Submit {
            file,
            idempotency_key,
        } => commands::submit(&ctx, &file, idempotency_key, &mut out).await,
        Command::Status { id, watch } => commands::status(&ctx, id, watch, &mut out).await,
        Command::List { limit } => commands::list(&ctx, limit, &mut out).await,
        Command::Runs { id, state } => commands::runs(&ctx, id, state, &mut out).await,
        Command::Download {
            id,
            what,
            out: path,
        } => commands::download(&ctx, id, what.into(), &path, &mut out).await,
        Command::Cancel { id } => commands::action(&ctx, id, Action::Cancel, &mut out).await,
        Command::Pause { id } => commands::action(&ctx, id, Action::Pause, &mut out).await,
        Command::Resume { id } => commands::action(&ctx, id, Action::Resume, &mut out).await,
        Command::Retry { id } => commands::action(&ctx, id, Action::Retry, &mut out).await,
        Command::Extend { id, seeds, add } => {
            commands::extend(&ctx, id, seeds, add, &mut out).await
        }
        Command::Observe { id, file, replace } => {
            commands::observe(&ctx, id, &file, replace, &mut out).await
        }
        Command::Plot {
            id,
            metric,
            band,
            log_x,
            cells,
            observations,
            title,
            out: path,
            scale,
            pool,
        } => {
            let opts = commands::PlotRequest {
                metric,
                std_band: matches!(band, Band::Std),
                log_x,
                cells,
                observations,
                title,
                png_scale: scale,
                pool: pool_of(pool),
            };
            commands::plot(&ctx, id, &opts, &path, &mut out).await
        }
        Command::Slice {
            id,
            param,
            metric,
            at,
            inside,
            title,
            out: path,
            scale,
            pool,
        } => {
            let req = commands::SliceRequest {
                param,
                metric,
                at,
                inside,
                title,
                png_scale: scale,
                pool: pool_of(pool),
            };
            commands::slice(&ctx, id, &req, &path, &mut out).await
        }
        Command::Cells { id } => commands::cells(&ctx, id, &mut out).await,
        Command::Stats {
            id,
            metric,
            at,
            pool,
        } => commands::stats(&ctx, id, &metric, at, pool_of(pool), &mut out).await,
        Command::Contrast {
            id,
            a,
            b,
            b_sweep,
            metric,
            pool,
            window,
            margin,
        } => {
            let req = commands::ContrastRequest {
                metric: &metric,
                a: &a,
                b: &b,
                b_sweep,
                pool: pool_of(pool),
                window: window.map(|(from_s, to_s)| raftsweep_api::types::SummaryWindow {
                    from_s,
                    to_s,
                    margin,
                }),
            };
            commands::contrast(&ctx, id, &req, &mut out).await
        }
        Command::Envelope {
            id,
            metric,
            cell,
            pool,
        } => commands::envelope(&ctx, id, &metric, cell.as_deref(), pool_of(pool), &mut out).await,
        Command::Calibrate { file, watch } => {
            commands::calibrate(&ctx, &file, watch, &mut out).await
        }
        Command::Calibration {
            id,
            json,
            watch,
            pause,
            resume,
            cancel,
            budget,
            core_hours,
        } => {
            let action = if pause {
                Some(CalibrationAction::Pause)
            } else if resume {
                Some(CalibrationAction::Resume)
            } else if cancel {
                Some(CalibrationAction::Cancel)
            } else if budget.is_some() || core_hours.is_some() {
                Some(CalibrationAction::Budget {
                    points: budget,
                    core_hours,
                })
            } else {
                None
            };
            match action {
                Some(a) => commands::calibration_action(&ctx, id, a, json, &mut out).await,
                None => commands::show_calibration(&ctx, id, json, watch, &mut out).await,
            }
        }
        Command::Calibrations => commands::list_calibrations(&ctx, &mut out).await,
        Command::Slurm { .. } => Ok(()),
    }
}

/// `--pool` as the API's pool.
fn pool_of(pool: bool) -> raftsweep_api::types::Pool {
    if pool {
        raftsweep_api::types::Pool::Identity
    } else {
        raftsweep_api::types::Pool::Sweep
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibration_actions_exclude_each_other_but_budget_takes_core_hours() {
        let parse = |args: &[&str]| {
            Cli::try_parse_from(["raftsweep", "calibration", "3"].iter().chain(args))
        };
        for bad in [
            &["--pause", "--cancel"][..],
            &["--resume", "--budget", "5"],
            &["--cancel", "--core-hours", "2"],
            &["--watch", "--pause"],
        ] {
            assert!(parse(bad).is_err(), "{bad:?} was accepted");
        }
        let ok = parse(&["--budget", "8", "--core-hours", "2.5"]).unwrap();
        match ok.command {
            Command::Calibration {
                budget, core_hours, ..
            } => assert_eq!((budget, core_hours), (Some(8), Some(2.5))),
            other => panic!("{other:?}"),
        }
    }
}
