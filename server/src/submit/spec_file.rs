//! The sweep specification file of `--submit`: read (at most [`MAX_SPEC_BYTES`]),
//! parsed as JSON and checked by [`validate_sweep`] before the server starts, so a bad
//! file costs nothing: no database, no port, no sweep.

use crate::domain::sweep::{MAX_SPEC_BYTES, validate_sweep};
use raftsweep_api::FieldError;
use raftsweep_api::spec::Limits;
use serde_json::Value;
use std::io::Read;
use std::path::{Path, PathBuf};

/// A checked specification, to be submitted exactly as written.
#[derive(Clone, Debug)]
pub struct SpecFile {
    pub path: PathBuf,
    pub doc: Value,
    /// Runs it expands to (cells × seeds).
    pub runs: usize,
}

/// Why a specification file was refused.
#[derive(Debug, thiserror::Error)]
pub enum SpecFileError {
    #[error("{path}: cannot read it: {source}")]
    Unreadable {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: larger than {max} bytes, the most a sweep specification may have")]
    TooLarge { path: String, max: usize },
    #[error("{path}: not valid JSON: {source}")]
    NotJson {
        path: String,
        source: serde_json::Error,
    },
    #[error("{path}: {} invalid field(s)", errors.len())]
    Invalid {
        path: String,
        errors: Vec<FieldError>,
    },
}

impl SpecFileError {
    /// What to print on stderr: one line, or one line per bad field naming its JSON
    /// pointer (`error: quick.json: /eta_lo_pa_s_m/min: must be positive, got -1`).
    pub fn lines(&self) -> Vec<String> {
        match self {
            SpecFileError::Invalid { path, errors } => errors
                .iter()
                .map(|e| format!("error: {path}: {}: {}", e.field, e.reason))
                .collect(),
            other => vec![format!("error: {other}")],
        }
    }
}

impl SpecFile {
    /// Reads and checks the specification at `path` against `limits`.
    pub fn load(path: &Path, limits: &Limits) -> Result<Self, SpecFileError> {
        let shown = path.display().to_string();
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .and_then(|f| f.take(MAX_SPEC_BYTES as u64 + 1).read_to_end(&mut bytes))
            .map_err(|source| SpecFileError::Unreadable {
                path: shown.clone(),
                source,
            })?;
        if bytes.len() > MAX_SPEC_BYTES {
            return Err(SpecFileError::TooLarge {
                path: shown,
                max: MAX_SPEC_BYTES,
            });
        }
        let doc: Value =
            serde_json::from_slice(&bytes).map_err(|source| SpecFileError::NotJson {
                path: shown.clone(),
                source,
            })?;
        let valid = validate_sweep(&doc, limits).map_err(|errors| SpecFileError::Invalid {
            path: shown.clone(),
            errors,
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            doc,
            runs: valid.sweep.run_count(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &[u8]) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn a_good_file_is_read_as_written_with_its_run_count() {
        let dir = tempfile::tempdir().unwrap();
        let text = br#"{"composition": "1:1:15", "temperature_c": 25,
            "eta_lo_pa_s_m": [1e-8, 2e-8], "seeds": {"count": 3},
            "solver": {"level": 2, "t_final_s": 1}}"#;
        let p = write(dir.path(), "ok.json", text);
        let spec = SpecFile::load(&p, &Limits::default()).unwrap();
        assert_eq!(spec.runs, 6);
        assert_eq!(spec.doc, serde_json::from_slice::<Value>(text).unwrap());
    }

    #[test]
    fn every_bad_field_gets_a_line_naming_its_pointer() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(
            dir.path(),
            "bad.json",
            br#"{"composition": "1:1:15", "temperature_c": 40,
                "eta_lo_pa_s_m": {"min": -1, "max": 5e-8, "steps": 2}}"#,
        );
        let e = SpecFile::load(&p, &Limits::default()).unwrap_err();
        let lines = e.lines();
        assert!(lines.len() >= 2, "{lines:?}");
        for pointer in ["/temperature_c", "/eta_lo_pa_s_m/min"] {
            assert!(
                lines.iter().any(|l| l.contains(&format!(": {pointer}: "))),
                "{pointer} not in {lines:?}"
            );
        }
        assert!(
            lines
                .iter()
                .all(|l| l.starts_with("error: ") && l.contains("bad.json") && !l.contains('\n'))
        );
    }

    #[test]
    fn missing_malformed_and_oversized_files_are_one_line_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("missing.json");
        let not_json = write(dir.path(), "broken.json", b"{\"composition\": ");
        let mut big = b"{\"name\": \"".to_vec();
        big.resize(MAX_SPEC_BYTES + 10, b'x');
        let big = write(dir.path(), "big.json", &big);
        for (p, reason) in [
            (missing, "cannot read it"),
            (not_json, "not valid JSON"),
            (big, "larger than"),
            (dir.path().to_path_buf(), "cannot read it"),
        ] {
            let lines = SpecFile::load(&p, &Limits::default()).unwrap_err().lines();
            assert_eq!(lines.len(), 1, "{lines:?}");
            assert!(lines[0].contains(&p.display().to_string()), "{lines:?}");
            assert!(lines[0].contains(reason), "{lines:?}");
        }
    }

    #[test]
    fn the_run_limit_is_the_servers() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(
            dir.path(),
            "many.json",
            br#"{"composition": "1:1:15", "seeds": {"count": 12}}"#,
        );
        let e = SpecFile::load(&p, &Limits { max_runs: 10 }).unwrap_err();
        assert!(matches!(e, SpecFileError::Invalid { .. }), "{e}");
    }
}
