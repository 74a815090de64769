//! Checkpoint bytes as files beside the database (`<db>.checkpoints/`), one per upload,
//! named `run-<id>-<uuid>.ckpt`; the `checkpoints` table holds each run's latest file
//! name and hash.
//!
//! Why files: an upload is streamed to disk as it arrives and the writer connection is
//! held only for the row that names the file, so a 250 MB checkpoint costs the server
//! no memory and delays no heartbeat. Rejected: a BLOB column, which needs the whole
//! body in memory and holds the single writer while SQLite copies it.
//!
//! Crash safety: a file is written and synced (and its directory synced) before the
//! row naming it commits, so a committed row always names a whole file. A file no row
//! names is an orphan (an upload that failed or was cut off, a checkpoint replaced or
//! dropped) and [`CheckpointFiles::orphans`] finds it for the reaper; uploads under
//! way are registered in memory, so their files are never taken for orphans.

use std::collections::HashSet;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};
use tokio::io::AsyncWriteExt;

/// A directory of run files (checkpoints; run snapshots, in a directory of their own)
/// and the uploads writing into it.
#[derive(Debug)]
pub struct CheckpointFiles {
    dir: PathBuf,
    /// The extensions of the files this directory holds (the first is a checkpoint's);
    /// the reaper touches no other file.
    extensions: &'static [&'static str],
    /// Names of files being written whose row has not committed yet.
    in_flight: Mutex<HashSet<String>>,
}

impl CheckpointFiles {
    /// The checkpoint directory of the database at `db_path` (`<db>.checkpoints`),
    /// created if missing.
    pub fn beside(db_path: &Path) -> io::Result<Arc<Self>> {
        Self::beside_named(db_path, "checkpoints", &["ckpt"])
    }

    /// The directory `<db>.<suffix>` of files with these extensions, created if missing.
    pub fn beside_named(
        db_path: &Path,
        suffix: &str,
        extensions: &'static [&'static str],
    ) -> io::Result<Arc<Self>> {
        let mut name = db_path.as_os_str().to_owned();
        name.push(".");
        name.push(suffix);
        let dir = PathBuf::from(name);
        std::fs::create_dir_all(&dir)?;
        Ok(Arc::new(Self {
            dir,
            extensions,
            in_flight: Mutex::new(HashSet::new()),
        }))
    }

    /// Where the files are.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    fn in_flight(&self) -> std::sync::MutexGuard<'_, HashSet<String>> {
        self.in_flight
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
    }

    /// A new, empty checkpoint file for run `run_id`, registered as under way until
    /// [`Incoming::keep`]; dropped without it, the file is removed.
    pub async fn create(self: &Arc<Self>, run_id: i64) -> io::Result<Incoming> {
        self.create_with(run_id, self.extensions[0]).await
    }

    /// [`CheckpointFiles::create`] of a file with extension `ext` (one of the
    /// directory's).
    pub async fn create_with(self: &Arc<Self>, run_id: i64, ext: &str) -> io::Result<Incoming> {
        if !self.extensions.contains(&ext) {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("no .{ext} files in {}", self.dir.display()),
            ));
        }
        let name = format!("run-{run_id}-{}.{ext}", uuid::Uuid::new_v4().simple());
        self.in_flight().insert(name.clone());
        let opened = tokio::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(self.path(&name))
            .await;
        match opened {
            Ok(file) => Ok(Incoming {
                files: Arc::clone(self),
                name,
                file: Some(tokio::io::BufWriter::with_capacity(1 << 20, file)),
                written: 0,
                kept: false,
            }),
            Err(e) => {
                self.in_flight().remove(&name);
                Err(e)
            }
        }
    }

    /// Opens the file `name` for reading.
    pub async fn open(&self, name: &str) -> io::Result<tokio::fs::File> {
        tokio::fs::File::open(self.path(name)).await
    }

    /// Removes the file `name`; a missing file is not an error (it is what was wanted).
    pub async fn remove(&self, name: &str) -> io::Result<()> {
        match tokio::fs::remove_file(self.path(name)).await {
            Err(e) if e.kind() != io::ErrorKind::NotFound => Err(e),
            _ => Ok(()),
        }
    }

    /// The checkpoint files in the directory that no upload under way is writing, and
    /// that `referenced` (called after the listing) does not name.
    ///
    /// The order is what makes this safe against an upload that commits meanwhile: a
    /// file listed here existed before the in-flight set is read; if it is no longer
    /// in flight its upload ended before, so a committed row naming it is visible to
    /// `referenced`, which reads the database after both.
    pub async fn orphans<F, Fut, E>(&self, referenced: F) -> Result<Vec<String>, E>
    where
        F: FnOnce() -> Fut,
        Fut: std::future::Future<Output = Result<HashSet<String>, E>>,
        E: From<io::Error>,
    {
        let mut listed = Vec::new();
        let mut entries = tokio::fs::read_dir(&self.dir).await?;
        while let Some(entry) = entries.next_entry().await? {
            if let Some(name) = entry.file_name().to_str()
                && self.extensions.iter().any(|ext| is_run_file(name, ext))
            {
                listed.push(name.to_string());
            }
        }
        {
            let in_flight = self.in_flight();
            listed.retain(|name| !in_flight.contains(name));
        }
        let referenced = referenced().await?;
        listed.retain(|name| !referenced.contains(name));
        Ok(listed)
    }
}

/// Whether `name` is one the server made (`run-<id>-<hex>.<ext>`).
fn is_run_file(name: &str, ext: &str) -> bool {
    name.strip_prefix("run-")
        .and_then(|rest| rest.strip_suffix(&format!(".{ext}")))
        .and_then(|rest| rest.split_once('-'))
        .is_some_and(|(id, hex)| {
            !id.is_empty()
                && id.bytes().all(|b| b.is_ascii_digit())
                && !hex.is_empty()
                && hex.bytes().all(|b| b.is_ascii_hexdigit())
        })
}

/// A checkpoint file being written. Removed when dropped before [`Incoming::keep`]
/// (an error, a cut connection, a timeout), so a failed upload leaves nothing behind.
#[derive(Debug)]
pub struct Incoming {
    files: Arc<CheckpointFiles>,
    name: String,
    file: Option<tokio::io::BufWriter<tokio::fs::File>>,
    written: u64,
    kept: bool,
}

impl Incoming {
    /// The file's name in the checkpoint directory.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Bytes written so far.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Appends `bytes`.
    pub async fn write(&mut self, bytes: &[u8]) -> io::Result<()> {
        let file = self.file.as_mut().ok_or_else(closed)?;
        file.write_all(bytes).await?;
        self.written += bytes.len() as u64;
        Ok(())
    }

    /// Flushes and syncs the file and its directory: after this, a row naming the file
    /// may commit.
    pub async fn sync(&mut self) -> io::Result<()> {
        let mut file = self.file.take().ok_or_else(closed)?;
        file.flush().await?;
        file.into_inner().sync_all().await?;
        let dir = self.files.dir.clone();
        tokio::task::spawn_blocking(move || std::fs::File::open(dir)?.sync_all())
            .await
            .map_err(io::Error::other)?
    }

    /// The row naming the file has committed: it is no longer under way, and stays.
    pub fn keep(mut self) -> String {
        self.kept = true;
        self.files.in_flight().remove(&self.name);
        std::mem::take(&mut self.name)
    }
}

fn closed() -> io::Error {
    io::Error::other("the checkpoint file is already synced")
}

impl Drop for Incoming {
    fn drop(&mut self) {
        if self.kept {
            return;
        }
        // Closed before removal; a failure leaves an orphan, which the reaper removes.
        drop(self.file.take());
        if let Err(e) = std::fs::remove_file(self.files.path(&self.name))
            && e.kind() != io::ErrorKind::NotFound
        {
            tracing::warn!(file = %self.name, error = %e, "could not remove an unfinished checkpoint");
        }
        self.files.in_flight().remove(&self.name);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn files() -> (tempfile::TempDir, Arc<CheckpointFiles>) {
        let dir = tempfile::tempdir().unwrap();
        let files = CheckpointFiles::beside(&dir.path().join("x.db")).unwrap();
        (dir, files)
    }

    fn none() -> std::future::Ready<io::Result<HashSet<String>>> {
        std::future::ready(Ok(HashSet::new()))
    }

    #[tokio::test]
    async fn a_kept_file_holds_what_was_written() {
        let (_dir, files) = files();
        let mut incoming = files.create(7).await.unwrap();
        incoming.write(b"abc").await.unwrap();
        incoming.write(b"def").await.unwrap();
        assert_eq!(incoming.written(), 6);
        incoming.sync().await.unwrap();
        let name = incoming.keep();
        assert!(
            name.starts_with("run-7-") && name.ends_with(".ckpt"),
            "{name}"
        );
        let bytes = tokio::fs::read(files.dir().join(&name)).await.unwrap();
        assert_eq!(bytes, b"abcdef");
    }

    #[tokio::test]
    async fn a_dropped_upload_leaves_no_file() {
        let (_dir, files) = files();
        let mut incoming = files.create(1).await.unwrap();
        incoming.write(&[0; 4096]).await.unwrap();
        let path = files.dir().join(incoming.name());
        assert!(path.exists());
        drop(incoming);
        assert!(!path.exists());
        assert!(files.in_flight().is_empty());
    }

    #[tokio::test]
    async fn orphans_are_the_unnamed_files_not_under_way() {
        let (_dir, files) = files();
        let mut kept = files.create(1).await.unwrap();
        kept.sync().await.unwrap();
        let kept = kept.keep();
        let mut orphan = files.create(2).await.unwrap();
        orphan.sync().await.unwrap();
        let orphan = orphan.keep();
        let under_way = files.create(3).await.unwrap();
        // Another program's file in the directory is never touched.
        std::fs::write(files.dir().join("notes.txt"), b"x").unwrap();

        let named = HashSet::from([kept.clone()]);
        let found = files
            .orphans(|| std::future::ready(Ok::<_, io::Error>(named)))
            .await
            .unwrap();
        assert_eq!(found, [orphan.as_str()]);
        files.remove(&orphan).await.unwrap();
        files.remove(&orphan).await.unwrap(); // removing twice is fine
        drop(under_way);
        let found = files.orphans(none).await.unwrap();
        assert_eq!(found, [kept]);
    }

    #[test]
    fn only_the_servers_own_names_are_checkpoint_files() {
        assert!(is_run_file("run-12-0af3.ckpt", "ckpt"));
        for name in [
            "run-12-0af3.ckpt.tmp",
            "run--0af3.ckpt",
            "run-1-.ckpt",
            "run-a-00.ckpt",
            "x.ckpt",
        ] {
            assert!(!is_run_file(name, "ckpt"), "{name}");
        }
    }
}
