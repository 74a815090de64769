//! Physical ↔ scaled units (solver.md §1): the only place scale factors live.
//!
//! Length unit R (the vesicle radius), time unit 1 s, c dimensionless. Inputs are
//! physical (µm, cm²/s, s); the solver sees only [`Scaled`].

use serde::Serialize;

/// Physical inputs of the Cahn–Hilliard part.
#[derive(Clone, Copy, Debug)]
pub struct Physical {
    pub diameter_um: f64,
    pub epsilon_um: f64,
    pub diffusivity_cm2_s: f64,
}

/// Scaled numbers a run used (recorded in `run.json`).
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Scaled {
    /// R in metres (the length unit).
    pub radius_m: f64,
    /// ε̂ = ε/R.
    pub eps: f64,
    /// D̂ = D/R² in 1/s.
    pub diffusivity: f64,
}

impl Scaled {
    pub fn from_physical(p: &Physical) -> Self {
        let radius_m = 0.5 * p.diameter_um * 1e-6;
        let eps = p.epsilon_um * 1e-6 / radius_m;
        let diffusivity = p.diffusivity_cm2_s * 1e-4 / (radius_m * radius_m);
        Self {
            radius_m,
            eps,
            diffusivity,
        }
    }

    /// An area in µm² as a scaled area (units of R²).
    pub fn area_from_um2(&self, a_um2: f64) -> f64 {
        a_um2 * 1e-12 / (self.radius_m * self.radius_m)
    }

    /// A length in units of R as µm.
    pub fn length_to_um(&self, l: f64) -> f64 {
        l * self.radius_m * 1e6
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn published_defaults_scale_to_the_spec_numbers() {
        let s = Scaled::from_physical(&Physical {
            diameter_um: 10.0,
            epsilon_um: 0.1,
            diffusivity_cm2_s: 1e-5,
        });
        assert!((s.eps - 0.02).abs() < 1e-15);
        assert!((s.diffusivity - 40.0).abs() < 1e-12);
        assert!((s.area_from_um2(25.0) - 1.0).abs() < 1e-12);
    }
}
