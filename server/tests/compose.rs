//! docker-compose.yml, without Docker: its services' commands and
//! environments are run as real processes on temporary folders standing in
//! for its volumes (setup, then a worker and a server with no in-process
//! worker), and must give a server whose default suites the separate worker
//! prepares. Also checked: the truth volume is read-only for the server only.

#![allow(clippy::unwrap_used, clippy::panic)]

use std::collections::HashMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_mapbench");

fn compose() -> Value {
    let text = include_str!("../../docker-compose.yml");
    let yaml: serde_norway::Value = serde_norway::from_str(text).unwrap();
    serde_json::to_value(yaml).unwrap()
}

/// A service's command (after the image's entrypoint, `mapbench`).
fn command(service: &Value) -> Vec<String> {
    service["command"].as_array().unwrap().iter().map(|a| a.as_str().unwrap().to_owned()).collect()
}

/// The service's mounts: (volume, path in the container, read-only).
fn mounts(service: &Value) -> Vec<(String, String, bool)> {
    service["volumes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| {
            let parts: Vec<&str> = v.as_str().unwrap().split(':').collect();
            (parts[0].to_owned(), parts[1].to_owned(), parts.get(2) == Some(&"ro"))
        })
        .collect()
}

/// The environment a service's process gets: the image's, the service's, and
/// the volumes at `root`. The server listens where tests listen.
fn environment(service: &Value, root: &Path) -> HashMap<String, String> {
    let dockerfile = include_str!("../../Dockerfile");
    assert!(dockerfile.contains("MAPBENCH_DATA_DIR=/data MAPBENCH_TRUTH_DIR=/truth"), "the image's folders");
    let mut env: HashMap<String, String> = HashMap::new();
    env.insert("MAPBENCH_DATA_DIR".into(), root.join("data").display().to_string());
    env.insert("MAPBENCH_TRUTH_DIR".into(), root.join("truth").display().to_string());
    env.insert("RUST_LOG".into(), "warn".into());
    if let Some(vars) = service["environment"].as_object() {
        for (k, v) in vars {
            env.insert(k.clone(), v.as_str().unwrap().to_owned());
        }
    }
    if env.contains_key("MAPBENCH_ADDR") {
        env.insert("MAPBENCH_ADDR".into(), "127.0.0.1:0".into());
    }
    env
}

fn spawn(service: &Value, root: &Path, stdout: Stdio) -> Child {
    Command::new(BIN)
        .args(command(service))
        .envs(environment(service, root))
        .stdout(stdout)
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn the_truth_volume_is_read_only_for_the_server_only() {
    let c = compose();
    let services = c["services"].as_object().unwrap();
    assert_eq!(services.keys().collect::<Vec<_>>(), ["server", "setup", "worker"]);
    for (name, service) in services {
        let m = mounts(service);
        assert!(m.contains(&("data".into(), "/data".into(), false)), "{name} shares the data volume: {m:?}");
        let truth = m.iter().find(|(v, _, _)| v == "truth").unwrap_or_else(|| panic!("{name} mounts the truth"));
        assert_eq!(truth.1, "/truth");
        assert_eq!(truth.2, name == "server", "{name}: the truth is read-only exactly for the server");
    }
    assert!(c["volumes"]["data"].is_null() && c["volumes"]["truth"].is_null(), "two named volumes");
    assert!(command(&c["services"]["server"]).windows(2).any(|w| w == ["--workers", "0"]), "the server scores nothing");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_services_run_as_composed() {
    let c = compose();
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();

    // setup: runs to its end, twice (the second start finds the suites).
    for expected in ["created the default suites", "nothing to do"] {
        let out = Command::new(BIN)
            .args(command(&c["services"]["setup"]))
            .envs(environment(&c["services"]["setup"], root))
            .output()
            .unwrap();
        assert!(out.status.success(), "setup: {}", String::from_utf8_lossy(&out.stderr));
        assert!(String::from_utf8_lossy(&out.stdout).contains(expected), "{}", String::from_utf8_lossy(&out.stdout));
    }

    let mut server = spawn(&c["services"]["server"], root, Stdio::piped());
    let mut line = String::new();
    std::io::BufRead::read_line(&mut std::io::BufReader::new(server.stdout.take().unwrap()), &mut line).unwrap();
    let _server = Killed(server);
    let base = line.trim().strip_prefix("listening on ").unwrap_or_else(|| panic!("{line}")).to_owned();
    let http = reqwest::Client::new();
    let ready = http.get(format!("{base}/readyz")).send().await.unwrap();
    assert_eq!(ready.status(), reqwest::StatusCode::OK, "the health check's URL answers");

    // Without the worker nothing is prepared: the server scores nothing itself.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let metrics = http.get(format!("{base}/metrics")).send().await.unwrap().text().await.unwrap();
    let prepared = r#"mapbench_jobs{kind="prepare_dataset",state="done"}"#;
    assert!(!metrics.contains(prepared), "no dataset is prepared without the worker:\n{metrics}");

    // With it, the datasets are prepared: their baselines are on the boards.
    let _worker = Killed(spawn(&c["services"]["worker"], root, Stdio::null()));
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let board: Value = http
            .get(format!("{base}/api/v1/suites/manhattan-2d/leaderboard"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let baselines = board["rows"].as_array().unwrap().iter().filter(|r| r["baseline"] == true).count();
        // The four native baselines and the WASI reference (manhattan-2d takes code).
        if baselines == 5 {
            break;
        }
        assert!(Instant::now() < deadline, "the worker did not prepare manhattan-2d: {board}");
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
}
