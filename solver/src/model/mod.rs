//! Models a run may select (docs/numerics.md, “The model”): `ch` is the Cahn–Hilliard stepper alone;
//! `nsch` couples it with the surface flow (`flow`, on the Stokes solver `stokes`).

pub mod ch;
pub mod constitutive;
pub mod coupled;
pub mod flow;
pub mod stokes;
