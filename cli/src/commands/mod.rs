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
use raftsweep_api::{Client, ClientError};
use std::io::Write;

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
