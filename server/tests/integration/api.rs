//! The REST API against a real server (port 0, a real SQLite file, a real
//! worker): the whole loop, every kind of bad upload, and the hidden truth.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use common::{post_submission, six_digits, targz_of, wait_scored, zip_of};
use mapbench_evaluator::{Named, evaluate, read_estimate};
use serde_json::{Value, json};

fn client() -> reqwest::Client {
    reqwest::Client::new()
}

async fn get_json(c: &reqwest::Client, url: String) -> Value {
    let r = c.get(&url).send().await.unwrap();
    assert_eq!(r.status(), 200, "GET {url}");
    r.json().await.unwrap()
}

async fn count(pool: &sqlx::SqlitePool, table: &str) -> i64 {
    sqlx::query_scalar(sqlx::AssertSqlSafe(format!("SELECT count(*) FROM {table}"))).fetch_one(pool).await.unwrap()
}

fn tiny_archive(s: &common::TestServer) -> Vec<(String, Vec<u8>)> {
    ["tiny-a", "tiny-b"].iter().map(|d| (format!("{d}.g2o"), s.file(d).solved().into_bytes())).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_whole_loop_upload_score_rank() {
    let s = common::start().await;
    let c = client();

    let suites = get_json(&c, s.url("/api/v1/suites")).await;
    let tiny = suites["suites"].as_array().unwrap().iter().find(|x| x["slug"] == "tiny-2d").unwrap();
    let slugs: Vec<&str> = tiny["datasets"].as_array().unwrap().iter().map(|d| d["slug"].as_str().unwrap()).collect();
    assert_eq!(slugs, ["tiny-a", "tiny-b"]);
    let one = get_json(&c, s.url("/api/v1/suites/tiny-2d")).await;
    assert_eq!(one["datasets"].as_array().unwrap().len(), 2);

    let meta = json!({
        "suite": "tiny-2d", "method": "My GN", "description": "plain Gauss-Newton",
        "paper_url": "https://example.org/paper", "hardware": {"cpu": "test", "cores": 2},
        "parameters": "defaults", "timings": {"tiny-a": 0.5, "tiny-b": 0.25}, "reference_seconds": 0.1,
        "publish": true
    });
    let r = post_submission(&c, &s, Some(&s.token), meta, zip_of(&tiny_archive(&s)), "results.zip").await;
    assert_eq!(r.status(), 202);
    let body: Value = r.json().await.unwrap();
    let id = body["id"].as_i64().unwrap();
    assert_eq!(id, 9, "the first submission after the 2 x 4 baseline rows: ids are not used up");
    assert_eq!(body["status_url"], format!("/api/v1/submissions/{id}"));

    let done = wait_scored(&c, &s, id).await;
    assert_eq!(done["status"], "done", "{done}");
    assert!(done["error"].is_null());
    assert_eq!(done["hardware"], json!({"cpu": "test", "cores": 2}));
    assert_eq!(done["parameters"], "defaults");
    assert_eq!(done["reference_seconds"], 0.1);
    let results = done["results"].as_array().unwrap();
    assert_eq!(results.len(), 2);
    for r in results {
        for key in [
            "dataset",
            "chi2",
            "chi2_truth",
            "chi2_ratio",
            "chi2_optimum",
            "mse_xy",
            "mse_theta",
            "mse_xy_optimum",
            "mse_theta_optimum",
            "solved",
            "evaluator_version",
        ] {
            assert!(!r[key].is_null(), "result lacks {key}: {r}");
        }
        assert_eq!(r["solved"], true, "the Gauss-Newton minimum is within 1% of the optimum");
        assert_eq!(r["evaluator_version"], mapbench_evaluator::VERSION);
        // Local evaluation (on the problem as downloaded) equals official evaluation.
        let slug = r["dataset"].as_str().unwrap();
        let f = s.file(slug);
        let text =
            c.get(s.url(&format!("/api/v1/datasets/{slug}/problem"))).send().await.unwrap().text().await.unwrap();
        let problem = mapbench_evaluator::read_problem("problem", text.as_bytes(), None).unwrap();
        let post = read_estimate("p", f.solved().as_bytes(), None).unwrap();
        let local = evaluate(
            &problem,
            Named { name: "p", estimate: &post },
            Some(Named { name: "t", estimate: &f.truth }),
            None,
        )
        .unwrap();
        let local = serde_json::to_value(&local).unwrap();
        for key in ["chi2", "chi2_truth", "chi2_ratio", "mse_xy", "mse_theta", "rmse_xy"] {
            assert_eq!(r[key], local[key], "{key}");
        }
    }
    assert_eq!(results[0]["seconds"], 0.5);
    // Published numbers are the stored ones to the last bit (serde_json parses with float_roundtrip).
    let stored: Vec<String> = sqlx::query_scalar("SELECT scores FROM evaluations WHERE submission_id = ?")
        .bind(id)
        .fetch_all(&s.pool)
        .await
        .unwrap();
    for r in results {
        for key in ["chi2", "chi2_truth", "mse_xy", "chi2_optimum", "mse_theta_optimum"] {
            let text = format!("\"{key}\":{}", r[key]);
            assert!(stored.iter().any(|t| t.contains(&text)), "{text} not in the stored scores");
        }
    }
    // Per-vertex numbers (worst vertex, alignment onto the truth) are published for training datasets only.
    let (a, b) = (&results[0], &results[1]);
    assert_eq!((a["dataset"].as_str(), b["dataset"].as_str()), (Some("tiny-a"), Some("tiny-b")));
    for key in ["max_error_xy", "max_error_xy_id", "alignment_angle", "alignment_translation", "max_error_xy_optimum"] {
        assert!(!a[key].is_null(), "training dataset lacks {key}");
        assert!(b.get(key).is_none(), "hidden dataset publishes {key}");
    }
    // A stored score that no row of metrics.rs lists (a new one of a later
    // evaluator, say) is withheld from the hidden dataset until it is listed.
    sqlx::query("UPDATE evaluations SET scores = json_set(scores, '$.worst_edge_id', 7) WHERE submission_id = ?")
        .bind(id)
        .execute(&s.pool)
        .await
        .unwrap();
    let again = get_json(&c, s.url(&format!("/api/v1/submissions/{id}"))).await;
    let (a, b) = (&again["results"][0], &again["results"][1]);
    assert_eq!(a["worst_edge_id"], 7, "a training dataset shows every stored score");
    assert!(b.get("worst_edge_id").is_none(), "hidden dataset publishes a score nobody listed: {b}");
    assert!(!b["chi2"].is_null() && !b["poses"].is_null(), "listed scores and the problem's numbers still show");

    // On the leaderboard, beside the four baselines and the ground-truth row.
    let board = get_json(&c, s.url("/api/v1/suites/tiny-2d/leaderboard")).await;
    assert_eq!(board["metric"], "chi2");
    assert_eq!(board["lower_is_better"], true);
    let rows = board["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 6, "4 baselines, the submission, the truth row");
    assert_eq!(rows.iter().filter(|r| r["baseline"] == true).count(), 4);
    let truth = rows.last().unwrap();
    assert_eq!(truth["ground_truth"], true);
    assert!(truth["rank"].is_null());
    let mine = rows.iter().find(|r| r["submission_id"] == id).unwrap();
    assert_eq!(mine["method"], "My GN");
    // The same minimum as the Gauss-Newton baseline: the same rank in every column, and first overall.
    let gn = rows.iter().find(|r| r["method"].as_str().unwrap().starts_with("Gauss-Newton")).unwrap();
    for d in ["tiny-a", "tiny-b"] {
        assert_eq!(mine["values"][d]["rank"], 1, "{d}: {mine}");
        assert_eq!(mine["values"][d]["rank"], gn["values"][d]["rank"]);
    }
    assert_eq!(mine["rank"], 1);
    assert_eq!(mine["average_rank"], 1.0);
    let initial = rows.iter().find(|r| r["method"].as_str().unwrap().starts_with("Initial")).unwrap();
    assert_eq!(initial["rank"], 5, "the initial estimate is last of the five ranked rows");
    // Rows come in rank order.
    let ranks: Vec<i64> = rows.iter().filter_map(|r| r["rank"].as_i64()).collect();
    assert!(ranks.windows(2).all(|w| w[0] <= w[1]), "{ranks:?}");

    // Another metric, and CSV.
    let by_mse = get_json(&c, s.url("/api/v1/suites/tiny-2d/leaderboard?metric=mse_xy")).await;
    assert_eq!(by_mse["metric"], "mse_xy");
    let truth = by_mse["rows"].as_array().unwrap().iter().find(|r| r["ground_truth"] == true).unwrap().clone();
    assert_eq!(truth["values"]["tiny-a"]["value"], 0.0);
    let by_time = get_json(&c, s.url("/api/v1/suites/tiny-2d/leaderboard?metric=normalized_seconds")).await;
    let rows = by_time["rows"].as_array().unwrap();
    let mine = rows.iter().find(|r| r["submission_id"] == id).unwrap();
    assert_eq!(mine["values"]["tiny-a"]["value"], 0.5 / 0.1, "reported / reference seconds");
    let gn = rows.iter().find(|r| r["method"].as_str().unwrap().starts_with("Gauss-Newton")).unwrap();
    assert_eq!(gn["values"]["tiny-a"]["value"], 1.0, "the reference solver on the first dataset, by definition");
    let by_solved = get_json(&c, s.url("/api/v1/suites/tiny-2d/leaderboard?metric=solved")).await;
    assert_eq!(by_solved["lower_is_better"], false);
    let csv = c.get(s.url("/api/v1/suites/tiny-2d/leaderboard?format=csv")).send().await.unwrap();
    assert_eq!(csv.status(), 200);
    assert!(csv.headers()["content-type"].to_str().unwrap().starts_with("text/csv"));
    let csv = csv.text().await.unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(
        lines[0],
        "rank,method,submission_id,baseline,ground_truth,average_rank,tiny-a,tiny-a_rank,tiny-b,tiny-b_rank"
    );
    assert_eq!(lines.len(), 7);
    assert!(csv.contains(&format!(",My GN,{id},false,false,1,")), "{csv}");
    let bad = c.get(s.url("/api/v1/suites/tiny-2d/leaderboard?metric=nope")).send().await.unwrap();
    assert_eq!(bad.status(), 400);
    assert!(bad.text().await.unwrap().contains("unknown metric 'nope'"));

    assert_eq!(count(&s.pool, "jobs WHERE state != 'done'").await, 0, "the queue ends empty");
    s.stop().await;
}

/// Issue 19: the initial estimate solves nothing and has no time, and every
/// row's time divides by a reference on the same dataset where one exists.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn times_rank_rows_that_solve_and_divide_by_a_reference_per_dataset() {
    let s = common::start().await;
    let c = client();
    let meta = json!({
        "suite": "tiny-2d", "method": "Timed per dataset", "publish": true,
        "timings": {"tiny-a": 0.5, "tiny-b": 0.25}, "reference_seconds": 0.1,
        "reference_timings": {"tiny-a": 0.1, "tiny-b": 0.05},
    });
    let r = post_submission(&c, &s, Some(&s.token), meta, zip_of(&tiny_archive(&s)), "results.zip").await;
    assert_eq!(r.status(), 202);
    let per_dataset = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let meta = json!({
        "suite": "tiny-2d", "method": "Timed once", "publish": true,
        "timings": {"tiny-a": 0.5, "tiny-b": 0.25}, "reference_seconds": 0.1,
    });
    let r = post_submission(&c, &s, Some(&s.token), meta, zip_of(&tiny_archive(&s)), "results.zip").await;
    let once = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let done = wait_scored(&c, &s, per_dataset).await;
    assert_eq!(done["reference_timings"], json!({"tiny-a": 0.1, "tiny-b": 0.05}));
    wait_scored(&c, &s, once).await;

    let board = get_json(&c, s.url("/api/v1/suites/tiny-2d/leaderboard?metric=normalized_seconds")).await;
    let rows = board["rows"].as_array().unwrap();
    let row = |pick: &dyn Fn(&Value) -> bool| rows.iter().find(|r| pick(r)).unwrap().clone();
    let value = |r: &Value, d: &str| r["values"][d]["value"].as_f64();
    let mine = row(&|r| r["submission_id"] == per_dataset);
    assert_eq!((value(&mine, "tiny-a"), value(&mine, "tiny-b")), (Some(0.5 / 0.1), Some(0.25 / 0.05)));
    assert_eq!(mine["normalised"], "per_dataset");
    let first = row(&|r| r["submission_id"] == once);
    assert_eq!((value(&first, "tiny-a"), value(&first, "tiny-b")), (Some(0.5 / 0.1), Some(0.25 / 0.1)));
    assert_eq!(first["normalised"], "first_dataset");
    // The server's rows divide by its Gauss-Newton on each dataset: the same
    // algorithm is 1 everywhere, not only on the first dataset.
    let gn = row(&|r| r["method"].as_str().unwrap().starts_with("Gauss-Newton"));
    assert_eq!((value(&gn, "tiny-a"), value(&gn, "tiny-b")), (Some(1.0), Some(1.0)));
    assert_eq!(gn["normalised"], "per_dataset");
    for metric in ["seconds", "normalized_seconds"] {
        let board = get_json(&c, s.url(&format!("/api/v1/suites/tiny-2d/leaderboard?metric={metric}"))).await;
        let rows = board["rows"].as_array().unwrap();
        let initial = rows.iter().find(|r| r["method"].as_str().unwrap().starts_with("Initial")).unwrap();
        assert!(initial["rank"].is_null() && initial["average_rank"].is_null(), "{metric}: {initial}");
        assert!(initial["values"]["tiny-a"]["value"].is_null(), "{metric}: the initial estimate has no time");
        let last = rows.iter().rfind(|r| r["ground_truth"] != true).unwrap();
        assert_eq!(last["method"], initial["method"], "{metric}: an untimed row comes after the timed ones");
    }
    // The submission page says which rule its times follow.
    let page = c.get(s.url(&format!("/submissions/{per_dataset}"))).send().await.unwrap().text().await.unwrap();
    assert!(page.contains("per dataset: mapbench solve --reference on each dataset"), "{page}");
    // A reference on a dataset the suite does not have is refused.
    let meta = json!({"suite": "tiny-2d", "method": "Bad", "reference_timings": {"tiny-z": 0.1}});
    let r = post_submission(&c, &s, Some(&s.token), meta, zip_of(&tiny_archive(&s)), "results.zip").await;
    assert_eq!(r.status(), 422);
    assert!(r.text().await.unwrap().contains("meta.reference_timings: suite 'tiny-2d' has no dataset 'tiny-z'"));
    s.stop().await;
}

/// Issue 19: a posterior written with few digits is told so, with the chi2
/// that full precision would likely have reached.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_posterior_written_with_few_digits_is_told_what_it_lost() {
    let s = common::start().await;
    let c = client();
    let files: Vec<(String, Vec<u8>)> = ["tiny-a", "tiny-b"]
        .iter()
        .map(|d| (format!("{d}.g2o"), six_digits(&s.file(d).solved()).into_bytes()))
        .collect();
    let meta = json!({"suite": "tiny-2d", "method": "six digits"});
    let r = post_submission(&c, &s, Some(&s.token), meta, zip_of(&files), "r.zip").await;
    assert_eq!(r.status(), 202);
    let accepted: Value = r.json().await.unwrap();
    // Said at upload already.
    let notices = accepted["notices"].as_array().unwrap();
    assert!(
        notices.iter().any(|n| n.as_str().unwrap().starts_with("tiny-a.g2o is written with 6 significant digits")),
        "{accepted}"
    );
    let id = accepted["id"].as_i64().unwrap();
    let done = wait_scored(&c, &s, id).await;
    for r in done["results"].as_array().unwrap() {
        assert_eq!(r["significant_digits"], 6, "{r}");
        let (chi2, full) = (r["chi2"].as_f64().unwrap(), r["chi2_full_precision"].as_f64().unwrap());
        assert!(full <= chi2, "{r}");
        assert!(full >= r["chi2_optimum"].as_f64().unwrap() * (1.0 - 1e-9), "{r}");
    }
    let page =
        c.get(s.url(&format!("/submissions/{id}"))).bearer_auth(&s.token).send().await.unwrap().text().await.unwrap();
    assert!(page.contains("tiny-a: the posterior was written with 6 significant digits"), "{page}");
    // Full precision: nothing to say.
    let full = post_submission(
        &c,
        &s,
        Some(&s.token),
        json!({"suite": "tiny-2d", "method": "full"}),
        zip_of(&tiny_archive(&s)),
        "r.zip",
    )
    .await;
    let id = full.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let done = wait_scored(&c, &s, id).await;
    assert!(done["results"][0].get("significant_digits").is_none(), "{done}");
    s.stop().await;
}

/// Archives as macOS's and Windows's file managers make them: a folder
/// around everything, the archiver's own entries, backslashes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn archives_from_file_managers_are_taken_with_a_notice() {
    let s = common::start().await;
    let c = client();
    let (a, b) = (s.file("tiny-a").solved().into_bytes(), s.file("tiny-b").solved().into_bytes());
    let mac = vec![
        ("results/tiny-a.g2o".to_owned(), a.clone()),
        ("results/tiny-b.g2o".to_owned(), b.clone()),
        ("results/.DS_Store".to_owned(), vec![0, 0, 0, 1]),
        ("__MACOSX/results/._tiny-a.g2o".to_owned(), vec![0, 5, 22, 7]),
    ];
    let meta = json!({"suite": "tiny-2d", "method": "from a Mac"});
    let r = post_submission(&c, &s, Some(&s.token), meta, zip_of(&mac), "results.zip").await;
    assert_eq!(r.status(), 202);
    let body: Value = r.json().await.unwrap();
    let notices: Vec<&str> = body["notices"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
    assert_eq!(notices.len(), 2, "{body}");
    assert!(notices[0].starts_with("ignored 2 entries that the archiver added ("), "{body}");
    assert!(notices[0].contains("results/.DS_Store") && notices[0].contains("__MACOSX/results/._tiny-a.g2o"), "{body}");
    assert_eq!(notices[1], "read the archive's folder 'results/' as its top level");
    let id = body["id"].as_i64().unwrap();
    let done = wait_scored(&c, &s, id).await;
    assert_eq!(done["status"], "done", "{done}");
    // Kept with the submission for its owner (the web form's upload shows them on its page) ...
    assert_eq!(done["notices"], body["notices"], "{done}");
    // ... and nobody else's business.
    let url = s.url(&format!("/api/v1/submissions/{id}"));
    let r = c.post(format!("{url}/publish")).bearer_auth(&s.token).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let public: Value = c.get(&url).send().await.unwrap().json().await.unwrap();
    assert_eq!((public["public"].clone(), public["notices"].clone()), (json!(true), json!([])), "{public}");
    // Windows's separators, and its thumbnails.
    let windows = vec![
        ("out\\tiny-a.g2o".to_owned(), a.clone()),
        ("out\\tiny-b.g2o".to_owned(), b.clone()),
        ("out\\Thumbs.db".to_owned(), vec![1]),
    ];
    let meta = json!({"suite": "tiny-2d", "method": "from Windows"});
    let r = post_submission(&c, &s, Some(&s.token), meta, zip_of(&windows), "out.zip").await;
    let status = r.status();
    let body: Value = r.json().await.unwrap();
    assert_eq!(status, 202, "{body}");
    assert_eq!(body["notices"].as_array().unwrap().len(), 2, "{body}");
    // A plain upload has none.
    let plain = vec![("tiny-a.g2o".to_owned(), a.clone()), ("tiny-b.g2o".to_owned(), b.clone())];
    let meta = json!({"suite": "tiny-2d", "method": "plain"});
    let body: Value =
        post_submission(&c, &s, Some(&s.token), meta, zip_of(&plain), "r.zip").await.json().await.unwrap();
    assert_eq!(body["notices"], json!([]));
    // A wrong name is told what the suite expects.
    let wrong = vec![("tiny-a.g2o".to_owned(), a), ("tiny-c.g2o".to_owned(), b)];
    let meta = json!({"suite": "tiny-2d", "method": "wrong"});
    let r = post_submission(&c, &s, Some(&s.token), meta, zip_of(&wrong), "r.zip").await;
    assert_eq!(r.status(), 422);
    let error = r.json::<Value>().await.unwrap()["error"].as_str().unwrap().to_owned();
    assert!(error.contains("has no dataset 'tiny-c' (it expects tiny-a.g2o, tiny-b.g2o)"), "{error}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tar_gz_and_single_file_uploads() {
    let s = common::start().await;
    let c = client();
    let r = post_submission(
        &c,
        &s,
        Some(&s.token),
        json!({"suite": "tiny-2d", "method": "tgz"}),
        targz_of(&tiny_archive(&s)),
        "r.tar.gz",
    )
    .await;
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    assert_eq!(wait_scored(&c, &s, id).await["status"], "done");

    // One bare g2o file for a one-dataset suite; its truth as the posterior.
    let truth = s.file("solo-a").truth_text();
    let r = post_submission(
        &c,
        &s,
        Some(&s.token),
        json!({"suite": "solo", "method": "truth"}),
        truth.into_bytes(),
        "solo-a.g2o",
    )
    .await;
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let done = wait_scored(&c, &s, id).await;
    assert_eq!(done["status"], "done");
    let r = &done["results"][0];
    assert_eq!(r["chi2"], r["chi2_truth"], "the truth's own chi2");
    assert_eq!(r["chi2_ratio"], 1.0);
    assert_eq!(r["mse_xy"], 0.0);
    // A folder inside the archive is fine; so is a trace file.
    let mut files: Vec<(String, Vec<u8>)> =
        tiny_archive(&s).into_iter().map(|(n, c)| (format!("out/{n}"), c)).collect();
    files.push(("out/tiny-a.steps.csv".into(), b"step,seconds\n0,0.1\n".to_vec()));
    let r = post_submission(
        &c,
        &s,
        Some(&s.token),
        json!({"suite": "tiny-2d", "method": "folder"}),
        zip_of(&files),
        "r.zip",
    )
    .await;
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    assert_eq!(wait_scored(&c, &s, id).await["status"], "done");
    assert_eq!(count(&s.pool, "submission_files").await, 1);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_uploads_are_refused_with_a_reason_and_store_nothing() {
    let s = common::start().await;
    let c = client();
    let good = tiny_archive(&s);
    let meta = json!({"suite": "tiny-2d", "method": "m"});
    let a_only: Vec<(String, Vec<u8>)> = good.iter().take(1).cloned().collect();
    let with = |extra: (&str, Vec<u8>)| {
        let mut v = good.clone();
        v.push((extra.0.to_owned(), extra.1));
        v
    };
    let replace_b = |content: String| vec![good[0].clone(), ("tiny-b.g2o".to_owned(), content.into_bytes())];
    // A posterior that misses its last vertex, one in 3D, one with a bad number.
    let b = s.file("tiny-b").solved();
    let mut lines: Vec<&str> = b.lines().collect();
    lines.pop();
    let missing_vertex = lines.join("\n") + "\n";
    let three_d = "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\n".to_owned();
    let bad_number = b.replacen("VERTEX_SE2 1 ", "VERTEX_SE2 1 nan", 1);

    let before =
        (count(&s.pool, "submissions").await, count(&s.pool, "jobs").await, count(&s.pool, "posteriors").await);
    // (token, meta, archive, expected status, expected words of the message)
    type Case<'a> = (Option<&'a str>, Value, Vec<u8>, u16, &'a str);
    let cases: Vec<Case> = vec![
        (None, meta.clone(), zip_of(&good), 401, "API token is required"),
        (Some("mb_0000"), meta.clone(), zip_of(&good), 401, "not valid"),
        (Some(&s.token), json!({"method": "m"}), zip_of(&good), 400, "suite"),
        (Some(&s.token), json!({"suite": "nope", "method": "m"}), zip_of(&good), 404, "no suite 'nope'"),
        (Some(&s.token), json!({"suite": "tiny-2d", "method": ""}), zip_of(&good), 422, "meta.method"),
        (Some(&s.token), json!({"suite": "tiny-2d", "method": "m\u{0}"}), zip_of(&good), 422, "NUL character"),
        (
            Some(&s.token),
            json!({"suite": "tiny-2d", "method": "m", "description": "a\u{0}b"}),
            zip_of(&good),
            422,
            "meta.description",
        ),
        (Some(&s.token), json!({"suite": "tiny-2d", "method": "m", "extra": 1}), zip_of(&good), 400, "unknown field"),
        (
            Some(&s.token),
            json!({"suite": "tiny-2d", "method": "m", "paper_url": "javascript:alert(1)"}),
            zip_of(&good),
            422,
            "paper_url",
        ),
        (
            Some(&s.token),
            json!({"suite": "tiny-2d", "method": "m", "timings": {"zzz": 1.0}}),
            zip_of(&good),
            422,
            "no dataset 'zzz'",
        ),
        (
            Some(&s.token),
            json!({"suite": "tiny-2d", "method": "m", "timings": {"tiny-a": -1.0}}),
            zip_of(&good),
            422,
            "meta.timings.tiny-a",
        ),
        (Some(&s.token), meta.clone(), zip_of(&a_only), 422, "no posterior for dataset(s) tiny-b"),
        (Some(&s.token), meta.clone(), zip_of(&with(("zzz.g2o", b"x".to_vec()))), 422, "no dataset 'zzz'"),
        (Some(&s.token), meta.clone(), zip_of(&with(("notes.txt", b"x".to_vec()))), 422, "archive entry 'notes.txt'"),
        (Some(&s.token), meta.clone(), zip_of(&with(("../tiny-a.g2o", b"x".to_vec()))), 400, "'..'"),
        (Some(&s.token), meta.clone(), zip_of(&replace_b(missing_vertex)), 422, "dataset tiny-b: tiny-b.g2o"),
        (Some(&s.token), meta.clone(), zip_of(&replace_b(three_d)), 422, "3D but the problem is 2D"),
        (Some(&s.token), meta.clone(), zip_of(&replace_b(bad_number)), 422, "tiny-b.g2o:2:"),
        (Some(&s.token), meta.clone(), b"PK\x03\x04 broken".to_vec(), 400, "not a readable zip"),
        (Some(&s.token), meta.clone(), vec![0x1f, 0x8b, 0, 0], 400, "tar.gz"),
        (Some(&s.token), meta.clone(), b"VERTEX_SE2 0 0 0 0\n".to_vec(), 400, "has 2 datasets"),
        (Some(&s.token), meta.clone(), Vec::new(), 400, "empty"),
    ];
    for (token, meta, archive, status, needle) in cases {
        let r = post_submission(&c, &s, token, meta.clone(), archive, "a.zip").await;
        let code = r.status().as_u16();
        let body: Value = r.json().await.unwrap();
        let msg = body["error"].as_str().unwrap_or_default().to_owned();
        assert_eq!(code, status, "{meta}: {msg}");
        assert!(msg.contains(needle), "{meta}: expected '{needle}' in '{msg}'");
    }
    // The meta part is not JSON; an unknown part; no archive.
    let form = reqwest::multipart::Form::new()
        .text("meta", "{not json")
        .part("archive", reqwest::multipart::Part::bytes(zip_of(&good)));
    let r = c.post(s.url("/api/v1/submissions")).bearer_auth(&s.token).multipart(form).send().await.unwrap();
    assert_eq!(r.status(), 400);
    assert!(r.text().await.unwrap().contains("not valid metadata JSON"));
    let form = reqwest::multipart::Form::new().text("meta", meta.to_string()).text("surprise", "1");
    let r = c.post(s.url("/api/v1/submissions")).bearer_auth(&s.token).multipart(form).send().await.unwrap();
    assert_eq!(r.status(), 400);
    assert!(r.text().await.unwrap().contains("unexpected multipart part 'surprise'"));
    let form = reqwest::multipart::Form::new().text("meta", meta.to_string());
    let r = c.post(s.url("/api/v1/submissions")).bearer_auth(&s.token).multipart(form).send().await.unwrap();
    assert_eq!(r.status(), 400);
    assert!(r.text().await.unwrap().contains(
        "archive\\\" part (zip, tar.gz or one g2o file; for a code submission, the .wasm module) is missing"
    ));

    let after = (count(&s.pool, "submissions").await, count(&s.pool, "jobs").await, count(&s.pool, "posteriors").await);
    assert_eq!(before, after, "a refused upload stores nothing");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_body_over_the_limit_is_a_413_and_stores_nothing() {
    let s = common::start_with(64 << 10).await;
    let c = client();
    let big = vec![b'#'; 128 << 10];
    let r = post_submission(&c, &s, Some(&s.token), json!({"suite": "solo", "method": "m"}), big, "x.g2o").await;
    assert_eq!(r.status(), 413);
    assert!(r.json::<Value>().await.unwrap()["error"].as_str().unwrap().contains("multipart body could not be read"));
    assert_eq!(count(&s.pool, "submissions WHERE baseline IS NULL").await, 0);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn datasets_publish_their_numbers_and_hide_their_truth() {
    let s = common::start().await;
    let c = client();
    let d = get_json(&c, s.url("/api/v1/datasets/tiny-b")).await;
    for key in ["dim", "poses", "landmarks", "edges", "avg_degree", "chi2_initial", "chi2_truth", "chi2_optimum"] {
        assert!(d[key].is_number(), "{key}: {d}");
    }
    assert_eq!(d["dim"], 2);
    assert_eq!(d["poses"], 80);
    assert_eq!(d["ready"], true);
    assert!(d["truth_url"].is_null());
    assert!(d["chi2_optimum"].as_f64().unwrap() <= d["chi2_truth"].as_f64().unwrap());

    // The problem downloads as g2o and parses to the same problem.
    let p = c.get(s.url("/api/v1/datasets/tiny-b/problem")).send().await.unwrap();
    assert_eq!(p.status(), 200);
    let text = p.text().await.unwrap();
    let parsed = mapbench_evaluator::read_problem("p", text.as_bytes(), None).unwrap();
    assert_eq!(mapbench_evaluator::problem_stats(&parsed).chi2_initial, d["chi2_initial"].as_f64().unwrap());

    // Truth: training datasets only.
    let t = c.get(s.url("/api/v1/datasets/tiny-a/truth")).send().await.unwrap();
    assert_eq!(t.status(), 200);
    let truth_a = t.text().await.unwrap();
    assert_eq!(truth_a, s.file("tiny-a").truth_text());
    let t = c.get(s.url("/api/v1/datasets/tiny-b/truth")).send().await.unwrap();
    assert_eq!(t.status(), 404);
    assert!(t.text().await.unwrap().contains("does not publish its ground truth"));

    // Nothing hidden is reachable by any path trick; the truth of tiny-b never appears.
    let secret_b = s.file("tiny-b").truth_text();
    let secret_line = secret_b.lines().nth(5).unwrap().to_owned();
    let optimum = std::fs::read_to_string(s.paths.truth_dir.join("tiny-b.optimum.g2o")).unwrap();
    let optimum_line = optimum.lines().nth(5).unwrap().to_owned();
    let tries = [
        "/api/v1/datasets/..%2F..%2Ftruth%2Ftiny-b/problem",
        "/api/v1/datasets/..%2Ftruth%2Ftiny-b.truth/problem",
        "/api/v1/datasets/tiny-b%2F..%2F..%2Ftruth/truth",
        "/static/../truth/tiny-b.truth.g2o",
        "/static/..%2F..%2Ftruth%2Ftiny-b.truth.g2o",
        "/static/%2e%2e/%2e%2e/truth/tiny-b.truth.g2o",
        "/static/..%5c..%5ctruth%5ctiny-b.truth.g2o",
        "/truth/tiny-b.truth.g2o",
        "/data/mapbench.db",
        "/static/../data/mapbench.db",
        "/api/v1/datasets/tiny-b/optimum",
        "/api/v1/datasets/tiny-b/truth?training=1",
    ];
    for path in tries {
        let r = c.get(format!("{}{path}", s.base)).send().await.unwrap();
        let status = r.status();
        let body = r.text().await.unwrap();
        assert!(status.is_client_error(), "{path}: {status}");
        assert!(!body.contains(&secret_line) && !body.contains(&optimum_line), "{path} leaked hidden contents");
        assert!(!body.contains("SQLite format"), "{path} leaked the database");
    }
    // Nor does any public JSON name the truth dir.
    let all = c.get(s.url("/api/v1/suites")).send().await.unwrap().text().await.unwrap();
    assert!(!all.contains(s.paths.truth_dir.to_str().unwrap()));
    assert!(!all.contains(&secret_line));

    let h = get_json(&c, s.url("/healthz")).await;
    assert_eq!(h["status"], "ok");
    assert_eq!(get_json(&c, s.url("/api/v1/healthz")).await["status"], "ok");
    for path in ["/api/v1/datasets/nope", "/api/v1/suites/nope", "/api/v1/submissions/999", "/api/v1/submissions/x"] {
        assert_eq!(c.get(s.url(path)).send().await.unwrap().status(), 404, "{path}");
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_initial_estimate_is_not_solved_and_every_score_records_its_version() {
    let s = common::start().await;
    let c = client();
    let r = post_submission(
        &c,
        &s,
        Some(&s.token),
        json!({"suite": "solo", "method": "init"}),
        s.file("solo-a").initial().into_bytes(),
        "x.g2o",
    )
    .await;
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let done = wait_scored(&c, &s, id).await;
    assert_eq!(done["status"], "done");
    assert_eq!(done["results"][0]["solved"], false, "the initial estimate is far from the optimum");
    let versions: Vec<String> =
        sqlx::query_scalar("SELECT DISTINCT evaluator_version FROM evaluations").fetch_all(&s.pool).await.unwrap();
    assert_eq!(versions, [mapbench_evaluator::VERSION]);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_truth_missing_under_the_truth_dir_fails_the_job_instead_of_scoring_without_it() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    // As on a worker machine whose truth dir is not the one the dataset was imported into.
    std::fs::remove_file(mapbench::truth::path(&s.paths, "solo-a", mapbench::truth::Hidden::Truth)).unwrap();
    let f = s.files.iter().find(|f| f.slug == "solo-a").unwrap();
    let r = post_submission(
        &c,
        &s,
        Some(&s.token),
        json!({"suite": "solo", "method": "m"}),
        f.solved().into_bytes(),
        "x.g2o",
    )
    .await;
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let mut error = None;
    for _ in 0..100 {
        let row: (String, Option<String>) =
            sqlx::query_as("SELECT state, last_error FROM jobs WHERE submission_id = ?")
                .bind(id)
                .fetch_one(&s.pool)
                .await
                .unwrap();
        if row.1.is_some() {
            error = Some(row);
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    let (state, error) = error.expect("the job failed");
    assert_ne!(state, "done");
    assert!(error.unwrap().contains("missing under the truth dir"));
    assert_eq!(
        count(&s.pool, "evaluations WHERE submission_id IN (SELECT id FROM submissions WHERE baseline IS NULL)").await,
        0
    );
}

/// Issue 20: a robust method's `<dataset>.weights.csv` rides with its
/// posterior; a bad one (a NaN, a weight outside [0, 1], an unknown edge, a
/// wrong count) is a 422 naming its line, and nothing is stored.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn weights_files_are_checked_at_upload_naming_the_line() {
    let s = common::start().await;
    let c = client();
    let text = c.get(s.url("/api/v1/datasets/tiny-a/problem")).send().await.unwrap().text().await.unwrap();
    let problem = mapbench_evaluator::read_problem("p", text.as_bytes(), None).unwrap();
    let edges = mapbench_evaluator::outliers::edge_count(&problem);
    let rows = |weight: &dyn Fn(usize) -> String, count: usize| -> Vec<u8> {
        let lines: Vec<String> = (0..count).map(|k| format!("{k},{}", weight(k))).collect();
        format!("edge,weight\n{}\n", lines.join("\n")).into_bytes()
    };
    let upload = async |method: &str, weights: Vec<u8>| {
        let mut files = tiny_archive(&s);
        files.push(("tiny-a.weights.csv".to_owned(), weights));
        let meta = json!({"suite": "tiny-2d", "method": method});
        let r = post_submission(&c, &s, Some(&s.token), meta, zip_of(&files), "r.zip").await;
        let status = r.status();
        (status, r.json::<Value>().await.unwrap())
    };
    let (status, body) = upload("weighted", rows(&|k| if k % 7 == 3 { "0.2".into() } else { "1".into() }, edges)).await;
    assert_eq!(status, 202, "{body}");
    assert_eq!(wait_scored(&c, &s, body["id"].as_i64().unwrap()).await["status"], "done");
    for (weights, says) in [
        (
            rows(&|k| if k == 1 { "NaN".into() } else { "1".into() }, edges),
            "tiny-a.weights.csv:3: the weight NaN of edge 1 is not in [0, 1]".to_owned(),
        ),
        (
            rows(&|k| if k == 0 { "1.5".into() } else { "1".into() }, edges),
            "tiny-a.weights.csv:2: the weight 1.5 of edge 0 is not in [0, 1]".to_owned(),
        ),
        (
            rows(&|_| "1".into(), edges - 1),
            format!(
                "tiny-a.weights.csv: {} weights for the problem's {edges} edges (edge {} has none)",
                edges - 1,
                edges - 1
            ),
        ),
        (format!("edge,weight\n{edges},1\n").into_bytes(), format!("tiny-a.weights.csv:2: there is no edge {edges}")),
    ] {
        let (status, body) = upload("bad weights", weights).await;
        assert_eq!(status, 422, "{body}");
        let error = body["error"].as_str().unwrap();
        assert!(error.starts_with("dataset tiny-a: ") && error.contains(&says), "{says}: {error}");
    }
    let stored: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM submissions WHERE method = 'bad weights'")
        .fetch_one(&s.pool)
        .await
        .unwrap();
    assert_eq!(stored, 0, "nothing of a refused upload is kept");
    s.stop().await;
}
