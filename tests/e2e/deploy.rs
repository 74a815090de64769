//! The deployment files checked offline: every manifest in deploy/k8s and the compose
//! file parse; their containers run this repository's image with commands and flags
//! the binaries accept (each flag looked up in the `--help` of the command it is
//! given to); probes and health checks hit routes a real server answers with 200; the
//! workers get time to release their runs before they are killed.

use crate::helpers::*;
use serde::Deserialize;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// Every YAML document of `path`, as JSON values.
fn documents(path: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(path).unwrap();
    serde_yaml_ng::Deserializer::from_str(&text)
        .map(|d| Value::deserialize(d).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
        .filter(|v| !v.is_null())
        .collect()
}

/// The `--help` of a command line's program and subcommands (`raftsweep-server token
/// import`), and the flags the line gives it.
fn check_command_line(words: &[String], context: &str) {
    let program = words[0].as_str();
    assert!(
        ["raftsweep-server", "raftsweep-worker", "raftsweep"].contains(&program),
        "{context}: runs {program}, not a raftsweep binary"
    );
    let subcommands: Vec<&str> = words[1..]
        .iter()
        .take_while(|w| !w.starts_with('-'))
        .map(String::as_str)
        .collect();
    let out = Command::new(bin(program))
        .args(&subcommands)
        .arg("--help")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{context}: {program} {subcommands:?} --help failed"
    );
    let help = String::from_utf8_lossy(&out.stdout);
    for flag in words.iter().filter(|w| w.starts_with("--")) {
        let flag = flag.split('=').next().unwrap();
        assert!(
            help.contains(&format!("{flag} ")) || help.contains(&format!("{flag}\n")),
            "{context}: {program} {} has no flag {flag}",
            subcommands.join(" ")
        );
    }
}

/// The raftsweep command lines of a container: its command, or each `a && b` part of an
/// `sh -c` script.
fn command_lines(command: &[String]) -> Vec<Vec<String>> {
    if command.first().map(String::as_str) == Some("sh") {
        let script = command.last().unwrap();
        script
            .split("&&")
            .map(|part| part.split_whitespace().map(str::to_string).collect())
            .collect()
    } else {
        vec![command.to_vec()]
    }
}

fn strings(v: &Value) -> Vec<String> {
    v.as_array()
        .map(|a| {
            a.iter()
                .filter_map(|s| s.as_str().map(str::to_string))
                .collect()
        })
        .unwrap_or_default()
}

#[tokio::test(flavor = "multi_thread")]
async fn the_kubernetes_manifests_and_the_compose_file_match_the_binaries_and_routes() {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(dir.path(), ServerOptions::default());
    let mut probes = Vec::new();
    let mut kinds = Vec::new();
    let mut manifests: Vec<PathBuf> = std::fs::read_dir(repo().join("deploy/k8s"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
        .collect();
    manifests.sort();
    assert!(manifests.len() >= 3, "{manifests:?}");
    for path in &manifests {
        for doc in documents(path) {
            let kind = doc["kind"].as_str().unwrap_or_default().to_string();
            let name = doc["metadata"]["name"].as_str().unwrap_or_default();
            kinds.push(format!("{kind}/{name}"));
            let pod = &doc["spec"]["template"]["spec"];
            if pod.is_null() {
                continue;
            }
            if kind == "StatefulSet" {
                assert_eq!(
                    doc["spec"]["replicas"], 1,
                    "one server: SQLite has one writer"
                );
            }
            let grace = pod["terminationGracePeriodSeconds"].as_u64().unwrap_or(30);
            for c in ["initContainers", "containers"]
                .iter()
                .flat_map(|k| pod[*k].as_array().cloned().unwrap_or_default())
            {
                let context = format!("{} {kind}/{name}/{}", path.display(), c["name"]);
                let image = c["image"].as_str().unwrap_or_default();
                assert!(image.starts_with("raftsweep:"), "{context}: image {image}");
                let command = strings(&c["command"]);
                for line in command_lines(&command) {
                    check_command_line(&line, &context);
                }
                if command.first().map(String::as_str) == Some("raftsweep-worker") {
                    // A worker stops between time steps, uploads a checkpoint and releases
                    // its run: seconds at level 5 (a step and a ~6 MB upload).
                    assert!(grace >= 60, "{context}: {grace} s to release a run");
                    let memory = c["resources"]["requests"]["memory"]
                        .as_str()
                        .unwrap_or_default();
                    assert_eq!(
                        memory, "3Gi",
                        "{context}: a level-5 nsch run peaks at 2.8 GB"
                    );
                }
                for probe in ["readinessProbe", "livenessProbe"] {
                    if let Some(p) = c[probe]["httpGet"]["path"].as_str() {
                        probes.push(p.to_string());
                    }
                }
            }
        }
    }
    for want in [
        "StatefulSet/raftsweep-server",
        "Service/raftsweep-server",
        "Deployment/raftsweep-worker",
        "ScaledObject/raftsweep-worker",
    ] {
        assert!(kinds.iter().any(|k| k == want), "{want} missing: {kinds:?}");
    }

    // The compose file: the same checks on its services.
    let compose = documents(&repo().join("docker-compose.yml")).remove(0);
    for (name, service) in compose["services"].as_object().unwrap() {
        let context = format!("docker-compose.yml service {name}");
        let image = service["image"].as_str().unwrap_or_default();
        assert!(image.starts_with("raftsweep:"), "{context}: image {image}");
        let mut command = strings(&service["entrypoint"]);
        command.extend(strings(&service["command"]));
        for line in command_lines(&command) {
            check_command_line(&line, &context);
        }
        if command.first().map(String::as_str) == Some("raftsweep-worker") {
            let grace = service["stop_grace_period"].as_str().unwrap_or("10s");
            let secs: u64 = grace.trim_end_matches('s').parse().unwrap();
            assert!(secs >= 30, "{context}: {grace} to release a run");
        }
        for word in strings(&service["healthcheck"]["test"]) {
            if let Some(i) = word.find("/readyz").or_else(|| word.find("/healthz")) {
                probes.push(word[i..].to_string());
            }
        }
    }

    assert!(probes.len() >= 3, "{probes:?}");
    for path in probes {
        let (status, _, _) = raw_http(&server.address, "GET", &path, "").await;
        assert_eq!(status, 200, "probe {path}");
    }
}
