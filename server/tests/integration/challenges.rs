//! Challenge suites on a real server: each participant's first call makes
//! problems of their own, which nobody else sees; they upload once, before
//! their deadline, and are scored against truth nobody ever saw; the
//! leaderboard ranks the mean over each row's own instances.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use common::{post_submission, token_for, wait_scored_as, zip_of};
use mapbench::app::challenges::{Challenge, Generator};
use mapbench_evaluator::formats::write_estimate;
use mapbench_evaluator::solve::{Method, Options, solve};
use serde_json::{Value, json};

const RULES: Challenge =
    Challenge { generator: Generator { poses: 60, avg_degree: 2.6 }, instances: 2, deadline_hours: 1.0 };

async fn get(c: &reqwest::Client, url: String, token: Option<&str>) -> (u16, Value) {
    let mut req = c.get(url);
    if let Some(t) = token {
        req = req.bearer_auth(t);
    }
    let r = req.send().await.unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

fn slugs(v: &Value) -> Vec<String> {
    v["datasets"].as_array().unwrap().iter().map(|d| d["slug"].as_str().unwrap().to_owned()).collect()
}

/// A participant's posteriors: each instance downloaded and solved with Gauss-Newton.
async fn solved_archive(c: &reqwest::Client, s: &common::TestServer, token: &str, set: &Value) -> Vec<u8> {
    let mut entries = Vec::new();
    for d in set["datasets"].as_array().unwrap() {
        let slug = d["slug"].as_str().unwrap();
        let r = c.get(s.url(d["problem_url"].as_str().unwrap())).bearer_auth(token).send().await.unwrap();
        assert_eq!(r.status(), 200, "{slug}");
        let text = r.bytes().await.unwrap();
        let problem = mapbench_evaluator::read_problem(slug, &text, None).unwrap();
        let posterior = write_estimate(&solve(&problem, &Options::new(Method::GaussNewton)).estimate);
        entries.push((format!("{slug}.g2o"), posterior.into_bytes()));
    }
    zip_of(&entries)
}

/// Asks for a participant's instances (the first call answers 202 while a
/// worker draws them) and waits until they are drawn.
async fn drawn(c: &reqwest::Client, s: &common::TestServer, token: &str) -> Value {
    for _ in 0..600 {
        let (status, set) = get(c, s.url("/api/v1/suites/duel/instances"), Some(token)).await;
        match set["status"].as_str() {
            Some("ready") => {
                assert_eq!(status, 200, "{set}");
                return set;
            }
            Some("drawing") => {
                assert_eq!(status, 202, "{set}");
                assert_eq!((&set["issued_at"], &set["datasets"]), (&Value::Null, &json!([])), "no clock yet");
            }
            _ => panic!("{status}: {set}"),
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    panic!("the instances were not drawn within 30 s");
}

/// Waits until the worker has prepared every instance of a set (their optima are known).
async fn wait_prepared(c: &reqwest::Client, s: &common::TestServer, token: &str) {
    for _ in 0..600 {
        let (_, set) = get(c, s.url("/api/v1/suites/duel/instances"), Some(token)).await;
        if set["datasets"].as_array().unwrap().iter().all(|d| d["ready"] == true) {
            return;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    panic!("the instances were not prepared within 60 s");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_participant_gets_instances_of_their_own_and_one_upload_before_the_deadline() {
    let s = common::start().await;
    mapbench::app::challenges::create(&s.db, "duel", "Duel", "Two problems each.", &RULES).await.unwrap();
    let err = mapbench::app::challenges::create(&s.db, "duel", "Again", "", &RULES).await.unwrap_err();
    assert!(err.to_string().contains("already"), "{err}");
    let (ann, ben) = (token_for(&s, "ann").await, token_for(&s, "ben").await);
    let c = reqwest::Client::new();

    // The suite says how it works, and lists nobody's instances to anybody else.
    let (_, suite) = get(&c, s.url("/api/v1/suites/duel"), None).await;
    assert_eq!(suite["kind"], "challenge");
    assert_eq!(suite["challenge"]["instances"], 2);
    assert_eq!(suite["challenge"]["instances_url"], "/api/v1/suites/duel/instances");
    assert_eq!(slugs(&suite), Vec::<String>::new());
    let (status, _) = get(&c, s.url("/api/v1/suites/duel/instances"), None).await;
    assert_eq!(status, 401, "instances are personal");
    let (status, body) = get(&c, s.url("/api/v1/suites/tiny-2d/instances"), Some(&ann)).await;
    assert_eq!(status, 404, "{body}");
    assert!(body["error"].as_str().unwrap().contains("not a challenge"), "{body}");

    // Uploading before asking for instances is refused with what to do.
    let r =
        post_submission(&c, &s, Some(&ann), json!({"suite": "duel", "method": "early"}), zip_of(&[]), "r.zip").await;
    assert_eq!(r.status(), 403);
    assert!(r.text().await.unwrap().contains("GET /api/v1/suites/duel/instances"));

    // The first call asks for the set, a worker draws it and starts the clock; later calls show the same set.
    let a1 = drawn(&c, &s, &ann).await;
    assert_eq!(a1["deadline_at"].as_i64().unwrap() - a1["issued_at"].as_i64().unwrap(), 3_600_000);
    assert_eq!(a1["closed"], false);
    let (_, a2) = get(&c, s.url("/api/v1/suites/duel/instances"), Some(&ann)).await;
    assert_eq!((slugs(&a1), &a1["deadline_at"]), (slugs(&a2), &a2["deadline_at"]));
    assert_eq!(slugs(&a1).len(), 2);
    let b1 = drawn(&c, &s, &ben).await;
    let sha =
        |v: &Value| v["datasets"].as_array().unwrap().iter().map(|d| d["problem_sha256"].clone()).collect::<Vec<_>>();
    assert!(slugs(&b1).iter().all(|b| !slugs(&a1).contains(b)));
    assert!(sha(&b1).iter().all(|b| !sha(&a1).contains(b)), "drawn afresh for each participant");

    // Ann's instances are hers: nobody else finds them.
    let mine = &slugs(&a1)[0];
    for (who, token) in [("ben", Some(ben.as_str())), ("anybody", None)] {
        for path in [format!("/api/v1/datasets/{mine}"), format!("/api/v1/datasets/{mine}/problem")] {
            let (status, _) = get(&c, s.url(&path), token).await;
            assert_eq!(status, 404, "{who}: {path}");
        }
        let page = c.get(s.url(&format!("/datasets/{mine}"))).send().await.unwrap();
        assert_eq!(page.status(), 404, "{who}: its page");
    }
    let (status, _) = get(&c, s.url(&format!("/api/v1/datasets/{mine}")), Some(&ann)).await;
    assert_eq!(status, 200);
    let (_, suite) = get(&c, s.url("/api/v1/suites/duel"), Some(&ann)).await;
    assert_eq!(slugs(&suite), slugs(&a1), "the suite lists the caller's own instances");
    let (_, all) = get(&c, s.url("/api/v1/suites"), Some(&ben)).await;
    let listed = all.to_string();
    assert!(slugs(&a1).iter().all(|a| !listed.contains(a.as_str())), "{listed}");

    // Each uploads once, scored against their own hidden truth.
    wait_prepared(&c, &s, &ann).await;
    wait_prepared(&c, &s, &ben).await;
    let ann_archive = solved_archive(&c, &s, &ann, &a1).await;
    let wrong =
        post_submission(&c, &s, Some(&ben), json!({"suite": "duel", "method": "B"}), ann_archive.clone(), "r.zip")
            .await;
    assert_eq!(wrong.status(), 422, "ann's posteriors are not ben's instances");
    let mut ids = Vec::new();
    for (token, set, method, archive) in
        [(&ann, &a1, "Ann GN", ann_archive), (&ben, &b1, "Ben GN", solved_archive(&c, &s, &ben, &b1).await)]
    {
        let r =
            post_submission(&c, &s, Some(token), json!({"suite": "duel", "method": method}), archive, "r.zip").await;
        assert_eq!(r.status(), 202, "{method}");
        let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
        let v = wait_scored_as(&c, &s, id, token).await;
        assert_eq!(v["status"], "done", "{v}");
        let results = v["results"].as_array().unwrap();
        assert_eq!(results.len(), 2, "{v}");
        for r in results {
            assert!(slugs(set).contains(&r["dataset"].as_str().unwrap().to_owned()), "{r}");
            assert!(r["mse_xy"].is_number(), "scored against the truth: {r}");
        }
        ids.push(id);
    }
    let again = post_submission(
        &c,
        &s,
        Some(&ann),
        json!({"suite": "duel", "method": "again"}),
        solved_archive(&c, &s, &ann, &a1).await,
        "r.zip",
    )
    .await;
    assert_eq!(again.status(), 403);
    assert!(again.text().await.unwrap().contains("one submission per participant"));

    // The board: one column, the mean over each row's own instances, with the baselines over all four.
    let (_, board) = get(&c, s.url("/api/v1/suites/duel/leaderboard"), None).await;
    assert_eq!(board["datasets"], json!(["mean over instances"]), "{board}");
    let rows = board["rows"].as_array().unwrap();
    for id in &ids {
        let row = rows.iter().find(|r| r["submission_id"] == *id).unwrap_or_else(|| panic!("{id}: {board}"));
        assert!(row["rank"].is_number(), "{row}");
    }
    let baselines = rows.iter().filter(|r| r["baseline"] == true).count();
    assert_eq!(baselines, 4, "{board}");
    let page = c.get(s.url("/suites/duel")).send().await.unwrap().text().await.unwrap();
    assert!(page.contains("Ann GN") && page.contains("Ben GN"), "the page ranks the participants");
    assert!(slugs(&a1).iter().all(|a| !page.contains(a.as_str())), "and names nobody's instances");

    // Each participant's own submission is ranked on its own instances.
    for (id, token) in ids.iter().zip([&ann, &ben]) {
        let (_, v) = get(&c, s.url(&format!("/api/v1/submissions/{id}")), Some(token)).await;
        assert_eq!(v["ranked"], true, "{v}");
    }
    // A baseline's results (and maps) show each viewer their own instances only: its
    // map of somebody else's instance would draw that problem's shape.
    let gn = rows.iter().find(|r| r["method"].as_str().unwrap().starts_with("Gauss-Newton")).unwrap()["submission_id"]
        .as_i64()
        .unwrap();
    for (who, token, own) in [("ben", Some(ben.as_str()), slugs(&b1)), ("anybody", None, Vec::new())] {
        let (_, v) = get(&c, s.url(&format!("/api/v1/submissions/{gn}")), token).await;
        let mut shown: Vec<String> =
            v["results"].as_array().unwrap().iter().map(|r| r["dataset"].as_str().unwrap().to_owned()).collect();
        shown.sort();
        let mut own = own.clone();
        own.sort();
        assert_eq!(shown, own, "{who}");
        let mut req = c.get(s.url(&format!("/submissions/{gn}")));
        if let Some(t) = token {
            req = req.bearer_auth(t);
        }
        let page = req.send().await.unwrap().text().await.unwrap();
        assert!(slugs(&a1).iter().all(|a| !page.contains(a.as_str())), "{who}: the baseline's page");
    }
    // Ann's published submission shows her results, as published results do.
    let (_, v) = get(&c, s.url(&format!("/api/v1/submissions/{}", ids[0])), Some(&ben)).await;
    assert_eq!(v["results"].as_array().unwrap().len(), 2);
    // Through every route that a crawl reaches, as Ben and as anybody: Ann's
    // problems nowhere, and her instances' names only on her own submission
    // (and in the 404 of a path that names one, which says what was asked for).
    let own_submission = [format!("/submissions/{}", ids[0]), format!("/api/v1/submissions/{}", ids[0])];
    let found = |path: &str, body: &str| {
        let mut found: Vec<String> =
            sha(&a1).iter().filter_map(Value::as_str).filter(|h| body.contains(*h)).map(str::to_owned).collect();
        if !own_submission.iter().any(|p| path.starts_with(p.as_str())) {
            let named = |a: &String| body.contains(a.as_str()) && !path.contains(a.as_str());
            found.extend(slugs(&a1).into_iter().filter(named));
        }
        found
    };
    let start: Vec<String> = ["/", "/api/v1/suites", "/suites/duel", "/api/v1/suites/duel/leaderboard?format=csv"]
        .into_iter()
        .map(String::from)
        .chain(ids.iter().map(|id| format!("/submissions/{id}")))
        .chain([format!("/submissions/{gn}"), format!("/compare?a={}&b={gn}", ids[0])])
        .collect();
    for token in [Some(ben.as_str()), None] {
        let read = crate::leaks::crawl(&s, &found, token, &start).await;
        assert!(read > 20, "the crawl read {read} pages");
    }

    // Past the deadline uploads are closed (a later participant's, here).
    let carl = token_for(&s, "carl").await;
    let c1 = drawn(&c, &s, &carl).await;
    sqlx::query("UPDATE challenge_sets SET deadline_at = issued_at - 1 WHERE account_id = (SELECT id FROM accounts WHERE name = 'carl')")
        .execute(&s.pool)
        .await
        .unwrap();
    let (_, closed) = get(&c, s.url("/api/v1/suites/duel/instances"), Some(&carl)).await;
    assert_eq!(closed["closed"], true);
    wait_prepared(&c, &s, &carl).await;
    let late = post_submission(
        &c,
        &s,
        Some(&carl),
        json!({"suite": "duel", "method": "late"}),
        solved_archive(&c, &s, &carl, &c1).await,
        "r.zip",
    )
    .await;
    assert_eq!(late.status(), 403);
    assert!(late.text().await.unwrap().contains("deadline"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_participant_draws_their_instances_from_the_web_page_with_a_post() {
    let s = common::start().await;
    mapbench::app::challenges::create(&s.db, "duel", "Duel", "", &RULES).await.unwrap();
    let c = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    let page = c.get(s.url("/suites/duel/instances")).send().await.unwrap().text().await.unwrap();
    assert!(page.contains("Sign in</a> to draw your instances"), "{page}");
    assert!(c.get(s.url("/suites/tiny-2d/instances")).send().await.unwrap().status() == 404);

    let ann = token_for(&s, "ann").await;
    let signed_in = common::sign_in_with_token(&c, &s, &ann, "/").await;
    let session = common::set_cookie(&signed_in, "mapbench_session").expect("a session cookie");
    let page = c.get(s.url("/suites/duel/instances")).header("cookie", &session).send().await.unwrap();
    let page = page.text().await.unwrap();
    assert!(page.contains("Draw my 2 instances"), "{page}");
    // Looking does not start the clock.
    let (_, suite) = get(&c, s.url("/api/v1/suites/duel"), Some(&ann)).await;
    assert_eq!(slugs(&suite).len(), 0);
    let csrf = common::csrf_in(&page);
    let bad = c
        .post(s.url("/suites/duel/instances"))
        .header("cookie", &session)
        .form(&[("csrf", "forged")])
        .send()
        .await
        .unwrap();
    assert_eq!(bad.status(), 403, "a forged form draws nothing");
    let asked = c
        .post(s.url("/suites/duel/instances"))
        .header("cookie", &session)
        .form(&[("csrf", csrf.as_str())])
        .send()
        .await
        .unwrap();
    assert_eq!(asked.status(), 303);
    let set = drawn(&c, &s, &ann).await;
    let page = c.get(s.url("/suites/duel/instances")).header("cookie", &session).send().await.unwrap();
    let page = page.text().await.unwrap();
    assert_eq!(slugs(&set).len(), 2);
    for slug in slugs(&set) {
        assert!(page.contains(&format!("/api/v1/datasets/{slug}/problem")), "{page}");
    }
    assert!(page.contains("upload by"), "{page}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_set_the_server_failed_to_draw_is_drawn_again_from_the_page() {
    let s = common::start().await;
    mapbench::app::challenges::create(&s.db, "duel", "Duel", "", &RULES).await.unwrap();
    let ann = token_for(&s, "ann").await;
    let c = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    // The worker cannot write the truth: a file stands where the truth dir was.
    let aside = s.paths.truth_dir.with_extension("aside");
    std::fs::rename(&s.paths.truth_dir, &aside).unwrap();
    std::fs::write(&s.paths.truth_dir, b"not a folder").unwrap();
    let (status, first) = get(&c, s.url("/api/v1/suites/duel/instances"), Some(&ann)).await;
    assert_eq!((status, &first["status"]), (202, &json!("drawing")), "{first}");
    let mut failed = Value::Null;
    for _ in 0..300 {
        let (_, v) = get(&c, s.url("/api/v1/suites/duel/instances"), Some(&ann)).await;
        if v["status"] == "failed" {
            failed = v;
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    assert_eq!(failed["status"], "failed", "the job gives up after its retries");
    assert!(failed["error"].as_str().unwrap().contains("could not draw"), "{failed}");
    assert_eq!(failed["issued_at"], Value::Null, "no clock for a set never drawn");
    // Mended, the page's button draws it again.
    std::fs::remove_file(&s.paths.truth_dir).unwrap();
    std::fs::rename(&aside, &s.paths.truth_dir).unwrap();
    let signed_in = common::sign_in_with_token(&c, &s, &ann, "/").await;
    let session = common::set_cookie(&signed_in, "mapbench_session").expect("a session cookie");
    let page = c.get(s.url("/suites/duel/instances")).header("cookie", &session).send().await.unwrap();
    let page = page.text().await.unwrap();
    assert!(page.contains("could not draw") && page.contains("Try again"), "{page}");
    let again = c
        .post(s.url("/suites/duel/instances"))
        .header("cookie", &session)
        .form(&[("csrf", common::csrf_in(&page).as_str())])
        .send()
        .await
        .unwrap();
    assert_eq!(again.status(), 303);
    let set = drawn(&c, &s, &ann).await;
    assert_eq!(slugs(&set).len(), 2);
}
