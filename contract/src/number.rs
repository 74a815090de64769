//! The number format of every CSV file raftsweep writes: the shortest text that parses
//! back to the same f64, integers without a fraction.

use std::io::Write;

/// Writes the shortest representation that parses back to the same f64 (Rust's
/// `{:?}`), integers without a fraction; allocation-free for bulk exports.
pub fn write_number(out: &mut impl Write, x: f64) -> std::io::Result<()> {
    if x.is_finite() && x == x.trunc() && x.abs() < 1e15 {
        write!(out, "{}", x as i64)
    } else {
        write!(out, "{x:?}")
    }
}

/// [`write_number`] into a new string.
pub fn number(x: f64) -> String {
    let mut buf = Vec::new();
    let _ = write_number(&mut buf, x);
    String::from_utf8(buf).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_round_trip_and_integers_have_no_fraction() {
        assert_eq!(number(3.0), "3");
        assert_eq!(number(-0.0), "0");
        assert_eq!(number(0.1), "0.1");
        assert_eq!(number(1e300), "1e300");
        assert_eq!(number(f64::NAN), "NaN");
        for x in [1.0 / 3.0, 2.5e-13, 123456.789, 6.02214076e23] {
            assert_eq!(number(x).parse::<f64>().unwrap(), x);
        }
    }
}
