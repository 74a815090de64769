//! `download`: a CSV export streamed to `FILE.part`, then renamed.

use super::{Ctx, emit};
use crate::error::CliError;
use crate::format::CsvCounter;
use raftsweep_api::client::Download;
use std::io::Write;
use std::path::{Path, PathBuf};
use tokio::io::AsyncWriteExt;

/// `download ID --what W --out FILE`: streams the CSV into `FILE.part`, then renames
/// it to FILE, so FILE is never half-written.
pub async fn download(
    ctx: &Ctx,
    id: i64,
    what: Download,
    path: &Path,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let resp = ctx
        .client
        .download(id, what)
        .await
        .map_err(|e| ctx.err(&e))?;
    let part = part_path(path);
    let result = stream_to(resp, &part).await;
    let counter = match result {
        Ok(c) => c,
        Err(e) => {
            let _ = tokio::fs::remove_file(&part).await;
            return Err(e);
        }
    };
    if let Err(e) = tokio::fs::rename(&part, path).await {
        let _ = tokio::fs::remove_file(&part).await;
        return Err(CliError::failure(format!("{}: {e}", path.display())));
    }
    emit(
        out,
        &format!(
            "wrote {} bytes, {} rows to {}\n",
            counter.bytes(),
            counter.rows(),
            path.display()
        ),
    )
}

/// `FILE.part` beside FILE.
pub fn part_path(path: &Path) -> PathBuf {
    let mut name = path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(".part");
    path.with_file_name(name)
}

async fn stream_to(mut resp: reqwest::Response, part: &Path) -> Result<CsvCounter, CliError> {
    let io = |e: std::io::Error| CliError::failure(format!("{}: {e}", part.display()));
    let mut file = tokio::fs::File::create(part).await.map_err(io)?;
    let mut counter = CsvCounter::default();
    loop {
        let chunk = resp.chunk().await.map_err(|e| {
            CliError::failure(format!(
                "download interrupted: {}",
                crate::error::root_cause(&e)
            ))
        })?;
        let Some(chunk) = chunk else { break };
        counter.feed(&chunk);
        file.write_all(&chunk).await.map_err(io)?;
    }
    file.flush().await.map_err(io)?;
    file.sync_all().await.map_err(io)?;
    Ok(counter)
}
