//! Models a run may select (solver.md §2). `ch`: Cahn–Hilliard alone.
//! The coupled `nsch` model arrives with the flow solver.

pub mod ch;
pub mod stokes;
