//! The limits a host sets, each answered with a clear 4xx: requests per
//! client (429 with Retry-After, against a real server on port 0) and the
//! size of one file in an upload; and 100 uploads at once.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use std::time::Duration;

use serde_json::json;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_over_its_rate_gets_429_with_retry_after() {
    let s = common::start_opts(common::ServerOptions { rate_limit: 5, ..common::ServerOptions::default() }).await;
    let c = reqwest::Client::new();
    // A burst of two seconds' worth passes, then the rate holds. (Bounded
    // loops: a slow machine may earn a token or two back meanwhile.)
    let mut passed = 0;
    let refused = loop {
        let r = c.get(s.url("/api/v1/suites")).send().await.unwrap();
        if r.status() == 429 {
            break r;
        }
        assert_eq!(r.status(), 200);
        passed += 1;
        assert!(passed < 40, "no 429 after {passed} requests at 5 per second");
    };
    assert!(passed >= 10, "the burst of 10 passes: {passed}");
    assert_eq!(refused.headers()["retry-after"], "1");
    let body: serde_json::Value = refused.json().await.unwrap();
    assert!(body["error"].as_str().unwrap().contains("at most 5 per second"), "{body}");
    // Pages too; the health check never.
    let mut page = c.get(s.url("/")).send().await.unwrap().status();
    for _ in 0..5 {
        if page == 429 {
            break;
        }
        page = c.get(s.url("/")).send().await.unwrap().status();
    }
    assert_eq!(page, 429, "pages count too");
    assert_eq!(c.get(s.url("/healthz")).send().await.unwrap().status(), 200);
    tokio::time::sleep(Duration::from_millis(450)).await;
    assert_eq!(c.get(s.url("/api/v1/suites")).send().await.unwrap().status(), 200, "tokens come back at the rate");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_file_over_its_limit_is_refused_by_name() {
    let limits = mapbench::archive::Limits { max_file_bytes: 2_000, ..mapbench::archive::Limits::default() };
    let s = common::start_opts(common::ServerOptions { limits, ..common::ServerOptions::default() }).await;
    let c = reqwest::Client::new();
    let files = vec![
        ("tiny-a.g2o".to_owned(), s.file("tiny-a").solved().into_bytes()),
        ("tiny-b.g2o".to_owned(), s.file("tiny-b").solved().into_bytes()),
    ];
    let r = common::post_submission(
        &c,
        &s,
        Some(&s.token),
        json!({"suite": "tiny-2d", "method": "m"}),
        common::zip_of(&files),
        "r.zip",
    )
    .await;
    assert_eq!(r.status(), 400);
    let body = r.text().await.unwrap();
    assert!(
        body.contains("archive entry 'tiny-a.g2o': decompresses to more than 2000 bytes (the limit for one file)"),
        "{body}"
    );
    s.stop().await;
}

/// 100 uploads at once: each is accepted (202) or turned away with 429 or
/// 503, none is lost (every 202 is stored and scored once), and the server
/// keeps answering.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hundred_concurrent_uploads_are_each_accepted_or_refused_and_none_is_lost() {
    let s = common::start().await;
    let files = vec![
        ("tiny-a.g2o".to_owned(), s.file("tiny-a").solved().into_bytes()),
        ("tiny-b.g2o".to_owned(), s.file("tiny-b").solved().into_bytes()),
    ];
    let zip = common::zip_of(&files);
    let c = reqwest::Client::builder().pool_max_idle_per_host(0).build().unwrap();
    let mut tasks = tokio::task::JoinSet::new();
    for k in 0..100 {
        let (c, url, token, zip) = (c.clone(), s.url("/api/v1/submissions"), s.token.clone(), zip.clone());
        tasks.spawn(async move {
            let meta =
                json!({"suite": "tiny-2d", "method": format!("load {k}"), "publish": true, "same_parameters": true,
                    "allow_duplicate": true});
            let form = reqwest::multipart::Form::new()
                .part("meta", reqwest::multipart::Part::text(meta.to_string()).mime_str("application/json").unwrap())
                .part("archive", reqwest::multipart::Part::bytes(zip).file_name("r.zip"));
            let r = c.post(url).bearer_auth(token).multipart(form).send().await.unwrap();
            let status = r.status().as_u16();
            let id = if status == 202 { r.json::<serde_json::Value>().await.unwrap()["id"].as_i64() } else { None };
            (status, id)
        });
    }
    let mut accepted = Vec::new();
    while let Some(r) = tasks.join_next().await {
        let (status, id) = r.unwrap();
        assert!(matches!(status, 202 | 429 | 503), "an upload answered {status}");
        accepted.extend(id);
    }
    assert!(!accepted.is_empty());
    let stored: Vec<i64> =
        sqlx::query_scalar("SELECT id FROM submissions WHERE method LIKE 'load %'").fetch_all(&s.pool).await.unwrap();
    assert_eq!(stored.len(), accepted.len(), "every 202 is stored, nothing else");
    for id in accepted {
        assert_eq!(common::wait_scored(&c, &s, id).await["status"], "done");
        let n: i64 = sqlx::query_scalar("SELECT count(*) FROM evaluations WHERE submission_id = ?")
            .bind(id)
            .fetch_one(&s.pool)
            .await
            .unwrap();
        assert_eq!(n, 2, "submission {id} scored once per dataset");
    }
    assert_eq!(c.get(s.url("/healthz")).send().await.unwrap().status(), 200);
    s.stop().await;
}
