//! Issue 20: an outlier dataset (false loop closures, a hidden inlier set)
//! against a real server: imported with its inlier set, prepared with its
//! clean optimum, its baselines and a submission scored with the outlier
//! keys, and the inlier set on no page, download or answer.

#![allow(clippy::unwrap_used, clippy::panic)]

use serde_json::{Value, json};

use crate::common::{self, get_json, post_submission, wait_scored, zip_of};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_outlier_dataset_is_scored_on_its_true_edges_and_keeps_its_answer_hidden() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    // A Manhattan world with a third false closures in groups, as `mapbench generate outliers` writes it.
    let g = common::generate(s.dir.path(), "corrupt-src", 200, 21);
    let corruption = mapbench_evaluator::generate::outliers::Corruption {
        ratio: 0.3,
        kind: mapbench_evaluator::generate::outliers::Kind::Group,
        group_size: 4,
        seed: 9,
    };
    let problem =
        mapbench_evaluator::read_problem("p", std::fs::read(&g.problem_path).unwrap().as_slice(), None).unwrap();
    let out = mapbench_evaluator::generate::outliers::corrupt(&problem, &corruption, &mut |_| {}).unwrap();
    let dir = s.dir.path().join("corrupted");
    std::fs::create_dir_all(&dir).unwrap();
    let inliers_text = mapbench_evaluator::outliers::write_inliers(&out.inliers);
    std::fs::write(dir.join("problem.g2o"), mapbench_evaluator::formats::write_problem(&out.problem)).unwrap();
    std::fs::write(dir.join("inliers.txt"), &inliers_text).unwrap();
    let truth_path = dir.join("truth.g2o");
    std::fs::write(&truth_path, g.truth_text()).unwrap();
    let (problem_path, inliers_path) = (dir.join("problem.g2o"), dir.join("inliers.txt"));
    let req = mapbench::app::import::ImportRequest {
        suite: "robust",
        suite_name: None,
        slug: "grid-g30",
        problem: &problem_path,
        truth: Some(&truth_path),
        inliers: Some(&inliers_path),
        outliers: Some((0.3, mapbench_evaluator::generate::outliers::Kind::Group)),
        format: None,
        training: false,
        description: "false loop closures in groups",
    };
    let dataset = mapbench::app::import::import(&s.db, &s.paths, &req).await.unwrap();
    mapbench::jobs::prepare_here(&s.db, &s.paths, dataset).await.unwrap();
    assert!(mapbench::truth::read(&s.paths, "grid-g30", mapbench::truth::Hidden::CleanOptimum).unwrap().is_some());

    // The baselines are scored on the true edges too: plain Gauss-Newton, fitting the false ones, fails visibly.
    let gn = common::baseline_view(&c, &s, "robust", "Gauss-Newton").await;
    let r = &gn["results"][0];
    assert!(r["chi2_inliers_ratio"].as_f64().unwrap() > 1.5, "GN fits the false closures: {r}");
    assert!(r["mse_xy_clean"].as_f64().unwrap() > 0.01, "{r}");
    assert!(r["outlier_recall"].is_null(), "a baseline without weights declares nothing: {r}");
    assert_eq!(r["solved"], json!(false), "solved is against the clean optimum: {r}");

    // The robust back-ends are baselines here, with their weights' precision and recall.
    for name in ["Huber", "Cauchy", "Dynamic covariance scaling", "Graduated non-convexity"] {
        let b = common::baseline_view(&c, &s, "robust", name).await;
        let r = &b["results"][0];
        assert!(r["outlier_precision"].is_number() && r["outlier_recall"].is_number(), "{name}: {r}");
        assert!(r["chi2_inliers_ratio"].as_f64().unwrap() < gn["results"][0]["chi2_inliers_ratio"].as_f64().unwrap());
    }
    let gnc = common::baseline_view(&c, &s, "robust", "Graduated non-convexity").await;
    let r = &gnc["results"][0];
    assert_eq!(r["outlier_recall"].as_f64(), Some(1.0), "GNC-TLS finds every false closure: {r}");
    assert!(r["mse_xy_clean"].as_f64().unwrap() < 1e-3, "{r}");
    assert_eq!(r["solved"], json!(true), "{r}");
    let suite = c.get(s.url("/api/v1/suites/robust")).send().await.unwrap().json::<Value>().await.unwrap();
    assert_eq!(suite["outlier_epsilon"], json!(0.1), "{suite}");
    // The corruption's ratio and kind are public (which edges are false is not).
    let listed = &suite["datasets"][0];
    assert_eq!((&listed["outlier_ratio"], &listed["outlier_kind"]), (&json!(0.3), &json!("group")), "{listed}");

    // A submission of the clean optimum that rejects exactly the false edges.
    let clean = mapbench::truth::read(&s.paths, "grid-g30", mapbench::truth::Hidden::CleanOptimum).unwrap().unwrap();
    let weights: Vec<String> = out.inliers.iter().enumerate().map(|(k, t)| format!("{k},{}", u8::from(*t))).collect();
    let files = vec![
        ("grid-g30.g2o".to_owned(), mapbench_evaluator::formats::write_estimate(&clean).into_bytes()),
        ("grid-g30.weights.csv".to_owned(), format!("edge,weight\n{}\n", weights.join("\n")).into_bytes()),
    ];
    let meta = json!({"suite": "robust", "method": "oracle", "publish": true});
    let r = post_submission(&c, &s, Some(&s.token), meta, zip_of(&files), "r.zip").await;
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let done = wait_scored(&c, &s, id).await;
    let r = &done["results"][0];
    for key in ["outlier_precision", "outlier_recall", "outlier_f1", "outlier_ap", "chi2_inliers_ratio"] {
        assert!((r[key].as_f64().unwrap() - 1.0).abs() < 1e-9, "{key} in {r}");
    }
    assert!(r["mse_xy_clean"].as_f64().unwrap() < 1e-12, "{r}");

    // Its page has the table of the true edges' scores.
    let page = c.get(s.url(&format!("/submissions/{id}"))).send().await.unwrap().text().await.unwrap();
    let table = &page[page.find(r#"<section class="outliers" id="outliers">"#).expect("the outliers table")..];
    let row = &table[table.find("grid-g30</a></th>").unwrap()..];
    let row = &row[..row.find("</tr>").unwrap()];
    assert_eq!(row.matches(r#"<td class="num">1</td>"#).count(), 5, "precision, recall, F1, AP, the ratio: {row}");
    assert!(table.contains("outlier recall") && table.contains("chi2 of the true edges"), "{table}");
    let plain = c.get(s.url("/submissions/1")).send().await.unwrap().text().await.unwrap();
    assert!(!plain.contains(r#"id="outliers""#), "no such table where no dataset has false closures");

    // A training outlier dataset publishes its inlier set, as its truth; a hidden one keeps it.
    let hidden = c.get(s.url("/api/v1/datasets/grid-g30/inliers")).send().await.unwrap();
    assert_eq!(hidden.status(), 404);
    let req = mapbench::app::import::ImportRequest { slug: "grid-g30-train", training: true, ..req };
    let training = mapbench::app::import::import(&s.db, &s.paths, &req).await.unwrap();
    mapbench::jobs::prepare_here(&s.db, &s.paths, training).await.unwrap();
    let served = c.get(s.url("/api/v1/datasets/grid-g30-train/inliers")).send().await.unwrap();
    assert_eq!(served.status(), 200);
    assert_eq!(served.text().await.unwrap(), inliers_text);
    assert_eq!(c.get(s.url("/api/v1/datasets/tiny-a/inliers")).send().await.unwrap().status(), 404, "none to serve");

    // Its map draws the false closures and the method's rejections (GNC-TLS
    // keeps its weights as a baseline); the hidden dataset's map draws its
    // closures all alike.
    let gnc_id = common::baseline_view(&c, &s, "robust", "Graduated non-convexity").await["id"].as_i64().unwrap();
    let page = c.get(s.url(&format!("/submissions/{gnc_id}"))).send().await.unwrap().text().await.unwrap();
    assert_eq!(page.matches(r#"<path class="closures" data-key="closures""#).count(), 1, "the hidden one's");
    assert_eq!(page.matches(r#"<path class="closures" data-key="false-rejected""#).count(), 1, "the training one's");
    assert_eq!(page.matches(r#"<path class="closures" data-key="true-kept""#).count(), 1);
    assert!(!page.contains(r#"data-key="false-kept""#), "GNC-TLS rejects every false closure here");
    let rejected = format!(r#"data-key="false-rejected" data-closures="{}""#, out.added);
    assert!(page.contains(&rejected) && page.contains("<title>false, rejected ("), "{rejected}");

    // Precision and recall rank a suite with false closures, and only such a suite.
    let board = c.get(s.url("/api/v1/suites/robust/leaderboard?metric=outlier_recall")).send().await.unwrap();
    assert_eq!(board.status(), 200);
    let board: Value = board.json().await.unwrap();
    assert_eq!(board["lower_is_better"], json!(false), "{board}");
    let row = board["rows"].as_array().unwrap().iter().find(|r| r["submission_id"] == json!(gnc_id)).unwrap();
    assert_eq!((row["rank"].as_i64(), row["values"]["grid-g30"]["value"].as_f64()), (Some(1), Some(1.0)), "{row}");
    let gn_row = board["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["method"].as_str().unwrap().starts_with("Gauss-Newton"))
        .unwrap();
    assert!(gn_row["rank"].is_null() && gn_row["values"]["grid-g30"]["value"].is_null(), "no weights: {gn_row}");
    // The curves per kind are in the board's JSON, as on its page.
    let kinds: Vec<&str> = board["outliers"].as_array().unwrap().iter().map(|o| o["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["group"], "{board}");
    assert!(
        board["outliers"][0]["curves"]["curves"]
            .as_array()
            .unwrap()
            .iter()
            .any(|c| c["submission_id"] == json!(gnc_id))
    );
    // Elsewhere it ranks nothing (no result has it), and is not offered.
    let elsewhere = get_json(&c, &s, "/api/v1/suites/tiny-2d/leaderboard?metric=outlier_recall").await;
    assert!(elsewhere["rows"].as_array().unwrap().iter().all(|r| r["rank"].is_null()), "{elsewhere}");
    assert!(get_json(&c, &s, "/api/v1/suites/tiny-2d/leaderboard").await.get("outliers").is_none());
    let offered = |page: String| page.contains(r#"<option value="outlier_recall""#);
    assert!(offered(c.get(s.url("/suites/robust")).send().await.unwrap().text().await.unwrap()));
    assert!(!offered(c.get(s.url("/suites/tiny-2d")).send().await.unwrap().text().await.unwrap()));
    assert_eq!(c.get(s.url("/suites/tiny-2d?metric=outlier_f1")).send().await.unwrap().status(), 200);

    // An inlier set imported without its ratio: the ratio is the set's own.
    let req = mapbench::app::import::ImportRequest { slug: "grid-g30-plain", training: false, outliers: None, ..req };
    mapbench::app::import::import(&s.db, &s.paths, &req).await.unwrap();
    let listed = get_json(&c, &s, "/api/v1/datasets/grid-g30-plain").await;
    let ratio = out.added as f64 / out.true_closures as f64;
    assert!((listed["outlier_ratio"].as_f64().unwrap() - ratio).abs() < 1e-12, "{ratio}: {listed}");
    assert!(listed["outlier_kind"].is_null(), "{listed}");

    // The answer shows nowhere: not in the problem, the pages, the answers.
    let false_edges = out.inliers.iter().filter(|t| !**t).count();
    assert!(false_edges > 10);
    let needle = inliers_text.replace('\n', "");
    for path in [
        "/api/v1/datasets/grid-g30/problem",
        "/datasets/grid-g30",
        "/suites/robust",
        &format!("/submissions/{id}"),
        &format!("/api/v1/submissions/{id}"),
        "/api/v1/suites/robust/leaderboard",
        "/api/v1/datasets/grid-g30",
        "/api/v1/datasets/grid-g30/inliers",
    ] {
        let body = c.get(s.url(path)).bearer_auth(&s.token).send().await.unwrap().text().await.unwrap();
        assert!(
            !body.contains("inliers.txt")
                && !body.contains(&needle[..64])
                && !body.replace(['\n', ' ', ','], "").contains(&needle[..64]),
            "{path}"
        );
    }
    s.stop().await;
}
