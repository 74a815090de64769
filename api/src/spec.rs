//! The sweep specification (service.md, "Sweep specification").
//!
//! A user writes a [`SweepSpec`]; the server parses the raw JSON with [`Sweep::parse`],
//! which checks every field, collects *all* problems as [`FieldError`]s named by JSON
//! pointer, fills in defaults (preset densities at the temperature, the midpoints of the
//! published ranges, the solver's own defaults) and returns the normalized [`Sweep`].
//! [`Sweep::cells`] is the Cartesian product η_lo × η_ld × σ_γ; each [`Cell`] times each
//! seed is one run, whose solver configuration is [`Cell::run_config`].
//!
//! Parsing walks the JSON by hand instead of deriving `Deserialize`, because serde stops
//! at the first error and does not say where it was; a user fixing a spec wants every
//! bad field at once.

use crate::composition::{self, Preset};
use crate::problem::FieldError;
use raftsweep_contract::config::{LineTension, Model, RunConfig};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use sha2::{Digest, Sha256};

/// Server-side limits a spec is checked against.
#[derive(Clone, Copy, Debug)]
pub struct Limits {
    /// Most runs (cells × seeds) one sweep may expand to.
    pub max_runs: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self { max_runs: 10_000 }
    }
}

/// Spacing of an axis given as a range.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Scale {
    #[default]
    Linear,
    Log,
}

/// A parameter axis: explicit values, or `steps` points from `min` to `max`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum Axis {
    Values(Vec<f64>),
    Range {
        min: f64,
        max: f64,
        steps: u32,
        #[serde(default)]
        scale: Scale,
    },
}

/// Seeds: explicit values, or `count` consecutive seeds from `start`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum Seeds {
    Values(Vec<u64>),
    Range { count: u32, start: u64 },
}

/// A composition as written: a preset name or explicit numbers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum CompositionSpec {
    /// `1:2:25` or `1:1:15`.
    Preset(String),
    Explicit {
        area_fraction: f64,
        rho_lo_g_mol_a2: f64,
        rho_ld_g_mol_a2: f64,
    },
}

/// A sweep specification as a user writes it (all but `composition` optional).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    // Optional keys are documented as absent-or-valued, not nullable: the server
    // refuses `null` for them (a key given as null is a mistake worth naming).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = String)]
    pub name: Option<String>,
    pub composition: CompositionSpec,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = f64)]
    pub temperature_c: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Axis)]
    pub eta_lo_pa_s_m: Option<Axis>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Axis)]
    pub eta_ld_pa_s_m: Option<Axis>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Axis)]
    pub line_tension_pn: Option<Axis>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Seeds)]
    pub seeds: Option<Seeds>,
    /// Models to compare (`nsch`, `ch`): one name or a list. Without it, the solver's
    /// `model` (default `nsch`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Object)]
    pub model: Option<Value>,
    /// Mesh levels (a convergence study): one integer or a list. Without it, the
    /// solver's `level`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Object)]
    pub level: Option<Value>,
    /// Line-tension scales k (Σ = k·σ_γ/R): a list of positive numbers or a range, like
    /// the viscosities. Without it, the solver's `line_tension_scale` (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Axis)]
    pub line_tension_scale: Option<Axis>,
    /// The scales by their earlier names (`paper`: k = 1, `physical`: k = 6√2/ε̂): one
    /// name or a list; accepted instead of `line_tension_scale`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Object)]
    pub line_tension_convention: Option<Value>,
    /// Middle roots a of the bulk potential (½: the symmetric well; see the solver's
    /// `potential_root`): a list of numbers in [0.05, 0.95] or a range. Without it, the
    /// solver's `potential_root` (default ½).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Axis)]
    pub potential_root: Option<Axis>,
    /// The solver's own configuration (the keys of `raftsweep-sim run`), minus the keys
    /// the sweep sets itself (`seed`, `area_fraction`, viscosities, line tension,
    /// densities).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Object)]
    pub solver: Option<Value>,
    /// Attempts a run may spend before it fails (1 to 20, default 3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = u32, minimum = 1, maximum = 20)]
    pub max_attempts: Option<u32>,
    /// Claim order among sweeps (−1000 to 1000, higher first; default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = i32, minimum = -1000, maximum = 1000)]
    pub priority: Option<i32>,
    /// Refuse the sweep if it expands to more runs (at least 1; at most the server's
    /// limit, 10,000 by default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = u32, minimum = 1)]
    pub max_runs: Option<u32>,
    /// Serve a run whose cell identity and seed already succeeded in this database from
    /// that result instead of computing it again (default true).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = bool)]
    pub reuse: Option<bool>,
}

/// A composition with every number resolved.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Composition {
    /// The preset name, or `explicit`.
    pub name: String,
    /// Temperature in °C (for presets, the one the densities were taken at).
    pub temperature_c: Option<f64>,
    pub area_fraction: f64,
    pub rho_lo_g_mol_a2: f64,
    pub rho_ld_g_mol_a2: f64,
}

/// A validated, normalized sweep: every default filled in, every axis expanded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Sweep {
    pub name: String,
    pub composition: Composition,
    pub eta_lo_pa_s_m: Vec<f64>,
    pub eta_ld_pa_s_m: Vec<f64>,
    pub line_tension_pn: Vec<f64>,
    /// The model, level and line-tension-scale axes (each holds the solver's value when
    /// the spec does not vary it; empty in sweeps stored before these axes existed,
    /// which read as the solver's value).
    #[serde(default)]
    #[schema(value_type = Vec<String>)]
    pub model: Vec<Model>,
    #[serde(default)]
    pub level: Vec<u32>,
    #[serde(default)]
    pub line_tension_scale: Vec<f64>,
    /// The potential-root axis (empty in sweeps stored before it existed: the solver's
    /// value).
    #[serde(default)]
    pub potential_root: Vec<f64>,
    /// The scale axis of sweeps stored before it was a number (read, never written).
    #[serde(default, skip_serializing)]
    #[schema(ignore)]
    pub line_tension_convention: Vec<LineTension>,
    pub seeds: Vec<u64>,
    /// The solver configuration shared by all runs (sweep-set keys at their defaults;
    /// model, level and convention at the first value of their axes).
    #[schema(value_type = Object)]
    pub solver: RunConfig,
    pub max_attempts: u32,
    pub priority: i32,
    /// Whether runs are served from stored results of the same cell identity and seed
    /// (absent in sweeps stored before reuse existed: those never reuse).
    #[serde(default)]
    pub reuse: bool,
    /// Things that are allowed but probably not meant (values outside the published
    /// ranges; axes the chosen model ignores).
    pub warnings: Vec<String>,
    /// What the sweep will cost, estimated at validation (absent in sweeps stored
    /// before estimates existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimate: Option<SweepEstimate>,
}

/// The estimated cost of a sweep, from measured rates (`raftsweep_contract::cost`):
/// one-thread wall time per run, summed over cells × seeds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SweepEstimate {
    /// Core-hours of all runs (one thread each).
    pub core_hours: f64,
    /// The longest run's estimated wall time on one thread (s).
    pub max_run_wall_s: f64,
    /// Estimated accepted time steps of all runs.
    pub steps: f64,
    /// Runs served from stored results of the same cell identity and seed instead of
    /// computed (set by the server as it queues the sweep).
    #[serde(default)]
    pub reused_runs: u64,
    /// The core-hours of those runs: part of `core_hours`, but not spent again.
    #[serde(default)]
    pub reused_core_hours: f64,
}

impl SweepEstimate {
    /// The estimate of `cells` × `seeds` runs.
    pub fn of(cells: &[Cell], seeds: usize) -> Self {
        let mut e = Self {
            core_hours: 0.0,
            max_run_wall_s: 0.0,
            steps: 0.0,
            reused_runs: 0,
            reused_core_hours: 0.0,
        };
        for cell in cells {
            let c = raftsweep_contract::cost::estimate(&cell.solver);
            e.core_hours += c.wall_s * seeds as f64 / 3600.0;
            e.max_run_wall_s = e.max_run_wall_s.max(c.wall_s);
            e.steps += c.steps * seeds as f64;
        }
        e
    }

    /// Counts `runs` runs of `cell` as served from stored results.
    pub fn add_reused(&mut self, cell: &Cell, runs: u64) {
        self.reused_runs += runs;
        self.reused_core_hours +=
            raftsweep_contract::cost::estimate(&cell.solver).wall_s * runs as f64 / 3600.0;
    }
}

/// One parameter combination without the seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Cell {
    pub composition: Composition,
    pub eta_lo_pa_s_m: f64,
    pub eta_ld_pa_s_m: f64,
    pub line_tension_pn: f64,
    /// The solver configuration of this cell's runs (its `seed` is the run's).
    #[schema(value_type = Object)]
    pub solver: RunConfig,
}

/// Default number of seeds when a spec gives none (the published studies used 10).
pub const DEFAULT_SEEDS: u32 = 10;
/// Default attempts per run before it is failed.
pub const DEFAULT_MAX_ATTEMPTS: u32 = 3;
/// Most snapshot times of a sweep's runs: each is a rendered PNG and a VTU file the
/// worker uploads (`raftsweep-sim run` alone allows more).
pub const MAX_SWEEP_SNAPSHOTS: usize = 16;
/// Longest axis a range may expand to.
pub const MAX_AXIS_STEPS: u32 = 1000;
/// Solver keys the sweep sets from its own fields.
pub const SWEEP_SET_SOLVER_KEYS: [(&str, &str); 7] = [
    ("seed", "seeds"),
    ("area_fraction", "composition"),
    ("eta_lo_pa_s_m", "eta_lo_pa_s_m"),
    ("eta_ld_pa_s_m", "eta_ld_pa_s_m"),
    ("line_tension_pn", "line_tension_pn"),
    ("rho_lo_g_mol_a2", "composition"),
    ("rho_ld_g_mol_a2", "composition"),
];

/// Solver keys a sweep may vary as axes (top-level keys of the same name).
pub const SOLVER_AXES: [&str; 5] = [
    "model",
    "level",
    "line_tension_scale",
    "line_tension_convention",
    "potential_root",
];

const TOP_LEVEL_KEYS: [&str; 17] = [
    "name",
    "composition",
    "temperature_c",
    "eta_lo_pa_s_m",
    "eta_ld_pa_s_m",
    "line_tension_pn",
    "model",
    "level",
    "line_tension_scale",
    "line_tension_convention",
    "potential_root",
    "seeds",
    "solver",
    "max_attempts",
    "priority",
    "max_runs",
    "reuse",
];

struct Errors(Vec<FieldError>);

impl Errors {
    fn push(&mut self, field: impl Into<String>, reason: impl Into<String>) {
        self.0.push(FieldError::new(field, reason));
    }
}

fn type_name(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

fn number(e: &mut Errors, field: &str, v: &Value) -> Option<f64> {
    match v.as_f64() {
        Some(x) if x.is_finite() => Some(x),
        _ => {
            e.push(field, format!("must be a number, got {}", type_name(v)));
            None
        }
    }
}

fn positive(e: &mut Errors, field: &str, v: &Value) -> Option<f64> {
    let x = number(e, field, v)?;
    if x > 0.0 {
        Some(x)
    } else {
        e.push(field, format!("must be positive, got {x}"));
        None
    }
}

fn integer(e: &mut Errors, field: &str, v: &Value, lo: i64, hi: i64) -> Option<i64> {
    match v.as_i64() {
        Some(x) if (lo..=hi).contains(&x) => Some(x),
        Some(x) => {
            e.push(field, format!("must be in {lo}..={hi}, got {x}"));
            None
        }
        None => {
            e.push(
                field,
                format!("must be an integer in {lo}..={hi}, got {}", describe(v)),
            );
            None
        }
    }
}

fn describe(v: &Value) -> String {
    match v {
        Value::Number(n) => n.to_string(),
        other => type_name(other).to_string(),
    }
}

/// Parses an axis at `/key`: a non-empty list of positive numbers, or a range.
fn axis(e: &mut Errors, key: &str, v: &Value) -> Option<Vec<f64>> {
    let field = format!("/{key}");
    match v {
        Value::Array(items) => {
            if items.is_empty() {
                e.push(&field, "must not be empty");
                return None;
            }
            if items.len() > MAX_AXIS_STEPS as usize {
                e.push(&field, format!("at most {MAX_AXIS_STEPS} values"));
                return None;
            }
            let n = e.0.len();
            let values: Vec<f64> = items
                .iter()
                .enumerate()
                .filter_map(|(i, x)| positive(e, &format!("{field}/{i}"), x))
                .collect();
            (e.0.len() == n).then_some(values)
        }
        Value::Object(map) => {
            let n = e.0.len();
            for k in map.keys() {
                if !["min", "max", "steps", "scale"].contains(&k.as_str()) {
                    e.push(
                        format!("{field}/{k}"),
                        "unknown field; a range has min, max, steps and scale",
                    );
                }
            }
            let get = |e: &mut Errors, k: &str| {
                let v = map.get(k);
                if v.is_none() {
                    e.push(format!("{field}/{k}"), "is required in a range");
                }
                v
            };
            let min = get(e, "min").and_then(|v| positive(e, &format!("{field}/min"), v));
            let max = get(e, "max").and_then(|v| positive(e, &format!("{field}/max"), v));
            let steps = get(e, "steps")
                .and_then(|v| integer(e, &format!("{field}/steps"), v, 1, MAX_AXIS_STEPS as i64));
            let scale = match map.get("scale") {
                None => Some(Scale::Linear),
                Some(v) => match serde_json::from_value::<Scale>(v.clone()) {
                    Ok(s) => Some(s),
                    Err(_) => {
                        e.push(
                            format!("{field}/scale"),
                            format!("must be \"linear\" or \"log\", got {v}"),
                        );
                        None
                    }
                },
            };
            if let (Some(min), Some(max)) = (min, max)
                && max < min
            {
                e.push(
                    format!("{field}/max"),
                    format!("must be at least min ({min}), got {max}"),
                );
            }
            if e.0.len() != n {
                return None;
            }
            let (min, max, steps, scale) = (min?, max?, steps? as usize, scale?);
            if steps == 1 {
                if min != max {
                    e.push(
                        format!("{field}/steps"),
                        "must be at least 2 when min and max differ",
                    );
                    return None;
                }
                return Some(vec![min]);
            }
            let point = |i: usize| {
                if i == 0 {
                    return min;
                }
                if i == steps - 1 {
                    return max;
                }
                let s = i as f64 / (steps - 1) as f64;
                match scale {
                    Scale::Linear => min + s * (max - min),
                    Scale::Log => (min.ln() + s * (max.ln() - min.ln())).exp(),
                }
            };
            Some((0..steps).map(point).collect())
        }
        other => {
            e.push(
                &field,
                format!(
                    "must be a list of numbers or {{min, max, steps, scale}}, got {}",
                    type_name(other)
                ),
            );
            None
        }
    }
}

fn seeds(e: &mut Errors, v: &Value) -> Option<Vec<u64>> {
    match v {
        Value::Array(items) => {
            if items.is_empty() {
                e.push("/seeds", "must not be empty");
                return None;
            }
            let n = e.0.len();
            let mut out = Vec::with_capacity(items.len());
            // A set, not `out.contains`: a list of a million seeds is checked in
            // linear time, not quadratic time on the async runtime.
            let mut seen = std::collections::HashSet::with_capacity(items.len());
            for (i, x) in items.iter().enumerate() {
                match x.as_u64() {
                    Some(s) if !seen.insert(s) => {
                        e.push(format!("/seeds/{i}"), format!("seed {s} is listed twice"))
                    }
                    Some(s) => out.push(s),
                    None => e.push(
                        format!("/seeds/{i}"),
                        format!("must be a non-negative integer, got {}", describe(x)),
                    ),
                }
            }
            (e.0.len() == n).then_some(out)
        }
        Value::Object(map) => {
            let n = e.0.len();
            for k in map.keys() {
                if k != "count" && k != "start" {
                    e.push(
                        format!("/seeds/{k}"),
                        "unknown field; seeds as an object has count and start",
                    );
                }
            }
            let count = match map.get("count") {
                Some(v) => integer(e, "/seeds/count", v, 1, 1_000_000),
                None => {
                    e.push("/seeds/count", "is required");
                    None
                }
            };
            let start = match map.get("start") {
                Some(v) => match v.as_u64() {
                    Some(s) => Some(s),
                    None => {
                        e.push(
                            "/seeds/start",
                            format!("must be a non-negative integer, got {}", describe(v)),
                        );
                        None
                    }
                },
                None => Some(1),
            };
            if e.0.len() != n {
                return None;
            }
            let (count, start) = (count? as u64, start?);
            if start.checked_add(count).is_none() {
                e.push("/seeds/start", "start + count overflows a 64-bit seed");
                return None;
            }
            Some((start..start + count).collect())
        }
        other => {
            e.push(
                "/seeds",
                format!(
                    "must be a list of integers or {{count, start}}, got {}",
                    type_name(other)
                ),
            );
            None
        }
    }
}

/// The solver object: every key checked on its own (so each bad key is named), then
/// the whole configuration validated by the solver.
fn solver(e: &mut Errors, v: Option<&Value>, axes: &[&str]) -> Option<RunConfig> {
    let map = match v {
        None => return Some(RunConfig::default()),
        Some(Value::Object(map)) => map,
        Some(other) => {
            e.push(
                "/solver",
                format!("must be an object, got {}", type_name(other)),
            );
            return None;
        }
    };
    // Keys that are fine on their own; the solver validates them together, so a bad
    // key does not hide problems with the others.
    let mut good = Map::new();
    let mut bad_keys = false;
    for (k, v) in map {
        let field = format!("/solver/{k}");
        if let Some((_, owner)) = SWEEP_SET_SOLVER_KEYS.iter().find(|(s, _)| s == k) {
            e.push(field, format!("is set by the sweep's `{owner}`, not here"));
            bad_keys = true;
            continue;
        }
        if axes.contains(&k.as_str()) {
            e.push(
                field,
                format!("the sweep gives `{k}` as an axis; set it in one place"),
            );
            bad_keys = true;
            continue;
        }
        let single = Value::Object(Map::from_iter([(k.clone(), v.clone())]));
        match serde_json::from_value::<RunConfig>(single) {
            Ok(_) => {
                good.insert(k.clone(), v.clone());
            }
            Err(err) => {
                let msg = err.to_string();
                let msg = msg.split(" at line").next().unwrap_or(&msg).to_string();
                e.push(field, msg);
                bad_keys = true;
            }
        }
    }
    let config: RunConfig = match serde_json::from_value(Value::Object(good)) {
        Ok(c) => c,
        Err(err) => {
            e.push("/solver", err.to_string());
            return None;
        }
    };
    if let Err(errs) = config.validate() {
        for fe in errs {
            e.push(format!("/solver/{}", fe.field), fe.reason);
        }
        return None;
    }
    if bad_keys {
        return None;
    }
    Some(config)
}

/// The values of a solver axis, each with the JSON pointer a problem with it is
/// reported at.
#[derive(Clone, Debug)]
struct SolverAxis<T> {
    values: Vec<T>,
    pointers: Vec<String>,
}

impl<T: Copy> SolverAxis<T> {
    /// The solver object's own value, as a one-value axis.
    fn solver(key: &str, value: T) -> Self {
        Self {
            values: vec![value],
            pointers: vec![format!("/solver/{key}")],
        }
    }
}

/// A solver axis at `/key`: one value or a non-empty list of distinct values, each
/// parsed as the solver's key of that name would be.
fn solver_axis<T: serde::de::DeserializeOwned + PartialEq>(
    e: &mut Errors,
    key: &str,
    v: &Value,
    expected: &str,
) -> Option<SolverAxis<T>> {
    let field = format!("/{key}");
    let items: Vec<(String, &Value)> = match v {
        Value::Array(items) if items.is_empty() => {
            e.push(&field, "must not be empty");
            return None;
        }
        Value::Array(items) if items.len() > 16 => {
            e.push(&field, "at most 16 values");
            return None;
        }
        Value::Array(items) => items
            .iter()
            .enumerate()
            .map(|(i, x)| (format!("{field}/{i}"), x))
            .collect(),
        one => vec![(field.clone(), one)],
    };
    let n = e.0.len();
    let mut axis = SolverAxis {
        values: Vec::with_capacity(items.len()),
        pointers: Vec::with_capacity(items.len()),
    };
    for (pointer, x) in items {
        match serde_json::from_value::<T>(x.clone()) {
            Ok(t) if axis.values.contains(&t) => e.push(pointer, format!("{x} is listed twice")),
            Ok(t) => {
                axis.values.push(t);
                axis.pointers.push(pointer);
            }
            Err(_) => e.push(pointer, format!("must be {expected}, got {}", describe(x))),
        }
    }
    (e.0.len() == n).then_some(axis)
}

/// Every combination of the solver axes must be a valid configuration: the solver's
/// own check, its complaints about an axis key reported at that value's pointer.
fn check_axis_combinations(
    e: &mut Errors,
    base: &RunConfig,
    models: &SolverAxis<Model>,
    levels: &SolverAxis<u32>,
    scales: &SolverAxis<f64>,
    roots: &SolverAxis<f64>,
) {
    let mut seen = std::collections::BTreeSet::new();
    for (mi, &model) in models.values.iter().enumerate() {
        for (li, &level) in levels.values.iter().enumerate() {
            for (ci, &scale) in scales.values.iter().enumerate() {
                for (ri, &root) in roots.values.iter().enumerate() {
                    let c = RunConfig {
                        model,
                        level,
                        line_tension_scale: scale,
                        line_tension_convention: None,
                        potential_root: root,
                        ..base.clone()
                    };
                    let Err(errs) = c.validate() else { continue };
                    for fe in errs {
                        let field = match fe.field.as_str() {
                            "model" => models.pointers[mi].clone(),
                            "level" => levels.pointers[li].clone(),
                            "line_tension_scale" => scales.pointers[ci].clone(),
                            "potential_root" => roots.pointers[ri].clone(),
                            other => format!("/solver/{other}"),
                        };
                        if seen.insert((field.clone(), fe.reason.clone())) {
                            e.push(field, fe.reason);
                        }
                    }
                }
            }
        }
    }
}

impl Sweep {
    /// Parses and validates a submitted document, one parser per section: the name, the
    /// composition, the physical axes, the seeds, the solver axes with the `solver`
    /// object, the scheduling keys; then the size of the product and the warnings.
    /// `Err` lists every problem found in every section.
    pub fn parse(doc: &Value, limits: &Limits) -> Result<Sweep, Vec<FieldError>> {
        let mut e = Errors(Vec::new());
        let Some(map) = doc.as_object() else {
            e.push(
                "/",
                format!("must be a JSON object, got {}", type_name(doc)),
            );
            return Err(e.0);
        };
        unknown_keys(&mut e, map);
        let name = name_of(&mut e, map);
        let temperature_c = map
            .get("temperature_c")
            .and_then(|v| number(&mut e, "/temperature_c", v));
        let (composition, preset) = composition_of(&mut e, map.get("composition"), temperature_c);
        let mut warnings = Vec::new();
        let physical = PhysicalAxes::parse(&mut e, map, preset, &mut warnings);
        let seeds = match map.get("seeds") {
            Some(v) => seeds(&mut e, v),
            None => Some((1..=DEFAULT_SEEDS as u64).collect()),
        };
        let solver = SolverAxes::parse(&mut e, map);
        let scheduling = Scheduling::parse(&mut e, map, limits);
        if !e.0.is_empty() {
            return Err(e.0);
        }
        let (
            Some(composition),
            Some(eta_lo),
            Some(eta_ld),
            Some(sigma),
            Some(seeds),
            Some(solver),
            Some(scheduling),
        ) = (
            composition,
            physical.eta_lo,
            physical.eta_ld,
            physical.sigma,
            seeds,
            solver,
            scheduling,
        )
        else {
            e.push("/", "incomplete specification");
            return Err(e.0);
        };
        let SolverAxes {
            first: solver,
            models,
            levels,
            scales,
            roots,
        } = solver;
        let Scheduling {
            max_attempts,
            priority,
            max_runs,
            reuse,
        } = scheduling;
        let sizes = [
            (models.len(), "models", true),
            (levels.len(), "levels", true),
            (scales.len(), "line-tension scales", true),
            (roots.len(), "potential roots", true),
            (eta_lo.len(), "η_lo", false),
            (eta_ld.len(), "η_ld", false),
            (sigma.len(), "σ_γ", false),
            (seeds.len(), "seeds", false),
        ];
        check_run_count(&sizes, max_runs, map.contains_key("max_runs"))?;
        if solver.snapshot_times_s.len() > MAX_SWEEP_SNAPSHOTS {
            return Err(vec![FieldError::new(
                "/solver/snapshot_times_s",
                format!(
                    "a sweep's runs may take at most {MAX_SWEEP_SNAPSHOTS} snapshots each (every one is a picture and a VTU file uploaded per run), got {}",
                    solver.snapshot_times_s.len()
                ),
            )]);
        }
        if models.contains(&Model::Ch)
            && (eta_lo.len() > 1 || eta_ld.len() > 1 || sigma.len() > 1 || scales.len() > 1)
        {
            warnings.push("model `ch` has no flow: η_lo, η_ld, σ_γ and the line-tension scale do not change its results, so its cells that differ only in them give identical time series per seed".into());
        }
        if map.contains_key("temperature_c") && !solver.inertia {
            warnings.push("temperature_c sets only the densities, which act only through inertia (off): the results do not depend on it".into());
        }
        Sweep {
            name,
            composition,
            eta_lo_pa_s_m: eta_lo,
            eta_ld_pa_s_m: eta_ld,
            line_tension_pn: sigma,
            model: models,
            level: levels,
            line_tension_scale: scales,
            potential_root: roots,
            line_tension_convention: Vec::new(),
            seeds,
            solver,
            max_attempts,
            priority,
            reuse,
            warnings,
            estimate: None,
        }
        .with_estimate()
    }

    /// The sweep with its cost estimate, refused when a run's estimate is beyond what
    /// its `max_wall_s` allows even with perfect scaling over its threads.
    fn with_estimate(mut self) -> Result<Sweep, Vec<FieldError>> {
        let cells = self.cells();
        if cells
            .iter()
            .any(|c| raftsweep_contract::cost::beyond_measured(&c.solver))
        {
            self.warnings.push(format!(
                "the cost estimate is measured at levels 4 and up for flows up to the Péclet number of line_tension_scale {} on the published 1:1:15 problem (Pe ≈ 0.65); some nsch cells have a stronger flow and can take far longer than estimated (docs/performance.md, “What a run costs”)",
                raftsweep_contract::cost::K_MEASURED
            ));
        }
        let mut errors = Vec::new();
        for cell in &cells {
            let s = &cell.solver;
            let cost = raftsweep_contract::cost::estimate(s);
            let allowed = s.max_wall_s * s.threads.unwrap_or(1).max(1) as f64;
            if cost.wall_s > allowed {
                errors.push(FieldError::new(
                    "/solver/max_wall_s",
                    format!(
                        "a run of `{}` at level {}, k = {}, to t = {} s is estimated at {:.1} h on one thread ({:.0} steps), beyond max_wall_s {} s; raise max_wall_s or threads, or lower t_final_s or the level",
                        s.model.as_str(),
                        s.level,
                        raftsweep_contract::number(s.line_tension_k()),
                        raftsweep_contract::number(s.t_final_s),
                        cost.wall_s / 3600.0,
                        cost.steps,
                        raftsweep_contract::number(s.max_wall_s),
                    ),
                ));
                break;
            }
        }
        if !errors.is_empty() {
            return Err(errors);
        }
        self.estimate = Some(SweepEstimate::of(&cells, self.seeds.len()));
        Ok(self)
    }

    /// The model, level, line-tension-scale and potential-root axes (the solver's value
    /// for an axis a sweep stored before it existed does not have; a stored convention
    /// axis read as its scales).
    pub fn solver_axes(&self) -> SolverAxisValues {
        fn or<T: Clone>(axis: &[T], solver: T) -> Vec<T> {
            if axis.is_empty() {
                vec![solver]
            } else {
                axis.to_vec()
            }
        }
        let scales = if !self.line_tension_scale.is_empty() {
            self.line_tension_scale.clone()
        } else if !self.line_tension_convention.is_empty() {
            let cahn = self.solver.cahn();
            self.line_tension_convention
                .iter()
                .map(|c| c.scale(cahn))
                .collect()
        } else {
            vec![self.solver.line_tension_k()]
        };
        SolverAxisValues {
            model: or(&self.model, self.solver.model),
            level: or(&self.level, self.solver.level),
            line_tension_scale: scales,
            potential_root: or(&self.potential_root, self.solver.potential_root),
        }
    }

    /// The cells: model outermost, then level, line-tension scale, potential root,
    /// η_lo, η_ld and σ_γ.
    pub fn cells(&self) -> Vec<Cell> {
        let axes = self.solver_axes();
        let mut out = Vec::new();
        for &model in &axes.model {
            for &level in &axes.level {
                for &scale in &axes.line_tension_scale {
                    for &root in &axes.potential_root {
                        let solver = RunConfig {
                            model,
                            level,
                            line_tension_scale: scale,
                            line_tension_convention: None,
                            potential_root: root,
                            ..self.solver.clone()
                        };
                        self.push_flow_cells(&mut out, &solver);
                    }
                }
            }
        }
        out
    }

    /// The cells of one solver-axes combination (`base`), over η_lo, η_ld and σ_γ.
    fn push_flow_cells(&self, out: &mut Vec<Cell>, base: &RunConfig) {
        for &eta_lo in &self.eta_lo_pa_s_m {
            for &eta_ld in &self.eta_ld_pa_s_m {
                for &sigma in &self.line_tension_pn {
                    let mut solver = base.clone();
                    solver.area_fraction = self.composition.area_fraction;
                    solver.rho_lo_g_mol_a2 = self.composition.rho_lo_g_mol_a2;
                    solver.rho_ld_g_mol_a2 = self.composition.rho_ld_g_mol_a2;
                    solver.eta_lo_pa_s_m = eta_lo;
                    solver.eta_ld_pa_s_m = eta_ld;
                    solver.line_tension_pn = sigma;
                    solver.seed = 0;
                    out.push(Cell {
                        composition: self.composition.clone(),
                        eta_lo_pa_s_m: eta_lo,
                        eta_ld_pa_s_m: eta_ld,
                        line_tension_pn: sigma,
                        solver,
                    });
                }
            }
        }
    }

    /// Number of runs the sweep expands to.
    pub fn run_count(&self) -> usize {
        let axes = self.solver_axes();
        axes.model.len()
            * axes.level.len()
            * axes.line_tension_scale.len()
            * axes.potential_root.len()
            * self.eta_lo_pa_s_m.len()
            * self.eta_ld_pa_s_m.len()
            * self.line_tension_pn.len()
            * self.seeds.len()
    }
}

/// An error per top-level key that is not one of [`TOP_LEVEL_KEYS`].
fn unknown_keys(e: &mut Errors, map: &serde_json::Map<String, Value>) {
    for k in map.keys() {
        if !TOP_LEVEL_KEYS.contains(&k.as_str()) {
            e.push(
                format!("/{k}"),
                format!(
                    "unknown field; expected one of {}",
                    TOP_LEVEL_KEYS.join(", ")
                ),
            );
        }
    }
}

/// `name`: a non-empty string of at most 200 characters, `unnamed` when absent.
fn name_of(e: &mut Errors, map: &serde_json::Map<String, Value>) -> String {
    match map.get("name") {
        None => "unnamed".to_string(),
        Some(Value::String(s)) if !s.trim().is_empty() && s.chars().count() <= 200 => s.clone(),
        Some(v) => {
            e.push(
                "/name",
                format!(
                    "must be a non-empty string of at most 200 characters, got {}",
                    type_name(v)
                ),
            );
            String::new()
        }
    }
}

/// The physical axes η_lo, η_ld and σ_γ: as given, or the midpoint of the preset's
/// published range; a warning for given values outside that range.
struct PhysicalAxes {
    eta_lo: Option<Vec<f64>>,
    eta_ld: Option<Vec<f64>>,
    sigma: Option<Vec<f64>>,
}

impl PhysicalAxes {
    fn parse(
        e: &mut Errors,
        map: &serde_json::Map<String, Value>,
        preset: Option<&Preset>,
        warnings: &mut Vec<String>,
    ) -> Self {
        let mut axis_or_default =
            |e: &mut Errors, key: &str, pick: fn(&Preset) -> composition::Range| match (
                map.get(key),
                preset,
            ) {
                (Some(v), _) => {
                    let values = axis(e, key, v)?;
                    if let Some(p) = preset {
                        let r = pick(p);
                        if values
                            .iter()
                            .any(|x| *x < r.lo * (1.0 - 1e-9) || *x > r.hi * (1.0 + 1e-9))
                        {
                            warnings.push(format!(
                                "{key}: some values lie outside the published {} range {}–{}",
                                p.name, r.lo, r.hi
                            ));
                        }
                    }
                    Some(values)
                }
                (None, Some(p)) => Some(vec![pick(p).midpoint()]),
                (None, None) => {
                    if map.contains_key("composition") {
                        e.push(format!("/{key}"), "is required when the composition is explicit (there is no published range to default to)");
                    }
                    None
                }
            };
        Self {
            eta_lo: axis_or_default(e, "eta_lo_pa_s_m", |p| p.eta_lo_pa_s_m),
            eta_ld: axis_or_default(e, "eta_ld_pa_s_m", |p| p.eta_ld_pa_s_m),
            sigma: axis_or_default(e, "line_tension_pn", |p| p.line_tension_pn),
        }
    }
}

/// The values of a sweep's solver axes, each the solver's own value when not varied.
#[derive(Clone, Debug, PartialEq)]
pub struct SolverAxisValues {
    pub model: Vec<Model>,
    pub level: Vec<u32>,
    pub line_tension_scale: Vec<f64>,
    pub potential_root: Vec<f64>,
}

/// The solver axes (`model`, `level`, `line_tension_scale` or its convention's names,
/// `potential_root`) with the `solver` object they vary: the first cell's
/// configuration and each axis's values.
struct SolverAxes {
    first: RunConfig,
    models: Vec<Model>,
    levels: Vec<u32>,
    scales: Vec<f64>,
    roots: Vec<f64>,
}

/// A numeric solver axis (`line_tension_scale`, `potential_root`): a list or range of
/// positive numbers, each at most once (two equal values would be one cell twice).
fn numeric_solver_axis(e: &mut Errors, key: &str, v: &Value) -> Option<SolverAxis<f64>> {
    let values = axis(e, key, v)?;
    let n = e.0.len();
    for (i, x) in values.iter().enumerate() {
        if values[..i].contains(x) {
            e.push(format!("/{key}/{i}"), format!("{x} is listed twice"));
        }
    }
    (e.0.len() == n).then(|| SolverAxis {
        pointers: (0..values.len()).map(|i| format!("/{key}/{i}")).collect(),
        values,
    })
}

impl SolverAxes {
    fn parse(e: &mut Errors, map: &serde_json::Map<String, Value>) -> Option<Self> {
        let given: Vec<&str> = SOLVER_AXES
            .iter()
            .copied()
            .filter(|k| map.contains_key(*k))
            .collect();
        let models = map
            .get("model")
            .map(|v| solver_axis::<Model>(e, "model", v, "\"nsch\" or \"ch\""));
        let levels = map
            .get("level")
            .map(|v| solver_axis::<u32>(e, "level", v, "a mesh level (an integer)"));
        let conventions = map.get("line_tension_convention").map(|v| {
            solver_axis::<LineTension>(e, "line_tension_convention", v, "\"paper\" or \"physical\"")
        });
        let scales = map
            .get("line_tension_scale")
            .map(|v| numeric_solver_axis(e, "line_tension_scale", v));
        let roots = map
            .get("potential_root")
            .map(|v| numeric_solver_axis(e, "potential_root", v));
        if scales.is_some() && conventions.is_some() {
            e.push(
                "/line_tension_convention",
                "give the line tension as line_tension_scale or by its convention's name, not both",
            );
        }
        let base = solver(e, map.get("solver"), &given)?;
        let models = models
            .flatten()
            .unwrap_or_else(|| SolverAxis::solver("model", base.model));
        let levels = levels
            .flatten()
            .unwrap_or_else(|| SolverAxis::solver("level", base.level));
        let cahn = base.cahn();
        let scales = match (scales.flatten(), conventions.flatten()) {
            (Some(s), _) => s,
            (None, Some(c)) => SolverAxis {
                values: c.values.iter().map(|c| c.scale(cahn)).collect(),
                pointers: c.pointers,
            },
            (None, None) => SolverAxis::solver("line_tension_scale", base.line_tension_k()),
        };
        let roots = roots
            .flatten()
            .unwrap_or_else(|| SolverAxis::solver("potential_root", base.potential_root));
        let base = base.normalized();
        check_axis_combinations(e, &base, &models, &levels, &scales, &roots);
        let first = RunConfig {
            model: models.values[0],
            level: levels.values[0],
            line_tension_scale: scales.values[0],
            potential_root: roots.values[0],
            ..base
        };
        Some(Self {
            first,
            models: models.values,
            levels: levels.values,
            scales: scales.values,
            roots: roots.values,
        })
    }
}

/// `max_attempts`, `priority`, `max_runs` and `reuse`, each with its default.
struct Scheduling {
    max_attempts: u32,
    priority: i32,
    max_runs: usize,
    reuse: bool,
}

impl Scheduling {
    fn parse(
        e: &mut Errors,
        map: &serde_json::Map<String, Value>,
        limits: &Limits,
    ) -> Option<Self> {
        let max_attempts = match map.get("max_attempts") {
            Some(v) => integer(e, "/max_attempts", v, 1, 20).map(|x| x as u32),
            None => Some(DEFAULT_MAX_ATTEMPTS),
        };
        let priority = match map.get("priority") {
            Some(v) => integer(e, "/priority", v, -1000, 1000).map(|x| x as i32),
            None => Some(0),
        };
        let max_runs = match map.get("max_runs") {
            Some(v) => integer(e, "/max_runs", v, 1, limits.max_runs as i64).map(|x| x as usize),
            None => Some(limits.max_runs),
        };
        let reuse = match map.get("reuse") {
            Some(Value::Bool(b)) => Some(*b),
            Some(other) => {
                e.push(
                    "/reuse",
                    format!("must be true or false, got {}", type_name(other)),
                );
                None
            }
            None => Some(true),
        };
        Some(Self {
            max_attempts: max_attempts?,
            priority: priority?,
            max_runs: max_runs?,
            reuse: reuse?,
        })
    }
}

/// Refuses a product of more than `max_runs` runs, naming its factors: `sizes` holds each
/// axis's length, name, and whether it is shown only when it varies.
fn check_run_count(
    sizes: &[(usize, &str, bool)],
    max_runs: usize,
    own_limit: bool,
) -> Result<(), Vec<FieldError>> {
    let runs: usize = sizes.iter().map(|(n, _, _)| n).product();
    if runs <= max_runs {
        return Ok(());
    }
    let which = if own_limit {
        "max_runs"
    } else {
        "the server's limit"
    };
    let factors: Vec<String> = sizes
        .iter()
        .filter(|(n, _, only_if_varied)| !only_if_varied || *n > 1)
        .map(|(n, what, _)| format!("{n} {what}"))
        .collect();
    Err(vec![FieldError::new(
        "/",
        format!(
            "expands to {runs} runs ({}); {which} is {max_runs}",
            factors.join(" × ")
        ),
    )])
}

fn composition_of(
    e: &mut Errors,
    v: Option<&Value>,
    temperature_c: Option<f64>,
) -> (Option<Composition>, Option<&'static Preset>) {
    let names = || {
        composition::PRESETS
            .iter()
            .map(|p| format!("\"{}\"", p.name))
            .collect::<Vec<_>>()
            .join(" or ")
    };
    match v {
        None => {
            e.push(
                "/composition",
                format!(
                    "is required: {} or {{area_fraction, rho_lo_g_mol_a2, rho_ld_g_mol_a2}}",
                    names()
                ),
            );
            (None, None)
        }
        Some(Value::String(s)) => match composition::preset(s) {
            Some(p) => {
                let t = temperature_c.unwrap_or(p.default_temperature_c);
                match p.densities_at(t) {
                    Ok((rho_lo, rho_ld)) => (
                        Some(Composition {
                            name: p.name.to_string(),
                            temperature_c: Some(t),
                            area_fraction: p.area_fraction,
                            rho_lo_g_mol_a2: rho_lo,
                            rho_ld_g_mol_a2: rho_ld,
                        }),
                        Some(p),
                    ),
                    Err(reason) => {
                        e.push("/temperature_c", reason);
                        (None, Some(p))
                    }
                }
            }
            None => {
                e.push(
                    "/composition",
                    format!("unknown preset \"{s}\"; expected {}", names()),
                );
                (None, None)
            }
        },
        Some(Value::Object(map)) => {
            let n = e.0.len();
            for k in map.keys() {
                if !["area_fraction", "rho_lo_g_mol_a2", "rho_ld_g_mol_a2"].contains(&k.as_str()) {
                    e.push(
                        format!("/composition/{k}"),
                        "unknown field; expected area_fraction, rho_lo_g_mol_a2, rho_ld_g_mol_a2",
                    );
                }
            }
            let mut get = |k: &str| match map.get(k) {
                Some(v) => positive(e, &format!("/composition/{k}"), v),
                None => {
                    e.push(format!("/composition/{k}"), "is required");
                    None
                }
            };
            let a = get("area_fraction");
            let lo = get("rho_lo_g_mol_a2");
            let ld = get("rho_ld_g_mol_a2");
            if let Some(a) = a
                && a >= 1.0
            {
                e.push(
                    "/composition/area_fraction",
                    format!("must be in (0, 1), got {a}"),
                );
            }
            if e.0.len() != n {
                return (None, None);
            }
            (
                Some(Composition {
                    name: "explicit".into(),
                    temperature_c,
                    area_fraction: a.unwrap_or_default(),
                    rho_lo_g_mol_a2: lo.unwrap_or_default(),
                    rho_ld_g_mol_a2: ld.unwrap_or_default(),
                }),
                None,
            )
        }
        Some(other) => {
            e.push(
                "/composition",
                format!("must be {} or an object, got {}", names(), type_name(other)),
            );
            (None, None)
        }
    }
}

impl Cell {
    /// The identity of a cell: the first 16 hex digits of SHA-256 over its canonical
    /// JSON (keys sorted, shortest round-trip floats, seed excluded).
    pub fn key(&self) -> String {
        let mut v = serde_json::to_value(self).unwrap_or(Value::Null);
        if let Some(solver) = v.get_mut("solver").and_then(Value::as_object_mut) {
            solver.remove("seed");
        }
        // serde_json's Map is a BTreeMap (no `preserve_order`): keys serialize sorted.
        let canonical = v.to_string();
        let digest = Sha256::digest(canonical.as_bytes());
        digest.iter().take(8).map(|b| format!("{b:02x}")).collect()
    }

    /// The identity of a cell across sweeps: the first 16 hex digits of SHA-256 over the
    /// canonical JSON of the cell (as [`Cell::key`]: composition, viscosities, line
    /// tension and the whole solver configuration but the seed, which includes the
    /// model, level, line-tension scale and output grid) together with the solver
    /// version that computes it. Two cells with one identity give bit-identical runs per
    /// seed, so their results may be pooled and reused. Rejected: the key alone, which
    /// would reuse results across solver releases whose numbers differ.
    pub fn identity(&self, solver_version: &str) -> String {
        let mut v = serde_json::to_value(self).unwrap_or(Value::Null);
        if let Some(solver) = v.get_mut("solver").and_then(Value::as_object_mut) {
            solver.remove("seed");
        }
        let canonical = serde_json::json!({"cell": v, "solver_version": solver_version});
        let digest = Sha256::digest(canonical.to_string().as_bytes());
        digest.iter().take(8).map(|b| format!("{b:02x}")).collect()
    }

    /// The cell's parameters in words: `1:1:15, nsch, level 4, k = 1, η_lo = 3e-8 Pa·s·m,
    /// η_ld = 3e-9 Pa·s·m, σ_γ = 1.4 pN`, and `, potential root a = 0.125` when the bulk
    /// potential is not the symmetric well (two cells that differ only in it would
    /// otherwise read alike).
    pub fn label(&self) -> String {
        let n = crate::columns::number;
        let root = self.solver.potential_root;
        let potential = if root == raftsweep_contract::config::SYMMETRIC_POTENTIAL_ROOT {
            String::new()
        } else {
            format!(", potential root a = {}", n(root))
        };
        format!(
            "{}, {}, level {}, k = {}, η_lo = {} Pa·s·m, η_ld = {} Pa·s·m, σ_γ = {} pN{potential}",
            self.composition.name,
            self.solver.model.as_str(),
            self.solver.level,
            n(self.solver.line_tension_k()),
            n(self.eta_lo_pa_s_m),
            n(self.eta_ld_pa_s_m),
            n(self.line_tension_pn)
        )
    }

    /// Whether the runs of `self` and `other` with the same seed start from the same
    /// initial condition: equal area fraction, level, initial-condition kind, vesicle
    /// size and interface width (what the seeded draw of c⁰ depends on).
    pub fn shares_initial_condition(&self, other: &Cell) -> bool {
        let (a, b) = (&self.solver, &other.solver);
        a.area_fraction == b.area_fraction
            && a.level == b.level
            && a.initial_condition == b.initial_condition
            && a.diameter_um == b.diameter_um
            && a.epsilon_um == b.epsilon_um
    }

    /// The solver configuration of the run with `seed`.
    pub fn run_config(&self, seed: u64) -> RunConfig {
        let mut c = self.solver.clone();
        c.seed = seed;
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn quick() -> Value {
        json!({"name": "quick", "composition": "1:1:15", "temperature_c": 25,
               "eta_lo_pa_s_m": {"min": 1e-8, "max": 5e-8, "steps": 2}, "eta_ld_pa_s_m": [3e-9],
               "line_tension_pn": [1.4], "seeds": {"count": 3, "start": 1},
               "solver": {"model": "ch", "level": 3, "t_final_s": 1, "output_every_s": 0.25}})
    }

    #[test]
    fn the_issue_example_expands_to_two_cells_of_three_seeds() {
        let s = Sweep::parse(&quick(), &Limits::default()).unwrap();
        assert_eq!(s.eta_lo_pa_s_m, vec![1e-8, 5e-8]);
        assert_eq!(s.seeds, vec![1, 2, 3]);
        assert_eq!(s.run_count(), 6);
        let cells = s.cells();
        assert_eq!(cells.len(), 2);
        let c = cells[1].run_config(2);
        assert_eq!((c.level, c.seed, c.area_fraction), (3, 2, 0.29));
        assert_eq!((c.eta_lo_pa_s_m, c.rho_lo_g_mol_a2), (5e-8, 13.69));
        assert_ne!(cells[0].key(), cells[1].key());
        assert_eq!(cells[0].key(), s.cells()[0].key());
        assert_eq!(cells[0].key().len(), 16);
    }

    #[test]
    fn a_cells_identity_is_its_configuration_and_solver_version_not_its_sweep() {
        let a = Sweep::parse(&quick(), &Limits::default()).unwrap();
        let mut other = quick();
        other["name"] = json!("another sweep");
        other["seeds"] = json!([7, 8]);
        other["max_attempts"] = json!(5);
        other["reuse"] = json!(false);
        let b = Sweep::parse(&other, &Limits::default()).unwrap();
        assert!(a.reuse && !b.reuse);
        let (ca, cb) = (a.cells(), b.cells());
        assert_eq!(ca[0].identity("0.2.0"), cb[0].identity("0.2.0"));
        assert_ne!(ca[0].identity("0.2.0"), ca[1].identity("0.2.0"));
        assert_ne!(ca[0].identity("0.2.0"), ca[0].identity("0.2.1"));
        let mut finer = quick();
        finer["solver"]["output_every_s"] = json!(0.125);
        let f = Sweep::parse(&finer, &Limits::default()).unwrap();
        assert_ne!(f.cells()[0].identity("0.2.0"), ca[0].identity("0.2.0"));
        let mut bad = quick();
        bad["reuse"] = json!("yes");
        let e = Sweep::parse(&bad, &Limits::default()).unwrap_err();
        assert_eq!(e[0].field, "/reuse");
    }

    #[test]
    fn a_cells_label_names_a_biased_potential_and_not_the_symmetric_one() {
        let symmetric = Sweep::parse(&quick(), &Limits::default()).unwrap().cells();
        assert!(
            !symmetric[0].label().contains("potential"),
            "{}",
            symmetric[0].label()
        );
        let mut biased = quick();
        biased["solver"]["potential_root"] = json!(0.125);
        let cells = Sweep::parse(&biased, &Limits::default()).unwrap().cells();
        assert!(
            cells[0]
                .label()
                .ends_with("σ_γ = 1.4 pN, potential root a = 0.125"),
            "{}",
            cells[0].label()
        );
    }

    #[test]
    fn a_potential_root_axis_gives_one_cell_per_root_alike_with_the_solver_key() {
        let mut doc = quick();
        doc["potential_root"] = json!([0.5, 0.125, 0.875]);
        let s = Sweep::parse(&doc, &Limits::default()).unwrap();
        assert_eq!(s.potential_root, vec![0.5, 0.125, 0.875]);
        assert_eq!(s.run_count(), 2 * 3 * 3);
        let cells = s.cells();
        let roots: Vec<f64> = cells.iter().map(|c| c.solver.potential_root).collect();
        // The root varies inside the line-tension scale and outside the viscosities.
        assert_eq!(roots, vec![0.5, 0.5, 0.125, 0.125, 0.875, 0.875]);
        // A cell of the axis is the cell the solver key gives: same identity, so
        // results computed either way are reused by the other.
        let mut one = quick();
        one["solver"]["potential_root"] = json!(0.125);
        let by_key = Sweep::parse(&one, &Limits::default()).unwrap().cells();
        assert_eq!(by_key[0].identity("v"), cells[2].identity("v"));
        assert_ne!(cells[0].identity("v"), cells[2].identity("v"));

        let refused = |root: Value, solver_root: Option<f64>| {
            let mut d = quick();
            d["potential_root"] = root;
            if let Some(a) = solver_root {
                d["solver"]["potential_root"] = json!(a);
            }
            Sweep::parse(&d, &Limits::default()).unwrap_err()
        };
        let e = refused(json!([0.5, 0.99]), None);
        assert_eq!(e[0].field, "/potential_root/1", "{e:?}");
        assert!(e[0].reason.contains("middle root"), "{e:?}");
        let e = refused(json!([0.25, 0.25]), None);
        assert_eq!(
            (e[0].field.as_str(), e[0].reason.as_str()),
            ("/potential_root/1", "0.25 is listed twice")
        );
        let e = refused(json!([0.25]), Some(0.25));
        assert_eq!(e[0].field, "/solver/potential_root", "{e:?}");
        let e = refused(json!([-0.25]), None);
        assert_eq!(e[0].field, "/potential_root/0", "{e:?}");
    }

    #[test]
    fn defaults_are_the_preset_midpoints_and_ten_seeds() {
        let s = Sweep::parse(&json!({"composition": "1:2:25"}), &Limits::default()).unwrap();
        assert_eq!(s.composition.temperature_c, Some(15.0));
        assert_eq!(s.composition.area_fraction, 0.71);
        assert!((s.eta_lo_pa_s_m[0] - 6.5e-8).abs() < 1e-20);
        assert!((s.line_tension_pn[0] - 1.5).abs() < 1e-12);
        assert_eq!(s.seeds.len(), 10);
        assert_eq!(s.solver, RunConfig::default());
    }

    #[test]
    fn log_axes_end_exactly_on_their_bounds() {
        let mut doc = quick();
        doc["eta_lo_pa_s_m"] = json!({"min": 1e-9, "max": 1e-7, "steps": 3, "scale": "log"});
        let s = Sweep::parse(&doc, &Limits::default()).unwrap();
        assert_eq!(s.eta_lo_pa_s_m[0], 1e-9);
        assert!((s.eta_lo_pa_s_m[1] - 1e-8).abs() < 1e-20);
        assert_eq!(s.eta_lo_pa_s_m[2], 1e-7);
    }

    #[test]
    fn every_bad_field_is_named_at_once() {
        let doc = json!({"composition": "1:1:15", "temperature_c": 40,
            "eta_lo_pa_s_m": {"min": -1, "max": 5e-8, "steps": 2},
            "line_tension_pn": [], "seeds": [1, 1], "colour": "red",
            "solver": {"level": 12, "seed": 3, "levle": 2}});
        let errs = Sweep::parse(&doc, &Limits::default()).unwrap_err();
        let fields: Vec<&str> = errs.iter().map(|e| e.field.as_str()).collect();
        for f in [
            "/temperature_c",
            "/eta_lo_pa_s_m/min",
            "/line_tension_pn",
            "/seeds/1",
            "/colour",
            "/solver/seed",
            "/solver/levle",
        ] {
            assert!(fields.contains(&f), "{f} missing from {fields:?}");
        }
        let level = Sweep::parse(
            &json!({"composition": "1:1:15", "solver": {"level": 12}}),
            &Limits::default(),
        )
        .unwrap_err();
        assert_eq!(level[0].field, "/solver/level");
        assert!(level[0].reason.contains("1..=7"), "{}", level[0].reason);
    }

    #[test]
    fn model_level_and_convention_axes_multiply_the_cells_model_outermost() {
        let mut doc = quick();
        doc["model"] = json!(["nsch", "ch"]);
        doc["level"] = json!([2, 3]);
        let solver = doc["solver"].as_object_mut().unwrap();
        solver.remove("model");
        solver.remove("level");
        let s = Sweep::parse(&doc, &Limits::default()).unwrap();
        assert_eq!(
            (s.model.clone(), s.level.clone()),
            (vec![Model::Nsch, Model::Ch], vec![2, 3])
        );
        assert_eq!(s.line_tension_scale, vec![1.0]);
        assert_eq!(s.run_count(), 2 * 2 * 2 * 3);
        let cells = s.cells();
        assert_eq!(cells.len(), 8);
        let axes = |c: &Cell| (c.solver.model, c.solver.level, c.eta_lo_pa_s_m);
        assert_eq!(axes(&cells[0]), (Model::Nsch, 2, 1e-8));
        assert_eq!(axes(&cells[1]), (Model::Nsch, 2, 5e-8));
        assert_eq!(axes(&cells[2]), (Model::Nsch, 3, 1e-8));
        assert_eq!(axes(&cells[4]), (Model::Ch, 2, 1e-8));
        let keys: std::collections::BTreeSet<String> = cells.iter().map(Cell::key).collect();
        assert_eq!(keys.len(), 8);
        assert!(
            s.warnings
                .iter()
                .any(|w| w.contains("model `ch` has no flow"))
        );
        assert!(
            cells[0].shares_initial_condition(&cells[5]),
            "nsch/ch, level 2"
        );
        assert!(!cells[0].shares_initial_condition(&cells[2]), "level 2/3");
    }

    #[test]
    fn a_single_axis_value_is_the_solver_key_and_stored_sweeps_without_axes_still_read() {
        let mut doc = quick();
        doc["line_tension_convention"] = json!("physical");
        let s = Sweep::parse(&doc, &Limits::default()).unwrap();
        // The name is stored as its scale, 6√2/ε̂ at ε̂ = 0.02.
        assert_eq!(s.solver.line_tension_convention, None);
        assert!((s.solver.line_tension_scale - 6.0 * 2f64.sqrt() / 0.02).abs() < 1e-9);
        assert_eq!(s.run_count(), 6);
        // A sweep stored with the convention axis reads as its scales.
        let mut stored_names = serde_json::to_value(&s).unwrap();
        let map = stored_names.as_object_mut().unwrap();
        map.remove("line_tension_scale");
        map.insert("line_tension_convention".into(), json!(["physical"]));
        map["solver"]
            .as_object_mut()
            .unwrap()
            .insert("line_tension_convention".into(), json!("physical"));
        let named: Sweep = serde_json::from_value(stored_names).unwrap();
        assert_eq!(
            named.solver_axes().line_tension_scale,
            vec![s.solver.line_tension_scale]
        );
        // A scale axis multiplies the cells like the others.
        let mut doc = quick();
        doc["line_tension_scale"] = json!({"min": 1, "max": 100, "steps": 3, "scale": "log"});
        let s3 = Sweep::parse(&doc, &Limits::default()).unwrap();
        assert_eq!(s3.line_tension_scale.len(), 3);
        assert!((s3.line_tension_scale[1] - 10.0).abs() < 1e-12);
        assert_eq!(s3.run_count(), 18);
        let mut both = quick();
        both["line_tension_scale"] = json!([1, 50]);
        both["line_tension_convention"] = json!("paper");
        let errs = Sweep::parse(&both, &Limits::default()).unwrap_err();
        assert_eq!(errs[0].field, "/line_tension_convention", "{errs:?}");
        // A sweep stored before the axes existed has none of the three keys.
        let mut stored = serde_json::to_value(&s).unwrap();
        for k in SOLVER_AXES {
            stored.as_object_mut().unwrap().remove(k);
        }
        let old: Sweep = serde_json::from_value(stored).unwrap();
        assert_eq!(old.cells(), s.cells());
        assert_eq!(old.run_count(), 6);
    }

    #[test]
    fn a_sweep_carries_its_cost_and_a_run_beyond_max_wall_s_is_refused() {
        let doc = json!({"composition": "1:1:15", "line_tension_scale": [1, 50],
            "seeds": {"count": 2, "start": 1},
            "solver": {"level": 3, "t_final_s": 100}});
        let s = Sweep::parse(&doc, &Limits::default()).unwrap();
        let e = s.estimate.expect("estimated");
        let runs: Vec<_> = s
            .cells()
            .iter()
            .map(|c| raftsweep_contract::cost::estimate(&c.solver).wall_s)
            .collect();
        assert!((e.core_hours - 2.0 * runs.iter().sum::<f64>() / 3600.0).abs() < 1e-12);
        assert_eq!(e.max_run_wall_s, runs.iter().cloned().fold(0.0, f64::max));
        let doc = json!({"composition": "1:1:15",
            "solver": {"level": 5, "t_final_s": 4000, "max_wall_s": 60, "threads": 2}});
        let errs = Sweep::parse(&doc, &Limits::default()).unwrap_err();
        assert_eq!(errs.len(), 1, "{errs:?}");
        assert_eq!(errs[0].field, "/solver/max_wall_s");
        assert!(
            errs[0].reason.contains("level 5") && errs[0].reason.contains(" h on one thread"),
            "{}",
            errs[0].reason
        );
    }

    #[test]
    fn axis_values_are_checked_one_by_one_and_given_in_one_place() {
        let doc = json!({"composition": "1:1:15", "model": ["nsch", "stokes", "nsch"],
            "line_tension_convention": [], "level": [2, 3], "solver": {"level": 3}});
        let errs = Sweep::parse(&doc, &Limits::default()).unwrap_err();
        let fields: Vec<&str> = errs.iter().map(|e| e.field.as_str()).collect();
        assert_eq!(
            fields,
            [
                "/model/1",
                "/model/2",
                "/line_tension_convention",
                "/solver/level"
            ],
            "{errs:?}"
        );
        assert!(
            errs[0].reason.contains("\"nsch\" or \"ch\""),
            "{}",
            errs[0].reason
        );
        assert!(errs[3].reason.contains("as an axis"), "{}", errs[3].reason);
        // A level the solver refuses is named at its place in the axis.
        let errs = Sweep::parse(
            &json!({"composition": "1:1:15", "level": [2, 12]}),
            &Limits::default(),
        )
        .unwrap_err();
        assert_eq!(errs[0].field, "/level/1");
        assert!(errs[0].reason.contains("1..=7"), "{}", errs[0].reason);
        // The limit counts every axis.
        let errs = Sweep::parse(
            &json!({"composition": "1:1:15", "model": ["nsch", "ch"], "seeds": {"count": 6}}),
            &Limits { max_runs: 10 },
        )
        .unwrap_err();
        assert!(
            errs[0].reason.contains("12 runs (2 models × 1 η_lo"),
            "{}",
            errs[0].reason
        );
    }

    #[test]
    fn a_line_tension_scale_beyond_the_measured_costs_warns_at_level_4() {
        let spec = |composition: &str, level: u32, k: f64| {
            json!({"composition": composition, "model": ["nsch"], "level": level,
                   "line_tension_scale": [1, k], "seeds": {"count": 1},
                   "solver": {"t_final_s": 10}})
        };
        let warns = |composition, level, k| {
            Sweep::parse(&spec(composition, level, k), &Limits::default())
                .unwrap()
                .warnings
                .iter()
                .any(|w| w.starts_with("the cost estimate is measured at levels 4 and up"))
        };
        assert!(warns("1:1:15", 4, 1000.0));
        assert!(!warns("1:1:15", 4, 424.0));
        assert!(!warns("1:1:15", 3, 1000.0));
        // 1:2:25's more viscous l_o phase: Pe at k = 1000 is below the measured one.
        assert!(!warns("1:2:25", 4, 1000.0));
        assert!(warns("1:2:25", 4, 3000.0));
    }

    #[test]
    fn setting_the_temperature_warns_that_only_inertia_sees_it() {
        let s = Sweep::parse(&quick(), &Limits::default()).unwrap();
        assert!(
            s.warnings
                .iter()
                .any(|w| w.starts_with("temperature_c sets only the densities"))
        );
        let mut doc = quick();
        doc.as_object_mut().unwrap().remove("temperature_c");
        let s = Sweep::parse(&doc, &Limits::default()).unwrap();
        assert!(!s.warnings.iter().any(|w| w.contains("temperature")));
    }

    #[test]
    fn a_sweep_over_the_limit_is_refused_whole() {
        let mut doc = quick();
        doc["seeds"] = json!({"count": 6, "start": 1});
        let errs = Sweep::parse(&doc, &Limits { max_runs: 10 }).unwrap_err();
        assert_eq!(errs.len(), 1);
        assert_eq!(errs[0].field, "/");
        assert!(errs[0].reason.contains("12 runs"), "{}", errs[0].reason);
    }

    #[test]
    fn explicit_compositions_need_their_axes() {
        let doc = json!({"composition": {"area_fraction": 0.5, "rho_lo_g_mol_a2": 14.0, "rho_ld_g_mol_a2": 12.0}});
        let errs = Sweep::parse(&doc, &Limits::default()).unwrap_err();
        assert_eq!(errs.len(), 3, "{errs:?}");
    }

    #[test]
    fn the_typed_spec_serializes_to_what_parse_accepts() {
        let spec = SweepSpec {
            name: Some("t".into()),
            composition: CompositionSpec::Preset("1:1:15".into()),
            temperature_c: None,
            eta_lo_pa_s_m: Some(Axis::Range {
                min: 1e-8,
                max: 2e-8,
                steps: 2,
                scale: Scale::Linear,
            }),
            eta_ld_pa_s_m: Some(Axis::Values(vec![3e-9])),
            line_tension_pn: None,
            line_tension_scale: None,
            seeds: Some(Seeds::Range { count: 2, start: 5 }),
            model: None,
            level: None,
            line_tension_convention: None,
            potential_root: Some(Axis::Values(vec![0.5, 0.125])),
            solver: Some(json!({"level": 2})),
            max_attempts: Some(2),
            priority: None,
            max_runs: None,
            reuse: None,
        };
        let s = Sweep::parse(&serde_json::to_value(&spec).unwrap(), &Limits::default()).unwrap();
        assert_eq!(
            (s.run_count(), s.seeds.clone(), s.max_attempts),
            (8, vec![5, 6], 2)
        );
    }

    #[test]
    fn every_example_sweep_is_valid() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
        let mut n = 0;
        let entries = std::fs::read_dir(&dir)
            .unwrap()
            .chain(std::fs::read_dir(dir.join("studies")).unwrap());
        for entry in entries {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "json") {
                let doc: Value =
                    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
                let s = Sweep::parse(&doc, &Limits::default())
                    .unwrap_or_else(|e| panic!("{}: {e:?}", path.display()));
                // Some examples are single runs (the integrator and lag-limit checks), so
                // the check is that the spec expands to runs, one per cell and seed.
                assert!(s.run_count() >= 1, "{}", path.display());
                assert_eq!(
                    s.run_count(),
                    s.cells().len() * s.seeds.len(),
                    "{}",
                    path.display()
                );
                n += 1;
            }
        }
        assert_eq!(
            n, 30,
            "quick, the two CH studies, the two NSCH studies, the flow-effect studies (two, their ch cells run first, the level-5 subsets and three more 1:2:25 seeds, three level-3 scans), the line-tension scans (two at level 3, two at level 4, the level-4 ones with seed 1 only of both compositions, and 1:1:15's seeds 2-3, all cells and the ch cells alone), the potential roots of 1:2:25, the level-5 seed-1 integrator checks of both compositions and 1:2:25's at a tenth of the tolerance, the three lag-limit runs"
        );
    }
}
