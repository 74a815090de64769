//! `raftsweep-sim verify`: every verification case that exists, as Markdown tables.

use super::advected_ch::{self, RotatingTanh};
use super::exact::{LbHarmonic, LbXy};
use super::lb;
use super::table::ConvergenceTable;
use crate::levelset::Sphere;
use crate::model::ch::Scheme;
use std::path::Path;
use std::process::ExitCode;

/// Centre used for the off-grid runs (no symmetry with the background grid).
pub const SHIFTED_CENTRE: [f64; 3] = [0.0731, -0.0459, 0.0267];

/// Runs the selected cases (`lb`, `advected-ch`, `all`) and prints their tables.
pub fn verify(case: &str, max_level: u32, json: Option<&Path>) -> anyhow::Result<ExitCode> {
    if !["lb", "advected-ch", "stokes", "nsch", "all"].contains(&case) {
        anyhow::bail!(
            "--case: unknown case `{case}` (expected lb, advected-ch, stokes, nsch or all)"
        );
    }
    if !(3..=7).contains(&max_level) {
        anyhow::bail!("--max-level: must be in 3..=7, got {max_level}");
    }
    let mut tables: Vec<(String, ConvergenceTable)> = vec![];
    if case == "lb" || case == "all" {
        tables.push((
            "Laplace–Beltrami −Δu + u = f, u = xy, unit sphere at the origin".into(),
            lb::table(2..=max_level, Sphere::unit(), &LbXy, "lb-xy"),
        ));
        tables.push((
            format!("Laplace–Beltrami, u = Re((x+iy)^3), centre moved off the grid to {SHIFTED_CENTRE:?}"),
            lb::table(2..=max_level, Sphere { centre: SHIFTED_CENTRE, radius: 1.0 }, &LbHarmonic { l: 3 }, "lb-harmonic3-shifted"),
        ));
    }
    if case == "lb" || case == "all" {
        tables.push((
            "Laplace–Beltrami in the P2 trace space (velocity-space building block), u = Re((x+iy)^3); H1 error ‖∇_{Γ_h}(u_h − u^e)‖".into(),
            lb::table_p2(2..=max_level.min(5), Sphere::unit(), &LbHarmonic { l: 3 }, "lb-p2-harmonic3"),
        ));
    }
    if case == "advected-ch" || case == "all" {
        let ex = RotatingTanh::default();
        tables.push((
            format!(
                "Advected Cahn–Hilliard (rotating tanh, ε̂ = {}, D̂ = {}, ω = {}), space: BDF2, t = 0.25, 32 steps",
                ex.eps, ex.diffusivity, ex.omega
            ),
            advected_ch::space_table(&ex, 2..=max_level, 0.25, 32),
        ));
        for (scheme, name) in [(Scheme::Bdf1, "BDF1"), (Scheme::Bdf2 { r: 1.0 }, "BDF2")] {
            tables.push((
                format!("Advected Cahn–Hilliard, time: {name} at level 3, t = 0.5, error against 256 steps"),
                advected_ch::time_table(&ex, 3, 0.5, &[4, 8, 16, 32], scheme),
            ));
        }
    }
    if case == "stokes" || case == "all" {
        let c = super::stokes::StokesConstants::default();
        tables.push((
            format!(
                "Surface Stokes, P2–P1 TraceFEM, u = P(−z² + z/2, y, x/2), p = xy³ + z, α = {}, c_τ = {}, rotations and pressure mean fixed by multipliers",
                c.alpha, c.c_tau
            ),
            super::stokes::table(2..=max_level.min(5), c),
        ));
    }
    if case == "nsch" || case == "all" {
        let ex = RotatingTanh::default();
        tables.push((
            format!(
                "Coupled NSCH, exact solution: rotating tanh carried by the computed flow (Σ' = 0, ν(c) = 1 + 9c, rotation fixed by the constraint value; ε̂ = {}, D̂ = {}, ω = {}), BDF2, t = 0.25, 16 steps, Stokes solved every step",
                ex.eps, ex.diffusivity, ex.omega
            ),
            super::coupled::space_table(&ex, 2..=max_level.min(5), 0.25, 16),
        ));
    }
    let mut failed = false;
    for (title, t) in &tables {
        println!("## {title}\n\n{}", t.to_markdown());
        for (name, rate) in t.failures() {
            println!("FAIL {}: {name} rate {rate:.2} below expectation", t.case);
            failed = true;
        }
    }
    if let Some(path) = json {
        let all: Vec<&ConvergenceTable> = tables.iter().map(|(_, t)| t).collect();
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
