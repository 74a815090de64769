//! The exact coupled Navier–Stokes–Cahn–Hilliard solution (docs/verification.md):
//!
//! with Σ' = 0 (no line-tension force) a rigid rotation u = ω e_x × x solves the
//! quasi-static momentum equation for any viscosity ν(c) (E_s(u) = 0, p = const), and
//! it carries the rotating tanh profile of `advected_ch` with that case's source. Unlike
//! `advected_ch`, the velocity here is not prescribed: every step solves the P2–P1
//! Stokes system with ν(c) = 1 + 9·clip(c) from the new c (`model::flow`), with the
//! rotation entering only through the value of the rigid-rotation constraint
//! ∫u·(e_x × n) (the kernel of quasi-static Stokes must be fixed somehow; here it is
//! fixed to the exact solution's value). The errors of c must then match the
//! prescribed-velocity case (rate 2), and the computed velocity must converge to ω e_x × x
//! (rate 2). ‖div_Γ u_h‖ falls at rate 1 only: on the flat facets of Γ_h the discrete
//! divergence carries the O(h) geometric error of the velocity gradient.

use super::advected_ch::{RotatingTanh, error_l2};
use super::table::{ConvergenceTable, Row};
use crate::cut::tangential;
use crate::discretization::{Discretization, SurfaceP1};
use crate::levelset::Sphere;
use crate::model::ch::{ChModel, ChParams, Scheme};
use crate::model::flow::{Flow, FlowParams};
use nalgebra::Vector3;
use std::time::Instant;

/// Errors and checks of one coupled run.
#[derive(Clone, Copy, Debug)]
pub struct CoupledResult {
    pub h: f64,
    pub dofs: usize,
    /// ‖c_h − c‖_{L2(Γ_h)} at t_final.
    pub c_l2: f64,
    /// ‖P(u_h − ω e_x × x)‖_{L2(Γ_h)} at t_final.
    pub u_l2: f64,
    pub normal_l2: f64,
    pub divergence_l2: f64,
    pub stokes_iterations: u64,
    pub t_ms: f64,
}

/// BDF2 with `n_steps` fixed steps to `t_final` at `level`, the flow solved every step.
pub fn run(exact: &RotatingTanh, level: u32, t_final: f64, n_steps: usize) -> CoupledResult {
    let t0 = Instant::now();
    let fe = SurfaceP1::new(level, Sphere::unit());
    let disc = Discretization {
        flow_update_tol: 0.0,
        stokes_rtol: 1e-10,
        ..Discretization::default()
    };
    let ex = *exact;
    let mut model = ChModel::new(
        &fe,
        ChParams {
            eps: exact.eps,
            diffusivity: exact.diffusivity,
        },
        disc,
    )
    .with_source(move |x, t| ex.source(&x.normalize(), t));
    let params = FlowParams {
        viscosity_lo: 10.0,
        viscosity_ld: 1.0,
        korteweg: 0.0,
        density_lo: 0.0,
        density_ld: 0.0,
        inertia: false,
        rotation: [exact.omega, 0.0, 0.0],
    };
    let mut flow = Flow::new(&fe, params, &disc, exact.eps);
    let nodal = |f: &dyn Fn(&Vector3<f64>) -> f64| -> Vec<f64> {
        fe.mesh.vertices.iter().map(|x| f(&x.normalize())).collect()
    };
    let mut state = model.initial_state(nodal(&|y| exact.value(y, 0.0)));
    state.mu = nodal(&|y| exact.mu(y, 0.0));
    let tau = t_final / n_steps as f64;
    for _ in 0..n_steps {
        flow.solve(state.t, &state.c);
        model.set_velocity(flow.velocity_at_quadrature());
        model.fixed_step(&mut state, tau, Scheme::Bdf2 { r: 1.0 });
    }
    flow.solve(state.t, &state.c);
    let cut = &fe.cut;
    let u = flow.velocity_at_quadrature();
    let u_l2 = crate::linalg::deterministic_sum(u.len(), |q| {
        let n = cut.quad.normal[q];
        let e = u[q] - exact.velocity(&cut.quad.x[q].normalize());
        cut.quad.weight[q] * tangential(&n, &e).norm_squared()
    })
    .sqrt();
    CoupledResult {
        h: fe.h(),
        dofs: fe.n_dofs(),
        c_l2: error_l2(&fe, &state.c, |y| exact.value(y, t_final)),
        u_l2,
        normal_l2: flow.diagnostics.normal_l2,
        divergence_l2: flow.diagnostics.divergence_l2,
        stokes_iterations: flow.counters().iterations,
        t_ms: t0.elapsed().as_secs_f64() * 1e3,
    }
}

/// Space convergence of the coupled case (BDF2, steps small enough for the time error
/// to be negligible, as in `advected_ch::space_table`).
pub fn space_table(
    exact: &RotatingTanh,
    levels: std::ops::RangeInclusive<u32>,
    t_final: f64,
    n_steps: usize,
) -> ConvergenceTable {
    let mut table = ConvergenceTable::new(
        "nsch-rotating-tanh",
        "h",
        &[
            ("c L2", 1.8, 2.4),
            ("u L2", 1.8, 3.2),
            ("div u L2", 0.8, 2.5),
        ],
    );
    for level in levels {
        let r = run(exact, level, t_final, n_steps);
        table.rows.push(Row {
            level,
            h: r.h,
            dofs: r.dofs,
            errors: vec![
                ("c L2".into(), r.c_l2),
                ("u L2".into(), r.u_l2),
                ("u·n L2".into(), r.normal_l2),
                ("div u L2".into(), r.divergence_l2),
            ],
            iterations: r.stokes_iterations as usize,
            t_ms: r.t_ms,
        });
    }
    table
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_coupled_solver_reproduces_the_rotating_tanh_at_rate_two() {
        let ex = RotatingTanh::default();
        let t = space_table(&ex, 2..=4, 0.25, 16);
        println!("{}", t.to_markdown());
        assert!(t.failures().is_empty(), "{}", t.to_markdown());
        // The computed flow is the prescribed-velocity case's: the same c error within
        // 5 % (measured: 3 % smaller at level 4).
        let prescribed = super::super::advected_ch::run(&ex, 4, 0.25, 16, Scheme::Bdf2 { r: 1.0 });
        let coupled = t.rows.last().unwrap().errors[0].1;
        assert!(
            (coupled / prescribed.l2 - 1.0).abs() < 0.05,
            "coupled {coupled:.4e} vs prescribed {:.4e}",
            prescribed.l2
        );
    }
}
