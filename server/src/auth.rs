//! Bearer tokens with roles (service.md, "Authentication").
//!
//! A token is a random secret shown once when created; the database keeps only
//! its SHA-256, its name and its role. Once any token has been stored every request
//! needs one (`/healthz`, `/readyz` and the dashboard's static pages aside): 401 without
//! or with an unknown or revoked token, 403 with a role that may not do what was asked.
//! Authorization never widens while the server runs: revoking the last token locks the
//! server (only the in-process token gets in), and a server listening beyond loopback
//! never serves anonymously unless started with `--insecure-no-auth`. Only a database
//! that never held a token, on loopback, is open ([`crate::startup`] refuses any other
//! address without an active token).
//!
//! Roles: `read` (every GET), `submit` (read, and create and control sweeps and
//! observations), `worker` (the worker protocol only). The in-process workers and the
//! `--submit` job use a token made at start-up and held only in memory.
//! Rejected: per-user passwords and sessions — the clients are programs (CLI, workers,
//! scripts), and a bearer token in a file or environment variable is what they carry.

use crate::domain::secret::hash_token;
use crate::error::ApiError;
use crate::state::AppState;
use axum::extract::{Request, State};
use axum::http::{Method, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

/// What a token may do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Every GET: sweeps, runs, statistics, exports, metrics.
    Read,
    /// Read, and create, cancel, pause, resume and retry sweeps, post and delete
    /// observations.
    Submit,
    /// The worker protocol only: register, claim, heartbeat, samples, complete, fail,
    /// release.
    Worker,
    /// The in-process token: everything (never stored).
    Local,
}

impl Role {
    pub const STORED: [Role; 3] = [Role::Read, Role::Submit, Role::Worker];

    pub fn as_str(self) -> &'static str {
        match self {
            Role::Read => "read",
            Role::Submit => "submit",
            Role::Worker => "worker",
            Role::Local => "local",
        }
    }

    /// A stored role by name.
    pub fn parse(s: &str) -> Option<Role> {
        Role::STORED.into_iter().find(|r| r.as_str() == s)
    }

    fn allows(self, need: Access) -> bool {
        matches!(
            (self, need),
            (Role::Local, _)
                | (Role::Read | Role::Submit, Access::Read)
                | (Role::Submit, Access::Submit)
                | (Role::Worker, Access::Worker)
        )
    }
}

/// What a request needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    /// Nothing: health checks, the OpenAPI document and the dashboard's static pages
    /// (they hold no data; the page asks for a token when the API answers 401).
    Open,
    Read,
    Submit,
    Worker,
}

/// The access `method` on `path` needs.
pub fn access_for(method: &Method, path: &str) -> Access {
    let api = raftsweep_api::API_PREFIX;
    let Some(rest) = path.strip_prefix(api) else {
        return match path {
            "/metrics" => Access::Read,
            _ => Access::Open,
        };
    };
    let worker_write = rest.starts_with("/workers/")
        || (rest.starts_with("/runs/")
            && [
                "/heartbeat",
                "/samples",
                "/checkpoint",
                "/complete",
                "/fail",
                "/release",
            ]
            .iter()
            .any(|end| rest.ends_with(end)))
        // A snapshot's upload; its download is a read.
        || (rest.starts_with("/runs/") && rest.contains("/snapshots/") && method == Method::PUT);
    if rest == "/openapi.json" {
        // The description of the API holds no data; clients fetch it to learn the API.
        Access::Open
    } else if worker_write {
        Access::Worker
    } else if method == Method::GET || method == Method::HEAD {
        Access::Read
    } else {
        Access::Submit
    }
}

/// Who made a request: a stored token's name and role, the in-process token, or
/// nobody (no tokens exist).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Caller {
    Token { name: String, role: Role },
    Anonymous,
}

impl Caller {
    /// The token name a write is attributed to (`None` without tokens).
    pub fn name(&self) -> Option<&str> {
        match self {
            Caller::Token { name, .. } => Some(name),
            Caller::Anonymous => None,
        }
    }

    /// Whether this caller may act for every worker: anyone while no tokens exist, and
    /// the in-process token.
    pub fn owns_every_worker(&self) -> bool {
        matches!(
            self,
            Caller::Anonymous
                | Caller::Token {
                    role: Role::Local,
                    ..
                }
        )
    }

    /// Whether this caller may act for a worker registered by `owner`: the token that
    /// registered it, or a caller that [owns every worker](Self::owns_every_worker).
    pub fn owns_worker(&self, owner: Option<&str>) -> bool {
        match self {
            Caller::Token { name, .. } if !self.owns_every_worker() => owner == Some(name.as_str()),
            _ => true,
        }
    }
}

/// The bearer token of a request, if it sent one.
fn bearer(req: &Request) -> Option<&str> {
    let value = req.headers().get(header::AUTHORIZATION)?.to_str().ok()?;
    let (scheme, token) = value.split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| token.trim())
}

/// Middleware: finds the caller, checks the route's access, and leaves the [`Caller`]
/// in the request's extensions for handlers that attribute or fence by it.
pub async fn authorize(State(state): State<AppState>, mut req: Request, next: Next) -> Response {
    let need = access_for(req.method(), req.uri().path());
    if need == Access::Open {
        return next.run(req).await;
    }
    let caller = match identify(&state, bearer(&req)).await {
        Ok(c) => c,
        Err(e) => return e.into_response(),
    };
    if let Caller::Token { name, role } = &caller
        && !role.allows(need)
    {
        return ApiError::Forbidden(format!(
            "the token {name:?} has role {}, which may not do this",
            role.as_str()
        ))
        .into_response();
    }
    req.extensions_mut().insert(caller);
    next.run(req).await
}

async fn identify(state: &AppState, presented: Option<&str>) -> Result<Caller, ApiError> {
    if let Some(token) = presented {
        if token == &*state.local_token {
            return Ok(Caller::Token {
                name: "local".into(),
                role: Role::Local,
            });
        }
        let mut conn = state.db.auth.acquire().await?;
        return match crate::store::tokens::find_active(&mut conn, &hash_token(token)).await? {
            Some((name, role)) => Ok(Caller::Token {
                name,
                role: Role::parse(&role).ok_or_else(|| {
                    ApiError::Internal(anyhow::anyhow!("stored token role {role:?}"))
                })?,
            }),
            None => Err(ApiError::Unauthorized(
                "the token is unknown or revoked".into(),
            )),
        };
    }
    let needs_token = if state.anonymous_allowed {
        let mut conn = state.db.auth.acquire().await?;
        crate::store::tokens::any_ever(&mut conn).await?
    } else {
        true
    };
    if needs_token {
        Err(ApiError::Unauthorized(
            "this server needs a token: send `Authorization: Bearer TOKEN` (the CLI and \
             workers read --token, RAFTSWEEP_TOKEN or --token-file)"
                .into(),
        ))
    } else {
        Ok(Caller::Anonymous)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn routes_need_the_access_of_what_they_do() {
        let get = Method::GET;
        let post = Method::POST;
        assert_eq!(access_for(&get, "/healthz"), Access::Open);
        assert_eq!(
            access_for(&get, "/sweeps/3"),
            Access::Open,
            "dashboard page"
        );
        assert_eq!(access_for(&get, "/metrics"), Access::Read);
        assert_eq!(access_for(&get, "/api/v1/openapi.json"), Access::Open);
        assert_eq!(access_for(&get, "/api/v1/sweeps/3/stats"), Access::Read);
        assert_eq!(access_for(&post, "/api/v1/sweeps"), Access::Submit);
        assert_eq!(access_for(&post, "/api/v1/sweeps/3/cancel"), Access::Submit);
        assert_eq!(
            access_for(&Method::DELETE, "/api/v1/sweeps/3/observations"),
            Access::Submit
        );
        assert_eq!(
            access_for(&post, "/api/v1/workers/register"),
            Access::Worker
        );
        assert_eq!(access_for(&post, "/api/v1/workers/4/claim"), Access::Worker);
        assert_eq!(access_for(&post, "/api/v1/runs/9/samples"), Access::Worker);
        assert_eq!(access_for(&get, "/api/v1/runs/9"), Access::Read);
    }

    #[test]
    fn roles_allow_only_their_part() {
        assert!(Role::Read.allows(Access::Read) && !Role::Read.allows(Access::Submit));
        assert!(Role::Submit.allows(Access::Read) && Role::Submit.allows(Access::Submit));
        assert!(!Role::Submit.allows(Access::Worker));
        assert!(Role::Worker.allows(Access::Worker) && !Role::Worker.allows(Access::Read));
        assert!(Role::Local.allows(Access::Worker) && Role::Local.allows(Access::Submit));
    }

    #[test]
    fn a_worker_belongs_to_the_token_that_registered_it() {
        let w = Caller::Token {
            name: "node-a".into(),
            role: Role::Worker,
        };
        assert!(w.owns_worker(Some("node-a")));
        assert!(!w.owns_worker(Some("node-b")));
        assert!(!w.owns_worker(None));
        assert!(Caller::Anonymous.owns_worker(Some("node-a")));
    }
}
