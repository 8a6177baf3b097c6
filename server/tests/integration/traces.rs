//! Convergence traces and per-step timings (DESIGN section 4's archive files):
//! checked at upload, every snapshot scored by the worker, the numbers stored
//! and published; the baselines' traces from their solvers' iterations.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use common::{post_submission, wait_scored, zip_of};
use mapbench_evaluator::timing::step_timing;
use mapbench_evaluator::{Named, evaluate, read_estimate, read_problem};
use serde_json::{Value, json};

/// An archive's files: (path, content).
type Files = Vec<(String, Vec<u8>)>;

fn files_with_trace(s: &common::TestServer) -> Files {
    let mut files = Vec::new();
    for d in ["tiny-a", "tiny-b"] {
        let f = s.file(d);
        files.push((format!("{d}.g2o"), f.solved().into_bytes()));
        files.push((format!("{d}.trace.csv"), b"seconds,file\n0,start.g2o\n0.25,truth.g2o\n0.5,end.g2o\n".to_vec()));
        files.push((format!("{d}.trace/start.g2o"), f.initial().into_bytes()));
        files.push((format!("{d}.trace/truth.g2o"), f.truth_text().into_bytes()));
        files.push((format!("{d}.trace/end.g2o"), f.solved().into_bytes()));
    }
    let steps: String = std::iter::once("step,seconds\n".to_owned())
        .chain((0..200).map(|i| format!("{i},{}\n", 0.001 * f64::from(i % 7 + 1))))
        .collect();
    files.push(("tiny-a.steps.csv".into(), steps.into_bytes()));
    files
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_snapshot_is_scored_and_steps_are_summarised() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    let meta = json!({"suite": "tiny-2d", "method": "online"});
    let r = post_submission(&c, &s, Some(&s.token), meta, zip_of(&files_with_trace(&s)), "r.zip").await;
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let done = wait_scored(&c, &s, id).await;
    assert_eq!(done["status"], "done", "{done}");
    for result in done["results"].as_array().unwrap() {
        let slug = result["dataset"].as_str().unwrap();
        let f = s.file(slug);
        let text =
            c.get(s.url(&format!("/api/v1/datasets/{slug}/problem"))).send().await.unwrap().text().await.unwrap();
        let problem = read_problem("p", text.as_bytes(), None).unwrap();
        let trace = result["trace"].as_array().unwrap();
        assert_eq!(trace.len(), 3, "{slug}");
        let seconds: Vec<f64> = trace.iter().map(|p| p["seconds"].as_f64().unwrap()).collect();
        assert_eq!(seconds, [0.0, 0.25, 0.5]);
        for (point, snapshot) in trace.iter().zip([f.initial(), f.truth_text(), f.solved()]) {
            let e = read_estimate("s", snapshot.as_bytes(), None).unwrap();
            let local = evaluate(
                &problem,
                Named { name: "s", estimate: &e },
                Some(Named { name: "t", estimate: &f.truth }),
                None,
            )
            .unwrap();
            assert_eq!(point["chi2"].as_f64().unwrap(), local.chi2.total, "{slug}");
            assert_eq!(point["mse_xy"].as_f64().unwrap(), local.truth.unwrap().accuracy.mse_xy, "{slug}");
            assert!(point["mse_xy_optimum"].is_number());
        }
        assert_eq!(trace[1]["mse_xy"], 0.0, "the truth snapshot");
        assert_eq!(trace[2]["chi2"], result["chi2"], "the last snapshot is the posterior");
    }
    let steps = &done["results"][0]["steps"];
    let expect: Vec<f64> = (0..200).map(|i| 0.001 * f64::from(i % 7 + 1)).collect();
    let t = step_timing(&expect).unwrap();
    assert_eq!(steps["steps"], 200);
    assert_eq!(steps["mean_seconds"].as_f64().unwrap(), t.mean_seconds);
    assert_eq!(steps["max_seconds"].as_f64().unwrap(), t.max_seconds);
    assert_eq!(steps["p99_seconds"].as_f64().unwrap(), t.p99_seconds);
    assert_eq!(steps["seconds"].as_array().unwrap().len(), 200);
    assert!(done["results"][1]["steps"].is_null(), "tiny-b has no steps file");

    // The baselines' traces are their solvers' iterations.
    let gn = common::baseline_view(&c, &s, "tiny-2d", "Gauss-Newton").await;
    let trace = gn["results"][0]["trace"].as_array().unwrap();
    assert!(trace.len() >= 2, "{trace:?}");
    let chi2: Vec<f64> = trace.iter().map(|p| p["chi2"].as_f64().unwrap()).collect();
    assert_eq!(chi2[0], gn["results"][0]["chi2_initial"].as_f64().unwrap(), "iteration 0 is the start");
    assert!(chi2.windows(2).all(|w| w[1] <= w[0]), "Gauss-Newton lowers chi2: {chi2:?}");
    assert!(trace.iter().all(|p| p["mse_xy"].is_null()));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_traces_and_steps_are_refused_at_upload() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    let good = files_with_trace(&s);
    let edit = |f: &dyn Fn(&mut Files)| {
        let mut v = good.clone();
        f(&mut v);
        v
    };
    let set = |v: &mut Files, name: &str, content: &[u8]| {
        v.retain(|(n, _)| n != name);
        v.push((name.to_owned(), content.to_vec()));
    };
    let b_problem_ids = s.file("tiny-a").solved();
    let fewer: String = b_problem_ids.lines().skip(1).map(|l| format!("{l}\n")).collect();
    let cases: Vec<(Files, &str)> = vec![
        (
            edit(&|v| v.retain(|(n, _)| n != "tiny-a.trace/end.g2o")),
            "names tiny-a.trace/end.g2o, which is not in the archive",
        ),
        (edit(&|v| set(v, "tiny-a.trace/extra.g2o", b"x")), "tiny-a.trace/extra.g2o is not named by tiny-a.trace.csv"),
        (edit(&|v| v.retain(|(n, _)| n != "tiny-a.trace.csv")), "there is no tiny-a.trace.csv naming it"),
        (edit(&|v| set(v, "tiny-a.trace/end.g2o", fewer.as_bytes())), "dataset tiny-a: tiny-a.trace/end.g2o"),
        (
            edit(&|v| set(v, "tiny-a.steps.csv", b"step,seconds\n0,0.1\n0,0.2\n")),
            "tiny-a.steps.csv:3: step 0 does not follow",
        ),
        (
            edit(&|v| set(v, "tiny-a.trace.csv", b"seconds,file\n1,start.g2o\n0,end.g2o\n")),
            "tiny-a.trace.csv:3: seconds decrease",
        ),
    ];
    let before: i64 = sqlx::query_scalar("SELECT count(*) FROM submissions").fetch_one(&s.pool).await.unwrap();
    for (files, needle) in cases {
        let r = post_submission(
            &c,
            &s,
            Some(&s.token),
            json!({"suite": "tiny-2d", "method": "m"}),
            zip_of(&files),
            "r.zip",
        )
        .await;
        let status = r.status();
        let msg = r.json::<Value>().await.unwrap()["error"].as_str().unwrap().to_owned();
        assert_eq!(status, 422, "{msg}");
        assert!(msg.contains(needle), "expected '{needle}' in '{msg}'");
    }
    let after: i64 = sqlx::query_scalar("SELECT count(*) FROM submissions").fetch_one(&s.pool).await.unwrap();
    assert_eq!(before, after);
    s.stop().await;
}
