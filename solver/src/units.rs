//! Physical ↔ scaled units (docs/numerics.md, “Units”): the only place scale factors live.
//!
//! Length unit R (the vesicle radius), time unit 1 s, c dimensionless. Inputs are
//! physical (µm, cm²/s, s, Pa·s·m, pN, g/(mol·Å²)); the solver sees only [`Scaled`].
//! Momentum is divided by η_ld, so viscosities become the ratio ν = η/η_ld, the
//! Korteweg coefficient Σ' = Σ·(1 s)/η_ld (1/s) and densities ρ' = ρR²/(η_ld·1 s).

use serde::Serialize;

use raftsweep_contract::dimensionless::korteweg_n_m;

/// Physical inputs.
#[derive(Clone, Copy, Debug)]
pub struct Physical {
    pub diameter_um: f64,
    pub epsilon_um: f64,
    pub diffusivity_cm2_s: f64,
    pub eta_lo_pa_s_m: f64,
    pub eta_ld_pa_s_m: f64,
    pub line_tension_pn: f64,
    /// k in Σ = k·σ_γ/R.
    pub line_tension_scale: f64,
    pub rho_lo_g_mol_a2: f64,
    pub rho_ld_g_mol_a2: f64,
}

impl Physical {
    /// The published 1:1:15 numbers (docs/numerics.md, “Units”; the run configuration's defaults).
    pub fn published() -> Self {
        Self {
            diameter_um: 10.0,
            epsilon_um: 0.1,
            diffusivity_cm2_s: 1e-5,
            eta_lo_pa_s_m: 3.065e-8,
            eta_ld_pa_s_m: 3e-9,
            line_tension_pn: 1.4,
            line_tension_scale: 1.0,
            rho_lo_g_mol_a2: 13.69,
            rho_ld_g_mol_a2: 11.84,
        }
    }
}

/// 1 g/(mol·Å²) in kg/m² (1e-3 kg / 6.02214076e23 / 1e-20 m²).
pub const G_PER_MOL_A2: f64 = 1e-3 / 6.022_140_76e23 / 1e-20;

/// Scaled numbers a run used (recorded in `run.json`).
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Scaled {
    /// R in metres (the length unit).
    pub radius_m: f64,
    /// ε̂ = ε/R.
    pub eps: f64,
    /// D̂ = D/R² in 1/s.
    pub diffusivity: f64,
    /// ν_lo = η_lo/η_ld (ν_ld = 1).
    pub viscosity_lo: f64,
    pub viscosity_ld: f64,
    /// The line-tension scale k and the Korteweg coefficient Σ = k·σ_γ/R in N/m.
    pub line_tension_scale: f64,
    pub korteweg_n_m: f64,
    /// Σ' = Σ·(1 s)/η_ld in 1/s: the coefficient of −Σ'c∇_Γμ.
    pub korteweg: f64,
    /// ρ' = ρR²/(η_ld·1 s) per phase (~1e-8: inertia negligible).
    pub density_lo: f64,
    pub density_ld: f64,
}

impl Scaled {
    pub fn from_physical(p: &Physical) -> Self {
        let radius_m = 0.5 * p.diameter_um * 1e-6;
        let eps = p.epsilon_um * 1e-6 / radius_m;
        let diffusivity = p.diffusivity_cm2_s * 1e-4 / (radius_m * radius_m);
        let sigma = p.line_tension_pn * 1e-12;
        let korteweg_n_m = korteweg_n_m(p.line_tension_scale, sigma, radius_m);
        let eta_ld = p.eta_ld_pa_s_m;
        let density = |rho: f64| rho * G_PER_MOL_A2 * radius_m * radius_m / eta_ld;
        Self {
            radius_m,
            eps,
            diffusivity,
            viscosity_lo: p.eta_lo_pa_s_m / eta_ld,
            viscosity_ld: 1.0,
            line_tension_scale: p.line_tension_scale,
            korteweg_n_m,
            korteweg: korteweg_n_m / eta_ld,
            density_lo: density(p.rho_lo_g_mol_a2),
            density_ld: density(p.rho_ld_g_mol_a2),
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
        let s = Scaled::from_physical(&Physical::published());
        assert!((s.eps - 0.02).abs() < 1e-15);
        assert!((s.diffusivity - 40.0).abs() < 1e-12);
        assert!((s.area_from_um2(25.0) - 1.0).abs() < 1e-12);
        // ν_lo = 3.065e-8 / 3e-9; Σ = 1.4 pN / 5 µm = 2.8e-7 N/m; Σ' = Σ / η_ld.
        assert!((s.viscosity_lo - 10.216_666_666_666_667).abs() < 1e-12);
        assert!((s.korteweg_n_m - 2.8e-7).abs() < 1e-20);
        assert!((s.korteweg - 93.333_333_333_333_33).abs() < 1e-9);
        // ρ' = 13.69 g/(mol·Å²) · 1.66054e-7 kg/m² · (5 µm)² / 3e-9 kg/s · 1 s ≈ 1.9e-8.
        assert!(
            (s.density_lo / 1.894_35e-8 - 1.0).abs() < 1e-4,
            "{}",
            s.density_lo
        );
    }

    #[test]
    fn the_physical_convention_carries_the_interface_energy() {
        let k = raftsweep_contract::LineTension::Physical.scale(0.02);
        let p = Physical {
            line_tension_scale: k,
            ..Physical::published()
        };
        let s = Scaled::from_physical(&p);
        // 6√2/ε̂ = 424.26 times the paper value.
        let ratio = s.korteweg / Scaled::from_physical(&Physical::published()).korteweg;
        assert!((ratio - 6.0 * 2f64.sqrt() / 0.02).abs() < 1e-9);
    }
}
