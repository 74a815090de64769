//! `raftsweep-sim`: run one simulation from a JSON config, run the verification
//! cases, benchmark the parts of a Cahn–Hilliard step, or turn a run's files into
//! pictures (a snapshot as PNG, time series as SVG).

use anyhow::Context;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use raftsweep_solver::config::RunConfig;
use raftsweep_solver::cut::CutMesh;
use raftsweep_solver::io::{ToolError, csv::TimeSeriesWriter, plot, render, vtk};
use raftsweep_solver::observables::Sample;
use raftsweep_solver::run::{RunObserver, run};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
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
    },
    /// Run the verification cases and print convergence tables; exits 1 when a rate
    /// falls short of its expected value.
    Verify {
        /// Which case: lb, advected-ch, stokes, or all.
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
    /// Render a snapshot (.vtu written by `run`) as a PNG picture.
    ///
    /// The scalar field is colour-mapped (viridis) on the shaded surface, seen
    /// orthographically, with arrows for a tangential vector field. Exits 2 for bad arguments (e.g. an unknown field), 1 when a file cannot be read or written.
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
    },
    /// Plot columns of timeseries.csv files as an SVG line chart.
    ///
    /// One line per file, a legend of file names when there are several. Exits 2 for bad arguments (e.g. an unknown
    /// column), 1 when a file cannot be read or written.
    Plot {
        /// The CSV files (a header row of column names, then numbers).
        #[arg(required = true)]
        csv: Vec<PathBuf>,
        /// The SVG to write.
        #[arg(long)]
        out: PathBuf,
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
    },
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run { config, out, quiet } => cmd_run(config.as_deref(), &out, quiet),
        Command::Verify {
            case,
            max_level,
            json,
        } => raftsweep_solver::verify::cli::verify(&case, max_level, json.as_deref()),
        Command::Bench {
            levels,
            attempts,
            precision,
            refactor_after,
        } => raftsweep_solver::bench::cli(&levels, attempts, &precision, refactor_after),
        Command::BenchFlow { levels, t_final } => {
            raftsweep_solver::bench::flow_cli(&levels, t_final)
        }
        Command::Render {
            snapshot,
            out,
            size,
            view_from,
            field,
            vectors,
            arrows,
        } => ToolError::exit_code(render::parse_direction(&view_from).and_then(|view_from| {
            let opts = render::RenderOptions {
                size,
                view_from,
                field,
                vectors: Some(vectors),
                arrows,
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
        } => {
            let opts = plot::PlotOptions {
                x,
                y,
                log_x,
                log_y,
                title,
            };
            ToolError::exit_code(plot::cli(&csv, &out, &opts))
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

/// Writes the CSV row by row, VTK snapshots and a ParaView collection, and drives the
/// progress bar (log-scaled in time: coarsening spans seven decades).
struct FileObserver {
    csv: TimeSeriesWriter<BufWriter<File>>,
    dir: PathBuf,
    snapshots: Vec<(f64, String)>,
    bar: ProgressBar,
    t_final: f64,
}

impl FileObserver {
    fn log_progress(&self, t: f64) -> u64 {
        let t0 = 1e-4;
        ((1.0 + t / t0).ln() / (1.0 + self.t_final / t0).ln() * 1000.0) as u64
    }
}

impl RunObserver for FileObserver {
    fn sample(&mut self, s: &Sample) -> anyhow::Result<()> {
        self.csv.write(s).context("writing timeseries.csv")
    }

    fn snapshot(
        &mut self,
        t_s: f64,
        cut: &CutMesh,
        c: &[f64],
        mu: &[f64],
        velocity_um_s: &[nalgebra::Vector3<f64>],
    ) -> anyhow::Result<()> {
        let name = format!("snapshots/c_t{t_s}s.vtu");
        let mut f = BufWriter::new(
            File::create(self.dir.join(&name)).with_context(|| format!("creating {name}"))?,
        );
        let vectors: &[(&str, &[nalgebra::Vector3<f64>])] = if velocity_um_s.is_empty() {
            &[]
        } else {
            &[("u", velocity_um_s)]
        };
        vtk::write_surface(&mut f, cut, &[("c", c), ("mu", mu)], vectors)?;
        f.flush()?;
        self.snapshots.push((t_s, name));
        let mut pvd = String::from(
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n<Collection>\n",
        );
        for (t, n) in &self.snapshots {
            pvd.push_str(&format!("<DataSet timestep=\"{t}\" file=\"{n}\"/>\n"));
        }
        pvd.push_str("</Collection>\n</VTKFile>\n");
        std::fs::write(self.dir.join("snapshots.pvd"), pvd).context("writing snapshots.pvd")
    }

    fn progress(&mut self, t_s: f64, dt_s: f64, steps: u64) -> ControlFlow<()> {
        if steps % 16 == 0 || t_s >= self.t_final {
            self.bar.set_position(self.log_progress(t_s));
            self.bar
                .set_message(format!("t = {t_s:.4e} s  Δt = {dt_s:.2e} s  steps {steps}"));
        }
        ControlFlow::Continue(())
    }
}

fn cmd_run(config_path: Option<&Path>, out: &Path, quiet: bool) -> anyhow::Result<ExitCode> {
    let (config, name) = match config_path {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let config = RunConfig::from_json(&text)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            (config, path.display().to_string())
        }
        None => (RunConfig::default(), "embedded defaults".to_string()),
    };
    if let Err(errors) = config.validate() {
        let list: Vec<String> = errors.iter().map(|e| e.to_string()).collect();
        anyhow::bail!("{name}: invalid configuration: {}", list.join("; "));
    }
    std::fs::create_dir_all(out.join("snapshots"))
        .with_context(|| format!("creating {}", out.display()))?;
    let csv_path = out.join("timeseries.csv");
    let csv = TimeSeriesWriter::new(BufWriter::new(
        File::create(&csv_path).with_context(|| format!("creating {}", csv_path.display()))?,
    ))?;
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(1000)
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {msg}")
            .expect("static template")
            .progress_chars("=> "),
    );
    let mut observer = FileObserver {
        csv,
        dir: out.to_path_buf(),
        snapshots: vec![],
        bar,
        t_final: config.t_final_s,
    };
    let summary = run(&config, &mut observer)?;
    observer.bar.finish_and_clear();
    let json = serde_json::to_string_pretty(&summary)?;
    std::fs::write(out.join("run.json"), json + "\n").context("writing run.json")?;
    eprintln!(
        "done: {} steps ({} rejected), {} outputs, wall {:.1} s (CH: assemble {:.1} s, factor {:.1} s, solve {:.1} s; {}observe {:.1} s) -> {}",
        summary.steps,
        summary.rejected_steps,
        summary.outputs,
        summary.wall_s,
        summary.timers.assemble_s,
        summary.timers.factor_s,
        summary.timers.solve_s,
        summary.flow.as_ref().map_or_else(String::new, |f| format!(
            "flow: {} solves, assemble {:.1} s, factor {:.1} s, GMRES {:.1} s; ",
            f.stokes.solves, f.stokes.assemble_s, f.stokes.factor_s, f.stokes.solve_s
        )),
        summary.timers.observe_s,
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}
