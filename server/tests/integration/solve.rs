//! `mapbench solve`, `mapbench study` and `mapbench generate robustness` as a user runs them.

#![allow(clippy::panic)]

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

fn mapbench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mapbench")).args(args).output().expect("mapbench runs")
}

fn json_of(out: &Output) -> Value {
    assert!(out.status.success(), "exit {:?}: {}", out.status.code(), String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("stdout is JSON")
}

fn golden(name: &str) -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../evaluator/tests/golden").join(name);
    p.to_str().expect("utf-8").to_owned()
}

#[test]
fn the_written_posterior_scores_the_reported_chi2() {
    let dir = tempfile::tempdir().expect("tempdir");
    let problem = golden("landmarks3d_problem.g2o");
    for method in ["gn", "lm", "gauss-seidel"] {
        let out = dir.path().join(format!("{method}.g2o"));
        let out_s = out.to_str().expect("utf-8");
        let report = json_of(&mapbench(&["solve", "--method", method, "--out", out_s, "--json", &problem]));
        for key in ["method", "iterations", "chi2_initial", "chi2", "seconds", "converged", "trace"] {
            assert!(report.get(key).is_some(), "{method}: key {key}");
        }
        let trace = report["trace"].as_array().expect("trace");
        assert!(trace.iter().all(|t| t["chi2"].is_f64() && t["seconds"].is_f64()));
        let scored = json_of(&mapbench(&["score", "--problem", &problem, "--estimate", out_s, "--json"]));
        assert_eq!(scored["chi2"], report["chi2"], "{method}: score of the posterior equals the reported chi2");
        assert_eq!(scored["chi2_initial"], report["chi2_initial"]);
    }
}

#[test]
fn repeated_solves_report_the_same_result() {
    let problem = golden("landmarks2d_problem.g2o");
    let once = json_of(&mapbench(&["solve", "--json", &problem]));
    let thrice = json_of(&mapbench(&["solve", "--repeat", "3", "--json", &problem]));
    for key in ["iterations", "chi2_initial", "chi2", "stop"] {
        assert_eq!(once[key], thrice[key], "{key}");
    }
    let zero = mapbench(&["solve", "--repeat", "0", &problem]);
    assert_eq!(zero.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&zero.stderr).contains("--repeat"), "names the flag");
}

#[test]
fn reference_prints_the_seconds_to_report() {
    let out = mapbench(&["solve", "--reference", &golden("landmarks2d_problem.g2o")]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.starts_with("reference seconds: "), "{text}");
    let secs: f64 = text["reference seconds: ".len()..].lines().next().expect("line").trim().parse().expect("number");
    assert!(secs > 0.0);
    let bad = mapbench(&["solve", "--method", "newton", &golden("landmarks2d_problem.g2o")]);
    assert_eq!(bad.status.code(), Some(2));
}

#[test]
fn studies_print_rows() {
    let v = json_of(&mapbench(&["study", "overfitting", "--graphs", "3", "--degrees", "4,10", "--json"]));
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 2);
    for r in rows {
        let (ratio, theory) = (r["ratio"].as_f64().expect("ratio"), r["theory"].as_f64().expect("theory"));
        assert!(r["avg_degree"].is_f64());
        assert!((ratio - theory).abs() < 0.05, "{r}");
    }
    let v = json_of(&mapbench(&["study", "local-minimum", "--poses", "100", "--sweeps", "50", "--json"]));
    let rows = v["rows"].as_array().expect("rows");
    assert!(rows.iter().any(|r| r["method"] == "gauss-seidel"));
    assert!(rows.iter().all(|r| r["chi2"].is_f64() && r["mse_xy"].is_f64()));
}

#[test]
fn robustness_suite_writes_problems_truths_optima_and_an_index() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path().to_str().expect("utf-8");
    let out = mapbench(&["generate", "robustness", "--out-dir", d, "--levels", "2", "--per-level", "2", "--quiet"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let index: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("index.json")).expect("index")).expect("JSON");
    let problems = index["problems"].as_array().expect("problems");
    assert_eq!(problems.len(), 4);
    for p in problems {
        let file = |k: &str| dir.path().join(p[k].as_str().expect("path")).to_str().expect("utf-8").to_owned();
        let s = json_of(&mapbench(&[
            "score",
            "--problem",
            &file("problem"),
            "--estimate",
            &file("optimum"),
            "--truth",
            &file("truth"),
            "--json",
        ]));
        assert_eq!(s["chi2"], p["chi2_optimum"]);
        assert_eq!(s["chi2_truth"], p["chi2_truth"]);
        assert!(s["chi2_ratio"].as_f64().expect("ratio") < 1.0, "the optimum lies below the truth");
    }
    // The same seed gives the same bytes.
    let again = tempfile::tempdir().expect("tempdir");
    let a = again.path().to_str().expect("utf-8");
    let out = mapbench(&["generate", "robustness", "--out-dir", a, "--levels", "2", "--per-level", "2", "--quiet"]);
    assert!(out.status.success());
    let read = |root: &std::path::Path| std::fs::read(root.join("level02/p001.g2o")).expect("file");
    assert_eq!(read(dir.path()), read(again.path()));
}
