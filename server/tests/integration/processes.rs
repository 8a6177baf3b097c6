//! The real binary as its users run it: `serve` on a fresh data dir (the
//! default suites), `dataset import` and `token create` beside a running
//! server, a second `worker` process, and a server that crashes mid-job and
//! restarts: no job lost, none scored twice; and 20 kill -9s mid-batch.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::process::{
    BIN, Dirs, Process, dir_args, dirs, import, run, serve, submit, token, unlimited, wait_done, wait_exit,
};
use serde_json::{Value, json};

async fn pool(d: &Dirs) -> sqlx::SqlitePool {
    let db = mapbench::db::open(&mapbench::db::Location::Sqlite(d.data.join("mapbench.db"))).await.unwrap();
    db.as_sqlite().unwrap().clone()
}

async fn job_of(pool: &sqlx::SqlitePool, submission: i64) -> (String, i64) {
    sqlx::query_as("SELECT state, attempts FROM jobs WHERE submission_id = ?")
        .bind(submission)
        .fetch_one(pool)
        .await
        .unwrap()
}

async fn evaluations(pool: &sqlx::SqlitePool, submission: i64) -> i64 {
    sqlx::query_scalar("SELECT count(*) FROM evaluations WHERE submission_id = ?")
        .bind(submission)
        .fetch_one(pool)
        .await
        .unwrap()
}

/// What the crash tests start from: a suite of generated datasets (slug,
/// poses, seed) without a quota, the import commands' outputs, a token, an
/// HTTP client and the database.
struct Fixture {
    files: Vec<common::Files>,
    imported: Vec<String>,
    token: String,
    client: reqwest::Client,
    db: sqlx::SqlitePool,
}

async fn fixture(d: &Dirs, suite: &str, datasets: &[(&str, usize, u64)]) -> Fixture {
    let src = d.root.join("src");
    std::fs::create_dir_all(&src).unwrap();
    let files: Vec<common::Files> =
        datasets.iter().map(|&(slug, poses, seed)| common::generate(&src, slug, poses, seed)).collect();
    let imported = files.iter().map(|f| import(d, suite, f)).collect();
    unlimited(d, suite);
    Fixture { files, imported, token: token(d), client: reqwest::Client::new(), db: pool(d).await }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_crash_mid_job_loses_nothing_and_scores_nothing_twice() {
    let d = dirs();
    let Fixture { files, imported, token, client: c, db } =
        fixture(&d, "crash", &[("crash-a", 60, 11), ("crash-b", 70, 12)]).await;
    let (a, b) = (&files[0], &files[1]);
    assert!(imported[0].contains("imported crash-a into suite crash"));
    assert!(token.starts_with("mb_"));

    // 1: the worker dies right after claiming the job.
    let lease = ["--lease-seconds", "1"];
    let (mut p, base) = serve(&d, &lease, &[("MAPBENCH_CRASH_AT", "claimed")]);
    let id = submit(&c, &base, &token, "crash", &[a, b]).await;
    assert!(!wait_exit(&mut p, Duration::from_secs(30)).success());
    assert_eq!(job_of(&db, id).await, ("running".into(), 1));
    assert_eq!(evaluations(&db, id).await, 0);

    // 2: it dies after scoring, before the commit; the expired lease made the job claimable again.
    let (mut p, _) = serve(&d, &lease, &[("MAPBENCH_CRASH_AT", "scored")]);
    assert!(!wait_exit(&mut p, Duration::from_secs(30)).success());
    assert_eq!(job_of(&db, id).await, ("running".into(), 2));
    assert_eq!(evaluations(&db, id).await, 0, "nothing of an uncommitted job is stored");

    // 3: a healthy restart finishes it, once.
    let (_p, base) = serve(&d, &lease, &[]);
    let v = wait_done(&c, &base, id, Duration::from_secs(30)).await;
    assert_eq!(v["status"], "done", "{v}");
    assert_eq!(v["results"].as_array().unwrap().len(), 2);
    assert_eq!(job_of(&db, id).await, ("done".into(), 3));
    assert_eq!(evaluations(&db, id).await, 2);
    let open: i64 = sqlx::query_scalar("SELECT count(*) FROM jobs WHERE state != 'done'").fetch_one(&db).await.unwrap();
    assert_eq!(open, 0, "the queue ends empty");
}

/// A job claimed again after its worker stopped runs alone: the worker's
/// other lane claims nothing beside it (`jobs::Worker::run`), so a job that
/// stops its worker every time does not use up the attempts of the job
/// queued behind it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_claimed_again_after_a_crash_runs_alone() {
    let d = dirs();
    let Fixture { files, token, client: c, db, .. } = fixture(&d, "alone", &[("alone-a", 60, 21)]).await;
    let a = &files[0];
    // Two submissions, queued by a server that runs no worker.
    let (mut p, base) = serve(&d, &["--workers", "0"], &[]);
    let first = submit(&c, &base, &token, "alone", &[a]).await;
    let second = submit(&c, &base, &token, "alone", &[a]).await;
    kill_9(&mut p);
    // Every job stops its worker after scoring, before its commit. One
    // worker, named (the default): the rule is its lanes' (a second worker
    // would claim the second job).
    let lease = ["--lease-seconds", "1", "--workers", "1"];
    for round in 1..=3 {
        let (mut p, _) = serve(&d, &lease, &[("MAPBENCH_CRASH_AT", "scored")]);
        assert!(!wait_exit(&mut p, Duration::from_secs(30)).success());
        assert_eq!(job_of(&db, first).await, ("running".into(), round), "the first job is claimed first each time");
        // Until the leases expire.
        tokio::time::sleep(Duration::from_millis(1500)).await;
    }
    // The second may have been claimed beside the first's first run (a fresh
    // job), never beside a rerun.
    let (_, attempts) = job_of(&db, second).await;
    assert!(attempts <= 1, "the second job was claimed {attempts} times beside a job that stopped its worker");
    let (_p, base) = serve(&d, &lease, &[]);
    for id in [first, second] {
        let v = wait_done(&c, &base, id, Duration::from_secs(30)).await;
        assert_eq!(v["status"], "done", "{v}");
    }
    assert_eq!(evaluations(&db, first).await + evaluations(&db, second).await, 2);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_log_names_each_request_by_its_id() {
    let d = dirs();
    // Per-request lines are at debug level (an access log would cost the pages their speed).
    let (mut server, base) = serve(&d, &["--no-default-suites"], &[("RUST_LOG", "info,tower_http=debug")]);
    let c = reqwest::Client::new();
    let mine = c.get(format!("{base}/api/v1/suites")).header("x-request-id", "log-test-41").send().await.unwrap();
    assert_eq!(mine.headers()["x-request-id"], "log-test-41");
    let theirs = c.get(format!("{base}/nowhere")).send().await.unwrap();
    assert_eq!(theirs.status(), reqwest::StatusCode::NOT_FOUND);
    let made = theirs.headers()["x-request-id"].to_str().unwrap().to_owned();
    kill_9(&mut server);
    let log = std::fs::read_to_string(d.root.join("serve.log")).unwrap();
    for (id, path) in [("log-test-41", "/api/v1/suites"), (made.as_str(), "/nowhere")] {
        let line = log
            .lines()
            .find(|l| l.contains(&format!("id={id}")) && l.contains("finished processing request"))
            .unwrap_or_else(|| panic!("no log line names request {id}:\n{log}"));
        assert!(line.contains(&format!("path={path}")), "{line}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_worker_processes_and_an_import_beside_a_running_server() {
    let d = dirs();
    let src = d.root.join("src");
    std::fs::create_dir_all(&src).unwrap();
    let a = common::generate(&src, "pair-a", 60, 21);
    let b = common::generate(&src, "pair-b", 60, 22);
    import(&d, "pair", &a);
    import(&d, "pair", &b);
    unlimited(&d, "pair");
    let token = token(&d);
    let (_server, base) = serve(&d, &["--no-default-suites"], &[]);
    let mut worker_args = vec!["worker".to_owned(), "--poll-seconds".into(), "0.05".into()];
    worker_args.extend(dir_args(&d));
    let log = std::fs::File::create(d.root.join("worker.log")).unwrap();
    let _worker = Process(Command::new(BIN).args(&worker_args).stdout(Stdio::null()).stderr(log).spawn().unwrap());

    let c = reqwest::Client::new();
    let mut ids = Vec::new();
    for _ in 0..8 {
        ids.push(submit(&c, &base, &token, "pair", &[&a, &b]).await);
    }
    // An import into a new suite while both run.
    let late = common::generate(&src, "late-a", 50, 23);
    assert!(import(&d, "late", &late).contains("imported late-a"));
    let ds: Value = c.get(format!("{base}/api/v1/datasets/late-a")).send().await.unwrap().json().await.unwrap();
    assert_eq!(ds["ready"], true, "{ds}");
    assert!(ds["chi2_optimum"].is_number());
    let board: Value =
        c.get(format!("{base}/api/v1/suites/late/leaderboard")).send().await.unwrap().json().await.unwrap();
    assert_eq!(board["rows"].as_array().unwrap().iter().filter(|r| r["baseline"] == true).count(), 4);

    for &id in &ids {
        assert_eq!(wait_done(&c, &base, id, Duration::from_secs(60)).await["status"], "done");
    }
    let db = pool(&d).await;
    for &id in &ids {
        assert_eq!(evaluations(&db, id).await, 2, "submission {id}");
        assert_eq!(job_of(&db, id).await, ("done".into(), 1), "submission {id}: claimed once");
    }
}

#[test]
fn serve_refuses_a_truth_dir_inside_the_static_dir() {
    let d = dirs();
    let served = d.root.join("static");
    let out = Command::new(BIN)
        .args(["serve", "--addr", "127.0.0.1:0", "--no-default-suites", "--static-dir"])
        .arg(&served)
        .arg("--data-dir")
        .arg(&d.data)
        .arg("--truth-dir")
        .arg(served.join("truth"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("overlap: the hidden files would be served"), "{err}");
}

fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(files_under(&p));
        } else {
            out.push(p);
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn first_start_creates_the_default_suites_with_their_baselines() {
    let d = dirs();
    let (_server, base) = serve(&d, &[], &[]);
    let c = reqwest::Client::new();
    let start = Instant::now();
    let suites = loop {
        let v: Value = c.get(format!("{base}/api/v1/suites")).send().await.unwrap().json().await.unwrap();
        let all_ready = v["suites"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|s| s["datasets"].as_array().unwrap().clone())
            .all(|d| d["ready"] == true);
        // And the suites generated in the background are whole.
        let all_ready = all_ready
            && v["suites"]
                .as_array()
                .unwrap()
                .iter()
                .all(|s| s.get("progress").is_none_or(|p| p["ready"] == p["planned"]));
        if all_ready && !v["suites"].as_array().unwrap().is_empty() {
            break v;
        }
        assert!(start.elapsed() < Duration::from_secs(240), "default suites not ready: {v}");
        tokio::time::sleep(Duration::from_millis(250)).await;
    };
    let suites = suites["suites"].as_array().unwrap();
    let by =
        |slug: &str| suites.iter().find(|s| s["slug"] == slug).unwrap_or_else(|| panic!("no suite {slug}")).clone();
    let manhattan = by("manhattan-2d");
    let ds = manhattan["datasets"].as_array().unwrap();
    assert_eq!(ds.len(), 3);
    let poses: std::collections::BTreeSet<i64> = ds.iter().map(|d| d["poses"].as_i64().unwrap()).collect();
    assert_eq!(poses.len(), 3, "three sizes");
    let degrees: Vec<f64> = ds.iter().map(|d| d["avg_degree"].as_f64().unwrap()).collect();
    assert!(degrees.windows(2).all(|w| w[0] < w[1]), "three average degrees: {degrees:?}");
    assert!(by("sphere-3d")["datasets"].as_array().unwrap().iter().all(|d| d["dim"] == 3));
    assert!(by("landmarks-2d")["datasets"].as_array().unwrap().iter().all(|d| d["landmarks"].as_i64().unwrap() > 0));
    let robust = by("robustness-2d");
    assert_eq!(robust["kind"], "robustness");
    let levels: std::collections::BTreeSet<String> =
        robust["datasets"].as_array().unwrap().iter().map(|d| d["noise_level"].to_string()).collect();
    assert_eq!(levels.len(), 10, "ten noise levels: {levels:?}");
    // Generated in the background (2 per level in these tests, 100 by default), all there and prepared.
    assert_eq!(robust["progress"], json!({"planned": 20, "generated": 20, "ready": 20}), "{robust}");
    assert_eq!(robust["accepts"], "both", "an archive or a module");
    // The false-loop-closure suite: every ratio and kind, one training problem, the inlier sets hidden.
    let outliers = by("outliers-2d");
    let od = outliers["datasets"].as_array().unwrap();
    assert_eq!(od.len(), 27, "{outliers}");
    assert_eq!(od.iter().filter(|d| d["training"] == true).count(), 1);
    for (slug, ratio, kind) in [
        ("outliers-r0-p0", 0.0, "random"),
        ("outliers-r10-random-p0", 0.1, "random"),
        ("outliers-r50-local-p1", 0.5, "local"),
        ("outliers-r100-group-p0", 1.0, "group"),
    ] {
        let d = od.iter().find(|d| d["slug"] == slug).unwrap_or_else(|| panic!("{slug} in {outliers}"));
        assert_eq!((d["outlier_ratio"].as_f64(), d["outlier_kind"].as_str()), (Some(ratio), Some(kind)), "{d}");
    }
    assert!(by("manhattan-2d")["datasets"][0]["outlier_ratio"].is_null());
    // Its board draws the fraction solved against the ratio, one plot per kind, ranked by area.
    let page = c.get(format!("{base}/suites/outliers-2d")).send().await.unwrap().text().await.unwrap();
    for kind in ["random", "local", "group"] {
        let at = page.find(&format!(r#"id="outliers-{kind}""#)).unwrap_or_else(|| panic!("{kind} curves"));
        let table = &page[at..];
        let table = &table[..table.find("</table>").unwrap()];
        assert!(table.contains("Graduated non-convexity") && table.contains("ratio 0.5"), "{kind}: {table}");
        assert!(table.contains("ratio 0<span"), "the datasets without false closures count for {kind}");
    }
    let plain = c.get(format!("{base}/suites/manhattan-2d")).send().await.unwrap().text().await.unwrap();
    assert!(!plain.contains(r#"id="outlier-curves""#));
    // The online suite: five Manhattan worlds (1,000 to 5,000 poses by default; 50 to 250 in
    // these tests), modules only, ranked by the amortised step time over incremental-batch's.
    let online = by("online-2d");
    assert_eq!((&online["online"], &online["accepts"]), (&json!(true), &json!("code")), "{online}");
    let sizes: Vec<i64> = online["datasets"].as_array().unwrap().iter().map(|d| d["poses"].as_i64().unwrap()).collect();
    assert_eq!(sizes, [50, 100, 150, 200, 250]);
    let board: Value =
        c.get(format!("{base}/api/v1/suites/online-2d/leaderboard")).send().await.unwrap().json().await.unwrap();
    assert_eq!(board["metric"], "step_mean_normalised");

    let mut slugs = Vec::new();
    let challenge = by("challenge-2d");
    assert_eq!((&challenge["kind"], &challenge["challenge"]["instances"]), (&json!("challenge"), &json!(3)));
    assert_eq!(challenge["datasets"], json!([]), "instances are drawn for each participant when asked");
    for s in suites.iter().filter(|s| s["kind"] != "challenge") {
        let slug = s["slug"].as_str().unwrap();
        let board: Value =
            c.get(format!("{base}/api/v1/suites/{slug}/leaderboard")).send().await.unwrap().json().await.unwrap();
        let rows = board["rows"].as_array().unwrap();
        let baselines: Vec<&str> =
            rows.iter().filter(|r| r["baseline"] == true).map(|r| r["method"].as_str().unwrap()).collect();
        // The four native baselines; where the suite takes code, the WASI
        // reference too; where its datasets have false closures, the four robust
        // ones; on the online suite the online references (naive on its small problems).
        let robust = if slug == "outliers-2d" { 4 } else { 0 };
        let online = if s["online"] == true { mapbench::code::OnlineReference::ALL.len() } else { 0 };
        let sandboxed = usize::from(s["accepts"] != "files") + online;
        assert_eq!(baselines.len(), 4 + sandboxed + robust, "{slug}: {baselines:?}");
        let timed_in_sandbox = rows.iter().filter(|r| r["baseline"] == true && r["timed_by"] == "sandbox").count();
        assert_eq!(timed_in_sandbox, sandboxed, "{slug}");
        assert!(rows.iter().any(|r| r["ground_truth"] == true), "{slug}: the truth row");
        for d in s["datasets"].as_array().unwrap() {
            assert!(d["chi2_optimum"].as_f64().unwrap() <= d["chi2_initial"].as_f64().unwrap());
            slugs.push(d["slug"].as_str().unwrap().to_owned());
        }
    }
    // The truth and optima live under the truth dir only.
    for slug in &slugs {
        assert!(d.truth.join(format!("{slug}.truth.g2o")).is_file(), "{slug}");
        assert!(d.truth.join(format!("{slug}.optimum.g2o")).is_file(), "{slug}");
        if slug.starts_with("outliers-") {
            assert!(d.truth.join(format!("{slug}.inliers.txt")).is_file(), "{slug}");
            assert!(d.truth.join(format!("{slug}.clean-optimum.g2o")).is_file(), "{slug}");
        }
    }
    for f in files_under(&d.data) {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        assert!(!name.contains("truth") && !name.contains("optimum"), "{}", f.display());
    }
    // A restart does not create them again.
    drop(_server);
    let (_again, base) = serve(&d, &[], &[]);
    let v: Value = c.get(format!("{base}/api/v1/suites")).send().await.unwrap().json().await.unwrap();
    assert_eq!(v["suites"].as_array().unwrap().len(), suites.len());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_public_dataset_imports_and_its_served_problem_scores_as_the_original() {
    let Some(ds) = common::datasets_dir() else { return };
    let d = dirs();
    let problem = ds.join("2d/ring.g2o");
    let truth = ds.join("2d/ring_groundtruth.g2o");
    let mut args: Vec<String> =
        ["dataset", "import", "--suite", "classic", "--slug", "ring"].map(String::from).to_vec();
    args.extend(["--problem".into(), problem.display().to_string(), "--truth".into(), truth.display().to_string()]);
    args.extend(dir_args(&d));
    assert!(run(&args).contains("imported ring into suite classic: 434 poses, 0 landmarks, 459 edges"));
    let (_server, base) = serve(&d, &["--no-default-suites"], &[]);
    let c = reqwest::Client::new();
    let meta: Value = c.get(format!("{base}/api/v1/datasets/ring")).send().await.unwrap().json().await.unwrap();
    // The public numbers equal `mapbench info` and `score` on the original files.
    let info: Value =
        serde_json::from_str(&run(&["info".into(), "--json".into(), problem.display().to_string()])).unwrap();
    assert_eq!(meta["edges"], info["edges"]);
    assert_eq!(meta["avg_degree"], info["avg_degree"]);
    let rel = |a: &Value, b: &Value| (a.as_f64().unwrap() - b.as_f64().unwrap()).abs() / b.as_f64().unwrap().abs();
    assert!(rel(&meta["chi2_initial"], &info["chi2_initial"]) < 1e-12, "{meta} {info}");
    let score: Value = serde_json::from_str(&run(&[
        "score".into(),
        "--json".into(),
        "--problem".into(),
        problem.display().to_string(),
        "--estimate".into(),
        truth.display().to_string(),
    ]))
    .unwrap();
    assert!(rel(&meta["chi2_truth"], &score["chi2"]) < 1e-12, "{meta} {score}");
    assert!(meta["chi2_optimum"].as_f64().unwrap() < meta["chi2_truth"].as_f64().unwrap());
}

/// Kills a process with SIGKILL (no shutdown handler runs) and waits for it.
fn kill_9(p: &mut Process) {
    let _ = p.0.kill();
    let _ = p.0.wait();
}

/// Uploads `zip` to `suite` `count` times, one after the other, until the
/// server stops answering; returns the ids it accepted (answered 202).
async fn upload_until_killed(c: reqwest::Client, base: String, token: String, zip: Vec<u8>, count: usize) -> Vec<i64> {
    let mut ids = Vec::new();
    for _ in 0..count {
        let form = reqwest::multipart::Form::new()
            .text(
                "meta",
                json!({"suite": "kill", "method": "GN", "publish": true, "same_parameters": true, "allow_duplicate": true})
                    .to_string(),
            )
            .part("archive", reqwest::multipart::Part::bytes(zip.clone()).file_name("r.zip"));
        let Ok(r) = c.post(format!("{base}/api/v1/submissions")).bearer_auth(&token).multipart(form).send().await
        else {
            break;
        };
        if r.status() != 202 {
            break;
        }
        let Ok(v) = r.json::<Value>().await else { break };
        ids.push(v["id"].as_i64().unwrap());
    }
    ids
}

/// 20 times: start the server, upload a batch, and kill -9 it while it
/// uploads and scores. At the end every accepted submission is scored exactly
/// once and SQLite says the file is sound.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twenty_kills_mid_batch_lose_nothing_and_score_nothing_twice() {
    const ROUNDS: u64 = 20;
    const BATCH: usize = 4;
    let d = dirs();
    let src = d.root.join("src");
    std::fs::create_dir_all(&src).unwrap();
    let a = common::generate(&src, "kill-a", 600, 51);
    let b = common::generate(&src, "kill-b", 600, 52);
    import(&d, "kill", &a);
    import(&d, "kill", &b);
    unlimited(&d, "kill");
    let token = token(&d);
    // Each posterior comes with a convergence trace: scoring every snapshot
    // (chi2 and two alignments each) keeps the worker busier than the upload's
    // checks, so a batch backs up and the kills find jobs running.
    let mut files: Vec<(String, Vec<u8>)> =
        vec![("kill-a.g2o".into(), a.solved().into_bytes()), ("kill-b.g2o".into(), b.solved().into_bytes())];
    let mut trace = String::from("seconds,file\n");
    for k in 0..12 {
        trace.push_str(&format!("{k}.0,{k}.g2o\n"));
        files.push((format!("kill-a.trace/{k}.g2o"), if k % 2 == 0 { a.initial() } else { a.solved() }.into_bytes()));
    }
    files.push(("kill-a.trace.csv".into(), trace.into_bytes()));
    let zip = common::zip_of(&files);
    let c = reqwest::Client::new();
    let db = pool(&d).await;
    let mut accepted = Vec::new();
    let mut killed_mid_job = 0;
    // Short leases, so that a restarted server reclaims the dead one's job at once.
    let args = ["--lease-seconds", "1", "--rate-limit", "0"];
    for round in 0..ROUNDS {
        let (mut p, base) = serve(&d, &args, &[]);
        let uploads = tokio::spawn(upload_until_killed(c.clone(), base, token.clone(), zip.clone(), BATCH));
        // Kill it while it scores: as soon as its worker holds a job, plus a
        // different few milliseconds each round (early rounds kill mid-upload).
        let pid = p.0.id();
        let owned = format!("worker-{pid}-%");
        let running = || async {
            sqlx::query_scalar::<_, i64>("SELECT count(*) FROM jobs WHERE state = 'running' AND lease_owner LIKE ?")
                .bind(&owned)
                .fetch_one(&db)
                .await
                .unwrap()
        };
        if round >= 3 {
            let start = Instant::now();
            while running().await == 0 && start.elapsed() < Duration::from_secs(3) {
                tokio::time::sleep(Duration::from_millis(1)).await;
            }
            tokio::time::sleep(Duration::from_millis(round % 5)).await;
        } else {
            tokio::time::sleep(Duration::from_millis(20 + 40 * round)).await;
        }
        kill_9(&mut p);
        accepted.extend(uploads.await.unwrap());
        // A job this server was running is still marked running under its lease (which will expire).
        let running = running().await;
        killed_mid_job += u64::from(running > 0);
    }
    let (_p, base) = serve(&d, &args, &[]);
    let all: Vec<i64> =
        sqlx::query_scalar("SELECT id FROM submissions WHERE baseline IS NULL").fetch_all(&db).await.unwrap();
    // An upload committed just before its 202 was lost is stored too: scored like the others.
    assert!(accepted.iter().all(|id| all.contains(id)), "every accepted upload is stored");
    for &id in &all {
        let v = wait_done(&c, &base, id, Duration::from_secs(120)).await;
        assert_eq!(v["status"], "done", "submission {id}: {v}");
        assert_eq!(evaluations(&db, id).await, 2, "submission {id} is scored exactly once per dataset");
        assert_eq!(job_of(&db, id).await.0, "done");
    }
    let integrity: String = sqlx::query_scalar("PRAGMA integrity_check").fetch_one(&db).await.unwrap();
    assert_eq!(integrity, "ok");
    println!(
        "{ROUNDS} kills, {killed_mid_job} of them mid-job; {} accepted and {} stored submissions, each scored once",
        accepted.len(),
        all.len()
    );
    assert!(accepted.len() as u64 >= ROUNDS / 2, "the rounds accepted uploads: {}", accepted.len());
    assert!(killed_mid_job >= ROUNDS / 2, "the kills hit running jobs: {killed_mid_job} of {ROUNDS}");
}
