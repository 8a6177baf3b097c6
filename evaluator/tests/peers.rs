//! Agreement with the field's own tools: chi2 equal to g2o's (g2opy) and
//! MSE_xy / MSE_theta equal to evo's APE RMSE squared, to 1e-9 relative.
//!
//! The peers' numbers are in tests/golden/peers.json, made by the command in
//! its "generated_by" field (tests/golden/make_golden.py, run in the peers'
//! virtualenv; see ../shared/peers/README.md).

#![allow(clippy::panic)]

mod common;

use std::path::PathBuf;

use mapbench_evaluator::{Named, evaluate, read_estimate, read_problem};
use serde_json::Value;

const TOLERANCE: f64 = 1e-9;

fn resolve(path: &str, datasets: Option<&PathBuf>) -> Option<PathBuf> {
    if let Some(rest) = path.strip_prefix("golden:") {
        Some(common::golden_dir().join(rest))
    } else if let Some(rest) = path.strip_prefix("datasets:") {
        datasets.map(|d| d.join(rest))
    } else {
        panic!("unknown path kind: {path}")
    }
}

fn close(ours: f64, theirs: f64) -> bool {
    (ours - theirs).abs() <= TOLERANCE * theirs.abs().max(1e-300)
}

#[test]
fn chi2_and_mse_agree_with_g2o_and_evo() {
    let golden: Value =
        serde_json::from_str(&std::fs::read_to_string(common::golden_dir().join("peers.json")).expect("peers.json"))
            .expect("peers.json is JSON");
    let datasets = common::datasets_dir();
    let mut compared = Vec::new();
    let mut failures = Vec::new();
    for case in golden["cases"].as_array().expect("cases") {
        let name = case["name"].as_str().expect("name");
        let path = |key: &str| case[key].as_str().and_then(|p| resolve(p, datasets.as_ref()));
        let (Some(problem_path), Some(estimate_path)) = (path("problem"), path("estimate")) else {
            eprintln!("skipping {name}: datasets absent");
            continue;
        };
        let read = |p: &PathBuf| std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let problem = read_problem(name, &read(&problem_path), None).expect("problem parses");
        let estimate = read_estimate(name, &read(&estimate_path), None).expect("estimate parses");
        let truth = path("truth").map(|t| read_estimate(name, &read(&t), None).expect("truth parses"));
        let e = evaluate(
            &problem,
            Named { name, estimate: &estimate },
            truth.as_ref().map(|t| Named { name, estimate: t }),
            None,
        )
        .expect("evaluates");

        let mut check = |key: &str, ours: f64| {
            let theirs = case[key].as_f64().unwrap_or_else(|| panic!("{name}: {key}"));
            if !close(ours, theirs) {
                failures
                    .push(format!("{name} {key}: ours {ours:e}, peer {theirs:e}, rel {:e}", (ours - theirs) / theirs));
            }
        };
        check("chi2", e.chi2.total);
        assert_eq!(e.problem.poses as u64, case["poses"].as_u64().expect("poses"), "{name}");
        assert_eq!(e.problem.landmarks as u64, case["landmarks"].as_u64().expect("landmarks"), "{name}");
        assert_eq!(e.problem.edges as u64, case["edges"].as_u64().expect("edges"), "{name}");
        if let Some(t) = e.truth {
            check("chi2_truth", t.chi2_reference);
            check("mse_xy", t.accuracy.mse_xy);
            check("mse_theta", t.accuracy.mse_theta);
            check("rmse_xy", t.accuracy.rmse_xy);
            check("rmse_theta", t.accuracy.rmse_theta);
        }
        compared.push(name.to_owned());
    }
    assert!(failures.is_empty(), "disagreements with the peers:\n{}", failures.join("\n"));
    // The fixtures alone cover landmarks in 2D and 3D; with the datasets, M3500, city10000 and sphere2500 too.
    for must in ["landmarks2d", "landmarks3d"] {
        assert!(compared.iter().any(|c| c == must), "{must} compared");
    }
    if datasets.is_some() {
        for must in ["m3500_carlone", "city10000", "sphere2500", "dlr_landmarks"] {
            assert!(compared.iter().any(|c| c == must), "{must} compared");
        }
    }
}
