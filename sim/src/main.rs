//! `raftsweep-sim`: run one simulation from a JSON config, run the verification
//! cases, benchmark the parts of a Cahn–Hilliard step, or turn a run's files into
//! pictures (a snapshot as PNG, time series as SVG or PNG).
//!
//! The binary is the command line only: the numerics are raftsweep-solver's, the
//! pictures raftsweep-viz's. Exit codes: 0 success; 1 a failed verification or an
//! unreadable/unwritable file of `render`/`plot`; 2 any other error (bad arguments or
//! configuration, a failed run).

mod bench;
mod bench_runs;
mod run;
mod verify;

use clap::{Parser, Subcommand};
use raftsweep_solver::signals::take_stop_signals;
use raftsweep_viz::{ToolError, plot, render};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "raftsweep-sim",
    version,
    about = "TraceFEM simulations of lipid-domain coarsening on a vesicle"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the job described by CONFIG (JSON, physical units). Without CONFIG, the
    /// embedded defaults: the published 1:1:15 problem with flow (nsch, level 5, 4000 s).
    Run {
        config: Option<PathBuf>,
        /// Output directory (created): timeseries.csv, run.json, snapshots/.
        #[arg(long)]
        out: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Solver threads, overriding the configuration's `threads` (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Run the verification cases and print convergence tables; exits 1 when a rate
    /// falls short of its expected value.
    Verify {
        /// Which case: lb, advected-ch, stokes, nsch, or all.
        #[arg(long, default_value = "all")]
        case: String,
        /// Finest mesh level of the space studies (2 is the coarsest).
        #[arg(long, default_value_t = 5)]
        max_level: u32,
        /// Also write the tables as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Time the parts of a Cahn–Hilliard step per mesh level (release builds only).
    Bench {
        /// Mesh levels to time, e.g. 3..6 or 5.
        #[arg(long, default_value = "3..6")]
        levels: String,
        /// Step attempts to average over per level.
        #[arg(long, default_value_t = 20)]
        attempts: usize,
        /// Precision of the preconditioner's triangular solves: single or double.
        #[arg(long, default_value = "single")]
        precision: String,
        /// Refactor the preconditioner when GMRES needs more than this many iterations
        /// (default: the discretization's value).
        #[arg(long)]
        refactor_after: Option<usize>,
    },
    /// Time the flow solver inside the nsch time loop per mesh level (release builds
    /// only): Stokes assembly, factorizations, GMRES, cost per time step, peak memory.
    BenchFlow {
        /// Mesh levels, e.g. 4..5 or 5.
        #[arg(long, default_value = "3..5")]
        levels: String,
        /// Simulated time per level in s (from the random start: the spinodal phase).
        #[arg(long, default_value_t = 0.01)]
        t_final: f64,
    },
    /// Whole runs of the published 1:1:15 problem (seed 1, one thread, one process per
    /// run) as a table: steps, rejections, coupled steps, area drift, energy rises,
    /// time split, wall time and peak memory (release builds only).
    BenchRuns {
        /// MODEL:LEVEL:K:T_FINAL entries separated by commas (K the line-tension scale).
        #[arg(long, default_value = "nsch:4:1:4000,nsch:4:50:4000,nsch:5:1:4000")]
        cases: String,
        /// Run the first case in this process and print its row as JSON (what the
        /// table's child processes do).
        #[arg(long, hide = true)]
        one: bool,
    },
    /// Render a snapshot (.vtu written by `run`) as a PNG picture.
    ///
    /// The scalar field is colour-mapped (viridis) on the shaded surface, seen
    /// orthographically, with arrows for a tangential vector field, a colour bar along
    /// the bottom and the time at the top left. Exits 2 for bad arguments (e.g. an
    /// unknown field), 1 when a file cannot be read or written.
    Render {
        /// The snapshot, e.g. RUN/snapshots/c_t4000s.vtu.
        snapshot: PathBuf,
        /// The PNG to write.
        #[arg(long)]
        out: PathBuf,
        /// Width and height in pixels.
        #[arg(long, default_value_t = 800)]
        size: u32,
        /// Direction from the centre towards the viewer, x,y,z.
        #[arg(long, default_value = "1,0.6,0.8", allow_hyphen_values = true)]
        view_from: String,
        /// Scalar point array to colour by.
        #[arg(long, default_value = "c")]
        field: String,
        /// Vector point array to draw as arrows (skipped with a note when absent).
        #[arg(long, default_value = "u")]
        vectors: String,
        /// About how many arrows over the visible hemisphere (0: none).
        #[arg(long, default_value_t = 400)]
        arrows: usize,
        /// The snapshot's time in s for the time label (default: from a name
        /// c_t<T>s.vtu as `run` writes it; no label when neither gives one).
        #[arg(long)]
        time: Option<f64>,
    },
    /// Plot columns of timeseries.csv files as a line chart (SVG or PNG).
    ///
    /// One line per file, a legend of file names when there are several. Exits 2 for
    /// bad arguments (e.g. an unknown column), 1 when a file cannot be read or written.
    Plot {
        /// The CSV files (a header row of column names, then numbers).
        #[arg(required = true)]
        csv: Vec<PathBuf>,
        /// The file to write: *.svg, or *.png (a bitmap of the same chart); other
        /// names are refused.
        #[arg(long)]
        out: PathBuf,
        /// PNG only: pixels per SVG pixel (the SVG is 720 × 440; 2 gives 1440 × 880).
        #[arg(long, default_value_t = 2.0)]
        scale: f64,
        /// Column for the y axis.
        #[arg(long, default_value = "domain_count")]
        y: String,
        /// Column for the x axis.
        #[arg(long, default_value = "t_s")]
        x: String,
        /// Logarithmic x axis with decade ticks (rows with x ≤ 0 are skipped).
        #[arg(long)]
        log_x: bool,
        /// Logarithmic y axis (rows with y ≤ 0 are skipped).
        #[arg(long)]
        log_y: bool,
        /// Chart title.
        #[arg(long)]
        title: Option<String>,
        /// One line per value of this column (`run_id` for a sweep's timeseries.csv,
        /// `cell_id` for its stats.csv); files holding several series are refused
        /// without it.
        #[arg(long)]
        group_by: Option<String>,
    },
}

fn main() -> ExitCode {
    // Before anything allocates much: large blocks mapped and returned whole
    // (`raftsweep_solver::allocator`).
    raftsweep_solver::allocator::hold_mmap_threshold();
    // First, before the rayon pool starts: a SIGTERM during a METIS call would otherwise
    // reach METIS's handler and crash the run (`raftsweep_solver::signals`). Both signals
    // still end the process by their default action.
    if let Err(e) = take_stop_signals(|_| false) {
        eprintln!("warning: {e}; a SIGTERM during a METIS call may crash the run");
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run {
            config,
            out,
            quiet,
            threads,
        } => run::cmd_run(config.as_deref(), &out, quiet, threads),
        Command::Verify {
            case,
            max_level,
            json,
        } => verify::cmd_verify(&case, max_level, json.as_deref()),
        Command::Bench {
            levels,
            attempts,
            precision,
            refactor_after,
        } => bench::cmd_bench(&levels, attempts, &precision, refactor_after),
        Command::BenchFlow { levels, t_final } => bench::cmd_bench_flow(&levels, t_final),
        Command::BenchRuns { cases, one } => bench_runs::cmd_bench_runs(&cases, one),
        Command::Render {
            snapshot,
            out,
            size,
            view_from,
            field,
            vectors,
            arrows,
            time,
        } => tool_exit_code(render::parse_direction(&view_from).and_then(|view_from| {
            let opts = render::RenderOptions {
                size,
                view_from,
                field,
                vectors: Some(vectors),
                arrows,
                time_s: time,
            };
            render::cli(&snapshot, &out, &opts)
        })),
        Command::Plot {
            csv,
            out,
            y,
            x,
            log_x,
            log_y,
            title,
            group_by,
            scale,
        } => {
            let opts = plot::PlotOptions {
                x,
                y,
                log_x,
                log_y,
                title,
                group_by,
                png_scale: scale,
            };
            tool_exit_code(plot::cli(&csv, &out, &opts))
        }
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// Maps a picture tool's result onto the binary's conventions: usage errors come back
/// as `Err` (printed as `error: …`, exit 2, like every other bad-argument error);
/// input/output errors are printed the same way here and exit 1.
fn tool_exit_code(result: Result<(), ToolError>) -> anyhow::Result<ExitCode> {
    match result {
        Ok(()) => Ok(ExitCode::SUCCESS),
        Err(ToolError::Usage(msg)) => Err(anyhow::anyhow!(msg)),
        Err(ToolError::Io(msg)) => {
            eprintln!("error: {msg}");
            Ok(ExitCode::from(1))
        }
    }
}
