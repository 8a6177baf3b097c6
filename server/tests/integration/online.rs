//! Issue 21: the online protocol (ONLINE.md) in the server's sandbox, with
//! real modules: each step timed by the server, the estimates at the
//! checkpoints, and the failures a module can have (no DONE within the
//! per-step limit, a spin, a DONE out of order, an estimate that is no
//! posterior) each a clear message.

#![allow(clippy::unwrap_used, clippy::panic)]

use std::time::Duration;

use mapbench::sandbox::{Failure, Limits, OnlineFailure, OnlineLimits};
use mapbench_evaluator::online::{checkpoints, stream};
use mapbench_evaluator::{Named, check_estimate, read_estimate};

use crate::common::{self, TestServer, post_submission, sandboxes, wait_scored, wasi_module};
use serde_json::{Value, json};

fn manhattan(poses: usize, seed: u64) -> mapbench_evaluator::PoseGraph {
    let config = mapbench_evaluator::generate::ManhattanConfig::sized(poses, seed);
    mapbench_evaluator::generate::manhattan(&config).unwrap().problem
}

fn limits(step: Duration) -> OnlineLimits {
    OnlineLimits { run: Limits { time: Duration::from_secs(60), ..Limits::default() }, step }
}

#[test]
fn the_reference_modules_answer_every_step_and_end_at_the_batch_optimum() {
    let problem = manhattan(350, 12);
    let s = stream(&problem);
    let marks = checkpoints(s.steps.len());
    let runs = sandboxes().into_iter().flat_map(|(how, sandbox)| {
        ["dead-reckoning", "incremental-batch", "incremental-smoothing"].map(|m| (how, sandbox.clone(), m))
    });
    for (how, sandbox, module_name) in runs {
        let name = format!("{module_name} ({how})");
        let module = sandbox.compile(&wasi_module(module_name)).unwrap();
        let run = sandbox.run_online(&module, &s, &marks, &limits(Duration::from_secs(20)), true).unwrap();
        assert_eq!(run.outcome, Ok(()), "{name}: {}", String::from_utf8_lossy(&run.stderr));
        assert_eq!(run.step_seconds.len(), 350, "{name}: every step timed");
        assert!(run.step_seconds.iter().all(|t| *t >= 0.0 && t.is_finite()));
        let at: Vec<usize> = run.estimates.iter().map(|(k, _)| *k).collect();
        assert_eq!(at, marks, "{name}: an estimate at each checkpoint");
        let (_, last) = run.estimates.last().unwrap();
        let estimate = read_estimate("last", last, None).unwrap();
        check_estimate(&problem, Named { name: "last", estimate: &estimate }).unwrap();
        if module_name != "dead-reckoning" {
            let chi2 = mapbench_evaluator::evaluate(&problem, Named { name: "e", estimate: &estimate }, None, None)
                .unwrap()
                .chi2
                .total;
            let optimum =
                mapbench_evaluator::solve::solve(&problem, &mapbench_evaluator::solve::reference_options()).report.chi2;
            assert!((chi2 - optimum).abs() <= 1e-6 * optimum, "{name}: {chi2} against the batch optimum {optimum}");
            if module_name != "incremental-batch" {
                continue;
            }
            // The shape of the server-measured times: a solve every 100 steps and at the last.
            let solving: Vec<f64> = [99, 199, 299, 349].iter().map(|&k| run.step_seconds[k]).collect();
            let mut others: Vec<f64> = run
                .step_seconds
                .iter()
                .enumerate()
                .filter(|(k, _)| ![99, 199, 299, 349].contains(k))
                .map(|(_, t)| *t)
                .collect();
            others.sort_by(f64::total_cmp);
            let flat = others[others.len() / 2];
            let mut spikes = solving.clone();
            spikes.sort_by(f64::total_cmp);
            assert!(spikes[1] > 5.0 * flat, "{name}: solving steps {solving:?} against a plain step's {flat}");
        }
    }
}

#[test]
fn a_module_that_never_answers_stops_at_the_per_step_limit() {
    let s = stream(&manhattan(30, 1));
    let marks = checkpoints(s.steps.len());
    for (how, sandbox) in sandboxes() {
        // spin never reads and never answers: stopped at the limit, not left running.
        let module = sandbox.compile(&wasi_module("spin")).unwrap();
        for _ in 0..2 {
            // Twice: a child that stopped a spinning module has exited, and the next run gets another.
            let started = std::time::Instant::now();
            let run = sandbox.run_online(&module, &s, &marks, &limits(Duration::from_millis(300)), true).unwrap();
            let limit = Duration::from_millis(300);
            assert_eq!(run.outcome, Err(OnlineFailure::StepLimit { step: 0, limit }), "{how}");
            let e = run.outcome.unwrap_err().to_string();
            assert_eq!(e, "step 0: no 'DONE 0' within the per-step limit of 0.3 s", "{how}");
            assert!(started.elapsed() < Duration::from_secs(10), "{how}: stopped, not left running");
        }
        // A batch module (identity) echoes the vertex lines: no DONE, a protocol error.
        let module = sandbox.compile(&wasi_module("identity")).unwrap();
        let run = sandbox.run_online(&module, &s, &marks, &limits(Duration::from_millis(300)), true).unwrap();
        let e = run.outcome.unwrap_err().to_string();
        assert!(e.starts_with("after step 0, expected the line 'DONE 0', read 'VERTEX_SE2 0 "), "{how}: {e}");
    }
}

#[test]
fn a_reply_out_of_order_fails_with_the_step_and_quotes_only_where_allowed() {
    let s = stream(&manhattan(30, 2));
    for (how, sandbox) in sandboxes() {
        let module = sandbox.compile(&wasi_module("out-of-order")).unwrap();
        let run = sandbox.run_online(&module, &s, &[], &limits(Duration::from_secs(5)), true).unwrap();
        let e = run.outcome.unwrap_err();
        assert_eq!(e.to_string(), "after step 1, expected the line 'DONE 1', read 'DONE 2'", "{how}");
        assert_eq!(run.step_seconds.len(), 2, "{how}: step 0 answered, step 1 timed before its reply was read");
        let hidden = sandbox.run_online(&module, &s, &[], &limits(Duration::from_secs(5)), false).unwrap();
        assert_eq!(
            hidden.outcome.unwrap_err().to_string(),
            "after step 1, expected the line 'DONE 1', read a line of 6 bytes",
            "{how}"
        );
        // Its estimate after step 0 arrives, and is no posterior.
        let run = sandbox.run_online(&module, &s, &[0], &limits(Duration::from_secs(5)), true).unwrap();
        let (k, estimate) = &run.estimates[0];
        assert_eq!(*k, 0, "{how}");
        assert!(read_estimate("estimate", estimate, None).is_err(), "{how}: {}", String::from_utf8_lossy(estimate));
    }
}

#[test]
fn a_module_that_exits_early_says_so() {
    let s = stream(&manhattan(30, 3));
    for (how, sandbox) in sandboxes() {
        let module = sandbox.compile(&wasi_module("quit")).unwrap();
        let run = sandbox.run_online(&module, &s, &[], &limits(Duration::from_secs(5)), true).unwrap();
        match run.outcome {
            Err(OnlineFailure::Run(Failure::Exit(code))) => assert_ne!(code, 0, "{how}"),
            other => panic!("{how}: an exit status, not {other:?}"),
        }
    }
}

/// The same online run gives the same result in a child process as in this
/// process (the child drives the module as the worker would), but for the
/// times, which are each process's own.
#[test]
fn an_online_run_in_a_child_process_is_the_run_in_this_process() {
    let problem = manhattan(200, 5);
    let s = stream(&problem);
    let marks = checkpoints(s.steps.len());
    let [(_, child), (_, here)] = sandboxes();
    let runs = [&child, &here].map(|sandbox| {
        let module = sandbox.compile(&wasi_module("incremental-batch")).unwrap();
        sandbox.run_online(&module, &s, &marks, &limits(Duration::from_secs(20)), true).unwrap()
    });
    let [a, b] = &runs;
    assert_eq!((&a.outcome, &a.estimates, &a.stderr), (&b.outcome, &b.estimates, &b.stderr));
    assert_eq!(a.step_seconds.len(), b.step_seconds.len());
}

// ---- an online suite, through a server ----

/// Stores an online suite of Manhattan worlds of `poses` each (taking
/// modules only) and waits until its datasets and their reference rows are there.
async fn online_suite(s: &TestServer, slug: &str, poses: &[usize]) -> Value {
    use mapbench::app::suites::{GeneratedDataset, GeneratedSuite};
    let datasets = poses
        .iter()
        .enumerate()
        .map(|(k, &n)| GeneratedDataset {
            slug: format!("{slug}-{n}"),
            description: String::new(),
            generated: mapbench_evaluator::generate::manhattan(&mapbench_evaluator::generate::ManhattanConfig::sized(
                n,
                40 + k as u64,
            ))
            .unwrap(),
            training: false,
            noise_level: None,
            inliers: None,
            outliers: None,
        })
        .collect();
    let suite = GeneratedSuite {
        slug: slug.into(),
        name: "online test".into(),
        description: String::new(),
        kind: mapbench::model::SuiteKind::Standard,
        accepts: mapbench::model::Accepts::Code,
        online: true,
        datasets,
    };
    mapbench::app::suites::store(&s.db, &s.paths, vec![suite]).await.unwrap();
    // Any number of submissions (its truth is hidden: 3 per 72 hours by default).
    assert!(mapbench::app::suites::set_quota(&s.db, slug, 0, 72.0).await.unwrap());
    online_ready(s, slug).await
}

/// Waits until every dataset of `slug` is ready; the suite's view.
async fn online_ready(s: &TestServer, slug: &str) -> Value {
    let c = reqwest::Client::new();
    for _ in 0..1200 {
        let v: Value = c.get(s.url(&format!("/api/v1/suites/{slug}"))).send().await.unwrap().json().await.unwrap();
        if v["datasets"].as_array().is_some_and(|d| d.iter().all(|d| d["ready"] == true)) {
            return v;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("the online suite {slug} was not prepared within 120 s");
}

async fn get_json(s: &TestServer, path: &str) -> Value {
    reqwest::Client::new().get(s.url(path)).bearer_auth(&s.token).send().await.unwrap().json().await.unwrap()
}

/// Submits a module to `suite` and waits until it is scored; the submission as its owner sees it.
async fn run_module(s: &TestServer, suite: &str, method: &str, module: &str) -> Value {
    let meta = json!({"suite": suite, "method": method, "kind": "code", "publish": true});
    let c = reqwest::Client::new();
    let r = post_submission(&c, s, Some(&s.token), meta, wasi_module(module), "solver.wasm").await;
    assert_eq!(r.status(), 202, "{method}");
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    wait_scored(&c, s, id).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_online_suite_times_every_step_beside_the_references_and_ranks_by_their_ratio() {
    let s = common::start().await;
    // The naive reference runs up to 150 vertices in these tests (common::online_settings).
    let suite = online_suite(&s, "ol", &[60, 200]).await;
    assert_eq!(suite["online"], true);
    assert_eq!(suite["accepts"], "code");

    // The references' rows: incremental-batch on both (its own ratio 1), naive on the small one only.
    let board = get_json(&s, "/api/v1/suites/ol/leaderboard").await;
    assert_eq!(board["metric"], "step_mean_normalised", "an online board ranks the amortised time: {board}");
    let rows = board["rows"].as_array().unwrap();
    let row = |key: &str| {
        let name = mapbench::code::OnlineReference::ALL.into_iter().find(|r| r.key() == key).unwrap().name();
        rows.iter().find(|r| r["method"] == name).unwrap_or_else(|| panic!("no {key} row: {board}")).clone()
    };
    let batch = row("incremental-batch");
    assert_eq!(batch["timed_by"], "sandbox");
    for d in ["ol-60", "ol-200"] {
        assert_eq!(batch["values"][d]["value"].as_f64(), Some(1.0), "{batch}");
    }
    let naive = row("incremental-naive");
    assert!(naive["values"]["ol-60"]["value"].as_f64().unwrap() > 0.0, "{naive}");
    assert!(naive["values"]["ol-200"]["value"].is_null(), "naive is skipped above the host's size: {naive}");
    // All three end at the batch optimum.
    let smoothing = row("incremental-smoothing");
    assert!(smoothing["values"]["ol-200"]["value"].as_f64().unwrap() > 0.0, "{smoothing}");
    for r in [&batch, &naive, &smoothing] {
        let v = get_json(&s, &format!("/api/v1/submissions/{}", r["submission_id"])).await;
        for result in v["results"].as_array().unwrap() {
            assert_eq!(result["solved"], true, "{}: {result}", r["method"]);
            assert_eq!(result["steps"]["timed_by"], "sandbox");
        }
    }

    // A module: every step timed by the server, a checkpoint trace, scored and ranked.
    let v = run_module(&s, "ol", "Dead reckoning", "dead-reckoning").await;
    assert_eq!(v["status"], "done", "{v}");
    assert_eq!(v["ranked"], true, "{v}");
    for result in v["results"].as_array().unwrap() {
        let n = if result["dataset"] == "ol-60" { 60 } else { 200 };
        let steps = &result["steps"];
        assert_eq!((steps["steps"].as_i64(), &steps["timed_by"]), (Some(n), &json!("sandbox")), "{result}");
        assert_eq!(steps["seconds"].as_array().unwrap().len(), n as usize);
        let ratio = result["step_mean_normalised"].as_f64().unwrap();
        assert!(ratio > 0.0 && ratio.is_finite(), "{result}");
        assert!(result["step_max_seconds"].as_f64().unwrap() >= result["step_mean_seconds"].as_f64().unwrap());
        // The checkpoints: about ten, log-spaced, the last after the last step; chi2 of each.
        let trace = result["trace"].as_array().unwrap();
        let at: Vec<i64> = trace.iter().map(|p| p["step"].as_i64().unwrap()).collect();
        assert_eq!(at, checkpoints(n as usize).iter().map(|&k| k as i64).collect::<Vec<_>>());
        assert!(trace.iter().all(|p| p["chi2"].as_f64().is_some()), "{result}");
        // Dead reckoning does not solve: not at the optimum.
        assert_eq!(result["solved"], false);
        // The result's seconds: its steps' total.
        assert!((result["seconds"].as_f64().unwrap() - steps["total_seconds"].as_f64().unwrap()).abs() < 1e-9);
    }
    let id = v["id"].as_i64().unwrap();
    let board = get_json(&s, "/api/v1/suites/ol/leaderboard").await;
    let mine = board["rows"].as_array().unwrap().iter().find(|r| r["submission_id"] == id).unwrap().clone();
    assert!(mine["values"]["ol-200"]["value"].as_f64().is_some(), "{mine}");
    // The page: the paper's Fig. 6 with the references on the same axes, and the checkpoints against the step.
    let page = reqwest::Client::new()
        .get(s.url(&format!("/submissions/{id}")))
        .bearer_auth(&s.token)
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(page.contains("ol-60: time per step") && page.contains("ol-60: time per step (log)"), "Fig. 6");
    assert!(page.contains(r#"data-key="ol-60/Incremental batch"#), "the batch reference's curve on the plot");
    assert!(page.contains(r#"data-key="ol-60/Incremental naive"#), "the naive reference's curve on the plot");
    assert!(page.contains("ol-200: chi2 vs step"), "checkpoints against the step");
    let board_page = reqwest::get(s.url("/suites/ol")).await.unwrap().text().await.unwrap();
    assert!(board_page.contains("worst ×"), "the worst case beside the amortised time");

    // Modules that break the protocol fail their datasets, each with its message (the problems are public: quoted).
    let v = run_module(&s, "ol", "Out of order", "out-of-order").await;
    let errors: Vec<&str> = v["runs"].as_array().unwrap().iter().map(|r| r["error"].as_str().unwrap()).collect();
    assert!(errors.iter().all(|e| e.contains("after step 1, expected the line 'DONE 1', read 'DONE 2'")), "{errors:?}");
    assert_eq!(v["ranked"], false);
    let v = run_module(&s, "ol", "Forgetful", "forgetful").await;
    let errors: Vec<&str> = v["runs"].as_array().unwrap().iter().map(|r| r["error"].as_str().unwrap()).collect();
    assert!(
        errors.iter().all(|e| e.contains("its estimate after step") && e.contains("is no posterior")),
        "{errors:?}"
    );
    let v = run_module(&s, "ol", "Spin", "spin").await;
    let errors: Vec<&str> = v["runs"].as_array().unwrap().iter().map(|r| r["error"].as_str().unwrap()).collect();
    assert!(errors.iter().all(|e| e.contains("step 0: no 'DONE 0' within the per-step limit of 2 s")), "{errors:?}");

    // Where the problems are hidden, the messages quote nothing the module wrote.
    mapbench::app::suites::set_accepts_online(&s.db, "ol", mapbench::model::Accepts::Code, true, true).await.unwrap();
    online_ready(&s, "ol").await;
    let v = run_module(&s, "ol", "Forgetful, hidden", "forgetful").await;
    for run in v["runs"].as_array().unwrap() {
        let e = run["error"].as_str().unwrap();
        assert!(e.contains("is no posterior") && e.contains("does not fit the problem"), "{e}");
        assert!(!e.contains("vertex ") && !e.contains("VERTEX"), "no vertex named: {e}");
    }
    let v = run_module(&s, "ol", "Out of order, hidden", "out-of-order").await;
    let e = v["runs"][0]["error"].as_str().unwrap();
    assert!(e.contains("read a line of 6 bytes") && !e.contains("DONE 2"), "{e}");
    s.stop().await;
}
