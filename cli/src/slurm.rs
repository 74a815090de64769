//! `raftsweep slurm`: batch scripts that run raftsweep on a Slurm cluster.
//!
//! - `workers`: one `raftsweep-worker` per task (`--workers-per-node` tasks of
//!   `--cpus-per-worker` CPUs on each of `--nodes` nodes) against a server that runs
//!   elsewhere. Slurm signals the batch shell `--signal-before` seconds before the time
//!   limit with SIGUSR1 (`#SBATCH --signal=B:USR1@S`); the shell passes SIGTERM to the
//!   workers, which checkpoint and release their runs, and the job requeues itself,
//!   since work was left. `scancel` (SIGTERM to the shell and the workers) stops the
//!   workers the same way without a requeue. Workers leave on their own once no run
//!   has come for `--exit-when-idle-s`, so the job ends with the queue and is not
//!   requeued.
//! - `all`: the server too, inside the allocation, for users without a place to run
//!   one: on the first node, with its database and tokens in `--dir` (a shared file
//!   system), the specs submitted (idempotently, so a requeued job does not submit
//!   twice), workers on every node, and the server's URL written to `DIR/server-url`.
//!
//! Rejected: a job array of single workers, which cannot share one server started in
//! the job, and whose elements each wait in the queue.

use crate::error::CliError;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What both kinds of job ask Slurm for and how their workers run.
#[derive(Clone, Debug)]
pub struct Allocation {
    pub nodes: u32,
    pub workers_per_node: u32,
    pub cpus_per_worker: u32,
    pub partition: Option<String>,
    pub account: Option<String>,
    /// `HH:MM:SS`, `MM:SS`, `D-HH:MM:SS` or minutes, as sbatch takes it.
    pub time: Option<String>,
    pub signal_before_s: u32,
    pub checkpoint_every_s: f64,
    pub exit_when_idle_s: f64,
    pub job_name: String,
}

/// A workers-only job against `server`, with the workers' token in `token_file`.
#[derive(Clone, Debug)]
pub struct WorkersJob {
    pub server: String,
    pub token_file: Option<PathBuf>,
    pub alloc: Allocation,
}

/// The whole service in one job.
#[derive(Clone, Debug)]
pub struct AllJob {
    pub specs: Vec<PathBuf>,
    pub dir: PathBuf,
    pub port: u16,
    pub alloc: Allocation,
}

/// `'text'` for the shell, with single quotes inside escaped.
fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// Names Slurm takes for partitions and accounts (and nothing a shell would read).
fn check_name(field: &str, value: &str) -> Result<(), CliError> {
    let ok = !value.is_empty()
        && value.len() <= 128
        && value
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.,".contains(c));
    if ok {
        Ok(())
    } else {
        Err(CliError::usage(format!(
            "--{field} {value:?}: use letters, digits, '-', '_', '.' or ','"
        )))
    }
}

/// A time limit as sbatch reads it: minutes, MM:SS, HH:MM:SS, D-HH, D-HH:MM or
/// D-HH:MM:SS.
fn check_time(value: &str) -> Result<(), CliError> {
    let (days, rest) = match value.split_once('-') {
        Some((d, r)) => (Some(d), r),
        None => (None, value),
    };
    let numbers = |s: &str| !s.is_empty() && s.len() <= 6 && s.chars().all(|c| c.is_ascii_digit());
    let parts: Vec<&str> = rest.split(':').collect();
    let ok = days.is_none_or(numbers)
        && parts.len() <= 3
        && parts.iter().all(|p| numbers(p))
        && (days.is_some() || !rest.is_empty());
    if ok {
        Ok(())
    } else {
        Err(CliError::usage(format!(
            "--time {value:?}: give it as sbatch takes it, e.g. 04:00:00 or 1-12:00:00"
        )))
    }
}

impl Allocation {
    fn check(&self) -> Result<(), CliError> {
        for (field, v) in [
            ("nodes", self.nodes),
            ("workers-per-node", self.workers_per_node),
            ("cpus-per-worker", self.cpus_per_worker),
        ] {
            if v == 0 {
                return Err(CliError::usage(format!("--{field} must be at least 1")));
            }
        }
        if let Some(p) = &self.partition {
            check_name("partition", p)?;
        }
        if let Some(a) = &self.account {
            check_name("account", a)?;
        }
        if let Some(t) = &self.time {
            check_time(t)?;
        }
        check_name("job-name", &self.job_name)?;
        for (field, v) in [
            ("checkpoint-every-s", self.checkpoint_every_s),
            ("exit-when-idle-s", self.exit_when_idle_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(CliError::usage(format!(
                    "--{field} must be a non-negative number of seconds, got {v}"
                )));
            }
        }
        Ok(())
    }

    /// The `#SBATCH` lines.
    fn directives(&self, out: &mut String, log: &str) {
        let mut line = |s: String| {
            let _ = writeln!(out, "#SBATCH {s}");
        };
        line(format!("--job-name={}", self.job_name));
        line(format!("--nodes={}", self.nodes));
        line(format!("--ntasks-per-node={}", self.workers_per_node));
        line(format!("--cpus-per-task={}", self.cpus_per_worker));
        if let Some(p) = &self.partition {
            line(format!("--partition={p}"));
        }
        if let Some(a) = &self.account {
            line(format!("--account={a}"));
        }
        if let Some(t) = &self.time {
            line(format!("--time={t}"));
        }
        // SIGUSR1 to this shell (B:) before the limit: it stops the workers gracefully
        // and requeues the job (SIGTERM is scancel's, which must not requeue).
        line(format!("--signal=B:USR1@{}", self.signal_before_s));
        line("--requeue".into());
        line("--open-mode=append".into());
        line(format!("--output={log}"));
    }

    /// The worker step: one worker per task, SIGTERM passed on from the trap, then a
    /// requeue if the time limit (not an empty queue) ended it.
    fn worker_step(&self, out: &mut String) {
        let threads = self.cpus_per_worker;
        let _ = write!(
            out,
            r#"
export RAFTSWEEP_CHECKPOINT_EVERY_S={checkpoint}
{idle}signalled=0
# Slurm sends SIGUSR1 to this shell before the time limit (--signal=B:USR1@...): send
# SIGTERM to the workers' tasks (step 0, the only srun of this script; a SIGTERM to
# srun itself would abort the step and kill them), which checkpoint and release their
# runs; then requeue. On scancel Slurm signals the workers itself: wait, no requeue.
trap 'signalled=1; scancel --signal=TERM "$SLURM_JOB_ID.0"' USR1
trap 'echo "raftsweep: cancelled; workers releasing their runs"' TERM
srun --kill-on-bad-exit=0 --cpus-per-task={threads} bash -c \
  'exec raftsweep-worker --name "slurm-$SLURM_JOB_ID-$SLURM_PROCID" --concurrency 1 --solver-threads {threads}' &
workers=$!
# `wait` returns when the trap runs; wait again until the workers have released.
while kill -0 "$workers" 2>/dev/null; do wait "$workers" || true; done
"#,
            checkpoint = self.checkpoint_every_s,
            // 0: the workers serve until the time limit.
            idle = if self.exit_when_idle_s > 0.0 {
                format!(
                    "export RAFTSWEEP_EXIT_WHEN_IDLE_S={}\n",
                    self.exit_when_idle_s
                )
            } else {
                String::new()
            },
        );
    }

    fn requeue_if_signalled(out: &mut String) {
        out.push_str(
            r#"if [ "$signalled" = 1 ]; then
  echo "raftsweep: time limit near; runs checkpointed and released; requeueing job $SLURM_JOB_ID"
  scontrol requeue "$SLURM_JOB_ID"
fi
"#,
        );
    }
}

/// Refuses a token file others can read: the batch script names the file, and a
/// token in a world-readable file on a shared file system is everyone's.
pub fn check_token_file(path: &Path) -> Result<(), CliError> {
    use std::os::unix::fs::PermissionsExt;
    let meta = std::fs::metadata(path)
        .map_err(|e| CliError::usage(format!("token file {}: {e}", path.display())))?;
    let mode = meta.permissions().mode() & 0o777;
    if mode & 0o077 != 0 {
        return Err(CliError::usage(format!(
            "token file {} can be read by others (mode {mode:03o}): chmod 600 {}",
            path.display(),
            path.display()
        )));
    }
    Ok(())
}

/// The absolute form of `p` (the batch script runs in another directory, maybe on
/// another machine).
fn absolute(p: &Path) -> Result<PathBuf, CliError> {
    std::path::absolute(p).map_err(|e| CliError::usage(format!("{}: {e}", p.display())))
}

/// The sbatch script of a workers-only job.
pub fn workers_script(job: &WorkersJob) -> Result<String, CliError> {
    job.alloc.check()?;
    raftsweep_api::Client::new(&job.server).map_err(CliError::usage)?;
    let mut out = String::from("#!/bin/bash\n");
    out.push_str(
        "# Written by `raftsweep slurm workers`: raftsweep workers for a server elsewhere.\n",
    );
    job.alloc.directives(&mut out, "raftsweep-workers-%j.out");
    out.push_str("set -u\n");
    let _ = writeln!(out, "export RAFTSWEEP_SERVER={}", quote(&job.server));
    if let Some(f) = &job.token_file {
        check_token_file(f)?;
        let f = absolute(f)?;
        let _ = writeln!(
            out,
            "export RAFTSWEEP_TOKEN_FILE={}",
            quote(&f.to_string_lossy())
        );
    }
    job.alloc.worker_step(&mut out);
    Allocation::requeue_if_signalled(&mut out);
    Ok(out)
}

/// The sbatch script of a job that runs the whole service.
pub fn all_script(job: &AllJob) -> Result<String, CliError> {
    job.alloc.check()?;
    if job.specs.is_empty() {
        return Err(CliError::usage("give at least one sweep specification"));
    }
    let dir = absolute(&job.dir)?;
    let mut specs = Vec::new();
    for s in &job.specs {
        if !s.is_file() {
            return Err(CliError::usage(format!("{}: no such file", s.display())));
        }
        specs.push(absolute(s)?);
    }
    let mut out = String::from("#!/bin/bash\n");
    out.push_str(
        "# Written by `raftsweep slurm all`: the raftsweep server on the first node, its\n\
         # database in DIR, the sweeps submitted, workers on every node.\n",
    );
    let log = dir.join("job-%j.out");
    job.alloc.directives(&mut out, &log.to_string_lossy());
    let _ = write!(
        out,
        r#"set -u
dir={dir}
port={port}
mkdir -p "$dir" && chmod 700 "$dir"
db="$dir/raftsweep.db"
url="http://$(hostname -f 2>/dev/null || hostname):$port"
# Tokens once (a requeued job reuses them), readable by this user only.
if ! [ -s "$dir/worker_token" ]; then
  (umask 077
   raftsweep-server token create --db "$db" --role worker --name slurm-workers | tail -1 >"$dir/worker_token"
   raftsweep-server token create --db "$db" --role submit --name slurm-submit | tail -1 >"$dir/submit_token")
fi
raftsweep-server --db "$db" --listen "0.0.0.0:$port" --local-workers 0 >>"$dir/server.log" 2>&1 &
server=$!
echo "$url" >"$dir/server-url"
echo "raftsweep server: $url (tokens in $dir)"
echo "from your machine: ssh -N -L $port:$(hostname):$port LOGIN-NODE, then"
echo "  RAFTSWEEP_SERVER=http://127.0.0.1:$port RAFTSWEEP_TOKEN_FILE=<copy of $dir/submit_token> raftsweep list"
export RAFTSWEEP_SERVER="$url"
ready=0
for _ in $(seq 1 120); do
  if raftsweep --token-file "$dir/submit_token" list --limit 1 >/dev/null 2>&1; then ready=1; break; fi
  sleep 1
done
if [ "$ready" != 1 ]; then echo "raftsweep: the server did not start; see $dir/server.log"; kill "$server"; exit 1; fi
"#,
        dir = quote(&dir.to_string_lossy()),
        port = job.port,
    );
    for (k, spec) in specs.iter().enumerate() {
        let _ = writeln!(
            out,
            "raftsweep --token-file \"$dir/submit_token\" submit {} --idempotency-key \"slurm-$SLURM_JOB_ID-{k}\"",
            quote(&spec.to_string_lossy())
        );
    }
    out.push_str("export RAFTSWEEP_TOKEN_FILE=\"$dir/worker_token\"\n");
    job.alloc.worker_step(&mut out);
    out.push_str(
        "raftsweep --token-file \"$dir/submit_token\" list --limit 20\n\
         kill -TERM \"$server\" 2>/dev/null; wait \"$server\" || true\n",
    );
    Allocation::requeue_if_signalled(&mut out);
    Ok(out)
}

/// How to hand a script to Slurm.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Handover {
    /// Print the script only.
    DryRun,
    /// `sbatch --test-only`: Slurm checks the script and says when it would start.
    TestOnly,
    Sbatch,
}

/// Writes `script` to `path` and, unless `how` is a dry run, submits it with sbatch;
/// returns what to print.
pub fn submit(script: &str, path: &Path, how: Handover) -> Result<String, CliError> {
    if how == Handover::DryRun {
        return Ok(script.to_string());
    }
    std::fs::write(path, script)
        .map_err(|e| CliError::usage(format!("cannot write {}: {e}", path.display())))?;
    let mut cmd = std::process::Command::new("sbatch");
    if how == Handover::TestOnly {
        cmd.arg("--test-only");
    } else {
        cmd.arg("--parsable");
    }
    let output = cmd.arg(path).output().map_err(|e| {
        CliError::usage(format!(
            "cannot run sbatch ({e}): is this a Slurm login node? --dry-run prints the script"
        ))
    })?;
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    if !output.status.success() {
        return Err(CliError::usage(format!(
            "sbatch refused {}: {}",
            path.display(),
            text.trim()
        )));
    }
    Ok(match how {
        Handover::TestOnly => format!("{} (script {})", text.trim(), path.display()),
        _ => format!(
            "submitted batch job {} (script {})",
            text.trim().split(';').next().unwrap_or_default(),
            path.display()
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn alloc() -> Allocation {
        Allocation {
            nodes: 2,
            workers_per_node: 4,
            cpus_per_worker: 1,
            partition: Some("compute".into()),
            account: Some("lipids".into()),
            time: Some("04:00:00".into()),
            signal_before_s: 120,
            checkpoint_every_s: 300.0,
            exit_when_idle_s: 300.0,
            job_name: "raftsweep-workers".into(),
        }
    }

    #[test]
    fn the_workers_script_asks_for_the_allocation_and_a_signal_before_the_limit() {
        let s = workers_script(&WorkersJob {
            server: "http://head:8080".into(),
            token_file: None,
            alloc: alloc(),
        })
        .unwrap();
        for line in [
            "#SBATCH --nodes=2",
            "#SBATCH --ntasks-per-node=4",
            "#SBATCH --cpus-per-task=1",
            "#SBATCH --partition=compute",
            "#SBATCH --account=lipids",
            "#SBATCH --time=04:00:00",
            "#SBATCH --signal=B:USR1@120",
            "#SBATCH --requeue",
            "export RAFTSWEEP_SERVER='http://head:8080'",
            "export RAFTSWEEP_EXIT_WHEN_IDLE_S=300",
        ] {
            assert!(s.lines().any(|l| l == line), "{line} missing in\n{s}");
        }
        assert!(s.contains("scontrol requeue"));
        assert!(s.starts_with("#!/bin/bash\n"));
    }

    #[test]
    fn bad_allocations_are_refused_naming_the_flag() {
        let bad = |f: &dyn Fn(&mut Allocation)| {
            let mut a = alloc();
            f(&mut a);
            let e = workers_script(&WorkersJob {
                server: "http://head:8080".into(),
                token_file: None,
                alloc: a,
            })
            .unwrap_err();
            e.lines[0].clone()
        };
        assert!(bad(&|a| a.nodes = 0).contains("--nodes"));
        assert!(bad(&|a| a.partition = Some("x; rm -rf /".into())).contains("--partition"));
        assert!(bad(&|a| a.time = Some("four hours".into())).contains("--time"));
        assert!(bad(&|a| a.exit_when_idle_s = f64::NAN).contains("--exit-when-idle-s"));
        for ok in ["30", "04:00:00", "1-12:00:00", "2-06", "45:00"] {
            check_time(ok).unwrap();
        }
    }

    #[test]
    fn a_token_file_others_can_read_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("token");
        std::fs::write(&f, "secret\n").unwrap();
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = check_token_file(&f).unwrap_err();
        assert!(e.lines[0].contains("chmod 600"), "{:?}", e.lines);
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o600)).unwrap();
        check_token_file(&f).unwrap();
    }

    #[test]
    fn the_all_script_starts_the_server_submits_once_and_writes_its_url() {
        let dir = tempfile::tempdir().unwrap();
        let spec = dir.path().join("sweep.json");
        std::fs::write(&spec, "{}").unwrap();
        let s = all_script(&AllJob {
            specs: vec![spec.clone()],
            dir: dir.path().join("service"),
            port: 8123,
            alloc: Allocation {
                job_name: "raftsweep".into(),
                ..alloc()
            },
        })
        .unwrap();
        assert!(s.contains("--listen \"0.0.0.0:$port\""));
        assert!(s.contains("port=8123"));
        assert!(s.contains("--idempotency-key \"slurm-$SLURM_JOB_ID-0\""));
        assert!(s.contains("\"$dir/server-url\""));
        assert!(s.contains(&spec.to_string_lossy().to_string()));
        let missing = all_script(&AllJob {
            specs: vec![dir.path().join("nope.json")],
            dir: dir.path().to_path_buf(),
            port: 8123,
            alloc: alloc(),
        })
        .unwrap_err();
        assert!(missing.lines[0].contains("no such file"));
    }

    #[test]
    fn quoting_survives_single_quotes() {
        assert_eq!(quote("a'b"), r"'a'\''b'");
    }
}
