//! Standard error, shared by the log and the progress bar of `--submit`.
//!
//! Log events go through [`LogWriter`]: while a bar is shown ([`show_bar`]), each event
//! is written with the bar taken off the screen and redrawn after it, so log lines
//! scroll above a bar that stays on the last line. Rejected: silencing the log while
//! the bar is up, which would hide the server's own messages (claims, failures).

use indicatif::ProgressBar;
use std::io::{self, Write};
use std::sync::Mutex;
use tracing_subscriber::fmt::MakeWriter;

/// The bar on screen, if any.
static BAR: Mutex<Option<ProgressBar>> = Mutex::new(None);

/// Puts `bar` on stderr below the log.
pub fn show_bar(bar: &ProgressBar) {
    if let Ok(mut slot) = BAR.lock() {
        *slot = Some(bar.clone());
    }
}

/// Takes the bar off the screen (if one is shown) and stops suspending the log for it.
pub fn clear_bar() {
    let bar = BAR.lock().ok().and_then(|mut slot| slot.take());
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
}

/// The log's writer: stderr, around the bar.
#[derive(Clone, Copy, Debug, Default)]
pub struct LogWriter;

impl<'a> MakeWriter<'a> for LogWriter {
    type Writer = LogWriter;

    fn make_writer(&'a self) -> Self::Writer {
        *self
    }
}

impl Write for LogWriter {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        // The formatter hands over one whole event per call.
        let bar = BAR.lock().ok().and_then(|slot| slot.clone());
        match bar {
            Some(bar) => bar.suspend(|| io::stderr().lock().write_all(buf))?,
            None => io::stderr().lock().write_all(buf)?,
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        io::stderr().flush()
    }
}
