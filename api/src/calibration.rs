//! Calibrations: a search for the parameters that make the model reproduce measurements.
//!
//! A calibration holds a base sweep specification (one cell once its free parameters
//! are set), the free parameters with bounds and scale, the seeds per evaluated point,
//! a budget and the target (observed values by time, optionally maximum speeds). The
//! server proposes points; each point is an ordinary sweep of one cell × the seeds (one
//! per composition when `compositions` lists several), run by the ordinary workers,
//! and scored against the target when it is done (docs/calibration.md). This module is the wire contract: the specification as a user
//! writes it, its validation with field-level errors, and the views the server returns.

use crate::FieldError;
pub use crate::spec::{CompositionSpec, Scale};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

/// Most free parameters of one calibration.
pub const MAX_FREE: usize = 5;
/// Most points one calibration may evaluate (its budget, extensions included).
pub const MAX_POINTS: u32 = 500;
/// Fewest seeds per point: with two, the fair CRPS of any observation between the two
/// values is exactly 0, so points tie at J = 0 whatever their spread.
pub const MIN_SEEDS_PER_POINT: u32 = 3;
/// Most seeds per point.
pub const MAX_SEEDS_PER_POINT: u32 = 50;
/// Most points in flight at once.
pub const MAX_BATCH: u32 = 32;
/// Most target observations and target speeds.
pub const MAX_TARGETS: usize = 10_000;
/// Longest name.
pub const MAX_NAME: usize = 200;
/// Most compositions one calibration evaluates each point on.
pub const MAX_COMPOSITIONS: usize = 4;
/// Most sweeps whose observations make the target.
pub const MAX_TARGET_SWEEPS: usize = 16;

/// Most points of a calibration's given start.
pub const MAX_START: usize = 64;

/// Most target orderings of a calibration.
pub const MAX_ORDERINGS: usize = 6;

/// A parameter a calibration may vary, by the name sweeps and cells use for it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum FreeName {
    /// The line-tension scale k (Σ = k·σ_γ/R).
    LineTensionScale,
    /// The lateral diffusivity D in cm²/s (the solver's `diffusivity_cm2_s`).
    DiffusivityCm2S,
    EtaLoPaSM,
    EtaLdPaSM,
    LineTensionPn,
}

impl FreeName {
    pub const ALL: [FreeName; 5] = [
        FreeName::LineTensionScale,
        FreeName::DiffusivityCm2S,
        FreeName::EtaLoPaSM,
        FreeName::EtaLdPaSM,
        FreeName::LineTensionPn,
    ];

    /// The field name (as in sweeps, cells and CSV columns).
    pub fn as_str(self) -> &'static str {
        match self {
            FreeName::LineTensionScale => "line_tension_scale",
            FreeName::DiffusivityCm2S => "diffusivity_cm2_s",
            FreeName::EtaLoPaSM => "eta_lo_pa_s_m",
            FreeName::EtaLdPaSM => "eta_ld_pa_s_m",
            FreeName::LineTensionPn => "line_tension_pn",
        }
    }

    /// Sets this parameter to `value` in a sweep specification: an axis of one value,
    /// or the solver's key for D.
    fn set(self, spec: &mut serde_json::Map<String, Value>, value: f64) {
        match self {
            FreeName::DiffusivityCm2S => {
                let solver = spec
                    .entry("solver")
                    .or_insert_with(|| Value::Object(Default::default()));
                if !solver.is_object() {
                    *solver = Value::Object(Default::default());
                }
                if let Some(s) = solver.as_object_mut() {
                    s.insert(self.as_str().into(), json!(value));
                }
            }
            FreeName::LineTensionScale => {
                spec.remove("line_tension_convention");
                spec.insert(self.as_str().into(), json!([value]));
            }
            _ => {
                spec.insert(self.as_str().into(), json!([value]));
            }
        }
    }
}

/// One free parameter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FreeParam {
    pub param: FreeName,
    pub min: f64,
    pub max: f64,
    /// `log` (the default: these parameters span decades) or `linear`.
    #[serde(default = "log_scale")]
    pub scale: Scale,
}

fn log_scale() -> Scale {
    Scale::Log
}

/// What a calibration may spend: points, estimated core-hours, or both (whichever is
/// reached first).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Budget {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub points: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub core_hours: Option<f64>,
}

/// A measured value at a time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TargetValue {
    pub t_s: f64,
    pub value: f64,
    /// The composition it was measured on (a preset name, as in `compositions`):
    /// required when the calibration has several; an observation taken from a sweep
    /// carries that sweep's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub composition: Option<String>,
}

/// A measured maximum speed at a time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TargetSpeed {
    pub t_s: f64,
    pub max_speed_um_s: f64,
    /// The composition it was measured on, as for [`TargetValue::composition`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub composition: Option<String>,
}

/// A measured ordering of two compositions: `lower`'s seeds should have the smaller
/// time average of the observed metric over [from_s, to_s] (e.g. fewer domains over the
/// microscopy window). Scored by the discordance of the two compositions' seeds (0 when
/// every seed of `lower` is below every seed of `higher`, ½ when they cannot be told
/// apart, 1 when reversed).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TargetOrdering {
    /// The composition expected lower (a name from `compositions`).
    pub lower: String,
    /// The composition expected higher.
    pub higher: String,
    pub from_s: f64,
    pub to_s: f64,
}

/// What the points are scored against: a sweep's stored observations of `metric`
/// (optionally one cell's), values given here, or both; and optionally target speeds.
/// The values are copied into the calibration when it is created, so later edits of the
/// sweep's observations do not change its objective half-way.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TargetSpec {
    /// The observed metric (default `domain_count`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub metric: Option<String>,
    /// Take the observations of this sweep.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep_id: Option<i64>,
    /// Take the observations of these sweeps too (one per composition, say); each
    /// observation is tagged with its sweep's composition.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sweep_ids: Vec<i64>,
    /// Only the observations of this cell of that sweep (and those of no cell).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cell_id: Option<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub observations: Vec<TargetValue>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub speeds: Vec<TargetSpeed>,
    /// Weight of the speed term against the counts' CRPS (default 1: a factor e in
    /// every speed costs as much as one domain of CRPS).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_weight: Option<f64>,
    /// How the seeds' speeds at a target time are scored (default `squared_log`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_score: Option<SpeedScore>,
    /// Orderings of two compositions (needs `compositions`, at most 6).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub orderings: Vec<TargetOrdering>,
    /// Weight of the orderings' mean discordance (default 1: a reversed ordering costs
    /// as much as one domain of CRPS).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ordering_weight: Option<f64>,
}

/// How the seeds' maximum speeds at a target time are scored against the measured one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SpeedScore {
    /// The seeds' mean of (ln v/v_obs)²: a seed a factor e off costs 1.
    #[default]
    SquaredLog,
    /// The fair CRPS of the seeds' ln v against ln v_obs: linear in a seed's distance
    /// and crediting the seeds' spread, so one seed caught in a merger does not decide
    /// a point.
    CrpsLog,
}

/// `POST /calibrations`: a calibration as a user writes it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrationSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// A sweep specification of one cell once the free parameters are set (its own
    /// axes for them, and its seeds, are replaced).
    #[schema(value_type = Object)]
    pub base: Value,
    /// Evaluate every point on each of these compositions (one sweep each, the base with
    /// its `composition` set; presets keep their own viscosity defaults), scoring each
    /// composition's observations against its own cell. Omitted: the base's composition.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub compositions: Vec<CompositionSpec>,
    pub free: Vec<FreeParam>,
    /// Points to evaluate first, each the free parameters' values in the order of
    /// `free` (at most 64, inside the bounds, counted in the budget): candidates the user
    /// already has, or another calibration's points to score them again under another
    /// target, their runs then served from the stored ones. The space-filling start
    /// follows for as many of its points as remain.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub start: Vec<Vec<f64>>,
    /// Seeds per evaluated point (3 to 50, default 5): the seed noise of the objective
    /// is estimated from them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seeds_per_point: Option<u32>,
    /// The first seed of every point (default 1): points share seeds, so their
    /// differences are paired.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_seed: Option<u64>,
    pub budget: Budget,
    /// Points evaluated at once (1 to 32, default 4): enough to keep the workers busy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub batch: Option<u32>,
    pub target: TargetSpec,
    /// The optimizer's random seed (default 1): equal specs propose equal points.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

/// A validated calibration: every default filled in, the target resolved to values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Calibration {
    pub name: String,
    #[schema(value_type = Object)]
    pub base: Value,
    /// The compositions each point is evaluated on (empty: the base's one).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub compositions: Vec<CompositionSpec>,
    pub free: Vec<FreeParam>,
    /// The points evaluated first (empty: the space-filling start alone).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub start: Vec<Vec<f64>>,
    pub seeds_per_point: u32,
    pub first_seed: u64,
    pub budget: Budget,
    pub batch: u32,
    pub metric: String,
    /// The target values (from the sweep named, then those given).
    pub observations: Vec<TargetValue>,
    pub speeds: Vec<TargetSpeed>,
    pub speed_weight: f64,
    /// How a target speed is scored (stored calibrations from before the choice read as
    /// `squared_log`, the only score they had).
    #[serde(default)]
    pub speed_score: SpeedScore,
    /// The target orderings of two compositions.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub orderings: Vec<TargetOrdering>,
    /// Weight of the orderings' term (1 when not given; stored calibrations before
    /// orderings existed read as 1 and have none).
    #[serde(default = "one")]
    pub ordering_weight: f64,
    /// Where the observations came from, if a sweep (the first of `target_sweep_ids`).
    pub target_sweep_id: Option<i64>,
    /// Every sweep the observations came from.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub target_sweep_ids: Vec<i64>,
    pub seed: u64,
}

fn one() -> f64 {
    1.0
}

/// A (t_s, value) pair of a target.
pub type TimeValue = (f64, f64);

/// The name a composition is known by in targets and sweep names: the preset's, or
/// `explicit`.
pub fn composition_label(c: &CompositionSpec) -> String {
    match c {
        CompositionSpec::Preset(name) => name.clone(),
        CompositionSpec::Explicit { .. } => "explicit".into(),
    }
}

impl Calibration {
    /// The sweep specifications of the point `x` (one value per free parameter, in the
    /// order of `free`), one per composition: the base with each free parameter set, the
    /// seeds replaced and, with `compositions`, its composition set.
    pub fn point_specs(&self, index: u32, x: &[f64]) -> Vec<Value> {
        let mut spec = self.base.as_object().cloned().unwrap_or_default();
        for (p, &v) in self.free.iter().zip(x) {
            p.param.set(&mut spec, v);
        }
        spec.insert(
            "seeds".into(),
            json!({"count": self.seeds_per_point, "start": self.first_seed}),
        );
        let name = format!("{} · point {}", self.name, index + 1);
        if self.compositions.is_empty() {
            spec.insert("name".into(), json!(name));
            return vec![Value::Object(spec)];
        }
        self.compositions
            .iter()
            .map(|c| {
                let mut s = spec.clone();
                s.insert("composition".into(), json!(c));
                s.insert(
                    "name".into(),
                    json!(format!("{name} · {}", composition_label(c))),
                );
                Value::Object(s)
            })
            .collect()
    }

    /// The sweeps the target's observations came from (a calibration stored before
    /// `target_sweep_ids` existed has only `target_sweep_id`).
    pub fn target_sweeps(&self) -> Vec<i64> {
        if self.target_sweep_ids.is_empty() {
            self.target_sweep_id.into_iter().collect()
        } else {
            self.target_sweep_ids.clone()
        }
    }

    /// The composition of each of a point's sweeps, by the name targets use; `None` for
    /// a calibration on its base's composition, whose every target belongs to it.
    pub fn composition_labels(&self) -> Vec<Option<String>> {
        if self.compositions.is_empty() {
            return vec![None];
        }
        self.compositions
            .iter()
            .map(|c| Some(composition_label(c)))
            .collect()
    }

    /// The target of the point's sweep `part` (in the order of
    /// [`Calibration::composition_labels`]): its composition's observations and speeds.
    pub fn target_of(&self, part: usize) -> (Vec<TimeValue>, Vec<TimeValue>) {
        let labels = self.composition_labels();
        let want = labels.get(part).cloned().flatten();
        let mine = |c: &Option<String>| want.is_none() || c == &want;
        (
            self.observations
                .iter()
                .filter(|o| mine(&o.composition))
                .map(|o| (o.t_s, o.value))
                .collect(),
            self.speeds
                .iter()
                .filter(|s| mine(&s.composition))
                .map(|s| (s.t_s, s.max_speed_um_s))
                .collect(),
        )
    }

    /// The target orderings as (lower part, higher part, from_s, to_s), the parts in the
    /// order of [`Calibration::composition_labels`]; an ordering naming a composition
    /// that is not listed (refused at creation) is left out.
    pub fn ordering_parts(&self) -> Vec<(usize, usize, f64, f64)> {
        let labels = self.composition_labels();
        let part = |name: &str| labels.iter().position(|l| l.as_deref() == Some(name));
        self.orderings
            .iter()
            .filter_map(|o| Some((part(&o.lower)?, part(&o.higher)?, o.from_s, o.to_s)))
            .collect()
    }

    /// The point at the middle of the box (log-middle on log scales), to check the base.
    pub fn centre(&self) -> Vec<f64> {
        self.free
            .iter()
            .map(|p| match p.scale {
                Scale::Log => (p.min * p.max).sqrt(),
                Scale::Linear => 0.5 * (p.min + p.max),
            })
            .collect()
    }
}

impl CalibrationSpec {
    /// The sweeps the target's observations come from: `sweep_id`, then `sweep_ids`,
    /// each once.
    pub fn target_sweeps(&self) -> Vec<i64> {
        let mut out: Vec<i64> = Vec::new();
        for id in self.target.sweep_id.iter().chain(&self.target.sweep_ids) {
            if !out.contains(id) {
                out.push(*id);
            }
        }
        out
    }

    /// The names targets give the compositions (`compositions`' labels; empty for the
    /// base's one).
    pub fn composition_labels(&self) -> Vec<String> {
        self.compositions.iter().map(composition_label).collect()
    }

    /// Checks every field but the base's sweep validity (the server checks that with
    /// its sweep limits on [`Calibration::point_specs`]) and the target sweep's existence;
    /// `from_sweep` holds the target sweeps' observations of the metric (tagged with
    /// their sweep's composition when the calibration lists compositions).
    pub fn validate(self, from_sweep: Vec<TargetValue>) -> Result<Calibration, Vec<FieldError>> {
        let mut e = Vec::new();
        let name = self.name.clone().unwrap_or_else(|| "calibration".into());
        if name.is_empty() || name.chars().count() > MAX_NAME || name.chars().any(char::is_control)
        {
            e.push(FieldError::new(
                "/name",
                "must be 1 to 200 characters without control characters",
            ));
        }
        if !self.base.is_object() {
            e.push(FieldError::new(
                "/base",
                "must be a sweep specification (an object)",
            ));
        } else if self.base.get("seeds").is_some() {
            e.push(FieldError::new(
                "/base/seeds",
                "is set by the calibration (seeds_per_point, first_seed); remove it",
            ));
        }
        let labels = self.composition_labels();
        if !self.compositions.is_empty() {
            if self.base.get("composition").is_some() {
                e.push(FieldError::new(
                    "/base/composition",
                    "is set by /compositions: give the compositions in one place",
                ));
            }
            if self.compositions.len() > MAX_COMPOSITIONS {
                e.push(FieldError::new(
                    "/compositions",
                    format!(
                        "at most {MAX_COMPOSITIONS} compositions, got {}",
                        self.compositions.len()
                    ),
                ));
            }
            for (i, c) in self.compositions.iter().enumerate() {
                if self.compositions.len() > 1 && matches!(c, CompositionSpec::Explicit { .. }) {
                    e.push(FieldError::new(
                        format!("/compositions/{i}"),
                        "must be a preset name when there are several compositions, so that each target can name its own",
                    ));
                } else if labels[..i].contains(&labels[i]) {
                    e.push(FieldError::new(
                        format!("/compositions/{i}"),
                        format!("{} is listed twice", labels[i]),
                    ));
                }
            }
        }
        let tagged = |at: String, c: &Option<String>, e: &mut Vec<FieldError>| {
            match c {
            None if labels.len() > 1 => e.push(FieldError::new(
                format!("{at}/composition"),
                format!(
                    "is required with several compositions: one of {}",
                    labels.join(", ")
                ),
            )),
            Some(c) if !labels.is_empty() && !labels.contains(c) => {
                e.push(FieldError::new(
                    format!("{at}/composition"),
                    format!("{c:?} is not one of the compositions {}", labels.join(", ")),
                ))
            }
            Some(_) if labels.is_empty() => e.push(FieldError::new(
                format!("{at}/composition"),
                "names a composition, but the calibration has no /compositions list: every target is the base's",
            )),
            _ => {}
        }
        };
        for (i, o) in self.target.observations.iter().enumerate() {
            tagged(format!("/target/observations/{i}"), &o.composition, &mut e);
        }
        for (i, s) in self.target.speeds.iter().enumerate() {
            tagged(format!("/target/speeds/{i}"), &s.composition, &mut e);
        }
        let sweeps = self.target_sweeps();
        if sweeps.len() > MAX_TARGET_SWEEPS {
            e.push(FieldError::new(
                "/target/sweep_ids",
                format!("at most {MAX_TARGET_SWEEPS} sweeps"),
            ));
        }
        if self.target.cell_id.is_some() && sweeps.len() > 1 {
            e.push(FieldError::new(
                "/target/cell_id",
                "needs exactly one target sweep",
            ));
        }
        if self.free.is_empty() || self.free.len() > MAX_FREE {
            e.push(FieldError::new(
                "/free",
                format!(
                    "must list 1 to {MAX_FREE} parameters, got {}",
                    self.free.len()
                ),
            ));
        }
        for (i, p) in self.free.iter().enumerate() {
            let at = format!("/free/{i}");
            if self.free[..i].iter().any(|q| q.param == p.param) {
                e.push(FieldError::new(
                    format!("{at}/param"),
                    format!("{} is listed twice", p.param.as_str()),
                ));
            }
            if !(p.min.is_finite() && p.max.is_finite() && p.min < p.max) {
                e.push(FieldError::new(
                    format!("{at}/max"),
                    format!("must be finite with min < max, got [{}, {}]", p.min, p.max),
                ));
            } else if p.scale == Scale::Log && !(p.min > 0.0) {
                e.push(FieldError::new(
                    format!("{at}/min"),
                    format!("must be positive on a log scale, got {}", p.min),
                ));
            }
        }
        if self.start.len() > MAX_START {
            e.push(FieldError::new(
                "/start",
                format!("at most {MAX_START} points, got {}", self.start.len()),
            ));
        } else {
            for (i, x) in self.start.iter().enumerate() {
                if x.len() != self.free.len() {
                    e.push(FieldError::new(
                        format!("/start/{i}"),
                        format!(
                            "needs one value per free parameter ({}), got {}",
                            self.free.len(),
                            x.len()
                        ),
                    ));
                    continue;
                }
                for (j, (v, p)) in x.iter().zip(&self.free).enumerate() {
                    if !(v.is_finite() && p.min <= *v && *v <= p.max) {
                        e.push(FieldError::new(
                            format!("/start/{i}/{j}"),
                            format!(
                                "{} must lie in [{}, {}], got {v}",
                                p.param.as_str(),
                                p.min,
                                p.max
                            ),
                        ));
                    }
                }
            }
        }
        if let Some(points) = self.budget.points
            && self.start.len() > points as usize
        {
            e.push(FieldError::new(
                "/start",
                format!(
                    "{} points do not fit the budget of {points}",
                    self.start.len()
                ),
            ));
        }
        let seeds = self.seeds_per_point.unwrap_or(5);
        if !(MIN_SEEDS_PER_POINT..=MAX_SEEDS_PER_POINT).contains(&seeds) {
            e.push(FieldError::new(
                "/seeds_per_point",
                format!(
                    "must be {MIN_SEEDS_PER_POINT} to {MAX_SEEDS_PER_POINT} (with two seeds the fair CRPS is 0 for every observation between them), got {seeds}"
                ),
            ));
        }
        let first_seed = self.first_seed.unwrap_or(1);
        if first_seed == 0 || first_seed > u64::from(u32::MAX) {
            e.push(FieldError::new("/first_seed", "must be 1 to 4294967295"));
        }
        let batch = self.batch.unwrap_or(4);
        if !(1..=MAX_BATCH).contains(&batch) {
            e.push(FieldError::new(
                "/batch",
                format!("must be 1 to {MAX_BATCH}, got {batch}"),
            ));
        }
        check_budget(&self.budget, "/budget", &mut e);
        let t = &self.target;
        let metric = t.metric.clone().unwrap_or_else(|| "domain_count".into());
        if !crate::columns::metrics().contains(&metric.as_str()) {
            e.push(FieldError::new(
                "/target/metric",
                format!(
                    "unknown metric {metric:?}; one of {}",
                    crate::columns::metrics().join(", ")
                ),
            ));
        }
        if t.cell_id.is_some() && sweeps.is_empty() {
            e.push(FieldError::new("/target/cell_id", "needs /target/sweep_id"));
        }
        for (i, o) in t.observations.iter().enumerate() {
            if !(o.t_s.is_finite() && o.t_s >= 0.0 && o.value.is_finite()) {
                e.push(FieldError::new(
                    format!("/target/observations/{i}"),
                    "needs a finite t_s ≥ 0 and a finite value",
                ));
            }
        }
        for (i, s) in t.speeds.iter().enumerate() {
            let positive = s.max_speed_um_s.is_finite() && s.max_speed_um_s > 0.0;
            if !(s.t_s.is_finite() && s.t_s >= 0.0 && positive) {
                e.push(FieldError::new(
                    format!("/target/speeds/{i}"),
                    "needs a finite t_s ≥ 0 and a positive max_speed_um_s",
                ));
            }
        }
        let speed_weight = t.speed_weight.unwrap_or(1.0);
        if !(speed_weight.is_finite() && speed_weight >= 0.0) {
            e.push(FieldError::new(
                "/target/speed_weight",
                format!("must be finite and ≥ 0, got {speed_weight}"),
            ));
        }
        let ordering_weight = t.ordering_weight.unwrap_or(1.0);
        if !(ordering_weight.is_finite() && ordering_weight >= 0.0) {
            e.push(FieldError::new(
                "/target/ordering_weight",
                format!("must be finite and ≥ 0, got {ordering_weight}"),
            ));
        }
        if t.orderings.len() > MAX_ORDERINGS {
            e.push(FieldError::new(
                "/target/orderings",
                format!(
                    "at most {MAX_ORDERINGS} orderings, got {}",
                    t.orderings.len()
                ),
            ));
        }
        let t_final = self
            .base
            .pointer("/solver/t_final_s")
            .and_then(Value::as_f64);
        for (i, o) in t.orderings.iter().enumerate() {
            let at = format!("/target/orderings/{i}");
            if labels.len() < 2 {
                e.push(FieldError::new(
                    at,
                    "compares two compositions: list them in /compositions",
                ));
                continue;
            }
            for (field, name) in [("lower", &o.lower), ("higher", &o.higher)] {
                if !labels.contains(name) {
                    e.push(FieldError::new(
                        format!("{at}/{field}"),
                        format!(
                            "{name:?} is not one of the compositions {}",
                            labels.join(", ")
                        ),
                    ));
                }
            }
            if o.lower == o.higher {
                e.push(FieldError::new(
                    format!("{at}/higher"),
                    "must differ from lower",
                ));
            }
            if !(o.from_s.is_finite() && o.to_s.is_finite() && o.from_s >= 0.0 && o.from_s < o.to_s)
            {
                e.push(FieldError::new(
                    format!("{at}/to_s"),
                    format!(
                        "needs finite 0 ≤ from_s < to_s, got [{}, {}]",
                        o.from_s, o.to_s
                    ),
                ));
            } else if let Some(tf) = t_final
                && o.to_s > tf
            {
                e.push(FieldError::new(
                    format!("{at}/to_s"),
                    format!(
                        "{} is after the runs' end, /base/solver/t_final_s = {tf}",
                        o.to_s
                    ),
                ));
            }
        }
        let mut observations = from_sweep;
        observations.extend(t.observations.iter().cloned());
        if observations.len() + t.speeds.len() > MAX_TARGETS {
            e.push(FieldError::new(
                "/target",
                format!("at most {MAX_TARGETS} observations and speeds"),
            ));
        }
        if observations.is_empty() && t.speeds.is_empty() && t.orderings.is_empty() {
            e.push(FieldError::new(
                "/target",
                "has nothing to compare with: give observations (here or through sweep_id), speeds or orderings",
            ));
        }
        if !e.is_empty() {
            return Err(e);
        }
        Ok(Calibration {
            name,
            base: self.base,
            compositions: self.compositions,
            free: self.free,
            start: self.start,
            seeds_per_point: seeds,
            first_seed,
            budget: self.budget,
            batch,
            metric,
            observations,
            speeds: t.speeds.clone(),
            speed_weight,
            speed_score: t.speed_score.unwrap_or_default(),
            orderings: t.orderings.clone(),
            ordering_weight,
            target_sweep_id: sweeps.first().copied(),
            target_sweep_ids: sweeps,
            seed: self.seed.unwrap_or(1),
        })
    }
}

/// Checks a budget (a calibration's, or a new one for an extension).
pub fn check_budget(b: &Budget, at: &str, e: &mut Vec<FieldError>) {
    if b.points.is_none() && b.core_hours.is_none() {
        let whole = if at.is_empty() { "/" } else { at };
        e.push(FieldError::new(whole, "needs points, core_hours or both"));
    }
    if let Some(p) = b.points
        && !(1..=MAX_POINTS).contains(&p)
    {
        e.push(FieldError::new(
            format!("{at}/points"),
            format!("must be 1 to {MAX_POINTS}, got {p}"),
        ));
    }
    if let Some(h) = b.core_hours
        && !(h.is_finite() && h > 0.0 && h <= 1e6)
    {
        e.push(FieldError::new(
            format!("{at}/core_hours"),
            format!("must be positive and at most 1e6, got {h}"),
        ));
    }
}

/// The state of a calibration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum CalibrationState {
    /// Proposing and evaluating points.
    Running,
    /// No new points; the points' sweeps are paused.
    Paused,
    /// Stopped for good; the points' unfinished sweeps are cancelled.
    Cancelled,
    /// The budget is spent and every point evaluated.
    Completed,
}

impl CalibrationState {
    pub fn as_str(self) -> &'static str {
        match self {
            CalibrationState::Running => "running",
            CalibrationState::Paused => "paused",
            CalibrationState::Cancelled => "cancelled",
            CalibrationState::Completed => "completed",
        }
    }
}

impl TryFrom<String> for CalibrationState {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        Ok(match s.as_str() {
            "running" => CalibrationState::Running,
            "paused" => CalibrationState::Paused,
            "cancelled" => CalibrationState::Cancelled,
            "completed" => CalibrationState::Completed,
            _ => return Err(format!("unknown calibration state {s:?}")),
        })
    }
}

/// One evaluated (or pending) point.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CalibrationPoint {
    /// 1-based, in the order proposed.
    pub index: u32,
    /// The first composition's sweep.
    pub sweep_id: i64,
    /// Every sweep of the point, one per composition in the order of `compositions`
    /// (just `sweep_id` for a calibration on one composition).
    #[serde(default)]
    pub sweep_ids: Vec<i64>,
    /// The free parameters' values, in the order of `free`.
    pub x: Vec<f64>,
    /// `pending` (its sweep runs), `evaluated`, `failed` (nothing could be compared: no
    /// seed reached an observation's time), or `cancelled` (its sweep was cancelled
    /// before any seed was scored).
    pub state: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub objective: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub std_error: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crps: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_term: Option<f64>,
    /// The mean discordance of the target orderings, before its weight.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ordering_term: Option<f64>,
    /// Observations inside the seeds' [min, max] over the observations compared.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fraction_inside: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seeds: Option<u64>,
    /// Whether the point is in the confidence region.
    pub in_region: bool,
}

/// The points the seed noise cannot tell from the best, and their parameter ranges.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ConfidenceRegion {
    /// The rule, in words.
    pub rule: String,
    /// Indices of the member points.
    pub members: Vec<u32>,
    /// Per free parameter, the members' smallest and largest value.
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
}

/// Points issued, evaluated, in flight; budget spent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CalibrationProgress {
    pub issued: u32,
    pub evaluated: u32,
    pub failed: u32,
    pub pending: u32,
    /// Estimated core-hours of the runs the issued points queued (runs served from
    /// stored results cost none): what a `core_hours` budget is spent by.
    pub core_hours_issued: f64,
}

/// `GET /calibrations/{id}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CalibrationView {
    pub id: i64,
    pub name: String,
    pub state: CalibrationState,
    pub created_at: String,
    pub updated_at: String,
    pub calibration: Calibration,
    pub progress: CalibrationProgress,
    /// The objective, in words.
    pub objective: String,
    pub points: Vec<CalibrationPoint>,
    /// The index of the point with the lowest objective.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub region: Option<ConfidenceRegion>,
    /// Why the calibration is not proposing, when it is running and cannot.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// One row of `GET /calibrations`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CalibrationSummary {
    pub id: i64,
    pub name: String,
    pub state: CalibrationState,
    pub created_at: String,
    pub free: Vec<FreeName>,
    pub budget: Budget,
    pub progress: CalibrationProgress,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_x: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_objective: Option<f64>,
}

/// `GET /calibrations`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CalibrationList {
    pub calibrations: Vec<CalibrationSummary>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fields a refused spec names.
    fn refused_fields(s: CalibrationSpec) -> Vec<String> {
        s.validate(vec![])
            .unwrap_err()
            .into_iter()
            .map(|e| e.field)
            .collect()
    }

    /// Asserts that every field of `want` is among the refusal's `fields`.
    fn assert_names(fields: &[String], want: &[&str]) {
        for w in want {
            assert!(fields.iter().any(|x| x == w), "{w} missing from {fields:?}");
        }
    }

    fn spec() -> CalibrationSpec {
        serde_json::from_value(json!({
            "base": {"composition": "1:1:15", "solver": {"level": 2, "t_final_s": 10}},
            "free": [
                {"param": "line_tension_scale", "min": 1, "max": 424},
                {"param": "diffusivity_cm2_s", "min": 1e-6, "max": 1e-4, "scale": "log"}
            ],
            "budget": {"points": 40},
            "target": {"observations": [{"t_s": 5, "value": 12}]}
        }))
        .unwrap()
    }

    #[test]
    fn the_speed_score_defaults_to_the_squared_log_also_for_stored_calibrations() {
        let c = spec().validate(vec![]).unwrap();
        assert_eq!(c.speed_score, SpeedScore::SquaredLog);
        let mut s = spec();
        s.target.speed_score = Some(SpeedScore::CrpsLog);
        let crps = s.validate(vec![]).unwrap();
        assert_eq!(crps.speed_score, SpeedScore::CrpsLog);
        assert_eq!(
            serde_json::to_value(&crps).unwrap()["speed_score"],
            json!("crps_log")
        );
        // A calibration stored before the choice existed has no field: the squared log.
        let mut stored = serde_json::to_value(&c).unwrap();
        stored.as_object_mut().unwrap().remove("speed_score");
        let read: Calibration = serde_json::from_value(stored).unwrap();
        assert_eq!(read.speed_score, SpeedScore::SquaredLog);
        let unknown: Result<TargetSpec, _> =
            serde_json::from_value(json!({"speed_score": "absolute"}));
        assert!(unknown.unwrap_err().to_string().contains("unknown variant"));
    }

    #[test]
    fn a_start_gives_one_value_per_free_parameter_inside_the_bounds_and_the_budget() {
        let mut s = spec();
        s.start = vec![vec![10.0, 1e-5], vec![424.0, 1e-6]];
        assert_eq!(s.clone().validate(vec![]).unwrap().start, s.start);
        let mut bad = s.clone();
        bad.start = vec![vec![10.0], vec![0.5, 1e-5], vec![10.0, f64::NAN]];
        assert_names(
            &refused_fields(bad),
            &["/start/0", "/start/1/0", "/start/2/1"],
        );
        let mut over = s.clone();
        over.budget.points = Some(1);
        assert_names(&refused_fields(over), &["/start"]);
        let mut many = s;
        many.start = vec![vec![10.0, 1e-5]; MAX_START + 1];
        many.budget.points = Some(100);
        assert_names(&refused_fields(many), &["/start"]);
    }

    #[test]
    fn a_point_sets_its_parameters_and_the_seeds_in_the_base() {
        let c = spec().validate(vec![]).unwrap();
        assert_eq!(
            (c.seeds_per_point, c.batch, c.metric.as_str()),
            (5, 4, "domain_count")
        );
        let specs = c.point_specs(2, &[10.0, 2e-5]);
        assert_eq!(specs.len(), 1);
        let p = &specs[0];
        assert_eq!(p["line_tension_scale"], json!([10.0]));
        assert_eq!(p["solver"]["diffusivity_cm2_s"], json!(2e-5));
        assert_eq!(p["solver"]["level"], json!(2));
        assert_eq!(p["seeds"], json!({"count": 5, "start": 1}));
        assert_eq!(p["name"], json!("calibration · point 3"));
        let centre = c.centre();
        assert!((centre[0] - 424f64.sqrt()).abs() < 1e-12 && (centre[1] - 1e-5).abs() < 1e-18);
    }

    #[test]
    fn bad_fields_are_named() {
        let mut s = spec();
        s.free[1].min = 0.0;
        s.free.push(s.free[0].clone());
        s.seeds_per_point = Some(1);
        s.budget = Budget::default();
        s.target = TargetSpec::default();
        assert_names(
            &refused_fields(s),
            &[
                "/free/1/min",
                "/free/2/param",
                "/seeds_per_point",
                "/budget",
                "/target",
            ],
        );
        let unknown: Result<CalibrationSpec, _> = serde_json::from_value(
            json!({"base": {}, "free": [{"param": "viscosity", "min": 1, "max": 2}], "budget": {"points": 1}, "target": {}}),
        );
        assert!(unknown.unwrap_err().to_string().contains("unknown variant"));
    }

    #[test]
    fn several_compositions_give_one_sweep_each_and_every_target_names_its_own() {
        let mut s = spec();
        s.base.as_object_mut().unwrap().remove("composition");
        s.compositions = vec![
            CompositionSpec::Preset("1:1:15".into()),
            CompositionSpec::Preset("1:2:25".into()),
        ];
        s.target.observations = vec![
            TargetValue {
                t_s: 5.0,
                value: 12.0,
                composition: Some("1:1:15".into()),
            },
            TargetValue {
                t_s: 5.0,
                value: 9.0,
                composition: Some("1:2:25".into()),
            },
        ];
        s.target.speeds = vec![TargetSpeed {
            t_s: 15.0,
            max_speed_um_s: 0.02,
            composition: Some("1:2:25".into()),
        }];
        let c = s.clone().validate(vec![]).unwrap();
        let specs = c.point_specs(0, &[10.0, 2e-5]);
        assert_eq!(specs.len(), 2);
        assert_eq!(
            (&specs[0]["composition"], &specs[1]["composition"]),
            (&json!("1:1:15"), &json!("1:2:25"))
        );
        assert_eq!(specs[1]["name"], json!("calibration · point 1 · 1:2:25"));
        assert_eq!(specs[1]["line_tension_scale"], json!([10.0]));
        assert_eq!(c.target_of(0), (vec![(5.0, 12.0)], vec![]));
        assert_eq!(c.target_of(1), (vec![(5.0, 9.0)], vec![(15.0, 0.02)]));

        // Refusals, each naming its field.
        let fields = refused_fields;
        let mut bad = s.clone();
        bad.target.observations[0].composition = None;
        bad.target.speeds[0].composition = Some("1:3:30".into());
        bad.base["composition"] = json!("1:1:15");
        bad.compositions
            .push(CompositionSpec::Preset("1:2:25".into()));
        bad.compositions.push(CompositionSpec::Explicit {
            area_fraction: 0.5,
            rho_lo_g_mol_a2: 1.0,
            rho_ld_g_mol_a2: 1.0,
        });
        assert_names(
            &fields(bad),
            &[
                "/target/observations/0/composition",
                "/target/speeds/0/composition",
                "/base/composition",
                "/compositions/2",
                "/compositions/3",
            ],
        );
        // Without a compositions list a target may not name one.
        let mut plain = spec();
        plain.target.observations[0].composition = Some("1:1:15".into());
        assert_eq!(
            fields(plain),
            vec!["/target/observations/0/composition".to_string()]
        );
        // One target sweep per composition is fine; a cell filter then is not.
        let mut two = s;
        two.target.sweep_id = Some(3);
        two.target.sweep_ids = vec![3, 4];
        assert_eq!(two.target_sweeps(), vec![3, 4]);
        two.target.cell_id = Some("abc".into());
        assert_eq!(fields(two), vec!["/target/cell_id".to_string()]);
    }

    #[test]
    fn an_ordering_names_two_listed_compositions_and_a_window_inside_the_runs() {
        let mut s = spec();
        s.base.as_object_mut().unwrap().remove("composition");
        s.compositions = vec![
            CompositionSpec::Preset("1:2:25".into()),
            CompositionSpec::Preset("1:1:15".into()),
        ];
        s.target.observations.clear();
        s.target.orderings = vec![TargetOrdering {
            lower: "1:1:15".into(),
            higher: "1:2:25".into(),
            from_s: 4.0,
            to_s: 10.0,
        }];
        // An ordering alone is a target; its parts follow the compositions' order.
        let c = s.clone().validate(vec![]).unwrap();
        assert_eq!(c.ordering_parts(), vec![(1, 0, 4.0, 10.0)]);
        assert_eq!(c.ordering_weight, 1.0);
        let fields = refused_fields;
        let mut bad = s.clone();
        bad.target.orderings.push(TargetOrdering {
            lower: "1:3:30".into(),
            higher: "1:3:30".into(),
            from_s: 5.0,
            to_s: 11.0,
        });
        bad.target.orderings.push(TargetOrdering {
            from_s: 6.0,
            to_s: 6.0,
            ..s.target.orderings[0].clone()
        });
        bad.target.ordering_weight = Some(-1.0);
        assert_names(
            &fields(bad),
            &[
                "/target/orderings/1/lower",
                "/target/orderings/1/higher",
                "/target/orderings/1/to_s",
                "/target/orderings/2/to_s",
                "/target/ordering_weight",
            ],
        );
        // One composition has nothing to order.
        let mut one = spec();
        one.target.orderings = s.target.orderings.clone();
        assert_eq!(fields(one), vec!["/target/orderings/0".to_string()]);
        // A stored calibration from before orderings reads with none, weight 1.
        let mut stored = serde_json::to_value(&c).unwrap();
        let o = stored.as_object_mut().unwrap();
        o.remove("orderings");
        o.remove("ordering_weight");
        let old: Calibration = serde_json::from_value(stored).unwrap();
        assert_eq!((old.orderings.len(), old.ordering_weight), (0, 1.0));
    }

    #[test]
    fn every_example_calibration_is_valid_and_its_points_are_sweeps() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/calibrations");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_none_or(|e| e != "json") {
                continue;
            }
            let text = std::fs::read_to_string(&path).unwrap();
            let spec: CalibrationSpec =
                serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let c = spec
                .validate(vec![])
                .unwrap_or_else(|e| panic!("{}: {e:?}", path.display()));
            for doc in c.point_specs(0, &c.centre()) {
                let s = crate::spec::Sweep::parse(&doc, &crate::spec::Limits::default())
                    .unwrap_or_else(|e| panic!("{}: {e:?}", path.display()));
                assert_eq!(
                    s.run_count() as u32,
                    c.seeds_per_point,
                    "{}",
                    path.display()
                );
            }
            n += 1;
        }
        assert_eq!(
            n, 3,
            "the seed paper's speeds on both compositions, with and without its ordering, and with the ordering at the points of that search with the speeds scored by the CRPS of ln v"
        );
    }
}
