//! Moderation against a real server and worker: admins hide and show
//! submissions (with a reason their owner sees), delete them, and score
//! again one submission or a whole suite (after an evaluator upgrade), every
//! score with the evaluator version that made it; nobody else may.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;
use common::{TestServer, csrf_in, post_submission, sign_in_with_token, token_for, wait_idle, wait_scored, zip_of};
use reqwest::StatusCode;
use serde_json::{Value, json};

fn client() -> reqwest::Client {
    reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap()
}

async fn admin_token(s: &TestServer) -> String {
    let token = token_for(s, "boss").await;
    assert!(mapbench::db::set_admin(&s.db, "boss", true).await.unwrap());
    token
}

async fn scored_submission(c: &reqwest::Client, s: &TestServer, method: &str) -> i64 {
    let zip = zip_of(&["tiny-a", "tiny-b"].map(|d| (format!("{d}.g2o"), s.file(d).solved().into_bytes())));
    let r = post_submission(c, s, Some(&s.token), json!({"suite": "tiny-2d", "method": method}), zip, "r.zip").await;
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    assert_eq!(wait_scored(c, s, id).await["status"], "done");
    id
}

async fn post(
    c: &reqwest::Client,
    s: &TestServer,
    path: &str,
    token: &str,
    body: Option<Value>,
) -> (StatusCode, Value) {
    let mut req = c.post(s.url(path)).bearer_auth(token);
    if let Some(b) = body {
        req = req.json(&b);
    }
    let r = req.send().await.unwrap();
    let status = r.status();
    (status, r.json().await.unwrap_or(Value::Null))
}

async fn anonymous_status(c: &reqwest::Client, s: &TestServer, id: i64) -> StatusCode {
    c.get(s.url(&format!("/api/v1/submissions/{id}"))).send().await.unwrap().status()
}

async fn count(s: &TestServer, sql: &str, id: i64) -> i64 {
    sqlx::query_scalar(sqlx::AssertSqlSafe(sql.to_owned())).bind(id).fetch_one(&s.pool).await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn admins_hide_show_and_delete_submissions() {
    let s = common::start().await;
    let c = client();
    let boss = admin_token(&s).await;
    let id = scored_submission(&c, &s, "Dubious").await;
    assert_eq!(anonymous_status(&c, &s, id).await, 200);

    let (status, v) = post(&c, &s, &format!("/api/v1/admin/submissions/{id}/hide"), &s.token, None).await;
    assert_eq!((status, v["error"].as_str()), (StatusCode::FORBIDDEN, Some("admins only")), "the owner is no admin");
    let reason = json!({"reason": "posteriors copied from the truth"});
    let (status, _) = post(&c, &s, &format!("/api/v1/admin/submissions/{id}/hide"), &boss, Some(reason)).await;
    assert_eq!(status, 200);
    assert_eq!(anonymous_status(&c, &s, id).await, 404, "hidden from everybody");
    let board: Value = c.get(s.url("/api/v1/suites/tiny-2d/leaderboard")).send().await.unwrap().json().await.unwrap();
    assert!(!board["rows"].as_array().unwrap().iter().any(|r| r["submission_id"] == id));
    let mine = wait_scored(&c, &s, id).await;
    assert_eq!(mine["hidden"], true);
    assert_eq!(mine["unranked_because"], "an admin hid it: posteriors copied from the truth", "its owner is told why");
    let owners_board: Value = c
        .get(s.url("/api/v1/suites/tiny-2d/leaderboard"))
        .bearer_auth(&s.token)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(!owners_board["rows"].as_array().unwrap().iter().any(|r| r["submission_id"] == id), "ranked nowhere");

    let (status, _) = post(&c, &s, &format!("/api/v1/admin/submissions/{id}/unhide"), &boss, None).await;
    assert_eq!(status, 200);
    assert_eq!(anonymous_status(&c, &s, id).await, 200);

    assert_eq!(post(&c, &s, "/api/v1/admin/submissions/1/hide", &boss, None).await.0, 404, "not a baseline");
    let r = c.delete(s.url(&format!("/api/v1/admin/submissions/{id}"))).bearer_auth(&boss).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(
        c.get(s.url(&format!("/api/v1/submissions/{id}"))).bearer_auth(&s.token).send().await.unwrap().status(),
        404
    );
    for table in ["posteriors", "evaluations", "jobs"] {
        assert_eq!(count(&s, &format!("SELECT count(*) FROM {table} WHERE submission_id = ?"), id).await, 0, "{table}");
    }
    let r = c.delete(s.url(&format!("/api/v1/admin/submissions/{id}"))).bearer_auth(&boss).send().await.unwrap();
    assert_eq!(r.status(), 404);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rerun_scores_again_with_the_current_evaluator() {
    let s = common::start().await;
    let c = client();
    let boss = admin_token(&s).await;
    let id = scored_submission(&c, &s, "Old scores").await;
    let other = scored_submission(&c, &s, "Older scores").await;
    // As if an older evaluator had made every score of the suite.
    sqlx::query("UPDATE evaluations SET evaluator_version = '0.0.1-old'").execute(&s.pool).await.unwrap();
    let evaluations_before: i64 =
        sqlx::query_scalar("SELECT count(*) FROM evaluations").fetch_one(&s.pool).await.unwrap();

    // One submission.
    let (status, v) = post(&c, &s, &format!("/api/v1/admin/submissions/{id}/rerun"), &boss, None).await;
    assert_eq!((status, v["status"].as_str()), (StatusCode::ACCEPTED, Some("queued")));
    let again = wait_scored(&c, &s, id).await;
    assert_eq!(again["status"], "done");
    for r in again["results"].as_array().unwrap() {
        assert_eq!(r["evaluator_version"], mapbench_evaluator::VERSION);
    }
    assert_eq!(
        count(&s, "SELECT count(*) FROM evaluations WHERE submission_id = ?", id).await,
        2,
        "replaced, not added"
    );
    assert_eq!(
        post(&c, &s, "/api/v1/admin/submissions/1/rerun", &boss, None).await.0,
        409,
        "a baseline re-runs with its suite"
    );
    assert_eq!(post(&c, &s, &format!("/api/v1/admin/submissions/{id}/rerun"), &s.token, None).await.0, 403);

    // A baseline row that the suite's preparation no longer makes (here a robust
    // method's, on datasets without inliers; on a host also a run in the sandbox
    // that failed, an online reference left out): its old scores must go with the rerun.
    let suite = "(SELECT id FROM suites WHERE slug = 'tiny-2d')";
    sqlx::query(sqlx::AssertSqlSafe(format!(
        "INSERT INTO submissions (suite_id, method, baseline, description, meta, status, created_at, finished_at)
         SELECT suite_id, 'Huber', 'huber', description, meta, status, created_at, finished_at
         FROM submissions WHERE suite_id = {suite} AND baseline = 'gn'"
    )))
    .execute(&s.pool)
    .await
    .unwrap();
    let stale = sqlx::query(sqlx::AssertSqlSafe(format!(
        "INSERT INTO evaluations (submission_id, dataset_id, scores, solved, seconds, evaluator_version, created_at)
         SELECT (SELECT id FROM submissions WHERE suite_id = {suite} AND baseline = 'huber'),
                dataset_id, scores, solved, seconds, evaluator_version, created_at
         FROM evaluations WHERE submission_id = (SELECT id FROM submissions WHERE suite_id = {suite} AND baseline = 'gn')"
    )))
    .execute(&s.pool)
    .await
    .unwrap();
    assert_eq!(stale.rows_affected(), 2);

    // The whole suite: optima, baselines and every submission.
    let (status, v) = post(&c, &s, "/api/v1/admin/suites/tiny-2d/rerun", &boss, None).await;
    assert_eq!(status, StatusCode::ACCEPTED, "{v}");
    assert_eq!(v["queued"], json!({"datasets": 2, "submissions": 2, "skipped": 0}));
    wait_idle(&s).await;
    let versions: Vec<(String, i64)> = sqlx::query_as(
        "SELECT e.evaluator_version, count(*) FROM evaluations e JOIN submissions s ON s.id = e.submission_id
         WHERE s.suite_id = (SELECT id FROM suites WHERE slug = 'tiny-2d') GROUP BY 1",
    )
    .fetch_all(&s.pool)
    .await
    .unwrap();
    assert_eq!(
        versions,
        [(mapbench_evaluator::VERSION.to_owned(), 12)],
        "4 baselines and 2 submissions × 2 datasets, and no row of the old one left"
    );
    let evaluations_after: i64 =
        sqlx::query_scalar("SELECT count(*) FROM evaluations").fetch_one(&s.pool).await.unwrap();
    assert_eq!(evaluations_before, evaluations_after, "every score replaced once, the stale row's gone");
    assert_eq!(wait_scored(&c, &s, other).await["ranked"], true);
    let board: Value = c.get(s.url("/api/v1/suites/tiny-2d/leaderboard")).send().await.unwrap().json().await.unwrap();
    assert_eq!(board["rows"].as_array().unwrap().len(), 7, "4 baselines, 2 submissions and the truth, as before");
    assert_eq!(post(&c, &s, "/api/v1/admin/suites/nope/rerun", &boss, None).await.0, 404);
    s.stop().await;
}

/// A submission being scored when its suite is rerun read the references the
/// rerun replaces: its job is taken back from its worker (whose commit then
/// finds the lease gone and drops what it scored) and runs again once the new
/// references are there, where it was once left running and counted skipped.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_suite_rerun_takes_back_a_submission_being_scored_and_scores_it_again() {
    let s = common::start().await;
    let c = client();
    let boss = admin_token(&s).await;
    let id = scored_submission(&c, &s, "Scored while rerun").await;
    // As if a worker (one that is slow, or gone) had just claimed it to score it again.
    sqlx::query("UPDATE submissions SET status = 'running' WHERE id = ?").bind(id).execute(&s.pool).await.unwrap();
    let now = 1_000_000_000_000i64;
    sqlx::query(
        "INSERT INTO jobs (kind, submission_id, state, attempts, run_after, lease_owner, lease_expires_at, created_at)
         VALUES ('score_submission', ?, 'running', 1, ?, 'a-slow-worker', ?, ?)",
    )
    .bind(id)
    .bind(now)
    .bind(i64::MAX / 2)
    .bind(now)
    .execute(&s.pool)
    .await
    .unwrap();

    let (status, v) = post(&c, &s, "/api/v1/admin/suites/tiny-2d/rerun", &boss, None).await;
    assert_eq!(status, StatusCode::ACCEPTED, "{v}");
    assert_eq!(v["queued"], json!({"datasets": 2, "submissions": 1, "skipped": 0}), "taken back, not skipped");
    // (The server's worker may have claimed it again already, once the datasets were ready.)
    let (owner, attempts): (Option<String>, i64) =
        sqlx::query_as("SELECT lease_owner, attempts FROM jobs WHERE submission_id = ? ORDER BY id DESC LIMIT 1")
            .bind(id)
            .fetch_one(&s.pool)
            .await
            .unwrap();
    assert_ne!(owner.as_deref(), Some("a-slow-worker"), "the slow worker's lease is gone");
    assert!(attempts <= 1, "the claim taken back is not counted: {attempts}");
    wait_idle(&s).await;
    let v = wait_scored(&c, &s, id).await;
    assert_eq!(v["status"], "done", "{v}");
    let results = v["results"].as_array().unwrap();
    assert_eq!(results.len(), 2);
    for r in results {
        assert_eq!(r["evaluator_version"], mapbench_evaluator::VERSION);
    }
    // Scored after the datasets' new references, by the server's own worker.
    let late: i64 = sqlx::query_scalar(
        "SELECT count(*) FROM evaluations e JOIN datasets d ON d.id = e.dataset_id
         WHERE e.submission_id = ? AND e.created_at >= d.ready_at",
    )
    .bind(id)
    .fetch_one(&s.pool)
    .await
    .unwrap();
    assert_eq!(late, 2);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_admin_page_lists_versions_and_acts_with_its_csrf_value() {
    let s = common::start().await;
    let c = client();
    let boss = admin_token(&s).await;
    let id = scored_submission(&c, &s, "Listed").await;

    let user = common::set_cookie(&sign_in_with_token(&c, &s, &s.token, "/").await, "mapbench_session").unwrap();
    let r = c.get(s.url("/admin")).header("cookie", &user).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN, "not an admin");
    let admin = common::set_cookie(&sign_in_with_token(&c, &s, &boss, "/").await, "mapbench_session").unwrap();
    let page = c.get(s.url("/admin")).header("cookie", &admin).send().await.unwrap().text().await.unwrap();
    assert!(
        page.contains(&format!("{} × 10", mapbench_evaluator::VERSION)),
        "4 baselines and 1 submission × 2: {page}"
    );
    assert!(page.contains(&format!(r#"<a href="/submissions/{id}">{id}</a>"#)) && page.contains(">tests<"));
    assert!(page.contains(r#"href="/admin">Admin</a>"#), "the header links the page for admins");
    let csrf = csrf_in(&page);

    let hide = format!("/admin/submissions/{id}/hide");
    let r = c.post(s.url(&hide)).header("cookie", &admin).form(&[("reason", "spam")]).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN, "no CSRF value");
    let r = c
        .post(s.url(&hide))
        .header("cookie", &admin)
        .form(&[("csrf", csrf.as_str()), ("reason", "spam")])
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::SEE_OTHER);
    assert_eq!(anonymous_status(&c, &s, id).await, 404);
    let page = c.get(s.url("/admin")).header("cookie", &admin).send().await.unwrap().text().await.unwrap();
    assert!(page.contains("hidden: spam"), "{page}");
    // The admin still sees the hidden page; its scores table names the evaluator.
    let sub = c.get(s.url(&format!("/submissions/{id}"))).header("cookie", &admin).send().await.unwrap();
    assert_eq!(sub.status(), 200);
    let sub = sub.text().await.unwrap();
    assert!(sub.contains(r#"<th scope="col" class="num">evaluator</th>"#) && sub.contains(mapbench_evaluator::VERSION));
    let r = c
        .post(s.url("/admin/suites/tiny-2d/rerun"))
        .header("cookie", &admin)
        .form(&[("csrf", csrf.as_str())])
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::SEE_OTHER);
    wait_idle(&s).await;
    s.stop().await;
}
