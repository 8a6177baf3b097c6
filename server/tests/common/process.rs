//! The real binary as its users run it: commands to their end, `serve` and
//! `worker` as child processes on one data dir (and one database), and the
//! REST calls a researcher makes against them.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

pub const BIN: &str = env!("CARGO_BIN_EXE_mapbench");

/// A child process that is killed when dropped (a failing test leaves nothing running).
pub struct Process(pub Child);

impl Drop for Process {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Process {
    /// Asks the process to stop (SIGTERM, as a host's service manager does).
    pub fn terminate(&self) {
        let _ = Command::new("kill").args(["-TERM", &self.0.id().to_string()]).status();
    }
}

/// A data dir and a truth dir in a temporary folder, and the database when
/// it is not the SQLite file in the data dir.
pub struct Dirs {
    _tmp: tempfile::TempDir,
    pub root: PathBuf,
    pub data: PathBuf,
    pub truth: PathBuf,
    pub database_url: Option<String>,
}

pub fn dirs() -> Dirs {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().to_owned();
    Dirs { data: root.join("data"), truth: root.join("truth"), root, database_url: None, _tmp: tmp }
}

/// The flags that point a command at these dirs (and database).
pub fn dir_args(d: &Dirs) -> Vec<String> {
    let mut args =
        vec!["--data-dir".into(), d.data.display().to_string(), "--truth-dir".into(), d.truth.display().to_string()];
    if let Some(url) = &d.database_url {
        args.extend(["--database-url".into(), url.clone()]);
    }
    args
}

/// The default suites in these tests, small so that a first start is
/// prepared in seconds (BENCHMARKS.md times the real sizes): the robustness
/// suite with 2 problems per noise level (20 in all) instead of the host's
/// 100, the online suite's problems of 50 to 250 poses instead of 1,000 to
/// 5,000. A test may set them again.
pub const SMALL_DEFAULTS: [(&str, &str); 2] =
    [("MAPBENCH_ROBUSTNESS_PER_LEVEL", "2"), ("MAPBENCH_ONLINE_LARGEST_POSES", "250")];

/// Runs a command to its end; returns stdout, failing the test (with stderr) if it failed.
pub fn run(args: &[String]) -> String {
    let out = Command::new(BIN).args(args).env("RUST_LOG", "warn").envs(SMALL_DEFAULTS).output().unwrap();
    assert!(out.status.success(), "mapbench {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// Starts `mapbench serve` on port 0, its log in ROOT/serve.log; returns the process and its base URL.
pub fn serve(d: &Dirs, extra: &[&str], env: &[(&str, &str)]) -> (Process, String) {
    let log = std::fs::OpenOptions::new().create(true).append(true).open(d.root.join("serve.log")).unwrap();
    let mut cmd = Command::new(BIN);
    cmd.arg("serve").args(["--addr", "127.0.0.1:0", "--poll-seconds", "0.1"]).args(dir_args(d)).args(extra);
    cmd.stdout(Stdio::piped()).stderr(log);
    cmd.envs(SMALL_DEFAULTS);
    for (k, v) in env {
        cmd.env(k, v);
    }
    let mut child = cmd.spawn().unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(&mut std::io::BufReader::new(stdout), &mut line).unwrap();
    let base = line.trim().strip_prefix("listening on ").unwrap_or_else(|| panic!("no address in '{line}'")).to_owned();
    (Process(child), base)
}

/// Starts `mapbench worker`, its log (info level) in `log`.
pub fn worker(d: &Dirs, extra: &[&str], log: &std::path::Path) -> Process {
    let log = std::fs::File::create(log).unwrap();
    let child = Command::new(BIN)
        .arg("worker")
        .args(["--poll-seconds", "0.1"])
        .args(dir_args(d))
        .args(extra)
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .unwrap();
    Process(child)
}

pub fn import(d: &Dirs, suite: &str, f: &super::Files) -> String {
    let mut args: Vec<String> = ["dataset", "import", "--suite", suite, "--slug", &f.slug].map(String::from).to_vec();
    args.extend(["--problem".into(), f.problem_path.display().to_string()]);
    args.extend(["--truth".into(), f.truth_path.display().to_string()]);
    args.extend(dir_args(d));
    run(&args)
}

/// Lifts a suite's submission quota (these tests submit many times).
pub fn unlimited(d: &Dirs, suite: &str) {
    let mut args: Vec<String> = ["suite", "quota", suite, "--count", "0"].map(String::from).to_vec();
    args.extend(dir_args(d));
    run(&args);
}

pub fn token(d: &Dirs) -> String {
    let mut args = vec!["token".to_owned(), "create".into(), "--name".into(), "tests".into()];
    args.extend(dir_args(d));
    run(&args).trim().to_owned()
}

/// Uploads each dataset's good posterior as method `method`; returns the submission's id.
pub async fn submit_as(
    c: &reqwest::Client,
    base: &str,
    token: &str,
    suite: &str,
    method: &str,
    files: &[&super::Files],
) -> i64 {
    let entries: Vec<(String, Vec<u8>)> =
        files.iter().map(|f| (format!("{}.g2o", f.slug), f.solved().into_bytes())).collect();
    let form = reqwest::multipart::Form::new()
        .text("meta", json!({"suite": suite, "method": method, "publish": true, "same_parameters": true, "allow_duplicate": true})
                .to_string())
        .part("archive", reqwest::multipart::Part::bytes(super::zip_of(&entries)).file_name("r.zip"));
    let r = c.post(format!("{base}/api/v1/submissions")).bearer_auth(token).multipart(form).send().await.unwrap();
    assert_eq!(r.status(), 202);
    r.json::<Value>().await.unwrap()["id"].as_i64().unwrap()
}

pub async fn submit(c: &reqwest::Client, base: &str, token: &str, suite: &str, files: &[&super::Files]) -> i64 {
    submit_as(c, base, token, suite, "GN", files).await
}

pub async fn status(c: &reqwest::Client, base: &str, id: i64) -> Value {
    c.get(format!("{base}/api/v1/submissions/{id}")).send().await.unwrap().json().await.unwrap()
}

pub async fn wait_done(c: &reqwest::Client, base: &str, id: i64, limit: Duration) -> Value {
    let start = Instant::now();
    loop {
        let v = status(c, base, id).await;
        if v["status"] == "done" || v["status"] == "failed" {
            return v;
        }
        assert!(start.elapsed() < limit, "submission {id} not scored in {limit:?}: {v}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

pub fn wait_exit(p: &mut Process, limit: Duration) -> std::process::ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(s) = p.0.try_wait().unwrap() {
            return s;
        }
        assert!(start.elapsed() < limit, "the process did not exit within {limit:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}
