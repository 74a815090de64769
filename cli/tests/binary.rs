//! The `raftsweep` binary as a user meets it before any server exists. (Having an
//! integration test also makes `cargo test --workspace` build the binary that the
//! end-to-end tests in `tests/` run.)

use std::process::Command;

fn raftsweep(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_raftsweep"))
        .args(args)
        .output()
        .expect("run raftsweep")
}

#[test]
fn help_lists_every_subcommand() {
    let out = raftsweep(&["--help"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for cmd in [
        "submit", "status", "list", "runs", "download", "cancel", "pause", "resume", "retry",
        "extend", "observe", "envelope", "cells", "stats", "contrast", "plot",
    ] {
        assert!(text.contains(cmd), "{cmd} missing from --help:\n{text}");
    }
}

#[test]
fn an_unreachable_server_is_one_line_and_exit_1() {
    let out = raftsweep(&["--server", "http://127.0.0.1:1", "list"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.starts_with("error: cannot reach http://127.0.0.1:1"),
        "{err}"
    );
}

#[test]
fn a_missing_file_is_one_line_and_exit_2() {
    let out = raftsweep(&[
        "--server",
        "http://127.0.0.1:1",
        "submit",
        "/nonexistent/sweep.json",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("/nonexistent/sweep.json"), "{err}");
}
