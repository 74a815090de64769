//! What the CLI prints when something goes wrong, and its exit code.
//!
//! Exit codes: 2 for a usage or validation problem (a bad file, bad JSON, a bad URL,
//! a 400 or 422 from the server), 1 for everything else (the server unreachable, a
//! 404, a 409, a 5xx, an interrupted download).

use raftsweep_api::ClientError;
use std::error::Error as _;
use std::fmt;

/// A failure of a command: the lines to print on stderr and the exit code.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CliError {
    /// Each line already starts with `error: `.
    pub lines: Vec<String>,
    pub code: u8,
}

impl CliError {
    /// A usage or input problem (exit 2).
    pub fn usage(message: impl fmt::Display) -> Self {
        Self {
            lines: vec![format!("error: {message}")],
            code: 2,
        }
    }

    /// Any other failure (exit 1).
    pub fn failure(message: impl fmt::Display) -> Self {
        Self {
            lines: vec![format!("error: {message}")],
            code: 1,
        }
    }

    /// The message for a failed call to the server at `base`.
    pub fn from_client(e: &ClientError, base: &str) -> Self {
        match e {
            ClientError::Problem(p) => {
                let code = if is_validation(p.status) { 2 } else { 1 };
                let lines = if p.errors.is_empty() {
                    let mut line = format!("error: {} {}", p.status, p.title);
                    if let Some(d) = p.detail.as_deref().filter(|d| !d.is_empty()) {
                        line += &format!(": {d}");
                    }
                    vec![line]
                } else {
                    p.errors
                        .iter()
                        .map(|f| format!("error: {}: {}", f.field, f.reason))
                        .collect()
                };
                Self { lines, code }
            }
            ClientError::Status { status, body } => {
                let body = body.trim();
                let mut line = format!("error: {status}");
                if let Some(reason) = reqwest::StatusCode::from_u16(*status)
                    .ok()
                    .and_then(|s| s.canonical_reason())
                {
                    line += &format!(" {reason}");
                }
                if !body.is_empty() {
                    line += &format!(": {}", crate::format::truncate(body, 200));
                }
                Self {
                    lines: vec![line],
                    code: if is_validation(*status) { 2 } else { 1 },
                }
            }
            ClientError::Transport(t) if t.is_decode() => {
                Self::failure(format!("unexpected reply from {base}: {}", cause_chain(t)))
            }
            ClientError::Transport(t) => {
                Self::failure(format!("cannot reach {base}: {}", root_cause(t)))
            }
            ClientError::Url(u) => Self::usage(format!("invalid server URL: {u}")),
        }
    }
}

fn is_validation(status: u16) -> bool {
    status == 400 || status == 422
}

/// The innermost cause of a transport error (`Connection refused (os error 111)`),
/// which says more than reqwest's top line (`error sending request for url …`).
pub fn root_cause(e: &reqwest::Error) -> String {
    let mut cause: &dyn std::error::Error = e;
    while let Some(next) = cause.source() {
        cause = next;
    }
    let text = cause.to_string();
    if e.is_timeout() && !text.contains("timed out") {
        format!("timed out ({text})")
    } else {
        text
    }
}

/// Every cause of an error, joined with `: `.
pub fn cause_chain(e: &reqwest::Error) -> String {
    let mut parts = vec![e.to_string()];
    let mut cause = e.source();
    while let Some(c) = cause {
        parts.push(c.to_string());
        cause = c.source();
    }
    parts.join(": ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use raftsweep_api::{FieldError, Problem};

    fn problem(
        status: u16,
        title: &str,
        detail: Option<&str>,
        errors: Vec<FieldError>,
    ) -> ClientError {
        ClientError::Problem(Problem {
            kind: "/problems/x".into(),
            title: title.into(),
            status,
            detail: detail.map(String::from),
            errors,
        })
    }

    #[test]
    fn a_422_prints_one_line_per_field_and_exits_2() {
        let e = problem(
            422,
            "Validation failed",
            Some("2 fields"),
            vec![
                FieldError::new("/eta_lo_pa_s_m/min", "must be positive, got -1"),
                FieldError::new("/seeds", "must not be empty"),
            ],
        );
        let c = CliError::from_client(&e, "http://x");
        assert_eq!(
            c.lines,
            vec![
                "error: /eta_lo_pa_s_m/min: must be positive, got -1",
                "error: /seeds: must not be empty"
            ]
        );
        assert_eq!(c.code, 2);
    }

    #[test]
    fn other_problems_print_status_title_and_detail_and_exit_1() {
        let c = CliError::from_client(
            &problem(404, "Not Found", Some("no sweep 99"), vec![]),
            "http://x",
        );
        assert_eq!(c.lines, vec!["error: 404 Not Found: no sweep 99"]);
        assert_eq!(c.code, 1);
        let c = CliError::from_client(&problem(409, "Conflict", None, vec![]), "http://x");
        assert_eq!(c.lines, vec!["error: 409 Conflict"]);
    }

    #[test]
    fn a_reply_that_is_not_a_problem_shows_its_status_and_body() {
        let e = ClientError::Status {
            status: 502,
            body: "Bad gateway\n".into(),
        };
        let c = CliError::from_client(&e, "http://x");
        assert_eq!(c.lines, vec!["error: 502 Bad Gateway: Bad gateway"]);
        assert_eq!(c.code, 1);
    }

    #[tokio::test]
    async fn an_unreachable_server_is_named_in_one_line() {
        let port = {
            let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
            l.local_addr().unwrap().port()
        };
        let base = format!("http://127.0.0.1:{port}");
        let client = raftsweep_api::Client::new(&base).unwrap();
        let e = client.health().await.unwrap_err();
        let c = CliError::from_client(&e, client.base());
        assert_eq!(c.lines.len(), 1);
        assert!(
            c.lines[0].starts_with(&format!("error: cannot reach {base}: ")),
            "{}",
            c.lines[0]
        );
        assert!(
            c.lines[0].to_lowercase().contains("refused"),
            "{}",
            c.lines[0]
        );
        assert_eq!(c.code, 1);
    }

    #[test]
    fn a_bad_url_is_a_usage_error() {
        let e = raftsweep_api::Client::new("ftp://x").unwrap_err();
        let c = CliError::from_client(&e, "ftp://x");
        assert_eq!(c.code, 2);
        assert!(
            c.lines[0].starts_with("error: invalid server URL: "),
            "{}",
            c.lines[0]
        );
    }
}
