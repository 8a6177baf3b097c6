//! The web pages against a real server: every page renders, the submit form
//! works end to end and re-renders refusals, user text is escaped, unknown
//! things are 404 pages, and nothing but static/ is served as files.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use std::time::Duration;

use common::{TestServer, zip_of};
use reqwest::StatusCode;
use reqwest::multipart::{Form, Part};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

fn client() -> reqwest::Client {
    reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap()
}

/// GETs a page: its status, content type and body.
async fn page(client: &reqwest::Client, server: &TestServer, path: &str) -> (StatusCode, String, String) {
    page_as(client, server, path, None).await
}

/// GETs a page with a `Cookie` header (a signed-in browser).
async fn page_as(
    client: &reqwest::Client,
    server: &TestServer,
    path: &str,
    cookie: Option<&str>,
) -> (StatusCode, String, String) {
    let mut req = client.get(server.url(path));
    if let Some(c) = cookie {
        req = req.header("cookie", c);
    }
    let r = req.send().await.unwrap();
    let status = r.status();
    let ctype = r.headers().get("content-type").map(|v| v.to_str().unwrap().to_owned()).unwrap_or_default();
    (status, ctype, r.text().await.unwrap())
}

async fn html_ok(client: &reqwest::Client, server: &TestServer, path: &str) -> String {
    html_ok_as(client, server, path, None).await
}

/// The session cookie a response sets, as a `Cookie` header value.
fn session_cookie(r: &reqwest::Response) -> String {
    common::set_cookie(r, "mapbench_session").expect("a session cookie")
}

async fn html_ok_as(client: &reqwest::Client, server: &TestServer, path: &str, cookie: Option<&str>) -> String {
    let (status, ctype, body) = page_as(client, server, path, cookie).await;
    assert_eq!(status, StatusCode::OK, "GET {path}: {body}");
    assert!(ctype.starts_with("text/html"), "GET {path}: content type {ctype}");
    assert!(body.contains(r#"<link rel="stylesheet" href="/static/style.css">"#), "GET {path}: no stylesheet");
    for nav in [
        r#"href="/">Suites</a>"#,
        r#"href="/submit">Submit</a>"#,
        r#"href="/docs/metrics">Metrics</a>"#,
        r#"href="/overfitting">Overfitting</a>"#,
    ] {
        assert!(body.contains(nav), "GET {path}: no header link {nav}");
    }
    body
}

/// The solved posteriors of a suite's datasets.
fn solved(server: &TestServer, slugs: &[&str]) -> Vec<(String, Vec<u8>)> {
    slugs.iter().map(|s| (format!("{s}.g2o"), server.file(s).solved().into_bytes())).collect()
}

/// The web form's fields, with "Publish as soon as it is scored" and "same
/// parameters" ticked (these tests read the ranked pages anonymously) unless
/// `fields` has them.
///
/// The form comes as a function of the browser's CSRF value, which a browser
/// sends first (the form's first field): [`post_form`] visits the page for it.
fn form<'a>(fields: &'a [(&'a str, &'a str)], archive: Vec<u8>) -> impl FnOnce(&str) -> Form + 'a {
    move |csrf| with_fields(Form::new().text("csrf", csrf.to_owned()), fields, archive)
}

fn with_fields(mut f: Form, fields: &[(&str, &str)], archive: Vec<u8>) -> Form {
    for (k, v) in fields {
        f = f.text(k.to_string(), v.to_string());
    }
    for checkbox in ["publish", "same_parameters"] {
        if !fields.iter().any(|(k, _)| *k == checkbox) {
            f = f.text(checkbox, "on");
        }
    }
    f.part("archive", Part::bytes(archive).file_name("posteriors.zip"))
}

/// Posts the form as a browser does: it visits /submit first (its browser
/// cookie and the form's CSRF value), then posts from there.
async fn post_form(
    client: &reqwest::Client,
    server: &TestServer,
    form: impl FnOnce(&str) -> Form,
) -> reqwest::Response {
    let (cookie, csrf) = common::open_form(client, server, "/submit").await;
    client.post(server.url("/submit")).header("cookie", cookie).multipart(form(&csrf)).send().await.unwrap()
}

/// Polls a submission's page as a signed-in browser until it no longer
/// refreshes itself (at most 60 s).
async fn wait_page_done(client: &reqwest::Client, server: &TestServer, path: &str, cookie: Option<&str>) -> String {
    for _ in 0..300 {
        let body = html_ok_as(client, server, path, cookie).await;
        if !body.contains(r#"http-equiv="refresh""#) {
            return body;
        }
        assert!(body.contains("reloads every two"), "a pending page says that it reloads");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    panic!("{path} still refreshes after 60 s");
}

/// Text as askama's HTML escaper writes it.
fn esc(s: &str) -> String {
    s.replace('&', "&#38;").replace('<', "&#60;").replace('>', "&#62;").replace('"', "&#34;").replace('\'', "&#39;")
}

/// Whether `html` links to `url`.
fn has_link(html: &str, url: &str) -> bool {
    html.contains(&format!(r#"href="{}""#, esc(url)))
}

fn contains(hay: &[u8], needle: &[u8]) -> bool {
    hay.windows(needle.len()).any(|w| w == needle)
}

/// A raw HTTP/1.1 GET, so that the path reaches the server exactly as written
/// (reqwest, like browsers, would resolve the dot segments first).
async fn raw_get(server: &TestServer, path: &str) -> (u16, Vec<u8>) {
    let addr = server.base.strip_prefix("http://").unwrap();
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let req = format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
    s.write_all(req.as_bytes()).await.unwrap();
    let mut out = Vec::new();
    s.read_to_end(&mut out).await.unwrap();
    let text = String::from_utf8_lossy(&out);
    let status: u16 = text.split_whitespace().nth(1).unwrap().parse().unwrap();
    let body_at = out.windows(4).position(|w| w == b"\r\n\r\n").map_or(out.len(), |i| i + 4);
    (status, out[body_at..].to_vec())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_page_renders() {
    let server = common::start().await;
    let c = client();

    let index = html_ok(&c, &server, "/").await;
    for s in ["tiny-2d", "solo", "tiny-a", "tiny-b", "solo-a"] {
        assert!(index.contains(s), "the front page names {s}");
    }
    assert!(index.contains(r#"href="/suites/tiny-2d""#), "a link to the leaderboard");
    assert!(index.contains(r#"href="/datasets/tiny-a""#), "a link to a dataset");
    assert!(index.contains(r#"href="/submit"#), "a link to the submit form");

    let board = html_ok(&c, &server, "/suites/tiny-2d").await;
    assert!(board.contains(r#"<select id="metric" name="metric">"#));
    for m in mapbench::metrics::ranked_metrics() {
        // The outlier scores only where some dataset has false loop closures, the step times on online suites.
        let offered = board.contains(&format!(r#"<option value="{}""#, m.key));
        assert_eq!(offered, !m.outliers_only && !m.online_only, "metric option {}", m.key);
    }
    assert!(board.contains(r#"<option value="chi2" selected>"#), "the default metric is selected");
    assert!(board.contains("lower is better"));
    assert!(board.contains(r#"href="/datasets/tiny-a""#) && board.contains(r#"href="/datasets/tiny-b""#));
    assert!(board.contains(r#"<tr class="baseline">"#), "baseline rows are marked");
    assert!(board.contains(r#"<span class="tag baseline">baseline</span>"#));
    assert!(board.contains(r#"<tr class="ground-truth">"#), "the ground-truth row is marked");
    assert!(board.contains("Ground truth (reference)"));
    assert!(board.contains(r#"class="cell-rank""#), "cells show their rank");
    assert!(has_link(&board, "/api/v1/suites/tiny-2d/leaderboard?metric=chi2&format=csv"), "a CSV link");
    assert!(board.contains(r#"href="/api/v1/suites/tiny-2d/leaderboard?metric=chi2""#), "a JSON link");
    assert!(board.contains(r#"href="/submissions/"#), "methods link to their submissions");

    assert!(board.contains(r#"<span class="col-meta" title="average node degree"#), "columns show the degree");

    let overfitting = html_ok(&c, &server, "/overfitting").await;
    assert!(overfitting.contains("<h1>Overfitting and the average node degree</h1>"));
    assert!(overfitting.contains(r#"<svg xmlns="http://www.w3.org/2000/svg" class="plot""#));

    let solved = html_ok(&c, &server, "/suites/tiny-2d?metric=solved").await;
    assert!(solved.contains(r#"<option value="solved" selected>"#));
    assert!(solved.contains("higher is better"));
    assert!(has_link(&solved, "/api/v1/suites/tiny-2d/leaderboard?metric=solved&format=csv"));

    let training = html_ok(&c, &server, "/datasets/tiny-a").await;
    assert!(training.contains(r#"href="/api/v1/datasets/tiny-a/problem""#), "the problem download");
    assert!(training.contains(r#"href="/api/v1/datasets/tiny-a/truth""#), "a training set's truth download");
    assert!(training.contains(r#"href="/suites/tiny-2d""#), "a link back to the leaderboard");
    for label in ["Poses", "Edges", "Average node degree", "chi2 of the ground truth", "chi2 of the optimum", "SHA-256"]
    {
        assert!(training.contains(label), "the dataset page shows {label}");
    }
    let hidden = html_ok(&c, &server, "/datasets/tiny-b").await;
    assert!(hidden.contains(r#"href="/api/v1/datasets/tiny-b/problem""#));
    assert!(!hidden.contains("/truth"), "no truth link for a hidden dataset");
    assert!(hidden.contains("kept on the server"));

    let submit = html_ok(&c, &server, "/submit").await;
    assert!(submit.contains(r#"<form class="submit" method="post" action="/submit" enctype="multipart/form-data">"#));
    for name in
        ["suite", "method", "description", "paper_url", "code_url", "hardware", "parameters", "reference_seconds"]
    {
        assert!(submit.contains(&format!(r#"name="{name}""#)), "the form has the field {name}");
    }
    assert!(submit.contains(r#"name="token" type="password""#));
    assert!(submit.contains(r#"API token (from <a href="/account">your account</a>, or mapbench token create)"#));
    assert!(submit.contains(r#"name="archive" type="file""#));
    assert!(submit.contains("<code>tiny-a.g2o</code>, <code>tiny-b.g2o</code>"), "the files each suite needs");
    let preselected = html_ok(&c, &server, "/submit?suite=solo").await;
    assert!(preselected.contains(r#"<option value="solo" selected>"#));
    assert!(!preselected.contains(r#"<option value="tiny-2d" selected>"#));

    let metrics = html_ok(&c, &server, "/docs/metrics").await;
    for words in ["chi2", "no scale", "RMSE", "APE", "competition ranks", "average rank", "reference line", "1e-9"] {
        assert!(metrics.contains(words), "the metrics page explains {words}");
    }
    for m in mapbench::metrics::ranked_metrics() {
        assert!(metrics.contains(&esc(m.explanation)), "the metrics page lists {}", m.key);
    }

    // A baseline's submission page.
    let id = board.split(r#"href="/submissions/"#).nth(1).unwrap().split('"').next().unwrap();
    let baseline = wait_page_done(&c, &server, &format!("/submissions/{id}"), None).await;
    assert!(baseline.contains(r#"<span class="tag baseline">baseline</span>"#));
    assert!(baseline.contains("Scores per dataset") && baseline.contains("tiny-a") && baseline.contains("tiny-b"));

    let css = c.get(server.url("/static/style.css")).send().await.unwrap();
    assert_eq!(css.status(), StatusCode::OK);
    assert!(css.headers()["content-type"].to_str().unwrap().starts_with("text/css"));
    assert!(css.text().await.unwrap().contains("table.leaderboard"));
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_form_uploads_end_to_end() {
    let server = common::start().await;
    let c = client();
    let fields = [
        ("suite", "tiny-2d"),
        ("method", "Form GN"),
        ("description", "Gauss-Newton, from the web form"),
        ("paper_url", "https://example.org/paper"),
        ("hardware", "a laptop"),
        ("parameters", "iterations = 20"),
        ("reference_seconds", "0.5"),
        ("timings", "tiny-a 0.25\r\ntiny-b: 0.5\n"),
        ("reference_timings", "tiny-a\t0.05\ntiny-b, 0.1"),
        ("token", &server.token),
    ];
    let r = post_form(&c, &server, form(&fields, zip_of(&solved(&server, &["tiny-a", "tiny-b"])))).await;
    assert_eq!(r.status(), StatusCode::SEE_OTHER, "{}", r.text().await.unwrap());
    let location = r.headers()["location"].to_str().unwrap().to_owned();
    let id: i64 = location.strip_prefix("/submissions/").unwrap().parse().unwrap();
    // The form signs the browser in: the page shows the submission to its owner while it is scored.
    let cookie = session_cookie(&r);

    let done = wait_page_done(&c, &server, &location, Some(&cookie)).await;
    let method_id: i64 = sqlx::query_scalar("SELECT method_id FROM submissions WHERE id = ?")
        .bind(id)
        .fetch_one(&server.pool)
        .await
        .unwrap();
    assert!(
        done.contains(&format!(r#"Submission {id}: <a href="/methods/{method_id}">Form GN</a>"#)),
        "the heading links the method's page: {done}"
    );
    assert!(done.contains(r#"<span class="status status-done">done</span>"#), "{done}");
    assert!(done.contains(r#"<table class="scores">"#));
    for h in ["chi2 / chi2 truth", "chi2 / chi2 optimum", "MSE xy (m²)", "RMSE xy (m)", "solved", "seconds"] {
        assert!(done.contains(h), "the scores table has a column {h}");
    }
    assert!(
        done.contains(r#"href="/datasets/tiny-a">tiny-a</a>"#)
            && done.contains(r#"href="/datasets/tiny-b">tiny-b</a>"#)
    );
    assert!(done.contains("<td class=\"num\">yes</td>"), "a solved posterior says so");
    assert!(done.contains(r#"href="/suites/tiny-2d">See the tiny-2d leaderboard</a>"#));
    assert!(done.contains(r#"<a href="https://example.org/paper""#));

    let board = html_ok(&c, &server, "/suites/tiny-2d").await;
    assert!(board.contains(&format!(r#"<a href="/submissions/{id}">Form GN</a>"#)), "the leaderboard lists the method");
    // The seconds per dataset, and their references, as typed in the form.
    let v: serde_json::Value = c
        .get(server.url(&format!("/api/v1/submissions/{id}")))
        .bearer_auth(&server.token)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let seconds: Vec<_> = v["results"].as_array().unwrap().iter().map(|r| r["seconds"].as_f64()).collect();
    assert_eq!(seconds, [Some(0.25), Some(0.5)], "{v}");
    assert_eq!(v["reference_timings"], serde_json::json!({"tiny-a": 0.05, "tiny-b": 0.1}));

    // A one-dataset suite takes a single g2o file.
    let solo = |csrf: &str| {
        Form::new()
            .text("csrf", csrf.to_owned())
            .text("suite", "solo")
            .text("method", "Solo GN")
            .text("publish", "on")
            .text("same_parameters", "on")
            .text("token", server.token.clone())
            .part("archive", Part::bytes(server.file("solo-a").solved().into_bytes()).file_name("solo-a.g2o"))
    };
    let r = post_form(&c, &server, solo).await;
    assert_eq!(r.status(), StatusCode::SEE_OTHER, "{}", r.text().await.unwrap());

    // The token may come as a Bearer header instead.
    let fields = [("suite", "tiny-2d"), ("method", "Bearer GN"), ("allow_duplicate", "on")];
    let (cookie, csrf) = common::open_form(&c, &server, "/submit").await;
    let r = c
        .post(server.url("/submit"))
        .bearer_auth(&server.token)
        .header("cookie", cookie)
        .multipart(form(&fields, zip_of(&solved(&server, &["tiny-a", "tiny-b"])))(&csrf))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::SEE_OTHER);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn refused_uploads_render_the_form_again() {
    let server = common::start().await;
    let c = client();
    let zip = zip_of(&solved(&server, &["tiny-a", "tiny-b"]));

    let fields = [
        ("suite", "tiny-2d"),
        ("method", "My <b>method</b>"),
        ("description", "line one\nline two"),
        ("reference_seconds", "1.25"),
        ("token", "not-a-token"),
    ];
    let r = post_form(&c, &server, form(&fields, zip.clone())).await;
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    assert!(r.headers()["content-type"].to_str().unwrap().starts_with("text/html"));
    let body = r.text().await.unwrap();
    assert!(body.contains(r#"class="error-box""#) && body.contains("the API token is not valid"), "{body}");
    assert!(
        body.contains(&format!(r#"value="{}""#, esc("My <b>method</b>"))),
        "the typed method is kept, escaped: {body}"
    );
    assert!(body.contains(">line one\nline two</textarea>"), "the description is kept");
    assert!(body.contains(r#"value="1.25""#), "reference seconds are kept");
    assert!(body.contains(r#"<option value="tiny-2d" selected>"#), "the suite is kept");
    assert!(!body.contains("not-a-token"), "the token is not echoed");

    let no_token = [("suite", "tiny-2d"), ("method", "No token")];
    let r = post_form(&c, &server, form(&no_token, zip.clone())).await;
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    assert!(r.text().await.unwrap().contains("an API token is required"));

    let fields = [("suite", "tiny-2d"), ("method", "Half done"), ("timings", "tiny-a 0.25"), ("token", &server.token)];
    let r = post_form(&c, &server, form(&fields, zip_of(&solved(&server, &["tiny-a"])))).await;
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let body = r.text().await.unwrap();
    assert!(body.contains("tiny-b.g2o") && body.contains("no posterior"), "the missing dataset is named: {body}");
    assert!(body.contains(r#"value="Half done""#));
    assert!(body.contains(">tiny-a 0.25\n</textarea>"), "the seconds typed are kept: {body}");
    let bad =
        [("suite", "tiny-2d"), ("method", "Bad line"), ("timings", "tiny-a 1\ntiny-b soon"), ("token", &server.token)];
    let r = post_form(&c, &server, form(&bad, zip.clone())).await;
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let body = r.text().await.unwrap();
    assert!(
        body.contains(
            "timings: line 2: expected &#39;&#60;dataset&#62; &#60;seconds&#62;&#39;, got &#39;tiny-b soon&#39;"
        ),
        "{body}"
    );

    // A form that cannot be read at all: the form again, empty, with the reason.
    let bad =
        [("suite", "tiny-2d"), ("method", "Bad seconds"), ("reference_seconds", "soon"), ("token", &server.token)];
    let r = post_form(&c, &server, form(&bad, zip.clone())).await;
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let body = r.text().await.unwrap();
    assert!(body.contains("reference_seconds: expected a number of seconds"), "{body}");
    assert!(body.contains(r#"<form class="submit""#));

    // Not multipart at all.
    let r = c
        .post(server.url("/submit"))
        .header("content-type", "application/x-www-form-urlencoded")
        .body("method=x")
        .send()
        .await
        .unwrap();
    assert!(r.status().is_client_error(), "{}", r.status());
    assert!(r.text().await.unwrap().contains(r#"<form class="submit""#));

    // Nothing refused was stored.
    let board = html_ok(&c, &server, "/suites/tiny-2d").await;
    assert!(!board.contains("Half done") && !board.contains("No token") && !board.contains("Bad seconds"));
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn user_text_is_escaped() {
    let server = common::start().await;
    let c = client();
    let evil = "<script>alert(1)</script>";
    let meta = serde_json::json!({
        "suite": "tiny-2d",
        "method": evil,
        "description": "<img src=x onerror=alert(2)>",
        "paper_url": "javascript:alert(3)",
    });
    // The intake refuses a non-http URL; without it the upload is accepted.
    let archive = zip_of(&solved(&server, &["tiny-a", "tiny-b"]));
    let r = common::post_submission(&c, &server, Some(&server.token), meta.clone(), archive.clone(), "a.zip").await;
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let mut meta = meta;
    meta.as_object_mut().unwrap().remove("paper_url");
    let r = common::post_submission(&c, &server, Some(&server.token), meta, archive, "a.zip").await;
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    let id = r.json::<serde_json::Value>().await.unwrap()["id"].as_i64().unwrap();
    assert_eq!(common::wait_scored(&c, &server, id).await["status"], "done");

    let escaped = esc(evil);
    for path in [format!("/submissions/{id}"), "/suites/tiny-2d".to_owned()] {
        let body = html_ok(&c, &server, &path).await;
        assert!(!body.contains(evil), "{path} has the raw method name");
        assert!(!body.contains("<img"), "{path} has raw user HTML");
        assert!(body.contains(&escaped), "{path} shows the escaped name: {body}");
    }

    // The form re-rendered with a refusal escapes what was typed, too.
    let fields = [("suite", "tiny-2d"), ("method", evil), ("token", "wrong")];
    let r = post_form(&c, &server, form(&fields, vec![1, 2, 3])).await;
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    assert!(!r.text().await.unwrap().contains(evil));

    // An error page escapes the path it names.
    let (status, _, body) = page(&c, &server, "/suites/%3Cscript%3Ealert(1)%3C%2Fscript%3E").await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    assert!(!body.contains(evil) && body.contains(&escaped), "{body}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unknown_things_are_error_pages() {
    let server = common::start().await;
    let c = client();
    for (path, status, words) in [
        ("/suites/nope", StatusCode::NOT_FOUND, "there is no suite"),
        ("/datasets/nope", StatusCode::NOT_FOUND, "there is no dataset"),
        ("/submissions/999999", StatusCode::NOT_FOUND, "there is no submission"),
        ("/submissions/abc", StatusCode::NOT_FOUND, "there is no submission"),
        ("/submissions/-1", StatusCode::NOT_FOUND, "there is no submission"),
        ("/no/such/page", StatusCode::NOT_FOUND, "there is no such page"),
        ("/suites/tiny-2d?metric=bogus", StatusCode::BAD_REQUEST, "unknown metric"),
    ] {
        let (got, ctype, body) = page(&c, &server, path).await;
        assert_eq!(got, status, "GET {path}: {body}");
        assert!(ctype.starts_with("text/html"), "GET {path}: {ctype}");
        assert!(body.contains(words), "GET {path}: {body}");
        assert!(body.contains(r#"href="/static/style.css""#), "error pages use the layout");
    }
    // The API keeps answering JSON for unknown routes.
    let r = c.get(server.url("/api/v1/nope")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    assert!(r.json::<serde_json::Value>().await.unwrap()["error"].is_string());
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_static_files_are_served() {
    let server = common::start().await;
    let (status, body) = raw_get(&server, "/static/style.css").await;
    assert_eq!(status, 200);
    assert!(String::from_utf8_lossy(&body).contains("table.leaderboard"));

    let db = std::fs::read(server.paths.data_dir.join("mapbench.db")).unwrap();
    assert!(db.starts_with(b"SQLite format 3"));
    let secret: Vec<Vec<u8>> = std::fs::read_dir(&server.paths.truth_dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    assert!(!secret.is_empty(), "the hidden folder has files to protect");

    for path in [
        "/static/../data/mapbench.db",
        "/static/%2e%2e/data/mapbench.db",
        "/static/%2e%2e/truth/tiny-a.truth.g2o",
        "/static/..%2ftruth/tiny-a.truth.g2o",
        "/static/%2e%2e%2f%2e%2e%2fCargo.toml",
        // Files that do exist next to static/ in the source tree.
        "/static/../Cargo.toml",
        "/static/%2e%2e/Cargo.toml",
        "/static/%2e%2e/server/Cargo.toml",
        "/static//etc/passwd",
    ] {
        let (status, body) = raw_get(&server, path).await;
        assert!(status == 404 || status == 400, "GET {path}: {status}");
        assert!(!contains(&body, b"SQLite format 3"), "GET {path} served the database");
        assert!(!contains(&body, b"[workspace]") && !contains(&body, b"[package]"), "GET {path} served a manifest");
        assert!(!contains(&body, b"VERTEX_"), "GET {path} served a g2o file");
        assert!(!contains(&body, b"root:"), "GET {path} served /etc/passwd");
        for s in &secret {
            assert!(!contains(&body, &s[..s.len().min(64)]), "GET {path} served a hidden file");
        }
    }
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pending_pages_refresh_and_failed_pages_say_why() {
    let server = common::start().await;
    let c = client();
    // Rows without a job: the worker leaves them in the state they are in.
    // Rows of the token's account, which its owner sees in any state.
    sqlx::query("INSERT INTO methods (account_id, name, created_at) SELECT account_id, 'Pending', 0 FROM tokens")
        .execute(&server.pool)
        .await
        .unwrap();
    let insert = |status: &'static str, error: Option<&'static str>| {
        sqlx::query_scalar::<_, i64>(
            "INSERT INTO submissions (suite_id, method, method_id, meta, status, error, created_at)
             VALUES ((SELECT id FROM suites WHERE slug = 'tiny-2d'), 'Pending', (SELECT id FROM methods), '{}', ?, ?, 0)
             RETURNING id",
        )
        .bind(status)
        .bind(error)
        .fetch_one(&server.pool)
    };
    let signin = common::sign_in_with_token(&c, &server, &server.token, "/").await;
    assert_eq!(signin.status(), StatusCode::SEE_OTHER);
    let cookie = session_cookie(&signin);
    let owner = Some(cookie.as_str());
    for status in ["queued", "running"] {
        let id = insert(status, None).await.unwrap();
        let body = html_ok_as(&c, &server, &format!("/submissions/{id}"), owner).await;
        assert!(body.contains(r#"<meta http-equiv="refresh" content="2">"#), "{status}: {body}");
        assert!(body.contains(&format!("This submission is {status}")) && body.contains("reloads every two"));
        assert!(!body.contains("Scores per dataset"));
    }
    let id = insert("failed", Some("dataset tiny-b: <vertex 7> is missing")).await.unwrap();
    let body = html_ok_as(&c, &server, &format!("/submissions/{id}"), owner).await;
    assert!(!body.contains("http-equiv"), "a failed submission does not refresh");
    assert!(body.contains("Scoring failed") && body.contains(&esc("dataset tiny-b: <vertex 7> is missing")), "{body}");
    assert!(body.contains(r#"<span class="status status-failed">failed</span>"#));
    assert!(body.contains("1970-01-01 00:00:00 UTC"), "the submission time is shown");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn leaderboard_pages_are_kept_until_the_revision_moves() {
    let server = common::start().await;
    let c = client();
    let first = html_ok(&c, &server, "/suites/tiny-2d").await;
    assert_eq!(html_ok(&c, &server, "/suites/tiny-2d").await, first, "the kept page");
    let before = mapbench::db::revision(&server.db).await.unwrap();

    // A scored submission moves the revision: the page shows it.
    let zip = zip_of(&solved(&server, &["tiny-a", "tiny-b"]));
    let meta = serde_json::json!({"suite": "tiny-2d", "method": "Kept GN"});
    let r = common::post_submission(&c, &server, Some(&server.token), meta, zip.clone(), "r.zip").await;
    let id = r.json::<serde_json::Value>().await.unwrap()["id"].as_i64().unwrap();
    common::wait_scored(&c, &server, id).await;
    assert!(mapbench::db::revision(&server.db).await.unwrap() > before);
    assert!(html_ok(&c, &server, "/suites/tiny-2d").await.contains("Kept GN"));

    // A signed-in owner's page is made for them, never kept for anybody else.
    let meta = serde_json::json!({"suite": "tiny-2d", "method": "Mine only", "publish": false});
    let r = common::post_submission(&c, &server, Some(&server.token), meta, zip, "r.zip").await;
    let id = r.json::<serde_json::Value>().await.unwrap()["id"].as_i64().unwrap();
    common::wait_scored(&c, &server, id).await;
    let anybody = html_ok(&c, &server, "/suites/tiny-2d").await;
    let mine = c.get(server.url("/suites/tiny-2d")).bearer_auth(&server.token).send().await.unwrap();
    assert!(mine.text().await.unwrap().contains("Mine only"));
    assert!(!anybody.contains("Mine only"));
    assert!(!html_ok(&c, &server, "/suites/tiny-2d").await.contains("Mine only"));

    // A change made in this process, straight in the database through a pool
    // that `db::open` made, shows at once (its commit hook counted it).
    sqlx::query("UPDATE suites SET name = 'Renamed suite' WHERE slug = 'tiny-2d'").execute(&server.pool).await.unwrap();
    assert!(html_ok(&c, &server, "/suites/tiny-2d").await.contains("Renamed suite"));

    // Another process's change (here: a connection without the hook) shows
    // once the kept revision is older than the poll.
    let options = sqlx::sqlite::SqliteConnectOptions::new().filename(server.paths.data_dir.join("mapbench.db"));
    let other = sqlx::SqlitePool::connect_with(options).await.unwrap();
    assert!(html_ok(&c, &server, "/suites/tiny-2d").await.contains("Renamed suite"), "kept again");
    sqlx::query("UPDATE suites SET name = 'Renamed elsewhere' WHERE slug = 'tiny-2d'").execute(&other).await.unwrap();
    let changed = std::time::Instant::now();
    while !html_ok(&c, &server, "/suites/tiny-2d").await.contains("Renamed elsewhere") {
        assert!(changed.elapsed() < Duration::from_secs(5), "another process's change never showed");
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    other.close().await;
    server.stop().await;
}

/// What crawlers and browsers ask of every site: robots.txt (every page but the
/// API's and the host's), the icon each page links, and a description per page.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robots_icon_and_descriptions_are_there() {
    let s = common::start().await;
    let c = client();
    let (status, kind, robots) = page(&c, &s, "/robots.txt").await;
    assert_eq!((status, kind.as_str()), (StatusCode::OK, "text/plain; charset=utf-8"));
    assert_eq!(robots, "User-agent: *\nDisallow: /api/\nDisallow: /admin\nAllow: /\n");
    let home = html_ok(&c, &s, "/").await;
    assert!(home.contains(r#"<link rel="icon" href="/static/icon.svg" type="image/svg+xml">"#), "{home}");
    let (status, kind, icon) = page(&c, &s, "/static/icon.svg").await;
    assert_eq!((status, kind.as_str()), (StatusCode::OK, "image/svg+xml"));
    assert!(icon.starts_with("<svg "));
    // Each page says what it is in its own words (search engines show them).
    let board = html_ok(&c, &s, "/suites/tiny-2d").await;
    assert!(board.contains(r#"<meta name="description" content="The "#) && board.contains("leaderboard of mapbench"));
    let dataset = html_ok(&c, &s, "/datasets/tiny-a").await;
    assert!(dataset.contains(r#"<meta name="description" content="The mapbench dataset tiny-a: "#), "{dataset}");
    s.stop().await;
}
