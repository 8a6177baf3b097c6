//! Every form the pages show, found by reading the pages an admin sees
//! (so a new form is checked without being listed here): a post from another
//! site, or without the browser's CSRF value, is refused and changes nothing.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use std::collections::BTreeSet;

use common::{csrf_in, post_submission, sign_in_with_token, wait_idle, wait_scored, zip_of};
use reqwest::StatusCode;
use serde_json::{Value, json};

const RULES: mapbench::app::challenges::Challenge = mapbench::app::challenges::Challenge {
    generator: mapbench::app::challenges::Generator { poses: 30, avg_degree: 2.6 },
    instances: 1,
    deadline_hours: 1.0,
};

/// The `action` of every form with method "post" in a page, but the upload
/// (multipart, checked by `security.rs`'s tests of the upload form).
fn post_forms(page: &str) -> Vec<String> {
    page.split("<form")
        .skip(1)
        .map(|form| &form[..form.find('>').unwrap_or(form.len())])
        .filter(|tag| tag.contains(r#"method="post""#) && !tag.contains("multipart"))
        .map(|tag| {
            let at = tag.find(r#"action=""#).unwrap_or_else(|| panic!("a form without an action: {tag}")) + 8;
            tag[at..at + tag[at..].find('"').unwrap()].replace("&#x2f;", "/").replace("&#47;", "/")
        })
        .collect()
}

/// What the forms could change: the revision of the leaderboards, and the
/// accounts' things that no revision counts.
async fn state(s: &common::TestServer) -> Vec<i64> {
    let mut values = Vec::new();
    for sql in [
        "SELECT n FROM revision",
        "SELECT count(*) FROM submissions",
        "SELECT count(*) FROM submissions WHERE hidden_at IS NOT NULL",
        "SELECT count(*) FROM submissions WHERE published_at IS NOT NULL",
        "SELECT count(*) FROM tokens WHERE revoked_at IS NULL",
        "SELECT count(*) FROM sessions",
        "SELECT count(*) FROM accounts WHERE approved_at IS NOT NULL",
        "SELECT count(*) FROM challenge_sets",
        "SELECT count(*) FROM jobs",
    ] {
        values.push(sqlx::query_scalar(sql).fetch_one(&s.pool).await.unwrap_or_else(|e| panic!("{sql}: {e}")));
    }
    values
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_form_refuses_another_site_and_a_missing_csrf_value() {
    let s = common::start().await;
    let c = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    assert!(mapbench::db::set_admin(&s.db, "tests", true).await.unwrap());
    mapbench::app::challenges::create(&s.db, "duel", "Duel", "", &RULES).await.unwrap();
    // One private submission (its page has "publish") and one public ("withdraw"; the admin's buttons).
    let zip = || zip_of(&["tiny-a", "tiny-b"].map(|d| (format!("{d}.g2o"), s.file(d).solved().into_bytes())));
    let mut ids = Vec::new();
    for (method, publish) in [("Private", false), ("Public", true)] {
        let meta = json!({"suite": "tiny-2d", "method": method, "publish": publish});
        let r = post_submission(&c, &s, Some(&s.token), meta, zip(), "r.zip").await;
        let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
        assert_eq!(wait_scored(&c, &s, id).await["status"], "done");
        ids.push(id);
    }
    let session = common::set_cookie(&sign_in_with_token(&c, &s, &s.token, "/").await, "mapbench_session").unwrap();
    let create_token = c
        .post(s.url("/account/tokens"))
        .header("cookie", &session)
        .form(&[("csrf", csrf_in(&page(&c, &s, &session, "/account").await).as_str()), ("label", "spare")])
        .send()
        .await
        .unwrap();
    assert_eq!(create_token.status(), 200, "a token to revoke on the account page");

    let mut actions = BTreeSet::new();
    let mut csrf = String::new();
    let pages = [
        "/".to_owned(),
        "/account".to_owned(),
        "/admin".to_owned(),
        format!("/submissions/{}", ids[0]),
        format!("/submissions/{}", ids[1]),
        "/suites/duel/instances".to_owned(),
        "/signin".to_owned(),
    ];
    for path in &pages {
        let body = page(&c, &s, &session, path).await;
        csrf = csrf_in(&body);
        actions.extend(post_forms(&body));
    }
    for expected in ["/signout", "/account/tokens", "/admin/suites/tiny-2d/rerun", "/suites/duel/instances", "/signin"]
    {
        assert!(actions.contains(expected), "{expected} is among the forms found: {actions:?}");
    }
    for expected in ["/revoke", "/end", "/publish", "/withdraw", "/hide", "/rerun", "/delete"] {
        assert!(actions.iter().any(|a| a.ends_with(expected)), "a form ending {expected}: {actions:?}");
    }

    wait_idle(&s).await;
    let before = state(&s).await;
    for action in &actions {
        let cross_site = c
            .post(s.url(action))
            .header("cookie", &session)
            .header("origin", "http://127.0.0.1:1")
            .form(&[("csrf", csrf.as_str()), ("reason", "x"), ("label", "x")])
            .send()
            .await
            .unwrap();
        assert_eq!(cross_site.status(), StatusCode::FORBIDDEN, "{action} from another site");
        let without = c.post(s.url(action)).header("cookie", &session).form(&[("reason", "x")]).send().await.unwrap();
        assert_eq!(without.status(), StatusCode::FORBIDDEN, "{action} without a CSRF value");
        let wrong = c
            .post(s.url(action))
            .header("cookie", &session)
            .form(&[("csrf", "0".repeat(64).as_str())])
            .send()
            .await
            .unwrap();
        assert_eq!(wrong.status(), StatusCode::FORBIDDEN, "{action} with another CSRF value");
        assert!(wrong.text().await.unwrap().contains("CSRF"), "{action}: the page says why");
    }
    assert_eq!(state(&s).await, before, "no refused form changed anything");
    // The positive control: the same session's own form still works.
    let r = c.post(s.url("/signout")).header("cookie", &session).form(&[("csrf", csrf.as_str())]).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::SEE_OTHER);
    s.stop().await;
}

async fn page(c: &reqwest::Client, s: &common::TestServer, session: &str, path: &str) -> String {
    let r = c.get(s.url(path)).header("cookie", session).send().await.unwrap();
    assert_eq!(r.status(), 200, "{path}");
    r.text().await.unwrap()
}
