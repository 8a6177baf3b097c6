//! The short fuzzing run of CI: each cargo-fuzz target of fuzz/ for a few
//! seconds, from the corpus `fuzz/seed_corpus.sh` seeds out of the shared
//! datasets. A crash fails the test (libFuzzer writes the input under
//! fuzz/artifacts/; make it a regression test, see fuzz/README.md). The long
//! runs are in BENCHMARKS.md.
//!
//! Needs cargo-fuzz (`cargo install cargo-fuzz`, which .ci/run does); without
//! it the test says it is skipping and passes. It builds without sanitizers
//! (`-s none`: the readers have no unsafe code) on the stable compiler
//! (`RUSTC_BOOTSTRAP=1` lets it take cargo-fuzz's flags).

#![allow(clippy::unwrap_used, clippy::panic)]

use std::path::Path;
use std::process::Command;

const TARGETS: &[&str] = &["parse_problem", "parse_estimate", "parse_timing", "unpack_archive"];

/// Seconds per target.
const SECONDS: u32 = 15;

#[test]
fn every_fuzz_target_runs_without_a_crash() {
    let has_cargo_fuzz = Command::new("cargo").args(["fuzz", "--version"]).output().is_ok_and(|o| o.status.success());
    if !has_cargo_fuzz {
        eprintln!("skipping: cargo-fuzz is not installed (cargo install cargo-fuzz)");
        return;
    }
    let fuzz = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz");
    let seeded = Command::new("sh").arg("seed_corpus.sh").current_dir(&fuzz).output().unwrap();
    assert!(seeded.status.success(), "seed_corpus.sh: {}", String::from_utf8_lossy(&seeded.stderr));
    for target in TARGETS {
        let out = Command::new("cargo")
            .args(["fuzz", "run", "-s", "none", target, "--"])
            .arg(format!("-max_total_time={SECONDS}"))
            .args(["-max_len=8192", "-dict=pose_graph.dict", "-print_final_stats=1"])
            .current_dir(&fuzz)
            .env("RUSTC_BOOTSTRAP", "1")
            // The outer cargo's settings are for the workspace, not for the fuzz crate's build.
            .env_remove("RUSTFLAGS")
            .env_remove("CARGO_TARGET_DIR")
            .output()
            .unwrap();
        let log = String::from_utf8_lossy(&out.stderr);
        let runs = log.lines().find(|l| l.starts_with("stat::number_of_executed_units")).unwrap_or("no stats");
        println!("{target}: {runs}");
        assert!(out.status.success(), "fuzz target {target} failed:\n{}", &log[log.len().saturating_sub(3000)..]);
    }
}
