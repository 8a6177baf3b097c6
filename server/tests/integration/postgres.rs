//! Scale-out on a real PostgreSQL server: every command on one
//! `--database-url postgres://...`, the whole loop (imports, a server with no
//! workers of its own, three `mapbench worker` processes claiming side by
//! side, uploads, scores, the leaderboard), and every job scored exactly once.
//!
//! The server is named by MAPBENCH_TEST_POSTGRES: a URL whose role may create
//! databases (`.ci/run` starts Debian's PostgreSQL and sets it). Each test
//! makes its own database and drops it. Without the variable the tests say so
//! and pass.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use std::collections::BTreeMap;
use std::time::Duration;

use common::process::{Dirs, dirs, import, serve, submit_as, token, unlimited, wait_done, wait_exit, worker};
use serde_json::Value;
use sqlx::{Connection, PgConnection, PgPool};

/// A database of its own on the test server, dropped at the end.
struct TestDatabase {
    admin: String,
    name: String,
    url: String,
}

impl TestDatabase {
    async fn create(test: &str) -> Option<TestDatabase> {
        let Ok(admin) = std::env::var("MAPBENCH_TEST_POSTGRES") else {
            eprintln!(
                "skipping {test}: set MAPBENCH_TEST_POSTGRES=postgres://USER:PASSWORD@127.0.0.1:5432/postgres \
                 (a role that may create databases; .ci/run sets it)"
            );
            return None;
        };
        let name =
            format!("mapbench_test_{}_{}", std::process::id(), test.replace(|c: char| !c.is_ascii_alphanumeric(), "_"));
        let mut conn = PgConnection::connect(&admin).await.unwrap_or_else(|e| panic!("MAPBENCH_TEST_POSTGRES: {e}"));
        sqlx::raw_sql(sqlx::AssertSqlSafe(format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)")))
            .execute(&mut conn)
            .await
            .unwrap();
        sqlx::raw_sql(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}"))).execute(&mut conn).await.unwrap();
        let slash = admin.rfind('/').filter(|&i| i > admin.find("://").unwrap_or(0) + 2).unwrap();
        let url = format!("{}/{name}", &admin[..slash]);
        Some(TestDatabase { admin, name, url })
    }

    /// Drops the database. The server's autovacuum may be working in it just
    /// after a test's writes, and a role without superuser rights cannot end
    /// that: the drop is tried again for a while, then left (with a warning:
    /// the next run of the same test drops it first).
    async fn drop(self) {
        let mut conn = PgConnection::connect(&self.admin).await.unwrap();
        let sql = format!("DROP DATABASE IF EXISTS {} WITH (FORCE)", self.name);
        for _ in 0..40 {
            match sqlx::raw_sql(sqlx::AssertSqlSafe(sql.clone())).execute(&mut conn).await {
                Ok(_) => return,
                // 42501: a backend of another role (autovacuum); 55006: still in use.
                Err(sqlx::Error::Database(d)) if matches!(d.code().as_deref(), Some("42501" | "55006")) => {
                    tokio::time::sleep(Duration::from_millis(250)).await;
                }
                Err(e) => panic!("dropping {}: {e}", self.name),
            }
        }
        eprintln!("warning: database {} is still in use; left for the next run to drop", self.name);
    }
}

fn on_postgres(db: &TestDatabase) -> Dirs {
    let mut d = dirs();
    d.database_url = Some(db.url.clone());
    d
}

/// The ids of the submissions that the log says its worker scored.
fn scored_in(log: &str) -> Vec<i64> {
    log.lines()
        .filter(|l| l.contains("submission scored"))
        .filter_map(|l| l.split("submission=").nth(1)?.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_worker_processes_on_one_postgres_database_score_every_job_exactly_once() {
    let Some(db) = TestDatabase::create("three_workers").await else { return };
    let d = on_postgres(&db);
    let sources = d.root.join("sources");
    std::fs::create_dir_all(&sources).unwrap();
    let files: Vec<common::Files> =
        (0..3).map(|i| common::generate(&sources, &format!("pg-{i}"), 60 + 20 * i, 40 + i as u64)).collect();
    // The imports prepare their datasets themselves (there is no worker yet).
    for f in &files {
        let out = import(&d, "pg-2d", f);
        assert!(out.contains("imported"), "{out}");
    }
    unlimited(&d, "pg-2d");
    let token = token(&d);
    let (mut server, base) = serve(&d, &["--workers", "0", "--no-default-suites", "--rate-limit", "0"], &[]);
    let c = reqwest::Client::new();

    // The uploads queue up while no worker runs, so that the three start together on a full queue.
    let refs: Vec<&common::Files> = files.iter().collect();
    let mut ids = Vec::new();
    for i in 0..30 {
        ids.push(submit_as(&c, &base, &token, "pg-2d", &format!("method {i:02}"), &refs).await);
    }
    let logs: Vec<_> = (0..3).map(|i| d.root.join(format!("worker-{i}.log"))).collect();
    let mut workers: Vec<_> = logs.iter().map(|log| worker(&d, &[], log)).collect();
    for &id in &ids {
        let v = wait_done(&c, &base, id, Duration::from_secs(180)).await;
        assert_eq!(v["status"], "done", "{v}");
        assert_eq!(v["results"].as_array().map(Vec::len), Some(3), "{v}");
    }

    // Exactly once: each job claimed once and done, each submission scored by one worker, one row per score.
    let pool = PgPool::connect(&db.url).await.unwrap();
    let jobs: Vec<(String, String, i64)> =
        sqlx::query_as("SELECT kind, state, attempts FROM jobs ORDER BY id").fetch_all(&pool).await.unwrap();
    assert_eq!(jobs.len(), 3 + ids.len(), "a preparation per dataset, a scoring per upload: {jobs:?}");
    for (kind, state, attempts) in &jobs {
        assert_eq!((state.as_str(), *attempts), ("done", 1), "{kind}: {jobs:?}");
    }
    let evaluations: Vec<(i64, i64)> = sqlx::query_as(
        "SELECT submission_id, count(*) FROM evaluations WHERE submission_id = ANY($1) GROUP BY submission_id",
    )
    .bind(&ids)
    .fetch_all(&pool)
    .await
    .unwrap();
    assert_eq!(evaluations.len(), ids.len());
    assert!(evaluations.iter().all(|&(_, n)| n == 3), "{evaluations:?}");
    let mut by_worker = Vec::new();
    let mut scored: BTreeMap<i64, usize> = BTreeMap::new();
    for log in &logs {
        let text = std::fs::read_to_string(log).unwrap();
        assert!(!text.contains("lease lost"), "{text}");
        let mine = scored_in(&text);
        for &id in &mine {
            *scored.entry(id).or_default() += 1;
        }
        by_worker.push(mine.len());
    }
    assert_eq!(scored.keys().copied().collect::<Vec<_>>(), ids, "every upload scored: {by_worker:?}");
    assert!(scored.values().all(|&n| n == 1), "one worker per submission: {scored:?}");
    assert!(by_worker.iter().filter(|&&n| n > 0).count() >= 2, "the workers shared the queue: {by_worker:?}");

    // The server reads what the workers wrote: the ranking, and its page.
    let board: Value =
        c.get(format!("{base}/api/v1/suites/pg-2d/leaderboard")).send().await.unwrap().json().await.unwrap();
    let rows = board["rows"].as_array().unwrap();
    for i in 0..30 {
        let method = format!("method {i:02}");
        assert!(rows.iter().any(|r| r["method"] == method.as_str() && r["rank"].is_number()), "{method}: {board}");
    }
    let page = c.get(format!("{base}/suites/pg-2d")).send().await.unwrap();
    assert_eq!(page.status(), 200);
    assert!(page.text().await.unwrap().contains("method 29"));
    let metrics = c.get(format!("{base}/metrics")).send().await.unwrap().text().await.unwrap();
    assert!(metrics.contains("mapbench_queue_depth 0"), "{metrics}");

    for p in workers.iter().chain([&server]) {
        p.terminate();
    }
    for p in workers.iter_mut().chain([&mut server]) {
        assert!(wait_exit(p, Duration::from_secs(20)).success());
    }
    pool.close().await;
    db.drop().await;
}

/// A participant's instances, downloaded and solved with Gauss-Newton, as a zip.
async fn solved_instances(c: &reqwest::Client, base: &str, token: &str, set: &Value) -> Vec<u8> {
    let mut entries = Vec::new();
    for d in set["datasets"].as_array().unwrap() {
        let slug = d["slug"].as_str().unwrap();
        let url = format!("{base}{}", d["problem_url"].as_str().unwrap());
        let text = c.get(url).bearer_auth(token).send().await.unwrap().bytes().await.unwrap();
        let problem = mapbench_evaluator::read_problem(slug, &text, None).unwrap();
        let options = mapbench_evaluator::solve::Options::new(mapbench_evaluator::solve::Method::GaussNewton);
        let posterior =
            mapbench_evaluator::formats::write_estimate(&mapbench_evaluator::solve::solve(&problem, &options).estimate);
        entries.push((format!("{slug}.g2o"), posterior.into_bytes()));
    }
    common::zip_of(&entries)
}

async fn upload(c: &reqwest::Client, base: &str, token: &str, method: &str, zip: Vec<u8>) -> reqwest::Response {
    let meta = serde_json::json!({"suite": "pg-duel", "method": method, "publish": true, "same_parameters": true});
    let form = reqwest::multipart::Form::new()
        .text("meta", meta.to_string())
        .part("archive", reqwest::multipart::Part::bytes(zip).file_name("r.zip"));
    c.post(format!("{base}/api/v1/submissions")).bearer_auth(token).multipart(form).send().await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_challenge_on_postgres_gives_each_participant_their_own_instances_and_one_upload() {
    let Some(db) = TestDatabase::create("challenge").await else { return };
    let d = on_postgres(&db);
    let mut args: Vec<String> =
        ["suite", "challenge", "pg-duel", "--name", "Duel", "--instances", "2", "--poses", "50"]
            .map(String::from)
            .to_vec();
    args.extend(common::process::dir_args(&d));
    assert!(common::process::run(&args).contains("created challenge pg-duel"));
    let (ann, ben) = (token(&d), {
        let mut a = vec!["token".to_owned(), "create".into(), "--name".into(), "ben".into()];
        a.extend(common::process::dir_args(&d));
        common::process::run(&a).trim().to_owned()
    });
    let (mut server, base) = serve(&d, &["--rate-limit", "0", "--no-default-suites"], &[]);
    let c = reqwest::Client::new();
    let instances = |token: &str| {
        let req = c.get(format!("{base}/api/v1/suites/pg-duel/instances")).bearer_auth(token.to_owned());
        async move { req.send().await.unwrap().json::<Value>().await.unwrap() }
    };
    // The first calls ask; the server's worker draws the sets.
    let mut ready = Vec::new();
    for token in [&ann, &ben] {
        let mut set = instances(token).await;
        for _ in 0..600 {
            if set["status"] == "ready" {
                break;
            }
            assert_eq!(set["status"], "drawing", "{set}");
            tokio::time::sleep(Duration::from_millis(50)).await;
            set = instances(token).await;
        }
        assert_eq!(set["status"], "ready", "{set}");
        ready.push(set);
    }
    let (a, b) = (ready[0].clone(), ready[1].clone());
    assert_eq!(instances(&ann).await["deadline_at"], a["deadline_at"], "the same set on a second call");
    let slugs = |v: &Value| v["datasets"].as_array().unwrap().iter().map(|d| d["slug"].clone()).collect::<Vec<_>>();
    assert!(slugs(&a).iter().all(|s| !slugs(&b).contains(s)));
    let other = c.get(format!("{base}/api/v1/datasets/{}", slugs(&a)[0].as_str().unwrap())).bearer_auth(&ben);
    assert_eq!(other.send().await.unwrap().status(), 404);
    // The server's own worker prepares the instances; then each uploads once.
    for (token, set, method) in [(&ann, &a, "ann"), (&ben, &b, "ben")] {
        let zip = solved_instances(&c, &base, token, set).await;
        let r = upload(&c, &base, token, method, zip.clone()).await;
        assert_eq!(r.status(), 202, "{method}");
        let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
        let v = wait_done(&c, &base, id, Duration::from_secs(120)).await;
        assert_eq!(v["status"], "done", "{v}");
        assert_eq!(upload(&c, &base, token, method, zip).await.status(), 403, "one upload per participant");
    }
    let board: Value =
        c.get(format!("{base}/api/v1/suites/pg-duel/leaderboard")).send().await.unwrap().json().await.unwrap();
    assert_eq!(board["datasets"], serde_json::json!(["mean over instances"]));
    for method in ["ann", "ben"] {
        assert!(
            board["rows"].as_array().unwrap().iter().any(|r| r["method"] == method && r["rank"].is_number()),
            "{board}"
        );
    }
    server.terminate();
    assert!(wait_exit(&mut server, Duration::from_secs(20)).success());
    db.drop().await;
}

/// The queries the scoring loop does not make, on PostgreSQL: sign-up and its
/// session, tokens made and revoked, an upload with per-step timings,
/// publishing and withdrawing, and an admin's hide, re-run and delete.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn accounts_tokens_publishing_and_moderation_run_on_postgres() {
    let Some(db) = TestDatabase::create("accounts").await else { return };
    let d = on_postgres(&db);
    let sources = d.root.join("sources");
    std::fs::create_dir_all(&sources).unwrap();
    let f = common::generate(&sources, "pg-solo", 50, 7);
    import(&d, "pg-solo", &f);
    unlimited(&d, "pg-solo");
    // The jobs table's rules on this backend (jobs.rs has them on SQLite).
    let pool = PgPool::connect(&db.url).await.unwrap();
    let location = mapbench::db::Location::Postgres(db.url.clone());
    let server_db = mapbench::db::open(&location).await.unwrap();
    let dataset: i64 = sqlx::query_scalar("SELECT min(id) FROM datasets").fetch_one(&pool).await.unwrap();
    crate::jobs::check_job_kinds!(&pool, &server_db, dataset);
    server_db.close().await;
    pool.close().await;
    let (mut server, base) = serve(&d, &["--rate-limit", "0", "--no-default-suites"], &[]);
    let c = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();

    // Sign-up with a password: an account, and a session that signs the browser in.
    let r = c.get(format!("{base}/signup")).send().await.unwrap();
    let browser = common::set_cookie(&r, "mapbench_browser").unwrap();
    let csrf = common::csrf_in(&r.text().await.unwrap());
    let fields = [
        ("csrf", csrf.as_str()),
        ("name", "ada"),
        ("password", "correct horse battery"),
        ("password_again", "correct horse battery"),
    ];
    let r = c.post(format!("{base}/signup")).header("cookie", &browser).form(&fields).send().await.unwrap();
    assert_eq!(r.status(), 303);
    let session = common::set_cookie(&r, "mapbench_session").expect("signed in");
    let account = c.get(format!("{base}/account")).header("cookie", &session).send().await.unwrap();
    assert!(account.text().await.unwrap().contains("ada"));

    // A token made through the API with the session's account, used, and revoked.
    let mut args: Vec<String> = ["admin", "grant", "ada"].map(String::from).to_vec();
    args.extend(common::process::dir_args(&d));
    common::process::run(&args);
    let admin = token(&d); // the account "tests" uploads; "ada" moderates
    let mut args = vec!["token".to_owned(), "create".into(), "--name".into(), "ada".into()];
    args.extend(common::process::dir_args(&d));
    let ada = common::process::run(&args).trim().to_owned();
    let made: Value = c
        .post(format!("{base}/api/v1/tokens"))
        .bearer_auth(&ada)
        .json(&serde_json::json!({"label": "laptop"}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let listed: Value =
        c.get(format!("{base}/api/v1/tokens")).bearer_auth(&ada).send().await.unwrap().json().await.unwrap();
    assert!(listed.to_string().contains("laptop"), "{listed}");
    assert!(made["token"].as_str().unwrap().starts_with("mb_"), "{made}");
    let id = listed["tokens"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["label"] == "laptop")
        .unwrap_or_else(|| panic!("{listed}"))["id"]
        .as_i64()
        .unwrap();
    let revoked = c.delete(format!("{base}/api/v1/tokens/{id}")).bearer_auth(&ada).send().await.unwrap();
    assert!(revoked.status().is_success(), "{}", revoked.status());

    // An upload with per-step timings, private until published.
    let steps = "step,seconds\n1,0.01\n2,0.02\n3,0.015\n";
    let zip = common::zip_of(&[
        ("pg-solo.g2o".into(), f.solved().into_bytes()),
        ("pg-solo.steps.csv".into(), steps.as_bytes().to_vec()),
    ]);
    let meta = serde_json::json!({"suite": "pg-solo", "method": "online", "same_parameters": true});
    let form = reqwest::multipart::Form::new()
        .text("meta", meta.to_string())
        .part("archive", reqwest::multipart::Part::bytes(zip).file_name("r.zip"));
    let r = c.post(format!("{base}/api/v1/submissions")).bearer_auth(&admin).multipart(form).send().await.unwrap();
    assert_eq!(r.status(), 202);
    let sid = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let status = |token: Option<String>| {
        let mut req = c.get(format!("{base}/api/v1/submissions/{sid}"));
        if let Some(t) = token {
            req = req.bearer_auth(t);
        }
        async move { req.send().await.unwrap() }
    };
    let mut v = Value::Null;
    for _ in 0..600 {
        v = status(Some(admin.clone())).await.json().await.unwrap();
        if v["status"] == "done" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(v["status"], "done", "{v}");
    assert_eq!(v["results"][0]["steps"]["steps"], 3, "{v}");
    assert_eq!(status(None).await.status(), 404, "private until published");
    let publish = c.post(format!("{base}/api/v1/submissions/{sid}/publish")).bearer_auth(&admin).send().await.unwrap();
    assert!(publish.status().is_success());
    assert_eq!(status(None).await.status(), 200);
    let withdraw =
        c.post(format!("{base}/api/v1/submissions/{sid}/withdraw")).bearer_auth(&admin).send().await.unwrap();
    assert!(withdraw.status().is_success());
    assert_eq!(status(None).await.status(), 404);

    // Moderation: hide with a reason, score again, delete.
    let hide = c
        .post(format!("{base}/api/v1/admin/submissions/{sid}/hide"))
        .bearer_auth(&ada)
        .json(&serde_json::json!({"reason": "checking"}))
        .send()
        .await
        .unwrap();
    assert!(hide.status().is_success(), "{}", hide.status());
    v = status(Some(admin.clone())).await.json().await.unwrap();
    assert_eq!(v["hidden_reason"], "checking", "{v}");
    let rerun = c.post(format!("{base}/api/v1/admin/submissions/{sid}/rerun")).bearer_auth(&ada).send().await.unwrap();
    assert!(rerun.status().is_success(), "{}", rerun.status());
    for _ in 0..600 {
        v = status(Some(admin.clone())).await.json().await.unwrap();
        if v["status"] == "done" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(v["status"], "done", "scored again: {v}");
    let delete = c.delete(format!("{base}/api/v1/admin/submissions/{sid}")).bearer_auth(&ada).send().await.unwrap();
    assert!(delete.status().is_success(), "{}", delete.status());
    assert_eq!(status(Some(admin.clone())).await.status(), 404);

    server.terminate();
    assert!(wait_exit(&mut server, Duration::from_secs(20)).success());
    db.drop().await;
}

/// Two processes creating the default suites at once on one database: one
/// creates them, the other finds them (the writers' advisory lock).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_first_starts_at_once_create_the_default_suites_once() {
    let Some(db) = TestDatabase::create("defaults").await else { return };
    let d = on_postgres(&db);
    let mut args = vec!["suite".to_owned(), "defaults".into()];
    args.extend(common::process::dir_args(&d));
    let run = |args: Vec<String>| {
        std::thread::spawn(move || {
            let out = std::process::Command::new(common::process::BIN)
                .args(&args)
                .envs(common::process::SMALL_DEFAULTS)
                .output()
                .unwrap();
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            String::from_utf8(out.stdout).unwrap()
        })
    };
    let (a, b) = (run(args.clone()), run(args));
    let mut said = [a.join().unwrap(), b.join().unwrap()];
    said.sort();
    assert!(said[0].starts_with("created the default suites"), "{said:?}");
    assert!(said[1].starts_with("the database has suites already"), "{said:?}");
    let pool = PgPool::connect(&db.url).await.unwrap();
    let suites: Vec<String> =
        sqlx::query_scalar("SELECT slug FROM suites ORDER BY slug").fetch_all(&pool).await.unwrap();
    let expected =
        ["challenge-2d", "landmarks-2d", "manhattan-2d", "online-2d", "outliers-2d", "robustness-2d", "sphere-3d"];
    assert_eq!(suites, expected);
    pool.close().await;
    db.drop().await;
}

/// On PostgreSQL a rerunnable write (a claim, a submission's scores) commits
/// without waiting for the server's log flush, for its own transaction only;
/// every other write waits for it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rerunnable_write_skips_the_log_flush_and_only_it() {
    let Some(db) = TestDatabase::create("rerunnable").await else { return };
    let pool = mapbench::db::open(&mapbench::db::Location::Postgres(db.url.clone())).await.unwrap();
    // What the server is set to (on by default): every write but a rerunnable one keeps it.
    let mapbench::db::Pool::Postgres(pg) = &pool else { unreachable!() };
    let server: String = sqlx::query_scalar("SHOW synchronous_commit").fetch_one(pg).await.unwrap();
    for _ in 0..2 {
        for (rerunnable, want) in [(true, "off"), (false, server.as_str())] {
            // One at a time: each takes the writers' lock.
            let mut tx = match rerunnable {
                true => pool.rerunnable_tx().await.unwrap(),
                false => pool.write_tx().await.unwrap(),
            };
            let mapbench::db::Backend::Postgres(c) = tx.backend() else { unreachable!() };
            let level: String = sqlx::query_scalar("SHOW synchronous_commit").fetch_one(c).await.unwrap();
            assert_eq!(level, want);
            tx.commit().await.unwrap();
        }
    }
    pool.close().await;
    db.drop().await;
}
