//! Quasi-static surface Stokes, P2–P1 TraceFEM (docs/numerics.md, “Quadrature and stabilization”):
//!
//!   −P div_Γ(2ν E_s(u)) + α u + ∇_Γ p = f,   div_Γ u = g   on Γ,
//!
//! discretized with u_h ∈ (P2)³ on the active tets (no tangency built in), p_h ∈ P1:
//!
//!   a(u, v) = (2ν E_h(u), E_h(v)) + α(u, v) + τ(u·n, v·n) + ρ_u Σ_i s(u_i, v_i),
//!   b(v, q) = (v, ∇_{Γ_h} q),
//!   a(u, v) + b(v, p) = (f, v),   b(u, q) − ρ_p s(p, q) = −(g, q),
//!
//! E_h(u) = P_h sym(∇u) P_h with the discrete facet normal (forms then depend on traces
//! only; see `assembly::p2::stiffness`), the tangential penalty with the exact normal
//! (the exact solution has u·n_h = O(h), so penalizing that would be inconsistent),
//! τ = c_τ h⁻², ρ_u = h⁻¹, ρ_p = h (s = normal-gradient band form). The element kernels
//! are in `assembly::stokes`; this module owns the system: pattern, constraints,
//! assembly, factorization and solves. See docs/numerics.md, section “Flow step”.
//!
//! Null modes (docs/numerics.md, “Quadrature and stabilization”): with α = 0 the constant pressure and the three rigid
//! rotations e_i × x (Killing fields, E_s = 0, tangential) are in the kernel. They are
//! fixed by four Lagrange multipliers: ∫_{Γ_h} u·(e_i × n) = 0 and ∫_{Γ_h} p = 0. The
//! multiplier rows are dense; ordered after the METIS-ordered FE unknowns they add four
//! dense rows to the LDLᵀ factor and keep the matrix symmetric quasi-definite. The
//! rotation constraints may prescribe a rigid rotation ω × x instead of none
//! ([`StokesSystem::set_rotation`]; the exact coupled verification case uses it).
//!
//! Two solution paths (docs/numerics.md, “Preconditioning and solves”): [`StokesSystem::solve`] factorizes and applies
//! three steps of iterative refinement (verification); [`StokesSystem::solve_iterative`]
//! runs GMRES from the previous solution, preconditioned by the latest factorization,
//! which is renewed by the rent-or-buy rule of `linalg::renewal` — the per-time-step
//! path, where ν(c) and the force change slowly. Its assembly
//! ([`StokesSystem::assemble_nodal`]) keeps the data-independent forms and the viscous
//! moments of every tet, so that a new ν(c) costs a weighted sum of four element
//! matrices instead of a quadrature. See docs/numerics.md, section “Stokes factor
//! renewal”.

use crate::assembly::Assembler;
use crate::assembly::stokes::{StokesForms, VISCOUS_DATA, constraint_rows, viscous_from_data};
use crate::cut::CutMesh;
use crate::cut::tangential_projector;
use crate::linalg::{
    BlockPattern, FactorRenewal, Gmres, Pattern, Precision, SolveScratch, SolveStats, SparseMatrix,
    SymmetricFactor, factorization_price,
};
use crate::mesh::BandMesh;
use crate::space::{DofMap, TaylorHood};
use faer::Par;
use nalgebra::Vector3;
use rayon::prelude::*;
use std::sync::Arc;
use std::time::Instant;

/// A raw pointer that may cross threads; writes through it are made race-free by the
/// colouring of the tets.
#[derive(Clone, Copy)]
struct SharedMut(*mut f64);
unsafe impl Send for SharedMut {}
unsafe impl Sync for SharedMut {}

/// Constants of the Stokes discretization.
#[derive(Clone, Copy, Debug)]
pub struct StokesConstants {
    /// τ = c_τ h⁻². 100: the errors of the
    /// verification case no longer depend on c_τ from there on, while ‖u·n‖ keeps
    /// falling like 1/c_τ. Rejected: smaller c_τ, where the pressure error grows. See
    /// docs/numerics.md, section “Quadrature and stabilization”.
    pub c_tau: f64,
    /// Zeroth-order coefficient α (0 for the model; the verification case may use 1).
    pub alpha: f64,
    /// Storage precision of the factorization's solves (single for a preconditioner:
    /// half the memory traffic; double for the direct verification solve).
    pub precision: Precision,
}

impl Default for StokesConstants {
    fn default() -> Self {
        Self {
            c_tau: 100.0,
            alpha: 0.0,
            precision: Precision::Double,
        }
    }
}

/// The data-independent element forms and the viscous moments, computed at the first
/// [`StokesSystem::assemble_nodal`].
struct FormCache {
    /// Extended-matrix values of penalty, α-mass, divergence coupling, the band
    /// stabilizations and the multiplier rows.
    data_independent: Vec<f64>,
    /// Per tet, node pair (a, b) and component m, the extended-matrix position of the
    /// entry (3a, 3b + m), at 30a + 3b + m; (3a + k, 3b + m) is k further.
    scatter: Vec<u32>,
    /// Per tet, the compact viscous data (`assembly::stokes::viscous_data`).
    viscous: Vec<f64>,
}

/// Where [`StokesSystem::assemble_nodal_into`] writes the extended matrix: entry k of
/// the Stokes pattern to `values[map[k]]`, times `sign` (the coupled system, which holds
/// −S, so that the Stokes values need no matrix of their own). `scatter` is the viscous
/// assembly's map composed with `map` (the layout of [`StokesSystem::tet_scatter`]), so
/// that each write is one lookup, not two. `fixed` keeps, in the target's order and
/// length, what does not depend on the data (the data-independent forms, the multiplier
/// rows and the pressure shifts, times `sign`; zero at the target's other entries): made
/// from `map` at the first assembly, then copied whole at each one, so that `map` and
/// the Stokes-ordered copy of those values can be freed. Rejected: keeping both and
/// scattering the copy through `map` at each assembly (56 MB more at level 5).
pub struct StokesTarget<'t> {
    values: &'t mut [f64],
    map: &'t [u32],
    scatter: &'t [u32],
    sign: f64,
    fixed: &'t mut Vec<f64>,
}

impl<'t> StokesTarget<'t> {
    /// # Safety
    /// `map` is injective into `values` (or empty once `fixed` is made), `fixed` is
    /// empty or as long as `values`, and every `scatter[i] + r` (r = 0, 1, 2) is
    /// `map[tet_scatter()[i] + r]`: the assembly writes through `scatter` without
    /// bounds checks (the maps are made once and checked there, not at every assembly).
    pub unsafe fn new(
        values: &'t mut [f64],
        map: &'t [u32],
        scatter: &'t [u32],
        sign: f64,
        fixed: &'t mut Vec<f64>,
    ) -> Self {
        Self {
            values,
            map,
            scatter,
            sign,
            fixed,
        }
    }
}

/// The assembled Stokes system with its null-mode multipliers and factorization.
pub struct StokesSystem<'a> {
    mesh: &'a BandMesh,
    cut: &'a CutMesh,
    pub space: TaylorHood,
    asm: Assembler<34>,
    pub constants: StokesConstants,
    /// Element-pattern matrix (FE unknowns only), made by the first [`Self::assemble`].
    element: Option<SparseMatrix>,
    /// Extended matrix: FE unknowns, then 3 rotation and 1 pressure-mean multiplier.
    matrix: SparseMatrix,
    /// Position in `matrix` of every entry of `element`.
    element_to_matrix: Vec<u32>,
    /// Constraint rows: ∫ φ_j e_k · (e_i × n) over Γ_h (velocity) and ∫ ψ_j (pressure).
    constraints: [Vec<f64>; 4],
    rhs: Vec<f64>,
    /// Prescribed ∫_{Γ_h} u·(e_i × n) (0: no rigid rotation).
    rotation_target: [f64; 3],
    /// The factorization and its solve workspace, made at the first factorization (the
    /// time loop's coupled steps factor `model::coupled`'s system instead).
    factor: Option<(SymmetricFactor, SolveScratch)>,
    factor_ready: bool,
    /// Renew the factorization before the next solve (see [`Self::solve_iterative`]).
    factor_stale: bool,
    /// The rent-or-buy account of the current factorization.
    renewal: FactorRenewal,
    cache: Option<FormCache>,
    /// The size of the largest data-independent entry and the pressure diagonal's
    /// positions, for the shift of [`Self::shift_pressure_and_set_targets`].
    shift_scale: Option<f64>,
    pressure_diagonal: Vec<u32>,
    /// The latest solution (FE unknowns and multipliers): the next GMRES guess.
    x: Vec<f64>,
    /// The solution before `x` and the extrapolated initial guess from both.
    x_prev: Vec<f64>,
    guess: Vec<f64>,
    /// b − A x for the previous solution and for the extrapolated guess.
    residual_keep: Vec<f64>,
    residual_guess: Vec<f64>,
    gmres: Option<Gmres>,
    pub counters: StokesCounters,
    /// Factorization + solve time of the direct path ([`Self::solve`]), ms.
    pub factor_ms: f64,
}

/// Work done by a Stokes system so far.
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct StokesCounters {
    pub assemblies: u64,
    pub solves: u64,
    pub iterations: u64,
    pub factorizations: u64,
    /// Wall time of all assemblies, including `assemble_setup_s`.
    pub assemble_s: f64,
    /// One-time part of it: the cached forms and moments of [`StokesSystem::assemble_nodal`].
    pub assemble_setup_s: f64,
    pub factor_s: f64,
    pub solve_s: f64,
}

/// The state of [`StokesSystem`]'s iterative path between solves (`checkpoint`).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct StokesCheckpoint {
    x: Vec<f64>,
    x_prev: Vec<f64>,
    factor_ready: bool,
    factor_stale: bool,
    renewal: FactorRenewal,
    counters: StokesCounters,
}

/// A solution: velocity (3 components per P2 DOF, interleaved) and pressure.
pub struct StokesSolution {
    pub velocity: Vec<f64>,
    pub pressure: Vec<f64>,
    /// ∫_{Γ_h} u·(e_i × n), i = 1..3 (zero up to round-off when the constraint holds).
    pub rotation_moments: [f64; 3],
    /// ‖A x − b‖/‖b‖ after refinement.
    pub relative_residual: f64,
}

impl<'a> StokesSystem<'a> {
    /// Builds the space, patterns, constraint rows and the symbolic factorization.
    pub fn new(mesh: &'a BandMesh, cut: &'a CutMesh, constants: StokesConstants) -> Self {
        let space = TaylorHood::new(mesh);
        let asm: Assembler<34> = Assembler::new(mesh, &space);
        let n_vel = space.n_velocity();
        let n_fe = space.n_dofs();
        let constraints = constraint_rows(&space, cut);

        // Extended pattern: the element pattern bordered by the multipliers, three
        // coupling to the velocity unknowns and one to the pressure unknowns.
        let ep = &asm.pattern;
        let n = n_fe + 4;
        let borders = [0..n_vel, 0..n_vel, 0..n_vel, n_vel..n_fe];
        let BlockPattern {
            pattern,
            block_entry: element_to_matrix,
            ..
        } = BlockPattern::new(ep, 1, &borders);
        let pattern = Arc::new(pattern);
        let matrix = SparseMatrix::zeros(pattern.clone());
        Self {
            mesh,
            cut,
            space,
            asm,
            constants,
            element: None,
            matrix,
            element_to_matrix,
            constraints,
            rhs: vec![0.0; n],
            rotation_target: [0.0; 3],
            factor: None,
            factor_ready: false,
            factor_stale: false,
            renewal: FactorRenewal::new(0.0),
            cache: None,
            shift_scale: None,
            pressure_diagonal: Vec::new(),
            x: vec![0.0; n],
            x_prev: vec![0.0; n],
            guess: vec![0.0; n],
            residual_keep: vec![0.0; n],
            residual_guess: vec![0.0; n],
            gmres: None,
            counters: StokesCounters::default(),
            factor_ms: 0.0,
        }
    }

    /// Prescribes the rigid rotation ω × x through the constraint values
    /// ∫_{Γ_h} (ω × x)·(e_i × n) (quadrature of the exact field). Takes effect at the
    /// next `assemble`.
    pub fn set_rotation(&mut self, omega: Vector3<f64>) {
        let cut = self.cut;
        self.rotation_target = std::array::from_fn(|m| {
            let e = Vector3::ith(m, 1.0);
            (0..cut.quad.x.len())
                .map(|q| {
                    let x = cut.quad.x[q].normalize();
                    cut.quad.weight[q] * omega.cross(&x).dot(&e.cross(&cut.quad.normal[q]))
                })
                .sum()
        });
    }

    /// Frees the maps of the element-by-element assembly (the assembler's element pattern
    /// and scatter, the element-to-extended positions), which the time loop no longer needs once the
    /// cached forms and the coupled system's maps are made (docs/numerics.md, “Flow
    /// step”). [`Self::assemble`] makes them again and keeps them; the first
    /// [`Self::assemble_nodal`] makes them for its cache and frees them again.
    pub fn release_element_maps(&mut self) {
        self.asm.release_scatter();
        self.element_to_matrix = Vec::new();
        self.element = None;
    }

    fn ensure_element_maps(&mut self) {
        if self.element_to_matrix.is_empty() || self.matrix.values.is_empty() {
            self.asm.rebuild_scatter(&self.space);
            let (n_vel, n_fe) = (self.space.n_velocity(), self.space.n_dofs());
            let borders = [0..n_vel, 0..n_vel, 0..n_vel, n_vel..n_fe];
            let block = BlockPattern::new(&self.asm.pattern, 1, &borders);
            self.element_to_matrix = block.block_entry;
            if self.matrix.values.is_empty() {
                self.matrix = SparseMatrix::zeros(Arc::new(block.pattern));
            }
        }
    }

    /// Frees the extended matrix (values and pattern) for a caller that assembles into
    /// a matrix of its own ([`Self::assemble_nodal_into`]); the next assembly into this
    /// system makes it again, with the same pattern.
    pub fn release_matrix(&mut self) {
        if !self.matrix.values.is_empty() {
            let n = self.matrix.n();
            self.matrix = SparseMatrix::zeros(Arc::new(Pattern::empty(n)));
        }
    }

    /// Panics when the matrix was released and not assembled again.
    fn assert_assembled(&self) {
        assert!(
            !self.matrix.values.is_empty(),
            "Stokes solve after its matrix was released"
        );
    }

    pub fn n_velocity(&self) -> usize {
        self.space.n_velocity()
    }

    pub fn n_pressure(&self) -> usize {
        self.space.n_pressure()
    }

    pub(crate) fn forms(&self) -> StokesForms<'a> {
        let h = self.mesh.h;
        StokesForms {
            mesh: self.mesh,
            cut: self.cut,
            tau: self.constants.c_tau / (h * h),
            rho_u: 1.0 / h,
            rho_p: h,
            alpha: self.constants.alpha,
        }
    }

    /// Assembles matrix and right-hand side with viscosity ν, zeroth-order coefficient
    /// m (added to `constants.alpha`; ρ'/Δt with inertia), force f and divergence g
    /// given at the surface quadrature points (by index).
    pub fn assemble(
        &mut self,
        viscosity: impl Fn(usize) -> f64 + Sync,
        mass: impl Fn(usize) -> f64 + Sync,
        force: impl Fn(usize) -> Vector3<f64> + Sync,
        divergence: impl Fn(usize) -> f64 + Sync,
    ) {
        let t0 = Instant::now();
        self.ensure_element_maps();
        let forms = self.forms();
        let n_fe = self.space.n_dofs();
        let element = self.element.get_or_insert_with(|| self.asm.new_matrix());
        self.asm
            .assemble_matrix_and_vector(element, &mut self.rhs[..n_fe], |t, l, rhs| {
                *l = [[0.0; 34]; 34];
                *rhs = [0.0; 34];
                forms.data_independent(t, l);
                forms.viscous(t, &viscosity, &mass, l);
                forms.load(t, &force, &divergence, rhs);
            });
        let m = &mut self.matrix.values;
        for (k, &e) in self.element_to_matrix.iter().enumerate() {
            m[e as usize] = element.values[k];
        }
        self.fill_constraints_and_targets();
        self.counters.assemblies += 1;
        self.counters.assemble_s += t0.elapsed().as_secs_f64();
    }

    /// As [`Self::assemble`] without a mass coefficient, for a viscosity that is linear
    /// on most tets: where `nodal_viscosity(t)` gives the values ν_i at the tet's four
    /// vertices with ν(x) = Σ_i λ_i(x) ν_i at its quadrature points, the viscous element
    /// matrix is Σ_i ν_i W_i with the moments W_i = Σ_q w_q λ_i(x_q) 2(E_h φ, E_h φ)(x_q),
    /// computed once; elsewhere (`None`, e.g. where a clamp bends ν(c)) it is integrated
    /// point by point with `viscosity`. The data-independent forms and the multiplier
    /// rows are kept assembled, and the tets scatter straight into the extended matrix.
    /// Same matrix as [`Self::assemble`] up to round-off; the cache holds 4 × 465
    /// doubles per tet, a copy of the matrix values and a scatter map (its size per
    /// level: docs/numerics.md, section “Flow step”).
    pub fn assemble_nodal(
        &mut self,
        nodal_viscosity: impl Fn(usize) -> Option<[f64; 4]> + Sync,
        viscosity: impl Fn(usize) -> f64 + Sync,
        force: impl Fn(usize) -> Vector3<f64> + Sync,
        divergence: impl Fn(usize) -> f64 + Sync,
    ) {
        self.assemble_nodal_into(None, nodal_viscosity, viscosity, Some((force, divergence)));
    }

    /// As [`Self::assemble_nodal`], into this system's matrix (`target` `None`) or into
    /// `target` (the right-hand side stays here; the same values bit for bit, negation
    /// being exact), after which this system's matrix and element maps are freed: the
    /// target holds the Stokes values from then on, and an assembly into this system
    /// makes them again. Without a load (`None`) the right-hand side of the FE rows is
    /// zero (the coupled step, whose force is the implicit coupling).
    pub fn assemble_nodal_into<F, G>(
        &mut self,
        target: Option<StokesTarget<'_>>,
        nodal_viscosity: impl Fn(usize) -> Option<[f64; 4]> + Sync,
        viscosity: impl Fn(usize) -> f64 + Sync,
        load: Option<(F, G)>,
    ) where
        F: Fn(usize) -> Vector3<f64> + Sync,
        G: Fn(usize) -> f64 + Sync,
    {
        let with_load = load.is_some();
        let (force, divergence) = match load {
            Some((f, g)) => (Some(f), Some(g)),
            None => (None, None),
        };
        let force = |q: usize| force.as_ref().map_or_else(Vector3::zeros, |f| f(q));
        let divergence = |q: usize| divergence.as_ref().map_or(0.0, |g| g(q));
        let t0 = Instant::now();
        // The cache build needs the element maps and the extended pattern, an assembly
        // into this system its matrix (and the cache's own scatter), a target without
        // its fixed part the data-independent values; maps released before are released
        // again after it.
        let maps_released = self.element_to_matrix.is_empty();
        let own_scatter_missing = self.cache.as_ref().is_some_and(|c| c.scatter.is_empty());
        let needs_values = target.as_ref().is_none_or(|t| t.fixed.is_empty());
        let values_missing = self
            .cache
            .as_ref()
            .is_some_and(|c| c.data_independent.is_empty());
        if self.cache.is_none()
            || (needs_values && values_missing)
            || (target.is_none() && (self.matrix.values.is_empty() || own_scatter_missing))
        {
            self.ensure_element_maps();
        }
        let forms = self.forms();
        if needs_values && values_missing {
            let values = self.data_independent_values();
            self.cache
                .as_mut()
                .expect("values missing from a cache")
                .data_independent = values;
        }
        if self.cache.is_none() {
            let extended = self.data_independent_values();
            let scatter = if target.is_none() {
                self.tet_scatter()
            } else {
                Vec::new()
            };
            let mut viscous = vec![0.0; self.mesh.n_tets() * VISCOUS_DATA];
            viscous
                .par_chunks_mut(VISCOUS_DATA)
                .enumerate()
                .for_each(|(t, w)| forms.viscous_data(t, w));
            self.cache = Some(FormCache {
                data_independent: extended,
                scatter,
                viscous,
            });
            self.counters.assemble_setup_s = t0.elapsed().as_secs_f64();
        }
        if target.is_none() && own_scatter_missing {
            let scatter = self.tet_scatter();
            self.cache.as_mut().expect("cache built above").scatter = scatter;
        }
        let mut target = target;
        if let Some(t) = target.as_mut().filter(|t| t.fixed.is_empty()) {
            // The shifts first (their first call finds the pressure diagonal in this
            // system's pattern), then this system's matrix and maps are freed before
            // the fixed part is made, so that the two are never held at once.
            let mut shifts = Vec::new();
            self.pressure_shifts(|k, d| shifts.push((k, d)));
            self.release_element_maps();
            self.release_matrix();
            let cache = self.cache.as_mut().expect("cache built above");
            let data_independent = std::mem::take(&mut cache.data_independent);
            assert_eq!(
                t.map.len(),
                data_independent.len(),
                "a target without its fixed part needs the map of every Stokes entry"
            );
            let mut fixed = vec![0.0; t.values.len()];
            for (&k, &f) in t.map.iter().zip(&data_independent) {
                fixed[k as usize] = t.sign * f;
            }
            for (k, d) in shifts {
                fixed[t.map[k] as usize] -= t.sign * d;
            }
            // The target keeps them now; an assembly into this system makes them again.
            *t.fixed = fixed;
        }
        let cache = self.cache.as_ref().expect("cache built above");
        let (values, into_target, sign, scatter) = match target {
            None => {
                (self.matrix.values.par_iter_mut())
                    .zip(&cache.data_independent)
                    .for_each(|(v, f)| *v = *f);
                (
                    SharedMut(self.matrix.values.as_mut_ptr()),
                    false,
                    1.0,
                    &cache.scatter[..],
                )
            }
            Some(StokesTarget {
                values,
                scatter,
                sign,
                fixed,
                ..
            }) => {
                assert_eq!(scatter.len(), 300 * self.mesh.n_tets());
                assert_eq!(
                    fixed.len(),
                    values.len(),
                    "the fixed part is the target's size"
                );
                // The target's other entries (those of other blocks) are overwritten
                // with zeros here; its owner fills them after the Stokes assembly.
                (values.par_chunks_mut(1 << 16))
                    .zip(fixed.par_chunks(1 << 16))
                    .for_each(|(v, f)| v.copy_from_slice(f));
                (SharedMut(values.as_mut_ptr()), true, sign, scatter)
            }
        };
        let n_fe = self.space.n_dofs();
        self.rhs[..n_fe].iter_mut().for_each(|v| *v = 0.0);
        let zero = |_: usize| 0.0;
        let rhs = SharedMut(self.rhs.as_mut_ptr());
        let asm = &self.asm;
        asm.for_each_tet_coloured(|t| {
            let map = &scatter[300 * t..300 * (t + 1)];
            let at = |r: usize, s: usize| (map[30 * (r / 3) + s] + (r % 3) as u32) as usize;
            let (values, rhs) = (values, rhs);
            // Only the velocity block depends on the data. SAFETY (both branches): within
            // one colour no two tets share a DOF, so no two write the same entry; `map`
            // indexes inside the extended matrix.
            match nodal_viscosity(t) {
                Some(nu) => {
                    let data = &cache.viscous[t * VISCOUS_DATA..(t + 1) * VISCOUS_DATA];
                    let ph = tangential_projector(&forms.cut.normal_h[t]);
                    viscous_from_data(data, &nu, &ph, |r, s, v| {
                        unsafe { *values.0.add(at(r, s)) += sign * v };
                        if s != r {
                            unsafe { *values.0.add(at(s, r)) += sign * v };
                        }
                    });
                }
                None => {
                    let mut l = [[0.0; 34]; 34];
                    forms.viscous(t, &viscosity, &zero, &mut l);
                    for (r, row) in l.iter().enumerate().take(30) {
                        for (s, &v) in row.iter().enumerate().take(30) {
                            unsafe { *values.0.add(at(r, s)) += sign * v };
                        }
                    }
                }
            }
            if with_load {
                let mut b = [0.0; 34];
                forms.load(t, &force, &divergence, &mut b);
                let d = asm.tet_dofs(t);
                for (i, &v) in b.iter().enumerate() {
                    // SAFETY: as above, the tets of one colour share no DOF.
                    unsafe { *rhs.0.add(d[i] as usize) += v };
                }
            }
        });
        if into_target {
            // The pressure shifts are in the target's fixed part.
            self.set_targets();
            self.release_element_maps();
            self.release_matrix();
        } else {
            self.shift_pressure_and_set_targets();
            if maps_released {
                self.release_element_maps();
            }
        }
        self.counters.assemblies += 1;
        self.counters.assemble_s += t0.elapsed().as_secs_f64();
    }

    /// The extended-matrix values of the data-independent forms and the multiplier rows
    /// (needs the element maps).
    fn data_independent_values(&mut self) -> Vec<f64> {
        let forms = self.forms();
        let mut element = self.asm.new_matrix();
        self.asm.assemble_matrix(&mut element, |t, l| {
            *l = [[0.0; 34]; 34];
            forms.data_independent(t, l);
        });
        let mut extended = vec![0.0; self.matrix.values.len()];
        for (k, &e) in self.element_to_matrix.iter().enumerate() {
            extended[e as usize] = element.values[k];
        }
        drop(element);
        self.fill_constraints(&mut extended);
        extended
    }

    /// The multiplier rows and columns of the extended matrix: the constraint values
    /// in the FE columns and rows, zero on the multipliers' diagonal.
    fn fill_constraints(&self, values: &mut [f64]) {
        let n_fe = self.space.n_dofs();
        let n_vel = self.n_velocity();
        let p = &*self.matrix.pattern;
        for j in 0..n_fe {
            let end = p.col_ptr[j + 1] as usize;
            if j < n_vel {
                for c in 0..3 {
                    values[end - 3 + c] = self.constraints[c][j];
                }
            } else {
                values[end - 1] = self.constraints[3][j];
            }
        }
        for c in 0..4 {
            let col = n_fe + c;
            let (s, e) = (p.col_ptr[col] as usize, p.col_ptr[col + 1] as usize);
            let range = if c < 3 { 0..n_vel } else { n_vel..n_fe };
            for (pos, i) in (s..e - 1).zip(range) {
                values[pos] = self.constraints[c][i];
            }
            values[e - 1] = 0.0;
        }
    }

    fn fill_constraints_and_targets(&mut self) {
        let mut values = std::mem::take(&mut self.matrix.values);
        self.fill_constraints(&mut values);
        self.matrix.values = values;
        self.shift_pressure_and_set_targets();
    }

    /// The pressure Schur complement is singular along constants until the mean
    /// multiplier (eliminated last) enters; a shift of 1e-10 relative on the pressure
    /// diagonal keeps every pivot of the elimination away from zero. Then the
    /// multiplier rows of the right-hand side (the FE rows hold the element load).
    fn shift_pressure_and_set_targets(&mut self) {
        let mut values = std::mem::take(&mut self.matrix.values);
        self.pressure_shifts(|k, d| values[k] -= d);
        self.matrix.values = values;
        self.set_targets();
    }

    /// `shift(k, d)` for each position k of the pressure diagonal and the shift d to
    /// subtract there.
    fn pressure_shifts(&mut self, mut shift: impl FnMut(usize, f64)) {
        let n_fe = self.space.n_dofs();
        let n_vel = self.n_velocity();
        let scale = match self.shift_scale {
            Some(s) => s,
            None => {
                let forms = self.forms();
                let mut element = self.asm.new_matrix();
                self.asm.assemble_matrix(&mut element, |t, l| {
                    *l = [[0.0; 34]; 34];
                    forms.data_independent(t, l);
                });
                let s = element.values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let p = &*self.matrix.pattern;
                self.pressure_diagonal = (n_vel..n_fe)
                    .map(|i| p.find(i, i).expect("pressure diagonal") as u32)
                    .collect();
                self.shift_scale = Some(s);
                s
            }
        };
        let area: f64 = self.constraints[3].iter().sum();
        for (i, &k) in (n_vel..n_fe).zip(&self.pressure_diagonal) {
            shift(k as usize, 1e-10 * scale * self.constraints[3][i] / area);
        }
    }

    /// The multiplier rows of the right-hand side (the FE rows hold the element load).
    fn set_targets(&mut self) {
        let n_fe = self.space.n_dofs();
        self.rhs[n_fe..n_fe + 3].copy_from_slice(&self.rotation_target);
        self.rhs[n_fe + 3] = 0.0;
    }

    /// The fill-reducing ordering of the extended system: nested dissection of the FE
    /// unknowns, the four multipliers last.
    pub(crate) fn ordering(&self) -> Vec<u32> {
        assert!(
            self.asm.has_maps(),
            "ordering after the element maps were released"
        );
        let n_fe = self.space.n_dofs();
        let mut perm = crate::ordering::nested_dissection(&self.asm.pattern);
        perm.extend((n_fe..n_fe + 4).map(|i| i as u32));
        perm
    }

    /// The symbolic analysis and workspace of the factorization, made once.
    fn factor_slot(&mut self) -> &mut (SymmetricFactor, SolveScratch) {
        if self.factor.is_none() {
            let released = !self.asm.has_maps();
            self.ensure_element_maps();
            let perm = self.ordering();
            if released {
                self.release_element_maps();
            }
            let factor = SymmetricFactor::with_precision(
                self.matrix.pattern.symbolic(),
                Some(&perm),
                Par::Seq,
                self.constants.precision,
            )
            .expect("symbolic analysis of the Stokes system");
            let scratch = factor.new_scratch();
            let price = factorization_price(&factor, self.matrix.values.len());
            self.renewal = FactorRenewal::new(price);
            self.factor = Some((factor, scratch));
        }
        self.factor.as_mut().expect("made above")
    }

    pub(crate) fn refactor(&mut self) {
        let t0 = Instant::now();
        // No dynamic regularization: the pressure shift of `assemble` and the multipliers
        // ordered last make every pivot well defined. Rejected: faer's sign-driven
        // regularization, which reports a zero pivot at a pressure row of this matrix.
        self.factor_slot();
        let (factor, _) = self.factor.as_mut().expect("made by factor_slot");
        factor
            .refactor_ldlt(&self.matrix, None, 0.0, 0.0)
            .expect("the Stokes system with its multipliers has an LDLᵀ factorization");
        self.factor_ready = true;
        self.factor_stale = false;
        self.renewal.restart();
        self.counters.factorizations += 1;
        self.counters.factor_s += t0.elapsed().as_secs_f64();
    }

    /// GMRES on the assembled system from the previous solution, preconditioned by the
    /// latest factorization (made now if there is none). The factor is renewed before
    /// the next solve when the iterations it has cost beyond a fresh factor's add up to
    /// the price of one factorization ([`FactorRenewal`], priced by
    /// [`factorization_price`] from the factor's flops), or after a single solve of more
    /// than `refactor_after` iterations; a solve that exceeds 3 × `refactor_after` (a
    /// sudden change) is finished with a fresh factor. Renewing before the next solve
    /// rather than inside this one saves the iterations this one would spend on the
    /// stale factor. Rejected: renewing after a fixed iteration count alone. See
    /// docs/numerics.md, section “Stokes factor renewal”. Returns the iterations of this
    /// call.
    ///
    /// The initial guess is the previous solution x_k or, with `extrapolate` = s > 0, the
    /// linear extrapolation x_k + s(x_k − x_{k−1}) (s = Δt_new/Δt_old when the data move
    /// smoothly in time), whichever has the smaller residual; GMRES starts from that
    /// residual, so the choice costs one product with the matrix (a third of an
    /// iteration).
    pub fn solve_iterative(
        &mut self,
        rtol: f64,
        refactor_after: usize,
        extrapolate: f64,
    ) -> SolveStats {
        self.assert_assembled();
        let t0 = Instant::now();
        let factor_before = self.counters.factor_s;
        if !self.factor_ready || self.factor_stale {
            self.refactor();
        }
        let n = self.matrix.n();
        let use_guess = self.choose_initial_guess(extrapolate);
        let mut gmres = self.gmres.take().unwrap_or_else(|| Gmres::new(n, 30));
        let mut total = SolveStats::default();
        for attempt in 0..2 {
            let cap = if attempt == 0 {
                3 * refactor_after
            } else {
                300
            };
            let (factor, scratch) = self.factor.as_mut().expect("factored above");
            let (matrix, factor) = (&self.matrix, &*factor);
            let stats = gmres.solve_from(
                |x, y| matrix.mul_symmetric(x, y),
                |v| factor.solve_with(v, scratch),
                &self.rhs,
                &mut self.x,
                (attempt == 0).then_some(if use_guess {
                    &self.residual_guess
                } else {
                    &self.residual_keep
                }),
                rtol,
                cap,
            );
            total.iterations += stats.iterations;
            total.relative_residual = stats.relative_residual;
            total.converged = stats.converged;
            if stats.converged || attempt == 1 {
                self.factor_stale = self.charge_solve(stats.iterations, refactor_after);
                break;
            }
            // The previous factorization is too stale for this system.
            self.refactor();
        }
        self.gmres = Some(gmres);
        self.counters.solves += 1;
        self.counters.iterations += total.iterations as u64;
        self.counters.solve_s +=
            t0.elapsed().as_secs_f64() - (self.counters.factor_s - factor_before);
        total
    }

    /// Puts the initial guess of [`Self::solve_iterative`] into `x`: the previous
    /// solution, or its extrapolation by `extrapolate` when that has the smaller
    /// residual (true then). The residuals of both guesses are kept, so GMRES starts
    /// from the chosen one's.
    fn choose_initial_guess(&mut self, extrapolate: f64) -> bool {
        let residual = |m: &SparseMatrix, x: &[f64], r: &mut [f64], b: &[f64]| {
            m.mul_symmetric(x, r);
            r.iter_mut().zip(b).for_each(|(r, b)| *r = b - *r);
            crate::linalg::norm(r)
        };
        let r_keep = residual(&self.matrix, &self.x, &mut self.residual_keep, &self.rhs);
        let mut use_guess = false;
        if extrapolate > 0.0 && self.counters.solves >= 2 {
            for ((g, x), p) in self.guess.iter_mut().zip(&self.x).zip(&self.x_prev) {
                *g = x + extrapolate * (x - p);
            }
            let r_extra = residual(
                &self.matrix,
                &self.guess,
                &mut self.residual_guess,
                &self.rhs,
            );
            use_guess = r_extra < r_keep;
        }
        self.x_prev.copy_from_slice(&self.x);
        if use_guess {
            self.x.copy_from_slice(&self.guess);
        }
        use_guess
    }

    /// Charges a solve of `iterations` to the current factor; true when the factor
    /// should be renewed before the next solve (the rule of [`Self::solve_iterative`]).
    fn charge_solve(&mut self, iterations: usize, refactor_after: usize) -> bool {
        self.renewal.charge(iterations) || iterations > refactor_after
    }

    /// The price of a factorization in GMRES iterations used by the renewal rule.
    pub fn renewal_price(&self) -> f64 {
        self.renewal.price()
    }

    /// What the iterative path carries from one solve to the next, besides its
    /// factorization ([`Self::restore`] needs the factorization remade first).
    pub fn checkpoint(&self) -> StokesCheckpoint {
        StokesCheckpoint {
            x: self.x.clone(),
            x_prev: self.x_prev.clone(),
            factor_ready: self.factor_ready,
            factor_stale: self.factor_stale,
            renewal: self.renewal,
            counters: self.counters,
        }
    }

    /// Takes back the state of [`Self::checkpoint`]; the factorization must have been
    /// remade from the same matrix as the checkpointed one (`Flow::restore`).
    pub fn restore(&mut self, cp: StokesCheckpoint) -> Result<(), String> {
        if cp.x.len() != self.x.len() || cp.x_prev.len() != self.x_prev.len() {
            return Err(format!(
                "the Stokes solution has {} unknowns, the checkpoint {}",
                self.x.len(),
                cp.x.len()
            ));
        }
        self.x = cp.x;
        self.x_prev = cp.x_prev;
        self.factor_ready = cp.factor_ready;
        self.factor_stale = cp.factor_stale;
        self.renewal = cp.renewal;
        self.counters = cp.counters;
        Ok(())
    }

    /// Velocity of the latest iterative solve (3 components per P2 DOF, interleaved).
    pub fn velocity(&self) -> &[f64] {
        &self.x[..self.n_velocity()]
    }

    /// Pressure of the latest iterative solve.
    pub fn pressure(&self) -> &[f64] {
        &self.x[self.n_velocity()..self.space.n_dofs()]
    }

    /// ∫_{Γ_h} u·(e_i × n) of the latest iterative solve.
    pub fn rotation_moments(&self) -> [f64; 3] {
        self.rotation_moments_of(self.velocity())
    }

    /// ∫_{Γ_h} u·(e_i × n) of a velocity (3 components per P2 DOF).
    pub fn rotation_moments_of(&self, velocity: &[f64]) -> [f64; 3] {
        let n_vel = self.n_velocity();
        std::array::from_fn(|m| {
            crate::linalg::dot(&self.constraints[m][..n_vel], &velocity[..n_vel])
        })
    }

    /// The FE unknowns (velocity, pressure) of the latest iterative solve.
    pub fn solution(&self) -> &[f64] {
        &self.x[..self.space.n_dofs()]
    }

    /// Factorizes (LDLᵀ, quasi-definite, multipliers last) and solves, with three steps
    /// of iterative refinement against the exact matrix.
    pub fn solve(&mut self) -> StokesSolution {
        self.assert_assembled();
        let t0 = Instant::now();
        self.refactor();
        let mut x = self.rhs.clone();
        let (factor, _) = self.factor.as_mut().expect("factored above");
        factor.solve_in_place(&mut x);
        let mut r = vec![0.0; x.len()];
        for _ in 0..3 {
            self.matrix.mul_symmetric(&x, &mut r);
            r.iter_mut().zip(&self.rhs).for_each(|(r, b)| *r = b - *r);
            factor.solve_in_place(&mut r);
            x.iter_mut().zip(&r).for_each(|(x, d)| *x += d);
        }
        self.matrix.mul_symmetric(&x, &mut r);
        r.iter_mut().zip(&self.rhs).for_each(|(r, b)| *r -= b);
        let relative_residual =
            crate::linalg::norm(&r) / crate::linalg::norm(&self.rhs).max(f64::MIN_POSITIVE);
        self.factor_ms += t0.elapsed().as_secs_f64() * 1e3;
        if std::env::var_os("RAFTSWEEP_DEBUG_STOKES").is_some() {
            eprintln!(
                "stokes: {} unknowns, factor nnz {}, assembly {:.0} ms, factorization + solve {:.0} ms, relative residual {relative_residual:.1e}",
                self.matrix.n(),
                factor.factor_nnz(),
                self.counters.assemble_s * 1e3,
                self.factor_ms
            );
        }
        let n_vel = self.n_velocity();
        let n_fe = self.space.n_dofs();
        let velocity = x[..n_vel].to_vec();
        let rotation_moments =
            std::array::from_fn(|m| crate::linalg::dot(&self.constraints[m][..n_vel], &velocity));
        StokesSolution {
            velocity,
            pressure: x[n_vel..n_fe].to_vec(),
            rotation_moments,
            relative_residual,
        }
    }

    /// Nonzeros of the LDLᵀ factor (0 before the first factorization).
    pub fn factor_nnz(&self) -> usize {
        self.factor.as_ref().map_or(0, |(f, _)| f.factor_nnz())
    }

    /// The extended matrix (FE unknowns, then the four multipliers) and its right-hand
    /// side as last assembled.
    pub(crate) fn system(&self) -> (&SparseMatrix, &[f64]) {
        (&self.matrix, &self.rhs)
    }

    /// Per tet, node pair (a, b) and trial component m, the position in the extended
    /// matrix of the entry (3a, 3b + m), at 30a + 3b + m: the rows 3a + 1, 3a + 2 of
    /// that column follow it (the element pattern holds all three components of a node
    /// pair). Needs the element maps.
    pub(crate) fn tet_scatter(&self) -> Vec<u32> {
        let mut scatter = vec![0u32; 300 * self.mesh.n_tets()];
        scatter
            .par_chunks_mut(300)
            .enumerate()
            .for_each(|(t, out)| {
                for a in 0..10 {
                    for b in 0..10 {
                        for m in 0..3 {
                            out[30 * a + 3 * b + m] = self.local_position(t, 3 * a, 3 * b + m);
                        }
                    }
                }
            });
        scatter
    }

    /// Position in the extended matrix of local entry (i, j) of tet t.
    pub(crate) fn local_position(&self, t: usize, i: usize, j: usize) -> u32 {
        self.element_to_matrix[self.asm.scatter()[34 * 34 * t + 34 * i + j] as usize]
    }

    pub fn assembler(&self) -> &Assembler<34> {
        &self.asm
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::levelset::Sphere;

    /// The cached-moment assembly reproduces the point-by-point one, with a viscosity
    /// that is linear on every tet and handed over as vertex values on two thirds of
    /// them (the rest take the quadrature path inside `assemble_nodal`).
    #[test]
    fn cached_moments_reproduce_the_quadrature_assembly() {
        let sphere = Sphere::unit();
        let mesh = BandMesh::new(2, &sphere);
        let cut = CutMesh::new(&mesh, &sphere);
        let vertex_nu = |v: u32| 1.0 + 0.9 * (0.37 * f64::from(v)).sin();
        let mut nu_q = vec![0.0; cut.quad.x.len()];
        for t in 0..mesh.n_tets() {
            let v = mesh.tets[t];
            for q in cut.quad.range(t) {
                let lam = cut.quad.lambda[q];
                nu_q[q] = (0..4).map(|i| lam[i] * vertex_nu(v[i])).sum();
            }
        }
        let force = |q: usize| {
            let x = cut.quad.x[q];
            Vector3::new(x.y, -x.z * x.x, 1.0)
        };
        let mut reference = StokesSystem::new(&mesh, &cut, StokesConstants::default());
        reference.assemble(|q| nu_q[q], |_| 0.0, force, |q| cut.quad.x[q].x);
        let mut cached = StokesSystem::new(&mesh, &cut, StokesConstants::default());
        for _ in 0..2 {
            cached.assemble_nodal(
                |t| (t % 3 != 0).then(|| mesh.tets[t].map(vertex_nu)),
                |q| nu_q[q],
                force,
                |q| cut.quad.x[q].x,
            );
        }
        let scale = reference
            .matrix
            .values
            .iter()
            .fold(0.0f64, |a, v| a.max(v.abs()));
        let max_diff =
            |a: &[f64], b: &[f64]| (a.iter().zip(b)).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
        let worst = max_diff(&reference.matrix.values, &cached.matrix.values);
        assert!(
            worst <= 1e-13 * scale,
            "matrix differs by {worst:e} (scale {scale:e})"
        );
        let rhs_diff = max_diff(&reference.rhs, &cached.rhs);
        assert!(rhs_diff <= 1e-14, "right-hand side differs by {rhs_diff:e}");
        // The viscous part is not trivially zero: a different viscosity changes it.
        cached.assemble_nodal(
            |t| Some(mesh.tets[t].map(|v| 2.0 * vertex_nu(v))),
            |q| 2.0 * nu_q[q],
            force,
            |q| cut.quad.x[q].x,
        );
        let changed = max_diff(&reference.matrix.values, &cached.matrix.values);
        assert!(changed > 1e-3 * scale, "{changed:e}");
        // With the element maps released, both assemblies make them again and give the
        // same matrices bit for bit.
        let before = reference.matrix.values.clone();
        reference.release_element_maps();
        reference.assemble(|q| nu_q[q], |_| 0.0, force, |q| cut.quad.x[q].x);
        assert_eq!(reference.matrix.values, before);
        let mut released = StokesSystem::new(&mesh, &cut, StokesConstants::default());
        released.release_element_maps();
        released.assemble_nodal(
            |t| Some(mesh.tets[t].map(|v| 2.0 * vertex_nu(v))),
            |q| 2.0 * nu_q[q],
            force,
            |q| cut.quad.x[q].x,
        );
        assert_eq!(released.matrix.values, cached.matrix.values);
        assert!(
            released.element_to_matrix.is_empty(),
            "released maps stay released through the cache build"
        );
        // Into a target (here −S in a larger matrix, entries shifted by 5) through the
        // composed scatter, with the matrix and maps released, the values are −S bit for
        // bit, and an assembly into the system's own matrix makes it again.
        let mut into = StokesSystem::new(&mesh, &cut, StokesConstants::default());
        let nnz = into.matrix.values.len();
        let map: Vec<u32> = (5..nnz as u32 + 5).collect();
        let scatter: Vec<u32> = into
            .tet_scatter()
            .iter()
            .map(|&p| map[p as usize])
            .collect();
        into.release_element_maps();
        into.release_matrix();
        let mut values = vec![f64::NAN; nnz + 5];
        let mut fixed = Vec::new();
        // SAFETY: `map` is a shift by 5 into `values` (injective, inside it), `fixed`
        // empty, and `scatter` is `tet_scatter` shifted the same way.
        let target = unsafe { StokesTarget::new(&mut values, &map, &scatter, -1.0, &mut fixed) };
        into.assemble_nodal_into(
            Some(target),
            |t| Some(mesh.tets[t].map(|v| 2.0 * vertex_nu(v))),
            |q| 2.0 * nu_q[q],
            Some((force, |q: usize| cut.quad.x[q].x)),
        );
        let negated: Vec<f64> = map.iter().map(|&k| -values[k as usize]).collect();
        assert!(
            negated == cached.matrix.values,
            "−S bit for bit in the target"
        );
        assert!(
            values[..5].iter().all(|&v| v == 0.0),
            "the target's other entries zeroed, for its owner to fill"
        );
        assert_eq!(into.rhs, cached.rhs);
        // Again from the fixed part alone, without the map: the same values.
        assert_eq!(fixed.len(), values.len());
        let first = values.clone();
        values.iter_mut().for_each(|v| *v = f64::NAN);
        // SAFETY: `fixed` is as long as `values`, the map no longer needed.
        let target = unsafe { StokesTarget::new(&mut values, &[], &scatter, -1.0, &mut fixed) };
        into.assemble_nodal_into(
            Some(target),
            |t| Some(mesh.tets[t].map(|v| 2.0 * vertex_nu(v))),
            |q| 2.0 * nu_q[q],
            Some((force, |q: usize| cut.quad.x[q].x)),
        );
        assert!(
            values == first,
            "the fixed part gives the same target values"
        );
        assert!(
            into.matrix.values.is_empty(),
            "the released matrix stays released"
        );
        into.assemble_nodal(
            |t| Some(mesh.tets[t].map(|v| 2.0 * vertex_nu(v))),
            |q| 2.0 * nu_q[q],
            force,
            |q| cut.quad.x[q].x,
        );
        assert!(
            into.matrix.values == cached.matrix.values,
            "made again, bit for bit"
        );
    }
}
