//! A researcher's own submissions (issue 19): the listing with each suite's
//! quota, the refusal of the same files twice, and deleting a private one,
//! through the API and the pages.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use common::{TestServer, post_submission, set_cookie, sign_in_with_token, token_for, wait_scored, zip_of};
use reqwest::StatusCode;
use serde_json::{Value, json};

fn tiny_zip(s: &TestServer) -> Vec<u8> {
    zip_of(&["tiny-a", "tiny-b"].map(|d| (format!("{d}.g2o"), s.file(d).solved().into_bytes())))
}

async fn submit(c: &reqwest::Client, s: &TestServer, token: &str, meta: Value) -> reqwest::Response {
    post_submission(c, s, Some(token), meta, tiny_zip(s), "r.zip").await
}

async fn id_of(r: reqwest::Response) -> i64 {
    assert_eq!(r.status(), 202);
    r.json::<Value>().await.unwrap()["id"].as_i64().unwrap()
}

async fn api(
    c: &reqwest::Client,
    s: &TestServer,
    method: reqwest::Method,
    path: &str,
    token: &str,
) -> (StatusCode, String) {
    let r = c.request(method, s.url(path)).bearer_auth(token).send().await.unwrap();
    (r.status(), r.text().await.unwrap())
}

async fn count(s: &TestServer, sql: &str, id: i64) -> i64 {
    sqlx::query_scalar(sqlx::AssertSqlSafe(sql)).bind(id).fetch_one(&s.pool).await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_same_files_twice_are_refused_unless_asked() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    let meta = json!({"suite": "tiny-2d", "method": "m", "allow_duplicate": false});
    let first = id_of(submit(&c, &s, &s.token, meta.clone()).await).await;
    let before: i64 = sqlx::query_scalar("SELECT count(*) FROM submissions").fetch_one(&s.pool).await.unwrap();
    let r = submit(&c, &s, &s.token, meta.clone()).await;
    assert_eq!(r.status(), StatusCode::CONFLICT);
    let error = r.json::<Value>().await.unwrap()["error"].as_str().unwrap().to_owned();
    assert!(
        error.contains(&format!("submission {first} of yours on suite 'tiny-2d' uploaded exactly these files")),
        "{error}"
    );
    let after: i64 = sqlx::query_scalar("SELECT count(*) FROM submissions").fetch_one(&s.pool).await.unwrap();
    assert_eq!(before, after, "a refused duplicate stores nothing");
    // The same files under another name, in a tar.gz: still the same files.
    let files = ["tiny-a", "tiny-b"].map(|d| (format!("{d}.g2o"), s.file(d).solved().into_bytes()));
    let r = post_submission(&c, &s, Some(&s.token), meta.clone(), common::targz_of(&files), "other.tar.gz").await;
    assert_eq!(r.status(), StatusCode::CONFLICT);
    // A failed one (on the server's side) does not block the same files.
    wait_scored(&c, &s, first).await;
    sqlx::query("UPDATE submissions SET status = 'failed' WHERE id = ?").bind(first).execute(&s.pool).await.unwrap();
    let second = id_of(submit(&c, &s, &s.token, meta.clone()).await).await;
    let r = submit(&c, &s, &s.token, meta.clone()).await;
    assert_eq!(r.status(), StatusCode::CONFLICT);
    let error = r.json::<Value>().await.unwrap()["error"].as_str().unwrap().to_owned();
    assert!(error.contains(&format!("submission {second} of yours")), "{error}");
    // Other files, another account, or asked for: taken.
    let other = zip_of(&[
        ("tiny-a.g2o".to_owned(), s.file("tiny-a").solved().into_bytes()),
        ("tiny-b.g2o".to_owned(), s.file("tiny-b").initial().into_bytes()),
    ]);
    assert_eq!(post_submission(&c, &s, Some(&s.token), meta.clone(), other, "r.zip").await.status(), 202);
    assert_eq!(submit(&c, &s, &token_for(&s, "bob").await, meta.clone()).await.status(), 202);
    let again = json!({"suite": "tiny-2d", "method": "m", "allow_duplicate": true});
    assert_eq!(submit(&c, &s, &s.token, again).await.status(), 202);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn own_submissions_list_with_quotas_and_private_ones_are_deleted() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    assert!(mapbench::app::suites::set_quota(&s.db, "tiny-2d", 3, 24.0).await.unwrap());
    let private = json!({"suite": "tiny-2d", "method": "mine", "publish": false});
    let a = id_of(submit(&c, &s, &s.token, private.clone()).await).await;
    let b = id_of(submit(&c, &s, &s.token, private.clone()).await).await;
    let published = id_of(submit(&c, &s, &s.token, json!({"suite": "tiny-2d", "method": "mine"})).await).await;
    for id in [a, b, published] {
        wait_scored(&c, &s, id).await;
    }

    // The listing: newest first, with the quota used up.
    let (status, body) = api(&c, &s, reqwest::Method::GET, "/api/v1/submissions?mine=true", &s.token).await;
    assert_eq!(status, 200, "{body}");
    let own: Value = serde_json::from_str(&body).unwrap();
    let ids: Vec<i64> = own["submissions"].as_array().unwrap().iter().map(|x| x["id"].as_i64().unwrap()).collect();
    assert_eq!(ids, [published, b, a]);
    let first = &own["submissions"][0];
    assert_eq!((first["suite"].as_str(), first["status"].as_str()), (Some("tiny-2d"), Some("done")));
    assert_eq!((first["public"].as_bool(), own["submissions"][1]["public"].as_bool()), (Some(true), Some(false)));
    assert_eq!(first["url"], format!("/api/v1/submissions/{published}"));
    let quota = own["quotas"].as_array().unwrap().iter().find(|q| q["suite"] == "tiny-2d").unwrap().clone();
    assert_eq!((quota["count"].as_i64(), quota["used"].as_i64(), quota["left"].as_i64()), (Some(3), Some(3), Some(0)));
    assert!(quota["next_free_at"].as_i64().is_some(), "{quota}");
    let (status, _) = api(&c, &s, reqwest::Method::GET, "/api/v1/submissions", &s.token).await;
    assert_eq!(status, 400, "only ?mine=true is listed");
    let status = c.get(s.url("/api/v1/submissions?mine=true")).send().await.unwrap().status();
    assert_eq!(status, 401);

    // Deleting: a private, scored one of one's own, with everything of it.
    let bob = token_for(&s, "bob").await;
    let (status, _) = api(&c, &s, reqwest::Method::DELETE, &format!("/api/v1/submissions/{a}"), &bob).await;
    assert_eq!(status, 404, "not bob's");
    assert!(count(&s, "SELECT count(*) FROM posteriors WHERE submission_id = ?", a).await > 0);
    let (status, body) = api(&c, &s, reqwest::Method::DELETE, &format!("/api/v1/submissions/{a}"), &s.token).await;
    assert_eq!(status, 204, "{body}");
    for table in ["submissions WHERE id", "posteriors WHERE submission_id", "evaluations WHERE submission_id"] {
        assert_eq!(count(&s, &format!("SELECT count(*) FROM {table} = ?"), a).await, 0, "{table}");
    }
    let (status, _) = api(&c, &s, reqwest::Method::GET, &format!("/api/v1/submissions/{a}"), &s.token).await;
    assert_eq!(status, 404);
    assert_eq!(count(&s, "SELECT count(*) FROM submissions WHERE id = ?", b).await, 1, "nothing else is lost");
    // A published one is withdrawn first.
    let (status, body) =
        api(&c, &s, reqwest::Method::DELETE, &format!("/api/v1/submissions/{published}"), &s.token).await;
    assert_eq!(status, 409);
    assert!(body.contains("withdraw it first"), "{body}");
    // The deleted one's quota place stays taken.
    let r = submit(&c, &s, &s.token, json!({"suite": "tiny-2d", "method": "mine", "allow_duplicate": true})).await;
    assert_eq!(r.status(), 429, "deleting is no way round the quota");
    let (_, body) = api(&c, &s, reqwest::Method::GET, "/api/v1/submissions?mine=true", &s.token).await;
    let own: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(own["submissions"].as_array().unwrap().len(), 2);
    assert_eq!(own["quotas"][0]["left"], 0);

    // The pages: /account lists them; the delete button takes the CSRF value.
    let no_redirect = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    let signed_in = sign_in_with_token(&no_redirect, &s, &s.token, "/account").await;
    let session = set_cookie(&signed_in, "mapbench_session").expect("a session cookie");
    let page = c.get(s.url("/account")).header("cookie", &session).send().await.unwrap().text().await.unwrap();
    assert!(page.contains(&format!(r#"<a href="/submissions/{b}">#{b}</a>"#)), "{page}");
    assert!(page.contains(&format!(r#"action="/submissions/{b}/delete""#)), "a private one has a delete button");
    assert!(!page.contains(&format!(r#"action="/submissions/{published}/delete""#)), "a published one has none");
    assert!(page.contains(r#"<td class="num quota-left">0</td>"#), "{page}");
    let csrf = common::csrf_in(&page);
    let delete = |fields: Vec<(&'static str, String)>| {
        no_redirect.post(s.url(&format!("/submissions/{b}/delete"))).header("cookie", &session).form(&fields).send()
    };
    let r = delete(vec![]).await.unwrap();
    assert!(r.status().is_client_error(), "without the CSRF value: {}", r.status());
    assert_eq!(count(&s, "SELECT count(*) FROM submissions WHERE id = ?", b).await, 1);
    let r = delete(vec![("csrf", csrf)]).await.unwrap();
    assert_eq!(r.status(), StatusCode::SEE_OTHER);
    assert_eq!(r.headers()["location"], "/account#submissions");
    assert_eq!(count(&s, "SELECT count(*) FROM submissions WHERE id = ?", b).await, 0);
    s.stop().await;
}
