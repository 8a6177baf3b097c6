//! Owners, privacy and methods against a real server: results stay private
//! until their owner publishes them (with the API, the web or the meta's
//! "publish"), the owner sees them with a token or a signed-in browser,
//! anonymous listings hide their authors, and a method's page gathers its
//! submissions.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use common::{TestServer, csrf_in, open_form, post_submission, sign_in_with_token, token_for, wait_scored, zip_of};
use reqwest::StatusCode;
use serde_json::{Value, json};

/// The server's own token belongs to this account.
const OWNER: &str = "tests";

fn client() -> reqwest::Client {
    reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap()
}

fn tiny_zip(s: &TestServer) -> Vec<u8> {
    zip_of(&["tiny-a", "tiny-b"].map(|d| (format!("{d}.g2o"), s.file(d).solved().into_bytes())))
}

/// GET with an optional bearer token: status and body.
async fn get(c: &reqwest::Client, s: &TestServer, path: &str, token: Option<&str>) -> (StatusCode, String) {
    let mut req = c.get(s.url(path));
    if let Some(t) = token {
        req = req.bearer_auth(t);
    }
    let r = req.send().await.unwrap();
    (r.status(), r.text().await.unwrap())
}

async fn get_json(c: &reqwest::Client, s: &TestServer, path: &str, token: Option<&str>) -> (StatusCode, Value) {
    let (status, body) = get(c, s, path, token).await;
    (status, serde_json::from_str(&body).unwrap_or_else(|e| panic!("GET {path}: {e}: {body}")))
}

async fn post(c: &reqwest::Client, s: &TestServer, path: &str, token: Option<&str>) -> (StatusCode, Value) {
    let mut req = c.post(s.url(path));
    if let Some(t) = token {
        req = req.bearer_auth(t);
    }
    let r = req.send().await.unwrap();
    let status = r.status();
    (status, r.json().await.unwrap_or(Value::Null))
}

/// The leaderboard row of submission `id`, as `token`'s account sees the board.
async fn board_row(c: &reqwest::Client, s: &TestServer, id: i64, token: Option<&str>) -> Option<Value> {
    let (status, board) = get_json(c, s, "/api/v1/suites/tiny-2d/leaderboard", token).await;
    assert_eq!(status, 200);
    board["rows"].as_array().unwrap().iter().find(|r| r["submission_id"] == id).cloned()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn results_are_private_until_their_owner_publishes_them() {
    let s = common::start().await;
    let c = client();
    let bob = token_for(&s, "bob").await;
    let meta = json!({
        "suite": "tiny-2d", "method": "Private GN", "publish": false,
        "paper_url": "https://example.org/private-gn", "bibtex": "@misc{pgn, title = {Private {GN}}}",
    });
    let r = post_submission(&c, &s, Some(&s.token), meta, tiny_zip(&s), "r.zip").await;
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let done = wait_scored(&c, &s, id).await;
    assert_eq!(done["status"], "done", "{done}");
    assert_eq!(
        (done["public"].as_bool(), done["published"].as_bool(), done["yours"].as_bool()),
        (Some(false), Some(false), Some(true))
    );
    assert_eq!(done["owner"], OWNER);
    assert_eq!(done["bibtex"], "@misc{pgn, title = {Private {GN}}}");
    let method_id = done["method_id"].as_i64().unwrap();

    // Nobody else sees it: the same 404 as a submission that does not exist.
    let (status, anon) = get_json(&c, &s, &format!("/api/v1/submissions/{id}"), None).await;
    assert_eq!(status, 404);
    assert_eq!(anon["error"], format!("there is no submission {id}"));
    let (status, absent) = get_json(&c, &s, "/api/v1/submissions/9999", None).await;
    assert_eq!((status, absent["error"].as_str()), (StatusCode::NOT_FOUND, Some("there is no submission 9999")));
    assert_eq!(get(&c, &s, &format!("/api/v1/submissions/{id}"), Some(&bob)).await.0, 404, "another account");
    assert_eq!(get(&c, &s, &format!("/submissions/{id}"), None).await.0, 404, "the web page");
    assert_eq!(get(&c, &s, &format!("/submissions/{id}"), Some(&bob)).await.0, 404);
    assert_eq!(get(&c, &s, &format!("/api/v1/methods/{method_id}"), None).await.0, 404, "a method with nothing public");
    assert_eq!(get(&c, &s, &format!("/methods/{method_id}"), Some(&bob)).await.0, 404);
    // A bad token is refused, not taken for nobody.
    assert_eq!(get(&c, &s, &format!("/api/v1/submissions/{id}"), Some("mb_nope")).await.0, 401);

    // Not on the public leaderboard, nor on bob's; on the owner's, ranked, marked private.
    assert!(board_row(&c, &s, id, None).await.is_none());
    assert!(board_row(&c, &s, id, Some(&bob)).await.is_none());
    let mine = board_row(&c, &s, id, Some(&s.token)).await.unwrap();
    assert_eq!((mine["public"].as_bool(), mine["method_id"].as_i64()), (Some(false), Some(method_id)));
    assert_eq!(mine["rank"], 1, "ranked among the others, in the owner's view");
    let (_, html) = get(&c, &s, "/suites/tiny-2d", Some(&s.token)).await;
    assert!(html.contains(r#"<span class="tag private""#), "the owner's board marks the row private");
    let (_, html) = get(&c, &s, "/suites/tiny-2d", None).await;
    assert!(!html.contains("Private GN"), "the public board does not show it");

    // Only the owner publishes: nobody else even learns that it exists.
    assert_eq!(post(&c, &s, &format!("/api/v1/submissions/{id}/publish"), None).await.0, 401);
    let (status, v) = post(&c, &s, &format!("/api/v1/submissions/{id}/publish"), Some(&bob)).await;
    assert_eq!(
        (status, v["error"].as_str()),
        (StatusCode::NOT_FOUND, Some(format!("there is no submission {id} of yours").as_str()))
    );
    let baseline = 1;
    assert_eq!(post(&c, &s, &format!("/api/v1/submissions/{baseline}/publish"), Some(&s.token)).await.0, 404);
    let (status, v) = post(&c, &s, &format!("/api/v1/submissions/{id}/publish"), Some(&s.token)).await;
    assert_eq!(status, 200, "{v}");
    assert_eq!((v["published"].as_bool(), v["public"].as_bool()), (Some(true), Some(true)));
    let first = v["published_at"].as_i64().unwrap();
    let (_, again) = post(&c, &s, &format!("/api/v1/submissions/{id}/publish"), Some(&s.token)).await;
    assert_eq!(again["published_at"], first, "publishing again keeps the first time");

    // Now everybody sees it, on the board and on the method's page.
    let (status, public) = get_json(&c, &s, &format!("/api/v1/submissions/{id}"), None).await;
    assert_eq!(status, 200);
    assert_eq!((public["public"].as_bool(), public["yours"].as_bool()), (Some(true), Some(false)));
    let row = board_row(&c, &s, id, None).await.unwrap();
    assert_eq!((row["public"].as_bool(), row["method_id"].as_i64()), (Some(true), Some(method_id)));
    let (status, method) = get_json(&c, &s, &format!("/api/v1/methods/{method_id}"), None).await;
    assert_eq!(status, 200, "{method}");
    assert_eq!(method["name"], "Private GN");
    assert_eq!(method["owner"], OWNER);
    assert_eq!(method["paper_url"], "https://example.org/private-gn");
    assert_eq!(method["bibtex"], "@misc{pgn, title = {Private {GN}}}");
    let listed: Vec<i64> =
        method["submissions"].as_array().unwrap().iter().map(|x| x["id"].as_i64().unwrap()).collect();
    assert_eq!(listed, [id]);
    // Each submission with its main scores per dataset, on the page too.
    let scores = method["submissions"][0]["scores"].as_array().unwrap().clone();
    let datasets: Vec<&str> = scores.iter().map(|x| x["dataset"].as_str().unwrap()).collect();
    assert_eq!(datasets, ["tiny-a", "tiny-b"]);
    assert!(scores.iter().all(|x| x["chi2"].as_f64().is_some() && x["solved"] == true), "{method}");
    let (_, html) = get(&c, &s, &format!("/methods/{method_id}"), None).await;
    assert!(html.contains("<td class=\"scores\">tiny-a "), "{html}");
    // A newer submission without a BibTeX keeps the method's newest given.
    let meta = json!({"suite": "tiny-2d", "method": "Private GN", "publish": true});
    let newer = post_submission(&c, &s, Some(&s.token), meta, tiny_zip(&s), "r.zip").await;
    let newer = newer.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    wait_scored(&c, &s, newer).await;
    let (_, method) = get_json(&c, &s, &format!("/api/v1/methods/{method_id}"), None).await;
    assert_eq!(method["submissions"][0]["id"], newer);
    assert_eq!(method["bibtex"], "@misc{pgn, title = {Private {GN}}}", "{method}");

    // Withdrawn: private again.
    let (status, v) = post(&c, &s, &format!("/api/v1/submissions/{id}/withdraw"), Some(&s.token)).await;
    assert_eq!((status, v["public"].as_bool()), (StatusCode::OK, Some(false)));
    assert_eq!(get(&c, &s, &format!("/api/v1/submissions/{id}"), None).await.0, 404);
    assert!(board_row(&c, &s, id, None).await.is_none());
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_submission_published_at_upload_shows_once_scored() {
    let s = common::start().await;
    let c = client();
    let r =
        post_submission(&c, &s, Some(&s.token), json!({"suite": "tiny-2d", "method": "Eager"}), tiny_zip(&s), "r.zip")
            .await;
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    // Before it is scored, only the owner sees it (there is nothing to show anybody else yet).
    let early = get_json(&c, &s, &format!("/api/v1/submissions/{id}"), Some(&s.token)).await.1;
    assert_eq!(early["published"], true);
    if early["status"] != "done" {
        // Anybody gets a 404 until it is scored (the worker may finish in between: then 200).
        let anybody = get(&c, &s, &format!("/api/v1/submissions/{id}"), None).await.0;
        let now = get_json(&c, &s, &format!("/api/v1/submissions/{id}"), Some(&s.token)).await.1;
        assert!(anybody == 404 || now["status"] == "done", "{anybody} while {}", now["status"]);
    }
    let done = wait_scored(&c, &s, id).await;
    assert_eq!(done["public"], true);
    assert_eq!(get(&c, &s, &format!("/api/v1/submissions/{id}"), None).await.0, 200);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn anonymous_listings_hide_their_authors() {
    let s = common::start().await;
    let c = client();
    let named = json!({
        "suite": "tiny-2d", "method": "Blind GN", "paper_url": "https://example.org/blind",
        "code_url": "https://example.org/blind-code", "bibtex": "@misc{blind, title = {Blind}}",
    });
    let mut anonymous = named.clone();
    anonymous["anonymous"] = json!(true);
    let mut ids = Vec::new();
    for meta in [named, anonymous] {
        let r = post_submission(&c, &s, Some(&s.token), meta, tiny_zip(&s), "r.zip").await;
        let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
        assert_eq!(wait_scored(&c, &s, id).await["status"], "done");
        ids.push(id);
    }
    let (named_id, anon_id) = (ids[0], ids[1]);

    // To anybody: no owner, no links to its author's work, no method page.
    let (status, v) = get_json(&c, &s, &format!("/api/v1/submissions/{anon_id}"), None).await;
    assert_eq!(status, 200);
    assert_eq!(v["anonymous"], true);
    for key in ["owner", "method_id", "paper_url", "code_url", "bibtex"] {
        assert!(v[key].is_null(), "an anonymous submission shows its {key}: {v}");
    }
    let (_, page) = get(&c, &s, &format!("/submissions/{anon_id}"), None).await;
    for hidden in ["example.org/blind", "/methods/", "@misc{blind", "By <strong"] {
        assert!(!page.contains(hidden), "the anonymous page shows {hidden}: {page}");
    }
    assert!(page.contains(r#"<span class="tag anonymous">"#));
    let row = board_row(&c, &s, anon_id, None).await.unwrap();
    assert_eq!((row["anonymous"].as_bool(), row["method_id"].as_i64()), (Some(true), None));
    // The named submission of the same method lists on the method's page; the anonymous one does not.
    let method_id =
        get_json(&c, &s, &format!("/api/v1/submissions/{named_id}"), None).await.1["method_id"].as_i64().unwrap();
    let (_, method) = get_json(&c, &s, &format!("/api/v1/methods/{method_id}"), None).await;
    let listed: Vec<i64> =
        method["submissions"].as_array().unwrap().iter().map(|x| x["id"].as_i64().unwrap()).collect();
    assert_eq!(listed, [named_id]);
    let (_, board) = get(&c, &s, "/suites/tiny-2d", None).await;
    assert_eq!(
        board.matches(&format!(r#"href="/methods/{method_id}""#)).count(),
        1,
        "only the named row links the method"
    );

    // The owner sees everything.
    let (_, mine) = get_json(&c, &s, &format!("/api/v1/submissions/{anon_id}"), Some(&s.token)).await;
    assert_eq!((mine["owner"].as_str(), mine["method_id"].as_i64()), (Some(OWNER), Some(method_id)));
    assert_eq!(mine["paper_url"], "https://example.org/blind");
    let (_, method) = get_json(&c, &s, &format!("/api/v1/methods/{method_id}"), Some(&s.token)).await;
    assert_eq!(method["submissions"].as_array().unwrap().len(), 2);
    s.stop().await;
}

/// The session cookie of a response, as a `Cookie` header value, and the whole Set-Cookie.
fn cookie_of(r: &reqwest::Response) -> (String, String) {
    let set = r
        .headers()
        .get_all("set-cookie")
        .iter()
        .map(|v| v.to_str().unwrap().to_owned())
        .find(|v| v.starts_with("mapbench_session="))
        .expect("a session cookie");
    (set.split(';').next().unwrap().to_owned(), set)
}

async fn page_with_cookie(c: &reqwest::Client, s: &TestServer, path: &str, cookie: &str) -> (StatusCode, String) {
    let r = c.get(s.url(path)).header("cookie", cookie).send().await.unwrap();
    (r.status(), r.text().await.unwrap())
}

async fn post_form(
    c: &reqwest::Client,
    s: &TestServer,
    path: &str,
    cookie: Option<&str>,
    fields: &[(&str, &str)],
) -> reqwest::Response {
    let mut req = c.post(s.url(path)).form(fields);
    if let Some(k) = cookie {
        req = req.header("cookie", k);
    }
    req.send().await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_browser_signs_in_with_a_token_publishes_and_signs_out() {
    let s = common::start().await;
    let c = client();
    let meta =
        json!({"suite": "tiny-2d", "method": "Web <GN>", "publish": false, "bibtex": "@misc{w, title = {<b>W</b>}}"});
    let r = post_submission(&c, &s, Some(&s.token), meta, tiny_zip(&s), "r.zip").await;
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let method_id = wait_scored(&c, &s, id).await["method_id"].as_i64().unwrap();

    let (status, page) = get(&c, &s, "/signin?next=/suites/tiny-2d", None).await;
    assert_eq!(status, 200);
    assert!(page.contains(r#"name="next" value="/suites/tiny-2d""#), "{page}");
    let (browser, csrf) = open_form(&c, &s, "/signin").await;
    let r = post_form(&c, &s, "/signin", Some(&browser), &[("csrf", &csrf), ("token", "mb_wrong")]).await;
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    assert!(r.text().await.unwrap().contains("That API token is not valid."));
    let r = post_form(&c, &s, "/signin", Some(&browser), &[("token", &s.token)]).await;
    assert_eq!(r.status(), StatusCode::FORBIDDEN, "a sign-in form without its CSRF value");
    let r = post_form(&c, &s, "/signin", None, &[("csrf", &csrf), ("token", &s.token)]).await;
    assert_eq!(r.status(), StatusCode::FORBIDDEN, "a CSRF value without the browser cookie it belongs to");

    let r = sign_in_with_token(&c, &s, &s.token, "/suites/tiny-2d").await;
    assert_eq!(r.status(), StatusCode::SEE_OTHER);
    assert_eq!(r.headers()["location"], "/suites/tiny-2d");
    let (cookie, set) = cookie_of(&r);
    for attr in ["HttpOnly", "SameSite=Strict", "Path=/"] {
        assert!(set.contains(attr), "the session cookie is {attr}: {set}");
    }
    assert!(!set.contains(&s.token[3..]), "the cookie is not the token");
    let r = sign_in_with_token(&c, &s, &s.token, "//elsewhere.example/").await;
    assert_eq!(r.headers()["location"], "/", "sign-in never sends the browser to another site");

    // Signed in: the private page, with the publish form.
    let (status, page) = page_with_cookie(&c, &s, &format!("/submissions/{id}"), &cookie).await;
    assert_eq!(status, 200);
    assert!(page.contains(&format!(r#"Signed in as <a href="/account"><strong>{OWNER}</strong></a>"#)), "{page}");
    assert!(page.contains("Private: only you see this submission"));
    assert!(page.contains(&format!(r#"action="/submissions/{id}/publish""#)));
    assert!(page.contains("&#60;b&#62;W&#60;/b&#62;"), "the BibTeX is escaped: {page}");
    let csrf = csrf_in(&page);

    let path = format!("/submissions/{id}/publish");
    let r = post_form(&c, &s, &path, Some(&cookie), &[("csrf", "0".repeat(64).as_str())]).await;
    assert_eq!(r.status(), StatusCode::FORBIDDEN, "a wrong CSRF value");
    let r = post_form(&c, &s, &path, None, &[("csrf", &csrf)]).await;
    assert_eq!(r.status(), StatusCode::FORBIDDEN, "no session (and no browser cookie)");
    let r = c
        .post(s.url(&path))
        .header("cookie", &cookie)
        .header("origin", "https://elsewhere.example")
        .form(&[("csrf", &csrf)])
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN, "another site's form");
    assert_eq!(get(&c, &s, &format!("/submissions/{id}"), None).await.0, 404, "still private");

    let r = post_form(&c, &s, &path, Some(&cookie), &[("csrf", &csrf)]).await;
    assert_eq!(r.status(), StatusCode::SEE_OTHER);
    assert_eq!(r.headers()["location"], format!("/submissions/{id}"));
    let (status, public) = get(&c, &s, &format!("/submissions/{id}"), None).await;
    assert_eq!(status, 200);
    assert!(!public.contains("/withdraw"), "nobody but the owner gets the form");
    let (_, page) = page_with_cookie(&c, &s, &format!("/submissions/{id}"), &cookie).await;
    assert!(page.contains("Published: everybody sees this submission") && page.contains("/withdraw"));

    // The method's page: escaped name, owner, BibTeX, and the submission.
    let (status, method) = get(&c, &s, &format!("/methods/{method_id}"), None).await;
    assert_eq!(status, 200);
    assert!(
        method.contains("Web &#60;GN&#62;") && method.contains(&format!("By <strong class=\"owner\">{OWNER}</strong>"))
    );
    assert!(method.contains(r#"<pre class="bibtex">@misc{w, title = {&#60;b&#62;W&#60;/b&#62;}}</pre>"#), "{method}");
    assert!(method.contains(&format!(r#"href="/submissions/{id}""#)));

    // Signing out ends the session on the server, not only in the browser.
    let r = post_form(&c, &s, "/signout", Some(&cookie), &[("csrf", &csrf)]).await;
    assert_eq!(r.status(), StatusCode::SEE_OTHER);
    assert!(cookie_of(&r).1.contains("Max-Age=0"));
    let (_, page) = page_with_cookie(&c, &s, "/", &cookie).await;
    assert!(page.contains(r#"href="/signin">Sign in</a>"#) && !page.contains("Signed in as"), "{page}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_bibtex_is_refused_with_its_line() {
    let s = common::start().await;
    let c = client();
    for (bibtex, expected) in [
        ("not bibtex", "meta.bibtex: expected BibTeX entries"),
        ("@misc{a,\n title = {x}}}", "meta.bibtex: line 2: a '}' closes nothing"),
        ("@misc{a, title = {x}", "meta.bibtex: 1 '{' left open"),
    ] {
        let meta = json!({"suite": "tiny-2d", "method": "m", "bibtex": bibtex});
        let r = post_submission(&c, &s, Some(&s.token), meta, tiny_zip(&s), "r.zip").await;
        assert_eq!(r.status(), 422);
        let body = r.text().await.unwrap();
        assert!(body.contains(expected), "{bibtex:?}: {body}");
    }
    s.stop().await;
}

/// A database from before owners and publishing (migrations 1 and 2), with a
/// token, a submission and a baseline, upgraded the way `serve` does at start.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn submissions_made_before_the_upgrade_stay_public_and_get_methods() {
    use sqlx::sqlite::SqliteConnectOptions;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("old.sqlite3");
    let options = SqliteConnectOptions::new().filename(&path).create_if_missing(true).foreign_keys(true);
    let pool = sqlx::SqlitePool::connect_with(options).await.unwrap();
    mapbench::db::MIGRATOR.run_to(2, &pool).await.unwrap();
    for sql in [
        "INSERT INTO suites (id, slug, name, created_at) VALUES (1, 's', 'S', 0)",
        "INSERT INTO tokens (id, name, hash, created_at) VALUES (1, 'ann', 'h1', 5), (2, 'ann', 'h2', 7), (3, 'ben', 'h3', 9)",
        "INSERT INTO submissions (id, suite_id, token_id, method, meta, status, created_at)
         VALUES (1, 1, 1, 'GN', '{}', 'done', 10), (2, 1, 2, 'GN', '{}', 'done', 11), (3, 1, 3, 'GN', '{}', 'done', 12)",
        "INSERT INTO submissions (id, suite_id, method, baseline, meta, status, created_at)
         VALUES (4, 1, 'Gauss-Newton', 'gn', '{}', 'done', 1)",
    ] {
        sqlx::query(sql).execute(&pool).await.unwrap();
    }
    pool.close().await;

    let db = mapbench::db::open(&mapbench::db::Location::Sqlite(path.clone())).await.unwrap();
    let pool = db.as_sqlite().unwrap().clone();
    let accounts: Vec<(String, i64)> =
        sqlx::query_as("SELECT name, created_at FROM accounts ORDER BY name").fetch_all(&pool).await.unwrap();
    assert_eq!(accounts, [("ann".to_owned(), 5), ("ben".to_owned(), 9)], "one account per token name");
    // (id, published_at, method_id, owner)
    type Row = (i64, Option<i64>, Option<i64>, Option<String>);
    let rows: Vec<Row> = sqlx::query_as(
        "SELECT s.id, s.published_at, s.method_id, a.name FROM submissions s
         LEFT JOIN methods m ON m.id = s.method_id LEFT JOIN accounts a ON a.id = m.account_id ORDER BY s.id",
    )
    .fetch_all(&pool)
    .await
    .unwrap();
    let (ann_gn, ben_gn) = (rows[0].2.unwrap(), rows[2].2.unwrap());
    assert_eq!(rows[0], (1, Some(10), Some(ann_gn), Some("ann".to_owned())), "public as before");
    assert_eq!(rows[1], (2, Some(11), Some(ann_gn), Some("ann".to_owned())), "ann's two tokens: one method");
    assert_eq!(rows[2], (3, Some(12), Some(ben_gn), Some("ben".to_owned())));
    assert_ne!(ann_gn, ben_gn, "the same name from two accounts is two methods");
    assert_eq!(rows[3], (4, None, None, None), "a baseline has no method and needs no publishing");
    let mut conn = db.acquire().await.unwrap();
    let visible = mapbench::db::ranked_submissions(&mut conn, 1, None).await.unwrap();
    assert_eq!(visible.iter().map(|s| s.id).collect::<Vec<_>>(), [1, 2, 3, 4]);
    // A token made after the upgrade joins its existing account.
    let mut tx = mapbench::db::write_tx(&db).await.unwrap();
    mapbench::db::insert_token(&mut tx, "ann", "h4").await.unwrap();
    tx.commit().await.unwrap();
    let n: i64 = sqlx::query_scalar("SELECT count(*) FROM accounts").fetch_one(&pool).await.unwrap();
    assert_eq!(n, 2);
}
