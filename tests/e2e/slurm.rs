//! On a real Slurm cluster: `raftsweep slurm workers` submits workers that finish a
//! sweep; `scancel` mid-run makes them checkpoint and release their runs, and a second
//! job resumes them; `raftsweep slurm all` runs the whole service inside one job.
//!
//! Needs `sinfo` to answer (CI brings up a one-node cluster with
//! deploy/slurm/local-cluster.sh); without Slurm the tests say so and pass, unless
//! `RAFTSWEEP_REQUIRE_SLURM=1`, which makes a missing cluster a failure.

use crate::helpers::*;
use raftsweep_api::Client;
use raftsweep_api::types::{AttemptOutcome, RunState};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// Whether a Slurm controller answers here; panics when one is required and missing.
fn slurm_up() -> bool {
    let up = Command::new("sinfo")
        .args(["-h", "-o", "%t"])
        .output()
        .is_ok_and(|o| {
            let states = String::from_utf8_lossy(&o.stdout).to_string();
            o.status.success() && ["idle", "mix", "alloc"].iter().any(|s| states.contains(s))
        });
    if !up {
        assert!(
            std::env::var("RAFTSWEEP_REQUIRE_SLURM").as_deref() != Ok("1"),
            "RAFTSWEEP_REQUIRE_SLURM=1 but no idle Slurm node answers `sinfo` \
             (deploy/slurm/local-cluster.sh starts one)"
        );
        eprintln!("no Slurm cluster here: skipping (deploy/slurm/local-cluster.sh starts one)");
    }
    up
}

/// `raftsweep ARGS` in `dir`, with this build's binaries first on PATH (the batch
/// scripts call them by name; sbatch passes the environment on to the job).
fn raftsweep(dir: &Path, args: &[&str]) -> String {
    let bin_dir = bin("raftsweep-worker").parent().unwrap().to_path_buf();
    let path = format!(
        "{}:{}",
        bin_dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let out = Command::new(bin("raftsweep"))
        .args(args)
        .current_dir(dir)
        .env("PATH", path)
        // Idle workers notice an empty queue within a second.
        .env("RAFTSWEEP_POLL_WAIT_S", "1")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "raftsweep {args:?}: {text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

/// Cancels the test's jobs when it ends, passed or not, so none outlives it.
#[derive(Default)]
struct Jobs(std::sync::Mutex<Vec<String>>);

impl Jobs {
    fn track(&self, id: &str) -> String {
        if let Ok(mut ids) = self.0.lock() {
            ids.push(id.to_string());
        }
        id.to_string()
    }
}

impl Drop for Jobs {
    fn drop(&mut self) {
        if let Ok(ids) = self.0.lock() {
            for id in ids.iter() {
                let _ = Command::new("scancel").arg(id).status();
            }
        }
    }
}

/// The job id of `submitted batch job N (script …)`.
fn job_id(reply: &str) -> String {
    reply
        .split_whitespace()
        .nth(3)
        .unwrap_or_else(|| panic!("no job id in {reply:?}"))
        .to_string()
}

fn job_running(id: &str) -> bool {
    Command::new("squeue")
        .args(["-h", "-j", id, "-o", "%T"])
        .output()
        .is_ok_and(|o| !String::from_utf8_lossy(&o.stdout).trim().is_empty())
}

async fn wait_for_job_end(id: &str, dir: &Path) {
    let out = dir.to_path_buf();
    wait_for(
        &format!("Slurm job {id} to end"),
        Duration::from_secs(240),
        || async { (!job_running(id)).then_some(()) },
        || job_output(&out),
    )
    .await;
}

/// Every job output file in `dir`.
fn job_output(dir: &Path) -> String {
    let mut text = String::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if name.ends_with(".out") || name.ends_with(".log") {
            text += &format!(
                "--- {name}\n{}\n",
                std::fs::read_to_string(e.path()).unwrap_or_default()
            );
        }
    }
    text
}

#[tokio::test(flavor = "multi_thread")]
async fn slurm_workers_finish_a_sweep_and_scancel_releases_runs_that_the_next_job_resumes() {
    if !slurm_up() {
        return;
    }
    let started = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(
        dir.path(),
        ServerOptions {
            extra: &fast_leases("10"),
            ..Default::default()
        },
    );
    let c = &server.client;
    let sweep = c
        .create_sweep(&small_sweep(1, 3, 3, 20.0, 0.25), None)
        .await
        .unwrap();
    let submit = |name: &str| {
        let script = dir.path().join(name);
        raftsweep(
            dir.path(),
            &[
                "--server",
                &server.address,
                "slurm",
                "workers",
                "--nodes",
                "1",
                "--workers-per-node",
                "2",
                "--time",
                "00:10:00",
                "--checkpoint-every-s",
                "0.3",
                "--exit-when-idle-s",
                "2",
                "--script",
                script.to_str().unwrap(),
            ],
        )
    };
    let jobs = Jobs::default();
    let first = jobs.track(&job_id(&submit("first.sbatch")));
    // Cancel once a run is part-way with a checkpoint stored.
    wait_for(
        "a run of the first job to store a checkpoint",
        Duration::from_secs(180),
        || async {
            for r in c.all_runs(sweep.id, None).await.ok()? {
                let run = c.run(r.id).await.ok()?;
                if run.state == RunState::Running && run.checkpoint.is_some() {
                    return Some(());
                }
            }
            None
        },
        || format!("{}\n{}", server.logs(), job_output(dir.path())),
    )
    .await;
    let status = Command::new("scancel").arg(&first).status().unwrap();
    assert!(status.success());
    wait_for_job_end(&first, dir.path()).await;

    // Every run is queued again (released, no attempt spent) or done; the released ones
    // kept checkpoints.
    let mut released = 0;
    let mut seen = Vec::new();
    for r in c.all_runs(sweep.id, None).await.unwrap() {
        let run = c.run(r.id).await.unwrap();
        seen.push((run.id, run.state, run.attempts.clone()));
        assert!(
            matches!(run.state, RunState::Queued | RunState::Succeeded),
            "run {} is {:?} after scancel: {:?}\n{}",
            r.id,
            run.state,
            run.attempts,
            job_output(dir.path())
        );
        if run.state == RunState::Queued && !run.attempts.is_empty() {
            assert_eq!(
                run.attempts.last().unwrap().outcome,
                AttemptOutcome::Released
            );
            assert!(
                run.checkpoint.is_some(),
                "run {} released without a checkpoint",
                r.id
            );
            released += 1;
        }
    }
    assert!(
        released >= 1,
        "scancel released no run: {seen:?}\n{}",
        job_output(dir.path())
    );

    assert!(!job_running(&first), "a cancelled job is not requeued");

    // The second job meets its time limit: Slurm's warning (SIGUSR1 to the batch shell,
    // sent here by hand) makes its workers release their runs and the job requeue
    // itself; the requeued job resumes them and finishes.
    let second = jobs.track(&job_id(&submit("second.sbatch")));
    wait_for(
        "a run of the second job to store a checkpoint",
        Duration::from_secs(300),
        || async {
            for r in c.all_runs(sweep.id, None).await.ok()? {
                let run = c.run(r.id).await.ok()?;
                let mine = run
                    .attempts
                    .last()
                    .is_some_and(|a| a.worker_name.starts_with(&format!("slurm-{second}-")));
                if mine && run.state == RunState::Running && run.checkpoint.is_some() {
                    return Some(());
                }
            }
            None
        },
        || format!("{}\n{}", server.logs(), job_output(dir.path())),
    )
    .await;
    let status = Command::new("scancel")
        .args(["--batch", "--signal=USR1", &second])
        .status()
        .unwrap();
    assert!(status.success());
    let done = wait_for_completion(
        "the requeued second job to finish the sweep",
        c,
        sweep.id,
        Duration::from_secs(400),
        || format!("{}\n{}", server.logs(), job_output(dir.path())),
    )
    .await;
    assert_eq!(done.counts.succeeded, 3);
    let (mut resumed, mut released_total) = (0, 0);
    for r in c.all_runs(sweep.id, None).await.unwrap() {
        let run = c.run(r.id).await.unwrap();
        resumed += count_attempts(&run, |a| a.resumed_from_t_s.is_some());
        released_total += count_attempts(&run, |a| a.outcome == AttemptOutcome::Released);
        assert_eq!(
            run.attempts_used,
            1,
            "releases spend no attempt: {:?}\n{}\n{}",
            run.attempts,
            server.logs(),
            job_output(dir.path())
        );
        assert_every_output_once(c, r.id, 81).await;
    }
    assert!(
        released_total > released,
        "the time-limit warning released runs too"
    );
    assert!(
        resumed >= released_total,
        "{resumed} resumed of {released_total} released"
    );
    let requeued = job_output(dir.path()).contains(&format!("requeueing job {second}"));
    assert!(requeued, "{}", job_output(dir.path()));
    // The workers leave once the queue is empty, so the job ends by itself.
    wait_for_job_end(&second, dir.path()).await;
    println!(
        "slurm workers: job {first} cancelled ({released} runs released with checkpoints), \
         job {second} warned of its time limit and requeued ({released_total} releases in all), \
         {resumed} attempts resumed from checkpoints, 3 of 3 runs succeeded with every output \
         once, {:.0} s wall",
        started.elapsed().as_secs_f64()
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn slurm_all_runs_the_server_the_sweep_and_the_workers_in_one_job() {
    if !slurm_up() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let spec = dir.path().join("sweep.json");
    std::fs::write(&spec, small_sweep(1, 2, 2, 1.0, 0.25).to_string()).unwrap();
    let service = dir.path().join("service");
    let port = free_port().to_string();
    let reply = raftsweep(
        dir.path(),
        &[
            "slurm",
            "all",
            spec.to_str().unwrap(),
            "--dir",
            service.to_str().unwrap(),
            "--port",
            &port,
            "--nodes",
            "1",
            "--workers-per-node",
            "2",
            "--time",
            "00:10:00",
            "--exit-when-idle-s",
            "2",
        ],
    );
    let jobs = Jobs::default();
    let job = jobs.track(&job_id(&reply));
    let url_file = service.join("server-url");
    let url = wait_for(
        "the job to write its server's URL",
        Duration::from_secs(120),
        || async {
            let url = std::fs::read_to_string(&url_file).ok()?;
            Some(url.trim().to_string()).filter(|u| !u.is_empty())
        },
        || job_output(&service),
    )
    .await;
    let token = std::fs::read_to_string(service.join("submit_token")).unwrap();
    let c = Client::with_token(&url, Some(token.trim())).unwrap();
    let sweeps = wait_for(
        "the job to submit the sweep",
        Duration::from_secs(120),
        || async {
            let list = c.list_sweeps(None, 10).await.ok()?;
            (!list.items.is_empty()).then_some(list.items)
        },
        || job_output(&service),
    )
    .await;
    let done = wait_for_completion(
        "the sweep inside the job",
        &c,
        sweeps[0].id,
        Duration::from_secs(240),
        || job_output(&service),
    )
    .await;
    assert_eq!(done.counts.succeeded, 2);
    // Workers leave on an empty queue, then the job stops its server and ends.
    wait_for_job_end(&job, &service).await;
    assert!(c.health().await.is_err(), "the server stopped with the job");
    let mode = std::os::unix::fs::PermissionsExt::mode(
        &std::fs::metadata(service.join("worker_token"))
            .unwrap()
            .permissions(),
    );
    assert_eq!(mode & 0o077, 0, "tokens readable by the user only");
}
