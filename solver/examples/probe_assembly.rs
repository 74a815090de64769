use raftsweep_solver::discretization::{Discretization, SurfaceP1};
use raftsweep_solver::levelset::Sphere;
use raftsweep_solver::model::ch::{ChModel, ChParams, Scheme};
use std::time::Instant;
fn main() {
    let fe = SurfaceP1::new(5, Sphere::unit());
    println!("tets {} qp {}", fe.mesh.n_tets(), fe.cut.quad.x.len());
    let (c0, _) = raftsweep_solver::ic::random(&fe, 0.29, 1, 1e-3).unwrap();
    let mut m = ChModel::new(&fe, ChParams { eps: 0.02, diffusivity: 40.0 }, Discretization::default());
    let mut st = m.initial_state(c0.clone());
    st.previous = Some((c0, 1e-6));
    for _ in 0..3 {
        let t0 = Instant::now();
        for _ in 0..20 {
            m.assemble_step(Scheme::Bdf2 { r: 1.0 }, 1e-6, &st);
        }
        println!("assemble_step {:.3} ms", t0.elapsed().as_secs_f64() * 50.0);
    }
}
