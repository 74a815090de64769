//! Request and response bodies of `/api/v1` (service.md, "REST").
//!
//! Times on the wire are RFC 3339 strings in UTC; durations carry their unit in the
//! name (`lease_ttl_s`). Ids are integers.

use crate::spec::{Cell, Sweep};
use raftsweep_contract::Dimensionless;
use raftsweep_contract::Sample;
use raftsweep_contract::config::{Model, RunConfig};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// Sweep states (service.md, "Runs and workers").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SweepState {
    Active,
    Paused,
    Cancelled,
    Completed,
}

/// Run states: `queued → running → succeeded | failed | cancelled`,
/// `running → retry_wait → running`, `running → queued` on release; `reused` from the
/// start when the run's result was already stored (by an earlier run of the same cell
/// identity and seed, named in the run's `reused_from`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum RunState {
    Queued,
    Running,
    RetryWait,
    Succeeded,
    Failed,
    Cancelled,
    Reused,
}

/// The wire name of every variant, written once per enum: `ALL`, `as_str`, `Display`,
/// `FromStr` and `TryFrom<String>` (for database columns) all read this table, and a
/// test checks it against the serde names (`rename_all = "snake_case"`). Rejected: a
/// `match` per direction in each crate, whose copies can disagree unnoticed.
macro_rules! wire_names {
    ($ty:ident, $what:literal, { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $ty {
            /// Every variant, in declaration order.
            pub const ALL: [$ty; [$($name),+].len()] = [$($ty::$variant),+];

            /// The name on the wire, in the database and in CSV files.
            pub const fn as_str(self) -> &'static str {
                match self {
                    $($ty::$variant => $name),+
                }
            }
        }

        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }

        impl std::str::FromStr for $ty {
            type Err = UnknownName;

            fn from_str(s: &str) -> Result<Self, UnknownName> {
                match s {
                    $($name => Ok($ty::$variant),)+
                    _ => Err(UnknownName {
                        what: $what,
                        name: s.to_string(),
                        expected: &[$($name),+],
                    }),
                }
            }
        }

        impl TryFrom<String> for $ty {
            type Error = UnknownName;

            fn try_from(s: String) -> Result<Self, UnknownName> {
                s.parse()
            }
        }
    };
}

/// A name that is not one of an enum's wire names.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} {name:?}; expected one of {}", .expected.join(", "))]
pub struct UnknownName {
    /// What was being named (`run state`).
    pub what: &'static str,
    pub name: String,
    pub expected: &'static [&'static str],
}

wire_names!(SweepState, "sweep state", {
    Active => "active",
    Paused => "paused",
    Cancelled => "cancelled",
    Completed => "completed",
});

wire_names!(RunState, "run state", {
    Queued => "queued",
    Running => "running",
    RetryWait => "retry_wait",
    Succeeded => "succeeded",
    Failed => "failed",
    Cancelled => "cancelled",
    Reused => "reused",
});

impl RunState {
    /// Succeeded, failed, cancelled or reused.
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            RunState::Succeeded | RunState::Failed | RunState::Cancelled | RunState::Reused
        )
    }
}

/// Runs per state.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct StateCounts {
    pub queued: u64,
    pub running: u64,
    pub retry_wait: u64,
    pub succeeded: u64,
    pub failed: u64,
    pub cancelled: u64,
    /// Served from stored results instead of computed (absent from servers before
    /// reuse existed).
    #[serde(default)]
    pub reused: u64,
}

impl StateCounts {
    pub fn total(&self) -> u64 {
        self.queued
            + self.running
            + self.retry_wait
            + self.succeeded
            + self.failed
            + self.cancelled
            + self.reused
    }

    pub fn add(&mut self, state: RunState, n: u64) {
        match state {
            RunState::Queued => self.queued += n,
            RunState::Running => self.running += n,
            RunState::RetryWait => self.retry_wait += n,
            RunState::Succeeded => self.succeeded += n,
            RunState::Failed => self.failed += n,
            RunState::Cancelled => self.cancelled += n,
            RunState::Reused => self.reused += n,
        }
    }

    /// Runs in a terminal state (succeeded, failed, cancelled or reused).
    pub fn finished(&self) -> u64 {
        self.succeeded + self.failed + self.cancelled + self.reused
    }

    /// The non-zero states, finished ones first: `30 succeeded, 2 running, 8 queued`
    /// (`no runs` if none): the one line the CLI and the server's console print.
    pub fn summary(&self) -> String {
        const ORDER: [RunState; 7] = [
            RunState::Succeeded,
            RunState::Reused,
            RunState::Failed,
            RunState::Cancelled,
            RunState::Running,
            RunState::RetryWait,
            RunState::Queued,
        ];
        let parts: Vec<String> = ORDER
            .iter()
            .filter(|s| self.get(**s) > 0)
            .map(|s| format!("{} {s}", self.get(*s)))
            .collect();
        if parts.is_empty() {
            "no runs".into()
        } else {
            parts.join(", ")
        }
    }

    /// The count of one state.
    pub fn get(&self, state: RunState) -> u64 {
        match state {
            RunState::Queued => self.queued,
            RunState::Running => self.running,
            RunState::RetryWait => self.retry_wait,
            RunState::Succeeded => self.succeeded,
            RunState::Failed => self.failed,
            RunState::Cancelled => self.cancelled,
            RunState::Reused => self.reused,
        }
    }
}

/// `GET /sweeps/{id}` and the body of a `201` from `POST /sweeps`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SweepView {
    pub id: i64,
    pub name: String,
    pub state: SweepState,
    pub created_at: String,
    pub updated_at: String,
    /// The name of the token that created the sweep; `null` on a server without tokens.
    #[serde(default)]
    pub created_by: Option<String>,
    /// The document as submitted.
    #[schema(value_type = Object)]
    pub spec: Value,
    /// The normalized sweep (defaults filled in, axes expanded).
    pub normalized: Sweep,
    pub cells: u64,
    pub runs: u64,
    pub counts: StateCounts,
    /// Fraction of the sweep done, in [0, 1]: finished runs count 1, running runs
    /// [`Progress::fraction`].
    pub progress: f64,
    /// Estimated seconds to completion from the mean wall time of finished runs and the
    /// number of runs in flight; `null` until a run has finished.
    pub eta_s: Option<f64>,
    pub warnings: Vec<String>,
    /// The calibration this sweep evaluates a point of, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<PointOf>,
}

/// The calibration point a sweep evaluates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct PointOf {
    pub calibration_id: i64,
    /// 1-based, as the calibration lists it.
    pub point: u32,
}

/// One row of `GET /sweeps`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SweepSummary {
    pub id: i64,
    pub name: String,
    pub state: SweepState,
    pub created_at: String,
    /// The composition's preset name (`1:1:15`, `1:2:25`) or `explicit`.
    pub composition: String,
    /// The models of the sweep's cells (`nsch`, `ch`), in axis order.
    #[schema(value_type = Vec<String>)]
    pub model: Vec<Model>,
    /// The background mesh levels of the sweep's cells, in axis order.
    pub level: Vec<u32>,
    pub runs: u64,
    pub counts: StateCounts,
    pub progress: f64,
    /// As in [`SweepView::eta_s`].
    pub eta_s: Option<f64>,
}

/// A page of a listing; pass `next_cursor` as `?cursor=` for the next page.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Page<T> {
    pub items: Vec<T>,
    pub next_cursor: Option<String>,
}

/// Reply to cancel, pause, resume and retry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ActionReply {
    pub sweep: SweepView,
    /// Runs whose state this action changed now (running runs follow at their next
    /// heartbeat).
    pub runs_changed: u64,
}

/// `POST /sweeps/{id}/seeds`: more seeds for every cell of a sweep. Exactly one of the
/// two fields.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AddSeeds {
    /// Bring every cell to this many seeds, adding consecutive seeds after the largest
    /// one the sweep uses (no change when it has as many).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub total: Option<u64>,
    /// Add these seeds; those already in the sweep are skipped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seeds: Option<Vec<u64>>,
}

/// How a run's progress looks from the server.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Progress {
    pub t_s: f64,
    pub t_final_s: f64,
    pub steps: u64,
    pub wall_s: f64,
}

impl Progress {
    /// Time constant of [`Progress::fraction`], in s.
    pub const KNEE_S: f64 = 1.0;

    /// Fraction of the run's work done, in [0, 1]: ln(1 + t/1 s) / ln(1 + t_final/1 s).
    ///
    /// The adaptive step grows as domains coarsen, so steps (and wall time) pile up at
    /// early times and t_s / t_final_s would say "0 %" for most of a run. On the published
    /// level-5 run (8,899 steps) this log measure stays within 0.1 of the fraction of
    /// steps taken at every decade of t (0.08 vs 0.17 at 1 s, 0.56 vs 0.55 at 100 s).
    pub fn fraction(&self) -> f64 {
        if !(self.t_final_s > 0.0 && self.t_s.is_finite()) {
            return 0.0;
        }
        let f =
            (self.t_s.max(0.0) / Self::KNEE_S).ln_1p() / (self.t_final_s / Self::KNEE_S).ln_1p();
        f.clamp(0.0, 1.0)
    }
}

/// Failure classes: only infrastructure failures are retried.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum FailureClass {
    /// The solver diverged (Δt below its minimum, non-finite values). Not retried.
    Divergence,
    /// The configuration was refused by the solver. Not retried.
    InvalidInput,
    /// The attempt ran past the configuration's `max_wall_s`. Not retried: the next
    /// attempt would take as long.
    WallLimit,
    /// Anything else (I/O, lost leases). Retried up to `max_attempts`.
    Infrastructure,
    /// The solver panicked: a bug met by this configuration. Not retried: the solver is
    /// deterministic, so every attempt would panic the same way.
    Panic,
    /// The worker's process died of a signal while running the run (an abort on a
    /// failed allocation, a segfault, the kernel's out-of-memory kill), as its
    /// supervisor saw. Retried once: a run that takes its process down twice would take
    /// down every worker it reaches.
    Crashed,
}

wire_names!(FailureClass, "failure class", {
    Divergence => "divergence",
    InvalidInput => "invalid_input",
    WallLimit => "wall_limit",
    Infrastructure => "infrastructure",
    Crashed => "crashed",
    Panic => "panic",
});

impl FailureClass {
    /// Whether another attempt may follow (a crash: only after the run's first).
    pub fn is_retried(self) -> bool {
        matches!(self, FailureClass::Infrastructure | FailureClass::Crashed)
    }
}

/// How an attempt ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum AttemptOutcome {
    Running,
    Succeeded,
    Failed,
    /// The lease ran out (worker crashed or lost contact).
    Expired,
    /// The worker gave the run back (shutdown, pause); no attempt is spent.
    Released,
    Cancelled,
}

wire_names!(AttemptOutcome, "attempt outcome", {
    Running => "running",
    Succeeded => "succeeded",
    Failed => "failed",
    Expired => "expired",
    Released => "released",
    Cancelled => "cancelled",
});

/// One lease of a run by a worker.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct AttemptView {
    pub attempt: u32,
    pub worker_id: i64,
    pub worker_name: String,
    /// Name of the token the worker registered with: every write of the attempt was
    /// made with it (`null` on a server without tokens).
    #[serde(default)]
    pub worker_token: Option<String>,
    pub started_at: String,
    pub ended_at: Option<String>,
    pub outcome: AttemptOutcome,
    pub error_class: Option<FailureClass>,
    pub error: Option<String>,
    /// Samples this attempt holds (with those carried over from the checkpoint it
    /// resumed from).
    pub samples: u64,
    /// The simulated time this attempt resumed from (`null`: it started at t = 0).
    #[serde(default)]
    pub resumed_from_t_s: Option<f64>,
}

/// `GET /runs/{id}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct RunView {
    pub id: i64,
    pub sweep_id: i64,
    pub cell_id: String,
    pub seed: u64,
    pub state: RunState,
    pub cell: Cell,
    /// The solver configuration the run executes.
    #[schema(value_type = Object)]
    pub config: RunConfig,
    /// Whether the flow can matter for this configuration: Pe, viscosity ratio, ε/R,
    /// ε/h (docs/numerics.md, “Dimensionless numbers”).
    #[schema(value_type = Object)]
    pub dimensionless: Dimensionless,
    pub progress: Progress,
    /// Attempts spent (released attempts do not count).
    pub attempts_used: u32,
    pub max_attempts: u32,
    pub attempts: Vec<AttemptView>,
    /// The run whose result this one is (state `reused`: no attempts of its own, the
    /// samples and provenance are that run's); `null` for a computed run.
    #[serde(default)]
    pub reused_from: Option<i64>,
    /// The attempt whose samples the time series shows.
    pub current_attempt: Option<u32>,
    pub samples: u64,
    /// The solver's run summary (`run.json`) once succeeded: versions, mesh, timings;
    /// `null` before.
    #[schema(value_type = Option<Object>)]
    pub provenance: Option<Value>,
    pub error: Option<String>,
    pub created_at: String,
    pub finished_at: Option<String>,
    /// The latest checkpoint the next attempt would resume from (`null`: none).
    #[serde(default)]
    pub checkpoint: Option<CheckpointInfo>,
}

/// One row of `GET /sweeps/{id}/runs`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct RunSummaryView {
    pub id: i64,
    pub cell_id: String,
    pub seed: u64,
    pub state: RunState,
    #[schema(value_type = String)]
    pub model: Model,
    pub level: u32,
    /// k of Σ = k·σ_γ/R.
    pub line_tension_scale: f64,
    /// Middle root a of the bulk potential (½: the symmetric well; ½ for records from
    /// before it was reported).
    #[serde(default = "symmetric_root")]
    pub potential_root: f64,
    pub eta_lo_pa_s_m: f64,
    pub eta_ld_pa_s_m: f64,
    pub line_tension_pn: f64,
    pub progress: Progress,
    pub attempts_used: u32,
    /// The run whose result this one is (state `reused`); `null` for a computed run.
    #[serde(default)]
    pub reused_from: Option<i64>,
    /// The domain count (l_o + l_d) of the current attempt's latest output; `null`
    /// before its first.
    pub domain_count: Option<u64>,
    pub error: Option<String>,
}

/// One output of a run: its index in the output schedule and the solver's sample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SampleRecord {
    pub output_index: u32,
    #[serde(flatten)]
    #[schema(value_type = Object)]
    pub sample: Sample,
}

/// `GET /runs/{id}/timeseries` as JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct TimeSeries {
    pub run_id: i64,
    pub state: RunState,
    pub attempt: Option<u32>,
    pub samples: Vec<SampleRecord>,
}

/// Cross-seed statistics of one metric at one output time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Summary {
    pub mean: f64,
    pub min: f64,
    pub max: f64,
    /// Sample standard deviation (n − 1 in the denominator); `null` for one seed.
    pub std: Option<f64>,
}

/// Statistics of a cell at one output time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct StatsPoint {
    pub output_index: u32,
    pub t_s: f64,
    pub n_seeds: u64,
    /// Metric name (the time-series column) → summary across seeds.
    pub metrics: std::collections::BTreeMap<String, Summary>,
}

/// Statistics of one cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CellStats {
    pub cell_id: String,
    /// The cell's identity across sweeps (`api::spec::Cell::identity`): cells of other
    /// sweeps with the same identity are pooled with `?pool=identity`.
    #[serde(default)]
    pub identity: String,
    #[schema(value_type = String)]
    pub model: Model,
    pub level: u32,
    /// k of Σ = k·σ_γ/R.
    pub line_tension_scale: f64,
    /// Middle root a of the bulk potential (½: the symmetric well; ½ for records from
    /// before it was reported).
    #[serde(default = "symmetric_root")]
    pub potential_root: f64,
    pub eta_lo_pa_s_m: f64,
    pub eta_ld_pa_s_m: f64,
    pub line_tension_pn: f64,
    pub seeds_total: u64,
    pub seeds_succeeded: u64,
    pub points: Vec<StatsPoint>,
}

/// Which runs a cell's statistics, envelope and contrasts draw on (`?pool=`).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Pool {
    /// The runs of the sweep's own cell.
    #[default]
    Sweep,
    /// Every run, in any sweep, of a cell with the same identity: one run per seed
    /// (the computed one, not its reuses).
    Identity,
}

wire_names!(Pool, "pool", {
    Sweep => "sweep",
    Identity => "identity",
});

/// `GET /sweeps/{id}/stats`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SweepStats {
    pub sweep_id: i64,
    /// Whose runs the cells' statistics draw on.
    #[serde(default)]
    pub pool: Pool,
    pub metrics: Vec<String>,
    pub cells: Vec<CellStats>,
}

// ---- cells and contrasts ----

/// One cell of `GET /sweeps/{id}/cells`: its parameters, runs, and the dimensionless
/// numbers that say whether the flow can matter (docs/numerics.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CellView {
    pub cell_id: String,
    /// Order in the sweep's Cartesian product (model outermost).
    pub position: u32,
    #[schema(value_type = String)]
    pub model: Model,
    pub level: u32,
    /// k of Σ = k·σ_γ/R.
    pub line_tension_scale: f64,
    /// Middle root a of the bulk potential (½: the symmetric well; ½ for records from
    /// before it was reported).
    #[serde(default = "symmetric_root")]
    pub potential_root: f64,
    pub eta_lo_pa_s_m: f64,
    pub eta_ld_pa_s_m: f64,
    pub line_tension_pn: f64,
    pub area_fraction: f64,
    pub runs: u64,
    pub runs_succeeded: u64,
    /// Pe, viscosity ratio, Cahn number ε/R, ε/h and the scales behind them.
    #[schema(value_type = Object)]
    pub dimensionless: Dimensionless,
}

/// `GET /sweeps/{id}/cells`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CellList {
    pub sweep_id: i64,
    pub cells: Vec<CellView>,
}

/// How a contrast's confidence interval was formed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ContrastMethod {
    /// The two cells share seeds and initial conditions: per-seed differences, a
    /// one-sample t interval on them (n = the seeds present in both).
    Paired,
    /// Independent samples: Welch's t interval with Satterthwaite's degrees of freedom.
    Welch,
}

wire_names!(ContrastMethod, "contrast method", {
    Paired => "paired",
    Welch => "welch",
});

/// One side of a contrast.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ContrastSide {
    pub sweep_id: i64,
    pub cell_id: String,
    /// The cell's parameters in words (`nsch, level 4, paper, η_lo = 3e-8 Pa·s·m, …`).
    pub label: String,
}

/// The contrast at one output time common to both cells.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ContrastPoint {
    pub t_s: f64,
    /// Seeds behind each mean (for `paired`, both are the seeds present in both cells).
    pub n_a: u64,
    pub n_b: u64,
    pub mean_a: f64,
    pub mean_b: f64,
    /// mean_a − mean_b.
    pub difference: f64,
    /// The confidence interval of the difference; `null` with fewer than two seeds
    /// (per side for `welch`, pairs for `paired`).
    pub ci_low: Option<f64>,
    pub ci_high: Option<f64>,
    /// Degrees of freedom of the t quantile; `null` when the spread is zero (the
    /// interval is then the point).
    pub df: Option<f64>,
}

/// `GET /sweeps/{id}/contrasts`: cell a minus cell b of one metric over time, with a
/// confidence interval per output time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Contrast {
    pub metric: String,
    pub a: ContrastSide,
    pub b: ContrastSide,
    pub method: ContrastMethod,
    /// Whose runs each side draws on.
    #[serde(default)]
    pub pool: Pool,
    /// Why that method.
    pub method_reason: String,
    /// Coverage of the intervals (0.95).
    pub confidence: f64,
    /// The rule that matches the two cells' output times.
    pub alignment: String,
    /// Output times of either cell without a match in the other (left out).
    pub unmatched_times: u64,
    pub points: Vec<ContrastPoint>,
    /// The summary contrast over the window `from_s`–`to_s` of the query; absent
    /// without one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub summary: Option<ContrastSummary>,
}

/// The window of a summary contrast and its equivalence margin, as
/// `GET /sweeps/{id}/contrasts` takes them (`from_s`, `to_s`, `margin`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SummaryWindow {
    pub from_s: f64,
    pub to_s: f64,
    /// δ, in the metric's units: test equivalence within ±δ.
    pub margin: Option<f64>,
}

/// The summary contrast: one pre-declared number per question instead of one interval
/// per output time (`GET /sweeps/{id}/contrasts?…&from_s=&to_s=[&margin=]`).
///
/// **The number per seed** is the time average of the seed's value over the window
/// [`from_s`, `to_s`], (1/(to − from)) ∫ held(t) dt, where held(t) is the value of the
/// seed's last output at or before t: a value holds from its output time until the
/// next output (piecewise constant, as observations are compared with the envelope).
/// It is computed from the output times the seed has. A seed enters only if it has an
/// output at or before `from_s` and one at or after `to_s` (times equal to 1e-9
/// relative); otherwise (a run that started late or has not yet reached `to_s`) it is
/// left out and counted in `left_out`.
///
/// **The tests** compare these per-seed numbers of cell a and cell b, paired seed by
/// seed or as independent samples by the contrast's rule (`method` of the contrast):
///
/// - paired: the exact sign-flip permutation test of the mean difference, all 2ⁿ sign
///   assignments for n ≤ 16 (a seeded Monte Carlo of 100,000 above), and the t interval
///   d̄ ± t₀.₉₇₅,ₙ₋₁ · s_d/√n;
/// - independent: the exact two-sample permutation test of the difference of the means,
///   all C(n_a + n_b, n_a) splits when there are at most 200,000 (a seeded Monte Carlo
///   of 100,000 above), and Welch's interval.
///
/// Permutation p-values are two-sided and count the observed statistic: exact,
/// p = #{|T*| ≥ |T|} / (all assignments); Monte Carlo, p = (1 + #{|T*| ≥ |T|}) /
/// (1 + 100,000). Ties are judged to 1e-12 relative. When the seeds leave no spread
/// (every paired difference the same, or each cell's seeds all equal), `all_equal` is
/// true, `difference` is that common difference and there is no interval.
///
/// With `margin` δ, equivalence is tested by two one-sided t tests (TOST) at 5 % of
/// H₀: Δ ≤ −δ and H₀: Δ ≥ δ on the interval's degrees of freedom: `p_tost` is the
/// larger of the two p-values and `equivalent` is `p_tost < 0.05` (the 90 % interval
/// lies inside (−δ, δ)). Without spread, `equivalent` is |d| < δ and `p_tost` is null.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ContrastSummary {
    /// The window, in s.
    pub from_s: f64,
    pub to_s: f64,
    /// Seeds used: the pairs for `paired`, n_a + n_b for `welch`.
    pub n: u64,
    pub n_a: u64,
    pub n_b: u64,
    /// Seeds of either cell not used: without outputs over the whole window, or (paired)
    /// without a partner in the other cell.
    pub left_out: u64,
    /// The means of the per-seed time averages.
    pub mean_a: f64,
    pub mean_b: f64,
    /// mean_a − mean_b.
    pub difference: f64,
    /// The 95 % t interval of the difference; `null` when `all_equal` or with fewer
    /// than two seeds (pairs, or per cell).
    pub ci_low: Option<f64>,
    pub ci_high: Option<f64>,
    /// Degrees of freedom of the interval and of the TOST (n − 1, or Welch's).
    pub df: Option<f64>,
    /// No spread: every seed gives the same difference (`difference`).
    pub all_equal: bool,
    /// Two-sided permutation p-value of the difference.
    pub p_permutation: f64,
    /// Assignments enumerated (exact) or sampled (Monte Carlo).
    pub permutations: u64,
    /// Whether every assignment was enumerated.
    pub exact: bool,
    /// The equivalence margin δ, in the metric's units; `null` without one.
    pub margin: Option<f64>,
    /// max(p_lower, p_upper) of the two one-sided tests; `null` without a margin, with
    /// fewer than two seeds, or without spread.
    pub p_tost: Option<f64>,
    /// Whether the difference lies within ±margin at 5 % (`null` without a margin or
    /// when it cannot be tested).
    pub equivalent: Option<bool>,
    /// The rule and the tests in a sentence.
    pub method: String,
}

// ---- observations and the envelope ----

/// One measured value, as posted to `POST /sweeps/{id}/observations` (a JSON array of
/// these, or CSV with the same column names).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct NewObservation {
    /// Time since the quench, in s.
    pub t_s: f64,
    /// A time-series metric (`domain_count`, `perimeter_R`, …).
    pub metric: String,
    pub value: f64,
    /// The cell the measurement belongs to; without it, it is compared with every cell.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cell_id: Option<String>,
    /// A free label, e.g. one per vesicle.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
}

/// A stored observation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Observation {
    pub id: i64,
    pub t_s: f64,
    pub metric: String,
    pub value: f64,
    pub cell_id: Option<String>,
    pub label: Option<String>,
}

/// `GET /sweeps/{id}/observations`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ObservationList {
    pub sweep_id: i64,
    pub observations: Vec<Observation>,
}

/// Reply to `POST` (rows stored; with `?replace=true`, rows deleted first) and
/// `DELETE` (rows deleted) of `/sweeps/{id}/observations`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ObservationsChanged {
    pub sweep_id: i64,
    pub stored: u64,
    pub deleted: u64,
}

/// One observation against one cell's cross-seed statistics at its time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct EnvelopeRow {
    pub observation_id: i64,
    pub t_s: f64,
    pub value: f64,
    pub label: Option<String>,
    /// The cell compared with.
    pub cell_id: String,
    /// Seeds behind the statistics (the fewer of the two output times interpolated).
    pub n_seeds: u64,
    /// `null` when t_s lies outside the computed output times.
    pub min: Option<f64>,
    pub mean: Option<f64>,
    pub max: Option<f64>,
    /// min ≤ value ≤ max; `null` when not compared.
    pub inside: Option<bool>,
}

/// How many compared observations lie inside [min, max].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct InsideFraction {
    /// The label or cell this counts (`null`: the observations without a label).
    pub key: Option<String>,
    pub compared: u64,
    pub inside: u64,
    /// inside / compared; `null` when nothing was compared.
    pub fraction: Option<f64>,
}

/// `GET /sweeps/{id}/envelope`: each observation of a metric against the cross-seed
/// [min, max] of its cell(s) — the figure of merit of the published comparison.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Envelope {
    pub sweep_id: i64,
    pub metric: String,
    /// The rule that places statistics between output times.
    pub interpolation: String,
    pub rows: Vec<EnvelopeRow>,
    /// Over every row (key `null`).
    pub overall: InsideFraction,
    pub by_label: Vec<InsideFraction>,
    pub by_cell: Vec<InsideFraction>,
}

// ---- worker protocol ----

/// `POST /workers/register`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct RegisterWorker {
    pub name: String,
    pub host: String,
    pub concurrency: u32,
    pub version: String,
}

/// Reply to register: the worker's id and the timing it must keep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct WorkerRegistered {
    pub worker_id: i64,
    pub lease_ttl_s: f64,
    pub heartbeat_every_s: f64,
    pub max_poll_s: f64,
}

/// `POST /workers/{id}/claim`: wait up to `wait_s` for a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ClaimRequest {
    pub wait_s: f64,
}

/// A claimed run (200); 204 means nothing became available within `wait_s`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Lease {
    pub run_id: i64,
    pub sweep_id: i64,
    pub attempt: u32,
    /// Fencing token: every later write about this run must carry it.
    pub lease_token: String,
    pub lease_ttl_s: f64,
    #[schema(value_type = Object)]
    pub config: RunConfig,
    /// The run's latest checkpoint, when an earlier attempt left one: the worker fetches
    /// it (`GET /runs/{id}/checkpoint`) and resumes from it. The samples before it are
    /// already stored under this attempt.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint: Option<CheckpointInfo>,
}

/// A stored checkpoint of a run: where it stands and how to check its bytes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CheckpointInfo {
    /// The attempt that uploaded it.
    pub attempt: u32,
    /// Simulated time reached (s).
    pub t_s: f64,
    /// Samples before it (output indices 0 … outputs − 1).
    pub outputs: u32,
    /// SHA-256 of the bytes, lowercase hex.
    pub sha256: String,
    pub size_bytes: u64,
}

/// What a worker sends beside a checkpoint's bytes (`PUT /runs/{id}/checkpoint`, as
/// headers: [`crate::checkpoint`]).
#[derive(Clone, Debug, PartialEq)]
pub struct CheckpointUpload {
    pub lease_token: String,
    pub t_s: f64,
    pub outputs: u32,
}

/// `POST /runs/{id}/heartbeat`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Heartbeat {
    pub lease_token: String,
    pub progress: Progress,
}

/// What the server wants the worker to do next.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Command {
    Continue,
    /// The sweep was cancelled: stop and release.
    Cancel,
    /// The sweep was paused: stop and release (the run goes back to the queue).
    Pause,
}

/// Reply to a heartbeat.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct HeartbeatReply {
    pub command: Command,
    pub lease_ttl_s: f64,
}

/// `POST /runs/{id}/samples`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SampleBatch {
    pub lease_token: String,
    pub attempt: u32,
    pub samples: Vec<SampleRecord>,
}

/// Reply to a sample batch: new rows and rows already stored (a retried upload).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SamplesAccepted {
    pub inserted: u64,
    pub duplicates: u64,
}

/// `POST /runs/{id}/complete`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CompleteRun {
    pub lease_token: String,
    /// Outputs the run produced; the server checks it holds all of them.
    pub outputs: u32,
    /// The solver's `RunSummary` (run.json).
    #[schema(value_type = Object)]
    pub summary: Value,
}

/// `POST /runs/{id}/fail`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct FailRun {
    pub lease_token: String,
    pub class: FailureClass,
    pub error: String,
}

/// `POST /runs/{id}/release`: give the run back without spending an attempt.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ReleaseRun {
    pub lease_token: String,
    pub reason: String,
}

/// Reply to complete, fail and release: the run's state afterwards.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct RunStateReply {
    pub run_id: i64,
    pub state: RunState,
}

/// `GET /readyz` and `/healthz`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Health {
    pub status: String,
    pub version: String,
}

// ---- scores ----

/// One cell's fair CRPS against the sweep's observations of a metric
/// (`GET /sweeps/{id}/scores`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CellScore {
    /// 1 for the lowest score.
    pub rank: u32,
    pub cell_id: String,
    #[schema(value_type = String)]
    pub model: Model,
    pub level: u32,
    pub line_tension_scale: f64,
    /// Middle root a of the bulk potential (½: the symmetric well; ½ for records from
    /// before it was reported).
    #[serde(default = "symmetric_root")]
    pub potential_root: f64,
    pub eta_lo_pa_s_m: f64,
    pub eta_ld_pa_s_m: f64,
    pub line_tension_pn: f64,
    /// Observations compared (within the computed times).
    pub compared: u64,
    pub seeds: u64,
    /// The mean fair CRPS over the compared observations (the metric's unit; lower is
    /// better).
    pub crps: f64,
    /// Its jackknife standard error across seeds (`null` with one seed).
    pub std_error: Option<f64>,
    /// Observations inside the seeds' [min, max] at their time, and that fraction.
    pub inside: u64,
    pub fraction_inside: f64,
}

/// `GET /sweeps/{id}/scores`: the cells ranked by a proper score against the
/// observations; cells with nothing compared are left out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Scores {
    pub sweep_id: i64,
    pub metric: String,
    pub pool: Pool,
    /// What the score is and how its error is found.
    pub score: String,
    pub cells: Vec<CellScore>,
}

// ---- snapshots ----

/// One snapshot of a run: its time and the files stored for it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SnapshotView {
    /// The position in the run's `snapshot_times_s`.
    pub index: u32,
    pub t_s: f64,
    /// The attempt that uploaded it.
    pub attempt: u32,
    /// The field rendered with a colour bar and the time (`null`: not uploaded):
    /// its size and where to get it.
    pub png_bytes: Option<u64>,
    pub png: Option<String>,
    /// The VTK UnstructuredGrid file for ParaView.
    pub vtu_bytes: Option<u64>,
    pub vtu: Option<String>,
}

/// `GET /runs/{id}/snapshots`: the times asked for and the snapshots stored (a reused
/// run's are those of the run it reuses).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SnapshotList {
    pub run_id: i64,
    pub snapshot_times_s: Vec<f64>,
    pub snapshots: Vec<SnapshotView>,
}

/// The symmetric well's middle root, for records stored before the root was reported.
fn symmetric_root() -> f64 {
    raftsweep_contract::config::SYMMETRIC_POTENTIAL_ROOT
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progress_is_log_scaled_and_bounded() {
        let p = |t_s: f64| {
            Progress {
                t_s,
                t_final_s: 4000.0,
                ..Default::default()
            }
            .fraction()
        };
        assert_eq!(p(0.0), 0.0);
        assert_eq!(p(4000.0), 1.0);
        assert_eq!(p(5000.0), 1.0);
        assert!((p(100.0) - 101f64.ln() / 4001f64.ln()).abs() < 1e-15);
        assert_eq!(Progress::default().fraction(), 0.0);
    }

    /// `as_str` and `FromStr` agree with serde for every variant, both ways.
    fn names_agree_with_serde<T>(all: &[T])
    where
        T: Copy + PartialEq + std::fmt::Debug + Serialize + serde::de::DeserializeOwned,
        T: std::fmt::Display + std::str::FromStr<Err = UnknownName>,
    {
        for &v in all {
            let name = v.to_string();
            assert_eq!(
                serde_json::to_value(v).unwrap(),
                Value::String(name.clone())
            );
            assert_eq!(
                serde_json::from_value::<T>(Value::String(name.clone())).unwrap(),
                v
            );
            assert_eq!(name.parse::<T>(), Ok(v));
        }
    }

    #[test]
    fn every_wire_name_is_the_serde_name() {
        names_agree_with_serde(&RunState::ALL);
        names_agree_with_serde(&SweepState::ALL);
        names_agree_with_serde(&AttemptOutcome::ALL);
        names_agree_with_serde(&FailureClass::ALL);
        assert_eq!(RunState::RetryWait.as_str(), "retry_wait");
        assert_eq!(FailureClass::InvalidInput.as_str(), "invalid_input");
    }

    #[test]
    fn an_unknown_name_is_refused_with_the_names_expected() {
        let e = "done".parse::<SweepState>().unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown sweep state \"done\"; expected one of active, paused, cancelled, completed"
        );
        assert!(RunState::try_from("Queued".to_string()).is_err());
        assert_eq!(
            RunState::try_from("queued".to_string()),
            Ok(RunState::Queued)
        );
    }

    #[test]
    fn state_counts_read_back_what_was_added() {
        let mut c = StateCounts::default();
        for (i, s) in RunState::ALL.into_iter().enumerate() {
            c.add(s, i as u64 + 1);
        }
        for (i, s) in RunState::ALL.into_iter().enumerate() {
            assert_eq!(c.get(s), i as u64 + 1, "{s}");
        }
        assert_eq!(c.total(), 28);
    }
}
