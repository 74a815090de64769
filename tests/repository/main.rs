//! Checks of the repository itself, apart from the end-to-end tests: everything a reader
//! is pointed to is in the repository and exists.
//!
//! - Every relative Markdown link `[text](path#anchor)` names a file of the checkout, and
//!   its anchor a heading of that file (GitHub's slugs).
//! - Every `docs/NAME.md` cited in a source comment exists; a section named after it
//!   (`docs/numerics.md, “Units”` or `docs/numerics.md#units`) is a heading of that file.
//! - Every Markdown file named anywhere (`NAME.md`) is a file of the checkout, so nothing
//!   points a reader to a document the repository does not hold.
//!
//! Rejected: an external link checker in CI, which would need the network and still not
//! read the citations in comments.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

/// The checkout's root (this crate lives in `tests/`).
fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// Files under `dir` whose extension is one of `exts`, skipping build output and VCS data.
fn files(dir: &Path, exts: &[&str], out: &mut Vec<PathBuf>) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if path.is_dir() {
            if name.starts_with('.') || name == "target" || name == "node_modules" {
                continue;
            }
            files(&path, exts, out);
        } else if path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| exts.contains(&e))
        {
            out.push(path);
        }
    }
}

/// Markdown lines outside fenced code blocks, with their line numbers.
fn prose_lines(text: &str) -> Vec<(usize, &str)> {
    let mut fenced = false;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if !fenced {
            out.push((i + 1, line));
        }
    }
    out
}

/// GitHub's anchor for a heading: lower case, punctuation dropped (but `-` and `_`),
/// spaces to `-`; a repeated heading gets `-1`, `-2`, ….
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            '-' | '_' => Some(c),
            c if c.is_alphanumeric() => Some(c),
            _ => None,
        })
        .collect()
}

/// The headings of a Markdown file, as written (inline code marks removed).
fn headings(text: &str) -> Vec<String> {
    prose_lines(text)
        .into_iter()
        .filter_map(|(_, line)| {
            let rest = line.trim_start_matches('#');
            (rest.len() < line.len() && line.starts_with('#') && rest.starts_with(' '))
                .then(|| rest.trim().replace('`', ""))
        })
        .collect()
}

/// The anchors of a Markdown file.
fn anchors(text: &str) -> BTreeSet<String> {
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let mut out = BTreeSet::new();
    for h in headings(text) {
        let s = slug(&h);
        let n = seen.entry(s.clone()).or_insert(0);
        out.insert(if *n == 0 {
            s.clone()
        } else {
            format!("{s}-{n}")
        });
        *n += 1;
    }
    out
}

/// The targets of the inline links `[text](target)` on a line.
fn link_targets(line: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let mut rest = line;
    while let Some(i) = rest.find("](") {
        let after = &rest[i + 2..];
        let Some(end) = after.find(')') else { break };
        // A title after the target (`[a](b "t")`) is not part of it.
        let target = after[..end].split_whitespace().next().unwrap_or("");
        out.push(target);
        rest = &after[end..];
    }
    out
}

fn is_external(target: &str) -> bool {
    target.contains("://") || target.starts_with("mailto:")
}

/// The problems with the relative links of one Markdown file.
fn check_markdown(path: &Path, root: &Path, problems: &mut Vec<String>) {
    let Ok(text) = fs::read_to_string(path) else {
        problems.push(format!("{}: unreadable", path.display()));
        return;
    };
    let here = path.parent().unwrap_or(root);
    let rel = path
        .strip_prefix(root)
        .unwrap_or(path)
        .display()
        .to_string();
    for (n, line) in prose_lines(&text) {
        // Inline code is not a link.
        let line: String = line.split('`').step_by(2).collect::<Vec<_>>().join("");
        for target in link_targets(&line) {
            if target.is_empty() || is_external(target) {
                continue;
            }
            let (file, anchor) = match target.split_once('#') {
                Some((f, a)) => (f, Some(a)),
                None => (target, None),
            };
            let file_path = if file.is_empty() {
                path.to_path_buf()
            } else {
                here.join(file)
            };
            if !file_path.exists() {
                problems.push(format!("{rel}:{n}: link to missing {target}"));
                continue;
            }
            if let Some(anchor) = anchor {
                let ok = fs::read_to_string(&file_path)
                    .map(|t| anchors(&t).contains(anchor))
                    .unwrap_or(false);
                if !ok {
                    problems.push(format!("{rel}:{n}: no heading for #{anchor} in {target}"));
                }
            }
        }
    }
}

/// The quoted section names right after a citation (`, “A”`, `, sections “A” to “B”`).
fn cited_sections(after: &str) -> Vec<String> {
    let mut out = Vec::new();
    let rest = after.trim_start_matches([',', ' ']);
    let rest = rest
        .strip_prefix("sections ")
        .or_else(|| rest.strip_prefix("section "))
        .unwrap_or(rest);
    let mut rest = rest;
    loop {
        let (open, close) = if rest.starts_with('“') {
            ('“', '”')
        } else if rest.starts_with('"') {
            ('"', '"')
        } else {
            break;
        };
        let inner = &rest[open.len_utf8()..];
        let Some(end) = inner.find(close) else { break };
        out.push(inner[..end].to_string());
        rest = inner[end + close.len_utf8()..].trim_start_matches([',', ' ']);
        rest = rest
            .strip_prefix("to ")
            .or_else(|| rest.strip_prefix("and "))
            .unwrap_or(rest);
    }
    out
}

/// The problems with the `docs/NAME.md` citations in one source file. A section name
/// may run onto the next comment line; only its first line is compared, as a prefix of
/// a heading.
fn check_citations(path: &Path, root: &Path, problems: &mut Vec<String>) {
    let Ok(text) = fs::read_to_string(path) else {
        return;
    };
    let rel = path
        .strip_prefix(root)
        .unwrap_or(path)
        .display()
        .to_string();
    for (n, line) in text.lines().enumerate() {
        let mut rest = line;
        while let Some(i) = rest.find("docs/") {
            let tail = &rest[i + 5..];
            let name_len = tail
                .find(|c: char| !(c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.'))
                .unwrap_or(tail.len());
            let name = tail[..name_len].trim_end_matches('.');
            rest = &tail[name_len..];
            if !name.ends_with(".md") {
                continue;
            }
            let doc = root.join("docs").join(name);
            let Ok(doc_text) = fs::read_to_string(&doc) else {
                problems.push(format!("{rel}:{}: cites missing docs/{name}", n + 1));
                continue;
            };
            let heads: Vec<String> = headings(&doc_text);
            let after = &tail[name.len()..];
            if let Some(anchor) = after.strip_prefix('#') {
                let anchor: String = anchor
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '-' || *c == '_')
                    .collect();
                if !anchors(&doc_text).contains(&anchor) {
                    problems.push(format!(
                        "{rel}:{}: no heading for docs/{name}#{anchor}",
                        n + 1
                    ));
                }
                continue;
            }
            for section in cited_sections(after) {
                let section = section.trim();
                if !heads.iter().any(|h| h.starts_with(section)) {
                    problems.push(format!(
                        "{rel}:{}: docs/{name} has no section “{section}”",
                        n + 1
                    ));
                }
            }
        }
    }
}

/// The source and configuration files whose comments may cite docs/.
const SOURCE_EXTS: [&str; 9] = ["rs", "py", "sh", "toml", "yml", "yaml", "sql", "js", "html"];

/// The files under the root with one of `exts`, but this one (its examples are not
/// citations), checked to be more than a handful so that no test passes on an empty tree.
fn repository_files(exts: &[&str]) -> (PathBuf, Vec<PathBuf>) {
    let root = root();
    let this = root.join(file!());
    let mut found = Vec::new();
    files(&root, exts, &mut found);
    found.retain(|p| *p != this);
    assert!(
        found.len() > 5,
        "found only {} files of {exts:?}",
        found.len()
    );
    (root, found)
}

#[test]
fn every_relative_link_and_anchor_resolves() {
    let (root, md) = repository_files(&["md"]);
    let mut problems = Vec::new();
    for path in &md {
        check_markdown(path, &root, &mut problems);
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn every_cited_document_and_section_exists() {
    let (root, sources) = repository_files(&SOURCE_EXTS);
    let mut problems = Vec::new();
    for path in &sources {
        check_citations(path, &root, &mut problems);
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn every_named_markdown_file_is_in_the_repository() {
    let exts: Vec<&str> = SOURCE_EXTS.iter().copied().chain(["md"]).collect();
    let (root, all) = repository_files(&exts);
    let have = markdown_files(&root);
    let mut problems = Vec::new();
    for path in &all {
        check_markdown_names(path, &root, &have, &mut problems);
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

/// The names of the Markdown files under `root`.
fn markdown_files(root: &Path) -> BTreeSet<String> {
    let mut found = Vec::new();
    files(root, &["md"], &mut found);
    found
        .iter()
        .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect()
}

/// The Markdown files (`NAME.md`) that `path` names but `have` (the checkout's) lacks: a
/// reader has only the repository, so every document pointed to must be in it. Markdown
/// is read outside its code blocks (which show commands, not citations).
fn check_markdown_names(
    path: &Path,
    root: &Path,
    have: &BTreeSet<String>,
    problems: &mut Vec<String>,
) {
    let Ok(text) = fs::read_to_string(path) else {
        return;
    };
    let lines: Vec<(usize, &str)> = if path.extension().is_some_and(|e| e == "md") {
        prose_lines(&text)
    } else {
        text.lines().enumerate().map(|(i, l)| (i + 1, l)).collect()
    };
    let rel = path.strip_prefix(root).unwrap_or(path).display();
    for (n, line) in lines {
        for name in markdown_names(line) {
            if !have.contains(name) {
                problems.push(format!(
                    "{rel}:{n}: names {name}, which is not in the repository"
                ));
            }
        }
    }
}

/// The file names ending in `.md` in `line` (the last path segment of each).
fn markdown_names(line: &str) -> Vec<&str> {
    let is_name = |c: char| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.');
    let mut out = Vec::new();
    let mut rest = line;
    while let Some(i) = rest.find(".md") {
        let after = &rest[i + 3..];
        let start = rest[..i].rfind(|c: char| !is_name(c)).map_or(0, |j| j + 1);
        let ends = after
            .chars()
            .next()
            .is_none_or(|c| !c.is_ascii_alphanumeric());
        if ends && start < i {
            out.push(&rest[start..i + 3]);
        }
        rest = after;
    }
    out
}

#[cfg(test)]
mod unit {
    use super::*;

    #[test]
    fn a_markdown_file_the_repository_lacks_is_found() {
        let dir = tempfile::tempdir().expect("temp dir");
        fs::create_dir(dir.path().join("docs")).expect("docs dir");
        fs::write(dir.path().join("docs/a.md"), "# A\n").expect("write");
        fs::write(
            dir.path().join("x.rs"),
            "// docs/a.md, and the design in ../elsewhere/plan.md; not x.mdx\n",
        )
        .expect("write");
        fs::write(
            dir.path().join("docs/b.md"),
            "see a.md and gone.md\n```\nrun > out.md\n```\n",
        )
        .expect("write");
        let have = markdown_files(dir.path());
        let mut problems = Vec::new();
        for file in ["x.rs", "docs/b.md"] {
            check_markdown_names(&dir.path().join(file), dir.path(), &have, &mut problems);
        }
        assert_eq!(
            problems,
            [
                "x.rs:1: names plan.md, which is not in the repository",
                "docs/b.md:1: names gone.md, which is not in the repository",
            ]
        );
        assert_eq!(
            markdown_names("[x](docs/a.md#units), README.md."),
            ["a.md", "README.md"]
        );
    }

    #[test]
    fn slugs_follow_github() {
        assert_eq!(
            slug("Whole runs of the published problem (raftsweep-sim bench-runs)"),
            "whole-runs-of-the-published-problem-raftsweep-sim-bench-runs"
        );
        assert_eq!(
            slug("Cahn–Hilliard alone (`ch`)".replace('`', "").as_str()),
            "cahnhilliard-alone-ch"
        );
        let text = "# A\n## B\n```\n# not a heading\n```\n## B\n";
        let a = anchors(text);
        assert!(a.contains("a") && a.contains("b") && a.contains("b-1"));
        assert!(!a.contains("not-a-heading"));
    }

    #[test]
    fn a_broken_link_and_citation_are_found() {
        let dir = tempfile::tempdir().expect("temp dir");
        fs::create_dir(dir.path().join("docs")).expect("docs dir");
        fs::write(
            dir.path().join("docs/a.md"),
            "# Units\n\n[ok](#units) [bad](#nope) [gone](b.md)\n",
        )
        .expect("write");
        fs::write(
            dir.path().join("x.rs"),
            "// docs/a.md, “Units”. docs/a.md, “Missing”. docs/c.md. docs/a.md#nope\n",
        )
        .expect("write");
        let mut problems = Vec::new();
        check_markdown(&dir.path().join("docs/a.md"), dir.path(), &mut problems);
        check_citations(&dir.path().join("x.rs"), dir.path(), &mut problems);
        let text = problems.join("\n");
        assert_eq!(problems.len(), 5, "{text}");
        for needle in ["#nope", "missing b.md", "“Missing”", "missing docs/c.md"] {
            assert!(text.contains(needle), "{needle} not in {text}");
        }
    }

    #[test]
    fn sections_after_a_citation_are_read() {
        assert_eq!(cited_sections(", “A”)."), vec!["A"]);
        assert_eq!(cited_sections(", sections “A” to “B”"), vec!["A", "B"]);
        assert_eq!(cited_sections(", \"Memory\")."), vec!["Memory"]);
        assert!(cited_sections(").").is_empty());
    }
}
