//! Accounts against a real server: signing up and in with a password
//! (argon2 in the database, never the password), tokens created and revoked
//! per account on the web and the API, CSRF values on every form, submitting
//! from a signed-in browser, and `mapbench admin grant` / `token create` on
//! the same database.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use common::{TestServer, csrf_in, open_form, set_cookie, zip_of};
use reqwest::StatusCode;
use serde_json::Value;

fn client() -> reqwest::Client {
    reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap()
}

async fn post_form(
    c: &reqwest::Client,
    s: &TestServer,
    path: &str,
    cookie: &str,
    fields: &[(&str, &str)],
) -> reqwest::Response {
    c.post(s.url(path)).header("cookie", cookie).form(fields).send().await.unwrap()
}

async fn page(c: &reqwest::Client, s: &TestServer, path: &str, cookie: &str) -> (StatusCode, String) {
    let r = c.get(s.url(path)).header("cookie", cookie).send().await.unwrap();
    (r.status(), r.text().await.unwrap())
}

const PASSWORD: &str = "a long enough password";

/// Signs up `name`; returns the session cookie.
async fn sign_up(c: &reqwest::Client, s: &TestServer, name: &str) -> String {
    let (browser, csrf) = open_form(c, s, "/signup").await;
    let fields = [("csrf", csrf.as_str()), ("name", name), ("password", PASSWORD), ("password_again", PASSWORD)];
    let r = post_form(c, s, "/signup", &browser, &fields).await;
    assert_eq!(r.status(), StatusCode::SEE_OTHER, "{}", r.text().await.unwrap());
    assert_eq!(r.headers()["location"], "/account");
    set_cookie(&r, "mapbench_session").unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sign_up_sign_out_and_sign_in_with_a_password() {
    let s = common::start().await;
    let c = client();
    let (browser, csrf) = open_form(&c, &s, "/signup").await;
    let bad = [
        ("x", PASSWORD, PASSWORD, StatusCode::UNPROCESSABLE_ENTITY, "an account name is 2 to 40"),
        ("ada", "short", "short", StatusCode::UNPROCESSABLE_ENTITY, "a password has at least 10 characters"),
        ("ada", PASSWORD, "another long password", StatusCode::UNPROCESSABLE_ENTITY, "the two passwords differ"),
        ("tests", PASSWORD, PASSWORD, StatusCode::CONFLICT, "the name &#39;tests&#39; is taken"),
    ];
    for (name, p1, p2, status, message) in bad {
        let fields = [("csrf", csrf.as_str()), ("name", name), ("password", p1), ("password_again", p2)];
        let r = post_form(&c, &s, "/signup", &browser, &fields).await;
        assert_eq!(r.status(), status, "{name}");
        let body = r.text().await.unwrap();
        assert!(body.contains(message), "{name}: {body}");
        assert!(!body.contains(p1), "the password is not echoed");
    }
    let no_csrf = [("name", "ada"), ("password", PASSWORD), ("password_again", PASSWORD)];
    assert_eq!(post_form(&c, &s, "/signup", &browser, &no_csrf).await.status(), StatusCode::FORBIDDEN);

    let session = sign_up(&c, &s, "ada").await;
    let (status, account) = page(&c, &s, "/account", &session).await;
    assert_eq!(status, 200);
    assert!(account.contains("<h1>ada</h1>") && account.contains("No tokens yet."), "{account}");
    let stored: String =
        sqlx::query_scalar("SELECT password_hash FROM accounts WHERE name = 'ada'").fetch_one(&s.pool).await.unwrap();
    assert!(stored.starts_with("$argon2id$") && !stored.contains(PASSWORD), "{stored}");

    // Out, and in again with the password.
    let csrf = csrf_in(&account);
    let r = post_form(&c, &s, "/signout", &session, &[("csrf", &csrf)]).await;
    assert_eq!(r.status(), StatusCode::SEE_OTHER);
    assert_eq!(page(&c, &s, "/account", &session).await.0, StatusCode::SEE_OTHER, "the old session is gone");
    let (browser, csrf) = open_form(&c, &s, "/signin").await;
    let wrong = [("csrf", csrf.as_str()), ("name", "ada"), ("password", "not the password")];
    let r = post_form(&c, &s, "/signin", &browser, &wrong).await;
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    let body = r.text().await.unwrap();
    assert!(body.contains("That name and password do not match an account.") && body.contains(r#"value="ada""#));
    let nobody = [("csrf", csrf.as_str()), ("name", "nobody"), ("password", PASSWORD)];
    assert_eq!(post_form(&c, &s, "/signin", &browser, &nobody).await.status(), StatusCode::UNAUTHORIZED);
    // A token-only account has no password to sign in with.
    let tokens_only = [("csrf", csrf.as_str()), ("name", "tests"), ("password", PASSWORD)];
    assert_eq!(post_form(&c, &s, "/signin", &browser, &tokens_only).await.status(), StatusCode::UNAUTHORIZED);
    let right = [("csrf", csrf.as_str()), ("name", "ada"), ("password", PASSWORD), ("next", "/account")];
    let r = post_form(&c, &s, "/signin", &browser, &right).await;
    assert_eq!((r.status(), r.headers()["location"].to_str().unwrap()), (StatusCode::SEE_OTHER, "/account"));
    let session = set_cookie(&r, "mapbench_session").unwrap();
    assert_eq!(page(&c, &s, "/account", &session).await.0, 200);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tokens_are_created_and_revoked_per_account() {
    let s = common::start().await;
    let c = client();
    let session = sign_up(&c, &s, "ada").await;
    let (_, account) = page(&c, &s, "/account", &session).await;
    let csrf = csrf_in(&account);

    // On the web: shown once, then only its label.
    let r = post_form(&c, &s, "/account/tokens", &session, &[("csrf", &csrf), ("label", "laptop <1>")]).await;
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["cache-control"], "no-store");
    let body = r.text().await.unwrap();
    let at = body.find(r#"<code class="token">"#).unwrap() + r#"<code class="token">"#.len();
    let token = body[at..at + 67].to_owned();
    assert!(token.starts_with("mb_"), "{token}");
    assert!(body.contains("laptop &#60;1&#62;"));
    let (_, again) = page(&c, &s, "/account", &session).await;
    assert!(!again.contains(&token), "the token is shown only once");

    // It works on the API, which lists and makes tokens too.
    let listed: Value = c.get(s.url("/api/v1/tokens")).bearer_auth(&token).send().await.unwrap().json().await.unwrap();
    assert_eq!(listed["account"], "ada");
    let first = listed["tokens"][0]["id"].as_i64().unwrap();
    assert_eq!(listed["tokens"][0]["label"], "laptop <1>");
    assert!(!listed.to_string().contains(&token[3..]), "a listing never holds a token");
    let r = c
        .post(s.url("/api/v1/tokens"))
        .bearer_auth(&token)
        .json(&serde_json::json!({"label": "ci"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::CREATED);
    let second = r.json::<Value>().await.unwrap()["token"].as_str().unwrap().to_owned();
    assert_eq!(c.get(s.url("/api/v1/tokens")).send().await.unwrap().status(), StatusCode::UNAUTHORIZED);

    // Revoked on the web: refused at once. Another account cannot revoke it.
    let other = common::token_for(&s, "bob").await;
    let r = c.delete(s.url(&format!("/api/v1/tokens/{first}"))).bearer_auth(&other).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    let path = format!("/account/tokens/{first}/revoke");
    assert_eq!(post_form(&c, &s, &path, &session, &[("csrf", "bad")]).await.status(), StatusCode::FORBIDDEN);
    let r = post_form(&c, &s, &path, &session, &[("csrf", &csrf)]).await;
    assert_eq!(r.status(), StatusCode::SEE_OTHER);
    assert_eq!(c.get(s.url("/api/v1/tokens")).bearer_auth(&token).send().await.unwrap().status(), 401);
    let (_, account) = page(&c, &s, "/account", &session).await;
    assert!(account.contains("revoked "), "{account}");
    // And on the API.
    let listed: Value = c.get(s.url("/api/v1/tokens")).bearer_auth(&second).send().await.unwrap().json().await.unwrap();
    let second_id =
        listed["tokens"].as_array().unwrap().iter().find(|t| t["label"] == "ci").unwrap()["id"].as_i64().unwrap();
    let r = c.delete(s.url(&format!("/api/v1/tokens/{second_id}"))).bearer_auth(&second).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(c.get(s.url("/api/v1/tokens")).bearer_auth(&second).send().await.unwrap().status(), 401);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_signed_in_browser_submits_without_a_token_with_its_csrf_value() {
    let s = common::start().await;
    let c = client();
    let session = sign_up(&c, &s, "ada").await;
    let (_, form) = page(&c, &s, "/submit", &session).await;
    assert!(form.contains("leave it empty to submit as ada"));
    let csrf = csrf_in(&form);
    let zip = zip_of(&["tiny-a", "tiny-b"].map(|d| (format!("{d}.g2o"), s.file(d).solved().into_bytes())));
    let upload = |csrf: Option<&str>| {
        let mut f = reqwest::multipart::Form::new().text("suite", "tiny-2d").text("method", "Session GN");
        if let Some(v) = csrf {
            f = f.text("csrf", v.to_owned());
        }
        c.post(s.url("/submit"))
            .header("cookie", &session)
            .multipart(f.part("archive", reqwest::multipart::Part::bytes(zip.clone()).file_name("r.zip")))
            .send()
    };
    let r = upload(None).await.unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN, "a session's upload needs the form's CSRF value");
    let r = upload(Some(&csrf)).await.unwrap();
    assert_eq!(r.status(), StatusCode::SEE_OTHER, "{}", r.text().await.unwrap());
    let owner: (String, Option<i64>) = sqlx::query_as(
        "SELECT a.name, s.token_id FROM submissions s JOIN methods m ON m.id = s.method_id
         JOIN accounts a ON a.id = m.account_id WHERE s.method = 'Session GN'",
    )
    .fetch_one(&s.pool)
    .await
    .unwrap();
    assert_eq!(owner, ("ada".to_owned(), None), "ada's, made without a token");
    s.stop().await;
}

fn mapbench(s: &TestServer, args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_mapbench"))
        .args(args)
        .arg("--data-dir")
        .arg(&s.paths.data_dir)
        .arg("--truth-dir")
        .arg(&s.paths.truth_dir)
        .output()
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_command_line_makes_accounts_and_admins() {
    let s = common::start().await;
    let out = mapbench(&s, &["token", "create", "--name", "lab-7"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let token = String::from_utf8(out.stdout).unwrap().trim().to_owned();
    let c = client();
    let listed: Value = c.get(s.url("/api/v1/tokens")).bearer_auth(&token).send().await.unwrap().json().await.unwrap();
    assert_eq!(listed["account"], "lab-7", "token create made the account");
    let again = mapbench(&s, &["token", "create", "--name", "lab-7"]);
    assert!(again.status.success());
    let n: i64 = sqlx::query_scalar(
        "SELECT count(*) FROM tokens t JOIN accounts a ON a.id = t.account_id WHERE a.name = 'lab-7'",
    )
    .fetch_one(&s.pool)
    .await
    .unwrap();
    assert_eq!(n, 2, "a second token for the same account");
    let bad = mapbench(&s, &["token", "create", "--name", "Jane Doe"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("an account name is 2 to 40"));

    let out = mapbench(&s, &["admin", "grant", "lab-7"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "lab-7 is now an admin");
    let admin: bool =
        sqlx::query_scalar("SELECT admin FROM accounts WHERE name = 'lab-7'").fetch_one(&s.pool).await.unwrap();
    assert!(admin);
    let out = mapbench(&s, &["admin", "grant", "nobody"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("there is no account 'nobody'"));
    let out = mapbench(&s, &["admin", "revoke", "lab-7"]);
    assert!(out.status.success());
    let admin: bool =
        sqlx::query_scalar("SELECT admin FROM accounts WHERE name = 'lab-7'").fetch_one(&s.pool).await.unwrap();
    assert!(!admin);
    s.stop().await;
}
