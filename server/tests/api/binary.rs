//! The `raftsweep-server` binary: its one stdout line and its graceful stop.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[tokio::test]
async fn the_binary_prints_its_address_once_and_stops_cleanly_on_sigterm() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("sub").join("x.db");
    std::fs::create_dir_all(db.parent().unwrap()).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_raftsweep-server"))
        .args(["--listen", "127.0.0.1:0", "--local-workers", "0", "--db"])
        .arg(&db)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    let address = line
        .trim_end()
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
        .to_string();
    assert!(address.starts_with("http://127.0.0.1:"), "{address}");
    assert_ne!(address, "http://127.0.0.1:0");
    let client = raftsweep_api::Client::new(&address).unwrap();
    assert_eq!(client.ready().await.unwrap().status, "ready");
    assert!(db.exists());

    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "the server did not stop");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert!(status.success(), "{status:?}");
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut out, &mut rest).unwrap();
    assert_eq!(rest, "", "exactly one line on stdout");
}

#[test]
fn bad_flags_exit_2_with_one_line_naming_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    for (flags, needle) in [
        (&["--listen", "nonsense"][..], "--listen"),
        (&["--heartbeat-every-s", "40"][..], "--heartbeat-every-s"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_raftsweep-server"))
            .args(flags)
            .arg("--db")
            .arg(dir.path().join("x.db"))
            .env("RUST_BACKTRACE", "1")
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{flags:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.starts_with("error: ") && err.contains(needle), "{err}");
        assert!(
            !dir.path().join("x.db").exists(),
            "nothing is created for bad flags"
        );
    }
}
