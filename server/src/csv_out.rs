//! CSV output (service.md, "CSV"): RFC 4180 (CRLF line ends, fields quoted only when
//! they hold a comma, quote or line break, quotes doubled), numbers exactly as
//! [`raftsweep_api::columns::number`] prints them (shortest round-trip), the parameter
//! columns of a cell formatted once ([`CellColumns`]), and a writer that hands out
//! ~64 KiB chunks so downloads stream with flat memory.

use bytes::Bytes;
use raftsweep_api::Sample;
use raftsweep_api::spec::Cell;
use std::io::Write;
use tokio::sync::mpsc;

/// Target size of one streamed chunk.
pub const CHUNK_BYTES: usize = 64 * 1024;

/// The media type of every CSV reply.
pub const TEXT_CSV: &str = "text/csv; charset=utf-8";

/// Appends `x` as `columns::number` formats it, without allocating.
pub fn push_number(buf: &mut Vec<u8>, x: f64) {
    // Writing into a Vec cannot fail.
    let _ = raftsweep_api::columns::write_number(buf, x);
}

/// Appends a text field, quoted if RFC 4180 requires it. A text that a spreadsheet would
/// run as a formula (`=HYPERLINK(…)`, see [`crate::text::looks_like_formula`]) gets a
/// leading `'`, as OWASP advises; numbers never pass through here.
pub fn push_text(buf: &mut Vec<u8>, s: &str) {
    let quoted = s.bytes().any(|b| matches!(b, b',' | b'"' | b'\r' | b'\n'));
    if quoted {
        buf.push(b'"');
    }
    if crate::text::looks_like_formula(s) {
        buf.push(b'\'');
    }
    for b in s.bytes() {
        if quoted && b == b'"' {
            buf.push(b'"');
        }
        buf.push(b);
    }
    if quoted {
        buf.push(b'"');
    }
}

/// Appends an integer.
pub fn push_int(buf: &mut Vec<u8>, x: impl std::fmt::Display) {
    let _ = write!(buf, "{x}");
}

/// Ends a record.
pub fn end_row(buf: &mut Vec<u8>) {
    buf.extend_from_slice(b"\r\n");
}

/// Appends a header row.
pub fn push_header(buf: &mut Vec<u8>, names: &[String]) {
    for (i, n) in names.iter().enumerate() {
        if i > 0 {
            buf.push(b',');
        }
        push_text(buf, n);
    }
    end_row(buf);
}

/// Appends the sample columns (all of `Sample::COLUMNS`, in that order), each preceded by
/// a comma.
pub fn push_sample(buf: &mut Vec<u8>, s: &Sample) {
    for v in s.values() {
        buf.push(b',');
        push_number(buf, v);
    }
}

/// Longest a download may leave a chunk untaken before it is dropped: the rate floor
/// of downloads (64 KiB per 30 s), so a client that stops reading cannot hold an export
/// connection for longer.
pub const STALL_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(30);

/// Fills a buffer and sends it down a channel every [`CHUNK_BYTES`]; the receiving end
/// is the HTTP body. Sending waits while the channel is full, so a slow client slows the
/// query instead of growing memory, and gives up after [`STALL_TIMEOUT`].
pub struct ChunkWriter {
    pub buf: Vec<u8>,
    tx: mpsc::Sender<Result<Bytes, std::io::Error>>,
}

/// The client went away; stop producing.
#[derive(Debug)]
pub struct Disconnected;

impl ChunkWriter {
    pub fn new(tx: mpsc::Sender<Result<Bytes, std::io::Error>>) -> Self {
        Self {
            buf: Vec::with_capacity(CHUNK_BYTES + 4096),
            tx,
        }
    }

    /// Sends the buffer if it has reached the chunk size.
    pub async fn maybe_flush(&mut self) -> Result<(), Disconnected> {
        if self.buf.len() >= CHUNK_BYTES {
            self.flush().await?;
        }
        Ok(())
    }

    /// Sends whatever is buffered.
    pub async fn flush(&mut self) -> Result<(), Disconnected> {
        if self.buf.is_empty() {
            return Ok(());
        }
        let chunk = std::mem::replace(&mut self.buf, Vec::with_capacity(CHUNK_BYTES + 4096));
        self.tx
            .send_timeout(Ok(Bytes::from(chunk)), STALL_TIMEOUT)
            .await
            .map_err(|_| Disconnected)
    }

    /// [`Self::maybe_flush`] from a blocking thread (waits while the channel is full).
    pub fn maybe_flush_blocking(&mut self) -> Result<(), Disconnected> {
        if self.buf.len() >= CHUNK_BYTES {
            self.flush_blocking()?;
        }
        Ok(())
    }

    /// [`Self::flush`] from a blocking thread (not a runtime worker, so it may wait on
    /// the runtime's timer).
    pub fn flush_blocking(&mut self) -> Result<(), Disconnected> {
        if self.buf.is_empty() {
            return Ok(());
        }
        let chunk = std::mem::replace(&mut self.buf, Vec::with_capacity(CHUNK_BYTES + 4096));
        let handle = tokio::runtime::Handle::current();
        handle
            .block_on(self.tx.send_timeout(Ok(Bytes::from(chunk)), STALL_TIMEOUT))
            .map_err(|_| Disconnected)
    }

    /// Aborts the body: the client sees a broken transfer, not a short file.
    pub async fn fail(self, error: &anyhow::Error) {
        let _ = self
            .tx
            .send_timeout(
                Err(std::io::Error::other(format!("{error:#}"))),
                STALL_TIMEOUT,
            )
            .await;
    }

    /// [`Self::fail`] from a blocking thread. It waits for room like every chunk: an
    /// error that cannot be queued would end the body cleanly, a short file that looks
    /// whole.
    pub fn fail_blocking(self, error: &anyhow::Error) {
        let handle = tokio::runtime::Handle::current();
        let _ = handle.block_on(self.tx.send_timeout(
            Err(std::io::Error::other(format!("{error:#}"))),
            STALL_TIMEOUT,
        ));
    }
}

/// The CSV columns a cell contributes, pre-formatted once per cell.
#[derive(Clone, Debug)]
pub struct CellColumns {
    /// The cell id on the wire (its key).
    pub key: String,
    /// `composition,temperature_c,initial_area_fraction,rho_lo_g_mol_a2,rho_ld_g_mol_a2,
    /// eta_lo_pa_s_m,eta_ld_pa_s_m,line_tension_pn,model,level,line_tension_scale,
    /// potential_root` with a trailing comma.
    pub tail: Vec<u8>,
}

impl CellColumns {
    pub fn new(key: String, cell: &Cell) -> Self {
        let mut t = Vec::with_capacity(128);
        let c = &cell.composition;
        push_text(&mut t, &c.name);
        t.push(b',');
        if let Some(temp) = c.temperature_c {
            push_number(&mut t, temp);
        }
        for x in [
            c.area_fraction,
            c.rho_lo_g_mol_a2,
            c.rho_ld_g_mol_a2,
            cell.eta_lo_pa_s_m,
            cell.eta_ld_pa_s_m,
            cell.line_tension_pn,
        ] {
            t.push(b',');
            push_number(&mut t, x);
        }
        t.push(b',');
        push_text(&mut t, cell.solver.model.as_str());
        t.push(b',');
        push_int(&mut t, cell.solver.level);
        t.push(b',');
        push_number(&mut t, cell.solver.line_tension_k());
        t.push(b',');
        push_number(&mut t, cell.solver.potential_root);
        t.push(b',');
        Self { key, tail: t }
    }

    /// `sweep_id,run_id,cell_id,seed,…,potential_root,` (RUN_PARAMS then LEVEL)
    /// of one run.
    pub fn run_prefix(&self, sweep_id: i64, run_id: i64, seed: u64) -> Vec<u8> {
        let mut p = Vec::with_capacity(self.tail.len() + 48);
        push_int(&mut p, sweep_id);
        p.push(b',');
        push_int(&mut p, run_id);
        p.push(b',');
        push_text(&mut p, &self.key);
        p.push(b',');
        push_int(&mut p, seed);
        p.push(b',');
        p.extend_from_slice(&self.tail);
        p
    }

    /// `sweep_id,cell_id,…,potential_root,` (CELL_PARAMS then LEVEL).
    pub fn cell_prefix(&self, sweep_id: i64) -> Vec<u8> {
        let mut p = Vec::with_capacity(self.tail.len() + 32);
        push_int(&mut p, sweep_id);
        p.push(b',');
        push_text(&mut p, &self.key);
        p.push(b',');
        p.extend_from_slice(&self.tail);
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use raftsweep_api::columns;

    #[test]
    fn numbers_print_exactly_as_the_api_formats_them() {
        let xs = [
            0.0,
            -0.0,
            1.0,
            -3.0,
            0.1,
            1e-7,
            4000.0,
            0.29,
            1.0 / 3.0,
            12345678.9,
            1e15,
            1e16,
            -2.5e-300,
            f64::MAX,
            f64::MIN_POSITIVE,
            6.02214076e23,
        ];
        for x in xs {
            let mut buf = Vec::new();
            push_number(&mut buf, x);
            assert_eq!(String::from_utf8(buf).unwrap(), columns::number(x), "{x:e}");
        }
    }

    #[test]
    fn text_is_quoted_only_when_rfc_4180_needs_it() {
        let mut buf = Vec::new();
        push_text(&mut buf, "1:1:15");
        buf.push(b',');
        push_text(&mut buf, "diverged, \"dt\" below\nmin");
        end_row(&mut buf);
        assert_eq!(
            String::from_utf8(buf).unwrap(),
            "1:1:15,\"diverged, \"\"dt\"\" below\nmin\"\r\n"
        );
    }

    #[test]
    fn a_text_a_spreadsheet_would_run_is_defused() {
        let mut buf = Vec::new();
        push_text(&mut buf, "=HYPERLINK(\"http://x\",\"y\")");
        buf.push(b',');
        push_text(&mut buf, "@SUM(A1)");
        buf.push(b',');
        push_text(&mut buf, "-1");
        assert_eq!(
            String::from_utf8(buf).unwrap(),
            "\"'=HYPERLINK(\"\"http://x\"\",\"\"y\"\")\",'@SUM(A1),'-1"
        );
    }

    #[test]
    fn a_sample_adds_one_field_per_column() {
        let mut buf = Vec::new();
        push_sample(&mut buf, &Sample::default());
        let text = String::from_utf8(buf).unwrap();
        assert_eq!(text.matches(',').count(), Sample::COLUMNS.len());
    }
}
