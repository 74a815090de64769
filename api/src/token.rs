//! Where a client's bearer token comes from: `--token` (or `RAFTSWEEP_TOKEN`, through
//! the flag's environment variable) or `--token-file`, a file holding the token alone
//! (a Docker or Kubernetes secret, a file only the user can read on a cluster).

use std::path::Path;

/// The token given by `flag` or read from `file` (not both); `None` if neither.
pub fn resolve(flag: Option<String>, file: Option<&Path>) -> Result<Option<String>, String> {
    match (flag.filter(|t| !t.trim().is_empty()), file) {
        (Some(_), Some(_)) => Err("give the token with --token or --token-file, not both".into()),
        (Some(t), None) => Ok(Some(t.trim().to_string())),
        (None, Some(path)) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| format!("--token-file {}: {e}", path.display()))?;
            let token = text.trim();
            if token.is_empty() || token.contains(char::is_whitespace) {
                return Err(format!(
                    "--token-file {}: must hold the token alone on one line",
                    path.display()
                ));
            }
            Ok(Some(token.to_string()))
        }
        (None, None) => Ok(None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_token_comes_from_the_flag_or_a_file_not_both() {
        let dir = std::env::temp_dir().join(format!("rs-token-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("token");
        std::fs::write(&file, "rst_abc\n").unwrap();
        assert_eq!(
            resolve(None, Some(&file)).unwrap().as_deref(),
            Some("rst_abc")
        );
        assert_eq!(
            resolve(Some("t".into()), None).unwrap().as_deref(),
            Some("t")
        );
        assert_eq!(resolve(None, None).unwrap(), None);
        assert!(resolve(Some("t".into()), Some(&file)).is_err());
        std::fs::write(&file, "two words\n").unwrap();
        assert!(resolve(None, Some(&file)).unwrap_err().contains("alone"));
        let missing = resolve(None, Some(&dir.join("nope"))).unwrap_err();
        assert!(missing.starts_with("--token-file"), "{missing}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
