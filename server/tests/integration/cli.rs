//! `mapbench info` and `mapbench score` as a user runs them: the real binary,
//! real files, exit codes and messages.

#![allow(clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn mapbench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mapbench")).args(args).output().expect("mapbench runs")
}

fn golden(name: &str) -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../evaluator/tests/golden").join(name);
    p.to_str().expect("utf-8 path").to_owned()
}

fn json_of(out: &Output) -> Value {
    assert!(out.status.success(), "exit {:?}: {}", out.status.code(), String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON object")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write");
    p.to_str().expect("utf-8").to_owned()
}

const INFO_KEYS: &[&str] = &["dim", "poses", "landmarks", "vertices", "edges", "avg_degree", "chi2_initial"];
const TRUTH_KEYS: &[&str] = &["chi2_truth", "chi2_ratio", "mse_xy", "mse_theta", "rmse_xy", "rmse_theta"];

#[test]
fn info_json_has_the_dataset_numbers() {
    let v = json_of(&mapbench(&["info", &golden("landmarks2d_problem.g2o"), "--json"]));
    for k in INFO_KEYS {
        assert!(v.get(k).is_some(), "key {k} in {v}");
    }
    assert_eq!(v["dim"], 2);
    assert_eq!(v["poses"], 120);
    assert_eq!(v["landmarks"], 24);
    assert_eq!(v["vertices"], 144);
    assert_eq!(v["edges"], 486);
    let avg = v["avg_degree"].as_f64().expect("number");
    assert!((avg - 2.0 * 486.0 / 144.0).abs() < 1e-12);
    let v = json_of(&mapbench(&["info", &golden("landmarks3d_problem.g2o"), "--json"]));
    assert_eq!(v["dim"], 3);
}

#[test]
fn info_without_json_is_a_table() {
    let out = mapbench(&["info", &golden("landmarks2d_problem.g2o")]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("average node degree"), "{text}");
    assert!(text.contains("landmarks              24"), "{text}");
}

#[test]
fn score_json_has_chi2_and_with_truth_the_accuracy() {
    let (p, e, t) =
        (golden("landmarks2d_problem.g2o"), golden("landmarks2d_estimate.g2o"), golden("landmarks2d_truth.g2o"));
    let v = json_of(&mapbench(&["score", "--problem", &p, "--estimate", &e, "--json"]));
    for k in INFO_KEYS.iter().chain(&["chi2", "evaluator_version"]) {
        assert!(v.get(k).is_some(), "key {k} in {v}");
    }
    for k in TRUTH_KEYS {
        assert!(v.get(k).is_none(), "no {k} without --truth");
    }
    let v = json_of(&mapbench(&["score", "--problem", &p, "--estimate", &e, "--truth", &t, "--json"]));
    for k in INFO_KEYS.iter().chain(TRUTH_KEYS) {
        assert!(v.get(k).is_some(), "key {k} in {v}");
    }
    let f = |k: &str| v[k].as_f64().expect("number");
    assert!((f("chi2_ratio") - f("chi2") / f("chi2_truth")).abs() <= 1e-12 * f("chi2_ratio"));
    assert!((f("rmse_xy") - f("mse_xy").sqrt()).abs() < 1e-15);
    // Against an optimum too: the `_optimum` keys (here the g2o Gauss-Newton result as the optimum).
    let o = golden("landmarks2d_g2o_gn.g2o");
    let v = json_of(&mapbench(&["score", "--problem", &p, "--estimate", &e, "--truth", &t, "--optimum", &o, "--json"]));
    for k in ["chi2_optimum", "chi2_ratio_optimum", "mse_xy_optimum", "mse_theta_optimum", "chi2_truth"] {
        assert!(v[k].is_f64(), "key {k} in {v}");
    }
    let v_opt = json_of(&mapbench(&["score", "--problem", &p, "--estimate", &o, "--json"]));
    assert_eq!(v["chi2_optimum"], v_opt["chi2"]);
    // The table names the same numbers.
    let out = mapbench(&["score", "--problem", &p, "--estimate", &e, "--truth", &t]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("chi2 / chi2 truth") && text.contains("RMSE xy (m)"), "{text}");
}

/// Issue 19: `mapbench score` says what the server says of a posterior written
/// with few digits: the same keys, `significant_digits` and `chi2_full_precision`.
#[test]
fn score_tells_a_posterior_written_with_few_digits_what_it_lost() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (p, o) = (golden("landmarks2d_problem.g2o"), golden("landmarks2d_g2o_gn.g2o"));
    let full = json_of(&mapbench(&["score", "--problem", &p, "--estimate", &o, "--json"]));
    assert!(full.get("significant_digits").is_none() && full.get("chi2_full_precision").is_none(), "{full}");
    // The optimum as a 6-digit writer (GTSAM's writeG2o, C++'s default) leaves it.
    let six: String = std::fs::read_to_string(&o)
        .expect("read")
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let mut words = l.split_whitespace();
            let head = [words.next().unwrap_or_default(), words.next().unwrap_or_default()].join(" ");
            let rest: Vec<String> = words.map(|w| format!("{:.5e}", w.parse::<f64>().expect("a number"))).collect();
            format!("{head} {}\n", rest.join(" "))
        })
        .collect();
    let six = write(dir.path(), "six.g2o", &six);
    let v = json_of(&mapbench(&["score", "--problem", &p, "--estimate", &six, "--json"]));
    assert_eq!(v["significant_digits"], 6, "{v}");
    let (chi2, at_full) = (v["chi2"].as_f64().expect("chi2"), v["chi2_full_precision"].as_f64().expect("a number"));
    let optimum = full["chi2"].as_f64().expect("chi2");
    assert!(chi2 > optimum && at_full < chi2, "rounding costs chi2, full precision wins it back: {chi2} {at_full}");
    assert!(at_full >= optimum * (1.0 - 1e-9), "no lower than the optimum: {at_full} {optimum}");
    let out = mapbench(&["score", "--problem", &p, "--estimate", &six]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("significant digits     6") && text.contains("chi2 full precision"), "{text}");
}

#[test]
fn bad_input_exits_2_with_file_line_and_reason() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = golden("landmarks2d_problem.g2o");
    let bad = write(dir.path(), "bad.g2o", "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 nan 0\n");
    let out = mapbench(&["info", &bad]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).starts_with(&format!("{bad}:2: ")), "{}", stderr(&out));
    assert!(out.stdout.is_empty());

    // An estimate with missing ids.
    let partial = write(dir.path(), "partial.g2o", "VERTEX_SE2 0 0 0 0\n");
    let out = mapbench(&["score", "--problem", &p, "--estimate", &partial]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("vertices of the problem are missing: ids 1, 2, 3"), "{}", stderr(&out));

    // An estimate with an extra id names its line.
    let text = std::fs::read_to_string(golden("landmarks2d_estimate.g2o")).expect("fixture");
    let extra = write(dir.path(), "extra.g2o", &format!("{text}VERTEX_SE2 99999 0 0 0\n"));
    let out = mapbench(&["score", "--problem", &p, "--estimate", &extra]);
    assert_eq!(out.status.code(), Some(2));
    let line = text.lines().count() + 1;
    assert!(
        stderr(&out).starts_with(&format!("{extra}:{line}: 1 vertices are not in the problem: ids 99999")),
        "{}",
        stderr(&out)
    );

    // An estimate of the other dimension.
    let out = mapbench(&["score", "--problem", &p, "--estimate", &golden("landmarks3d_estimate.g2o")]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("the estimate is 3D but the problem is 2D"), "{}", stderr(&out));

    // A file that is not there, an empty file, binary garbage.
    let out = mapbench(&["info", "/nonexistent/problem.g2o"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).starts_with("/nonexistent/problem.g2o: cannot open"), "{}", stderr(&out));
    let empty = write(dir.path(), "empty.g2o", "");
    assert_eq!(mapbench(&["info", &empty]).status.code(), Some(2));
    let garbage = dir.path().join("garbage.g2o");
    std::fs::write(&garbage, [0u8, 159, 146, 150, 255, 10, 1, 2]).expect("write");
    let out = mapbench(&["info", garbage.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("garbage.g2o:1: "), "{}", stderr(&out));
}

#[test]
fn format_flag_resolves_edge_only_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    let f = write(dir.path(), "edges.txt", "EDGE2 0 1 1 0 0 10 0 0 10 0 10\nEDGE2 1 2 1 0 0 10 0 0 10 0 10\n");
    let out = mapbench(&["info", &f]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("--format"), "{}", stderr(&out));
    let isam = json_of(&mapbench(&["info", &f, "--format", "isam", "--json"]));
    let toro = json_of(&mapbench(&["info", &f, "--format", "toro", "--json"]));
    assert_eq!(isam["poses"], 3);
    assert_eq!(toro["edges"], 2);
    let out = mapbench(&["info", &f, "--format", "xml"]);
    assert_eq!(out.status.code(), Some(2), "clap refuses an unknown format");
}

#[test]
fn score_on_city10000_matches_the_golden_numbers() {
    let dir = std::env::var_os("MAPBENCH_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/datasets"));
    if !dir.join("2d/city10000.g2o").is_file() {
        eprintln!("skipping: no datasets at {}", dir.display());
        return;
    }
    let p = dir.join("2d/city10000.g2o");
    let t = dir.join("2d/city10000_groundtruth.g2o");
    let (p, t) = (p.to_str().expect("utf-8"), t.to_str().expect("utf-8"));
    let v = json_of(&mapbench(&["score", "--problem", p, "--estimate", p, "--truth", t, "--json"]));
    let golden: Value =
        serde_json::from_str(&std::fs::read_to_string(golden("peers.json")).expect("peers.json")).expect("JSON");
    let case = golden["cases"].as_array().expect("cases").iter().find(|c| c["name"] == "city10000").expect("case");
    for k in ["chi2", "chi2_truth", "mse_xy", "mse_theta"] {
        let (ours, theirs) = (v[k].as_f64().expect("ours"), case[k].as_f64().expect("theirs"));
        assert!((ours - theirs).abs() <= 1e-9 * theirs.abs(), "{k}: {ours} vs {theirs}");
    }
}
