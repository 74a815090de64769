//! The verification suite: every case of docs/verification.md as titled convergence tables,
//! the set `raftsweep-sim verify` prints and `tests/reference.rs` compares with the
//! committed errors.

use super::advected_ch::{self, RotatingTanh};
use super::exact::{LbHarmonic, LbXy};
use super::table::ConvergenceTable;
use super::{coupled, lb, stokes};
use crate::levelset::Sphere;
use crate::model::ch::Scheme;

/// Centre used for the off-grid runs (no symmetry with the background grid).
pub const SHIFTED_CENTRE: [f64; 3] = [0.0731, -0.0459, 0.0267];

/// A selection of the suite.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Case {
    /// Laplace–Beltrami in the P1 and P2 trace spaces.
    Lb,
    /// Advected Cahn–Hilliard, space and time.
    AdvectedCh,
    /// Surface Stokes.
    Stokes,
    /// Coupled Navier–Stokes–Cahn–Hilliard.
    Nsch,
    /// Everything above.
    All,
}

impl Case {
    /// The case called `name` on the command line: lb, advected-ch, stokes, nsch or
    /// all.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "lb" => Some(Self::Lb),
            "advected-ch" => Some(Self::AdvectedCh),
            "stokes" => Some(Self::Stokes),
            "nsch" => Some(Self::Nsch),
            "all" => Some(Self::All),
            _ => None,
        }
    }

    fn includes(self, case: Case) -> bool {
        self == case || self == Case::All
    }
}

/// A convergence table with the sentence that says what was solved.
#[derive(Clone, Debug)]
pub struct Titled {
    pub title: String,
    pub table: ConvergenceTable,
}

/// Runs the selected cases on levels 2..=`max_level` (the P2 and coupled studies stop
/// at level 5) and returns their tables in suite order.
pub fn run(case: Case, max_level: u32) -> Vec<Titled> {
    let mut tables = vec![];
    let mut push = |title: String, table| tables.push(Titled { title, table });
    if case.includes(Case::Lb) {
        push(
            "Laplace–Beltrami −Δu + u = f, u = xy, unit sphere at the origin".into(),
            lb::table(2..=max_level, Sphere::unit(), &LbXy, "lb-xy"),
        );
        push(
            format!(
                "Laplace–Beltrami, u = Re((x+iy)^3), centre moved off the grid to {SHIFTED_CENTRE:?}"
            ),
            lb::table(
                2..=max_level,
                Sphere {
                    centre: SHIFTED_CENTRE,
                    radius: 1.0,
                },
                &LbHarmonic { l: 3 },
                "lb-harmonic3-shifted",
            ),
        );
        push(
            "Laplace–Beltrami in the P2 trace space (velocity-space building block), u = Re((x+iy)^3); H1 error ‖∇_{Γ_h}(u_h − u^e)‖".into(),
            lb::table_p2(2..=max_level.min(5), Sphere::unit(), &LbHarmonic { l: 3 }, "lb-p2-harmonic3"),
        );
    }
    if case.includes(Case::AdvectedCh) {
        let ex = RotatingTanh::default();
        push(
            format!(
                "Advected Cahn–Hilliard (rotating tanh, ε̂ = {}, D̂ = {}, ω = {}), space: BDF2, t = 0.25, 32 steps",
                ex.eps, ex.diffusivity, ex.omega
            ),
            advected_ch::space_table(&ex, 2..=max_level, 0.25, 32),
        );
        for (scheme, name) in [(Scheme::Bdf1, "BDF1"), (Scheme::Bdf2 { r: 1.0 }, "BDF2")] {
            push(
                format!(
                    "Advected Cahn–Hilliard, time: {name} at level 3, t = 0.5, error against 256 steps"
                ),
                advected_ch::time_table(&ex, 3, 0.5, &[4, 8, 16, 32], scheme),
            );
        }
    }
    if case.includes(Case::Stokes) {
        let c = stokes::StokesConstants::default();
        push(
            format!(
                "Surface Stokes, P2–P1 TraceFEM, u = P(−z² + z/2, y, x/2), p = xy³ + z, α = {}, c_τ = {}, rotations and pressure mean fixed by multipliers",
                c.alpha, c.c_tau
            ),
            stokes::table(2..=max_level.min(5), c),
        );
    }
    if case.includes(Case::Nsch) {
        let ex = RotatingTanh::default();
        push(
            format!(
                "Coupled NSCH, exact solution: rotating tanh carried by the computed flow (Σ' = 0, ν(c) = 1 + 9c, rotation fixed by the constraint value; ε̂ = {}, D̂ = {}, ω = {}), BDF2, t = 0.25, 16 steps, Stokes solved every step",
                ex.eps, ex.diffusivity, ex.omega
            ),
            coupled::space_table(&ex, 2..=max_level.min(5), 0.25, 16),
        );
    }
    tables
}
