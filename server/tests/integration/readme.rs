//! The README's API examples, run as written against a real `mapbench serve`
//! with the default suites: the curl block in bash and the Python block with
//! requests, with `MAPBENCH_SERVER` and `MAPBENCH_TOKEN` set as the README says, and the
//! `mapbench` binary on the PATH. Each must exit 0 and leave a scored,
//! ranked submission behind.
//!
//! Needs curl, and python3 with requests for the Python block; without them
//! that block is skipped with a message.

#![allow(clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_mapbench");
const README: &str = include_str!("../../../README.md");

/// The fenced block right after the line `<!-- example: NAME ... -->`.
fn example(name: &str) -> String {
    let marker = format!("<!-- example: {name} ");
    let at = README.find(&marker).unwrap_or_else(|| panic!("the README has no example '{name}'"));
    let rest = &README[at..];
    let open = rest.find("```").unwrap();
    let body = &rest[open..];
    let start = body.find('\n').unwrap() + 1;
    let end = body[start..].find("\n```").unwrap();
    body[start..start + end + 1].to_owned()
}

/// The server process, killed when dropped.
struct Server(Child);

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn has(program: &str, args: &[&str]) -> bool {
    Command::new(program).args(args).stdout(Stdio::null()).stderr(Stdio::null()).status().is_ok_and(|s| s.success())
}

/// Runs `program` on `script` in `dir` with the README's environment; returns stdout.
fn run_example(program: &str, flags: &[&str], script: &str, dir: &Path, base: &str, token: &str) -> String {
    let bin_dir = Path::new(BIN).parent().unwrap();
    let path = std::env::join_paths(
        std::iter::once(bin_dir.to_owned()).chain(std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default())),
    )
    .unwrap();
    let out = Command::new(program)
        .args(flags)
        .arg(script)
        .current_dir(dir)
        .env("MAPBENCH_SERVER", base)
        .env("MAPBENCH_TOKEN", token)
        .env("PATH", path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "the README's {program} example failed ({}):\n--- script\n{script}\n--- stdout\n{stdout}\n--- stderr\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

async fn submission(c: &reqwest::Client, base: &str, token: &str, id: i64) -> Value {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let s: Value = c
            .get(format!("{base}/api/v1/submissions/{id}"))
            .bearer_auth(token)
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if s["status"] == "done" || s["status"] == "failed" {
            return s;
        }
        assert!(Instant::now() < deadline, "submission {id} was not scored in time: {s}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// The submissions of the leaderboard rows named `method`.
fn rows_of(board: &Value, method: &str) -> Vec<i64> {
    board["rows"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["method"] == method)
        .filter_map(|r| r["submission_id"].as_i64())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_readme_examples_work_as_written() {
    if !has("curl", &["--version"]) {
        eprintln!("skipping: no curl");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let (data, truth) = (tmp.path().join("data"), tmp.path().join("truth"));
    let dirs: Vec<String> = ["--data-dir", &data.display().to_string(), "--truth-dir", &truth.display().to_string()]
        .map(String::from)
        .to_vec();
    let token_of = |name: &str| {
        let out = Command::new(BIN)
            .args(["token", "create", "--name", name])
            .args(&dirs)
            .env("RUST_LOG", "warn")
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap().split_whitespace().find(|w| w.starts_with("mb_")).unwrap().to_owned()
    };
    let token = token_of("readme");
    // The Python block is another researcher's: the same files again from
    // one account would be refused as a duplicate (409).
    let python_token = token_of("readme-python");

    let mut child = Command::new(BIN)
        .args(["serve", "--addr", "127.0.0.1:0"])
        .args(&dirs)
        .env("RUST_LOG", "warn")
        .envs(crate::common::process::SMALL_DEFAULTS)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(&mut std::io::BufReader::new(child.stdout.take().unwrap()), &mut line).unwrap();
    let _server = Server(child);
    let base = line.trim().strip_prefix("listening on ").unwrap().to_owned();
    let c = reqwest::Client::new();

    // curl, in bash, as the README writes it.
    let work: PathBuf = tmp.path().join("curl");
    std::fs::create_dir_all(&work).unwrap();
    let printed = run_example("bash", &["-euo", "pipefail", "-c"], &example("curl"), &work, &base, &token);
    assert!(printed.contains("\"suite\":\"manhattan-2d\""), "the leaderboard was printed: {printed}");
    // Its id is in the status the block printed (before the leaderboards).
    let id: i64 = printed
        .split("\"id\":")
        .nth(1)
        .and_then(|rest| rest.split(|ch: char| !ch.is_ascii_digit()).next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no submission id in what the block printed:\n{printed}"));
    let s = submission(&c, &base, &token, id).await;
    assert_eq!(s["status"], "done", "{s}");
    assert_eq!(s["ranked"], true, "{s}");
    assert_eq!(s["public"], true, "the block published it: {s}");
    let board: Value =
        c.get(format!("{base}/api/v1/suites/manhattan-2d/leaderboard")).send().await.unwrap().json().await.unwrap();
    assert_eq!(rows_of(&board, "My optimizer"), [id], "the published submission is on the board: {board}");
    // The block's optimizer is the reference Gauss-Newton: its chi2 is the
    // server's Gauss-Newton baseline's on every dataset, and it is solved
    // wherever that baseline is. The suites come from a random seed, and on a
    // few seeds in a thousand Gauss-Newton from the initial estimate ends in
    // a worse minimum than Levenberg-Marquardt from the truth (the optimum).
    let gn = board["rows"].as_array().unwrap().iter().find(|r| r["method"] == "Gauss-Newton, sparse Cholesky").unwrap();
    for r in s["results"].as_array().unwrap() {
        let d = r["dataset"].as_str().unwrap();
        let (ours, theirs) = (r["chi2"].as_f64().unwrap(), gn["values"][d]["value"].as_f64().unwrap());
        assert!((ours - theirs).abs() <= 1e-9 * theirs, "{d}: chi2 {ours}, the Gauss-Newton baseline's {theirs}");
        let optimum = r["chi2_optimum"].as_f64().unwrap();
        if ours <= (1.0 + 1e-9) * optimum {
            assert_eq!(r["solved"], true, "{d}: {r}");
        } else {
            eprintln!("{d}: Gauss-Newton from the initial estimate ends at chi2 {ours}, the optimum is {optimum}");
        }
    }

    // A code submission with curl: the README's minimal module, as build.rs built it.
    let work: PathBuf = tmp.path().join("code");
    std::fs::create_dir_all(&work).unwrap();
    let module = Path::new(env!("MAPBENCH_WASI_MODULES")).join("identity.wasm");
    std::fs::copy(&module, work.join("my-solver.wasm"))
        .unwrap_or_else(|e| panic!("{}: {e} (rustup target add wasm32-wasip1)", module.display()));
    let printed = run_example("bash", &["-euo", "pipefail", "-c"], &example("code"), &work, &base, &token);
    let code: Value = serde_json::from_str(printed.trim()).unwrap_or_else(|e| panic!("{e}: {printed}"));
    assert_eq!((code["status"].as_str(), code["timed_by"].as_str()), (Some("done"), Some("sandbox")), "{code}");
    assert_eq!(code["ranked"], true, "{code}");
    let runs = code["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 3, "{code}");
    assert!(runs.iter().all(|r| r["error"].is_null() && r["log"].as_str().unwrap().contains("identity")), "{code}");

    // Python with requests.
    if !has("python3", &["-c", "import requests"]) {
        eprintln!("skipping the Python example: python3 with requests (pip install requests; .ci/run does)");
        return;
    }
    let work = tmp.path().join("python");
    std::fs::create_dir_all(&work).unwrap();
    let printed = run_example("python3", &["-c"], &example("python"), &work, &base, &python_token);
    let rank =
        printed.lines().find_map(|l| l.strip_prefix("rank ")).unwrap_or_else(|| panic!("no rank printed:\n{printed}"));
    assert!(rank.trim().parse::<u64>().is_ok(), "{printed}");
    for d in ["manhattan-small", "manhattan-medium", "manhattan-large"] {
        assert!(printed.contains(&format!("{d} chi2 ")), "{printed}");
    }
    let board: Value =
        c.get(format!("{base}/api/v1/suites/manhattan-2d/leaderboard")).send().await.unwrap().json().await.unwrap();
    assert_eq!(rows_of(&board, "My optimizer (Python)").len(), 1, "{board}");
}
