//! A new kind of job needs no change to the jobs table (migration 0010): it
//! takes any kind with exactly one subject, and a worker claims only the
//! kinds it knows, so a newer server's jobs wait for a worker of its version.
//! The same checks run on PostgreSQL (`postgres.rs`).

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use std::time::Duration;

/// The table's rules and the claim's, on either backend's pool (`$pool`: a
/// sqlx pool for the test's own SQL; `$db`: the server's `db::Pool` on the
/// same database; `$dataset`: an existing dataset's id).
macro_rules! check_job_kinds {
    ($pool:expr, $db:expr, $dataset:expr) => {{
        let insert = "INSERT INTO jobs (kind, dataset_id, run_after, created_at) VALUES ($1, $2, 0, 0) RETURNING id";
        let newer: i64 =
            sqlx::query_scalar(insert).bind("from_a_newer_server").bind($dataset).fetch_one($pool).await.unwrap();
        let two =
            "INSERT INTO jobs (kind, dataset_id, submission_id, run_after, created_at) VALUES ('x', $1, $2, 0, 0)";
        let refused = sqlx::query(two).bind($dataset).bind(1_i64).execute($pool).await;
        assert!(refused.is_err(), "a job of two subjects is refused");
        let none =
            sqlx::query("INSERT INTO jobs (kind, run_after, created_at) VALUES ('x', 0, 0)").execute($pool).await;
        assert!(none.is_err(), "a job of no subject is refused");
        let blank = sqlx::query(insert).bind("").bind($dataset).fetch_one($pool).await;
        assert!(blank.is_err(), "a job of no kind is refused");
        let mut tx = mapbench::db::write_tx($db).await.unwrap();
        let claimed = mapbench::db::queue::claim_job(&mut tx, "test", Duration::from_secs(60), newer).await.unwrap();
        tx.commit().await.unwrap();
        assert_eq!(claimed, None, "no worker of this version claims a kind it does not know");
        let state: String =
            sqlx::query_scalar("SELECT state FROM jobs WHERE id = $1").bind(newer).fetch_one($pool).await.unwrap();
        assert_eq!(state, "queued");
        sqlx::query("DELETE FROM jobs WHERE id = $1").bind(newer).execute($pool).await.unwrap();
    }};
}
pub(crate) use check_job_kinds;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_new_kind_of_job_needs_no_table_change_and_waits_for_a_worker_that_knows_it() {
    let s = common::start().await;
    let dataset: i64 = sqlx::query_scalar("SELECT min(id) FROM datasets").fetch_one(&s.pool).await.unwrap();
    check_job_kinds!(&s.pool, &s.db, dataset);
    s.stop().await;
}

/// SQLite writers of one process take their turn at the writers' gate
/// (`db::WriteGate`), in the order they asked, holding no connection while
/// they wait (SQLite's own wait would hold one each and retry on a timer, in
/// no particular order).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sqlite_writers_of_one_process_take_their_turn_in_order() {
    use mapbench::db::Backend;
    let s = common::start().await;
    sqlx::query("CREATE TABLE turn_order (n INTEGER NOT NULL)").execute(&s.pool).await.unwrap();
    let first = s.db.write_tx().await.unwrap();
    let mut writers = Vec::new();
    for n in 0..4_i64 {
        let db = s.db.clone();
        writers.push(tokio::spawn(async move {
            let mut tx = db.write_tx().await.unwrap();
            let Backend::Sqlite(c) = tx.backend() else { panic!("a SQLite pool") };
            sqlx::query("INSERT INTO turn_order (n) VALUES ($1)").bind(n).execute(c).await.unwrap();
            tx.commit().await.unwrap();
        }));
        // Each asks before the next does.
        tokio::time::sleep(Duration::from_millis(30)).await;
    }
    let in_use = s.pool.size() as usize - s.pool.num_idle();
    assert!(in_use <= 2, "the waiting writers hold no connection: {in_use} in use");
    assert!(writers.iter().all(|w| !w.is_finished()), "no writer gets in while the first holds the lock");
    first.commit().await.unwrap();
    for w in writers {
        w.await.unwrap();
    }
    let order: Vec<i64> =
        sqlx::query_scalar("SELECT n FROM turn_order ORDER BY rowid").fetch_all(&s.pool).await.unwrap();
    assert_eq!(order, [0, 1, 2, 3], "in the order they asked");
    s.stop().await;
}
