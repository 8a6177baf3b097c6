//! Scoring throughput of the robustness suite (1000 problems of 300 poses,
//! the evaluator's default `RobustnessConfig`) with one, two and three
//! `mapbench worker` processes on one database: SQLite in the data dir, and
//! PostgreSQL when MAPBENCH_TEST_POSTGRES names a server (a role that may
//! create databases, as for `tests/integration/postgres.rs`).
//!
//! Two phases per run, each timed from the workers' start (or the uploads'
//! commit) until the queue is empty:
//! - preparation: 1000 jobs, each the dataset's optimum and four baselines;
//! - scoring: SUBMISSIONS uploads of 1000 posteriors each (one job per upload).
//!
//! `cargo bench -p mapbench --bench workers` (release). Options from the
//! environment: MAPBENCH_BENCH_WORKERS (default "1,2,3"),
//! MAPBENCH_BENCH_SUBMISSIONS (default 6), MAPBENCH_BENCH_PER_LEVEL (default 100).

#![allow(clippy::unwrap_used, clippy::panic, clippy::print_stdout)]

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use mapbench::config::Paths;
use mapbench::db::{self, Location, NewSubmission, Pool};
use mapbench_evaluator::formats::write_estimate;
use mapbench_evaluator::generate::robustness::RobustnessConfig;
use sqlx::Connection;

const BIN: &str = env!("CARGO_BIN_EXE_mapbench");

struct Workers(Vec<Child>);

impl Drop for Workers {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// Waits until no job is queued or running; returns the seconds since `start`.
async fn drained(pool: &Pool, start: Instant) -> f64 {
    loop {
        let c = db::queue::counts(pool).await.unwrap();
        if c.queued == 0 && c.running == 0 {
            assert_eq!(c.failed, 0, "no job may fail: {c:?}");
            return start.elapsed().as_secs_f64();
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

struct Run {
    prepare_s: f64,
    score_s: f64,
    datasets: usize,
    posteriors: usize,
}

async fn run(location: Location, paths: Paths, workers: usize, per_level: usize, submissions: usize) -> Run {
    let config = RobustnessConfig { per_level, seed: 8, ..RobustnessConfig::default() };
    let suite = mapbench::app::suites::robustness("robustness-bench", "rb", "Robustness bench", "", &config).unwrap();
    let truths: Vec<Vec<u8>> = suite.datasets.iter().map(|d| write_estimate(&d.generated.truth).into_bytes()).collect();
    let datasets = truths.len();
    paths.create().unwrap();
    let paths = paths.with_database(location.clone());
    let pool = db::open(&location).await.unwrap();
    mapbench::app::suites::store(&pool, &paths, vec![suite]).await.unwrap();

    let mut args = vec!["worker".to_owned(), "--poll-seconds".into(), "0.05".into()];
    args.extend(["--data-dir".into(), paths.data_dir.display().to_string()]);
    args.extend(["--truth-dir".into(), paths.truth_dir.display().to_string()]);
    if let Location::Postgres(url) = &location {
        args.extend(["--database-url".into(), url.clone()]);
    }
    let start = Instant::now();
    let _workers = Workers(
        (0..workers)
            .map(|_| Command::new(BIN).args(&args).env("RUST_LOG", "warn").stdout(Stdio::null()).spawn().unwrap())
            .collect(),
    );
    let prepare_s = drained(&pool, start).await;

    let mut tx = db::write_tx(&pool).await.unwrap();
    let account = db::insert_account(&mut tx, "bench", None, true).await.unwrap().unwrap();
    tx.commit().await.unwrap();
    let mut conn = pool.acquire().await.unwrap();
    let suite = db::suite_by_slug(&mut conn, "robustness-bench").await.unwrap().unwrap();
    let ids: Vec<i64> = db::datasets_of_suite(&mut conn, suite.id).await.unwrap().iter().map(|d| d.id).collect();
    drop(conn);
    let start = Instant::now();
    for k in 0..submissions {
        let s = NewSubmission {
            kind: mapbench::model::Kind::Files,
            suite_id: suite.id,
            token_id: None,
            account_id: account.id,
            method: format!("bench {k}"),
            bibtex: None,
            anonymous: false,
            publish: true,
            same_parameters: true,
            quota: None,
            challenge_deadline: None,
            description: String::new(),
            paper_url: None,
            code_url: None,
            hardware: None,
            parameters: None,
            reference_seconds: None,
            reference_timings: None,
            // The same posteriors each time: a benchmark's duplicates on purpose.
            content_sha256: String::new(),
            allow_duplicate: true,
            notices: None,
            meta: "{}".into(),
            posteriors: ids.iter().zip(&truths).map(|(&id, t)| (id, t.clone(), Some(1.0))).collect(),
            files: Vec::new(),
        };
        let mut tx = db::write_tx(&pool).await.unwrap();
        db::insert_submission(&mut tx, &s).await.unwrap();
        tx.commit().await.unwrap();
    }
    let score_s = drained(&pool, start).await;
    pool.close().await;
    Run { prepare_s, score_s, datasets, posteriors: datasets * submissions }
}

/// A fresh database on the PostgreSQL server that `admin` names; returns its URL.
async fn postgres_database(admin: &str, name: &str) -> String {
    let mut conn = sqlx::PgConnection::connect(admin).await.unwrap();
    for sql in [format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)"), format!("CREATE DATABASE {name}")] {
        sqlx::raw_sql(sqlx::AssertSqlSafe(sql)).execute(&mut conn).await.unwrap();
    }
    let slash = admin.rfind('/').unwrap();
    format!("{}/{name}", &admin[..slash])
}

#[tokio::main]
async fn main() {
    if std::env::args().any(|a| a == "--list" || a == "--test") {
        // `cargo test --all-targets` lists and runs benches as tests: nothing to do here.
        return;
    }
    let counts: Vec<usize> = std::env::var("MAPBENCH_BENCH_WORKERS")
        .unwrap_or_else(|_| "1,2,3".into())
        .split(',')
        .map(|s| s.trim().parse().unwrap())
        .collect();
    let submissions = env_or("MAPBENCH_BENCH_SUBMISSIONS", 6usize);
    let per_level = env_or("MAPBENCH_BENCH_PER_LEVEL", 100usize);
    let postgres = std::env::var("MAPBENCH_TEST_POSTGRES").ok();
    println!("robustness suite: 10 levels x {per_level} problems of 300 poses; {submissions} uploads scored");
    println!(
        "{:<10} {:>7} {:>11} {:>10} {:>8} {:>11} {:>12} {:>8}",
        "database", "workers", "prepare s", "datasets/s", "speedup", "scoring s", "posteriors/s", "speedup"
    );
    let mut backends = vec!["sqlite"];
    if postgres.is_some() {
        backends.push("postgres");
    }
    for backend in backends {
        let mut first: Option<(f64, f64)> = None;
        for &w in &counts {
            let tmp = tempfile::tempdir().unwrap();
            let paths = Paths::new(tmp.path().join("data"), tmp.path().join("truth"));
            let location = match (backend, &postgres) {
                ("postgres", Some(admin)) => {
                    Location::Postgres(postgres_database(admin, &format!("mapbench_bench_{w}")).await)
                }
                _ => Location::Sqlite(paths.data_dir.join("mapbench.db")),
            };
            let r = run(location, paths, w, per_level, submissions).await;
            let (prepare_rate, score_rate) = (r.datasets as f64 / r.prepare_s, r.posteriors as f64 / r.score_s);
            let (p1, s1) = *first.get_or_insert((prepare_rate, score_rate));
            println!(
                "{backend:<10} {w:>7} {:>11.2} {prepare_rate:>10.1} {:>8.2} {:>11.2} {score_rate:>12.1} {:>8.2}",
                r.prepare_s,
                prepare_rate / p1,
                r.score_s,
                score_rate / s1,
            );
        }
    }
}
