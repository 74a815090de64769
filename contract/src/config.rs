//! The run configuration: a JSON document in physical units (docs/numerics.md, “Units”).
//!
//! Every field has a documented default; unknown fields are rejected. The same keys
//! are the `solver` object of a sweep specification.

use crate::discretization::Discretization;
use serde::{Deserialize, Serialize};

/// Which model to run (docs/numerics.md, “The model”).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Model {
    /// Cahn–Hilliard alone (u = 0).
    Ch,
    /// Navier–Stokes–Cahn–Hilliard: Cahn–Hilliard transported by the surface flow that
    /// the line-tension force drives, with a viscosity that differs between the phases.
    Nsch,
}

/// The two names a line-tension scale had before it was a number: `paper` is k = 1
/// (Σ = σ_γ/R, the scaling of the published simulations), `physical` is k = 6√2/ε̂, for
/// which the diffuse interface of f0 carries the line energy σ_γ (∫ε̂|c'|² across a flat
/// interface is √2/12 for f0 = c²(1−c)²/4): 424 at ε̂ = 0.02.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LineTension {
    #[default]
    Paper,
    Physical,
}

impl Model {
    pub const ALL: [Model; 2] = [Model::Nsch, Model::Ch];

    /// The JSON name.
    pub fn as_str(self) -> &'static str {
        match self {
            Model::Ch => "ch",
            Model::Nsch => "nsch",
        }
    }
}

/// Line energy per length of a flat interface of f0 in units of Σ·R:
/// ∫ ε̂²|c'|² dζ = ε̂·√2/12. That of the symmetric well (`potential_root` ½), kept as the
/// definition of the `physical` scale and of σ_eff for every root: with another root the
/// wells differ in depth and a flat interface between c = 0 and c = 1 is not stationary.
pub(crate) const LINE_ENERGY_PER_EPS: f64 = std::f64::consts::SQRT_2 / 12.0;

/// The middle root a of the bulk potential's derivative f0'(c) = c(c − 1)(c − a) by
/// default: ½, the symmetric double well f0 = c²(1−c)²/4 (docs/numerics.md, “The bulk
/// potential”).
pub const SYMMETRIC_POTENTIAL_ROOT: f64 = 0.5;

/// Smallest and largest `potential_root`. a and 1 − a are the wells' curvatures
/// f0''(0) and f0''(1), and the curvatures of the convex quadratic extension outside
/// [0, 1]; the bounds keep both at least 0.05, a tenth of the default's ½, so the profile's
/// tail on the shallow side decays over at most √10 times the default's length ε̂/√½. As a
/// tends to 0 or 1 the well at that end merges with the middle root and the extension
/// there stops being strictly convex.
pub const POTENTIAL_ROOT_RANGE: (f64, f64) = (0.05, 0.95);

/// max |f0''| over ℝ of the potential with middle root `root` = a: f0'' = 3c² − 2(1+a)c + a
/// is a parabola, largest on [0, 1] at its ends (a and 1 − a, also its constant values on
/// the quadratic extensions), and its vertex value −(1 − a + a²)/3 is at most ⅓ in size,
/// so the bound is max(a, 1 − a) ≥ ½ (½ for the symmetric well).
pub fn potential_max_curvature(root: f64) -> f64 {
    root.max(1.0 - root)
}

/// The smallest linear stabilization β of the Cahn–Hilliard step the configuration
/// accepts for the potential with middle root `root`: ¼ max|f0''| = ¼·max(a, 1 − a)
/// (1/8 for the symmetric well; docs/numerics.md, “Cahn-Hilliard step”).
pub fn min_stabilization(root: f64) -> f64 {
    0.25 * potential_max_curvature(root)
}

fn is_symmetric_potential(root: &f64) -> bool {
    *root == SYMMETRIC_POTENTIAL_ROOT
}

impl LineTension {
    pub const ALL: [LineTension; 2] = [LineTension::Paper, LineTension::Physical];

    /// The JSON name.
    pub fn as_str(self) -> &'static str {
        match self {
            LineTension::Paper => "paper",
            LineTension::Physical => "physical",
        }
    }

    /// The line-tension scale k the name stands for at interface width ε̂ = ε/R.
    pub fn scale(self, eps: f64) -> f64 {
        match self {
            LineTension::Paper => 1.0,
            LineTension::Physical => 1.0 / (LINE_ENERGY_PER_EPS * eps),
        }
    }
}

/// Initial condition (docs/numerics.md, “Initial conditions and observables”).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum InitialCondition {
    /// Independent Bernoulli(area_fraction) draws per node from the seeded ChaCha8 stream.
    Random,
    /// `k` preformed l_o domains (6, 9 or 12) placed symmetrically, with tanh profiles,
    /// of total area fraction `area_fraction` (docs/numerics.md, “Initial conditions and observables”).
    Rafts { k: u32 },
}

/// A run configuration. Defaults are the published 1:1:15 problem with flow (`nsch`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// `nsch` (default) or `ch` (no flow).
    pub model: Model,
    /// Background mesh level (1–7); level 5 is the published mesh (10,912 P1 nodes).
    pub level: u32,
    /// Vesicle diameter in µm (10).
    pub diameter_um: f64,
    /// Interface width ε in µm (0.1).
    pub epsilon_um: f64,
    /// Lateral diffusivity D in cm²/s (1e-5).
    pub diffusivity_cm2_s: f64,
    /// l_o area fraction a of the initial draw (0.29: composition 1:1:15).
    pub area_fraction: f64,
    /// Final time in s (4000).
    pub t_final_s: f64,
    /// Output grid spacing in s (10); ignored when `output_times_s` is given.
    pub output_every_s: f64,
    /// Explicit output times in s (increasing, within [0, t_final_s]); t = 0 and
    /// t_final_s are always included.
    pub output_times_s: Option<Vec<f64>>,
    /// Initial step Δt₀ in s (1e-6).
    pub dt_initial_s: f64,
    /// Smallest step in s (1e-7).
    pub dt_min_s: f64,
    /// Largest step in s (4).
    pub dt_max_s: f64,
    /// Tolerance of the local error of a time step, relative to ‖c‖ (1e-5): BDF2's error,
    /// estimated from an explicit predictor (docs/numerics.md, “Time-step control”).
    pub tol: f64,
    /// l_o surface viscosity η_lo in Pa·s·m (3.065e-8: midpoint of the 1:1:15 range).
    /// Used by `nsch`; `ch` has no flow and only records it.
    pub eta_lo_pa_s_m: f64,
    /// l_d surface viscosity η_ld in Pa·s·m (3e-9). Used by `nsch` only.
    pub eta_ld_pa_s_m: f64,
    /// Line tension σ_γ in pN (1.4). Used by `nsch` only (docs/numerics.md, “Units”).
    pub line_tension_pn: f64,
    /// l_o density ρ_lo in g/(mol·Å²) (13.69: 1:1:15 at 25 °C). Used by `nsch` only.
    pub rho_lo_g_mol_a2: f64,
    /// l_d density ρ_ld in g/(mol·Å²) (11.84). Used by `nsch` only.
    pub rho_ld_g_mol_a2: f64,
    /// The line-tension scale k of the Korteweg coefficient Σ = k·σ_γ/R (1: the scaling
    /// of the published simulations; 6√2/ε̂ ≈ 424 at ε̂ = 0.02: the line energy the
    /// diffuse interface carries is σ_γ). Used by `nsch` only.
    pub line_tension_scale: f64,
    /// The scale by its earlier name (`paper`: k = 1, `physical`: k = 6√2/ε̂), accepted
    /// so that configurations written before keep their meaning; [`Self::normalized`]
    /// turns it into `line_tension_scale`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub line_tension_convention: Option<LineTension>,
    /// The middle root a of the bulk potential's derivative f0'(c) = c(c − 1)(c − a)
    /// (0.5: the symmetric double well c²(1−c)²/4; 0.125 = c₀/4 with c₀ = ½: the biased
    /// potential the public DROPS code used for a time, whose l_o well at c = 1 is
    /// deeper by (1 − 2a)/12), within [`POTENTIAL_ROOT_RANGE`] (docs/numerics.md, “The
    /// bulk potential”). Left out of the serialized configuration at the default, so a
    /// configuration that does not set it keeps the identity (and the stored results)
    /// it had before the key existed; any other value is part of it.
    #[serde(skip_serializing_if = "is_symmetric_potential")]
    pub potential_root: f64,
    /// Inertia in the momentum equation (BDF1 mass ρ'(c)/Δt and lagged convection);
    /// off by default: ρ' ≈ 1e-8 makes it negligible for lipid data.
    pub inertia: bool,
    /// Seed of the initial draw (1).
    pub seed: u64,
    /// Initial condition ({"kind": "random"}).
    pub initial_condition: InitialCondition,
    /// Times in s at which VTK snapshots of c and μ on Γ_h are written ([]).
    pub snapshot_times_s: Vec<f64>,
    /// Domains smaller than this area in µm² are not counted (0).
    pub min_domain_area_um2: f64,
    /// Worker threads for assembly and vector work (default: all cores; at most
    /// [`MAX_THREADS`], and never more than the machine's cores: the runner uses
    /// min(threads, cores), which gives the same output bit for bit).
    pub threads: Option<usize>,
    /// Wall-clock limit of one attempt in s (172,800: two days; the published level-5
    /// runs take 1.5 h). A run past it fails with class `wall_limit` and is not retried.
    pub max_wall_s: f64,
    /// Numerical constants (see `Discretization`).
    pub discretization: Discretization,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            model: Model::Nsch,
            level: 5,
            diameter_um: 10.0,
            epsilon_um: 0.1,
            diffusivity_cm2_s: 1e-5,
            area_fraction: 0.29,
            t_final_s: 4000.0,
            output_every_s: 10.0,
            output_times_s: None,
            dt_initial_s: 1e-6,
            dt_min_s: 1e-7,
            dt_max_s: 4.0,
            tol: 1e-5,
            eta_lo_pa_s_m: 3.065e-8,
            eta_ld_pa_s_m: 3e-9,
            line_tension_pn: 1.4,
            rho_lo_g_mol_a2: 13.69,
            rho_ld_g_mol_a2: 11.84,
            line_tension_scale: 1.0,
            line_tension_convention: None,
            potential_root: SYMMETRIC_POTENTIAL_ROOT,
            inertia: false,
            seed: 1,
            initial_condition: InitialCondition::Random,
            snapshot_times_s: vec![],
            min_domain_area_um2: 0.0,
            threads: None,
            max_wall_s: 172_800.0,
            discretization: Discretization::default(),
        }
    }
}

/// Most output times one run may have: each is a stored sample row per run and an
/// entry of every export, so the output grid bounds a run's storage.
pub const MAX_OUTPUTS: usize = 100_000;
/// Longest simulated time in s: 250 × the published 4000 s; one domain is left long
/// before that at every published composition.
pub const MAX_T_FINAL_S: f64 = 1.0e6;
/// Fewest steps t_final/Δt_max a run may be forced to take: 10⁷ steps are days of wall
/// time even on the coarsest mesh, so more is a mistake, not a study.
pub const MAX_FORCED_STEPS: f64 = 1.0e7;
/// Largest line-tension scale k: 1e4 is 24 times the interface's own line energy at the
/// published width (k = 424); beyond it the flow's time scale falls below the smallest
/// step.
pub const MAX_LINE_TENSION_SCALE: f64 = 1.0e4;
/// Physically plausible ranges of the material parameters, (field, low, high, unit).
/// Outside them no membrane exists, and the scaled problem leaves the range the
/// solver's floating point was tested in (η = 1e300 overflows the Stokes matrix).
/// Surface viscosities: lipid membranes measure 1e-10–1e-6 Pa·s·m (fluid to near-gel);
/// line tensions 0.1–10 pN; D spans the calibration range [1e-6, 1e-4] cm²/s and
/// beyond; vesicles from small unilamellar (tens of nm) to giant (100 µm). Each range is
/// wider than the measurements by at least a hundredfold on both sides.
pub const PLAUSIBLE: [(&str, f64, f64, &str); 5] = [
    ("eta_lo_pa_s_m", 1e-13, 1e-3, "Pa·s·m"),
    ("eta_ld_pa_s_m", 1e-13, 1e-3, "Pa·s·m"),
    ("line_tension_pn", 1e-3, 1e3, "pN"),
    ("diffusivity_cm2_s", 1e-12, 1.0, "cm²/s"),
    ("diameter_um", 1e-2, 1e4, "µm"),
];

/// Most snapshot times (each a .vtu file).
pub const MAX_SNAPSHOTS: usize = 1000;
/// Most worker threads a configuration may ask for.
pub const MAX_THREADS: usize = 256;
/// Longest wall-clock limit in s (30 days).
pub const MAX_WALL_S: f64 = 30.0 * 86_400.0;
/// Largest estimated peak memory of a run in bytes (16 GiB): more does not fit the
/// worker machines the service is sized for, and an allocation failure aborts the
/// process instead of failing the run.
pub const MAX_RUN_MEMORY_BYTES: f64 = 16.0 * 1024.0 * 1024.0 * 1024.0;

/// Estimated peak memory of a run in bytes: the measured level-5 peaks (1.55 GB with
/// flow, 0.18 GB without, the larger of the measured ones) times 4.4 per level, the largest
/// growth measured from level 4 to 5 (docs/performance.md, "Memory").
pub fn estimated_peak_memory_bytes(model: Model, level: u32) -> f64 {
    let level5 = match model {
        Model::Nsch => 1.55e9,
        Model::Ch => 0.18e9,
    };
    level5 * 4.4f64.powi(level as i32 - 5)
}

/// A configuration problem, naming the field.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct FieldError {
    pub field: String,
    pub reason: String,
}

fn err(field: &str, reason: impl Into<String>) -> FieldError {
    FieldError {
        field: field.into(),
        reason: reason.into(),
    }
}

impl RunConfig {
    /// Parses a JSON document (unknown fields are an error).
    pub fn from_json(text: &str) -> Result<Self, String> {
        serde_json::from_str(text).map_err(|e| e.to_string())
    }

    /// ε̂ = ε/R.
    pub fn cahn(&self) -> f64 {
        self.epsilon_um / (0.5 * self.diameter_um)
    }

    /// The line-tension scale k in effect: the convention's, when one is named.
    pub fn line_tension_k(&self) -> f64 {
        self.line_tension_convention
            .map_or(self.line_tension_scale, |c| c.scale(self.cahn()))
    }

    /// The same configuration with a named convention turned into its scale.
    pub fn normalized(&self) -> Self {
        Self {
            line_tension_scale: self.line_tension_k(),
            line_tension_convention: None,
            ..self.clone()
        }
    }

    /// All problems with the values, each naming its field.
    pub fn validate(&self) -> Result<(), Vec<FieldError>> {
        let mut e = Vec::new();
        let positive = |e: &mut Vec<FieldError>, name: &str, v: f64| {
            if !(v.is_finite() && v > 0.0) {
                e.push(err(name, format!("must be a positive number, got {v}")));
            }
        };
        if !(1..=7).contains(&self.level) {
            e.push(err(
                "level",
                format!("must be in 1..=7, got {}", self.level),
            ));
        }
        positive(&mut e, "diameter_um", self.diameter_um);
        positive(&mut e, "epsilon_um", self.epsilon_um);
        positive(&mut e, "diffusivity_cm2_s", self.diffusivity_cm2_s);
        positive(&mut e, "t_final_s", self.t_final_s);
        positive(&mut e, "output_every_s", self.output_every_s);
        positive(&mut e, "dt_initial_s", self.dt_initial_s);
        positive(&mut e, "dt_min_s", self.dt_min_s);
        positive(&mut e, "dt_max_s", self.dt_max_s);
        positive(&mut e, "eta_lo_pa_s_m", self.eta_lo_pa_s_m);
        positive(&mut e, "eta_ld_pa_s_m", self.eta_ld_pa_s_m);
        positive(&mut e, "line_tension_pn", self.line_tension_pn);
        if !(self.line_tension_scale.is_finite()
            && self.line_tension_scale > 0.0
            && self.line_tension_scale <= MAX_LINE_TENSION_SCALE)
        {
            e.push(err(
                "line_tension_scale",
                format!(
                    "must be in (0, {MAX_LINE_TENSION_SCALE:e}], got {}",
                    self.line_tension_scale
                ),
            ));
        } else if let Some(c) = self.line_tension_convention {
            let k = c.scale(self.cahn());
            if self.line_tension_scale != 1.0 && (self.line_tension_scale - k).abs() > 1e-12 * k {
                e.push(err(
                    "line_tension_scale",
                    format!(
                        "{} conflicts with line_tension_convention \"{}\" (k = {k}); give one of the two",
                        self.line_tension_scale,
                        c.as_str()
                    ),
                ));
            }
        }
        let values = [
            self.eta_lo_pa_s_m,
            self.eta_ld_pa_s_m,
            self.line_tension_pn,
            self.diffusivity_cm2_s,
            self.diameter_um,
        ];
        for ((name, lo, hi, unit), v) in PLAUSIBLE.into_iter().zip(values) {
            if v.is_finite() && v > 0.0 && !(lo..=hi).contains(&v) {
                e.push(err(
                    name,
                    format!(
                        "must be within the physically plausible [{lo:e}, {hi:e}] {unit}, got {v:e}"
                    ),
                ));
            }
        }
        positive(&mut e, "rho_lo_g_mol_a2", self.rho_lo_g_mol_a2);
        positive(&mut e, "rho_ld_g_mol_a2", self.rho_ld_g_mol_a2);
        if !(self.area_fraction > 0.0 && self.area_fraction < 1.0) {
            e.push(err(
                "area_fraction",
                format!("must be in (0, 1), got {}", self.area_fraction),
            ));
        }
        let (root_lo, root_hi) = POTENTIAL_ROOT_RANGE;
        let root_ok = (root_lo..=root_hi).contains(&self.potential_root);
        if !root_ok {
            e.push(err(
                "potential_root",
                format!(
                    "must be in [{root_lo}, {root_hi}] (the middle root a of f0' = c(c − 1)(c − a); \
                     nearer 0 or 1 a well's curvature, a or 1 − a, falls below a tenth of the \
                     default's), got {}",
                    self.potential_root
                ),
            ));
        }
        if !(self.tol > 0.0 && self.tol < 1.0) {
            e.push(err("tol", format!("must be in (0, 1), got {}", self.tol)));
        }
        if self.dt_min_s > self.dt_max_s {
            e.push(err("dt_min_s", "must not exceed dt_max_s"));
        }
        if !(self.dt_min_s..=self.dt_max_s).contains(&self.dt_initial_s) {
            e.push(err("dt_initial_s", "must lie in [dt_min_s, dt_max_s]"));
        }
        if self.epsilon_um >= 0.5 * self.diameter_um {
            e.push(err(
                "epsilon_um",
                "must be much smaller than the vesicle radius",
            ));
        }
        if let Some(times) = &self.output_times_s {
            if times
                .iter()
                .any(|t| !(t.is_finite() && *t >= 0.0 && *t <= self.t_final_s))
            {
                e.push(err(
                    "output_times_s",
                    "every time must lie in [0, t_final_s]",
                ));
            } else if times.windows(2).any(|w| w[1] <= w[0]) {
                e.push(err("output_times_s", "times must be strictly increasing"));
            }
        }
        if self
            .snapshot_times_s
            .iter()
            .any(|t| !(t.is_finite() && *t >= 0.0 && *t <= self.t_final_s))
        {
            e.push(err(
                "snapshot_times_s",
                "every time must lie in [0, t_final_s]",
            ));
        }
        if !(self.min_domain_area_um2 >= 0.0) {
            e.push(err("min_domain_area_um2", "must be non-negative"));
        }
        if let InitialCondition::Rafts { k } = self.initial_condition {
            if ![6, 9, 12].contains(&k) {
                e.push(err(
                    "initial_condition.k",
                    format!("must be 6, 9 or 12, got {k}"),
                ));
            }
        }
        match self.threads {
            Some(0) => e.push(err("threads", "must be at least 1")),
            Some(n) if n > MAX_THREADS => e.push(err(
                "threads",
                format!("must be at most {MAX_THREADS}, got {n}"),
            )),
            _ => {}
        }
        if self.t_final_s > MAX_T_FINAL_S {
            e.push(err(
                "t_final_s",
                format!(
                    "must be at most {MAX_T_FINAL_S:e} s (250 times the published 4000 s), got {}",
                    self.t_final_s
                ),
            ));
        } else if self.t_final_s > 0.0
            && (self.output_times_s.is_some() || self.output_every_s > 0.0)
        {
            let outputs = self.output_count();
            if outputs > MAX_OUTPUTS as f64 {
                let field = if self.output_times_s.is_some() {
                    "output_times_s"
                } else {
                    "output_every_s"
                };
                e.push(err(
                    field,
                    format!(
                        "gives {outputs:.0} output times; at most {MAX_OUTPUTS} are stored per run"
                    ),
                ));
            }
            let forced = self.t_final_s / self.dt_max_s;
            if self.dt_max_s > 0.0 && forced > MAX_FORCED_STEPS {
                e.push(err(
                    "dt_max_s",
                    format!(
                        "forces at least t_final_s/dt_max_s = {forced:.1e} steps; at most \
                         {MAX_FORCED_STEPS:e} are allowed"
                    ),
                ));
            }
        }
        if self.snapshot_times_s.len() > MAX_SNAPSHOTS {
            e.push(err(
                "snapshot_times_s",
                format!(
                    "at most {MAX_SNAPSHOTS} snapshots, got {}",
                    self.snapshot_times_s.len()
                ),
            ));
        }
        if !(self.max_wall_s > 0.0 && self.max_wall_s <= MAX_WALL_S) {
            e.push(err(
                "max_wall_s",
                format!(
                    "must be in (0, {MAX_WALL_S}] s (30 days), got {}",
                    self.max_wall_s
                ),
            ));
        }
        if (1..=7).contains(&self.level) {
            let bytes = estimated_peak_memory_bytes(self.model, self.level);
            if bytes > MAX_RUN_MEMORY_BYTES {
                e.push(err(
                    "level",
                    format!(
                        "level {} with model {} needs about {:.0} GB; at most {:.0} GB per run \
                         is allowed",
                        self.level,
                        self.model.as_str(),
                        bytes / 1e9,
                        MAX_RUN_MEMORY_BYTES / 1e9
                    ),
                ));
            }
        }
        let d = &self.discretization;
        if !(d.stokes_c_tau.is_finite() && d.stokes_c_tau > 0.0) {
            e.push(err("discretization.stokes_c_tau", "must be positive"));
        }
        if !(d.flow_update_tol >= 0.0 && d.flow_update_tol < 1.0) {
            e.push(err(
                "discretization.flow_update_tol",
                "must be in [0, 1) (0: solve the flow every step)",
            ));
        }
        if !(d.flow_displacement_tol >= 0.0 && d.flow_displacement_tol.is_finite()) {
            e.push(err(
                "discretization.flow_displacement_tol",
                "must be a non-negative number (0: every step)",
            ));
        }
        if !(d.flow_lag_step_limit >= 0.0 && d.flow_lag_step_limit.is_finite()) {
            e.push(err(
                "discretization.flow_lag_step_limit",
                "must be a non-negative number (0: every step)",
            ));
        }
        if !(d.flow_stabilization >= 0.0 && d.flow_stabilization.is_finite()) {
            e.push(err(
                "discretization.flow_stabilization",
                "must be a non-negative number (0: explicit coupling)",
            ));
        }
        if !(d.krylov_rtol > 0.0 && d.krylov_rtol < 1.0) {
            e.push(err("discretization.krylov_rtol", "must be in (0, 1)"));
        }
        if d.krylov_refactor_after == 0 {
            e.push(err(
                "discretization.krylov_refactor_after",
                "must be at least 1",
            ));
        }
        if !(d.stokes_rtol > 0.0 && d.stokes_rtol < 1.0) {
            e.push(err("discretization.stokes_rtol", "must be in (0, 1)"));
        }
        if d.stokes_refactor_after == 0 {
            e.push(err(
                "discretization.stokes_refactor_after",
                "must be at least 1",
            ));
        }
        if !(self.discretization.stab_p1 > 0.0) {
            e.push(err("discretization.stab_p1", "must be positive"));
        }
        // The bound follows the potential's curvature; with a root out of range (refused
        // above) it is checked against the default's, so β is not reported for a's fault.
        let root = if root_ok {
            self.potential_root
        } else {
            SYMMETRIC_POTENTIAL_ROOT
        };
        let beta_min = min_stabilization(root);
        if !(self.discretization.beta >= beta_min) {
            e.push(err(
                "discretization.beta",
                format!(
                    "must be at least ¼·max(a, 1 − a) = {beta_min} for energy stability \
                     (a = potential_root = {root}), got {}",
                    self.discretization.beta
                ),
            ));
        }
        if e.is_empty() { Ok(()) } else { Err(e) }
    }

    /// How many output times [`Self::output_times`] gives, at most: computed without
    /// building them, so a grid of 10¹² times is refused without allocating it (it
    /// exceeds the count by up to two when times repeat 0 or t_final).
    pub fn output_count(&self) -> f64 {
        match &self.output_times_s {
            None => (self.t_final_s / self.output_every_s).floor() + 2.0,
            Some(times) => times.len() as f64 + 2.0,
        }
    }

    /// The output times in s, increasing: t = 0, the explicit `output_times_s` or the
    /// uniform grid 0, every, 2·every, …, and t_final_s itself, always.
    pub fn output_times(&self) -> Vec<f64> {
        match &self.output_times_s {
            None => uniform_output_times(self.t_final_s, self.output_every_s),
            Some(times) => {
                let mut t: Vec<f64> = std::iter::once(0.0)
                    .chain(times.iter().copied())
                    .chain([self.t_final_s])
                    .collect();
                t.sort_by(f64::total_cmp);
                t.dedup();
                t
            }
        }
    }
}

/// t = 0, every, 2·every, …, plus t_final itself (no sliver output just before it).
pub fn uniform_output_times(t_final: f64, every: f64) -> Vec<f64> {
    let mut times = vec![0.0];
    let n = (t_final / every - 1e-9).floor() as usize;
    for k in 1..=n {
        times.push(k as f64 * every);
    }
    if times.last().is_none_or(|&t| t < t_final) {
        times.push(t_final);
    }
    times
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_names_are_the_json_names() {
        for m in Model::ALL {
            assert_eq!(serde_json::to_value(m).unwrap(), m.as_str());
        }
        for c in LineTension::ALL {
            assert_eq!(serde_json::to_value(c).unwrap(), c.as_str());
        }
    }

    #[test]
    fn an_empty_document_gives_the_documented_defaults() {
        let c = RunConfig::from_json("{}").unwrap();
        assert_eq!(c, RunConfig::default());
        assert!(c.validate().is_ok());
    }

    #[test]
    fn absurd_material_parameters_are_refused_by_name() {
        let c = RunConfig {
            eta_lo_pa_s_m: 1e300,
            line_tension_pn: 1e-9,
            diffusivity_cm2_s: 5.0,
            ..RunConfig::default()
        };
        let errors = c.validate().unwrap_err();
        let fields: Vec<&str> = errors.iter().map(|e| e.field.as_str()).collect();
        assert_eq!(
            fields,
            ["eta_lo_pa_s_m", "line_tension_pn", "diffusivity_cm2_s"]
        );
        assert!(
            errors[0].reason.contains("physically plausible"),
            "{errors:?}"
        );
        // The published parameters and the calibration range are inside.
        for d in [1e-6, 1e-5, 1e-4] {
            let c = RunConfig {
                diffusivity_cm2_s: d,
                ..RunConfig::default()
            };
            assert!(c.validate().is_ok(), "D = {d}");
        }
    }

    #[test]
    fn unknown_fields_are_rejected_by_name() {
        let e = RunConfig::from_json(r#"{"levle": 3}"#).unwrap_err();
        assert!(e.contains("unknown field `levle`"), "{e}");
    }

    #[test]
    fn every_bad_value_is_reported_with_its_field() {
        let mut c = RunConfig {
            level: 9,
            area_fraction: 1.5,
            dt_min_s: 10.0,
            ..RunConfig::default()
        };
        c.discretization.flow_stabilization = -1.0;
        c.discretization.krylov_rtol = 0.0;
        c.discretization.krylov_refactor_after = 0;
        let fields: Vec<String> = c
            .validate()
            .unwrap_err()
            .into_iter()
            .map(|e| e.field)
            .collect();
        assert!(fields.contains(&"level".to_string()));
        assert!(fields.contains(&"area_fraction".to_string()));
        assert!(fields.contains(&"dt_min_s".to_string()));
        for f in ["flow_stabilization", "krylov_rtol", "krylov_refactor_after"] {
            assert!(fields.contains(&format!("discretization.{f}")), "{f}");
        }
    }

    #[test]
    fn configurations_that_would_exhaust_a_machine_are_refused_by_name() {
        let refused = |c: RunConfig| -> Vec<String> {
            c.validate()
                .unwrap_err()
                .into_iter()
                .map(|e| e.field)
                .collect()
        };
        let base = RunConfig::default;
        assert_eq!(
            refused(RunConfig {
                output_every_s: 1e-9,
                ..base()
            }),
            ["output_every_s"]
        );
        assert_eq!(
            refused(RunConfig {
                output_times_s: Some((1..=MAX_OUTPUTS).map(|i| i as f64 * 0.01).collect()),
                ..base()
            }),
            ["output_times_s"]
        );
        assert_eq!(
            refused(RunConfig {
                t_final_s: 1e308,
                ..base()
            }),
            ["t_final_s"]
        );
        assert_eq!(
            refused(RunConfig {
                threads: Some(1 << 40),
                ..base()
            }),
            ["threads"]
        );
        assert_eq!(refused(RunConfig { level: 7, ..base() }), ["level"]);
        assert_eq!(
            refused(RunConfig {
                dt_min_s: 1e-7,
                dt_max_s: 1e-7,
                dt_initial_s: 1e-7,
                ..base()
            }),
            ["dt_max_s"]
        );
        assert_eq!(
            refused(RunConfig {
                max_wall_s: f64::INFINITY,
                ..base()
            }),
            ["max_wall_s"]
        );
        // What the published runs need stays allowed: level 6 with flow, level 7 without.
        for (model, level) in [(Model::Nsch, 6), (Model::Ch, 7)] {
            let c = RunConfig {
                model,
                level,
                ..base()
            };
            assert!(c.validate().is_ok(), "{model:?} level {level}");
        }
        let n = RunConfig {
            t_final_s: 1.0,
            output_every_s: 0.3,
            ..base()
        };
        assert_eq!(n.output_count() as usize, n.output_times().len());
    }

    #[test]
    fn a_potential_root_out_of_range_is_refused_by_name() {
        for a in [0.0, 0.04, 0.96, 1.0, -0.5, f64::NAN, f64::INFINITY] {
            let c = RunConfig {
                potential_root: a,
                ..RunConfig::default()
            };
            let errors = c.validate().unwrap_err();
            assert_eq!(errors.len(), 1, "{a}: {errors:?}");
            assert_eq!(errors[0].field, "potential_root", "{a}");
            assert!(errors[0].reason.contains("[0.05, 0.95]"), "{errors:?}");
            assert!(errors[0].to_string().starts_with("potential_root: "));
        }
        for a in [0.05, 0.125, 0.5, 0.71, 0.95] {
            let c = RunConfig {
                potential_root: a,
                ..RunConfig::default()
            };
            assert!(c.validate().is_ok(), "{a}");
        }
        let c = RunConfig::from_json(r#"{"potential_root": 0.125}"#).unwrap();
        assert_eq!(c.potential_root, 0.125);
        assert!(RunConfig::from_json(r#"{"potential_root": "0.125"}"#).is_err());
    }

    #[test]
    fn the_stabilization_bound_follows_the_potentials_curvature() {
        // ¼·max|f0''| = ¼·max(a, 1 − a): 1/8 for the symmetric well, as before the key.
        assert_eq!(min_stabilization(SYMMETRIC_POTENTIAL_ROOT), 0.125);
        assert_eq!(min_stabilization(0.125), 0.21875);
        assert_eq!(min_stabilization(0.875), 0.21875);
        let beta = |potential_root, beta| {
            let mut c = RunConfig {
                potential_root,
                ..RunConfig::default()
            };
            c.discretization.beta = beta;
            c.validate()
                .map_err(|e| e.into_iter().map(|e| e.field).collect::<Vec<_>>())
        };
        assert!(beta(0.5, 0.125).is_ok());
        assert_eq!(
            beta(0.5, 0.12),
            Err(vec!["discretization.beta".to_string()])
        );
        assert!(beta(0.125, 0.21875).is_ok());
        assert_eq!(
            beta(0.125, 0.2),
            Err(vec!["discretization.beta".to_string()])
        );
        // A root out of range is the root's problem, not β's.
        assert_eq!(beta(0.01, 0.2), Err(vec!["potential_root".to_string()]));
        // The default β = 1 is above max|f0''| itself for every accepted root.
        let (lo, hi) = POTENTIAL_ROOT_RANGE;
        assert!(potential_max_curvature(lo) < 1.0 && potential_max_curvature(hi) < 1.0);
    }

    /// The service identifies a cell (and reuses stored results) by the serialized
    /// configuration: the default root leaves it as it was before the key existed, any
    /// other root changes it.
    #[test]
    fn the_potential_root_is_serialized_unless_it_is_the_default() {
        let default = serde_json::to_value(RunConfig::default()).unwrap();
        assert!(default.get("potential_root").is_none(), "{default}");
        let explicit = RunConfig::from_json(r#"{"potential_root": 0.5}"#).unwrap();
        assert_eq!(serde_json::to_value(&explicit).unwrap(), default);
        let biased = RunConfig {
            potential_root: 0.125,
            ..RunConfig::default()
        };
        let v = serde_json::to_value(&biased).unwrap();
        assert_eq!(v["potential_root"], 0.125);
        assert_ne!(v, default);
        let back: RunConfig = serde_json::from_value(v).unwrap();
        assert_eq!(back, biased);
    }

    #[test]
    fn output_times_include_zero_and_the_final_time() {
        let uniform = RunConfig {
            t_final_s: 1.0,
            output_every_s: 0.3,
            ..RunConfig::default()
        };
        assert_eq!(
            uniform.output_times(),
            vec![0.0, 0.3, 0.6, 0.8999999999999999, 1.0]
        );
        let explicit = RunConfig {
            t_final_s: 5.0,
            output_times_s: Some(vec![0.5, 2.0, 5.0]),
            ..RunConfig::default()
        };
        assert_eq!(explicit.output_times(), vec![0.0, 0.5, 2.0, 5.0]);
    }
}
