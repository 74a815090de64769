//! CSV output (service.md, "CSV"): RFC 4180 (CRLF line ends, fields quoted only when
//! they hold a comma, quote or line break, quotes doubled), numbers exactly as
//! [`raftsweep_api::columns::number`] prints them (shortest round-trip), and a writer
//! that hands out ~64 KiB chunks so downloads stream with flat memory.

use bytes::Bytes;
use raftsweep_api::Sample;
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

/// Appends a text field, quoted if RFC 4180 requires it.
pub fn push_text(buf: &mut Vec<u8>, s: &str) {
    if s.bytes().any(|b| matches!(b, b',' | b'"' | b'\r' | b'\n')) {
        buf.push(b'"');
        for b in s.bytes() {
            if b == b'"' {
                buf.push(b'"');
            }
            buf.push(b);
        }
        buf.push(b'"');
    } else {
        buf.extend_from_slice(s.as_bytes());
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

/// Fills a buffer and sends it down a channel every [`CHUNK_BYTES`]; the receiving end
/// is the HTTP body. Sending waits while the channel is full, so a slow client slows the
/// query instead of growing memory.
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
            .send(Ok(Bytes::from(chunk)))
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

    /// [`Self::flush`] from a blocking thread.
    pub fn flush_blocking(&mut self) -> Result<(), Disconnected> {
        if self.buf.is_empty() {
            return Ok(());
        }
        let chunk = std::mem::replace(&mut self.buf, Vec::with_capacity(CHUNK_BYTES + 4096));
        self.tx
            .blocking_send(Ok(Bytes::from(chunk)))
            .map_err(|_| Disconnected)
    }

    /// Aborts the body: the client sees a broken transfer, not a short file.
    pub async fn fail(self, error: &anyhow::Error) {
        let _ = self
            .tx
            .send(Err(std::io::Error::other(format!("{error:#}"))))
            .await;
    }

    /// [`Self::fail`] from a blocking thread.
    pub fn fail_blocking(self, error: &anyhow::Error) {
        let _ = self
            .tx
            .blocking_send(Err(std::io::Error::other(format!("{error:#}"))));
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
    fn a_sample_adds_one_field_per_column() {
        let mut buf = Vec::new();
        push_sample(&mut buf, &Sample::default());
        let text = String::from_utf8(buf).unwrap();
        assert_eq!(text.matches(',').count(), Sample::COLUMNS.len());
    }
}
