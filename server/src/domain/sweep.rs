//! Sweep creation rules beyond the spec parser: idempotency keys, request hashes and
//! distinct cells.

use raftsweep_api::FieldError;
use raftsweep_api::spec::{Cell, Limits, Sweep};
use serde_json::Value;
use sha2::{Digest, Sha256};
use std::collections::HashMap;

/// The request header that makes a retried `POST /sweeps` return the first sweep.
pub const IDEMPOTENCY_KEY: &str = "Idempotency-Key";

/// Largest sweep specification accepted, as a request body or a `--submit` file.
pub const MAX_SPEC_BYTES: usize = 1024 * 1024;

/// Most bytes one sweep may store: the document, the normalized sweep and one solver
/// configuration per cell (runs store only their seed). A spec within
/// [`MAX_SPEC_BYTES`] can still expand a long output grid into thousands of cells;
/// 64 MiB keeps about 20 cells of the longest grid a spec can carry, and any usual
/// sweep (a few KB per cell) far below.
pub const MAX_STORED_SWEEP_BYTES: usize = 64 * 1024 * 1024;

/// Longest idempotency key accepted.
pub const MAX_IDEMPOTENCY_KEY_LEN: usize = 200;

/// A checked `Idempotency-Key` header value: 1 to 200 visible ASCII characters.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct IdempotencyKey(String);

impl IdempotencyKey {
    pub fn parse(raw: &[u8]) -> Result<Self, FieldError> {
        let bad = |reason: &str| FieldError::new(IDEMPOTENCY_KEY, reason);
        let s = std::str::from_utf8(raw).map_err(|_| bad("must be ASCII"))?;
        if s.is_empty() || s.len() > MAX_IDEMPOTENCY_KEY_LEN {
            return Err(bad("must be 1 to 200 characters"));
        }
        if !s.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(bad("must be visible ASCII characters without spaces"));
        }
        Ok(Self(s.to_string()))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

/// SHA-256 (hex) of the document's canonical JSON: object keys sorted (serde_json's map
/// is ordered), no insignificant whitespace, numbers as serde_json prints them. Two
/// submissions differing only in key order or spacing hash the same.
pub fn request_hash(doc: &Value) -> String {
    let digest = Sha256::digest(doc.to_string().as_bytes());
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// A submitted document that passed every check.
#[derive(Clone, Debug)]
pub struct ValidSweep {
    /// The normalized sweep.
    pub sweep: Sweep,
    /// Its cells with their keys, all distinct.
    pub cells: Vec<(String, Cell)>,
}

/// A submitted document checked whole, or every field error. `POST /sweeps` and
/// `raftsweep-server --submit` both call this, so a spec file is refused at startup
/// exactly as the API would refuse it.
pub fn validate_sweep(doc: &Value, limits: &Limits) -> Result<ValidSweep, Vec<FieldError>> {
    let sweep = Sweep::parse(doc, limits)?;
    let cells = distinct_cells(&sweep, doc)?;
    Ok(ValidSweep { sweep, cells })
}

/// The cells of a sweep with their keys, refusing a sweep with two identical cells
/// (an axis listing a value twice): each run must be one cell × one seed.
pub fn distinct_cells(sweep: &Sweep, doc: &Value) -> Result<Vec<(String, Cell)>, Vec<FieldError>> {
    let mut errors = Vec::new();
    for (key, values) in [
        ("eta_lo_pa_s_m", &sweep.eta_lo_pa_s_m),
        ("eta_ld_pa_s_m", &sweep.eta_ld_pa_s_m),
        ("line_tension_pn", &sweep.line_tension_pn),
    ] {
        let listed = doc.get(key).is_some_and(Value::is_array);
        for (i, x) in values.iter().enumerate() {
            if values[..i].contains(x) {
                let field = if listed {
                    format!("/{key}/{i}")
                } else {
                    format!("/{key}")
                };
                errors.push(FieldError::new(
                    field,
                    format!("value {x} appears twice; every cell must differ"),
                ));
                break;
            }
        }
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    let cells: Vec<(String, Cell)> = sweep.cells().into_iter().map(|c| (c.key(), c)).collect();
    let mut seen: HashMap<&str, usize> = HashMap::new();
    for (i, (key, _)) in cells.iter().enumerate() {
        if let Some(j) = seen.insert(key.as_str(), i) {
            return Err(vec![FieldError::new(
                "/",
                format!("cells {j} and {i} are identical (key {key})"),
            )]);
        }
    }
    Ok(cells)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn the_hash_ignores_key_order_and_whitespace() {
        let a: Value = serde_json::from_str(r#"{"b": 1, "a": [1, 2]}"#).unwrap();
        let b: Value = serde_json::from_str(r#"{"a":[1,2],"b":1}"#).unwrap();
        assert_eq!(request_hash(&a), request_hash(&b));
        assert_ne!(
            request_hash(&a),
            request_hash(&json!({"a": [2, 1], "b": 1}))
        );
    }

    #[test]
    fn idempotency_keys_are_visible_ascii() {
        assert!(IdempotencyKey::parse(b"abc-123").is_ok());
        for bad in [&b""[..], b"a b", "é".as_bytes()] {
            assert_eq!(
                IdempotencyKey::parse(bad).unwrap_err().field,
                IDEMPOTENCY_KEY
            );
        }
        assert!(IdempotencyKey::parse(&[b'x'; 201]).is_err());
    }

    #[test]
    fn a_value_listed_twice_is_named() {
        let doc = json!({"composition": "1:1:15", "eta_lo_pa_s_m": [1e-8, 2e-8, 1e-8]});
        let sweep = Sweep::parse(&doc, &Limits::default()).unwrap();
        let e = distinct_cells(&sweep, &doc).unwrap_err();
        assert_eq!(e[0].field, "/eta_lo_pa_s_m/2");
        let ok = json!({"composition": "1:1:15", "eta_lo_pa_s_m": [1e-8, 2e-8]});
        let sweep = Sweep::parse(&ok, &Limits::default()).unwrap();
        assert_eq!(distinct_cells(&sweep, &ok).unwrap().len(), 2);
    }
}
