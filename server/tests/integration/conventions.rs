//! Issue 19: a GTSAM user is not penalised by GTSAM's reader. GTSAM itself
//! (the peers' virtualenv, `../shared/peers/setup.sh`) solves a real 3D
//! problem downloaded from a real server, once as it is stored (g2o's
//! convention) and once with `?convention=gtsam`; each of its posteriors is
//! scored on the stored problem. The GTSAM-convention download reaches the
//! optimum to 1e-6 relative; the plain one lands well above it, which is the
//! gap the convention closes.
//!
//! Skips with a message without the shared datasets or the peers' Python
//! (`$MAPBENCH_PEERS_PYTHON`, else `${TMPDIR:-/tmp}/mapbench-peers/bin/python`).

#![allow(clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use common::process;

use mapbench_evaluator::{Named, evaluate, read_estimate, read_problem};
use serde_json::Value;

use crate::common;

fn peers() -> Option<(PathBuf, PathBuf)> {
    let python = std::env::var_os("MAPBENCH_PEERS_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join("mapbench-peers/bin/python"));
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/peers/gtsam_solve.py");
    let works = python.is_file()
        && script.is_file()
        && Command::new(&python).args(["-c", "import gtsam"]).stdout(Stdio::null()).status().is_ok_and(|s| s.success());
    works.then_some((python, script))
}

/// GTSAM's Levenberg-Marquardt on `problem`; its posterior at full precision.
fn gtsam_solve(python: &Path, script: &Path, problem: &Path) -> Vec<u8> {
    let out = problem.with_extension("gtsam.g2o");
    let run = Command::new(python)
        .arg(script)
        .arg(problem)
        .args(["--method", "lm", "--out-precise"])
        .arg(&out)
        .current_dir(script.parent().unwrap())
        .output()
        .unwrap();
    assert!(run.status.success(), "GTSAM failed on {}: {}", problem.display(), String::from_utf8_lossy(&run.stderr));
    std::fs::read(out).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gtsam_reaches_the_optimum_on_a_gtsam_convention_download() {
    let Some(datasets) = common::datasets_dir() else { return };
    let Some((python, script)) = peers() else {
        eprintln!("skipping: no peers' Python with GTSAM (../shared/peers/setup.sh, or MAPBENCH_PEERS_PYTHON)");
        return;
    };
    // A real server on a data dir with sphere2500 imported, as a host runs them.
    let d = process::dirs();
    let problem = datasets.join("3d/sphere2500.g2o").display().to_string();
    let truth = datasets.join("3d/sphere2500_groundtruth.g2o").display().to_string();
    let mut import: Vec<String> =
        ["dataset", "import", "--suite", "conventions", "--slug", "sphere2500"].map(String::from).into();
    import.extend(["--problem".into(), problem, "--truth".into(), truth]);
    import.extend(process::dir_args(&d));
    process::run(&import);
    let (server, base) = process::serve(&d, &[], &[]);
    let c = reqwest::Client::new();
    let get = |url: String| {
        let c = c.clone();
        async move { c.get(url).send().await.unwrap() }
    };
    let stored = get(format!("{base}/api/v1/datasets/sphere2500/problem")).await.bytes().await.unwrap().to_vec();
    let gtsam = get(format!("{base}/api/v1/datasets/sphere2500/problem?convention=gtsam")).await;
    assert_eq!(gtsam.status(), 200);
    let gtsam = gtsam.bytes().await.unwrap().to_vec();
    assert_ne!(stored, gtsam, "3D information is rescaled");
    let bad = get(format!("{base}/api/v1/datasets/sphere2500/problem?convention=ceres")).await;
    assert_eq!(bad.status(), 400);
    let dataset: Value = get(format!("{base}/api/v1/datasets/sphere2500")).await.json().await.unwrap();
    let optimum = dataset["chi2_optimum"].as_f64().unwrap();
    drop(server);

    let problem = read_problem("sphere2500.g2o", &stored, None).unwrap();
    let scored = |posterior: &[u8]| {
        let estimate = read_estimate("gtsam.g2o", posterior, None).unwrap();
        evaluate(&problem, Named { name: "gtsam.g2o", estimate: &estimate }, None, None).unwrap().chi2.total
    };
    let (plain_path, gtsam_path) = (d.root.join("plain.g2o"), d.root.join("gtsam.g2o"));
    std::fs::write(&plain_path, &stored).unwrap();
    std::fs::write(&gtsam_path, &gtsam).unwrap();
    let plain = scored(&gtsam_solve(&python, &script, &plain_path));
    let converted = scored(&gtsam_solve(&python, &script, &gtsam_path));
    println!("chi2 optimum {optimum}; GTSAM on the stored problem {plain}, on the GTSAM convention {converted}");
    assert!((converted - optimum).abs() <= 1e-6 * optimum, "GTSAM in its convention: {converted} vs {optimum}");
    assert!(plain > optimum * 1.01, "the gap the convention closes: {plain} vs {optimum}");
}
