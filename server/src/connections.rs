//! The connection loop (docs/service.md, "Limits"): each accepted socket is served by
//! hyper with a header-read timeout, at most [`ConnectionLimits::max`] sockets at once,
//! the peer's address in every request's extensions, and a bounded graceful drain.
//!
//! The header-read timer runs whenever the connection waits for a request head: on a
//! new socket and between keep-alive requests, so it is the idle timeout too. A client
//! that sends half a request, or connects and says nothing, is closed after
//! [`HEADER_READ_TIMEOUT`]. While the limit is reached, new sockets wait in the
//! kernel's accept queue instead of taking a descriptor.
//! Rejected: `axum::serve`, which runs hyper without a timer, so a half-sent request
//! holds its socket (and a file descriptor) for as long as the client wants.

use anyhow::Context;
use axum::Router;
use axum::body::Body;
use axum::extract::ConnectInfo;
use hyper::body::Incoming;
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto;
use hyper_util::server::graceful::GracefulShutdown;
use hyper_util::service::TowerToHyperService;
use std::sync::Arc;
use std::time::Duration;
use tokio::net::TcpListener;
use tokio::sync::Semaphore;
use tokio_util::sync::CancellationToken;
use tower::ServiceExt;

/// How long a connection may take to send a request head, and how long a keep-alive
/// connection may sit idle between requests.
pub const HEADER_READ_TIMEOUT: Duration = Duration::from_secs(10);

/// Descriptors kept free of client sockets: the database files, the WAL, logs, the
/// checkpoint files being written.
pub const RESERVED_DESCRIPTORS: u64 = 256;

/// How long a stopping server waits for in-flight requests and downloads before it
/// drops them.
pub const DRAIN_TIMEOUT: Duration = Duration::from_secs(10);

/// How many client sockets are served at once.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConnectionLimits {
    pub max: usize,
}

impl ConnectionLimits {
    /// `requested`, lowered to the process's descriptor limit minus
    /// [`RESERVED_DESCRIPTORS`] (so accepting can never exhaust the descriptors).
    pub fn for_process(requested: usize) -> Self {
        let fit = descriptor_limit()
            .map(|n| n.saturating_sub(RESERVED_DESCRIPTORS).max(16) as usize)
            .unwrap_or(requested);
        if fit < requested {
            tracing::warn!(
                requested,
                allowed = fit,
                "--max-connections lowered to fit the descriptor limit (ulimit -n)"
            );
        }
        Self {
            max: requested.min(fit),
        }
    }
}

/// The soft limit on open file descriptors, if the OS tells it.
fn descriptor_limit() -> Option<u64> {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes one rlimit through a valid pointer.
    let r = unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) };
    (r == 0 && lim.rlim_cur != libc::RLIM_INFINITY).then_some(lim.rlim_cur)
}

/// Serves `router` on `listener` until `shutdown` is cancelled, then stops accepting
/// and drains the open connections for at most [`DRAIN_TIMEOUT`].
pub async fn serve(
    listener: TcpListener,
    router: Router,
    limits: ConnectionLimits,
    shutdown: CancellationToken,
) -> anyhow::Result<()> {
    let slots = Arc::new(Semaphore::new(limits.max));
    let graceful = GracefulShutdown::new();
    let mut builder = auto::Builder::new(TokioExecutor::new());
    builder
        .http1()
        .timer(TokioTimer::new())
        .header_read_timeout(HEADER_READ_TIMEOUT);
    builder
        .http2()
        .timer(TokioTimer::new())
        .keep_alive_interval(Some(HEADER_READ_TIMEOUT));
    loop {
        let slot = tokio::select! {
            s = slots.clone().acquire_owned() => s.context("the connection slots closed")?,
            () = shutdown.cancelled() => break,
        };
        let (stream, peer) = tokio::select! {
            r = listener.accept() => match r {
                Ok(pair) => pair,
                Err(e) => {
                    // EMFILE and friends: back off instead of spinning; the socket stays
                    // in the accept queue.
                    tracing::warn!(error = %e, "accepting a connection failed");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    continue;
                }
            },
            () = shutdown.cancelled() => break,
        };
        let _ = stream.set_nodelay(true);
        let service = router
            .clone()
            .map_request(move |mut req: hyper::Request<Incoming>| {
                req.extensions_mut().insert(ConnectInfo(peer));
                req.map(Body::new)
            });
        let conn = builder
            .serve_connection(TokioIo::new(stream), TowerToHyperService::new(service))
            .into_owned();
        let conn = graceful.watch(conn);
        tokio::spawn(async move {
            if let Err(e) = conn.await {
                tracing::debug!(%peer, error = %e, "connection ended with an error");
            }
            drop(slot);
        });
    }
    drop(listener);
    if tokio::time::timeout(DRAIN_TIMEOUT, graceful.shutdown())
        .await
        .is_err()
    {
        tracing::warn!(
            "connections still open {} s after shutdown were dropped",
            DRAIN_TIMEOUT.as_secs()
        );
    }
    Ok(())
}
