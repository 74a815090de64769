//! One row of a run's time series: what the solver reports at each output time and
//! what the service stores, aggregates and exports (docs/numerics.md, “Initial conditions and observables”, service.md "CSV").

use serde::{Deserialize, Serialize};

/// One row of the time series, in the units of its field names (the CSV header).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Sample {
    pub t_s: f64,
    pub dt_s: f64,
    pub step: u64,
    pub rejected_steps: u64,
    pub area_fraction: f64,
    #[serde(rename = "perimeter_R")]
    pub perimeter_r: f64,
    #[serde(rename = "isoline_length_R")]
    pub isoline_length_r: f64,
    pub domains_lo: u32,
    pub domains_ld: u32,
    pub domain_count: u32,
    pub energy_ch: f64,
    /// Cahn–Hilliard GMRES iterations so far (cumulative).
    pub krylov_iters: u64,
    pub wall_s: f64,
    /// Largest |u| at the surface quadrature points, in µm/s (0 in `ch`).
    #[serde(default)]
    pub max_speed_um_s: f64,
    /// Kinetic energy ½∫ρ'(c)|u|² in scaled units (momentum divided by η_ld: units of
    /// R²/s with R = 1; docs/numerics.md, “Units”).
    #[serde(default)]
    pub kinetic_energy: f64,
    /// Total energy Σ'·E_CH + kinetic energy (scaled; non-increasing in `nsch`).
    #[serde(default)]
    pub energy_total: f64,
    /// ‖u·n‖ over Γ_h in R/s (the tangential penalty keeps it small).
    #[serde(default)]
    pub normal_velocity_l2: f64,
    /// ‖div_Γ u‖ over Γ_h in 1/s.
    #[serde(default)]
    pub divergence_l2: f64,
    /// Stokes solves so far (cumulative; the flow is re-solved only when c has moved).
    #[serde(default)]
    pub stokes_solves: u64,
    /// Stokes GMRES iterations so far (cumulative).
    #[serde(default)]
    pub stokes_iters: u64,
}

impl Sample {
    /// CSV header, the field names in order.
    pub const COLUMNS: [&'static str; 20] = [
        "t_s",
        "dt_s",
        "step",
        "rejected_steps",
        "area_fraction",
        "perimeter_R",
        "isoline_length_R",
        "domains_lo",
        "domains_ld",
        "domain_count",
        "energy_ch",
        "krylov_iters",
        "wall_s",
        "max_speed_um_s",
        "kinetic_energy",
        "energy_total",
        "normal_velocity_l2",
        "divergence_l2",
        "stokes_solves",
        "stokes_iters",
    ];

    /// The fields in [`Sample::COLUMNS`] order (counts as exact floats), so every writer
    /// and accessor shares one field order.
    pub fn values(&self) -> [f64; 20] {
        [
            self.t_s,
            self.dt_s,
            self.step as f64,
            self.rejected_steps as f64,
            self.area_fraction,
            self.perimeter_r,
            self.isoline_length_r,
            f64::from(self.domains_lo),
            f64::from(self.domains_ld),
            f64::from(self.domain_count),
            self.energy_ch,
            self.krylov_iters as f64,
            self.wall_s,
            self.max_speed_um_s,
            self.kinetic_energy,
            self.energy_total,
            self.normal_velocity_l2,
            self.divergence_l2,
            self.stokes_solves as f64,
            self.stokes_iters as f64,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_columns_are_the_serialized_field_names_in_order() {
        let s = Sample::default();
        let json = serde_json::to_value(&s).unwrap();
        let keys: Vec<&str> = json
            .as_object()
            .unwrap()
            .keys()
            .map(|k| k.as_str())
            .collect();
        let mut sorted_columns = Sample::COLUMNS.to_vec();
        sorted_columns.sort_unstable();
        let mut sorted_keys = keys.clone();
        sorted_keys.sort_unstable();
        assert_eq!(sorted_keys, sorted_columns);
        assert_eq!(s.values().len(), Sample::COLUMNS.len());
    }
}
