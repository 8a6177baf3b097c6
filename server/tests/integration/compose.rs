//! docker-compose.yml, twice.
//!
//! Without Docker: its services' commands and environments are run as real
//! processes on temporary folders standing in for its volumes (setup, then a
//! worker and a server with no in-process worker), and must give a server
//! whose default suites the separate worker prepares. Also checked: the truth
//! volume is read-only for the server only.
//!
//! With Docker (where `docker info` answers, as `.ci/run` provides; else it
//! skips with a message): the image is built FROM scratch (Dockerfile.runtime)
//! around `MAPBENCH_IMAGE_BINARY` (a static build) or else the tests' own
//! binary with its libraries (what CI does), `docker-compose up` runs
//! setup, the server and two workers on named volumes, an upload over the
//! published port is scored, `docker-compose restart worker` in the middle of
//! a batch loses nothing, and `down -v` removes it all. The PostgreSQL variant
//! (docker-compose.postgres.yml) runs the same services against the host's
//! PostgreSQL (`MAPBENCH_TEST_POSTGRES`), on the host's network.

#![allow(clippy::unwrap_used, clippy::panic)]

use std::collections::HashMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::common::process::SMALL_DEFAULTS;

const BIN: &str = env!("CARGO_BIN_EXE_mapbench");

fn compose() -> Value {
    let text = include_str!("../../../docker-compose.yml");
    let mut yaml: serde_norway::Value = serde_norway::from_str(text).unwrap();
    // The services share their image and volumes through an anchor (`<<: *mapbench`).
    yaml.apply_merge().unwrap();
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
    let dockerfile = include_str!("../../../Dockerfile");
    assert!(dockerfile.contains("MAPBENCH_DATA_DIR=/data MAPBENCH_TRUTH_DIR=/truth"), "the image's folders");
    let mut env: HashMap<String, String> = HashMap::new();
    env.insert("MAPBENCH_DATA_DIR".into(), root.join("data").display().to_string());
    env.insert("MAPBENCH_TRUTH_DIR".into(), root.join("truth").display().to_string());
    env.insert("RUST_LOG".into(), "warn".into());
    if let Some(vars) = service["environment"].as_object() {
        for (k, v) in vars {
            env.insert(k.clone(), defaults(v.as_str().unwrap()));
        }
    }
    if env.contains_key("MAPBENCH_ADDR") {
        env.insert("MAPBENCH_ADDR".into(), "127.0.0.1:0".into());
    }
    env
}

/// A value with compose's `${VAR:-default}` read as the default (the tests set no such variable).
fn defaults(v: &str) -> String {
    match v.strip_prefix("${").and_then(|r| r.strip_suffix('}')).and_then(|r| r.split_once(":-")) {
        Some((_, default)) => default.to_owned(),
        None => v.to_owned(),
    }
}

fn spawn(service: &Value, root: &Path, stdout: Stdio) -> Child {
    Command::new(BIN)
        .args(command(service))
        .envs(environment(service, root))
        .envs(SMALL_DEFAULTS)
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
            .envs(SMALL_DEFAULTS)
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

// ---- with Docker ----

/// Runs a command; its stdout, or a failure with its stderr.
fn sh(program: &str, args: &[&str], env: &[(&str, &str)]) -> Result<String, String> {
    let out =
        Command::new(program).args(args).envs(env.iter().copied()).output().map_err(|e| format!("{program}: {e}"))?;
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    } else {
        Err(format!(
            "{program} {args:?}: {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ))
    }
}

/// The binary to put in the image, where Docker runs; `None` (with the reason
/// printed) otherwise. `MAPBENCH_IMAGE_BINARY` names one (a static build:
/// `cargo build --release --target x86_64-unknown-linux-musl --bin mapbench`);
/// without it the tests' own build goes in, with its libraries
/// (scripts/image-context.sh), as in CI.
fn docker_and_binary() -> Option<std::path::PathBuf> {
    if sh("docker", &["info"], &[]).is_err() || sh("docker-compose", &["version"], &[]).is_err() {
        eprintln!("skipping: no Docker engine or no docker-compose here (.ci/run installs and starts them)");
        return None;
    }
    let binary = std::env::var_os("MAPBENCH_IMAGE_BINARY")
        .map_or_else(|| std::path::PathBuf::from(BIN), std::path::PathBuf::from);
    assert!(binary.is_file(), "{} is not a file (MAPBENCH_IMAGE_BINARY)", binary.display());
    eprintln!("the image's binary: {}", binary.display());
    Some(binary)
}

/// Builds the image from `binary` (Dockerfile.runtime); returns its tag.
fn build_image(binary: &Path, root: &Path) -> String {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let context = root.join("image");
    sh(
        "sh",
        &[
            &repo.join("scripts/image-context.sh").display().to_string(),
            &binary.display().to_string(),
            &context.display().to_string(),
        ],
        &[],
    )
    .unwrap();
    let tag = format!("mapbench-test:{}", std::process::id());
    sh("docker", &["build", "-q", "-t", &tag, &context.display().to_string()], &[]).unwrap();
    tag
}

/// A compose project that is taken down with its volumes, whatever happens.
struct Project {
    name: String,
    files: Vec<String>,
    env: Vec<(String, String)>,
    image: String,
}

impl Project {
    fn compose(&self, args: &[&str]) -> Result<String, String> {
        let mut all: Vec<&str> = vec!["-p", &self.name];
        for f in &self.files {
            all.extend(["-f", f.as_str()]);
        }
        all.extend(args);
        let env: Vec<(&str, &str)> = self.env.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
        sh("docker-compose", &all, &env)
    }
}

impl Drop for Project {
    fn drop(&mut self) {
        if std::thread::panicking()
            && let Ok(logs) = self.compose(&["logs", "--no-color", "--tail", "40"])
        {
            eprintln!("{logs}");
        }
        let _ = self.compose(&["down", "-v", "--remove-orphans", "-t", "5"]);
        let _ = sh("docker", &["image", "rm", "-f", &self.image], &[]);
    }
}

/// A free port on 127.0.0.1 (released at once, for the container to publish).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

async fn wait_ready(http: &reqwest::Client, base: &str, limit: Duration) {
    let deadline = Instant::now() + limit;
    loop {
        if let Ok(r) = http.get(format!("{base}/readyz")).send().await
            && r.status() == reqwest::StatusCode::OK
        {
            return;
        }
        assert!(Instant::now() < deadline, "{base}/readyz did not answer 200 within {limit:?}");
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
}

/// Uploads the problem's own initial estimate of each manhattan-2d dataset as a
/// submission (a valid posterior: the vertices as given); returns its id.
async fn upload(http: &reqwest::Client, base: &str, token: &str, method: &str) -> i64 {
    let suite: Value =
        http.get(format!("{base}/api/v1/suites/manhattan-2d")).send().await.unwrap().json().await.unwrap();
    let mut files = Vec::new();
    for d in suite["datasets"].as_array().unwrap() {
        let slug = d["slug"].as_str().unwrap();
        let problem =
            http.get(format!("{base}/api/v1/datasets/{slug}/problem")).send().await.unwrap().bytes().await.unwrap();
        let vertices: String = String::from_utf8_lossy(&problem)
            .lines()
            .filter(|l| l.starts_with("VERTEX"))
            .map(|l| format!("{l}\n"))
            .collect();
        files.push((format!("{slug}.g2o"), vertices.into_bytes()));
    }
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    for (name, content) in &files {
        zip.start_file(name.as_str(), zip::write::SimpleFileOptions::default()).unwrap();
        std::io::Write::write_all(&mut zip, content).unwrap();
    }
    let zip = zip.finish().unwrap().into_inner();
    let meta = serde_json::json!({ "suite": "manhattan-2d", "method": method, "publish": true, "same_parameters": true,
            "allow_duplicate": true });
    let form = reqwest::multipart::Form::new()
        .text("meta", meta.to_string())
        .part("archive", reqwest::multipart::Part::bytes(zip).file_name("r.zip"));
    let r = http.post(format!("{base}/api/v1/submissions")).bearer_auth(token).multipart(form).send().await.unwrap();
    assert_eq!(r.status(), reqwest::StatusCode::ACCEPTED, "{}", r.text().await.unwrap());
    r.json::<Value>().await.unwrap()["id"].as_i64().unwrap()
}

async fn status_of(http: &reqwest::Client, base: &str, token: &str, id: i64) -> Value {
    http.get(format!("{base}/api/v1/submissions/{id}")).bearer_auth(token).send().await.unwrap().json().await.unwrap()
}

async fn wait_all_done(http: &reqwest::Client, base: &str, token: &str, ids: &[i64], limit: Duration) {
    let deadline = Instant::now() + limit;
    for &id in ids {
        loop {
            let v = status_of(http, base, token, id).await;
            if v["status"] == "done" {
                break;
            }
            assert_ne!(v["status"], "failed", "{v}");
            assert!(Instant::now() < deadline, "submission {id} was not scored within {limit:?}: {v}");
            tokio::time::sleep(Duration::from_millis(300)).await;
        }
    }
}

/// The whole life of a compose project: up, an upload scored, a worker
/// restarted in the middle of a batch with nothing lost, down.
async fn run_project(project: &Project, base: &str) {
    project.compose(&["up", "-d", "--scale", "worker=2"]).unwrap();
    let http = reqwest::Client::new();
    wait_ready(&http, base, Duration::from_secs(180)).await;
    let token =
        project.compose(&["exec", "-T", "server", "/mapbench", "token", "create", "--name", "compose"]).unwrap();
    let token = token.trim().to_owned();
    assert!(token.starts_with("mb_"), "{token}");
    // The default suites hide their truth, so they have a quota: lifted for the batch.
    project.compose(&["exec", "-T", "server", "/mapbench", "suite", "quota", "manhattan-2d", "--count", "0"]).unwrap();
    let first = upload(&http, base, &token, "initial estimate").await;
    wait_all_done(&http, base, &token, &[first], Duration::from_secs(300)).await;

    // A batch, and both workers restarted while it is being scored.
    let mut batch = Vec::new();
    for k in 0..6 {
        batch.push(upload(&http, base, &token, &format!("batch {k}")).await);
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    project.compose(&["restart", "-t", "1", "worker"]).unwrap();
    wait_all_done(&http, base, &token, &batch, Duration::from_secs(300)).await;
    let suite: Value =
        http.get(format!("{base}/api/v1/suites/manhattan-2d")).send().await.unwrap().json().await.unwrap();
    let datasets = suite["datasets"].as_array().unwrap().len();
    for id in batch.iter().chain([&first]) {
        let v = status_of(&http, base, &token, *id).await;
        assert_eq!(v["results"].as_array().unwrap().len(), datasets, "every dataset scored once: {v}");
    }
    // The image's own health check passes in the running container.
    let health = project.compose(&["exec", "-T", "server", "/mapbench", "healthcheck"]).unwrap();
    assert!(health.contains("200"), "{health}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn docker_compose_runs_the_image_for_real() {
    let Some(binary) = docker_and_binary() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let image = build_image(&binary, tmp.path());
    let size: u64 =
        sh("docker", &["image", "inspect", "-f", "{{.Size}}", &image], &[]).unwrap().trim().parse().unwrap();
    eprintln!("image {image}: {:.1} MB", size as f64 / 1e6);
    let user = sh("docker", &["image", "inspect", "-f", "{{.Config.User}}", &image], &[]).unwrap();
    assert_eq!(user.trim(), "10001:10001", "the image runs as a non-root uid");
    let port = free_port();
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let project = Project {
        name: format!("mapbenchtest{}", std::process::id()),
        files: vec![repo.join("docker-compose.yml").display().to_string()],
        env: vec![("MAPBENCH_IMAGE".into(), image.clone()), ("MAPBENCH_PUBLISH".into(), format!("127.0.0.1:{port}"))],
        image,
    };
    run_project(&project, &format!("http://127.0.0.1:{port}")).await;
    let volumes = sh("docker", &["volume", "ls", "-q"], &[]).unwrap();
    assert!(volumes.contains(&format!("{}_data", project.name)), "named volumes: {volumes}");
    drop(project);
    let volumes = sh("docker", &["volume", "ls", "-q"], &[]).unwrap();
    assert!(!volumes.contains("mapbenchtest"), "down -v removed the volumes: {volumes}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn docker_compose_on_postgresql() {
    let Some(binary) = docker_and_binary() else { return };
    let Ok(admin_url) = std::env::var("MAPBENCH_TEST_POSTGRES") else {
        eprintln!("skipping: MAPBENCH_TEST_POSTGRES is not set (.ci/run starts PostgreSQL and sets it)");
        return;
    };
    // A database of its own on the host's server.
    let name = format!("mapbench_compose_{}", std::process::id());
    let admin = sqlx::PgPool::connect(&admin_url).await.unwrap();
    sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}"))).execute(&admin).await.unwrap();
    let url = match admin_url.rsplit_once('/') {
        Some((server, _)) => format!("{server}/{name}"),
        None => panic!("MAPBENCH_TEST_POSTGRES has no database part: {admin_url}"),
    };
    let tmp = tempfile::tempdir().unwrap();
    let image = build_image(&binary, tmp.path());
    let port = free_port();
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let project = Project {
        name: format!("mapbenchpgtest{}", std::process::id()),
        files: vec![repo.join("docker-compose.postgres.yml").display().to_string()],
        env: vec![
            ("MAPBENCH_IMAGE".into(), image.clone()),
            ("MAPBENCH_ADDR".into(), format!("127.0.0.1:{port}")),
            ("DATABASE_URL".into(), url),
        ],
        image,
    };
    run_project(&project, &format!("http://127.0.0.1:{port}")).await;
    drop(project);
    for _ in 0..20 {
        let dropped = sqlx::query(sqlx::AssertSqlSafe(format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)")))
            .execute(&admin)
            .await;
        if dropped.is_ok() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
}
