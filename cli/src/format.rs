//! Text formatting for the terminal: durations, numbers, state counts, tables, and
//! the status block of a sweep. Pure functions, so they are unit-tested.

use raftsweep_api::types::{RunState, StateCounts, SweepState, SweepView};

/// A duration in seconds, rounded for people: `<1s`, `45s`, `3m 20s`, `2h 05m`,
/// `3d 04h`. Negative or non-finite input gives `-`.
pub fn duration_s(secs: f64) -> String {
    if !secs.is_finite() || secs < 0.0 {
        return "-".to_string();
    }
    if secs < 0.5 {
        return "<1s".to_string();
    }
    let s = secs.round() as u64;
    let (d, h, m, s) = (s / 86_400, s / 3600 % 24, s / 60 % 60, s % 60);
    if d > 0 {
        format!("{d}d {h:02}h")
    } else if h > 0 {
        format!("{h}h {m:02}m")
    } else if m > 0 {
        format!("{m}m {s:02}s")
    } else {
        format!("{s}s")
    }
}

/// A fraction in [0, 1] as a percentage with one decimal: `76.3 %`.
pub fn percent(fraction: f64) -> String {
    if !fraction.is_finite() {
        return "-".to_string();
    }
    format!("{:.1} %", (fraction * 100.0).clamp(0.0, 100.0))
}

pub use raftsweep_api::params::number;

/// A time to four significant digits, without trailing zeros: `12.35`, `0.001`,
/// `4000`, `123457`.
pub fn time_s(x: f64) -> String {
    if !x.is_finite() {
        return "-".to_string();
    }
    if x == 0.0 {
        return "0".to_string();
    }
    let magnitude = x.abs().log10().floor() as i32;
    let decimals = (3 - magnitude).clamp(0, 9) as usize;
    let text = format!("{x:.decimals$}");
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    }
}

/// Every state with its count, in lifecycle order:
/// `queued 8 · running 2 · retry_wait 0 · succeeded 30 · failed 0 · cancelled 0`.
pub fn counts_full(c: &StateCounts) -> String {
    // `reused` is not a state a run passes through: shown only when some runs are.
    RunState::ALL
        .iter()
        .filter(|s| **s != RunState::Reused || c.reused > 0)
        .map(|s| format!("{s} {}", c.get(*s)))
        .collect::<Vec<_>>()
        .join(" · ")
}

/// The ETA as shown in `status`.
pub fn eta(sweep: &SweepView) -> String {
    match (sweep.state, sweep.eta_s) {
        (SweepState::Completed | SweepState::Cancelled, _) => "-".to_string(),
        (SweepState::Paused, _) => "paused".to_string(),
        (_, Some(s)) => duration_s(s),
        (_, None) => "unknown until a run finishes".to_string(),
    }
}

/// The status block of a sweep.
pub fn status(sweep: &SweepView) -> String {
    let mut out = format!(
        "sweep {} ({}): {}\n",
        sweep.id,
        sweep.name,
        sweep.state.as_str()
    );
    out += &format!("runs:     {} in {} cells\n", sweep.runs, sweep.cells);
    out += &format!("states:   {}\n", counts_full(&sweep.counts));
    out += &format!("progress: {}\n", percent(sweep.progress));
    out += &format!("eta:      {}\n", eta(sweep));
    out += &format!("updated:  {}\n", sweep.updated_at);
    out
}

/// Shortens `s` to at most `max` characters, ending in `…` when cut; newlines become
/// spaces so a table row stays one line.
pub fn truncate(s: &str, max: usize) -> String {
    let flat: String = s
        .chars()
        .map(|c| if c == '\n' || c == '\r' { ' ' } else { c })
        .collect();
    if flat.chars().count() <= max {
        flat
    } else {
        let mut cut: String = flat.chars().take(max.saturating_sub(1)).collect();
        cut.push('…');
        cut
    }
}

/// Column alignment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Align {
    Left,
    Right,
}

/// A plain-text table: a header row and rows, columns two spaces apart, no trailing
/// spaces. Widths count characters (the headers use η, σ, · which are one column wide).
#[derive(Clone, Debug)]
pub struct Table {
    headers: Vec<String>,
    align: Vec<Align>,
    rows: Vec<Vec<String>>,
}

impl Table {
    /// A table with these `(header, alignment)` columns.
    pub fn new(columns: &[(&str, Align)]) -> Self {
        Self {
            headers: columns.iter().map(|(h, _)| h.to_string()).collect(),
            align: columns.iter().map(|(_, a)| *a).collect(),
            rows: Vec::new(),
        }
    }

    /// Adds a row; missing cells are empty, extra cells are dropped.
    pub fn row(&mut self, cells: Vec<String>) {
        let mut cells = cells;
        cells.resize(self.headers.len(), String::new());
        self.rows.push(cells);
    }

    /// The table as text, one line per row, each ending in `\n`.
    pub fn render(&self) -> String {
        let n = self.headers.len();
        let mut widths: Vec<usize> = self.headers.iter().map(|h| h.chars().count()).collect();
        for row in &self.rows {
            for (w, cell) in widths.iter_mut().zip(row) {
                *w = (*w).max(cell.chars().count());
            }
        }
        let mut out = String::new();
        for row in std::iter::once(&self.headers).chain(&self.rows) {
            let mut line = String::new();
            for (i, cell) in row.iter().enumerate() {
                let pad = widths[i] - cell.chars().count();
                let last = i + 1 == n;
                if i > 0 {
                    line.push_str("  ");
                }
                match self.align[i] {
                    Align::Left => {
                        line.push_str(cell);
                        if !last {
                            line.extend(std::iter::repeat_n(' ', pad));
                        }
                    }
                    Align::Right => {
                        line.extend(std::iter::repeat_n(' ', pad));
                        line.push_str(cell);
                    }
                }
            }
            out.push_str(line.trim_end());
            out.push('\n');
        }
        out
    }
}

/// Counts CSV records in a byte stream fed chunk by chunk: newlines outside quoted
/// fields (RFC 4180 quotes may enclose newlines; `""` toggles twice and cancels out),
/// plus a last record without a final newline.
#[derive(Clone, Debug, Default)]
pub struct CsvCounter {
    bytes: u64,
    records: u64,
    in_quotes: bool,
    last: Option<u8>,
}

impl CsvCounter {
    pub fn feed(&mut self, chunk: &[u8]) {
        for &b in chunk {
            match b {
                b'"' => self.in_quotes = !self.in_quotes,
                b'\n' if !self.in_quotes => self.records += 1,
                _ => {}
            }
        }
        self.bytes += chunk.len() as u64;
        if let Some(&b) = chunk.last() {
            self.last = Some(b);
        }
    }

    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// Data rows: records minus the header row.
    pub fn rows(&self) -> u64 {
        let unterminated = u64::from(self.last.is_some_and(|b| b != b'\n'));
        (self.records + unterminated).saturating_sub(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_round_to_the_two_largest_units() {
        assert_eq!(duration_s(0.2), "<1s");
        assert_eq!(duration_s(0.6), "1s");
        assert_eq!(duration_s(45.0), "45s");
        assert_eq!(duration_s(200.0), "3m 20s");
        assert_eq!(duration_s(3600.0 * 2.0 + 300.0), "2h 05m");
        assert_eq!(duration_s(86_400.0 * 3.0 + 4.0 * 3600.0 + 59.0), "3d 04h");
        assert_eq!(duration_s(-1.0), "-");
        assert_eq!(duration_s(f64::NAN), "-");
        assert_eq!(duration_s(f64::INFINITY), "-");
    }

    #[test]
    fn percentages_have_one_decimal_and_stay_in_range() {
        assert_eq!(percent(0.7634), "76.3 %");
        assert_eq!(percent(1.0), "100.0 %");
        assert_eq!(percent(1.2), "100.0 %");
        assert_eq!(percent(f64::NAN), "-");
    }

    #[test]
    fn numbers_are_decimal_when_moderate_and_scientific_when_not() {
        assert_eq!(number(1.4), "1.4");
        assert_eq!(number(0.25), "0.25");
        assert_eq!(number(5e-8), "5e-8");
        assert_eq!(number(3.065e-8), "3.065e-8");
        assert_eq!(number(0.0), "0");
        assert_eq!(number(4000.0), "4000");
        assert_eq!(number(2.5e7), "2.5e7");
    }

    #[test]
    fn times_keep_four_significant_digits() {
        assert_eq!(time_s(12.3456), "12.35");
        assert_eq!(time_s(0.001), "0.001");
        assert_eq!(time_s(0.000123456), "0.0001235");
        assert_eq!(time_s(4000.0), "4000");
        assert_eq!(time_s(123456.7), "123457");
        assert_eq!(time_s(0.5), "0.5");
        assert_eq!(time_s(0.0), "0");
        assert_eq!(time_s(f64::NAN), "-");
    }

    #[test]
    fn counts_list_every_state_or_only_the_present_ones() {
        let c = StateCounts {
            queued: 8,
            running: 2,
            succeeded: 30,
            ..StateCounts::default()
        };
        assert_eq!(
            counts_full(&c),
            "queued 8 · running 2 · retry_wait 0 · succeeded 30 · failed 0 · cancelled 0"
        );
        assert_eq!(c.summary(), "30 succeeded, 2 running, 8 queued");
        let r = StateCounts {
            reused: 4,
            ..c.clone()
        };
        assert!(counts_full(&r).ends_with(" · cancelled 0 · reused 4"));
        assert_eq!(r.summary(), "30 succeeded, 4 reused, 2 running, 8 queued");
        assert_eq!(StateCounts::default().summary(), "no runs");
        assert_eq!(c.finished(), 30);
    }

    #[test]
    fn a_table_aligns_columns_and_leaves_no_trailing_spaces() {
        let mut t = Table::new(&[
            ("run", Align::Right),
            ("η_lo (Pa·s·m)", Align::Right),
            ("state", Align::Left),
            ("error", Align::Left),
        ]);
        t.row(vec![
            "1".into(),
            "5e-8".into(),
            "succeeded".into(),
            String::new(),
        ]);
        t.row(vec![
            "12".into(),
            "3.065e-8".into(),
            "failed".into(),
            "diverged".into(),
        ]);
        assert_eq!(
            t.render(),
            "run  η_lo (Pa·s·m)  state      error\n\
             \x20 1           5e-8  succeeded\n\
             \x2012       3.065e-8  failed     diverged\n"
        );
    }

    #[test]
    fn a_short_row_is_padded_with_empty_cells() {
        let mut t = Table::new(&[("a", Align::Left), ("b", Align::Left)]);
        t.row(vec!["x".into()]);
        assert_eq!(t.render(), "a  b\nx\n");
    }

    #[test]
    fn truncation_keeps_rows_on_one_line() {
        assert_eq!(truncate("short", 10), "short");
        assert_eq!(truncate("a\nb", 10), "a b");
        assert_eq!(truncate("abcdefghijk", 5), "abcd…");
    }

    #[test]
    fn csv_rows_are_counted_across_chunks_and_quoted_newlines() {
        let mut c = CsvCounter::default();
        c.feed(b"run_id,error\n1,\"line one\nline");
        c.feed(b" two\"\n2,");
        c.feed(b"\"say \"\"hi\"\"\"\n");
        assert_eq!(c.rows(), 2);
        assert_eq!(c.bytes(), 50);
        let mut d = CsvCounter::default();
        d.feed(b"a,b\n1,2");
        assert_eq!(d.rows(), 1);
        let mut header_only = CsvCounter::default();
        header_only.feed(b"a,b\n");
        assert_eq!(header_only.rows(), 0);
        assert_eq!(CsvCounter::default().rows(), 0);
    }
}
