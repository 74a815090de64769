//! The `raftsweep-sim` binary as a user runs it: real process, real files.

use std::path::Path;
use std::process::{Command, Output};

fn sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_raftsweep-sim"))
        .args(args)
        .output()
        .expect("run raftsweep-sim")
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_owned()
}

#[test]
fn run_writes_the_time_series_run_metadata_and_snapshots() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "small.json",
        r#"{"model": "ch", "level": 3, "t_final_s": 0.05, "output_every_s": 0.01,
            "area_fraction": 0.71, "seed": 4, "snapshot_times_s": [0.05]}"#,
    );
    let out = dir.path().join("out");
    let o = sim(&["run", &cfg, "--out", out.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let csv = std::fs::read_to_string(out.join("timeseries.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "t_s",
        "dt_s",
        "area_fraction",
        "perimeter_R",
        "isoline_length_R",
        "domains_lo",
        "domains_ld",
        "domain_count",
        "energy_ch",
        "wall_s",
    ] {
        assert!(header.contains(&col), "missing column {col}");
    }
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 6, "t = 0, 0.01, …, 0.05");
    assert_eq!(rows.last().unwrap()[0], 0.05);
    let af = header.iter().position(|c| *c == "area_fraction").unwrap();
    assert!(rows.iter().all(|r| (r[af] - rows[0][af]).abs() < 1e-10));
    // a = 0.71: the minority phase is l_d, so domain_count follows domains_ld.
    let (ld, dc) = (
        header.iter().position(|c| *c == "domains_ld").unwrap(),
        header.iter().position(|c| *c == "domain_count").unwrap(),
    );
    assert!(rows.iter().all(|r| r[ld] == r[dc]));

    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    assert_eq!(run["dofs"], 664);
    assert!(run["steps"].as_u64().unwrap() > 0);
    assert!(run["rejected_steps"].is_u64());
    assert!(run["failed_steps"].is_u64());
    assert!(run["wall_s"].as_f64().unwrap() > 0.0);
    assert_eq!(run["config"]["level"], 3);
    assert_eq!(run["config"]["area_fraction"], 0.71);
    assert!((run["scaled"]["eps"].as_f64().unwrap() - 0.02).abs() < 1e-15);
    assert!(run["solver_version"].is_string());

    let vtu = std::fs::read_to_string(out.join("snapshots/c_t0.05s.vtu")).unwrap();
    assert!(vtu.contains("<VTKFile type=\"UnstructuredGrid\"") && vtu.contains("Name=\"c\""));
    assert!(
        std::fs::read_to_string(out.join("snapshots.pvd"))
            .unwrap()
            .contains("c_t0.05s.vtu")
    );
}

#[test]
fn a_bad_config_exits_non_zero_with_one_line_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let bad = write(
        dir.path(),
        "bad.json",
        r#"{"level": 12, "area_fraction": 0.29}"#,
    );
    let o = sim(&["run", &bad, "--out", dir.path().join("o").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("level: must be in 1..=7, got 12"), "{err}");

    let unknown = write(dir.path(), "unknown.json", r#"{"levle": 3}"#);
    let o = sim(&[
        "run",
        &unknown,
        "--out",
        dir.path().join("o").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown field `levle`"));

    let bad = write(
        dir.path(),
        "flow.json",
        r#"{"model": "nsch", "discretization": {"flow_update_tol": 2}}"#,
    );
    let o = sim(&["run", &bad, "--out", dir.path().join("o").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr)
            .contains("discretization.flow_update_tol: must be in [0, 1)")
    );
}

#[test]
fn an_nsch_run_records_its_flow_and_snapshots_the_velocity() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "flow.json",
        r#"{"model": "nsch", "level": 3, "t_final_s": 0.02, "output_every_s": 0.01,
            "line_tension_convention": "physical", "snapshot_times_s": [0.02]}"#,
    );
    let out = dir.path().join("out");
    let o = sim(&["run", &cfg, "--out", out.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    // Σ = 6√2 σ_γ/(ε̂R) with σ_γ = 1.4 pN, ε̂ = 0.02, R = 5 µm; Σ' = Σ/η_ld.
    let sigma = 6.0 * 2f64.sqrt() * 1.4e-12 / (0.02 * 5e-6);
    let k = run["scaled"]["korteweg_n_m"].as_f64().unwrap();
    assert!((k / sigma - 1.0).abs() < 1e-12, "{k} vs {sigma}");
    let scale = run["scaled"]["line_tension_scale"].as_f64().unwrap();
    assert!((scale - 6.0 * 2f64.sqrt() / 0.02).abs() < 1e-9, "{scale}");
    assert_eq!(run["config"]["line_tension_scale"].as_f64(), Some(scale));
    assert!(run["dimensionless"]["peclet"].as_f64().unwrap() > 0.1);
    assert!(run["coupled_steps"].as_u64().unwrap() >= 1);
    assert!(run["flow"]["coupled"]["solves"].as_u64().unwrap() >= 1);
    assert!(run["mesh"]["velocity_dofs"].as_u64().unwrap() > 0);
    let csv = std::fs::read_to_string(out.join("timeseries.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let speed = header.iter().position(|c| *c == "max_speed_um_s").unwrap();
    let last: Vec<f64> = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(last[speed] > 0.0);
    let vtu = std::fs::read_to_string(out.join("snapshots/c_t0.02s.vtu")).unwrap();
    assert!(
        vtu.contains("Name=\"u\" NumberOfComponents=\"3\""),
        "velocity in the snapshot"
    );

    // The run's files as pictures: exit 0 and the files; 2 for a bad argument, 1 for a
    // file that is not there.
    let snapshot = out.join("snapshots/c_t0.02s.vtu");
    let png = dir.path().join("c.png");
    let o = sim(&[
        "render",
        snapshot.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
        "--size",
        "64",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("arrows)"), "{err}");
    assert!(
        err.contains("t = 0.02 s"),
        "the time label, from the name: {err}"
    );
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));
    let o = sim(&[
        "render",
        snapshot.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
        "--field",
        "phi",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no scalar point array 'phi'"));
    let missing = dir.path().join("missing.vtu");
    let o = sim(&[
        "render",
        missing.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));

    let svg = dir.path().join("speed.svg");
    let o = sim(&[
        "plot",
        out.join("timeseries.csv").to_str().unwrap(),
        "--out",
        svg.to_str().unwrap(),
        "--y",
        "max_speed_um_s",
        "--log-y",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::read_to_string(&svg).unwrap().starts_with("<svg"));
}

#[test]
fn plot_writes_a_png_for_a_png_name_and_refuses_other_names_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let csv = write(
        dir.path(),
        "timeseries.csv",
        "t_s,domain_count\n0,40\n0.01,31\n0.1,15\n1,8\n10,3\n",
    );
    let png = dir.path().join("domains.png");
    let o = sim(&["plot", &csv, "--out", png.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "PNG magic");
    let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
        .read_info()
        .unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    // The SVG's 720 × 440 at the default --scale 2.
    assert_eq!((info.width, info.height), (1440, 880));
    let rgb = &buf[..info.buffer_size()];
    assert!(
        rgb.chunks(3).any(|p| p == [0x00, 0x72, 0xb2]),
        "the line colour"
    );

    let o = sim(&["plot", &csv, "--out", png.to_str().unwrap(), "--scale", "1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let info = png::Decoder::new(std::io::Cursor::new(std::fs::read(&png).unwrap()))
        .read_info()
        .unwrap()
        .info()
        .clone();
    assert_eq!((info.width, info.height), (720, 440));

    let jpg = dir.path().join("domains.jpg");
    let o = sim(&["plot", &csv, "--out", jpg.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("--out") && err.contains("domains.jpg") && err.contains("*.svg or *.png"),
        "{err}"
    );
    assert!(!jpg.exists());
}

#[test]
fn verify_prints_rate_tables_and_passes() {
    let o = sim(&["verify", "--max-level", "3"]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{text}");
    assert!(text.contains("| level | h | dofs | L2 err | rate | H1 err | rate |"));
    assert!(text.contains("all observed rates meet their expected values"));
}

/// The name and the signal mask of every thread of process `pid`, from
/// `/proc/PID/task/*/{comm,status}`.
#[cfg(target_os = "linux")]
fn blocked_signal_masks(pid: u32) -> Vec<(String, u64)> {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return Vec::new();
    };
    tasks
        .filter_map(|t| {
            let dir = t.ok()?.path();
            let name = std::fs::read_to_string(dir.join("comm")).ok()?;
            let status = std::fs::read_to_string(dir.join("status")).ok()?;
            let line = status.lines().find(|l| l.starts_with("SigBlk:"))?;
            let mask = u64::from_str_radix(line["SigBlk:".len()..].trim(), 16).ok()?;
            Some((name.trim().to_owned(), mask))
        })
        .collect()
}

#[cfg(target_os = "linux")]
#[test]
fn a_sigterm_reaches_no_thread_and_ends_a_run_by_its_default_action() {
    // METIS installs a SIGTERM handler of its own during each call; a SIGTERM taken by it
    // crashed the run (a segfault or a failed ordering). So no thread may take it: every
    // thread blocks SIGTERM and SIGINT, and one thread waits for them.
    use raftsweep_solver::signals::SIGNAL_THREAD;
    use std::os::unix::process::ExitStatusExt;
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "flow.json",
        r#"{"model": "nsch", "level": 3, "t_final_s": 5.0, "output_every_s": 0.5,
            "area_fraction": 0.71, "seed": 4}"#,
    );
    let out = dir.path().join("out");
    let mut child = Command::new(env!("CARGO_BIN_EXE_raftsweep-sim"))
        .args([
            "run",
            &cfg,
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--threads",
            "2",
        ])
        .spawn()
        .expect("run raftsweep-sim");
    // Until the solver's thread pool runs beside the main and the signal thread.
    let started = std::time::Instant::now();
    let mut masks = blocked_signal_masks(child.id());
    while masks.len() < 4 && started.elapsed() < std::time::Duration::from_secs(20) {
        std::thread::sleep(std::time::Duration::from_millis(5));
        masks = blocked_signal_masks(child.id());
    }
    // The signal thread's mask reads open while it waits in sigwait (the kernel unblocks
    // the awaited signals for the wait); every other thread must block both.
    let stop = (1u64 << (15 - 1)) | (1u64 << (2 - 1)); // SIGTERM, SIGINT
    let waiting = masks.iter().filter(|(n, _)| n == SIGNAL_THREAD).count();
    let open: Vec<String> = masks
        .iter()
        .filter(|(n, m)| n != SIGNAL_THREAD && *m & stop != stop)
        .map(|(n, m)| format!("{n}: {m:016x}"))
        .collect();
    let kill = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("run kill");
    let status = child.wait().unwrap();
    assert!(masks.len() >= 4, "{} threads seen", masks.len());
    assert_eq!(waiting, 1, "{masks:?}");
    assert!(
        open.is_empty(),
        "threads that can take SIGTERM or SIGINT: {open:?}"
    );
    assert!(kill.success());
    assert_eq!(status.signal(), Some(15), "{status:?}");
}
