//! `mapbench info` and `mapbench score` as a user runs them: the real binary,
//! real files, exit codes and messages.

#![allow(clippy::panic, clippy::unwrap_used)]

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
    let six = crate::common::six_digits(&std::fs::read_to_string(&o).expect("read"));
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

/// Issue 20: `mapbench score --inliers` adds the outlier dataset's keys, and
/// `--weights` the classification's; a posterior that rejects exactly the
/// false edges has precision = recall = 1, one that keeps them all recall 0.
#[test]
fn score_with_an_inlier_set_gives_the_outlier_keys() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = |name: &str| dir.path().join(name).to_str().expect("utf-8").to_owned();
    let run = |args: &[&str]| {
        let out = mapbench(args);
        assert!(out.status.success(), "{args:?}: {}", stderr(&out));
        out
    };
    run(&[
        "generate",
        "manhattan",
        "--poses",
        "300",
        "--seed",
        "4",
        "--out-problem",
        &d("p.g2o"),
        "--out-truth",
        &d("t.g2o"),
    ]);
    run(&[
        "generate",
        "outliers",
        &d("p.g2o"),
        "--truth",
        &d("t.g2o"),
        "--ratio",
        "0.3",
        "--kind",
        "random",
        "--out",
        &d("c"),
    ]);
    let inliers = std::fs::read_to_string(d("c/inliers.txt")).expect("inliers");
    let weights = |keep_false: bool| -> String {
        let rows: Vec<String> = inliers
            .lines()
            .enumerate()
            .map(|(k, l)| format!("{k},{}", if l == "1" || keep_false { 1 } else { 0 }))
            .collect();
        format!("edge,weight\n{}\n", rows.join("\n"))
    };
    let (exact, keeps_all) =
        (write(dir.path(), "exact.csv", &weights(false)), write(dir.path(), "all.csv", &weights(true)));
    let (problem, truth, inlier_file) = (d("c/problem.g2o"), d("t.g2o"), d("c/inliers.txt"));
    let score = |extra: &[&str]| {
        let mut args = vec!["score", "--problem", &problem, "--estimate", &truth, "--inliers", &inlier_file, "--json"];
        args.extend_from_slice(extra);
        json_of(&mapbench(&args))
    };
    let v = score(&[]);
    for key in ["chi2_inliers", "chi2_inliers_ratio", "mse_xy_clean", "mse_theta_clean"] {
        assert!(v[key].is_f64(), "{key} in {v}");
    }
    for key in ["outlier_precision", "outlier_recall", "outlier_f1", "outlier_ap"] {
        assert!(v[key].is_null(), "{key}: null without weights, never guessed: {v}");
    }
    // The truth fits the true edges as it fit the problem before the corruption.
    let before = json_of(&mapbench(&["score", "--problem", &d("p.g2o"), "--estimate", &d("t.g2o"), "--json"]));
    let (a, b) = (v["chi2_inliers"].as_f64().unwrap(), before["chi2"].as_f64().unwrap());
    assert!((a - b).abs() <= 1e-9 * b && v["chi2"].as_f64().unwrap() > a, "{a} {b}");
    let v = score(&["--weights", &exact]);
    for key in ["outlier_precision", "outlier_recall", "outlier_f1", "outlier_ap"] {
        assert_eq!(v[key], 1.0, "{key} in {v}");
    }
    let v = score(&["--weights", &keeps_all]);
    assert_eq!((v["outlier_recall"].as_f64(), v["outlier_precision"].is_null()), (Some(0.0), true), "{v}");
    // A bad weights file names its line.
    let bad = write(dir.path(), "bad.csv", "edge,weight\n0,1\n1,2\n");
    let score_table = |weights: &str| {
        mapbench(&[
            "score",
            "--problem",
            &problem,
            "--estimate",
            &truth,
            "--inliers",
            &inlier_file,
            "--weights",
            weights,
        ])
    };
    let out = score_table(&bad);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("bad.csv:3: the weight 2 of edge 1 is not in [0, 1]"), "{}", stderr(&out));
    // The table names them too.
    let out = score_table(&exact);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("chi2 inliers") && text.contains("outlier recall         1.000000"), "{text}");

    // A robust solver's weights, in the --json and as a weights file that `score` reads back.
    let (posterior, declared) = (d("gnc.g2o"), d("gnc.weights.csv"));
    let solved = json_of(&run(&[
        "solve",
        &problem,
        "--method",
        "gnc-tls",
        "--out",
        &posterior,
        "--weights",
        &declared,
        "--json",
    ]));
    assert_eq!(solved["method"], "gnc-tls");
    let w = solved["weights"].as_array().expect("weights in the --json");
    assert_eq!(w.len(), inliers.lines().count());
    let v = json_of(&mapbench(&[
        "score",
        "--problem",
        &problem,
        "--estimate",
        &posterior,
        "--inliers",
        &inlier_file,
        "--weights",
        &declared,
        "--json",
    ]));
    assert!(v["outlier_recall"].as_f64().unwrap() > 0.9, "{v}");
    assert!(v["mse_xy_clean"].as_f64().unwrap() < 1e-3, "{v}");
    // Plain least squares has no weights to write, nor a kernel.
    for extra in [["--weights", declared.as_str()], ["--kernel-width", "2"]] {
        let mut args = vec!["solve", &problem, "--method", "gn"];
        args.extend_from_slice(&extra);
        let out = mapbench(&args);
        assert_eq!(out.status.code(), Some(2), "{extra:?}");
        assert!(stderr(&out).contains("robust methods (huber, cauchy, dcs, gnc-tls)"), "{}", stderr(&out));
    }
    let out = mapbench(&["solve", &problem, "--method", "huber", "--kernel-width=-1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("--kernel-width must be a positive number"), "{}", stderr(&out));
}
