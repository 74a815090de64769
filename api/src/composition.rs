//! Composition presets: the published Tables 1–2 (service.md, "Presets").
//!
//! A preset is a DOPC:DPPC molar ratio with a cholesterol percentage. Its densities are
//! tabulated at two temperatures and interpolated linearly in between; a temperature
//! outside the table is an error rather than an extrapolation. The l_o area fraction is
//! the one the published runs used (0.71 and 0.29); the phase diagram predicts 0.704 and
//! 0.294, and the microscopy measured 0.708 ± 0.017 and 0.287 ± 0.008. Viscosities are in
//! Pa·s·m, line tensions in pN.

use serde::{Deserialize, Serialize};

/// A closed parameter range `[lo, hi]` as published.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Range {
    pub lo: f64,
    pub hi: f64,
}

impl Range {
    pub fn midpoint(&self) -> f64 {
        0.5 * (self.lo + self.hi)
    }
}

/// One tabulated temperature of a preset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DensityRow {
    pub temperature_c: f64,
    pub rho_lo_g_mol_a2: f64,
    pub rho_ld_g_mol_a2: f64,
}

/// A published composition.
#[derive(Clone, Debug, PartialEq)]
pub struct Preset {
    /// `1:2:25` or `1:1:15` (DOPC:DPPC with Chol %).
    pub name: &'static str,
    /// l_o area fraction used by the published runs.
    pub area_fraction: f64,
    /// l_o area fraction the phase diagram predicts (Table 1).
    pub area_fraction_phase_diagram: f64,
    /// l_o area fraction measured on the vesicles: mean and standard deviation.
    pub area_fraction_measured: (f64, f64),
    /// Densities by temperature, increasing in temperature.
    pub densities: &'static [DensityRow],
    /// The temperature a sweep without one gets: the one the published area fraction
    /// is for.
    pub default_temperature_c: f64,
    pub eta_lo_pa_s_m: Range,
    pub eta_ld_pa_s_m: Range,
    pub line_tension_pn: Range,
}

/// The two published compositions.
pub const PRESETS: [Preset; 2] = [
    Preset {
        name: "1:2:25",
        area_fraction: 0.71,
        area_fraction_phase_diagram: 0.704,
        area_fraction_measured: (0.708, 0.017),
        default_temperature_c: 15.0,
        densities: &[
            DensityRow {
                temperature_c: 15.0,
                rho_lo_g_mol_a2: 14.67,
                rho_ld_g_mol_a2: 11.75,
            },
            DensityRow {
                temperature_c: 17.5,
                rho_lo_g_mol_a2: 14.35,
                rho_ld_g_mol_a2: 11.72,
            },
        ],
        eta_lo_pa_s_m: Range { lo: 5e-8, hi: 8e-8 },
        eta_ld_pa_s_m: Range {
            lo: 0.2e-8,
            hi: 0.4e-8,
        },
        line_tension_pn: Range { lo: 1.2, hi: 1.8 },
    },
    Preset {
        name: "1:1:15",
        area_fraction: 0.29,
        area_fraction_phase_diagram: 0.294,
        area_fraction_measured: (0.287, 0.008),
        // The published a = 0.29 is for 25 °C; the experiments ran at 23.8–25.7 °C.
        default_temperature_c: 25.0,
        densities: &[
            DensityRow {
                temperature_c: 22.5,
                rho_lo_g_mol_a2: 14.01,
                rho_ld_g_mol_a2: 11.72,
            },
            DensityRow {
                temperature_c: 25.0,
                rho_lo_g_mol_a2: 13.69,
                rho_ld_g_mol_a2: 11.84,
            },
        ],
        eta_lo_pa_s_m: Range {
            lo: 0.43e-8,
            hi: 5.7e-8,
        },
        eta_ld_pa_s_m: Range {
            lo: 0.2e-8,
            hi: 0.4e-8,
        },
        line_tension_pn: Range { lo: 1.2, hi: 1.6 },
    },
];

/// The preset called `name`.
pub fn preset(name: &str) -> Option<&'static Preset> {
    PRESETS.iter().find(|p| p.name == name)
}

impl Preset {
    /// (ρ_lo, ρ_ld) at `t_c`, linear between table rows; `Err` names the table's range.
    pub fn densities_at(&self, t_c: f64) -> Result<(f64, f64), String> {
        let rows = self.densities;
        let (first, last) = (rows[0], rows[rows.len() - 1]);
        if !(t_c >= first.temperature_c && t_c <= last.temperature_c) {
            return Err(format!(
                "{} is tabulated for {}–{} °C only, got {t_c}",
                self.name, first.temperature_c, last.temperature_c
            ));
        }
        for w in rows.windows(2) {
            let (a, b) = (w[0], w[1]);
            if t_c <= b.temperature_c {
                let s = (t_c - a.temperature_c) / (b.temperature_c - a.temperature_c);
                let lerp = |x: f64, y: f64| x + s * (y - x);
                return Ok((
                    lerp(a.rho_lo_g_mol_a2, b.rho_lo_g_mol_a2),
                    lerp(a.rho_ld_g_mol_a2, b.rho_ld_g_mol_a2),
                ));
            }
        }
        Ok((first.rho_lo_g_mol_a2, first.rho_ld_g_mol_a2))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tabulated_temperatures_return_the_table_values() {
        let p = preset("1:1:15").unwrap();
        assert_eq!(p.densities_at(25.0).unwrap(), (13.69, 11.84));
        assert_eq!(p.densities_at(22.5).unwrap(), (14.01, 11.72));
    }

    #[test]
    fn densities_are_linear_between_rows() {
        let p = preset("1:2:25").unwrap();
        let (lo, ld) = p.densities_at(16.25).unwrap();
        assert!((lo - 0.5 * (14.67 + 14.35)).abs() < 1e-12);
        assert!((ld - 0.5 * (11.75 + 11.72)).abs() < 1e-12);
    }

    #[test]
    fn a_temperature_outside_the_table_is_refused_with_the_range() {
        let e = preset("1:2:25").unwrap().densities_at(30.0).unwrap_err();
        assert!(e.contains("15–17.5"), "{e}");
    }
}
