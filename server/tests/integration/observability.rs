//! What an operator watches, against a real server: request ids on every
//! answer, /readyz, and the Prometheus metrics at /metrics. (That the log
//! lines name the request id is in `tests/integration/processes.rs`, which reads a real
//! server process's log.)

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use std::collections::HashMap;

use common::{post_submission, wait_scored, zip_of};
use reqwest::StatusCode;
use serde_json::{Value, json};

/// The samples of an OpenMetrics text: "name{labels}" to value. Checks the
/// format on the way: every line is a comment or a sample, and `# EOF` ends it.
fn samples(text: &str) -> HashMap<String, f64> {
    assert!(text.ends_with("# EOF\n"), "OpenMetrics text ends with # EOF:\n{text}");
    let mut out = HashMap::new();
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let (series, value) = line.rsplit_once(' ').unwrap_or_else(|| panic!("not a sample: {line}"));
        let value: f64 = value.parse().unwrap_or_else(|_| panic!("not a number in: {line}"));
        assert!(out.insert(series.to_owned(), value).is_none(), "one sample per series: {line}");
    }
    out
}

async fn scrape(c: &reqwest::Client, s: &common::TestServer) -> (String, HashMap<String, f64>) {
    let r = c.get(s.url("/metrics")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let kind = r.headers()["content-type"].to_str().unwrap().to_owned();
    assert!(kind.starts_with("application/openmetrics-text"), "{kind}");
    let text = r.text().await.unwrap();
    let samples = samples(&text);
    (text, samples)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_answer_carries_a_request_id() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    let mut seen = Vec::new();
    for path in ["/api/v1/suites", "/", "/nowhere", "/static/style.css", "/api/v1/submissions/999"] {
        let r = c.get(s.url(path)).send().await.unwrap();
        let id = r.headers().get("x-request-id").unwrap_or_else(|| panic!("{path}: no request id")).to_str().unwrap();
        assert!(!id.is_empty());
        seen.push(id.to_owned());
    }
    let distinct: std::collections::HashSet<_> = seen.iter().collect();
    assert_eq!(distinct.len(), seen.len(), "each request has its own id: {seen:?}");

    // A client's own id is kept, so that it can find its request in the logs.
    let r = c.get(s.url("/api/v1/suites")).header("x-request-id", "client-chosen-7").send().await.unwrap();
    assert_eq!(r.headers()["x-request-id"], "client-chosen-7");
    // One that is long or not plain is replaced, so that it cannot flood or forge log lines.
    for unfit in ["x".repeat(65), "two words".to_owned(), "a=b".to_owned()] {
        let r = c.get(s.url("/api/v1/suites")).header("x-request-id", &unfit).send().await.unwrap();
        let id = r.headers()["x-request-id"].to_str().unwrap();
        assert!(id != unfit && !id.is_empty(), "{unfit:?} was kept");
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn readyz_says_whether_the_server_can_answer() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    let r = c.get(s.url("/readyz")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["status"], "ready");
    assert_eq!(body["migrations"], mapbench::db::MIGRATOR.iter().count() as i64);

    // A database behind this build's migrations is not ready, and says why.
    let last = mapbench::db::MIGRATOR.iter().map(|m| m.version).max().unwrap();
    sqlx::query("UPDATE _sqlx_migrations SET success = FALSE WHERE version = ?")
        .bind(last)
        .execute(&s.pool)
        .await
        .unwrap();
    let r = c.get(s.url("/readyz")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::SERVICE_UNAVAILABLE);
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["status"], "not ready");
    assert!(body["reason"].as_str().unwrap().contains("migrations"), "{body}");
    sqlx::query("UPDATE _sqlx_migrations SET success = TRUE WHERE version = ?")
        .bind(last)
        .execute(&s.pool)
        .await
        .unwrap();

    // A closed database is not ready either.
    s.pool.close().await;
    let r = c.get(s.url("/readyz")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::SERVICE_UNAVAILABLE);
    assert!(r.text().await.unwrap().contains("the database did not answer"));
    // The liveness check still answers (it is about the process).
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_count_the_queue_the_scoring_and_the_requests() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    let (_, before) = scrape(&c, &s).await;
    assert_eq!(before.get("mapbench_scoring_seconds_count"), Some(&0.0), "nothing scored yet: {before:?}");
    assert!(before.contains_key("mapbench_queue_depth"));

    let zip = zip_of(&["tiny-a", "tiny-b"].map(|d| (format!("{d}.g2o"), s.file(d).solved().into_bytes())));
    let r =
        post_submission(&c, &s, Some(&s.token), json!({"suite": "tiny-2d", "method": "Watched"}), zip, "r.zip").await;
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    assert_eq!(wait_scored(&c, &s, id).await["status"], "done");
    for path in ["/api/v1/submissions/999", "/submissions/999"] {
        assert_eq!(c.get(s.url(path)).send().await.unwrap().status(), StatusCode::NOT_FOUND);
    }

    let (text, after) = scrape(&c, &s).await;
    // The scoring job, done, and its time in the histogram (every bucket up to +Inf).
    assert_eq!(after[r#"mapbench_jobs{kind="score_submission",state="done"}"#], 1.0, "{text}");
    assert_eq!(after["mapbench_scoring_seconds_count"], 1.0, "{text}");
    assert_eq!(after[r#"mapbench_scoring_seconds_bucket{le="+Inf"}"#], 1.0, "{text}");
    assert!(after["mapbench_scoring_seconds_sum"] >= 0.0);
    let mut last = 0.0;
    for line in text.lines().filter(|l| l.starts_with("mapbench_scoring_seconds_bucket")) {
        let n: f64 = line.rsplit_once(' ').unwrap().1.parse().unwrap();
        assert!(n >= last, "buckets are cumulative: {line}");
        last = n;
    }
    assert_eq!(after["mapbench_queue_depth"], 0.0, "nothing waits once it is scored: {text}");

    // The requests, by the route the router declares (not by the URL asked for).
    let upload =
        r#"mapbench_http_request_duration_seconds_count{method="POST",route="/api/v1/submissions",status="202"}"#;
    assert_eq!(after[upload], 1.0, "{text}");
    let missing =
        r#"mapbench_http_request_duration_seconds_count{method="GET",route="/api/v1/submissions/{id}",status="404"}"#;
    assert_eq!(after[missing], 1.0, "{text}");
    assert!(!text.contains("/999"), "URLs are not labels");
    let polls =
        r#"mapbench_http_request_duration_seconds_count{method="GET",route="/api/v1/submissions/{id}",status="200"}"#;
    assert!(after[polls] >= 1.0, "{text}");

    // A browser asking for /metrics is sent to the page that explains the benchmark's metrics.
    let browser = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    let r = browser.get(s.url("/metrics")).header("accept", "text/html,application/xhtml+xml").send().await.unwrap();
    assert_eq!(r.status(), StatusCode::SEE_OTHER);
    assert_eq!(r.headers()["location"], "/docs/metrics");
    s.stop().await;
}
