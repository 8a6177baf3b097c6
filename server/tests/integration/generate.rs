//! `mapbench generate` as a user runs it: the real binary writes a problem
//! and a truth, prints a one-line JSON summary, gives the same bytes for the
//! same seed, and refuses bad flags with exit code 2.

#![allow(clippy::panic, clippy::unwrap_used)]

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;

fn mapbench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mapbench")).args(args).output().expect("mapbench runs")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn path(dir: &Path, name: &str) -> String {
    dir.join(name).to_str().expect("utf-8 path").to_owned()
}

/// Runs a generator into `dir`, returns the summary printed on stdout (`--json`).
fn generate(dir: &Path, tag: &str, args: &[&str]) -> (Value, String, String) {
    let (problem, truth) = (path(dir, &format!("{tag}.g2o")), path(dir, &format!("{tag}_truth.g2o")));
    let mut all = vec!["generate"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--out-problem", &problem, "--out-truth", &truth, "--json"]);
    let out = mapbench(&all);
    assert!(out.status.success(), "exit {:?}: {}", out.status.code(), text(&out.stderr));
    let stdout = text(&out.stdout);
    assert_eq!(stdout.lines().count(), 1, "one line: {stdout}");
    let summary: Value = serde_json::from_str(&stdout).expect("stdout is one JSON object");
    (summary, problem, truth)
}

fn info(file: &str) -> Value {
    let out = mapbench(&["info", file, "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("info JSON")
}

#[test]
fn each_generator_writes_files_that_read_back_with_its_summary() {
    let dir = tempfile::tempdir().expect("tempdir");
    let runs: [(&str, &[&str]); 3] = [
        ("manhattan", &["manhattan", "--poses", "500", "--seed", "3", "--fix-first"]),
        ("sphere", &["sphere", "--poses", "400", "--seed", "3"]),
        ("landmarks", &["landmarks", "--poses", "500", "--landmarks", "50", "--range", "4", "--seed", "3"]),
    ];
    for (tag, args) in runs {
        let (s, problem, truth) = generate(dir.path(), tag, args);
        for key in ["poses", "landmarks", "edges", "avg_degree", "chi2_truth", "dimensions", "seed", "generator"] {
            assert!(s.get(key).is_some(), "{tag}: key {key} in {s}");
        }
        assert_eq!(s["generator"], tag);
        let stats = info(&problem);
        for key in ["poses", "landmarks", "edges", "dim"] {
            assert_eq!(stats[key], s[key], "{tag}: {key}");
        }
        let avg = s["avg_degree"].as_f64().expect("number");
        assert!((avg - stats["avg_degree"].as_f64().expect("number")).abs() < 1e-12, "{tag}");
        assert_eq!(stats["fixed"], if tag == "manhattan" { 1 } else { 0 }, "{tag}");
        let truth_text = std::fs::read_to_string(&truth).expect("truth written");
        assert!(!truth_text.contains("EDGE"), "{tag}: the truth is vertex lines only");

        // `mapbench score` of the truth on the problem gives the summary's chi2_truth.
        let out = mapbench(&["score", "--problem", &problem, "--estimate", &truth, "--json"]);
        assert!(out.status.success(), "{tag}: {}", text(&out.stderr));
        let score: Value = serde_json::from_slice(&out.stdout).expect("score JSON");
        let chi2 = score["chi2"].as_f64().expect("chi2");
        let chi2_truth = s["chi2_truth"].as_f64().expect("chi2_truth");
        assert!((chi2 - chi2_truth).abs() <= 1e-9 * chi2_truth, "{tag}: score {chi2}, summary {chi2_truth}");
        let dims = s["dimensions"].as_f64().expect("dimensions");
        assert!((chi2_truth / dims - 1.0).abs() < 0.1, "{tag}: chi2_truth {chi2_truth} for {dims} dimensions");
    }
}

#[test]
fn same_seed_same_bytes_other_seed_other_bytes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let args = ["manhattan", "--poses", "300", "--avg-degree", "8"];
    let run = |tag: &str, seed: &str| {
        let mut a = args.to_vec();
        a.extend_from_slice(&["--seed", seed]);
        let (_, p, t) = generate(dir.path(), tag, &a);
        (std::fs::read(p).expect("problem"), std::fs::read(t).expect("truth"))
    };
    let a = run("a", "42");
    let b = run("b", "42");
    let c = run("c", "43");
    assert_eq!(a, b, "same seed, same bytes");
    assert_ne!(a.0, c.0, "another seed, another problem");
    assert_ne!(a.1, c.1, "another seed, another truth");
}

#[test]
fn avg_degree_sets_the_degree() {
    let dir = tempfile::tempdir().expect("tempdir");
    for d in ["3", "6", "12", "20"] {
        let (s, _, _) = generate(dir.path(), d, &["manhattan", "--poses", "300", "--avg-degree", d]);
        let want: f64 = d.parse().expect("number");
        let got = s["avg_degree"].as_f64().expect("number");
        assert!((got - want).abs() / want < 0.1, "asked {want}, got {got}");
    }
}

#[test]
fn without_json_the_summary_goes_to_stderr() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (p, t) = (path(dir.path(), "p.g2o"), path(dir.path(), "t.g2o"));
    let out = mapbench(&["generate", "sphere", "--poses", "100", "--out-problem", &p, "--out-truth", &t]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(out.stdout.is_empty());
    let s: Value = serde_json::from_str(text(&out.stderr).trim()).expect("stderr is one JSON line");
    assert_eq!(s["poses"], 100);
    assert_eq!(s["dim"], 3);
}

#[test]
fn bad_flags_exit_2_with_a_reason() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (p, t) = (path(dir.path(), "p.g2o"), path(dir.path(), "t.g2o"));
    let cases: [(&[&str], &str); 10] = [
        (&["manhattan", "--loop-closure-prob", "1.5"], "probability"),
        (&["manhattan", "--poses", "100", "--avg-degree", "500"], "out of reach"),
        (&["manhattan", "--avg-degree", "1"], "at least"),
        (&["manhattan", "--avg-degree", "6", "--max-loop-closures", "2"], "cannot be used with"),
        (&["manhattan", "--sigma-xy", "-0.1"], "positive"),
        (&["manhattan", "--information", "1 2 3"], "6 numbers"),
        (&["manhattan", "--information", "1 0 0 1 0 x"], "not a number"),
        (&["sphere", "--sigma-theta", "3"], "rotation"),
        (&["landmarks", "--landmarks", "0"], "landmarks"),
        (&["landmarks", "--poses", "many"], "invalid value"),
    ];
    for (args, reason) in cases {
        let mut all = vec!["generate"];
        all.extend_from_slice(args);
        all.extend_from_slice(&["--out-problem", &p, "--out-truth", &t]);
        let out = mapbench(&all);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", text(&out.stderr));
        assert!(text(&out.stderr).contains(reason), "{args:?}: wanted '{reason}' in: {}", text(&out.stderr));
    }
    assert!(!Path::new(&p).exists(), "nothing is written when the flags are refused");
    let out = mapbench(&["generate", "manhattan", "--out-problem", &p, "--out-truth", &p]);
    assert_eq!(out.status.code(), Some(2));
    let out = mapbench(&["generate", "manhattan", "--out-problem", &p]);
    assert_eq!(out.status.code(), Some(2), "--out-truth is required");
    let missing = path(dir.path(), "no/such/dir/p.g2o");
    let out = mapbench(&["generate", "manhattan", "--poses", "20", "--out-problem", &missing, "--out-truth", &t]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("cannot write"), "{}", text(&out.stderr));
}

/// Issue 20: false loop closures added to a problem of each dimension: the
/// corrupted problem, the inlier set (one line per edge) and the truth, the
/// same bytes for the same seed, refusals with exit code 2.
#[test]
fn outliers_corrupt_a_problem_with_its_answer_beside_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (tag, args) in [
        ("m", &["manhattan", "--poses", "400", "--seed", "1"][..]),
        ("s", &["sphere", "--poses", "400", "--seed", "1"][..]),
    ] {
        let (s, problem, truth) = generate(dir.path(), tag, args);
        let closures = info(&problem)["loop_closure_edges"].as_u64().expect("closures");
        for kind in ["random", "local", "group"] {
            let out_dir = path(dir.path(), &format!("{tag}-{kind}"));
            let run = |seed: &str| {
                let out = mapbench(&[
                    "generate",
                    "outliers",
                    &problem,
                    "--truth",
                    &truth,
                    "--ratio",
                    "0.5",
                    "--kind",
                    kind,
                    "--group-size",
                    "4",
                    "--seed",
                    seed,
                    "--out",
                    &out_dir,
                    "--json",
                ]);
                assert!(out.status.success(), "{kind}: {}", text(&out.stderr));
                let report: Value = serde_json::from_slice(&out.stdout).expect("one JSON line");
                let read = |name: &str| std::fs::read_to_string(Path::new(&out_dir).join(name)).expect(name);
                (report, read("problem.g2o"), read("inliers.txt"), read("truth.g2o"))
            };
            let (report, corrupted, inliers, copied) = run("5");
            let added = (0.5 * closures as f64).round() as u64;
            assert_eq!(report["false_loop_closures"], added, "{report}");
            assert_eq!(report["true_loop_closures"], closures);
            let stats = info(&path(Path::new(&out_dir), "problem.g2o"));
            assert_eq!(stats["edges"].as_u64().unwrap(), s["edges"].as_u64().unwrap() + added);
            assert_eq!(inliers.lines().count() as u64, stats["edges"].as_u64().unwrap());
            assert_eq!(inliers.lines().filter(|l| *l == "0").count() as u64, added);
            assert_eq!(
                copied,
                std::fs::read_to_string(&truth).unwrap(),
                "the truth is the problem's: the vertices stay"
            );
            // The truth scores the true edges as before and pays for the false ones.
            let scored = mapbench(&[
                "score",
                "--problem",
                &path(Path::new(&out_dir), "problem.g2o"),
                "--estimate",
                &truth,
                "--json",
            ]);
            let scored: Value = serde_json::from_slice(&scored.stdout).expect("score JSON");
            assert!(scored["chi2"].as_f64().unwrap() > 2.0 * s["chi2_truth"].as_f64().unwrap(), "{kind}: {scored}");
            let again = run("5");
            assert_eq!((again.1, again.2), (corrupted.clone(), inliers.clone()), "{kind}: deterministic");
            assert_ne!(run("6").1, corrupted, "{kind}: another seed, other closures");
        }
    }
    // Refusals say why.
    let (_, problem, _) = generate(dir.path(), "r", &["manhattan", "--poses", "100", "--seed", "1"]);
    let out_dir = path(dir.path(), "r-out");
    for (args, says) in [
        (vec!["--ratio", "-1", "--kind", "random"], "the ratio must be a number from 0 to 100"),
        (vec!["--ratio", "0.1", "--kind", "near"], "invalid value 'near'"),
        (vec!["--ratio", "0.1", "--kind", "group", "--group-size", "0"], "--group-size"),
    ] {
        let mut all = vec!["generate", "outliers", &problem, "--out", &out_dir];
        all.extend(args);
        let out = mapbench(&all);
        assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
        assert!(text(&out.stderr).contains(says), "{says}: {}", text(&out.stderr));
    }
    let out =
        mapbench(&["generate", "outliers", "missing.g2o", "--ratio", "0.1", "--kind", "random", "--out", &out_dir]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("missing.g2o"), "{}", text(&out.stderr));
}
