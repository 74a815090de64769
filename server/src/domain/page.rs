//! Listing pages: `?limit=&cursor=` parsed into a keyset position.
//!
//! A cursor is opaque to clients; inside it is the id of the last item returned, so a
//! page is `WHERE id < cursor` (newest first) or `WHERE id > cursor` (by id) and
//! inserting items while paging never repeats or skips one.

use raftsweep_api::FieldError;

/// Items per page when `limit` is not given.
pub const DEFAULT_LIMIT: u32 = 50;
/// Largest `limit` allowed.
pub const MAX_LIMIT: u32 = 500;

/// A parsed page request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PageRequest {
    pub limit: u32,
    /// The id of the last item of the previous page.
    pub after: Option<i64>,
}

impl PageRequest {
    /// Parses the query values; each bad one is a [`FieldError`] naming `limit` or
    /// `cursor`.
    pub fn parse(limit: Option<&str>, cursor: Option<&str>) -> Result<Self, Vec<FieldError>> {
        let mut errors = Vec::new();
        let limit = match limit {
            None => DEFAULT_LIMIT,
            Some(s) => match s.trim().parse::<u32>() {
                Ok(n) if (1..=MAX_LIMIT).contains(&n) => n,
                _ => {
                    errors.push(FieldError::new(
                        "limit",
                        format!("must be an integer in 1..={MAX_LIMIT}, got {s:?}"),
                    ));
                    DEFAULT_LIMIT
                }
            },
        };
        let after = match cursor {
            None => None,
            Some("") => None,
            Some(s) => match decode_cursor(s) {
                Some(id) => Some(id),
                None => {
                    errors.push(FieldError::new(
                        "cursor",
                        format!("{s:?} is not a cursor this server handed out"),
                    ));
                    None
                }
            },
        };
        if errors.is_empty() {
            Ok(Self { limit, after })
        } else {
            Err(errors)
        }
    }
}

/// The cursor that continues after the item with `id`.
pub fn encode_cursor(id: i64) -> String {
    format!("c{id:x}")
}

fn decode_cursor(s: &str) -> Option<i64> {
    let hex = s.strip_prefix('c')?;
    if hex.is_empty() || hex.len() > 16 {
        return None;
    }
    i64::from_str_radix(hex, 16).ok().filter(|id| *id > 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cursors_round_trip() {
        for id in [1, 42, 1 << 40] {
            let c = encode_cursor(id);
            assert_eq!(PageRequest::parse(None, Some(&c)).unwrap().after, Some(id));
        }
    }

    #[test]
    fn bad_limits_and_cursors_are_named() {
        assert_eq!(PageRequest::parse(None, None).unwrap().limit, 50);
        for bad in ["0", "501", "-1", "ten"] {
            let e = PageRequest::parse(Some(bad), None).unwrap_err();
            assert_eq!(e[0].field, "limit");
        }
        let e = PageRequest::parse(Some("x"), Some("zz")).unwrap_err();
        let fields: Vec<_> = e.iter().map(|e| e.field.as_str()).collect();
        assert_eq!(fields, ["limit", "cursor"]);
    }
}
