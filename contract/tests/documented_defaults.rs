//! docs/configuration.md against the configuration types: every key of the run
//! configuration and of `discretization` is documented, nothing documented is missing
//! from the types, and each documented default is the one `RunConfig::default()` has.
//! A changed default (or a new key) fails here until the page says it.

use raftsweep_contract::RunConfig;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// Defaults that the page states in words, because they are not one JSON value.
const IN_WORDS: [(&str, &str); 2] = [("threads", "all cores"), ("discretization", "see below")];

/// The `| key | default | meaning |` rows of the first table after `heading`.
fn table(doc: &str, heading: &str) -> Vec<(String, String)> {
    let start = doc
        .find(heading)
        .unwrap_or_else(|| panic!("docs/configuration.md has no {heading:?}"));
    let mut rows = Vec::new();
    let mut in_table = false;
    for line in doc[start..].lines() {
        let is_row = line.starts_with('|');
        if !is_row && in_table {
            break;
        }
        if !is_row {
            continue;
        }
        in_table = true;
        let cells: Vec<&str> = line.trim_matches('|').split(" | ").map(str::trim).collect();
        if cells.len() < 3 || cells[0] == "key" || cells[0].starts_with("---") {
            continue;
        }
        rows.push((cells[0].to_string(), cells[1].to_string()));
    }
    rows
}

/// Each documented key with its documented default; `a`, `b` rows split in order.
fn documented(rows: &[(String, String)]) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    for (keys, default) in rows {
        let keys: Vec<&str> = keys
            .split(',')
            .map(|k| k.trim().trim_matches('`'))
            .collect();
        let defaults: Vec<&str> = if keys.len() > 1 {
            default.split(", ").collect()
        } else {
            vec![default.as_str()]
        };
        assert_eq!(
            keys.len(),
            defaults.len(),
            "row {keys:?}: defaults {default:?}"
        );
        for (k, d) in keys.into_iter().zip(defaults) {
            out.insert(k.to_string(), d.trim().trim_matches('`').to_string());
        }
    }
    out
}

/// Compares the documented keys and defaults with the serialized default object.
fn check(
    documented: &BTreeMap<String, String>,
    actual: &serde_json::Map<String, Value>,
) -> Vec<String> {
    let mut problems = Vec::new();
    for key in actual.keys() {
        if !documented.contains_key(key) {
            problems.push(format!("`{key}` is not documented"));
        }
    }
    for (key, text) in documented {
        let Some(value) = actual.get(key) else {
            // Keys without a default (`–`) are absent from the serialized object.
            if text != "–" {
                problems.push(format!("`{key}` is documented but not a configuration key"));
            }
            continue;
        };
        if let Some((_, words)) = IN_WORDS.iter().find(|(k, _)| k == key) {
            if text != words {
                problems.push(format!("`{key}`: documented {text:?}, expected {words:?}"));
            }
            continue;
        }
        let stated: Result<Value, _> = serde_json::from_str(text);
        let same = match (&stated, value) {
            (Ok(Value::Number(a)), Value::Number(b)) => {
                a.as_f64().zip(b.as_f64()).is_some_and(|(a, b)| a == b)
            }
            (Ok(a), b) => a == b,
            (Err(_), Value::Null) => text == "–",
            _ => false,
        };
        if !same {
            problems.push(format!(
                "`{key}`: documented {text}, the default is {value}"
            ));
        }
    }
    problems
}

#[test]
fn the_documented_defaults_are_the_defaults() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/configuration.md");
    let doc = std::fs::read_to_string(&path).expect("docs/configuration.md");
    let run = documented(&table(&doc, "## Run configuration"));
    let disc = documented(&table(&doc, "`discretization` (every key optional"));
    let defaults = RunConfig::default();
    let mut value = serde_json::to_value(&defaults).expect("serializable");
    let object = value.as_object_mut().expect("an object");
    // `potential_root` is left out of the serialized configuration at its default (so
    // that a configuration keeps the identity it had before the key existed): its
    // default from the type.
    assert!(
        !object.contains_key("potential_root"),
        "`potential_root` is serialized at its default"
    );
    object.insert("potential_root".into(), defaults.potential_root.into());
    let object = &*object;
    let mut problems = check(&run, object);
    let inner = object["discretization"]
        .as_object()
        .expect("discretization object");
    problems.extend(
        check(&disc, inner)
            .into_iter()
            .map(|p| format!("discretization: {p}")),
    );
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn a_changed_default_is_found() {
    let rows = vec![
        ("`tol`".to_string(), "1e-4".to_string()),
        ("`a`, `b`".to_string(), "1, 2".to_string()),
    ];
    let doc = documented(&rows);
    let actual = serde_json::json!({"tol": 1e-5, "a": 1, "b": 2, "new": true});
    let problems = check(&doc, actual.as_object().expect("object"));
    assert_eq!(problems.len(), 2, "{problems:?}");
    assert!(
        problems
            .iter()
            .any(|p| p.contains("`new` is not documented"))
    );
    assert!(
        problems
            .iter()
            .any(|p| p.contains("`tol`: documented 1e-4"))
    );
}
