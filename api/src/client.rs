//! A typed async client for `/api/v1`, used by the worker, the `raftsweep` CLI and the
//! end-to-end tests. Error replies decode into [`Problem`], so callers can match on
//! status and field names.

use crate::API_PREFIX;
use crate::problem::Problem;
use crate::types::*;
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::time::Duration;

/// What a call can fail with.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The server answered with a problem document.
    #[error("{0}")]
    Problem(Problem),
    /// The server answered with an unexpected status and a body that is not a problem.
    #[error("HTTP {status}: {body}")]
    Status { status: u16, body: String },
    /// No answer (connection refused, timeout) or an undecodable body.
    #[error("{0}")]
    Transport(#[from] reqwest::Error),
    #[error("invalid server URL: {0}")]
    Url(String),
}

impl ClientError {
    /// The HTTP status, when the server answered.
    pub fn status(&self) -> Option<u16> {
        match self {
            ClientError::Problem(p) => Some(p.status),
            ClientError::Status { status, .. } => Some(*status),
            ClientError::Transport(e) => e.status().map(|s| s.as_u16()),
            ClientError::Url(_) => None,
        }
    }

    /// A 409: the lease token is no longer the run's (fencing).
    pub fn is_stale_lease(&self) -> bool {
        self.status() == Some(409)
    }

    /// The server could not be reached or did not answer in time (worth retrying).
    pub fn is_transient(&self) -> bool {
        match self {
            ClientError::Transport(e) => !e.is_decode() && !e.is_builder(),
            ClientError::Problem(p) => p.status >= 500 || p.status == 429,
            ClientError::Status { status, .. } => *status >= 500 || *status == 429,
            ClientError::Url(_) => false,
        }
    }
}

/// The client. Cheap to clone (it shares one connection pool).
#[derive(Clone, Debug)]
pub struct Client {
    http: reqwest::Client,
    base: String,
}

/// Which CSV download.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Download {
    Results,
    Timeseries,
    Stats,
}

impl Download {
    pub fn file_name(self) -> &'static str {
        match self {
            Download::Results => "results.csv",
            Download::Timeseries => "timeseries.csv",
            Download::Stats => "stats.csv",
        }
    }
}

impl Client {
    /// A client for the server at `base` (`http://127.0.0.1:8080`), without a token.
    pub fn new(base: &str) -> Result<Self, ClientError> {
        Self::with_token(base, None)
    }

    /// A client that sends `token` as `Authorization: Bearer` on every request (a
    /// server with tokens answers 401 without one).
    pub fn with_token(base: &str, token: Option<&str>) -> Result<Self, ClientError> {
        let url = url::Url::parse(base).map_err(|e| ClientError::Url(format!("{base}: {e}")))?;
        if !matches!(url.scheme(), "http" | "https") {
            return Err(ClientError::Url(format!(
                "{base}: scheme must be http or https"
            )));
        }
        let mut headers = reqwest::header::HeaderMap::new();
        if let Some(token) = token {
            let mut value = reqwest::header::HeaderValue::from_str(&format!("Bearer {token}"))
                .map_err(|_| {
                    ClientError::Url("the token has characters a header cannot carry".into())
                })?;
            value.set_sensitive(true);
            headers.insert(reqwest::header::AUTHORIZATION, value);
        }
        let http = reqwest::Client::builder()
            .connect_timeout(Duration::from_secs(5))
            .timeout(Duration::from_secs(60))
            // The server closes a keep-alive connection idle for 10 s; dropping ours at
            // 5 s means a request never races that close (a heartbeat every 10 s would).
            .pool_idle_timeout(Duration::from_secs(5))
            .default_headers(headers)
            .build()?;
        Ok(Self {
            http,
            base: base.trim_end_matches('/').to_string(),
        })
    }

    /// The server's base URL.
    pub fn base(&self) -> &str {
        &self.base
    }

    fn url(&self, path: &str) -> String {
        format!("{}{API_PREFIX}{path}", self.base)
    }

    async fn decode<T: DeserializeOwned>(resp: reqwest::Response) -> Result<T, ClientError> {
        let resp = Self::check(resp).await?;
        Ok(resp.json().await?)
    }

    /// Turns a non-2xx reply into an error, decoding problem documents.
    async fn check(resp: reqwest::Response) -> Result<reqwest::Response, ClientError> {
        if resp.status().is_success() {
            return Ok(resp);
        }
        let status = resp.status().as_u16();
        let body = resp.text().await.unwrap_or_default();
        match serde_json::from_str::<Problem>(&body) {
            Ok(p) => Err(ClientError::Problem(p)),
            Err(_) => Err(ClientError::Status { status, body }),
        }
    }

    async fn get<T: DeserializeOwned>(&self, path: &str) -> Result<T, ClientError> {
        Self::decode(self.http.get(self.url(path)).send().await?).await
    }

    async fn post<B: Serialize + ?Sized, T: DeserializeOwned>(
        &self,
        path: &str,
        body: &B,
    ) -> Result<T, ClientError> {
        Self::decode(self.http.post(self.url(path)).json(body).send().await?).await
    }

    // ---- ops ----

    /// `GET /healthz`: the process is up.
    pub async fn health(&self) -> Result<Health, ClientError> {
        let resp = self
            .http
            .get(format!("{}/healthz", self.base))
            .send()
            .await?;
        Self::decode(resp).await
    }

    /// `GET /readyz`: the database answers.
    pub async fn ready(&self) -> Result<Health, ClientError> {
        let resp = self
            .http
            .get(format!("{}/readyz", self.base))
            .send()
            .await?;
        Self::decode(resp).await
    }

    // ---- sweeps ----

    /// `POST /sweeps` with a raw JSON document (so a file is submitted exactly as
    /// written); `idempotency_key` makes a retried submit return the same sweep.
    pub async fn create_sweep(
        &self,
        spec: &serde_json::Value,
        idempotency_key: Option<&str>,
    ) -> Result<SweepView, ClientError> {
        let mut req = self.http.post(self.url("/sweeps")).json(spec);
        if let Some(k) = idempotency_key {
            req = req.header("Idempotency-Key", k);
        }
        Self::decode(req.send().await?).await
    }

    /// `POST /calibrations` with a raw JSON document (as a file holds it).
    pub async fn create_calibration(
        &self,
        spec: &serde_json::Value,
    ) -> Result<crate::calibration::CalibrationView, ClientError> {
        self.post("/calibrations", spec).await
    }

    /// `GET /calibrations`, newest first.
    pub async fn calibrations(&self) -> Result<crate::calibration::CalibrationList, ClientError> {
        self.get("/calibrations").await
    }

    /// `GET /calibrations/{id}`.
    pub async fn calibration(
        &self,
        id: i64,
    ) -> Result<crate::calibration::CalibrationView, ClientError> {
        self.get(&format!("/calibrations/{id}")).await
    }

    /// `POST /calibrations/{id}/{action}` for `pause`, `resume`, `cancel`.
    pub async fn calibration_action(
        &self,
        id: i64,
        action: &str,
    ) -> Result<crate::calibration::CalibrationView, ClientError> {
        self.post(
            &format!("/calibrations/{id}/{action}"),
            &serde_json::json!({}),
        )
        .await
    }

    /// `POST /calibrations/{id}/budget`: new totals.
    pub async fn calibration_budget(
        &self,
        id: i64,
        budget: &crate::calibration::Budget,
    ) -> Result<crate::calibration::CalibrationView, ClientError> {
        self.post(&format!("/calibrations/{id}/budget"), budget)
            .await
    }

    /// `GET /sweeps`, newest first.
    pub async fn list_sweeps(
        &self,
        cursor: Option<&str>,
        limit: u32,
    ) -> Result<Page<SweepSummary>, ClientError> {
        let mut req = self
            .http
            .get(self.url("/sweeps"))
            .query(&[("limit", limit.to_string())]);
        if let Some(c) = cursor {
            req = req.query(&[("cursor", c)]);
        }
        Self::decode(req.send().await?).await
    }

    pub async fn sweep(&self, id: i64) -> Result<SweepView, ClientError> {
        self.get(&format!("/sweeps/{id}")).await
    }

    /// `POST /sweeps/{id}/{action}` for `cancel`, `pause`, `resume`, `retry`.
    pub async fn sweep_action(&self, id: i64, action: &str) -> Result<ActionReply, ClientError> {
        self.post(&format!("/sweeps/{id}/{action}"), &serde_json::json!({}))
            .await
    }

    /// `POST /sweeps/{id}/seeds`: more seeds for every cell.
    pub async fn add_seeds(&self, id: i64, request: &AddSeeds) -> Result<ActionReply, ClientError> {
        self.post(&format!("/sweeps/{id}/seeds"), request).await
    }

    /// `GET /sweeps/{id}/runs` (one page; `state` filters).
    pub async fn sweep_runs(
        &self,
        id: i64,
        state: Option<RunState>,
        cursor: Option<&str>,
        limit: u32,
    ) -> Result<Page<RunSummaryView>, ClientError> {
        let mut req = self
            .http
            .get(self.url(&format!("/sweeps/{id}/runs")))
            .query(&[("limit", limit.to_string())]);
        if let Some(s) = state {
            req = req.query(&[("state", s.as_str())]);
        }
        if let Some(c) = cursor {
            req = req.query(&[("cursor", c)]);
        }
        Self::decode(req.send().await?).await
    }

    /// Every run of a sweep (all pages), optionally only those in `state`.
    pub async fn all_runs(
        &self,
        id: i64,
        state: Option<RunState>,
    ) -> Result<Vec<RunSummaryView>, ClientError> {
        let mut out = Vec::new();
        let mut cursor: Option<String> = None;
        loop {
            let page = self.sweep_runs(id, state, cursor.as_deref(), 500).await?;
            let empty = page.items.is_empty();
            out.extend(page.items);
            match page.next_cursor {
                Some(c) if !empty => cursor = Some(c),
                _ => return Ok(out),
            }
        }
    }

    pub async fn stats(&self, id: i64) -> Result<SweepStats, ClientError> {
        self.get(&format!("/sweeps/{id}/stats")).await
    }

    /// The statistics of `metrics` only (comma-joined into `?metric=`).
    pub async fn stats_of(&self, id: i64, metrics: &[&str]) -> Result<SweepStats, ClientError> {
        self.stats_pooled(id, metrics, Pool::Sweep).await
    }

    /// The statistics of `metrics` only, each cell drawing on the runs `pool` says.
    pub async fn stats_pooled(
        &self,
        id: i64,
        metrics: &[&str],
        pool: Pool,
    ) -> Result<SweepStats, ClientError> {
        let resp = self
            .http
            .get(self.url(&format!("/sweeps/{id}/stats")))
            .query(&[("metric", metrics.join(",")), ("pool", pool.to_string())])
            .send()
            .await?;
        Self::decode(resp).await
    }

    // ---- observations ----

    /// Posts measured values: `body` is CSV (`csv = true`) or a JSON array; with
    /// `replace`, the sweep's observations are deleted first.
    pub async fn post_observations(
        &self,
        id: i64,
        body: String,
        csv: bool,
        replace: bool,
    ) -> Result<ObservationsChanged, ClientError> {
        let resp = self
            .http
            .post(self.url(&format!("/sweeps/{id}/observations")))
            .query(&[("replace", replace)])
            .header(
                "Content-Type",
                if csv { "text/csv" } else { "application/json" },
            )
            .body(body)
            .send()
            .await?;
        Self::decode(resp).await
    }

    pub async fn observations(&self, id: i64) -> Result<ObservationList, ClientError> {
        self.get(&format!("/sweeps/{id}/observations")).await
    }

    /// Deletes the sweep's observations (only `label`'s, if given).
    pub async fn delete_observations(
        &self,
        id: i64,
        label: Option<&str>,
    ) -> Result<ObservationsChanged, ClientError> {
        let mut req = self
            .http
            .delete(self.url(&format!("/sweeps/{id}/observations")));
        if let Some(l) = label {
            req = req.query(&[("label", l)]);
        }
        Self::decode(req.send().await?).await
    }

    /// The observations of `metric` against the envelope (of `cell` only, if given).
    pub async fn envelope(
        &self,
        id: i64,
        metric: &str,
        cell: Option<&str>,
    ) -> Result<Envelope, ClientError> {
        self.envelope_pooled(id, metric, cell, Pool::Sweep).await
    }

    /// [`Client::envelope`] with each cell drawing on the runs `pool` says.
    pub async fn envelope_pooled(
        &self,
        id: i64,
        metric: &str,
        cell: Option<&str>,
        pool: Pool,
    ) -> Result<Envelope, ClientError> {
        let mut q = vec![("metric", metric), ("pool", pool.as_str())];
        if let Some(c) = cell {
            q.push(("cell_id", c));
        }
        let resp = self
            .http
            .get(self.url(&format!("/sweeps/{id}/envelope")))
            .query(&q)
            .send()
            .await?;
        Self::decode(resp).await
    }

    /// `GET /sweeps/{id}/scores`: the cells ranked by the fair CRPS of their seeds
    /// against the observations of `metric`.
    pub async fn scores(&self, id: i64, metric: &str, pool: Pool) -> Result<Scores, ClientError> {
        let resp = self
            .http
            .get(self.url(&format!("/sweeps/{id}/scores")))
            .query(&[("metric", metric), ("pool", pool.as_str())])
            .send()
            .await?;
        Self::decode(resp).await
    }

    /// `GET /sweeps/{id}/cells`: the cells with their parameters and dimensionless
    /// numbers.
    pub async fn cells(&self, id: i64) -> Result<CellList, ClientError> {
        self.get(&format!("/sweeps/{id}/cells")).await
    }

    /// `GET /sweeps/{id}/contrasts`: cell `a` of sweep `id` minus cell `b` (of sweep
    /// `b_sweep`, default the same) of `metric`, per output time with 95 % intervals.
    pub async fn contrast(
        &self,
        id: i64,
        metric: &str,
        a: &str,
        b: &str,
        b_sweep: Option<i64>,
    ) -> Result<Contrast, ClientError> {
        self.contrast_pooled(id, metric, a, b, b_sweep, Pool::Sweep)
            .await
    }

    /// [`Client::contrast`] with each side drawing on the runs `pool` says.
    pub async fn contrast_pooled(
        &self,
        id: i64,
        metric: &str,
        a: &str,
        b: &str,
        b_sweep: Option<i64>,
        pool: Pool,
    ) -> Result<Contrast, ClientError> {
        self.contrast_query(id, metric, a, b, b_sweep, pool, None)
            .await
    }

    /// [`Client::contrast_pooled`] with the summary contrast over `window`: each seed's
    /// time average over [from_s, to_s], their difference with a permutation test and a
    /// t interval, and with a margin the equivalence test (`Contrast::summary`).
    #[allow(clippy::too_many_arguments)]
    pub async fn contrast_summary(
        &self,
        id: i64,
        metric: &str,
        a: &str,
        b: &str,
        b_sweep: Option<i64>,
        pool: Pool,
        window: SummaryWindow,
    ) -> Result<Contrast, ClientError> {
        self.contrast_query(id, metric, a, b, b_sweep, pool, Some(window))
            .await
    }

    /// `GET /sweeps/{id}/contrasts` with every query parameter it takes.
    #[allow(clippy::too_many_arguments)]
    async fn contrast_query(
        &self,
        id: i64,
        metric: &str,
        a: &str,
        b: &str,
        b_sweep: Option<i64>,
        pool: Pool,
        window: Option<SummaryWindow>,
    ) -> Result<Contrast, ClientError> {
        let mut q = vec![
            ("metric", metric.to_string()),
            ("a", a.to_string()),
            ("b", b.to_string()),
            ("pool", pool.to_string()),
        ];
        if let Some(s) = b_sweep {
            q.push(("b_sweep", s.to_string()));
        }
        if let Some(w) = window {
            q.push(("from_s", w.from_s.to_string()));
            q.push(("to_s", w.to_s.to_string()));
            if let Some(m) = w.margin {
                q.push(("margin", m.to_string()));
            }
        }
        let resp = self
            .http
            .get(self.url(&format!("/sweeps/{id}/contrasts")))
            .query(&q)
            .send()
            .await?;
        Self::decode(resp).await
    }

    /// A CSV download as a streaming response (read it with `chunk()`).
    pub async fn download(
        &self,
        id: i64,
        what: Download,
    ) -> Result<reqwest::Response, ClientError> {
        let resp = self
            .http
            .get(self.url(&format!("/sweeps/{id}/{}", what.file_name())))
            .timeout(Duration::from_secs(24 * 3600))
            .send()
            .await?;
        Self::check(resp).await
    }

    /// A CSV download read whole into a string (small sweeps, tests).
    pub async fn download_text(&self, id: i64, what: Download) -> Result<String, ClientError> {
        Ok(self.download(id, what).await?.text().await?)
    }

    // ---- runs ----

    pub async fn run(&self, id: i64) -> Result<RunView, ClientError> {
        self.get(&format!("/runs/{id}")).await
    }

    pub async fn timeseries(&self, id: i64) -> Result<TimeSeries, ClientError> {
        self.get(&format!("/runs/{id}/timeseries")).await
    }

    pub async fn timeseries_csv(&self, id: i64) -> Result<String, ClientError> {
        let resp = self
            .http
            .get(self.url(&format!("/runs/{id}/timeseries")))
            .header("Accept", "text/csv")
            .send()
            .await?;
        Ok(Self::check(resp).await?.text().await?)
    }

    // ---- worker protocol ----

    pub async fn register(&self, req: &RegisterWorker) -> Result<WorkerRegistered, ClientError> {
        self.post("/workers/register", req).await
    }

    /// Long-polls for a run: `None` when nothing came within `wait_s`.
    pub async fn claim(&self, worker_id: i64, wait_s: f64) -> Result<Option<Lease>, ClientError> {
        let resp = self
            .http
            .post(self.url(&format!("/workers/{worker_id}/claim")))
            .json(&ClaimRequest { wait_s })
            .timeout(Duration::from_secs_f64(wait_s.max(0.0) + 30.0))
            .send()
            .await?;
        if resp.status() == reqwest::StatusCode::NO_CONTENT {
            return Ok(None);
        }
        Ok(Some(Self::decode(resp).await?))
    }

    pub async fn heartbeat(
        &self,
        run_id: i64,
        hb: &Heartbeat,
    ) -> Result<HeartbeatReply, ClientError> {
        self.post(&format!("/runs/{run_id}/heartbeat"), hb).await
    }

    /// `PUT /runs/{id}/checkpoint`: stores `bytes` as the run's latest checkpoint.
    pub async fn upload_checkpoint(
        &self,
        run_id: i64,
        meta: &CheckpointUpload,
        bytes: Vec<u8>,
    ) -> Result<CheckpointInfo, ClientError> {
        use crate::checkpoint as h;
        let resp = self
            .http
            .put(self.url(&format!("/runs/{run_id}/checkpoint")))
            .header(h::LEASE_TOKEN_HEADER, &meta.lease_token)
            .header(h::SHA256_HEADER, h::sha256_hex(&bytes))
            .header(h::T_HEADER, meta.t_s.to_string())
            .header(h::OUTPUTS_HEADER, meta.outputs.to_string())
            .header("Content-Type", "application/octet-stream")
            .timeout(Duration::from_secs(300))
            .body(bytes)
            .send()
            .await?;
        Self::decode(resp).await
    }

    /// `GET /runs/{id}/checkpoint`: the run's latest checkpoint and the SHA-256 the
    /// server stored with it (the caller checks the bytes against it).
    pub async fn download_checkpoint(
        &self,
        run_id: i64,
        lease_token: &str,
    ) -> Result<(Vec<u8>, String), ClientError> {
        use crate::checkpoint as h;
        let resp = self
            .http
            .get(self.url(&format!("/runs/{run_id}/checkpoint")))
            .header(h::LEASE_TOKEN_HEADER, lease_token)
            .timeout(Duration::from_secs(300))
            .send()
            .await?;
        let resp = Self::check(resp).await?;
        let sha = resp
            .headers()
            .get(h::SHA256_HEADER)
            .and_then(|v| v.to_str().ok())
            .unwrap_or_default()
            .to_string();
        Ok((resp.bytes().await?.to_vec(), sha))
    }

    /// `PUT /runs/{id}/snapshots/{index}/{kind}`: stores one file (`kind` `png` or
    /// `vtu`) of the leased run's snapshot `index`.
    pub async fn upload_snapshot(
        &self,
        run_id: i64,
        lease_token: &str,
        index: u32,
        kind: &str,
        bytes: Vec<u8>,
    ) -> Result<SnapshotView, ClientError> {
        let resp = self
            .http
            .put(self.url(&format!("/runs/{run_id}/snapshots/{index}/{kind}")))
            .header(crate::checkpoint::LEASE_TOKEN_HEADER, lease_token)
            .header("Content-Type", "application/octet-stream")
            .timeout(Duration::from_secs(300))
            .body(bytes)
            .send()
            .await?;
        Self::decode(resp).await
    }

    /// `GET /runs/{id}/snapshots`.
    pub async fn snapshots(&self, run_id: i64) -> Result<SnapshotList, ClientError> {
        self.get(&format!("/runs/{run_id}/snapshots")).await
    }

    /// The bytes of one snapshot file (`kind` `png` or `vtu`).
    pub async fn snapshot_file(
        &self,
        run_id: i64,
        index: u32,
        kind: &str,
    ) -> Result<Vec<u8>, ClientError> {
        let resp = self
            .http
            .get(self.url(&format!("/runs/{run_id}/snapshots/{index}/{kind}")))
            .timeout(Duration::from_secs(300))
            .send()
            .await?;
        Ok(Self::check(resp).await?.bytes().await?.to_vec())
    }

    pub async fn upload_samples(
        &self,
        run_id: i64,
        batch: &SampleBatch,
    ) -> Result<SamplesAccepted, ClientError> {
        self.post(&format!("/runs/{run_id}/samples"), batch).await
    }

    pub async fn complete(
        &self,
        run_id: i64,
        req: &CompleteRun,
    ) -> Result<RunStateReply, ClientError> {
        self.post(&format!("/runs/{run_id}/complete"), req).await
    }

    pub async fn fail(&self, run_id: i64, req: &FailRun) -> Result<RunStateReply, ClientError> {
        self.post(&format!("/runs/{run_id}/fail"), req).await
    }

    pub async fn release(
        &self,
        run_id: i64,
        req: &ReleaseRun,
    ) -> Result<RunStateReply, ClientError> {
        self.post(&format!("/runs/{run_id}/release"), req).await
    }
}
