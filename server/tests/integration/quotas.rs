//! The anti-tuning rules against a real server: on a suite with hidden truth
//! an account makes at most N submissions per window (429 with Retry-After;
//! failures on the server's side do not count; training suites are
//! unlimited), and only a submission that declares one parameter set and
//! covers every dataset of its suite is ranked.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use common::{TestServer, post_submission, token_for, wait_scored, zip_of};
use serde_json::{Value, json};

fn tiny_zip(s: &TestServer) -> Vec<u8> {
    zip_of(&["tiny-a", "tiny-b"].map(|d| (format!("{d}.g2o"), s.file(d).solved().into_bytes())))
}

async fn set_quota(s: &TestServer, suite: &str, count: i64, hours: f64) {
    assert!(mapbench::app::suites::set_quota(&s.db, suite, count, hours).await.unwrap());
}

async fn submit(c: &reqwest::Client, s: &TestServer, token: &str, meta: Value) -> reqwest::Response {
    post_submission(c, s, Some(token), meta, tiny_zip(s), "r.zip").await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hidden_truth_suites_take_a_few_submissions_per_window() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    set_quota(&s, "tiny-2d", 2, 72.0).await;
    let meta = json!({"suite": "tiny-2d", "method": "m"});
    let mut ids = Vec::new();
    for _ in 0..2 {
        let r = submit(&c, &s, &s.token, meta.clone()).await;
        assert_eq!(r.status(), 202);
        ids.push(r.json::<Value>().await.unwrap()["id"].as_i64().unwrap());
    }
    let before: i64 = sqlx::query_scalar("SELECT count(*) FROM submissions").fetch_one(&s.pool).await.unwrap();
    let r = submit(&c, &s, &s.token, meta.clone()).await;
    assert_eq!(r.status(), 429);
    let retry: u64 = r.headers()["retry-after"].to_str().unwrap().parse().unwrap();
    assert!((72 * 3600 - 60..=72 * 3600).contains(&retry), "the first place frees in 72 h: {retry}");
    let body: Value = r.json().await.unwrap();
    let message = body["error"].as_str().unwrap();
    assert!(
        message.contains("at most 2 submissions per account in 72 hours") && message.contains("possible in 72 h 0 min"),
        "{message}"
    );
    let after: i64 = sqlx::query_scalar("SELECT count(*) FROM submissions").fetch_one(&s.pool).await.unwrap();
    assert_eq!(before, after, "a refused upload stores nothing");

    // Another account has its own quota; a failure on the server's side gives the place back.
    assert_eq!(submit(&c, &s, &token_for(&s, "bob").await, meta.clone()).await.status(), 202);
    wait_scored(&c, &s, ids[0]).await;
    sqlx::query("UPDATE submissions SET status = 'failed', error = 'worker gave up' WHERE id = ?")
        .bind(ids[0])
        .execute(&s.pool)
        .await
        .unwrap();
    assert_eq!(submit(&c, &s, &s.token, meta.clone()).await.status(), 202);
    assert_eq!(submit(&c, &s, &s.token, meta.clone()).await.status(), 429);

    // The web form says the same, with the form kept.
    let (cookie, csrf) = common::open_form(&c, &s, "/submit").await;
    let form = reqwest::multipart::Form::new()
        .text("csrf", csrf)
        .text("suite", "tiny-2d")
        .text("method", "Form again")
        .text("token", s.token.clone())
        .part("archive", reqwest::multipart::Part::bytes(tiny_zip(&s)).file_name("r.zip"));
    let r = c.post(s.url("/submit")).header("cookie", cookie).multipart(form).send().await.unwrap();
    assert_eq!(r.status(), 429);
    assert!(r.headers().contains_key("retry-after"));
    let page = r.text().await.unwrap();
    assert!(page.contains("at most 2 submissions per account") && page.contains(r#"value="Form again""#), "{page}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_uploads_cannot_overrun_the_quota() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    set_quota(&s, "tiny-2d", 3, 1.0).await;
    let uploads = (0..8).map(|_| submit(&c, &s, &s.token, json!({"suite": "tiny-2d", "method": "race"})));
    let statuses: Vec<u16> = futures_join(uploads).await.iter().map(|r| r.status().as_u16()).collect();
    assert_eq!(statuses.iter().filter(|&&st| st == 202).count(), 3, "{statuses:?}");
    assert_eq!(statuses.iter().filter(|&&st| st == 429).count(), 5, "{statuses:?}");
    let stored: i64 =
        sqlx::query_scalar("SELECT count(*) FROM submissions WHERE method = 'race'").fetch_one(&s.pool).await.unwrap();
    assert_eq!(stored, 3);
    s.stop().await;
}

/// Runs the futures at once (on this task) and returns their outputs in order.
async fn futures_join<F: Future>(futures: impl Iterator<Item = F>) -> Vec<F::Output> {
    let mut set = Vec::new();
    for f in futures {
        set.push(Box::pin(f));
    }
    let mut out: Vec<Option<F::Output>> = (0..set.len()).map(|_| None).collect();
    std::future::poll_fn(|cx| {
        let mut pending = false;
        for (k, f) in set.iter_mut().enumerate() {
            if out[k].is_none() {
                match f.as_mut().poll(cx) {
                    std::task::Poll::Ready(v) => out[k] = Some(v),
                    std::task::Poll::Pending => pending = true,
                }
            }
        }
        if pending { std::task::Poll::Pending } else { std::task::Poll::Ready(()) }
    })
    .await;
    out.into_iter().map(Option::unwrap).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn suites_without_hidden_truth_are_unlimited() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    let f = common::generate(s.dir.path(), "open-a", 40, 31);
    let req = mapbench::app::import::ImportRequest {
        suite: "open",
        suite_name: None,
        slug: "open-a",
        problem: &f.problem_path,
        truth: Some(&f.truth_path),
        inliers: None,
        outliers: None,
        format: None,
        training: true,
        description: "a training dataset",
    };
    let id = mapbench::app::import::import(&s.db, &s.paths, &req).await.unwrap();
    mapbench::jobs::prepare_here(&s.db, &s.paths, id).await.unwrap();
    set_quota(&s, "open", 1, 72.0).await;
    for _ in 0..3 {
        let r = post_submission(
            &c,
            &s,
            Some(&s.token),
            json!({"suite": "open", "method": "m"}),
            f.solved().into_bytes(),
            "x.g2o",
        )
        .await;
        assert_eq!(r.status(), 202, "a training suite takes any number");
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_one_parameter_set_for_every_dataset_is_ranked() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    let tuned =
        submit(&c, &s, &s.token, json!({"suite": "tiny-2d", "method": "Tuned", "same_parameters": false})).await;
    let tuned = tuned.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let fair = submit(&c, &s, &s.token, json!({"suite": "tiny-2d", "method": "Fair"})).await;
    let fair = fair.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let v = wait_scored(&c, &s, tuned).await;
    assert_eq!((v["ranked"].as_bool(), v["same_parameters"].as_bool()), (Some(false), Some(false)));
    assert!(v["unranked_because"].as_str().unwrap().contains("\"same_parameters\": true"), "{v}");
    assert_eq!(v["results"].as_array().unwrap().len(), 2, "its scores still show");
    assert_eq!(wait_scored(&c, &s, fair).await["ranked"], true);
    let board: Value = c.get(s.url("/api/v1/suites/tiny-2d/leaderboard")).send().await.unwrap().json().await.unwrap();
    let ids: Vec<i64> = board["rows"].as_array().unwrap().iter().filter_map(|r| r["submission_id"].as_i64()).collect();
    assert!(ids.contains(&fair) && !ids.contains(&tuned), "{ids:?}");
    let page = c.get(s.url(&format!("/submissions/{tuned}"))).send().await.unwrap().text().await.unwrap();
    assert!(page.contains("Not ranked: it does not declare one parameter set"), "{page}");
    assert!(page.contains("<table class=\"scores\">"));

    // A dataset added to the suite later: the earlier submission no longer covers the suite.
    let f = common::generate(s.dir.path(), "tiny-c", 50, 41);
    let req = mapbench::app::import::ImportRequest {
        suite: "tiny-2d",
        suite_name: None,
        slug: "tiny-c",
        problem: &f.problem_path,
        truth: Some(&f.truth_path),
        inliers: None,
        outliers: None,
        format: None,
        training: false,
        description: "added later",
    };
    let id = mapbench::app::import::import(&s.db, &s.paths, &req).await.unwrap();
    mapbench::jobs::prepare_here(&s.db, &s.paths, id).await.unwrap();
    let v: Value = c.get(s.url(&format!("/api/v1/submissions/{fair}"))).send().await.unwrap().json().await.unwrap();
    assert_eq!(v["ranked"], false);
    assert!(v["unranked_because"].as_str().unwrap().contains("no scores for 1 of the suite's datasets"), "{v}");
    let board: Value = c.get(s.url("/api/v1/suites/tiny-2d/leaderboard")).send().await.unwrap().json().await.unwrap();
    assert!(!board["rows"].as_array().unwrap().iter().any(|r| r["submission_id"] == fair));
    assert!(board["rows"].as_array().unwrap().iter().any(|r| r["baseline"] == true), "the baselines cover it");
    s.stop().await;
}
