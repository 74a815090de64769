//! User text on its way out: into a reply, a log line or a CSV cell (docs/service.md,
//! "Limits"). Names, error messages and reasons come from clients and workers, so each
//! exit bounds their length and neutralizes what the reader would interpret.

use std::fmt::Write;

/// `s` cut to at most `max` bytes on a character boundary, with how much was cut.
pub fn clip(s: &str, max: usize) -> String {
    if s.len() <= max {
        return s.to_string();
    }
    let mut end = max;
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}… ({} more bytes)", &s[..end], s.len() - end)
}

/// Longest user text a log line repeats.
pub const MAX_LOGGED: usize = 500;

/// `s` for a log line: control characters (newlines, ANSI escapes, NUL) shown escaped,
/// so a name or an error message cannot forge a log line or recolour a terminal, and
/// clipped to [`MAX_LOGGED`] bytes.
pub fn for_log(s: &str) -> String {
    let clipped = clip(s, MAX_LOGGED);
    let mut out = String::with_capacity(clipped.len());
    for c in clipped.chars() {
        if c.is_control() {
            let _ = write!(out, "{}", c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// Most values a reply lists before "and N more".
pub const MAX_LISTED: usize = 20;

/// `items` joined with ", ", at most [`MAX_LISTED`] of them, then "and N more".
pub fn list<S: AsRef<str>>(items: &[S]) -> String {
    let mut out = items
        .iter()
        .take(MAX_LISTED)
        .map(|s| s.as_ref())
        .collect::<Vec<_>>()
        .join(", ");
    if items.len() > MAX_LISTED {
        let _ = write!(out, " and {} more", items.len() - MAX_LISTED);
    }
    out
}

/// Whether a spreadsheet would read a CSV text cell as a formula: it starts with `=`,
/// `+`, `-`, `@`, a tab or a carriage return (OWASP, "CSV Injection").
pub fn looks_like_formula(s: &str) -> bool {
    matches!(
        s.as_bytes().first(),
        Some(b'=' | b'+' | b'-' | b'@' | b'\t' | b'\r')
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clipping_keeps_whole_characters_and_says_how_much_went() {
        assert_eq!(clip("short", 10), "short");
        let c = clip("ééééé", 3);
        assert!(c.starts_with("é… ("), "{c}");
        assert!(c.ends_with("8 more bytes)"), "{c}");
    }

    #[test]
    fn log_text_cannot_forge_a_line_or_an_escape() {
        let s = for_log("run 1\nERROR fake line\u{1b}[31mred\0");
        assert!(!s.contains('\n') && !s.contains('\u{1b}') && !s.contains('\0'));
        assert_eq!(s, "run 1\\nERROR fake line\\u{1b}[31mred\\u{0}");
        assert!(for_log(&"y".repeat(10_000)).len() < MAX_LOGGED + 40);
    }

    #[test]
    fn lists_stop_after_twenty_values() {
        let v: Vec<String> = (0..25).map(|i| format!("c{i}")).collect();
        let l = list(&v);
        assert!(
            l.starts_with("c0, c1,") && l.ends_with("c19 and 5 more"),
            "{l}"
        );
        assert_eq!(list(&["a", "b"]), "a, b");
    }

    #[test]
    fn formula_starts_are_recognized() {
        for s in ["=HYPERLINK(\"x\")", "+1", "-2+3", "@SUM(A1)", "\tx", "\rx"] {
            assert!(looks_like_formula(s), "{s:?}");
        }
        for s in ["1:1:15", "seed 1", "", "a=b"] {
            assert!(!looks_like_formula(s), "{s:?}");
        }
    }
}
