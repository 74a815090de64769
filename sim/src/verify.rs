//! `raftsweep-sim verify`: the verification suite (raftsweep-solver's
//! `verify::suite`) as Markdown tables, with a FAIL line for every rate below its
//! expectation and, optionally, the tables as JSON.

use raftsweep_solver::verify::ConvergenceTable;
use raftsweep_solver::verify::suite::{self, Case};
use std::path::Path;
use std::process::ExitCode;

/// Runs the selected cases, prints their tables and exits 1 when a rate falls short.
pub fn cmd_verify(case: &str, max_level: u32, json: Option<&Path>) -> anyhow::Result<ExitCode> {
    let Some(selected) = Case::from_name(case) else {
        anyhow::bail!(
            "--case: unknown case `{case}` (expected lb, advected-ch, stokes, nsch or all)"
        );
    };
    if !(3..=7).contains(&max_level) {
        anyhow::bail!("--max-level: must be in 3..=7, got {max_level}");
    }
    let tables = suite::run(selected, max_level);
    let mut failed = false;
    for t in &tables {
        println!("## {}\n\n{}", t.title, t.table.to_markdown());
        for (name, rate) in t.table.failures() {
            println!(
                "FAIL {}: {name} rate {rate:.2} below expectation",
                t.table.case
            );
            failed = true;
        }
    }
    if let Some(path) = json {
        let all: Vec<&ConvergenceTable> = tables.iter().map(|t| &t.table).collect();
        std::fs::write(path, serde_json::to_string_pretty(&all)?)?;
    }
    println!(
        "{}",
        if failed {
            "verification FAILED"
        } else {
            "all observed rates meet their expected values"
        }
    );
    Ok(if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}
