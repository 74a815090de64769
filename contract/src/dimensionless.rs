//! The dimensionless numbers of a run that say whether the membrane flow can change the
//! coarsening (definitions and their use: docs/numerics.md, “Dimensionless numbers”).
//!
//! The flow is driven by line tension and resisted by the surface viscosity, so its
//! speed scale is V = σ_eff / η̄, where σ_eff is the line energy the diffuse interface
//! actually carries (the Korteweg coefficient Σ times R·ε̂·√2/12, the energy per length
//! of a flat tanh profile of f0 = c²(1−c)²/4) and η̄ = a·η_lo + (1−a)·η_ld the
//! area-weighted membrane viscosity. The Péclet number Pe = V·R/D compares transport by
//! that flow over the vesicle radius with diffusion over it: Pe ≪ 1 says the flow
//! moves the phase field much less than diffusion does. (Rejected: V = σ_γ/η_ld, which
//! ignores the `paper` convention's factor ε̂√2/12 ≈ 1/424 and the slow l_o phase.)

use crate::config::{LINE_ENERGY_PER_EPS, RunConfig};
use serde::{Deserialize, Serialize};

/// The Korteweg coefficient Σ = k·σ_γ/R in N/m for line tension `sigma_n` (N), scale k
/// and radius `radius_m`.
pub fn korteweg_n_m(scale: f64, sigma_n: f64, radius_m: f64) -> f64 {
    scale * sigma_n / radius_m
}

/// Dimensionless numbers of a run configuration (and the two scales behind Pe).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Dimensionless {
    /// σ_eff = Σ·R·ε̂·√2/12 in pN: the line tension the model's interface carries
    /// (k·σ_γ·ε̂√2/12: σ_γ at k = 6√2/ε̂, σ_γ·ε̂√2/12 at k = 1).
    pub effective_line_tension_pn: f64,
    /// V = σ_eff/η̄ in µm/s, η̄ = a·η_lo + (1−a)·η_ld.
    pub velocity_scale_um_s: f64,
    /// Pe = V·R/D: flow transport against diffusion over the radius. For `ch` runs, the
    /// number the flow would have.
    pub peclet: f64,
    /// η_lo/η_ld.
    pub viscosity_ratio: f64,
    /// Cn = ε/R.
    pub cahn: f64,
    /// ε/h, h = (10/3)R/2^(level+1) the background mesh size: how many mesh cells the
    /// interface width spans.
    pub epsilon_over_h: f64,
}

impl Dimensionless {
    pub fn of(c: &RunConfig) -> Self {
        let radius_m = 0.5 * c.diameter_um * 1e-6;
        let cahn = c.epsilon_um / (0.5 * c.diameter_um);
        let sigma_n = c.line_tension_pn * 1e-12;
        let korteweg = korteweg_n_m(c.line_tension_k(), sigma_n, radius_m);
        let sigma_eff = korteweg * radius_m * cahn * LINE_ENERGY_PER_EPS;
        let a = c.area_fraction;
        let eta = a * c.eta_lo_pa_s_m + (1.0 - a) * c.eta_ld_pa_s_m;
        let v = sigma_eff / eta;
        let h = (10.0 / 3.0) / 2f64.powi(c.level as i32 + 1);
        Self {
            effective_line_tension_pn: sigma_eff * 1e12,
            velocity_scale_um_s: v * 1e6,
            peclet: v * radius_m / (c.diffusivity_cm2_s * 1e-4),
            viscosity_ratio: c.eta_lo_pa_s_m / c.eta_ld_pa_s_m,
            cahn,
            epsilon_over_h: cahn / h,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_published_1_1_15_numbers() {
        // σ_eff = 1.4 pN · 0.02 · √2/12 = 3.30e-3 pN; η̄ = 0.29·3.065e-8 + 0.71·3e-9
        // = 1.1019e-8 Pa·s·m; V = 3.30e-15 N / 1.1019e-8 = 2.995e-7 m/s;
        // Pe = V · 5e-6 m / 1e-9 m²/s = 1.50e-3.
        let c = RunConfig::default();
        let d = Dimensionless::of(&c);
        let sigma_eff = 1.4 * 0.02 * 2f64.sqrt() / 12.0;
        assert!((d.effective_line_tension_pn - sigma_eff).abs() < 1e-15);
        let eta = 0.29 * 3.065e-8 + 0.71 * 3e-9;
        let v = sigma_eff * 1e-12 / eta;
        assert!((d.velocity_scale_um_s - v * 1e6).abs() < 1e-12);
        assert!((d.peclet - v * 5e-6 / 1e-9).abs() < 1e-12);
        assert!((d.peclet - 1.4975e-3).abs() < 1e-6, "{}", d.peclet);
        assert!((d.viscosity_ratio - 3.065e-8 / 3e-9).abs() < 1e-12);
        assert!((d.cahn - 0.02).abs() < 1e-15);
        // Level 5: h = (10/3)/64 = 0.0521, ε/h = 0.384.
        assert!((d.epsilon_over_h - 0.02 * 64.0 * 0.3).abs() < 1e-12);
    }

    #[test]
    fn the_physical_convention_carries_sigma_and_raises_pe_424_fold() {
        let paper = RunConfig::default();
        let physical = RunConfig {
            line_tension_convention: Some(crate::config::LineTension::Physical),
            ..RunConfig::default()
        };
        let (p, q) = (Dimensionless::of(&paper), Dimensionless::of(&physical));
        assert!((q.effective_line_tension_pn - 1.4).abs() < 1e-12);
        let ratio = q.peclet / p.peclet;
        assert!((ratio - 6.0 * 2f64.sqrt() / 0.02).abs() < 1e-9, "{ratio}");
    }
}
