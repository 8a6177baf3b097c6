//! Issue 19: the tie tolerances of `metrics::Tie`, measured on the real
//! datasets as BENCHMARKS.md section 11 states them. Each problem's optimum
//! (`baselines::optimum`, from its truth) is written with full precision and
//! again with 6 significant digits (C's `%g`, GTSAM's writeG2o); scored
//! against the same truth and optimum, every ranked metric must tie. The
//! relative changes are printed: `cargo test -p mapbench --test integration
//! -- ties:: --nocapture` is the table's command.

#![allow(clippy::unwrap_used, clippy::panic)]

use mapbench::metrics::ALL;
use mapbench_evaluator::formats::write_estimate;
use mapbench_evaluator::{Named, baselines, evaluate, read_estimate};

use crate::common::{self, six_digits};

#[test]
fn a_six_digit_file_of_the_optimum_ties_with_the_optimum() {
    let Some(data) = common::datasets_dir() else { return };
    for (problem, truth) in [
        ("3d/sphere2500.g2o", "3d/sphere2500_groundtruth.g2o"),
        ("2d/m3500_olson.g2o", "2d/m3500_groundtruth.g2o"),
        ("2d/city10000.g2o", "2d/city10000_groundtruth.g2o"),
    ] {
        let read = |p: &str| std::fs::read(data.join(p)).unwrap();
        let graph = mapbench_evaluator::read_problem(problem, &read(problem), None).unwrap();
        let truth = read_estimate(truth, &read(truth), None).unwrap();
        let optimum = baselines::optimum(&graph, Some(&truth), &[], None).unwrap().estimate;
        let full = write_estimate(&optimum);
        let six = read_estimate("six.g2o", six_digits(&full).as_bytes(), None).unwrap();
        let full = read_estimate("full.g2o", full.as_bytes(), None).unwrap();
        let score = |e| {
            let ev = evaluate(
                &graph,
                Named { name: "posterior", estimate: e },
                Some(Named { name: "truth", estimate: &truth }),
                Some(Named { name: "optimum", estimate: &optimum }),
            )
            .unwrap();
            serde_json::to_value(ev).unwrap()
        };
        let (a, b) = (score(&full), score(&six));
        let mut line = Vec::new();
        for m in ALL.iter().filter(|m| m.ranked) {
            let (Some(x), Some(y)) = (a[m.key].as_f64(), b[m.key].as_f64()) else { continue };
            // Against the optimum the full file's MSE is 0 (to rounding): the change is absolute.
            let from_zero = m.key.starts_with("mse_") && m.key.ends_with("_optimum");
            let change = if from_zero { (y - x).abs() } else { (y - x).abs() / x.abs() };
            line.push(format!("{} {change:.1e}", m.key));
            assert!(m.ties(x, y), "{problem}: {} {x} and {y} at 6 digits must tie", m.key);
        }
        assert!(b["chi2"].as_f64() > a["chi2"].as_f64() || a["chi2"] == b["chi2"], "{problem}");
        assert!(line.len() >= 6, "{problem}: the ranked metrics are scored: {line:?}");
        println!("{problem}: {}", line.join(", "));
    }
}
