//! A snapshot of every page: each template rendered from fixed views (the
//! same builders the handlers use), compared with the stored HTML in
//! `snapshots/`. A change to a page shows up as a diff to review; accept it
//! with `cargo insta review` (or `INSTA_UPDATE=always cargo test`).
//!
//! The views are fixed numbers, not a solver's output: a solver's last bits
//! depend on the CPU's SIMD, and a snapshot must not. The handlers' numbers
//! are checked against the stored evaluations in tests/integration/pages.rs and
//! tests/integration/plots.rs.

use std::collections::HashMap;

use askama::Template;
use serde_json::{Value, json};

use super::board::*;
use super::dataset::*;
use super::docs::*;
use super::overfitting::*;
use super::submission::*;
use super::submit::*;
use super::*;
use crate::app::boards::{Boards, Listing, References};
use crate::db;
use crate::http::views::{self, SubmissionView};
use crate::leaderboard::{self, Entry, Score, TIE_TOLERANCE};
use crate::metrics::{self, Metric};
use crate::model::{self, Accepts, AccountId, SuiteKind, TimedBy};

fn signed_in() -> Nav {
    Nav { account: Some("ada".into()), account_id: Some(AccountId(1)), csrf: "c".repeat(64), admin: false }
}

fn suite(kind: SuiteKind) -> db::Suite {
    db::Suite {
        id: 1,
        slug: "tiny-2d".into(),
        name: "Tiny <2D>".into(),
        description: "Two small Manhattan worlds.".into(),
        kind,
        solved_epsilon: 0.01,
        outlier_epsilon: 0.1,
        created_at: 0,
        quota_count: 3,
        quota_hours: 72.0,
        accepts: Accepts::Both,
        problems_hidden: false,
        generator: None,
        online: false,
    }
}

fn dataset(id: i64, slug: &str, training: bool, noise_level: Option<f64>) -> model::Dataset {
    model::Dataset {
        id,
        suite_id: 1,
        slug: slug.into(),
        position: id,
        description: format!("{slug}: a test world"),
        training,
        source_format: "g2o".into(),
        problem_file: format!("{slug}.g2o"),
        problem_sha256: "ab".repeat(32),
        problem_bytes: 4096 + id,
        has_truth: true,
        noise_level,
        outlier_ratio: None,
        outlier_kind: None,
        dim: 2,
        poses: 60,
        landmarks: 0,
        edges: 90,
        avg_degree: 3.0,
        chi2_initial: 5000.0,
        chi2_truth: Some(180.5),
        chi2_optimum: Some(120.25),
        ready_at: Some(1),
        prepare_error: None,
        created_at: 0,
        account_id: None,
    }
}

fn datasets() -> Vec<model::Dataset> {
    vec![dataset(1, "tiny-a", true, None), dataset(2, "tiny-b", false, None)]
}

fn score(chi2: f64, mse: f64, seconds: f64, solved: bool) -> Score {
    let scores = json!({"chi2": chi2, "mse_xy": mse, "mse_theta": mse / 10.0, "chi2_ratio": chi2 / 180.5});
    let Value::Object(scores) = scores else { unreachable!("an object") };
    Score { scores, solved: Some(solved), seconds: Some(seconds), reference_seconds: Some(0.5) }
}

fn entry(id: i64, method: &str, baseline: bool, values: [(f64, f64, f64, bool); 2]) -> Entry {
    let scores = values.iter().enumerate().map(|(k, &(c, m, t, s))| (k as i64 + 1, score(c, m, t, s))).collect();
    Entry { submission_id: id, method: method.into(), baseline, scores, public: true }
}

fn entries() -> Vec<Entry> {
    vec![
        entry(1, "Gauss-Newton (reference)", true, [(120.25, 0.01, 0.5, true), (130.0, 0.02, 0.75, true)]),
        entry(2, "Initial estimate", true, [(5000.0, 3.5, 0.0, false), (6000.0, 4.5, 0.0, false)]),
        entry(9, "Ada's <solver>", false, [(120.25, 0.01, 0.25, true), (140.0, 0.03, 0.5, true)]),
        entry(10, "Blind", false, [(121.0, 0.02, 1.0, true), (131.0, 0.02, 1.5, true)]),
        entry(11, "Boxed solver", false, [(120.5, 0.015, 0.75, true), (135.0, 0.025, 1.25, true)]),
    ]
}

/// References on the two datasets, by slug.
fn per_dataset(a: f64, b: f64) -> HashMap<String, f64> {
    HashMap::from([("tiny-a".to_owned(), a), ("tiny-b".to_owned(), b)])
}

fn listings() -> HashMap<i64, Listing> {
    let listing = |method_id, baseline, anonymous, public, hardware: Option<&str>| Listing {
        method_id,
        baseline,
        anonymous,
        public,
        hardware: hardware.map(str::to_owned),
        // The baselines divide by the server's Gauss-Newton on each dataset.
        references: match baseline {
            true => References { per_dataset: per_dataset(0.5, 0.75), one: None },
            false => References { per_dataset: HashMap::new(), one: Some(0.5) },
        },
        timed_by: if baseline { TimedBy::Server } else { TimedBy::Submitter },
    };
    // A code submission: the server timed its module in the sandbox.
    let boxed = Listing {
        timed_by: TimedBy::Sandbox,
        references: References { per_dataset: per_dataset(0.75, 1.0), one: None },
        ..listing(Some(4), false, false, true, None)
    };
    HashMap::from([
        (1, listing(None, true, false, true, None)),
        (2, listing(None, true, false, true, None)),
        (9, listing(Some(3), false, false, false, Some(r#"{"cpu": "Test CPU @ 3.0GHz", "cores": 8}"#))),
        (10, listing(None, false, true, true, Some(r#""a laptop""#))),
        (11, boxed),
    ])
}

fn boards(suite: &db::Suite, datasets: Vec<model::Dataset>, metrics: &[&'static Metric]) -> Boards {
    let columns = crate::app::boards::columns(&datasets);
    let listings = listings();
    // A row is public as its listing says (Ada's is private: she is the viewer).
    let entries: Vec<Entry> =
        entries().into_iter().map(|e| Entry { public: listings[&e.submission_id].public, ..e }).collect();
    let noise: Vec<(i64, Option<f64>)> = datasets.iter().map(|d| (d.id, d.noise_level)).collect();
    let robustness = (suite.kind == SuiteKind::Robustness).then(|| leaderboard::robustness(&noise, &entries));
    let groups = crate::app::boards::level_groups(&noise);
    // The page's layout: a robustness suite by noise level.
    let by_level = suite.kind == SuiteKind::Robustness;
    Boards {
        boards: match by_level {
            true => metrics.iter().map(|m| leaderboard::rank_groups(m, &groups, &columns, &entries)).collect(),
            false => metrics.iter().map(|m| leaderboard::rank(m, &columns, &entries)).collect(),
        },
        by_level,
        robustness,
        outliers: crate::app::boards::outlier_curves(&datasets, &entries),
        listings,
        dim: crate::app::boards::dim_of(&datasets),
        datasets,
    }
}

fn metric(key: &str) -> &'static Metric {
    metrics::ranked_metric(key).unwrap_or_else(|| panic!("a metric {key}"))
}

fn render(page: &impl Template) -> String {
    page.render().unwrap_or_else(|e| panic!("the page does not render: {e}"))
}

#[test]
fn index_page() {
    let page = IndexPage {
        nav: Nav::default(),
        suites: vec![views::SuiteView::new(&suite(SuiteKind::Standard), &datasets(), None)],
    };
    insta::assert_snapshot!(render(&page));
}

#[test]
fn leaderboard_page_signed_in_with_a_private_and_an_anonymous_row() {
    let s = suite(SuiteKind::Standard);
    let boards = boards(&s, datasets(), &[metric("chi2")]);
    insta::assert_snapshot!(render(&LeaderboardPage::new(signed_in(), s, metric("chi2"), boards).unwrap()));
}

#[test]
fn a_map_in_space_has_a_side_view_of_its_heights() {
    use mapbench_evaluator::accuracy::AlignedVertex;
    let map: Vec<AlignedVertex> = (0..3)
        .map(|k| {
            let x = f64::from(k);
            AlignedVertex {
                id: k as u64,
                pose: true,
                estimate: [x, 1.0, 10.0 * x],
                reference: [x, 1.0, 10.0 * x],
                error: 0.0,
            }
        })
        .collect();
    let top = aligned_chart("s", &map, &[], &[], "ground truth", View::Top);
    let side = aligned_chart("s", &map, &[], &[], "ground truth", View::Side);
    assert!(side.contains("from the side (x-z)") && side.contains(">z (m)<"), "{side}");
    assert!(!top.contains("z (m)"));
    // The side view draws z upwards: the heights 0, 10, 20 as the points' y.
    assert!(side.contains(r#"data-y="20.0""#) && !top.contains(r#"data-y="20.0""#), "{side}");
}

#[test]
fn a_suite_in_space_names_its_positions_xyz() {
    let s = suite(SuiteKind::Standard);
    let mut ds = datasets();
    for d in &mut ds {
        d.dim = 3;
    }
    let spatial = boards(&s, ds, &[metric("mse_xy")]);
    let page = render(&LeaderboardPage::new(Nav::default(), s, metric("mse_xy"), spatial).unwrap());
    assert!(page.contains("<strong>MSE xyz (m^2)</strong>"), "{page}");
    assert!(page.contains(">RMSE xyz (m)</option>") && !page.contains(" xy (m"), "{page}");
    let planar = suite(SuiteKind::Standard);
    let boards = boards(&planar, datasets(), &[metric("mse_xy")]);
    assert!(
        render(&LeaderboardPage::new(Nav::default(), planar, metric("mse_xy"), boards).unwrap())
            .contains("<strong>MSE xy (m^2)</strong>")
    );
}

#[test]
fn leaderboard_page_by_seconds_shows_normalised_time_beside() {
    let s = suite(SuiteKind::Standard);
    let boards = boards(&s, datasets(), &[metric("seconds"), metric("normalized_seconds")]);
    insta::assert_snapshot!(render(&LeaderboardPage::new(Nav::default(), s, metric("seconds"), boards).unwrap()));
}

#[test]
fn robustness_suite_page() {
    let s = suite(SuiteKind::Robustness);
    let noisy = vec![dataset(1, "tiny-a", false, Some(0.08)), dataset(2, "tiny-b", false, Some(0.16))];
    let boards = boards(&s, noisy, &[metric("chi2")]);
    insta::assert_snapshot!(render(&LeaderboardPage::new(Nav::default(), s, metric("chi2"), boards).unwrap()));
}

#[test]
fn dataset_page() {
    insta::assert_snapshot!(render(&DatasetPage::new(
        Nav::default(),
        &dataset(1, "tiny-a", true, None),
        &suite(SuiteKind::Standard)
    )));
}

#[test]
fn submit_page_after_a_refusal() {
    let values = FormValues {
        suite: "tiny-2d".into(),
        method: "My <b>method</b>".into(),
        description: "line one\nline two".into(),
        bibtex: "@misc{m, title = {M}}".into(),
        reference_seconds: "1.25".into(),
        publish: true,
        ..FormValues::default()
    };
    let suites = vec![views::SuiteView::new(&suite(SuiteKind::Standard), &datasets(), None)];
    let error = Some("the archive has no posterior for dataset(s) tiny-b of suite 'tiny-2d'".to_owned());
    insta::assert_snapshot!(render(&SubmitPage::new(signed_in(), suites, values, error)));
}

/// The API's JSON of a scored submission with a trace and per-step timing on tiny-a.
fn submission_json(public: bool) -> Value {
    let trace: Vec<_> = [(0.0, 5000.0, 3.5), (0.1, 400.0, 0.2), (0.2, 120.25, 0.01)]
        .iter()
        .enumerate()
        .map(|(k, &(t, c, m))| json!({"seq": k, "seconds": t, "chi2": c, "mse_xy": m, "mse_theta": m / 10.0}))
        .collect();
    let a = json!({
        "dataset": "tiny-a", "solved": true, "seconds": 0.25, "chi2": 120.25, "chi2_truth": 180.5,
        "chi2_ratio": 0.666205, "chi2_optimum": 120.25, "chi2_ratio_optimum": 1.0, "mse_xy": 0.01,
        "mse_theta": 0.001, "rmse_xy": 0.1, "rmse_theta": 0.0316228, "mse_xy_optimum": 0.0,
        "mse_theta_optimum": 0.0, "trace": trace,
        "steps": {"steps": 4, "total_seconds": 0.1, "mean_seconds": 0.025, "max_seconds": 0.04,
                  "p99_seconds": 0.04, "timed_by": "submitter", "seconds": [0.01, 0.02, 0.03, 0.04]},
    });
    let b = json!({
        "dataset": "tiny-b", "solved": true, "seconds": 0.5, "chi2": 140.0, "chi2_truth": 180.5,
        "chi2_ratio": 0.775623, "chi2_optimum": 130.0, "chi2_ratio_optimum": 1.07692, "mse_xy": 0.03,
        "mse_theta": 0.003, "rmse_xy": 0.173205, "rmse_theta": 0.0547723, "mse_xy_optimum": 0.001,
        "mse_theta_optimum": 0.0001, "trace": [], "steps": null,
    });
    let mut v = json!({
        "id": 9, "suite": "tiny-2d", "method": "Ada's <solver>", "baseline": false,
        "method_id": 3, "owner": "ada", "anonymous": false, "published": public, "published_at": null,
        "public": public, "yours": true,
        "description": "Gauss-Newton with <care>.", "paper_url": "https://example.org/paper", "code_url": null,
        "bibtex": "@misc{ada, title = {Ada}}", "parameters": "iterations = 20",
        "reference_seconds": 0.5, "status": "done", "error": null,
        "created_at": 1_700_000_000_000_i64, "finished_at": 1_700_000_001_500_i64,
    });
    v["hardware"] = json!({"cpu": "Test CPU @ 3.0GHz", "cores": 8, "os": "linux"});
    v["results"] = json!([a, b]);
    v
}

fn maps() -> Vec<MapView> {
    use mapbench_evaluator::accuracy::AlignedVertex;
    use mapbench_evaluator::evaluation::ResidualVertex;
    let aligned: Vec<AlignedVertex> = (0..4)
        .map(|k| {
            let x = f64::from(k);
            AlignedVertex {
                id: k as u64,
                pose: true,
                estimate: [x + 0.1, 0.5 * x, 0.0],
                reference: [x, 0.5 * x, 0.0],
                error: 0.1 * x,
            }
        })
        .collect();
    let residuals: Vec<ResidualVertex> = (0..4)
        .map(|k| ResidualVertex {
            id: k as u64,
            pose: true,
            position: [f64::from(k), 1.0, 0.0],
            chi2: f64::from(k * k),
        })
        .collect();
    vec![
        MapView {
            dataset: "tiny-a".into(),
            svg: aligned_chart("tiny-a", &aligned, &[(0, 3)], &[], "ground truth", View::Top),
            side: None,
            spatial: false,
            kind: MapKind::Truth,
        },
        MapView {
            dataset: "tiny-b".into(),
            svg: residual_chart("tiny-b", &residuals, &[(0, 2)], &[], View::Top),
            side: None,
            spatial: false,
            kind: MapKind::Residuals,
        },
        MapView {
            dataset: "bare-a".into(),
            svg: aligned_chart("bare-a", &aligned, &[], &[], "optimum", View::Top),
            side: None,
            spatial: true,
            kind: MapKind::Optimum,
        },
    ]
}

/// The API's answer of a fixture: its keys over those every answer has.
fn view(v: Value) -> SubmissionView {
    let mut all = json!({
        "same_parameters": true, "ranked": false, "unranked_because": null, "method_id": null, "owner": null,
        "published_at": null, "hidden": false, "hidden_reason": null, "paper_url": null, "code_url": null,
        "bibtex": null, "hardware": null, "parameters": null, "reference_seconds": null, "error": null,
        "finished_at": null, "kind": "files", "timed_by": "submitter", "runs": [],
    });
    for (k, x) in v.as_object().unwrap() {
        all[k] = x.clone();
    }
    serde_json::from_value(all).unwrap()
}

#[test]
fn submission_page_of_its_owner_private_with_plots_and_maps() {
    let v = view(submission_json(false));
    let references = References::of(v.timed_by, v.reference_seconds, v.reference_timings.clone(), &Default::default());
    let mut page = SubmissionPage::from_view(&v, &references);
    page.nav = signed_in();
    page.maps = maps();
    insta::assert_snapshot!(render(&page));
}

#[test]
fn submission_page_of_a_baseline_while_pending() {
    let v = json!({
        "id": 1, "suite": "tiny-2d", "method": "Gauss-Newton (reference)", "baseline": true, "public": true,
        "published": false, "yours": false, "anonymous": false, "description": "Computed by the server.",
        "status": "running", "created_at": 0, "results": [], "timed_by": "server",
    });
    // A baseline divides by the server's Gauss-Newton on each dataset.
    let references = References { per_dataset: per_dataset(0.5, 0.75), one: None };
    insta::assert_snapshot!(render(&SubmissionPage::from_view(&view(v), &references)));
}

#[test]
fn overfitting_page() {
    let mut ds = datasets();
    ds[1].avg_degree = 5.0;
    ds[1].chi2_optimum = Some(110.0);
    insta::assert_snapshot!(render(&OverfittingPage::new(Nav::default(), &[suite(SuiteKind::Standard)], &ds)));
}

#[test]
fn metrics_page_without_the_live_anomaly() {
    // The anomaly is a solver's output (see the module's comment); tests/integration/pages.rs checks it.
    let page = MetricsPage {
        nav: Nav::default(),
        metrics: metrics::ranked_metrics().collect(),
        default_metric: metrics::default_metric().key,
        tie_tolerance: format!("{TIE_TOLERANCE:e}"),
        anomaly: None,
    };
    insta::assert_snapshot!(render(&page));
}

#[test]
fn error_page() {
    let page = ErrorPage {
        nav: Nav::default(),
        status: 404,
        reason: "Not Found",
        message: "there is no submission 12 <of yours>".into(),
    };
    insta::assert_snapshot!(render(&page));
}

#[test]
fn challenge_instances_page_before_and_after_drawing() {
    use super::owners::{InstanceSetView, InstanceView, InstancesPage};
    let page = |nav, set| InstancesPage {
        nav,
        slug: "challenge-2d".into(),
        name: "2D challenge".into(),
        instances: 2,
        poses: 500,
        deadline_hours: "72".into(),
        set,
    };
    insta::assert_snapshot!("instances_signed_out", render(&page(Nav::default(), None)));
    insta::assert_snapshot!("instances_signed_in_before_drawing", render(&page(signed_in(), None)));
    let set = InstanceSetView {
        issued: Some(fmt_time(1_765_000_000_000)),
        deadline: Some(fmt_time(1_765_259_200_000)),
        closed: false,
        error: None,
        datasets: (1..=2)
            .map(|k| InstanceView { slug: format!("challenge-2d-0000abcd-{k}"), poses: 500, edges: 750, ready: k == 1 })
            .collect(),
    };
    let drawing = InstanceSetView { issued: None, deadline: None, closed: false, error: None, datasets: Vec::new() };
    insta::assert_snapshot!("instances_being_drawn", render(&page(signed_in(), Some(drawing))));
    insta::assert_snapshot!("instances_drawn", render(&page(signed_in(), Some(set))));
}
