//! `raftsweep-sim run`: one simulation from a JSON config into an output directory —
//! `timeseries.csv` row by row, VTK snapshots with a ParaView collection
//! (`snapshots.pvd`), `run.json` at the end — with a progress bar on stderr.

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use raftsweep_solver::config::RunConfig;
use raftsweep_solver::cut::CutMesh;
use raftsweep_solver::io::{csv::TimeSeriesWriter, vtk};
use raftsweep_solver::observables::Sample;
use raftsweep_solver::run::{RunObserver, run};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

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

/// Validates the config (errors name the field; exit 2), runs it and writes the
/// output directory.
pub fn cmd_run(
    config_path: Option<&Path>,
    out: &Path,
    quiet: bool,
    threads: Option<usize>,
) -> anyhow::Result<ExitCode> {
    let (mut config, name) = match config_path {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let config = RunConfig::from_json(&text)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            (config, path.display().to_string())
        }
        None => (RunConfig::default(), "embedded defaults".to_string()),
    };
    if threads.is_some() {
        config.threads = threads;
    }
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
            "flow: {} coupled steps of {} solves, Stokes assembly {:.1} s, coupled assembly {:.1} s, factor {:.1} s, GMRES {:.1} s; ",
            summary.coupled_steps,
            f.coupled.solves,
            f.stokes.assemble_s,
            f.coupled.assemble_s,
            f.coupled.factor_s,
            f.coupled.solve_s
        )),
        summary.timers.observe_s,
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}
