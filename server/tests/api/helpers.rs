//! Spawning the app and acting as a worker.

use raftsweep_api::types::{
    Heartbeat, Lease, Progress, RegisterWorker, SampleBatch, SampleRecord, SweepView,
};
use raftsweep_api::{Client, Sample};
use raftsweep_server::{AppState, Application, ServerConfig, reaper};
use serde_json::{Value, json};
use tokio::task::JoinHandle;

/// A running server on a fresh database; stops when dropped.
pub struct TestApp {
    pub address: String,
    pub client: Client,
    pub http: reqwest::Client,
    pub state: AppState,
    pub _dir: tempfile::TempDir,
    api: JoinHandle<anyhow::Result<()>>,
    reaper: JoinHandle<anyhow::Result<()>>,
}

impl Drop for TestApp {
    fn drop(&mut self) {
        self.state.shutdown.cancel();
        self.api.abort();
        self.reaper.abort();
    }
}

/// The defaults with no local workers.
pub async fn spawn_app() -> TestApp {
    spawn_app_with(|_| {}).await
}

/// The defaults, changed by `tweak`, with no local workers.
pub async fn spawn_app_with(tweak: impl FnOnce(&mut ServerConfig)) -> TestApp {
    let dir = tempfile::tempdir().unwrap();
    let db_path = dir.path().join("raftsweep.db");
    let mut config = ServerConfig::for_tests(&db_path);
    tweak(&mut config);
    spawn_on(config, dir).await
}

pub async fn spawn_on(config: ServerConfig, dir: tempfile::TempDir) -> TestApp {
    let app = Application::build(config).await.expect("build");
    let address = app.url();
    let state = app.state();
    let reaper = tokio::spawn(reaper::run_until_stopped(
        state.clone(),
        state.shutdown.clone(),
    ));
    let api = tokio::spawn(app.run_until_stopped());
    TestApp {
        client: Client::new(&address).unwrap(),
        http: reqwest::Client::new(),
        address,
        state,
        _dir: dir,
        api,
        reaper,
    }
}

impl TestApp {
    /// `{address}/api/v1{path}`.
    pub fn url(&self, path: &str) -> String {
        format!("{}/api/v1{path}", self.address)
    }

    /// Stops serving and waits for the server task (the database stays on disk).
    pub async fn stop(mut self) -> tempfile::TempDir {
        self.state.shutdown.cancel();
        let api = std::mem::replace(&mut self.api, tokio::spawn(async { Ok(()) }));
        api.await.unwrap().unwrap();
        self.state.db.close().await;
        let dir = tempfile::tempdir().unwrap();
        std::mem::replace(&mut self._dir, dir)
    }

    pub async fn create(&self, spec: &Value) -> SweepView {
        self.client
            .create_sweep(spec, None)
            .await
            .expect("create sweep")
    }

    pub async fn register(&self, name: &str) -> i64 {
        self.client
            .register(&RegisterWorker {
                name: name.into(),
                host: "test".into(),
                concurrency: 1,
                version: "test".into(),
            })
            .await
            .unwrap()
            .worker_id
    }

    pub async fn claim(&self, worker: i64) -> Option<Lease> {
        self.client.claim(worker, 0.0).await.unwrap()
    }

    pub async fn heartbeat(
        &self,
        lease: &Lease,
        t_s: f64,
    ) -> Result<raftsweep_api::types::HeartbeatReply, raftsweep_api::ClientError> {
        self.client
            .heartbeat(
                lease.run_id,
                &Heartbeat {
                    lease_token: lease.lease_token.clone(),
                    progress: Progress {
                        t_s,
                        t_final_s: lease.config.t_final_s,
                        steps: 10,
                        wall_s: 0.5,
                    },
                },
            )
            .await
    }

    pub async fn upload(
        &self,
        lease: &Lease,
        samples: Vec<SampleRecord>,
    ) -> Result<raftsweep_api::types::SamplesAccepted, raftsweep_api::ClientError> {
        self.client
            .upload_samples(
                lease.run_id,
                &SampleBatch {
                    lease_token: lease.lease_token.clone(),
                    attempt: lease.attempt,
                    samples,
                },
            )
            .await
    }

    /// Completes a leased run that uploaded `outputs` samples.
    pub async fn complete(&self, lease: &Lease, outputs: u32) {
        self.client
            .complete(
                lease.run_id,
                &raftsweep_api::types::CompleteRun {
                    lease_token: lease.lease_token.clone(),
                    outputs,
                    // What a worker's summary says of its solver (results are reused
                    // only between runs of one solver version).
                    summary: json!({"solver_version": raftsweep_api::SOLVER_VERSION}),
                },
            )
            .await
            .expect("complete run");
    }

    /// Raw JSON of `GET path`.
    pub async fn get_json(&self, path: &str) -> (u16, Value) {
        let r = self.http.get(self.url(path)).send().await.unwrap();
        let status = r.status().as_u16();
        (status, r.json().await.unwrap_or(Value::Null))
    }
}

/// A small sweep: 2 cells (η_lo) × `seeds` seeds of a level-2 CH run with outputs at
/// t = 0, 0.5, 1 s.
pub fn spec(seeds: u32) -> Value {
    json!({
        "name": "test",
        "composition": "1:1:15",
        "temperature_c": 25,
        "eta_lo_pa_s_m": [1e-8, 2e-8],
        "seeds": {"count": seeds, "start": 1},
        "solver": {"model": "ch", "level": 2, "t_final_s": 1, "output_every_s": 0.5}
    })
}

/// The next claimable run of the cell with `eta_lo` of the sweep of [`spec`]: runs are
/// claimed seed by seed across the cells, so the other cell's runs claimed on the way
/// are left running without samples.
pub async fn claim_cell(app: &TestApp, worker: i64, eta_lo: f64) -> Lease {
    loop {
        let lease = app
            .claim(worker)
            .await
            .expect("a run of that cell is queued");
        if lease.config.eta_lo_pa_s_m == eta_lo {
            return lease;
        }
    }
}

/// A one-run sweep.
pub fn one_run_spec() -> Value {
    json!({
        "composition": "1:1:15",
        "eta_lo_pa_s_m": [1e-8],
        "seeds": [7],
        "solver": {"level": 2, "t_final_s": 1, "output_every_s": 0.5}
    })
}

/// A sample at `t_s` with energy `e` and `domains` l_o domains.
pub fn sample(output_index: u32, t_s: f64, e: f64, domains: u32) -> SampleRecord {
    SampleRecord {
        output_index,
        sample: Sample {
            t_s,
            dt_s: 1e-3,
            step: 10 * u64::from(output_index),
            area_fraction: 0.29,
            energy_ch: e,
            domains_lo: domains,
            domains_ld: 1,
            domain_count: domains,
            wall_s: 0.1 * (f64::from(output_index) + 1.0),
            ..Sample::default()
        },
    }
}

/// Samples of a run of [`spec`] with these l_o domain counts at t = 0, 0.5, 1 s.
pub fn counted_samples(counts: &[u32]) -> Vec<SampleRecord> {
    counts
        .iter()
        .enumerate()
        .map(|(i, &n)| sample(i as u32, 0.5 * i as f64, 1.0, n))
        .collect()
}

/// The status of a problem reply.
pub fn problem_status(e: &raftsweep_api::ClientError) -> u16 {
    match e {
        raftsweep_api::ClientError::Problem(p) => p.status,
        other => panic!("not a problem: {other:?}"),
    }
}

/// The fields a problem reply names.
pub fn problem_fields(e: &raftsweep_api::ClientError) -> Vec<String> {
    match e {
        raftsweep_api::ClientError::Problem(p) => {
            p.errors.iter().map(|f| f.field.clone()).collect()
        }
        other => panic!("not a problem: {other:?}"),
    }
}

/// The three samples of a run of [`spec`] (t = 0, 0.5, 1) with energies `e`.
pub fn three_samples(e: [f64; 3]) -> Vec<SampleRecord> {
    vec![
        sample(0, 0.0, e[0], 10),
        sample(1, 0.5, e[1], 5),
        sample(2, 1.0, e[2], 2),
    ]
}

impl TestApp {
    /// Stops this server and starts a new one on the same database file.
    pub async fn restart(self) -> TestApp {
        let config = (*self.state.config).clone();
        let dir = self.stop().await;
        spawn_on(config, dir).await
    }
}
