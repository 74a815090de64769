//! `raftsweep-sim bench-runs`: whole runs of the published 1:1:15 problem, one process
//! each (so the peak memory is the run's own), as a table: steps, rejections, coupled
//! steps, the checks of the integrator (area drift, Σ'E_CH + KE falling at every
//! output) and where the time went. The figures of docs/performance.md come from it.

use raftsweep_solver::config::{Model, RunConfig};
use serde::{Deserialize, Serialize};
use std::process::ExitCode;

/// One case: mesh level, line-tension scale and final time.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct Case {
    pub model: Model,
    pub level: u32,
    pub k: f64,
    pub t_final_s: f64,
}

/// What one case measured.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CaseRow {
    pub case: Case,
    pub steps: u64,
    pub rejected: u64,
    pub coupled: u64,
    /// Coupled steps that one lagging rule alone asked for: the step limit, the
    /// displacement bound, the change of c.
    pub coupled_alone: [u64; 3],
    pub area_drift: f64,
    /// Outputs at which Σ'E_CH + KE was above the output before (relative 1e-12).
    pub energy_rises: usize,
    pub outputs: usize,
    pub wall_s: f64,
    pub flow_s: f64,
    pub ch_s: f64,
    pub factorizations: u64,
    pub peak_rss_mib: f64,
}

/// Parses `MODEL:LEVEL:K:T` entries separated by commas, e.g. `nsch:4:1:4000,nsch:4:50:4000`.
pub fn parse_cases(s: &str) -> anyhow::Result<Vec<Case>> {
    s.split(',')
        .map(|item| {
            let parts: Vec<&str> = item.trim().split(':').collect();
            let [model, level, k, t] = parts[..] else {
                anyhow::bail!("--cases: `{item}` is not MODEL:LEVEL:K:T_FINAL");
            };
            let model = match model {
                "nsch" => Model::Nsch,
                "ch" => Model::Ch,
                _ => anyhow::bail!("--cases: model `{model}` is not nsch or ch"),
            };
            let num = |x: &str, what: &str| -> anyhow::Result<f64> {
                x.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite() && *v > 0.0)
                    .ok_or_else(|| {
                        anyhow::anyhow!("--cases: {what} `{x}` is not a positive number")
                    })
            };
            Ok(Case {
                model,
                level: level
                    .parse()
                    .map_err(|_| anyhow::anyhow!("--cases: level `{level}` is not an integer"))?,
                k: num(k, "k")?,
                t_final_s: num(t, "t_final")?,
            })
        })
        .collect()
}

/// The configuration of a case: the published 1:1:15 problem (seed 1, random start) with
/// the published output grid, one thread.
fn config(case: &Case) -> RunConfig {
    let grid = [
        0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0,
        100.0, 200.0, 500.0, 1000.0, 2000.0, 4000.0,
    ];
    RunConfig {
        model: case.model,
        level: case.level,
        line_tension_scale: case.k,
        t_final_s: case.t_final_s,
        output_times_s: Some(grid.into_iter().filter(|&t| t <= case.t_final_s).collect()),
        eta_lo_pa_s_m: 3e-8,
        eta_ld_pa_s_m: 3e-9,
        threads: Some(1),
        ..RunConfig::default()
    }
}

/// Runs one case in this process and returns its row.
pub fn run_case(case: &Case) -> anyhow::Result<CaseRow> {
    let cfg = config(case);
    cfg.validate().map_err(|e| {
        anyhow::anyhow!(
            "{}",
            e.iter()
                .map(|f| format!("{}: {}", f.field, f.reason))
                .collect::<Vec<_>>()
                .join("; ")
        )
    })?;
    let mut out = raftsweep_solver::run::Collect::default();
    let s = raftsweep_solver::run::run(&cfg, &mut out)?;
    let energy_rises = out
        .samples
        .windows(2)
        .filter(|w| w[1].energy_total > w[0].energy_total * (1.0 + 1e-12))
        .count();
    let coupled_alone = s.flow.as_ref().map_or([0; 3], |f| {
        let a = f.coupled_by.alone;
        [a.step_limit, a.displacement, a.change]
    });
    let (flow_s, factorizations) = s.flow.as_ref().map_or((0.0, 0), |f| {
        let c = &f.coupled;
        (
            f.stokes.assemble_s + c.assemble_s + c.factor_s + c.solve_s,
            c.factorizations + f.stokes.factorizations,
        )
    });
    Ok(CaseRow {
        case: *case,
        steps: s.steps,
        rejected: s.rejected_steps,
        coupled: s.coupled_steps,
        coupled_alone,
        area_drift: s.area_fraction_drift,
        energy_rises,
        outputs: out.samples.len(),
        wall_s: s.wall_s,
        flow_s,
        ch_s: s.timers.step_s,
        factorizations,
        peak_rss_mib: crate::bench::peak_rss_mib(),
    })
}

/// `raftsweep-sim bench-runs`: each case in a child process of this binary, then the
/// table. With `one`, runs that single case here and prints its row as JSON.
pub fn cmd_bench_runs(cases: &str, one: bool) -> anyhow::Result<ExitCode> {
    let cases = parse_cases(cases)?;
    if one {
        let row = run_case(&cases[0])?;
        println!("{}", serde_json::to_string(&row)?);
        return Ok(ExitCode::SUCCESS);
    }
    if cfg!(debug_assertions) {
        eprintln!("warning: debug build; build with --release for meaningful timings");
    }
    println!(
        "published 1:1:15 problem (η_lo 3e-8, η_ld 3e-9 Pa·s·m, σ_γ 1.4 pN), seed 1, random start, default tolerances, one thread per run, one process per run\n"
    );
    println!(
        "| model | level | k | t_final | steps | rejected | coupled steps (one rule alone: step limit / displacement / change) | area drift | Σ'E_CH + KE rises (outputs) | flow | Cahn–Hilliard | factorizations | wall | peak RSS |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let exe = std::env::current_exe()?;
    for case in &cases {
        let spec = format!(
            "{}:{}:{}:{}",
            case.model.as_str(),
            case.level,
            case.k,
            case.t_final_s
        );
        let child = std::process::Command::new(&exe)
            .args(["bench-runs", "--one", "--cases", &spec])
            .stderr(std::process::Stdio::inherit())
            .output()?;
        if !child.status.success() {
            anyhow::bail!("case {spec} failed ({})", child.status);
        }
        let row: CaseRow = serde_json::from_slice(&child.stdout)?;
        println!(
            "| {} | {} | {} | {} s | {} | {} ({:.1} %) | {} ({} / {} / {}) | {:.1e} | {} of {} | {:.0} s | {:.0} s | {} | {:.0} s | {:.0} MiB |",
            row.case.model.as_str(),
            row.case.level,
            row.case.k,
            row.case.t_final_s,
            row.steps,
            row.rejected,
            100.0 * row.rejected as f64 / (row.steps + row.rejected).max(1) as f64,
            row.coupled,
            row.coupled_alone[0],
            row.coupled_alone[1],
            row.coupled_alone[2],
            row.area_drift,
            row.energy_rises,
            row.outputs.saturating_sub(1),
            row.flow_s,
            row.ch_s,
            row.factorizations,
            row.wall_s,
            row.peak_rss_mib
        );
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cases_parse_and_bad_ones_name_the_part() {
        let c = parse_cases("nsch:4:1:4000, ch:3:1:10").unwrap();
        assert_eq!(c.len(), 2);
        assert_eq!(
            (c[1].model, c[1].level, c[1].t_final_s),
            (Model::Ch, 3, 10.0)
        );
        let e = parse_cases("nsch:4:x:4000").unwrap_err().to_string();
        assert!(e.contains("k `x`"), "{e}");
        let e = parse_cases("nsch:4:1").unwrap_err().to_string();
        assert!(e.contains("MODEL:LEVEL:K:T_FINAL"), "{e}");
    }

    #[test]
    fn a_short_case_reports_its_checks() {
        let row = run_case(&Case {
            model: Model::Nsch,
            level: 2,
            k: 10.0,
            t_final_s: 0.01,
        })
        .unwrap();
        assert!(row.steps > 0 && row.coupled > 0);
        assert!(row.area_drift < 1e-10, "{}", row.area_drift);
        assert_eq!(row.outputs, 5, "t = 0.001, 0.002, 0.005, 0.01 and t = 0");
    }
}
