//! `mapbench submit`, the real binary against a real server: it packs a folder,
//! refuses an incomplete one before uploading, reports the server's refusals,
//! measures the reference time, and waits for the scores.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use std::path::Path;
use std::time::Duration;

use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_mapbench");

struct Run {
    code: i32,
    stdout: String,
    stderr: String,
}

/// Runs the binary with `args`, without the environment's server and token (bounded: 120 s).
async fn run_bin(args: &[&str]) -> Run {
    let mut cmd = tokio::process::Command::new(BIN);
    cmd.args(args).env_remove("MAPBENCH_SERVER").env_remove("MAPBENCH_TOKEN").kill_on_drop(true);
    let out = tokio::time::timeout(Duration::from_secs(120), cmd.output())
        .await
        .unwrap_or_else(|_| panic!("mapbench {args:?} did not end within 120 s"))
        .unwrap();
    Run {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8(out.stdout).unwrap(),
        stderr: String::from_utf8(out.stderr).unwrap(),
    }
}

/// Runs `mapbench submit` with the server's URL, the given token and args.
async fn submit(s: &common::TestServer, token: &str, args: &[&str], dir: &Path) -> Run {
    let dir = dir.to_str().unwrap();
    let head = ["submit", "--server", &s.base, "--token", token, "--timeout", "60"];
    run_bin(&[&head[..], args, &[dir]].concat()).await
}

/// A folder with the good posteriors of the given datasets.
fn folder(s: &common::TestServer, slugs: &[&str]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for slug in slugs {
        std::fs::write(dir.path().join(format!("{slug}.g2o")), s.file(slug).solved()).unwrap();
    }
    dir
}

async fn count(s: &common::TestServer, sql: &'static str) -> i64 {
    sqlx::query_scalar(sql).fetch_one(&s.pool).await.unwrap()
}

async fn id_of(s: &common::TestServer, method: &str) -> i64 {
    sqlx::query_scalar("SELECT id FROM submissions WHERE method = ?").bind(method).fetch_one(&s.pool).await.unwrap()
}

async fn get(s: &common::TestServer, path: &str) -> Value {
    reqwest::get(s.url(path)).await.unwrap().json().await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_folder_is_packed_uploaded_and_scored() {
    let s = common::start().await;
    let dir = folder(&s, &["tiny-a", "tiny-b"]);
    let d = dir.path();
    std::fs::write(d.join("tiny-a.steps.csv"), "step,seconds\n0,0.01\n1,0.02\n").unwrap();
    std::fs::write(d.join("tiny-a.trace.csv"), "seconds,file\n0.01,0.g2o\n").unwrap();
    std::fs::create_dir(d.join("tiny-a.trace")).unwrap();
    std::fs::write(d.join("tiny-a.trace/0.g2o"), s.file("tiny-a").initial()).unwrap();
    std::fs::write(d.join("notes.txt"), "not for the server").unwrap();
    let timings = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(timings.path(), r#"{"tiny-a": 0.25, "tiny-b": 0.5}"#).unwrap();
    let timings_path = timings.path().to_str().unwrap();
    let bibtex = d.join("cite.bib");
    std::fs::write(&bibtex, "@misc{gn, title = {GN by submit}}\n").unwrap();
    let bibtex = bibtex.to_str().unwrap();
    let args = [
        "--suite",
        "tiny-2d",
        "--method",
        "GN by submit",
        "--parameters",
        "defaults",
        "--timings",
        timings_path,
        "--bibtex",
        bibtex,
        "--publish",
    ];
    let r = submit(&s, &s.token, &args, d).await;
    assert_eq!(r.code, 0, "stdout: {}\nstderr: {}", r.stdout, r.stderr);
    assert!(r.stderr.contains("ignoring notes.txt"), "{}", r.stderr);
    assert!(r.stdout.contains("reference seconds: "), "{}", r.stdout);
    // The table: a header and one row per dataset, with numbers in it.
    let header = r.stdout.lines().find(|l| l.starts_with("dataset")).unwrap_or_else(|| panic!("{}", r.stdout));
    for col in ["chi2", "chi2_truth", "chi2_ratio", "chi2_optimum", "mse_xy", "mse_theta", "solved", "seconds"] {
        assert!(header.split_whitespace().any(|c| c == col), "{header}");
    }
    for slug in ["tiny-a", "tiny-b"] {
        let row =
            r.stdout.lines().find(|l| l.starts_with(&format!("{slug} "))).unwrap_or_else(|| panic!("{}", r.stdout));
        let cells: Vec<&str> = row.split_whitespace().collect();
        assert_eq!(cells.len(), 9, "{row}");
        assert!(cells[1].parse::<f64>().unwrap() > 0.0, "chi2 in {row}");
        assert_eq!(cells[7], "yes", "the Gauss-Newton posterior is solved: {row}");
    }
    // What the server stored.
    let id = id_of(&s, "GN by submit").await;
    let v = get(&s, &format!("/api/v1/submissions/{id}")).await;
    assert_eq!(v["status"], "done", "{v}");
    assert!(v["hardware"]["cpu"].as_str().is_some_and(|c| !c.is_empty()), "{v}");
    assert!(v["hardware"]["cores"].as_u64().unwrap() >= 1);
    assert_eq!(v["hardware"]["os"], std::env::consts::OS);
    assert!(v["reference_seconds"].as_f64().unwrap() > 0.0, "{v}");
    assert_eq!(v["parameters"], "defaults");
    assert_eq!(v["public"], true, "--publish: public once scored");
    assert_eq!(v["bibtex"], "@misc{gn, title = {GN by submit}}");
    assert!(!r.stdout.contains("private:"), "{}", r.stdout);
    let seconds: Vec<f64> = v["results"].as_array().unwrap().iter().map(|r| r["seconds"].as_f64().unwrap()).collect();
    assert_eq!(seconds, [0.25, 0.5]);
    let files: i64 = sqlx::query_scalar("SELECT count(*) FROM submission_files WHERE submission_id = ?")
        .bind(id)
        .fetch_one(&s.pool)
        .await
        .unwrap();
    assert_eq!(files, 3, "steps, trace list and the trace's one estimate");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_missing_posterior_is_named_before_anything_is_uploaded() {
    let s = common::start().await;
    let before = count(&s, "SELECT count(*) FROM submissions").await;
    let dir = folder(&s, &["tiny-a"]);
    let r = submit(&s, &s.token, &["--suite", "tiny-2d", "--method", "half"], dir.path()).await;
    assert_eq!(r.code, 2, "stdout: {}\nstderr: {}", r.stdout, r.stderr);
    assert!(r.stderr.contains("tiny-b.g2o") && !r.stderr.contains("tiny-a.g2o"), "{}", r.stderr);
    assert!(!r.stdout.contains("reference seconds"), "no reference run before the check: {}", r.stdout);
    assert_eq!(count(&s, "SELECT count(*) FROM submissions").await, before);
    // An unknown suite is the server's 404, with its message.
    let r = submit(&s, &s.token, &["--suite", "nope", "--method", "m"], dir.path()).await;
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("there is no suite 'nope'"), "{}", r.stderr);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bad_token_is_refused_with_the_servers_message() {
    let s = common::start().await;
    let before = count(&s, "SELECT count(*) FROM submissions").await;
    let dir = folder(&s, &["tiny-a", "tiny-b"]);
    let r = submit(&s, "mb_not-a-token", &["--suite", "tiny-2d", "--method", "m", "--no-reference"], dir.path()).await;
    assert_eq!(r.code, 2, "stdout: {}\nstderr: {}", r.stdout, r.stderr);
    assert!(r.stderr.contains("the API token is not valid"), "{}", r.stderr);
    assert_eq!(count(&s, "SELECT count(*) FROM submissions").await, before);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reference_per_dataset_times_the_reference_on_every_dataset() {
    let s = common::start().await;
    let dir = folder(&s, &["tiny-a", "tiny-b"]);
    let args = ["--suite", "tiny-2d", "--method", "per dataset", "--reference-per-dataset", "--json"];
    let r = submit(&s, &s.token, &args, dir.path()).await;
    assert_eq!(r.code, 0, "stdout: {}\nstderr: {}", r.stdout, r.stderr);
    let v: Value = serde_json::from_str(&r.stdout).unwrap_or_else(|e| panic!("{e}: {}", r.stdout));
    let timings = v["reference_timings"].as_object().unwrap_or_else(|| panic!("{v}"));
    let slugs: Vec<&str> = timings.keys().map(String::as_str).collect();
    assert_eq!(slugs, ["tiny-a", "tiny-b"]);
    assert!(timings.values().all(|t| t.as_f64().is_some_and(|t| t > 0.0)), "{v}");
    assert_eq!(v["reference_seconds"], timings["tiny-a"], "the first dataset's is the one reference");
    let r = submit(
        &s,
        &s.token,
        &["--suite", "tiny-2d", "--method", "m", "--no-reference", "--reference-per-dataset"],
        dir.path(),
    )
    .await;
    assert_eq!(r.code, 2, "the two flags conflict: {}", r.stderr);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn json_prints_the_submission() {
    let s = common::start().await;
    let dir = folder(&s, &["solo-a"]);
    let r = submit(&s, &s.token, &["--suite", "solo", "--method", "solo json", "--no-reference", "--json"], dir.path())
        .await;
    assert_eq!(r.code, 0, "stdout: {}\nstderr: {}", r.stdout, r.stderr);
    let v: Value = serde_json::from_str(&r.stdout).unwrap_or_else(|e| panic!("{e}: {}", r.stdout));
    assert_eq!(v["status"], "done");
    assert_eq!(v["method"], "solo json");
    assert!(v["reference_seconds"].is_null(), "--no-reference sends none: {v}");
    // Without --publish the results are private: the client saw them with its token, nobody else does.
    assert_eq!((v["public"].as_bool(), v["published"].as_bool()), (Some(false), Some(false)), "{v}");
    let id = v["id"].as_i64().unwrap();
    assert_eq!(get(&s, &format!("/api/v1/submissions/{id}")).await["error"], format!("there is no submission {id}"));
    let results = v["results"].as_array().unwrap();
    assert_eq!(results.len(), 1);
    assert_eq!(results[0]["dataset"], "solo-a");
    assert!(results[0]["chi2"].as_f64().unwrap() > 0.0);
    // --no-wait: the id and the status URL, at once.
    let r = submit(
        &s,
        &s.token,
        &["--suite", "solo", "--method", "no wait", "--no-reference", "--json", "--no-wait", "--force"],
        dir.path(),
    )
    .await;
    assert_eq!(r.code, 0, "{}", r.stderr);
    let v: Value = serde_json::from_str(&r.stdout).unwrap();
    let id = v["id"].as_i64().unwrap();
    assert_eq!(id, id_of(&s, "no wait").await);
    assert_eq!(v["status_url"], s.url(&format!("/api/v1/submissions/{id}")));
    s.stop().await;
}

/// Runs `mapbench fetch` against the server.
async fn fetch(s: &common::TestServer, args: &[&str]) -> Run {
    run_bin(&[&["fetch"][..], args, &["--server", &s.base]].concat()).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fetch_writes_every_problem_of_a_suite_and_its_manifest() {
    let s = common::start().await;
    // The API's zip: a manifest and each problem as the single download serves it.
    let r = reqwest::get(s.url("/api/v1/suites/tiny-2d/problems")).await.unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-type"], "application/zip");
    let bytes = r.bytes().await.unwrap().to_vec();
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes)).unwrap();
    let names: Vec<String> = (0..zip.len()).map(|i| zip.by_index(i).unwrap().name().unwrap().into_owned()).collect();
    assert_eq!(names, ["manifest.json", "tiny-a.g2o", "tiny-b.g2o"]);
    let manifest: Value = serde_json::from_reader(zip.by_name("manifest.json").unwrap()).unwrap();
    assert_eq!(manifest["suite"], "tiny-2d");
    assert_eq!(manifest["datasets"][1]["posterior"], "tiny-b.g2o");
    let missing = reqwest::get(s.url("/api/v1/suites/nope/problems")).await.unwrap();
    assert_eq!(missing.status(), 404);

    // The command writes them, checked against the manifest.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("problems");
    let r = fetch(&s, &["tiny-2d", out.to_str().unwrap()]).await;
    assert_eq!(r.code, 0, "stdout: {}\nstderr: {}", r.stdout, r.stderr);
    assert!(r.stderr.contains("fetched 2 problem(s) of suite 'tiny-2d'"), "{}", r.stderr);
    for slug in ["tiny-a", "tiny-b"] {
        let served =
            reqwest::get(s.url(&format!("/api/v1/datasets/{slug}/problem"))).await.unwrap().bytes().await.unwrap();
        assert_eq!(std::fs::read(out.join(format!("{slug}.g2o"))).unwrap(), served.to_vec(), "{slug}");
    }
    let written: Value = serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(written, manifest);
    // Nothing is overwritten unless asked.
    let again = fetch(&s, &["tiny-2d", out.to_str().unwrap()]).await;
    assert_eq!(again.code, 2, "{}", again.stderr);
    assert!(again.stderr.contains("already there (--force overwrites)"), "{}", again.stderr);
    assert_eq!(fetch(&s, &["tiny-2d", out.to_str().unwrap(), "--force"]).await.code, 0);
    // In GTSAM's convention (a 2D suite: the same problems, said so in the manifest).
    let gtsam = dir.path().join("gtsam");
    let r = fetch(&s, &["tiny-2d", gtsam.to_str().unwrap(), "--convention", "gtsam"]).await;
    assert_eq!(r.code, 0, "{}", r.stderr);
    let written: Value = serde_json::from_str(&std::fs::read_to_string(gtsam.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(written["convention"], "gtsam");
    assert_eq!(fetch(&s, &["tiny-2d", gtsam.to_str().unwrap(), "--convention", "ceres"]).await.code, 2);
    let unknown = fetch(&s, &["nope", out.to_str().unwrap()]).await;
    assert_eq!(unknown.code, 2);
    assert!(unknown.stderr.contains("there is no suite 'nope'"), "{}", unknown.stderr);
    s.stop().await;
}

/// Runs `mapbench submit` without a folder.
async fn submit_module(s: &common::TestServer, args: &[&str]) -> Run {
    let head = ["submit", "--server", &s.base, "--token", &s.token, "--timeout", "60"];
    run_bin(&[&head[..], args].concat()).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn code_sends_a_module_that_the_server_runs_and_times() {
    let s = common::start().await;
    mapbench::app::suites::set_accepts(&s.db, "tiny-2d", mapbench::model::Accepts::Both, false).await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let module = dir.path().join("solver.wasm");
    std::fs::write(&module, common::wasi_module("identity")).unwrap();
    let m = module.to_str().unwrap();
    let r = submit_module(&s, &["--suite", "tiny-2d", "--method", "cli module", "--code", m, "--json"]).await;
    assert_eq!(r.code, 0, "stdout: {}\nstderr: {}", r.stdout, r.stderr);
    let v: Value = serde_json::from_str(&r.stdout).unwrap_or_else(|e| panic!("{e}: {}", r.stdout));
    assert_eq!(
        (v["kind"].as_str(), v["timed_by"].as_str(), v["status"].as_str()),
        (Some("code"), Some("sandbox"), Some("done")),
        "{v}"
    );
    assert!(v["reference_seconds"].is_null(), "the server times a module: {v}");
    assert_eq!(v["runs"].as_array().unwrap().len(), 2, "{v}");
    // A module or a folder, not both; and a module that is not there.
    let both =
        submit_module(&s, &["--suite", "tiny-2d", "--method", "m", "--code", m, dir.path().to_str().unwrap()]).await;
    assert_eq!(both.code, 2, "{}", both.stderr);
    let missing = submit_module(&s, &["--suite", "tiny-2d", "--method", "m", "--code", "nope.wasm"]).await;
    assert_eq!(missing.code, 2);
    assert!(missing.stderr.contains("--code nope.wasm: not a file"), "{}", missing.stderr);
    let neither = submit_module(&s, &["--suite", "tiny-2d", "--method", "m"]).await;
    assert_eq!(neither.code, 2, "a folder or --code is required: {}", neither.stderr);
    s.stop().await;
}
