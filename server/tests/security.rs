//! The security review's findings (issue 17, section 5), each against a real
//! server on 127.0.0.1: bounded password hashing and throttled sign-ins,
//! uploads that hold no slot before their uploader is known, deadlines for
//! slow headers, bodies and idle connections, no login CSRF, API writes by
//! token only, sign-in redirects to this site only, CSV cells that are no
//! formulas, sessions that end with their token and can be ended, names
//! compared case-folded, NUL and bidirectional controls refused, sign-up
//! modes, uploads bounded while they are read, the client behind a trusted
//! proxy, and the headers that let a browser defend the pages.

#![allow(clippy::unwrap_used, clippy::panic)]

mod common;

use std::time::{Duration, Instant};

use common::{ServerOptions, TestServer, csrf_in, open_form, set_cookie, sign_in_with_token, zip_of};
use mapbench::http::connections::Timeouts;
use reqwest::StatusCode;
use serde_json::json;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

fn client() -> reqwest::Client {
    reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap()
}

const PASSWORD: &str = "a long enough password";

/// Signs up `name`; returns the response (a redirect with the session cookie, or the refusal).
async fn sign_up(c: &reqwest::Client, s: &TestServer, name: &str) -> reqwest::Response {
    let (browser, csrf) = open_form(c, s, "/signup").await;
    let fields = [("csrf", csrf.as_str()), ("name", name), ("password", PASSWORD), ("password_again", PASSWORD)];
    c.post(s.url("/signup")).header("cookie", browser).form(&fields).send().await.unwrap()
}

/// Signs in with a name and password; returns the response.
async fn sign_in(c: &reqwest::Client, s: &TestServer, name: &str, password: &str) -> reqwest::Response {
    let (browser, csrf) = open_form(c, s, "/signin").await;
    let fields = [("csrf", csrf.as_str()), ("name", name), ("password", password), ("next", "/account")];
    c.post(s.url("/signin")).header("cookie", browser).form(&fields).send().await.unwrap()
}

/// The tests that measure this process's memory run alone (they take it for
/// writing); the others share it.
static MEMORY: tokio::sync::RwLock<()> = tokio::sync::RwLock::const_new(());

/// This process's resident memory, in bytes.
fn rss() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap() * 1024
}

/// Samples this process's resident memory every 5 ms while `work` runs; returns its result and the peak growth.
async fn peak_growth<T>(work: impl Future<Output = T>) -> (T, u64) {
    let before = rss();
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let sampler = {
        let done = done.clone();
        tokio::spawn(async move {
            let mut peak = 0;
            while !done.load(std::sync::atomic::Ordering::Relaxed) {
                peak = peak.max(rss());
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            peak
        })
    };
    let out = work.await;
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    let peak = sampler.await.unwrap().max(rss());
    (out, peak.saturating_sub(before))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn sign_ins_hash_few_passwords_at_once_and_failures_are_throttled() {
    let _memory = MEMORY.write().await;
    let s = common::start_opts(ServerOptions { password_slots: Some(2), ..Default::default() }).await;
    let c = client();
    assert_eq!(sign_up(&c, &s, "ada").await.status(), StatusCode::SEE_OTHER);
    // One account's failures: after five, each try must wait longer (429 with Retry-After), before any hashing.
    let mut throttled = None;
    for k in 0..8 {
        let r = sign_in(&c, &s, "ADA", "not the password").await;
        if r.status() == StatusCode::TOO_MANY_REQUESTS {
            throttled = Some((k, r.headers()["retry-after"].to_str().unwrap().to_owned()));
            break;
        }
        assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    }
    let (k, wait) = throttled.expect("a 429 after a few failures");
    assert_eq!(k, 5, "five failures are free");
    assert!(wait.parse::<u64>().unwrap() >= 1, "{wait}");
    // The right password waits too, until the delay has passed.
    assert_eq!(sign_in(&c, &s, "ada", PASSWORD).await.status(), StatusCode::TOO_MANY_REQUESTS);
    tokio::time::sleep(Duration::from_millis(2100)).await;
    let r = sign_in(&c, &s, "ada", PASSWORD).await;
    assert_eq!(r.status(), StatusCode::SEE_OTHER, "after the delay");
    // Then 48 wrong passwords at once from one client, for 16 accounts
    // (the client's failures are throttled too, past 20: 429 or a hash).
    // argon2 holds 19 MiB a hash: 48 at once would be 900 MiB; two at a time are 38.
    let (statuses, growth) = peak_growth(async {
        let tasks: Vec<_> = (0..48)
            .map(|k| {
                let (c, url, name) = (c.clone(), s.url(""), format!("name{}", k % 16));
                tokio::spawn(async move {
                    let r = c.get(format!("{url}/signin")).send().await.unwrap();
                    let cookie = set_cookie(&r, "mapbench_browser").unwrap();
                    let csrf = csrf_in(&r.text().await.unwrap());
                    let fields = [("csrf", csrf.as_str()), ("name", name.as_str()), ("password", "wrong password!")];
                    let r =
                        c.post(format!("{url}/signin")).header("cookie", cookie).form(&fields).send().await.unwrap();
                    (r.status(), r.headers().get("retry-after").is_some())
                })
            })
            .collect();
        let mut out = Vec::new();
        for t in tasks {
            out.push(t.await.unwrap());
        }
        out
    })
    .await;
    for (status, retry_after) in &statuses {
        assert!(
            [StatusCode::UNAUTHORIZED, StatusCode::SERVICE_UNAVAILABLE, StatusCode::TOO_MANY_REQUESTS].contains(status),
            "{status}"
        );
        assert_eq!(*retry_after, *status != StatusCode::UNAUTHORIZED, "Retry-After on 503 and 429 only");
    }
    // Two at a time, as the server says on /metrics; and the memory shows it
    // (48 hashes at once would need 912 MiB; freed arenas may stay resident).
    let metrics = c.get(s.url("/metrics")).send().await.unwrap().text().await.unwrap();
    assert!(metrics.contains("mapbench_password_hashes_most_at_once 2\n"), "{metrics}");
    assert!(metrics.contains("mapbench_password_hashes_running 0\n"), "{metrics}");
    assert!(growth < 700 << 20, "the server grew by {} MiB for 48 sign-ins at once", growth >> 20);

    s.stop().await;
}

/// A raw connection that has sent a POST's headers and the start of its body.
async fn slow_post(s: &TestServer, path: &str, cookie: &str) -> tokio::net::TcpStream {
    let mut tcp = tokio::net::TcpStream::connect(s.addr()).await.unwrap();
    let head = format!(
        "POST {path} HTTP/1.1\r\nHost: {}\r\nContent-Type: multipart/form-data; boundary=XyZ\r\n\
         Content-Length: 10000000\r\nCookie: {cookie}\r\n\r\n--XyZ\r\nContent-Disposition: form-data; name=\"method\"\r\n\r\n",
        s.addr()
    );
    tcp.write_all(head.as_bytes()).await.unwrap();
    tcp
}

/// Whether the server ends `tcp` within `within` while we write a byte every 200 ms.
async fn closed_while_trickling(tcp: &mut tokio::net::TcpStream, within: Duration) -> Option<Duration> {
    let start = Instant::now();
    let mut buf = [0u8; 4096];
    while start.elapsed() < within {
        if tcp.write_all(b"x").await.is_err() {
            return Some(start.elapsed());
        }
        match tokio::time::timeout(Duration::from_millis(200), tcp.read(&mut buf)).await {
            Ok(Ok(0) | Err(_)) => return Some(start.elapsed()),
            // An answer (408): the server is done with this request; it closes next.
            Ok(Ok(_)) => {}
            Err(_) => {}
        }
    }
    None
}

fn slow_client_timeouts() -> Timeouts {
    Timeouts {
        headers: Duration::from_secs(2),
        body_grace: Duration::from_secs(2),
        body_min_rate: 64 << 10,
        body_max: Duration::from_secs(60),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn slow_anonymous_forms_hold_no_upload_slot_and_are_cut_off() {
    let _memory = MEMORY.read().await;
    let s = common::start_opts(ServerOptions { timeouts: slow_client_timeouts(), ..Default::default() }).await;
    let c = client();
    // Two anonymous browsers post the form a byte at a time: the two upload slots stay free.
    let (browser, _) = open_form(&c, &s, "/submit").await;
    let mut slow = Vec::new();
    for _ in 0..2 {
        slow.push(slow_post(&s, "/submit", &browser).await);
    }
    let trickle: Vec<_> = slow
        .into_iter()
        .map(|mut tcp| tokio::spawn(async move { closed_while_trickling(&mut tcp, Duration::from_secs(20)).await }))
        .collect();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let started = Instant::now();
    let meta = json!({ "suite": "solo", "method": "while others trickle" });
    let posterior = s.file("solo-a").solved().into_bytes();
    let r = common::post_submission(&c, &s, Some(&s.token), meta, posterior, "solo-a.g2o").await;
    assert_eq!(r.status(), StatusCode::ACCEPTED, "{}", r.text().await.unwrap());
    assert!(started.elapsed() < Duration::from_secs(5), "the upload waited {:?} for a slot", started.elapsed());
    // And the trickling connections are ended: 2 s of grace, then 64 KiB/s.
    for t in trickle {
        let closed = t.await.unwrap().expect("the server ends a body at a byte every 200 ms");
        assert!(closed < Duration::from_secs(8), "ended after {closed:?}");
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_headers_and_idle_connections_are_closed() {
    let _memory = MEMORY.read().await;
    let s = common::start_opts(ServerOptions { timeouts: slow_client_timeouts(), ..Default::default() }).await;
    // One header line every 500 ms: closed at the 2 s header deadline, not after 20 lines.
    let mut tcp = tokio::net::TcpStream::connect(s.addr()).await.unwrap();
    tcp.write_all(b"GET /api/v1/healthz HTTP/1.1\r\nHost: x\r\n").await.unwrap();
    let start = Instant::now();
    let mut closed = None;
    let mut buf = [0u8; 1024];
    for k in 0..20 {
        if tcp.write_all(format!("X-Slow-{k}: 1\r\n").as_bytes()).await.is_err() {
            closed = Some(start.elapsed());
            break;
        }
        if let Ok(Ok(0) | Err(_)) = tokio::time::timeout(Duration::from_millis(500), tcp.read(&mut buf)).await {
            closed = Some(start.elapsed());
            break;
        }
    }
    let closed = closed.expect("the server closes a connection whose headers trickle");
    assert!(closed < Duration::from_secs(5), "closed after {closed:?}");

    // A kept-alive connection that sends nothing more is closed at the same deadline.
    let mut tcp = tokio::net::TcpStream::connect(s.addr()).await.unwrap();
    tcp.write_all(b"GET /api/v1/healthz HTTP/1.1\r\nHost: x\r\n\r\n").await.unwrap();
    let n = tcp.read(&mut buf).await.unwrap();
    assert!(String::from_utf8_lossy(&buf[..n]).starts_with("HTTP/1.1 200"));
    let start = Instant::now();
    let end = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            match tcp.read(&mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(_) => {}
            }
        }
    })
    .await;
    assert!(end.is_ok(), "an idle connection stays open past 10 s");
    assert!(start.elapsed() < Duration::from_secs(5), "closed after {:?}", start.elapsed());
    s.stop().await;
}

/// The web form with `fields`, posted with `cookie` (may be empty).
async fn post_submit_form(
    c: &reqwest::Client,
    s: &TestServer,
    cookie: &str,
    fields: &[(&str, &str)],
) -> reqwest::Response {
    let mut form = reqwest::multipart::Form::new();
    for (k, v) in fields {
        form = form.text(k.to_string(), v.to_string());
    }
    let posterior = s.file("solo-a").solved().into_bytes();
    form = form.part("archive", reqwest::multipart::Part::bytes(posterior).file_name("solo-a.g2o"));
    let mut req = c.post(s.url("/submit")).multipart(form);
    if !cookie.is_empty() {
        req = req.header("cookie", cookie);
    }
    req.send().await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_login_csrf_and_the_api_writes_take_tokens_only() {
    let _memory = MEMORY.read().await;
    let s = common::start().await;
    let c = client();
    let submissions =
        || async { sqlx::query_scalar::<_, i64>("SELECT count(*) FROM submissions").fetch_one(&s.pool).await.unwrap() };
    let before = submissions().await;
    // Another site's form with the attacker's token: no CSRF value, so no upload and no session.
    let token_form = [("suite", "solo"), ("method", "planted"), ("token", s.token.as_str())];
    let r = post_submit_form(&c, &s, "", &token_form).await;
    assert_eq!(r.status(), StatusCode::FORBIDDEN);
    assert_eq!(set_cookie(&r, "mapbench_session"), None, "the browser is not signed in");
    assert_eq!(submissions().await, before);
    // The same with the Origin of another port of this host.
    let (browser, csrf) = open_form(&c, &s, "/submit").await;
    let with_csrf = [("csrf", csrf.as_str()), ("suite", "solo"), ("method", "mine"), ("token", s.token.as_str())];
    let r = c
        .post(s.url("/submit"))
        .header("cookie", &browser)
        .header("origin", "http://127.0.0.1:1")
        .multipart(reqwest::multipart::Form::new().text("csrf", csrf.clone()))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN, "another origin");
    // The browser's own form with its CSRF value and a token works, and signs it in.
    let r = post_submit_form(&c, &s, &browser, &with_csrf).await;
    assert_eq!(r.status(), StatusCode::SEE_OTHER, "{}", r.text().await.unwrap());
    let session = set_cookie(&r, "mapbench_session").expect("signed in as the token's account");

    // Signed in as "tests", a form with another account's token is refused, not a switch of accounts.
    let other = common::token_for(&s, "mallory").await;
    let page = c.get(s.url("/submit")).header("cookie", &session).send().await.unwrap().text().await.unwrap();
    let csrf = csrf_in(&page);
    let switch = [("csrf", csrf.as_str()), ("suite", "solo"), ("method", "switch"), ("token", other.as_str())];
    let r = post_submit_form(&c, &s, &session, &switch).await;
    assert_eq!(r.status(), StatusCode::FORBIDDEN);
    assert!(r.text().await.unwrap().contains("signed in as"));

    // The API's writes ignore the session cookie: 401, whatever the Origin.
    let id: i64 = sqlx::query_scalar("SELECT max(id) FROM submissions").fetch_one(&s.pool).await.unwrap();
    mapbench::db::set_admin(&s.db, "tests", true).await.unwrap();
    for (method, path) in [
        ("POST", format!("/api/v1/submissions/{id}/withdraw")),
        ("POST", format!("/api/v1/submissions/{id}/publish")),
        ("POST", "/api/v1/tokens".to_owned()),
        ("POST", format!("/api/v1/admin/submissions/{id}/hide")),
        ("DELETE", format!("/api/v1/admin/submissions/{id}")),
    ] {
        for origin in [None, Some("http://127.0.0.1:1"), Some(s.base.as_str())] {
            let mut req = c.request(method.parse().unwrap(), s.url(&path)).header("cookie", &session);
            if let Some(o) = origin {
                req = req.header("origin", o);
            }
            let r = req.header("content-type", "application/json").body("{}").send().await.unwrap();
            assert_eq!(r.status(), StatusCode::UNAUTHORIZED, "{method} {path} from {origin:?}");
        }
    }
    assert!(
        sqlx::query_scalar::<_, Option<i64>>("SELECT hidden_at FROM submissions WHERE id = $1")
            .bind(id)
            .fetch_one(&s.pool)
            .await
            .unwrap()
            .is_none()
    );
    // Reads still see the session's account; the token still writes.
    let r = c.get(s.url("/api/v1/tokens")).header("cookie", &session).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let r = c.post(s.url(&format!("/api/v1/submissions/{id}/withdraw"))).bearer_auth(&s.token).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    // A JSON body is not read before the token is checked: 401, not 422.
    let r = c.post(s.url("/api/v1/tokens")).header("content-type", "application/json").body("[not json").send().await;
    assert_eq!(r.unwrap().status(), StatusCode::UNAUTHORIZED);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sign_in_returns_to_this_site_only() {
    let _memory = MEMORY.read().await;
    let s = common::start().await;
    let c = client();
    for next in ["/\t/evil.example/x", "/\n/evil.example", "/caf\u{e9}", "/a\r\nSet-Cookie: x=y", "//evil.example"] {
        let r = sign_in_with_token(&c, &s, &s.token, next).await;
        assert_eq!(r.status(), StatusCode::SEE_OTHER, "{next:?}");
        assert_eq!(r.headers()["location"], "/", "{next:?}");
    }
    let page = c.get(s.url("/signin?next=/%09/evil.example/")).send().await.unwrap().text().await.unwrap();
    assert!(page.contains(r#"name="next" value="/""#), "{page}");
    let r = sign_in_with_token(&c, &s, &s.token, "/suites/solo?metric=chi2").await;
    assert_eq!(r.headers()["location"], "/suites/solo?metric=chi2");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_csv_export_writes_no_formula() {
    let _memory = MEMORY.read().await;
    let s = common::start().await;
    let c = client();
    let meta = json!({ "suite": "solo", "method": "=HYPERLINK(\"http://evil.example\",\"x\")" });
    let r =
        common::post_submission(&c, &s, Some(&s.token), meta, s.file("solo-a").solved().into_bytes(), "a.g2o").await;
    let id = r.json::<serde_json::Value>().await.unwrap()["id"].as_i64().unwrap();
    assert_eq!(common::wait_scored(&c, &s, id).await["status"], "done");
    let csv = c.get(s.url("/api/v1/suites/solo/leaderboard?format=csv")).send().await.unwrap().text().await.unwrap();
    let row = csv.lines().find(|l| l.contains("HYPERLINK")).unwrap();
    assert!(row.contains(r#""'=HYPERLINK(""http://evil.example"",""x"")""#), "{row}");
    assert!(!csv.lines().any(|l| l.split(',').any(|cell| cell.starts_with('='))), "{csv}");
    // An empty ?format= is the JSON the document allows.
    let r = c.get(s.url("/api/v1/suites/solo/leaderboard?format=")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert!(r.headers()["content-type"].to_str().unwrap().starts_with("application/json"));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sessions_end_with_their_token_and_from_the_account_page() {
    let _memory = MEMORY.read().await;
    let s = common::start().await;
    let c = client();
    let made: serde_json::Value = c
        .post(s.url("/api/v1/tokens"))
        .bearer_auth(&s.token)
        .json(&json!({ "label": "laptop" }))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let laptop = made["token"].as_str().unwrap().to_owned();
    let r = sign_in_with_token(&c, &s, &laptop, "/account").await;
    let session = set_cookie(&r, "mapbench_session").unwrap();
    let account = c.get(s.url("/account")).header("cookie", &session).send().await.unwrap().text().await.unwrap();
    assert!(account.contains("(laptop)") && account.contains("this browser"), "{account}");
    // Revoking the token ends the session it opened (it could mint new tokens otherwise).
    let tokens: serde_json::Value =
        c.get(s.url("/api/v1/tokens")).bearer_auth(&s.token).send().await.unwrap().json().await.unwrap();
    let laptop_id =
        tokens["tokens"].as_array().unwrap().iter().find(|t| t["label"] == "laptop").unwrap()["id"].as_i64().unwrap();
    let r = c.delete(s.url(&format!("/api/v1/tokens/{laptop_id}"))).bearer_auth(&s.token).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let r = c.get(s.url("/account")).header("cookie", &session).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::SEE_OTHER, "the session ended with its token");
    let (browser, csrf) = open_form(&c, &s, "/signin").await;
    let r = c
        .post(s.url("/account/tokens"))
        .header("cookie", format!("{session}; {browser}"))
        .form(&[("csrf", csrf.as_str()), ("label", "more")])
        .send()
        .await
        .unwrap();
    assert_ne!(r.status(), StatusCode::OK, "no new token from the ended session");

    // Two password sessions: one ends the other from /account.
    assert_eq!(sign_up(&c, &s, "carol").await.status(), StatusCode::SEE_OTHER);
    let first = set_cookie(&sign_in(&c, &s, "carol", PASSWORD).await, "mapbench_session").unwrap();
    let second = set_cookie(&sign_in(&c, &s, "carol", PASSWORD).await, "mapbench_session").unwrap();
    let page = c.get(s.url("/account")).header("cookie", &second).send().await.unwrap().text().await.unwrap();
    let key_of = |cookie: &str| {
        use sha2::Digest as _;
        let secret = cookie.split_once('=').unwrap().1;
        hex::encode(sha2::Sha256::digest(format!("session:{secret}").as_bytes()))[..16].to_owned()
    };
    let action = format!("/account/sessions/{}/end", key_of(&first));
    assert!(page.contains(&action), "{page}");
    let r = c.post(s.url(&action)).header("cookie", &second).form(&[("csrf", csrf_in(&page))]).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::SEE_OTHER);
    assert_eq!(c.get(s.url("/account")).header("cookie", &first).send().await.unwrap().status(), StatusCode::SEE_OTHER);
    assert_eq!(c.get(s.url("/account")).header("cookie", &second).send().await.unwrap().status(), StatusCode::OK);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn names_fold_case_and_texts_refuse_bidi_controls_and_nul() {
    let _memory = MEMORY.read().await;
    let s = common::start().await;
    let c = client();
    assert_eq!(sign_up(&c, &s, "Alice").await.status(), StatusCode::SEE_OTHER);
    let r = sign_up(&c, &s, "alice").await;
    assert_eq!(r.status(), StatusCode::CONFLICT);
    assert_eq!(sign_in(&c, &s, "ALICE", PASSWORD).await.status(), StatusCode::SEE_OTHER, "case-folded");
    let alice: mapbench::model::AccountId =
        sqlx::query_scalar("SELECT id FROM accounts WHERE name = 'Alice'").fetch_one(&s.pool).await.unwrap();
    let token = mapbench::app::tokens::create(&s.db, "aLiCe").await.unwrap();
    let caller = mapbench::app::tokens::verify(&s.db, &token).await.unwrap().unwrap();
    assert_eq!(caller.account_id, alice, "token create --name finds the account case-folded");

    for (method, what) in [("gn\u{202E}txt.exe", "U+202E"), ("a\u{2067}b", "U+2067"), ("nul\u{0}x", "NUL")] {
        let meta = json!({ "suite": "solo", "method": method });
        let r = common::post_submission(&c, &s, Some(&s.token), meta, s.file("solo-a").solved().into_bytes(), "a.g2o")
            .await;
        assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY, "{method:?}");
        assert!(r.text().await.unwrap().contains(what), "{method:?}");
    }
    let meta = json!({ "suite": "solo", "method": "ok", "hardware": { "cpu": "x\u{202E}y" } });
    let r =
        common::post_submission(&c, &s, Some(&s.token), meta, s.file("solo-a").solved().into_bytes(), "a.g2o").await;
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY, "in the hardware too");
    for path in ["/suites/%00", "/api/v1/suites/solo%00", "/api/v1/suites?metric=%00"] {
        let r = c.get(s.url(path)).send().await.unwrap();
        assert_eq!(r.status(), StatusCode::BAD_REQUEST, "{path}");
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sign_up_can_need_approval_or_be_closed() {
    let _memory = MEMORY.read().await;
    let s =
        common::start_opts(ServerOptions { signup: mapbench::app::accounts::Signup::Approve, ..Default::default() })
            .await;
    let c = client();
    let form = c.get(s.url("/signup")).send().await.unwrap().text().await.unwrap();
    assert!(form.contains("approves each new account"), "{form}");
    let r = sign_up(&c, &s, "newbie").await;
    assert_eq!(r.status(), StatusCode::SEE_OTHER);
    let session = set_cookie(&r, "mapbench_session").unwrap();
    let account = c.get(s.url("/account")).header("cookie", &session).send().await.unwrap().text().await.unwrap();
    assert!(account.contains("awaits an admin"), "{account}");
    let (newbie, _) = mapbench::db::account_by_name(&s.db, "newbie").await.unwrap().unwrap();
    let token = mapbench::app::tokens::create_for(&s.db, &newbie, "t").await.unwrap();
    let upload = || {
        let meta = json!({ "suite": "solo", "method": "fresh" });
        common::post_submission(&c, &s, Some(&token), meta, s.file("solo-a").solved().into_bytes(), "a.g2o")
    };
    let r = upload().await;
    assert_eq!(r.status(), StatusCode::FORBIDDEN);
    assert!(r.text().await.unwrap().contains("awaits an admin's approval"));
    // An admin approves it on /admin.
    mapbench::db::set_admin(&s.db, "tests", true).await.unwrap();
    let admin = set_cookie(&sign_in_with_token(&c, &s, &s.token, "/admin").await, "mapbench_session").unwrap();
    let page = c.get(s.url("/admin")).header("cookie", &admin).send().await.unwrap().text().await.unwrap();
    assert!(page.contains("/admin/accounts/newbie/approve"), "{page}");
    let r = c
        .post(s.url("/admin/accounts/newbie/approve"))
        .header("cookie", &admin)
        .form(&[("csrf", csrf_in(&page))])
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::SEE_OTHER);
    assert_eq!(upload().await.status(), StatusCode::ACCEPTED);
    s.stop().await;

    let s = common::start_opts(ServerOptions { signup: mapbench::app::accounts::Signup::Closed, ..Default::default() })
        .await;
    let r = c.get(s.url("/signup")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN);
    assert!(r.text().await.unwrap().contains("takes no sign-ups"));
    // The form is not shown; a post made anyway (with a browser's CSRF value) is refused.
    let (browser, csrf) = open_form(&c, &s, "/signin").await;
    let fields = [("csrf", csrf.as_str()), ("name", "nobody"), ("password", PASSWORD), ("password_again", PASSWORD)];
    let r = c.post(s.url("/signup")).header("cookie", browser).form(&fields).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    assert!(mapbench::db::account_by_name(&s.db, "nobody").await.unwrap().is_none());
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn uploads_are_bounded_while_they_are_read() {
    let _memory = MEMORY.write().await;
    let s = common::start().await;
    let c = client();
    // A tar.gz of a few hundred KiB whose GNU long name claims 300 MiB: refused by its header.
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    {
        use std::io::Write as _;
        let mut h = tar::Header::new_gnu();
        h.set_entry_type(tar::EntryType::GNULongName);
        h.set_size(300 << 20);
        h.set_cksum();
        gz.write_all(h.as_bytes()).unwrap();
        let zeros = vec![b'a'; 1 << 20];
        for _ in 0..300 {
            gz.write_all(&zeros).unwrap();
        }
    }
    let archive = gz.finish().unwrap();
    assert!(archive.len() < 2 << 20, "{}", archive.len());
    let (r, growth) = peak_growth(async {
        let meta = json!({ "suite": "solo", "method": "long name" });
        common::post_submission(&c, &s, Some(&s.token), meta, archive, "a.tar.gz").await
    })
    .await;
    assert_eq!(r.status(), StatusCode::BAD_REQUEST);
    assert!(r.text().await.unwrap().contains("a long name or PAX record"));
    assert!(growth < 150 << 20, "the server grew by {} MiB", growth >> 20);

    // A posterior with more vertices than its problem is refused at the first one over.
    let mut posterior = s.file("solo-a").solved();
    for k in 0..100_000 {
        posterior.push_str(&format!("VERTEX_SE2 {} 0 0 0\n", 1_000_000 + k));
    }
    let meta = json!({ "suite": "solo", "method": "too many" });
    let r = common::post_submission(
        &c,
        &s,
        Some(&s.token),
        meta,
        zip_of(&[("solo-a.g2o".into(), posterior.into_bytes())]),
        "a.zip",
    )
    .await;
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let body = r.text().await.unwrap();
    assert!(body.contains("more vertices than the problem has (50)"), "{body}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_trusted_proxy_names_the_client() {
    let _memory = MEMORY.read().await;
    let trusted = mapbench::http::client::TrustedProxies::parse(&["127.0.0.1"]).unwrap();
    let s = common::start_opts(ServerOptions { rate_limit: 5, trusted_proxies: trusted, ..Default::default() }).await;
    let c = client();
    let until_refused = |xff: &'static str| {
        let (c, url) = (c.clone(), s.url("/api/v1/suites"));
        async move {
            for k in 0..40 {
                let r = c.get(&url).header("x-forwarded-for", xff).send().await.unwrap();
                if r.status() == StatusCode::TOO_MANY_REQUESTS {
                    let text = r.text().await.unwrap();
                    assert!(text.contains(xff), "the message names the client: {text}");
                    return k;
                }
            }
            panic!("no 429 for {xff}");
        }
    };
    assert!(until_refused("198.51.100.1").await >= 10);
    let r = c.get(s.url("/api/v1/suites")).header("x-forwarded-for", "198.51.100.2").send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK, "another client behind the same proxy has its own bucket");
    s.stop().await;

    // Without --trusted-proxy the header is the client's word, and ignored.
    let s = common::start_opts(ServerOptions { rate_limit: 5, ..Default::default() }).await;
    let mut refused = false;
    for k in 0..40 {
        let r = c.get(s.url("/api/v1/suites")).header("x-forwarded-for", format!("203.0.113.{k}")).send().await;
        if r.unwrap().status() == StatusCode::TOO_MANY_REQUESTS {
            refused = true;
            break;
        }
    }
    assert!(refused, "a forged X-Forwarded-For does not escape the limit");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_answer_carries_the_browser_defences() {
    let _memory = MEMORY.read().await;
    let s = common::start().await;
    let c = client();
    for path in ["/", "/suites/solo", "/signin", "/api/v1/suites", "/static/style.css", "/no-such-page"] {
        let r = c.get(s.url(path)).send().await.unwrap();
        let h = r.headers();
        let csp = h["content-security-policy"].to_str().unwrap();
        assert!(csp.contains("default-src 'none'") && csp.contains("frame-ancestors 'none'"), "{path}: {csp}");
        assert!(!csp.contains("script-src"), "no script is allowed: {csp}");
        assert_eq!(h["x-content-type-options"], "nosniff", "{path}");
        assert_eq!(h["referrer-policy"], "same-origin", "{path}");
        assert_eq!(h["x-frame-options"], "DENY", "{path}");
        assert!(h.get("strict-transport-security").is_none(), "no HSTS over plain HTTP");
    }
    s.stop().await;
    let s = common::start_opts(ServerOptions { secure_cookies: true, ..Default::default() }).await;
    let r = c.get(s.url("/")).send().await.unwrap();
    assert_eq!(r.headers()["strict-transport-security"], "max-age=31536000");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn text_is_compressed_and_boards_and_files_revalidate() {
    let _memory = MEMORY.read().await;
    let s = common::start().await;
    let c = client();
    for path in ["/", "/suites/tiny-2d", "/api/v1/suites", "/api/v1/suites/tiny-2d/leaderboard?format=csv"] {
        let r = c.get(s.url(path)).header("accept-encoding", "gzip").send().await.unwrap();
        assert_eq!(r.headers().get("content-encoding").map(|v| v.to_str().unwrap()), Some("gzip"), "{path}");
        let plain = c.get(s.url(path)).send().await.unwrap();
        assert!(plain.headers().get("content-encoding").is_none(), "{path}: plain unless asked");
    }
    // A kept leaderboard page is compressed once, when it is kept: served
    // again from the cache, compressed or not, it is the same page.
    let plain = c.get(s.url("/suites/tiny-2d")).send().await.unwrap().text().await.unwrap();
    for accept in ["gzip", "br;q=1, gzip;q=0.5", "*"] {
        let r = c.get(s.url("/suites/tiny-2d")).header("accept-encoding", accept).send().await.unwrap();
        assert_eq!(r.headers()["content-encoding"], "gzip", "{accept}");
        assert_eq!(r.headers()["vary"], "accept-encoding");
        let bytes = r.bytes().await.unwrap();
        let mut html = String::new();
        std::io::Read::read_to_string(&mut flate2::read::GzDecoder::new(&bytes[..]), &mut html).unwrap();
        assert_eq!(html, plain, "{accept}");
    }
    let refused = c.get(s.url("/suites/tiny-2d")).header("accept-encoding", "gzip;q=0").send().await.unwrap();
    assert!(refused.headers().get("content-encoding").is_none(), "gzip;q=0 refuses gzip");
    // The leaderboard's JSON and CSV: an ETag per revision, 304 while it holds.
    let board = "/api/v1/suites/solo/leaderboard";
    let r = c.get(s.url(board)).send().await.unwrap();
    let etag = r.headers()["etag"].to_str().unwrap().to_owned();
    assert!(etag.starts_with("W/\""), "{etag}");
    assert_eq!(r.headers()["cache-control"], "public, no-cache");
    let again = c.get(s.url(board)).header("if-none-match", &etag).send().await.unwrap();
    assert_eq!(again.status(), StatusCode::NOT_MODIFIED);
    assert_eq!(again.headers()["etag"].to_str().unwrap(), etag);
    let csv = c.get(s.url(&format!("{board}?format=csv"))).header("if-none-match", &etag).send().await.unwrap();
    assert_eq!(csv.status(), StatusCode::OK, "the CSV is another representation");
    let mine = c.get(s.url(board)).bearer_auth(&s.token).header("if-none-match", &etag).send().await.unwrap();
    assert_eq!(mine.status(), StatusCode::OK, "a signed-in viewer's board is another");
    assert_eq!(mine.headers()["cache-control"], "private, no-cache");
    // A new score moves the revision: the old tag no longer matches.
    let meta = json!({ "suite": "solo", "method": "moves the board" });
    let r =
        common::post_submission(&c, &s, Some(&s.token), meta, s.file("solo-a").solved().into_bytes(), "a.g2o").await;
    let id = r.json::<serde_json::Value>().await.unwrap()["id"].as_i64().unwrap();
    common::wait_scored(&c, &s, id).await;
    let moved = c.get(s.url(board)).header("if-none-match", &etag).send().await.unwrap();
    assert_eq!(moved.status(), StatusCode::OK);
    assert_ne!(moved.headers()["etag"].to_str().unwrap(), etag);
    assert!(moved.text().await.unwrap().contains("moves the board"));

    // The stylesheet: a max-age, an ETag, and 304 for it.
    let css = c.get(s.url("/static/style.css")).send().await.unwrap();
    assert_eq!(css.headers()["cache-control"], "public, max-age=3600");
    let tag = css.headers()["etag"].to_str().unwrap().to_owned();
    let again = c.get(s.url("/static/style.css")).header("if-none-match", &tag).send().await.unwrap();
    assert_eq!(again.status(), StatusCode::NOT_MODIFIED);
    s.stop().await;
}
