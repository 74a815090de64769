//! The subcommands, one module per resource: [`sweeps`], [`downloads`], [`analysis`]
//! (observations, envelope, cells, contrasts), [`plot`] (the envelope figure and the
//! slice) and [`calibrations`]. Each writes its normal output to `out` (stdout) and
//! returns a [`CliError`] for `main` to print; progress bars draw on stderr.

pub mod analysis;
pub mod calibrations;
pub mod downloads;
pub mod plot;
pub mod sweeps;
#[cfg(test)]
mod tests;

pub use analysis::*;
pub use calibrations::*;
pub use downloads::*;
pub use plot::*;
pub use sweeps::*;

use crate::error::CliError;
use indicatif::{ProgressBar, ProgressStyle};
use raftsweep_api::{Client, ClientError};
use std::future::Future;
use std::io::Write;
use std::time::Duration;

/// The server URL used when none is given.
pub const DEFAULT_SERVER: &str = "http://127.0.0.1:8080";

/// What every command needs: the client and how to spell the server in hints.
pub struct Ctx {
    pub client: Client,
    /// `--server URL ` when the server is not the default, for the hints we print.
    pub server_flag: String,
}

impl Ctx {
    pub fn new(server: &str, token: Option<&str>) -> Result<Self, CliError> {
        let client =
            Client::with_token(server, token).map_err(|e| CliError::from_client(&e, server))?;
        let server_flag = if server.trim_end_matches('/') == DEFAULT_SERVER {
            String::new()
        } else {
            format!("--server {server} ")
        };
        Ok(Self {
            client,
            server_flag,
        })
    }

    fn err(&self, e: &ClientError) -> CliError {
        CliError::from_client(e, self.client.base())
    }
}

fn emit(out: &mut dyn Write, text: &str) -> Result<(), CliError> {
    out.write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .map_err(|e| CliError::failure(format!("writing output: {e}")))
}

/// Polls `fetch` every 2 s with a progress bar drawn from `template` until `show` says
/// the resource has ended: `show` sets the bar's length and position and returns its
/// status line and whether it ended. Without a terminal the line is printed whenever it
/// changes; while the server is unreachable the bar says so and polling goes on. Shared
/// by `status --watch`, `calibrate --watch` and `calibration --watch`.
pub(crate) async fn watch<T, Fut>(
    ctx: &Ctx,
    out: &mut dyn Write,
    template: &str,
    mut fetch: impl FnMut() -> Fut,
    mut show: impl FnMut(&T, &ProgressBar) -> (String, bool),
) -> Result<T, CliError>
where
    Fut: Future<Output = Result<T, ClientError>>,
{
    let bar = ProgressBar::new(1);
    bar.set_style(
        ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.enable_steady_tick(Duration::from_millis(200));
    let mut last_line = String::new();
    loop {
        match fetch().await {
            Ok(v) => {
                let (line, ended) = show(&v, &bar);
                if bar.is_hidden() && line != last_line {
                    emit(out, &format!("{line}\n"))?;
                }
                bar.set_message(line.clone());
                last_line = line;
                if ended {
                    bar.finish_and_clear();
                    return Ok(v);
                }
            }
            Err(e) if e.is_transient() => {
                let why = ctx.err(&e).lines.join("; ");
                bar.set_message(format!("{} (retrying)", why.trim_start_matches("error: ")));
            }
            Err(e) => {
                bar.abandon();
                return Err(ctx.err(&e));
            }
        }
        tokio::time::sleep(Duration::from_secs(2)).await;
    }
}
