//! Time-series CSV (RFC 4180; header = field names with units; shortest round-trip
//! numbers), written row by row and flushed so a running job can be followed.

use crate::observables::Sample;
use std::io::Write;

pub use raftsweep_contract::number::{number, write_number};

pub struct TimeSeriesWriter<W: Write> {
    out: W,
}

impl<W: Write> TimeSeriesWriter<W> {
    pub fn new(mut out: W) -> std::io::Result<Self> {
        writeln!(out, "{}", Sample::COLUMNS.join(","))?;
        Ok(Self { out })
    }

    pub fn write(&mut self, s: &Sample) -> std::io::Result<()> {
        for (i, v) in s.values().into_iter().enumerate() {
            if i > 0 {
                self.out.write_all(b",")?;
            }
            write_number(&mut self.out, v)?;
        }
        self.out.write_all(
            b"
",
        )?;
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_round_trip_and_integers_stay_plain() {
        for x in [0.1, 1e-7, 4000.0, 0.29, 1.0 / 3.0, 12345678.9] {
            assert_eq!(number(x).parse::<f64>().unwrap(), x);
        }
        assert_eq!(number(4000.0), "4000");
        assert_eq!(number(1e-7), "1e-7");
    }

    #[test]
    fn header_and_row_have_the_same_number_of_columns() {
        let mut buf = vec![];
        let mut w = TimeSeriesWriter::new(&mut buf).unwrap();
        w.write(&Sample::default()).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0].split(',').count(), lines[1].split(',').count());
        assert!(lines[0].starts_with("t_s,dt_s,step"));
    }
}
