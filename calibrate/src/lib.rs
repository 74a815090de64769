//! Calibration: which parameters make the model reproduce measurements, and how sure
//! that is. Free of HTTP and SQL; the service (`raftsweep-server`) stores the points and
//! runs them as ordinary sweeps, and asks this crate what each point scored, what to run
//! next and which points the seed noise cannot tell from the best.
//!
//! - [`space`]: the free parameters' bounds and the unit cube the optimizer works in.
//! - [`objective`]: a point's J (fair CRPS of the counts + log error of the speeds) and its
//!   jackknife standard error across seeds, built on [`score`].
//! - [`ordering`]: a target ordering of two compositions' window-averaged counts (the
//!   discordance of their seeds, 1 − AUC), a term of the objective.
//! - [`propose`]: the next points to run (Latin hypercube, then GP Bayesian optimization).
//! - [`region`]: the best point and the points tied with it within the seed noise.
//! - [`synthetic`]: a cheap stochastic stand-in for the solver (not physics) to test the
//!   machinery against a known truth.

pub mod objective;
pub mod ordering;
pub mod propose;
pub mod region;
pub mod score;
pub mod space;
pub mod synthetic;

pub use objective::{Objective, Target, objective};
pub use propose::{Evaluated, ProposeError, initial_design_size, propose};
pub use region::{Region, region};
pub use space::{Bound, Scale, Space};
