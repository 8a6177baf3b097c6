//! The plots against a real server: the numbers in each SVG (its points'
//! `data-x` / `data-y` and `<title>`s) are those of the stored dataset rows
//! and evaluations, the robustness curves and their AUC agree between the
//! suite page and the JSON API, user text is escaped inside the SVG, and each
//! new page has its structure.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use std::collections::HashMap;

use common::{TestServer, zip_of};
use mapbench::app::import::{self, DatasetFiles};
use mapbench::db::{self, NewSuite};
use mapbench::model;
use mapbench::text::fmt_num;
use mapbench_evaluator::formats::write_estimate;
use mapbench_evaluator::generate::robustness::{RobustnessConfig, robustness_problem};
use reqwest::StatusCode;

fn client() -> reqwest::Client {
    reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap()
}

async fn html_ok(c: &reqwest::Client, server: &TestServer, path: &str) -> String {
    let r = c.get(server.url(path)).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK, "GET {path}");
    assert!(r.headers()["content-type"].to_str().unwrap().starts_with("text/html"));
    let body = r.text().await.unwrap();
    assert!(
        body.contains(r#"<a href="/overfitting">Overfitting</a>"#),
        "GET {path}: the header links the overfitting page"
    );
    body
}

async fn json_ok(c: &reqwest::Client, server: &TestServer, path: &str) -> serde_json::Value {
    let r = c.get(server.url(path)).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK, "GET {path}");
    r.json().await.unwrap()
}

/// Each of `parts` appears in `body`, in this order.
fn assert_in_order(body: &str, parts: &[&str]) {
    let mut at = 0;
    for p in parts {
        match body[at..].find(p) {
            Some(i) => at += i + p.len(),
            None => panic!("'{p}' is missing (or out of order) in:\n{body}"),
        }
    }
}

/// Text as plots.rs escapes it, undone.
fn unescape(s: &str) -> String {
    s.replace("&lt;", "<").replace("&gt;", ">").replace("&quot;", "\"").replace("&#39;", "'").replace("&amp;", "&")
}

/// The first (only) SVG of a page.
fn the_svg(html: &str) -> &str {
    let start = html.find("<svg ").expect("the page has an SVG");
    let end = start + html[start..].find("</svg>").unwrap() + "</svg>".len();
    let svg = &html[start..end];
    assert_eq!(svg.matches("<svg").count(), 1, "one SVG element, nothing nested");
    svg
}

fn attr(tag: &str, name: &str) -> Option<String> {
    let pattern = format!(" {name}=\"");
    let i = tag.find(&pattern)? + pattern.len();
    Some(unescape(tag[i..].split('"').next()?))
}

#[derive(Debug)]
struct Point {
    x: f64,
    y: f64,
    title: String,
}

#[derive(Debug)]
struct PlotSeries {
    name: String,
    key: Option<String>,
    points: Vec<Point>,
}

/// The series of an SVG made by `mapbench::plots`, with their points' exact values.
fn series(svg: &str) -> Vec<PlotSeries> {
    svg.split(r#"<g class="series" "#)
        .skip(1)
        .map(|chunk| {
            let chunk = chunk.split("</g>").next().unwrap();
            let head = format!(" {}", chunk.split('>').next().unwrap());
            let points = chunk
                .split(r#"<path class="pt" "#)
                .skip(1)
                .map(|p| {
                    let tag = format!(" {}", p.split('>').next().unwrap());
                    let title = p.split("<title>").nth(1).unwrap().split("</title>").next().unwrap();
                    Point {
                        x: attr(&tag, "data-x").unwrap().parse().unwrap(),
                        y: attr(&tag, "data-y").unwrap().parse().unwrap(),
                        title: unescape(title),
                    }
                })
                .collect();
            PlotSeries { name: attr(&head, "data-name").unwrap(), key: attr(&head, "data-key"), points }
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_overfitting_page_plots_every_dataset_row() {
    let server = common::start().await;
    let c = client();
    let body = html_ok(&c, &server, "/overfitting").await;
    assert_in_order(
        &body,
        &[
            "<title>Overfitting · mapbench</title>",
            "<h1>Overfitting and the average node degree</h1>",
            "1 − 2/d",
            r#"<figure class="plot">"#,
            r#"<svg xmlns="http://www.w3.org/2000/svg" class="plot" viewBox="0 0 800 400""#,
            "Overfitting: chi2 of the optimum / chi2 of the ground truth",
            "average node degree",
            "</svg>",
            "<figcaption>",
            "<h2>The numbers</h2>",
            r#"<table class="facts overfitting">"#,
            "chi2 optimum / chi2 truth",
        ],
    );

    let suites = db::suites(&server.db).await.unwrap();
    let datasets = db::all_datasets(&server.db).await.unwrap();
    let expected: HashMap<&str, (&model::Dataset, f64)> =
        datasets.iter().filter_map(|d| Some((d.slug.as_str(), (d, d.chi2_optimum? / d.chi2_truth?)))).collect();
    assert_eq!(expected.len(), 3, "every test dataset has a truth and an optimum");

    let svg = the_svg(&body);
    let plotted = series(svg);
    let mut seen = Vec::new();
    for s in &plotted {
        if s.key.as_deref() == Some("prediction") {
            continue;
        }
        let suite = suites.iter().find(|x| Some(x.slug.as_str()) == s.key.as_deref()).unwrap();
        assert_eq!(s.name, suite.name, "a series per suite");
        for p in &s.points {
            let slug = p.title.split(':').next().unwrap();
            let (d, ratio) = expected[slug];
            assert_eq!(d.suite_id, suite.id, "{slug} is in its suite's series");
            assert_eq!(p.x, d.avg_degree, "{slug}: x is the stored average node degree");
            assert_eq!(p.y, ratio, "{slug}: y is chi2_optimum / chi2_truth");
            seen.push(slug.to_owned());
        }
    }
    seen.sort();
    assert_eq!(seen, ["solo-a", "tiny-a", "tiny-b"], "a point per dataset");

    // The prediction 1 - 2/d, from d = 2 to the largest degree, and the truth's ratio 1.
    assert!(plotted.iter().any(|s| s.key.as_deref() == Some("prediction") && s.name.contains("1 − 2/d")));
    assert!(svg.contains(r#"<path class="line" "#), "the prediction is a line");
    assert!(svg.contains(r#"<g class="ref-line" data-y="1.0">"#));

    // The table has the same numbers.
    for (slug, (d, ratio)) in &expected {
        let row = body.split(&format!(r#"<a href="/datasets/{slug}">{slug}</a>"#)).nth(1).unwrap();
        let row = row.split("</tr>").next().unwrap();
        assert!(row.contains(&format!(r#"<td class="num">{}</td>"#, fmt_num(d.avg_degree))), "{slug}: {row}");
        assert!(row.contains(&format!(r#"<td class="num ratio">{}</td>"#, fmt_num(*ratio))), "{slug}: {row}");
        assert!(row.contains(&format!(r#"<td class="num">{}</td>"#, fmt_num(1.0 - 2.0 / d.avg_degree))));
    }

    // The degree under every dataset column of a leaderboard, and on the dataset page.
    let board = html_ok(&c, &server, "/suites/tiny-2d").await;
    for slug in ["tiny-a", "tiny-b"] {
        let d = expected[slug].0;
        assert_in_order(
            &board,
            &[&format!(r#"<a href="/datasets/{slug}">{slug}</a>"#), &format!("deg {:.2}", d.avg_degree)],
        );
        let page = html_ok(&c, &server, &format!("/datasets/{slug}")).await;
        assert_in_order(&page, &["Average node degree", &fmt_num(d.avg_degree), "chi2 optimum / chi2 truth"]);
        assert!(page.contains(r#"href="/overfitting""#));
    }
    assert!(!board.contains(r#"class="robustness""#), "no robustness plot on a standard suite");
    let metrics = html_ok(&c, &server, "/docs/metrics").await;
    assert!(metrics.contains(r#"<a href="/overfitting">overfitting page</a>"#));
    server.stop().await;
}

/// Adds a robustness suite: `levels` x `per_level` small problems. Returns
/// (slug, level, the generator's optimum as g2o, the initial estimate as g2o).
async fn add_robustness_suite(server: &TestServer, slug: &str) -> Vec<(String, usize, String, String)> {
    let config =
        RobustnessConfig { levels: 2, per_level: 2, poses: 60, seed: 11, sigma_xy: 0.1, sigma_theta_step: 0.05 };
    let mut problems = Vec::new();
    for level in 1..=config.levels {
        for index in 0..config.per_level {
            problems.push(robustness_problem(&config, level, index).unwrap());
        }
    }
    let names: Vec<String> = problems.iter().map(|p| format!("rt-l{}-p{}", p.level, p.index)).collect();
    let descriptions: Vec<String> = problems.iter().map(|p| format!("rotation sigma {}", p.sigma_theta)).collect();
    let files: Vec<DatasetFiles<'_>> = problems
        .iter()
        .enumerate()
        .map(|(i, p)| DatasetFiles {
            slug: &names[i],
            description: &descriptions[i],
            problem: &p.generated.problem,
            truth: Some(&p.generated.truth),
            inliers: None,
            outliers: None,
            source_format: "g2o",
            training: false,
            noise_level: Some(p.sigma_theta),
            owner: None,
        })
        .collect();
    let written: Vec<_> = files.iter().map(|f| import::write_files(&server.paths, f).unwrap()).collect();
    let mut tx = db::write_tx(&server.db).await.unwrap();
    let suite =
        NewSuite { slug, name: "Robustness test", description: "two levels", kind: model::SuiteKind::Robustness };
    let suite_id = db::insert_suite(&mut tx, &suite).await.unwrap();
    let mut ids = Vec::new();
    for (f, w) in files.iter().zip(&written) {
        ids.push(import::insert(&mut tx, suite_id, f, w).await.unwrap());
    }
    tx.commit().await.unwrap();
    for id in ids {
        mapbench::jobs::prepare_here(&server.db, &server.paths, id).await.unwrap();
    }
    problems
        .iter()
        .zip(names)
        .map(|(p, n)| {
            let initial = write_estimate(&mapbench_evaluator::baselines::initial_estimate(&p.generated.problem));
            (n, p.level, write_estimate(&p.optimum), initial)
        })
        .collect()
}

/// Submits one posterior per dataset; returns the submission id once scored.
async fn submit(c: &reqwest::Client, server: &TestServer, method: &str, files: Vec<(String, String)>) -> i64 {
    let archive = zip_of(&files.into_iter().map(|(n, t)| (format!("{n}.g2o"), t.into_bytes())).collect::<Vec<_>>());
    let meta = serde_json::json!({ "suite": "robust-t", "method": method });
    let r = common::post_submission(c, server, Some(&server.token), meta, archive, "p.zip").await;
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    let id = r.json::<serde_json::Value>().await.unwrap()["id"].as_i64().unwrap();
    assert_eq!(common::wait_scored(c, server, id).await["status"], "done");
    id
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robustness_curves_match_the_stored_evaluations() {
    let server = common::start().await;
    let c = client();
    let problems = add_robustness_suite(&server, "robust-t").await;
    // Solves level 1 only (the optimum there, the initial estimate at level 2).
    let half: Vec<(String, String)> = problems
        .iter()
        .map(|(n, level, optimum, initial)| (n.clone(), if *level == 1 { optimum.clone() } else { initial.clone() }))
        .collect();
    let half_id = submit(&c, &server, "Half solver", half).await;
    let evil = "Fast & <Loose> \"quoted\"";
    let all_id = submit(&c, &server, evil, problems.iter().map(|(n, _, o, _)| (n.clone(), o.clone())).collect()).await;

    // What the database says: (submission, noise level) -> (solved, datasets).
    let rows: Vec<(i64, Option<bool>, f64, Option<String>)> = sqlx::query_as(
        "SELECT e.submission_id, e.solved, d.noise_level, s.baseline
         FROM evaluations e JOIN datasets d ON d.id = e.dataset_id JOIN submissions s ON s.id = e.submission_id
         WHERE d.suite_id = (SELECT id FROM suites WHERE slug = 'robust-t')",
    )
    .fetch_all(&server.pool)
    .await
    .unwrap();
    let mut levels: Vec<f64> = rows.iter().map(|r| r.2).collect();
    levels.sort_by(f64::total_cmp);
    levels.dedup();
    assert_eq!(levels.len(), 2);
    let mut counts: HashMap<(i64, u64), (usize, usize)> = HashMap::new();
    let mut baselines = std::collections::BTreeSet::new();
    for (sub, solved, level, baseline) in &rows {
        let c = counts.entry((*sub, level.to_bits())).or_default();
        c.0 += usize::from(*solved == Some(true));
        c.1 += 1;
        if baseline.is_some() {
            baselines.insert(*sub);
        }
    }
    assert_eq!(baselines.len(), 4, "the four baselines are scored");
    let fraction = |sub: i64, level: f64| {
        let (k, n) = counts[&(sub, level.to_bits())];
        assert_eq!(n, 2, "two datasets per level");
        k as f64 / n as f64
    };
    let auc = |sub: i64| {
        let (a, b) = (fraction(sub, levels[0]), fraction(sub, levels[1]));
        (a + b) / 2.0
    };
    assert_eq!((fraction(half_id, levels[0]), fraction(half_id, levels[1])), (1.0, 0.0));
    assert_eq!((fraction(all_id, levels[0]), fraction(all_id, levels[1])), (1.0, 1.0));

    // The suite page: the plot and the AUC table above the per-dataset table.
    let body = html_ok(&c, &server, "/suites/robust-t").await;
    assert_in_order(
        &body,
        &[
            "<h1>Robustness test",
            r#"<section class="robustness" id="robustness">"#,
            "<h2>Robustness: fraction solved vs noise level</h2>",
            r#"<figure class="plot">"#,
            r#"<svg xmlns="http://www.w3.org/2000/svg" class="plot""#,
            "Fraction solved vs noise level",
            "hollow: baselines",
            "</svg>",
            r#"<table class="robustness">"#,
            ">AUC</th>",
            "<h2>Per-dataset ranking</h2>",
            r#"<select id="metric" name="metric">"#,
            r#"<table class="leaderboard">"#,
        ],
    );
    let svg = the_svg(&body);
    assert!(!svg.contains(evil) && !svg.contains("<Loose>"), "the method name is escaped in the SVG");
    let plotted = series(svg);
    let subs: std::collections::BTreeSet<i64> = counts.keys().map(|k| k.0).collect();
    assert_eq!(plotted.len(), subs.len(), "a curve per method, the baselines included");
    for s in &plotted {
        let sub: i64 = s.key.as_deref().unwrap().parse().unwrap();
        assert!(subs.contains(&sub));
        let xs: Vec<f64> = s.points.iter().map(|p| p.x).collect();
        assert_eq!(xs, levels, "{}: a point per noise level, at the stored level", s.name);
        for p in &s.points {
            assert_eq!(p.y, fraction(sub, p.x), "{}: the fraction solved at {}", s.name, p.x);
            assert!(p.title.starts_with(&s.name), "{}", p.title);
        }
        if sub == all_id {
            assert_eq!(s.name, evil, "the name round-trips through the escaping");
        }
    }
    // Baselines are drawn hollow, the others filled.
    let group = |sub: i64| svg.split(&format!(r#"data-key="{sub}">"#)).nth(1).unwrap().split("</g>").next().unwrap();
    let baseline = *baselines.iter().next().unwrap();
    assert!(group(baseline).contains(r##"fill="#ffffff""##));
    assert!(!group(half_id).contains(r##"fill="#ffffff""##));

    // The AUC table, best first.
    let table = body.split(r#"<table class="robustness">"#).nth(1).unwrap().split("</table>").next().unwrap();
    let half_row = table.split(r#"<a href="/submissions/"#).find(|r| r.starts_with(&format!("{half_id}\""))).unwrap();
    assert_in_order(half_row, &["Half solver", r#"<td class="num auc">0.500</td>"#, "2 / 2", "0 / 2"]);
    assert!(
        table.contains(&format!(r#"<a href="/submissions/{all_id}">Fast &#38; &#60;Loose&#62; &#34;quoted&#34;</a>"#))
    );

    // The API: the same curves, best AUC first.
    let board = json_ok(&c, &server, "/api/v1/suites/robust-t/leaderboard").await;
    assert!(board["rows"].is_array(), "the leaderboard is still there");
    let r = &board["robustness"];
    let api_levels: Vec<f64> = r["levels"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(api_levels, levels);
    assert_eq!(r["datasets_per_level"], serde_json::json!([2, 2]));
    let curves = r["curves"].as_array().unwrap();
    assert_eq!(curves.len(), subs.len());
    let mut last = f64::INFINITY;
    for cv in curves {
        let sub = cv["submission_id"].as_i64().unwrap();
        let a = cv["auc"].as_f64().unwrap();
        assert!(a <= last, "sorted by AUC, best first");
        last = a;
        assert!((a - auc(sub)).abs() < 1e-12, "{sub}: AUC {a} vs {}", auc(sub));
        let fr: Vec<f64> = cv["fractions"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert_eq!(fr, [fraction(sub, levels[0]), fraction(sub, levels[1])]);
        assert_eq!(cv["baseline"], baselines.contains(&sub));
        let plotted_name = &plotted.iter().find(|s| s.key.as_deref() == Some(&sub.to_string())).unwrap().name;
        assert_eq!(cv["method"].as_str().unwrap(), plotted_name);
    }
    let find = |sub: i64| curves.iter().find(|cv| cv["submission_id"] == sub).unwrap();
    assert_eq!(find(half_id)["auc"], 0.5);
    assert_eq!(find(all_id)["auc"], 1.0);
    assert_eq!(find(all_id)["rank"], 1);

    // Other suites' leaderboards have no "robustness" key; CSV is unchanged.
    let standard = json_ok(&c, &server, "/api/v1/suites/tiny-2d/leaderboard").await;
    assert!(standard.get("robustness").is_none());
    let csv = c.get(server.url("/api/v1/suites/robust-t/leaderboard?format=csv")).send().await.unwrap();
    assert!(csv.text().await.unwrap().starts_with("rank,method,submission_id,baseline,ground_truth,average_rank,"));

    // The table's columns are the noise levels, each with its sigma and its
    // number of problems (the JSON keeps a column per dataset).
    let d = db::all_datasets(&server.db).await.unwrap().into_iter().find(|d| d.slug == "rt-l2-p0").unwrap();
    let table = &body[body.find(r#"<p class="by-level">"#).expect("the board by noise level")..];
    let per_level = board["robustness"]["datasets_per_level"][1].as_u64().unwrap();
    assert_in_order(
        table,
        &[&format!("level 2 ({per_level} problems)"), &format!("σ {}", fmt_num(d.noise_level.unwrap()))],
    );
    assert!(!table.contains(r#"<a href="/datasets/rt-l2-p0">"#), "no column per dataset on the page");
    assert!(board["datasets"].as_array().unwrap().iter().any(|d| d == "rt-l2-p0"), "the JSON has them");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robustness_suite_without_scores_shows_an_empty_plot() {
    let server = common::start().await;
    let c = client();
    let mut tx = db::write_tx(&server.db).await.unwrap();
    let s = NewSuite {
        slug: "robust-empty",
        name: "Empty robustness",
        description: "",
        kind: model::SuiteKind::Robustness,
    };
    db::insert_suite(&mut tx, &s).await.unwrap();
    tx.commit().await.unwrap();
    let body = html_ok(&c, &server, "/suites/robust-empty").await;
    assert!(the_svg(&body).contains(">no data</text>"));
    assert!(body.contains("No submission has been scored on this suite yet."));
    let board = json_ok(&c, &server, "/api/v1/suites/robust-empty/leaderboard").await;
    assert_eq!(board["robustness"], serde_json::json!({ "levels": [], "datasets_per_level": [], "curves": [] }));
    server.stop().await;
}
