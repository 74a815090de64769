//! The run configuration (docs/numerics.md, “Units”): the data and its validation live in
//! `raftsweep-contract`, shared with the service; here is what the solver derives
//! from it.

use crate::timestep::{Controller, OutputSchedule};
use crate::units::{Physical, Scaled};
pub use raftsweep_contract::config::*;

/// What the solver derives from a [`RunConfig`]: the scaled numbers, the step
/// controller and the output grid. (A trait because the config type is the
/// contract crate's, which has no numerics to build these from.)
pub trait Derived {
    fn scaled(&self) -> Scaled;
    fn controller(&self) -> Controller;
    /// Output times (t = 0 and t_final always included).
    fn output_schedule(&self) -> OutputSchedule;
}

impl Derived for RunConfig {
    fn scaled(&self) -> Scaled {
        Scaled::from_physical(&Physical {
            diameter_um: self.diameter_um,
            epsilon_um: self.epsilon_um,
            diffusivity_cm2_s: self.diffusivity_cm2_s,
            eta_lo_pa_s_m: self.eta_lo_pa_s_m,
            eta_ld_pa_s_m: self.eta_ld_pa_s_m,
            line_tension_pn: self.line_tension_pn,
            line_tension_scale: self.line_tension_k(),
            rho_lo_g_mol_a2: self.rho_lo_g_mol_a2,
            rho_ld_g_mol_a2: self.rho_ld_g_mol_a2,
        })
    }

    fn controller(&self) -> Controller {
        Controller {
            tol: self.tol,
            dt_min: self.dt_min_s,
            dt_max: self.dt_max_s,
            ..Controller::default()
        }
    }

    fn output_schedule(&self) -> OutputSchedule {
        OutputSchedule {
            times: self.output_times(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_output_schedule_is_the_uniform_grid_ending_at_t_final() {
        let c = RunConfig {
            t_final_s: 7.3,
            output_every_s: 0.25,
            ..RunConfig::default()
        };
        let times = c.output_schedule().times;
        assert_eq!(times.len(), 31);
        assert_eq!(times[..2], [0.0, 0.25]);
        assert_eq!(times[29..], [7.25, 7.3]);
    }
}
