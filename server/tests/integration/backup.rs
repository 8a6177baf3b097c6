//! `mapbench backup` and `mapbench restore` as a host runs them: a backup
//! taken while uploads stream into a running server restores into a
//! database where every stored submission is whole and every queued job is
//! still queued; a backup of a quiet server restores to the same leaderboards,
//! byte for byte; a restore refuses to overwrite unless told, and refuses a
//! damaged archive without touching anything.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use std::time::Duration;

use common::process::{Dirs, dir_args, dirs, import, run, serve, submit_as, token, unlimited, wait_done};

async fn pool(d: &Dirs) -> sqlx::SqlitePool {
    let db = mapbench::db::open(&mapbench::db::Location::Sqlite(d.data.join("mapbench.db"))).await.unwrap();
    db.as_sqlite().unwrap().clone()
}

fn backup(d: &Dirs, out: &std::path::Path) -> String {
    let mut args = vec!["backup".to_owned(), "--out".into(), out.display().to_string()];
    args.extend(dir_args(d));
    run(&args)
}

fn restore(d: &Dirs, archive: &std::path::Path, force: bool) -> std::process::Output {
    let mut cmd = std::process::Command::new(common::process::BIN);
    cmd.arg("restore").arg(archive).args(dir_args(d));
    if force {
        cmd.arg("--force");
    }
    cmd.output().unwrap()
}

/// What a leaderboard shows, as served: JSON and CSV by each of a few metrics.
async fn boards(c: &reqwest::Client, base: &str) -> Vec<String> {
    let mut out = Vec::new();
    for suite in ["tiny-2d", "solo"] {
        for q in ["", "?format=csv", "?metric=mse_xy", "?metric=chi2&format=csv"] {
            let r = c.get(format!("{base}/api/v1/suites/{suite}/leaderboard{q}")).send().await.unwrap();
            assert_eq!(r.status(), 200);
            out.push(r.text().await.unwrap());
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_backup_taken_during_uploads_restores_whole() {
    let a = dirs();
    let sources = a.root.join("sources");
    std::fs::create_dir_all(&sources).unwrap();
    let files = std::sync::Arc::new(
        [("tiny-2d", "tiny-a", 60, 1), ("tiny-2d", "tiny-b", 70, 2), ("solo", "solo-a", 50, 3)]
            .map(|(suite, slug, poses, seed)| (suite, common::generate(&sources, slug, poses, seed))),
    );
    for (suite, f) in files.iter() {
        import(&a, suite, f);
    }
    unlimited(&a, "tiny-2d");
    unlimited(&a, "solo");
    let token = token(&a);
    // No worker: every upload stays queued, so the backup must carry queued jobs.
    let (server, base) = serve(&a, &["--no-default-suites", "--workers", "0"], &[]);
    let c = reqwest::Client::new();
    let uploads = {
        let (c, base, token, files) = (c.clone(), base.clone(), token.clone(), files.clone());
        tokio::spawn(async move {
            let mut ids = Vec::new();
            for k in 0..16 {
                let tiny = [&files[0].1, &files[1].1];
                ids.push(submit_as(&c, &base, &token, "tiny-2d", &format!("stream {k}"), &tiny).await);
            }
            ids
        })
    };
    tokio::time::sleep(Duration::from_millis(150)).await;
    let mid = a.root.join("mid.tar.gz");
    let d = dirs();
    let printed = tokio::task::spawn_blocking({
        let (a_args, mid) = (dir_args(&a), mid.clone());
        move || {
            let mut args = vec!["backup".to_owned(), "--out".into(), mid.display().to_string()];
            args.extend(a_args);
            run(&args)
        }
    })
    .await
    .unwrap();
    assert!(printed.contains("files"), "{printed}");
    let ids = uploads.await.unwrap();
    drop(server);

    // Restored elsewhere: a database that checks, every submission whole, every job queued.
    let out = restore(&d, &mid, false);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (orig, restored) = (pool(&a).await, pool(&d).await);
    let check: String = sqlx::query_scalar("PRAGMA integrity_check").fetch_one(&restored).await.unwrap();
    assert_eq!(check, "ok");
    let kept: Vec<(i64, String, String)> =
        sqlx::query_as("SELECT id, method, status FROM submissions WHERE baseline IS NULL ORDER BY id")
            .fetch_all(&restored)
            .await
            .unwrap();
    assert!(!kept.is_empty() && kept.len() <= ids.len(), "{} of {} uploads in the backup", kept.len(), ids.len());
    for (id, method, status) in &kept {
        assert!(ids.contains(id));
        assert_eq!(status, "queued", "{method}");
        let posteriors = |p: &sqlx::SqlitePool| {
            let p = p.clone();
            let id = *id;
            async move {
                sqlx::query_as::<_, (i64, Vec<u8>)>(
                    "SELECT dataset_id, content FROM posteriors WHERE submission_id = ? ORDER BY dataset_id",
                )
                .bind(id)
                .fetch_all(&p)
                .await
                .unwrap()
            }
        };
        let (mine, theirs) = (posteriors(&restored).await, posteriors(&orig).await);
        assert_eq!(mine.len(), 2, "both posteriors of {method}");
        assert_eq!(mine, theirs, "{method}: the same bytes");
        let job: String = sqlx::query_scalar("SELECT state FROM jobs WHERE submission_id = ?")
            .bind(id)
            .fetch_one(&restored)
            .await
            .unwrap();
        assert_eq!(job, "queued", "{method}: its job is still queued");
    }
    // The truth and problems came along: a server with a worker on the restored dirs scores them.
    let (server, restored_base) = serve(&d, &["--no-default-suites"], &[]);
    for (id, _, _) in &kept {
        let v = wait_done(&c, &restored_base, *id, Duration::from_secs(60)).await;
        assert_eq!(v["status"], "done", "{v}");
    }
    drop(server);

    // A quiet server's backup restores to the same leaderboards, byte for byte.
    let (server, base) = serve(&a, &["--no-default-suites"], &[]);
    for id in &ids {
        wait_done(&c, &base, *id, Duration::from_secs(60)).await;
    }
    drop(server);
    let quiet = a.root.join("quiet.tar.gz");
    backup(&a, &quiet);
    let e = dirs();
    let out = restore(&e, &quiet, false);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (server_a, base_a) = serve(&a, &["--no-default-suites", "--workers", "0"], &[]);
    let (server_e, base_e) = serve(&e, &["--no-default-suites", "--workers", "0"], &[]);
    let (before, after) = (boards(&c, &base_a).await, boards(&c, &base_e).await);
    assert!(before[0].contains("stream 15"), "{}", before[0]);
    assert_eq!(before, after, "the restored server shows the same leaderboards");
    drop((server_a, server_e));

    // Restoring over what is there needs --force; a damaged archive changes nothing.
    let out = restore(&e, &quiet, false);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force"), "{}", String::from_utf8_lossy(&out.stderr));
    let mut bytes = std::fs::read(&quiet).unwrap();
    let flip = bytes.len() / 2;
    bytes[flip] ^= 0xff;
    let damaged = a.root.join("damaged.tar.gz");
    std::fs::write(&damaged, bytes).unwrap();
    let db_before = std::fs::read(e.data.join("mapbench.db")).unwrap();
    let out = restore(&e, &damaged, true);
    assert!(!out.status.success(), "a damaged archive is refused");
    assert_eq!(std::fs::read(e.data.join("mapbench.db")).unwrap(), db_before, "nothing was touched");
    let out = restore(&e, &quiet, true);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}
