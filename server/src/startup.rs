//! Building and serving the application: `Application::build` opens and migrates the
//! database and binds the listener (port 0 picks a free one, see [`Application::port`]);
//! [`Application::run_until_stopped`] serves until the shutdown token is cancelled.

use crate::config::ServerConfig;
use crate::connections::{self, ConnectionLimits};
use crate::dashboard;
use crate::error::{ApiError, problem_response};
use crate::openapi;
use crate::routes;
use crate::state::AppState;
use crate::store::Db;
use anyhow::Context;
use axum::Router;
use axum::extract::{Request, State};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use std::net::SocketAddr;
use std::time::Duration;
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;
use tower_http::trace::TraceLayer;

/// A bound, migrated server that has not started serving yet.
pub struct Application {
    listener: TcpListener,
    address: SocketAddr,
    state: AppState,
}

impl Application {
    /// Validates the configuration, opens (creating and migrating) the database and
    /// binds the listen address.
    pub async fn build(config: ServerConfig) -> anyhow::Result<Self> {
        config.validate()?;
        let listen = config.listen_addr()?;
        let db = Db::open_with(&config.db, config.synchronous).await?;
        let listener = TcpListener::bind(&listen)
            .await
            .with_context(|| format!("binding {listen}"))?;
        let address = listener.local_addr().context("reading the bound address")?;
        if !address.ip().is_loopback() && !config.insecure_no_auth {
            let mut conn = db.reader.acquire().await?;
            if !crate::store::tokens::any_active(&mut conn).await? {
                anyhow::bail!(
                    "refusing to listen on {address} without tokens: anyone who reaches it could \
                     read, cancel and fake results. Create one with `raftsweep-server token create \
                     --db {} --role submit` (and one per worker machine with --role worker), or \
                     pass --insecure-no-auth",
                    config.db_display()
                );
            }
        }
        tracing::info!(db = %config.db_display(), %address, "database ready");
        let anonymous_allowed = address.ip().is_loopback() || config.insecure_no_auth;
        let mut state = AppState::new(db, config);
        state.anonymous_allowed = anonymous_allowed;
        Ok(Self {
            listener,
            address,
            state,
        })
    }

    /// The bound port (the real one when `--listen` asked for port 0).
    pub fn port(&self) -> u16 {
        self.address.port()
    }

    /// The bound socket address.
    pub fn local_addr(&self) -> SocketAddr {
        self.address
    }

    /// `http://HOST:PORT` of the bound address.
    pub fn url(&self) -> String {
        format!("http://{}", self.address)
    }

    /// The URL a client on this machine reaches the server at: the bound address, with
    /// an unspecified host (`0.0.0.0`, `::`) replaced by loopback.
    pub fn local_url(&self) -> String {
        let mut a = self.address;
        if a.ip().is_unspecified() {
            a.set_ip(match a.ip() {
                std::net::IpAddr::V4(_) => std::net::Ipv4Addr::LOCALHOST.into(),
                std::net::IpAddr::V6(_) => std::net::Ipv6Addr::LOCALHOST.into(),
            });
        }
        format!("http://{a}")
    }

    /// The shared state (for the reaper and tests).
    pub fn state(&self) -> AppState {
        self.state.clone()
    }

    /// Cancel to stop serving (in-flight requests finish; long-polls return 204).
    pub fn shutdown_token(&self) -> CancellationToken {
        self.state.shutdown.clone()
    }

    /// Serves the API until the shutdown token is cancelled, then drains in-flight
    /// requests (at most [`connections::DRAIN_TIMEOUT`]).
    pub async fn run_until_stopped(self) -> anyhow::Result<()> {
        let shutdown = self.state.shutdown.clone();
        let router = api_router(self.state.clone());
        let limits = ConnectionLimits::for_process(self.state.config.max_connections);
        connections::serve(self.listener, router, limits, shutdown)
            .await
            .context("serving HTTP")?;
        tracing::info!("stopped serving");
        Ok(())
    }
}

/// Every route, with request tracing, status counting, token checks and problem+json
/// fallbacks.
pub fn api_router(state: AppState) -> Router {
    let api = Router::new()
        .merge(routes::sweeps::router())
        .merge(routes::calibrations::router())
        .merge(routes::runs::router())
        .merge(routes::workers::router())
        .merge(routes::exports::router())
        .merge(routes::figures::router())
        .merge(routes::slices::router())
        .merge(routes::observations::router())
        .merge(routes::contrasts::router())
        .merge(openapi::router());
    Router::new()
        .nest(raftsweep_api::API_PREFIX, api)
        .merge(routes::ops::router())
        .merge(dashboard::router())
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(middleware::from_fn_with_state(
            state.clone(),
            crate::auth::authorize,
        ))
        .layer(middleware::from_fn_with_state(state.clone(), deadline))
        .layer(middleware::from_fn_with_state(state.clone(), count_replies))
        .layer(TraceLayer::new_for_http())
        .with_state(state)
}

async fn not_found(req: Request) -> Response {
    ApiError::NotFound(format!(
        "no route for {} {}",
        req.method(),
        req.uri().path()
    ))
    .into_response()
}

async fn method_not_allowed(req: Request) -> Response {
    problem_response(&raftsweep_api::Problem {
        kind: "/problems/method-not-allowed".into(),
        title: "Method not allowed".into(),
        status: 405,
        detail: Some(format!(
            "{} is not allowed on {}",
            req.method(),
            req.uri().path()
        )),
        errors: vec![],
    })
}

/// Time a request may take to be answered, by route class: a checkpoint upload
/// [`UPLOAD_DEADLINE`], a claim its long-poll plus [`DEFAULT_DEADLINE`], anything else
/// [`DEFAULT_DEADLINE`]. A download's body is not covered: it is answered at once and
/// streamed at a rate floor ([`crate::csv_out::STALL_TIMEOUT`]).
pub fn deadline_for(method: &axum::http::Method, path: &str, max_poll: Duration) -> Duration {
    if method == axum::http::Method::PUT && path.ends_with("/checkpoint") {
        UPLOAD_DEADLINE
    } else if path.ends_with("/claim") {
        max_poll + DEFAULT_DEADLINE
    } else {
        DEFAULT_DEADLINE
    }
}

/// The deadline of most requests (a client sending its body slower than this is cut).
pub const DEFAULT_DEADLINE: Duration = Duration::from_secs(60);

/// The deadline of a checkpoint upload (256 MiB at 0.5 MB/s).
pub const UPLOAD_DEADLINE: Duration = Duration::from_secs(600);

async fn deadline(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let limit = deadline_for(req.method(), req.uri().path(), state.config.max_poll());
    match tokio::time::timeout(limit, next.run(req)).await {
        Ok(resp) => resp,
        Err(_) => ApiError::Timeout(format!(
            "the request was not complete within {} s",
            limit.as_secs()
        ))
        .into_response(),
    }
}

async fn count_replies(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let resp = next.run(req).await;
    state.metrics.count_http(resp.status().as_u16());
    resp
}
