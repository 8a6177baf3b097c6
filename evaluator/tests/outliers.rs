//! The robust methods on the real M3500 with false loop closures: GNC-TLS at
//! as many as half its true ones (issue 20's "done means") and DCS at a tenth
//! of them recover the inlier set and reach the clean optimum; Huber, which
//! fails there, fails as GTSAM's does.

#![allow(clippy::panic, clippy::unwrap_used)]

mod common;

use mapbench_evaluator::generate::outliers::{Corrupted, Corruption, Kind, corrupt};
use mapbench_evaluator::outliers::{OutlierScores, clean, outlier_scores};
use mapbench_evaluator::solve::{Method, Options, Solution, Stop, solve};
use mapbench_evaluator::{Estimate, Named, read_problem};

/// M3500 with `ratio` random false closures (seed 7), and its clean optimum.
fn corrupted_m3500(ratio: f64) -> Option<(Corrupted, Estimate)> {
    let dir = common::datasets_dir()?;
    let text = std::fs::read(dir.join("2d/m3500_carlone.g2o")).unwrap();
    let problem = read_problem("m3500_carlone.g2o", &text, None).unwrap();
    let c = Corruption { ratio, kind: Kind::Random, seed: 7, ..Corruption::default() };
    let out = corrupt(&problem, &c, &mut |_| {}).unwrap();
    let clean_optimum = solve(&clean(&out.problem, &out.inliers), &Options::new(Method::GaussNewton)).estimate;
    Some((out, clean_optimum))
}

/// The outlier scores of `options`' solve of `out`, against its clean optimum.
fn solved_scores(out: &Corrupted, clean_optimum: &Estimate, options: &Options) -> OutlierScores {
    scores_of(out, clean_optimum, &solve(&out.problem, options))
}

fn scores_of(out: &Corrupted, clean_optimum: &Estimate, s: &Solution) -> OutlierScores {
    outlier_scores(
        &out.problem,
        Named { name: s.report.method.name(), estimate: &s.estimate },
        &out.inliers,
        Some(Named { name: "clean optimum", estimate: clean_optimum }),
        s.report.weights.as_deref(),
    )
    .unwrap()
}

#[test]
fn dcs_recovers_m3500s_inlier_set_and_its_clean_optimum_at_a_tenth_random_false_closures() {
    let Some((out, clean_optimum)) = corrupted_m3500(0.1) else { return };
    assert_eq!(out.added, 195);
    let scores = solved_scores(&out, &clean_optimum, &Options::new(Method::Dcs));
    let found = scores.classification;
    assert_eq!(found.outlier_recall, Some(1.0), "every false closure rejected: {scores:?}");
    assert_eq!(found.outlier_precision, Some(1.0), "and no true one: {scores:?}");
    // In g2o's chart (the error of chi2, g2o's additive update) DCS stopped in
    // another minimum of its cost, 10.7 m^2 from the clean optimum; in the SE(2)
    // logarithm's (GTSAM's) it reaches it, as GTSAM's DCS does (0.04 m^2 both).
    assert!(scores.mse_xy_clean.unwrap() < 0.1, "the clean optimum reached: {scores:?}");
}

#[test]
fn gnc_tls_recovers_m3500s_inlier_set_at_half_random_false_closures() {
    let Some((out, clean_optimum)) = corrupted_m3500(0.5) else { return };
    assert_eq!(out.added, 977);

    // M3500's information matrices overstate its noise about elevenfold (chi2
    // per edge at the optimum is 0.025, against 3 for its three degrees of
    // freedom), so a width set by the chi-square quantile of the file's own
    // scale (3.4) lets false closures through that bend the map by less than
    // that; half a unit of its Mahalanobis distance is about 5 of the real sigmas.
    let options = Options { kernel_width: Some(0.5), ..Options::new(Method::GncTls) };
    let scores = solved_scores(&out, &clean_optimum, &options);
    let found = scores.classification;
    assert_eq!(found.outlier_recall, Some(1.0), "every false closure rejected: {scores:?}");
    assert!(found.outlier_precision.unwrap() > 0.95, "few true ones with them: {scores:?}");
    assert!(scores.mse_xy_clean.unwrap() < 1e-2, "the clean optimum reached: {scores:?}");
}

#[test]
fn huber_takes_gtsams_path_on_m3500_at_a_tenth_random_false_closures() {
    let Some((out, clean_optimum)) = corrupted_m3500(0.1) else { return };
    let solution = solve(&out.problem, &Options::new(Method::Huber));
    // GTSAM's count: 100 accepted steps (the estimate, and so chi2, moves only
    // at those), and the rejected ones beside them are no iterations.
    let report = &solution.report;
    let accepted = report.trace.windows(2).filter(|w| w[1].chi2 != w[0].chi2).count();
    assert_eq!((report.stop.clone(), accepted), (Stop::MaxIterations, 100), "{:?}", report.iterations);
    assert!(report.iterations > 100, "rejected steps besides: {}", report.iterations);
    let scores = scores_of(&out, &clean_optimum, &solution);
    let found = scores.classification;
    // GTSAM 4.3's Levenberg-Marquardt on Huber noise models, from the same
    // file (scripts/compare_robust.py, at 1e-6 and at its default 1e-5 alike),
    // stops at its limit of 100 iterations having
    // rejected 243 edges, 164 of the 195 false closures among them. Huber is
    // far from the clean optimum there (825 m^2), so the classification tells
    // the path: with Nielsen's damping (this loop's own) it is 184 of 261, and with
    // GTSAM's damping but every factorisation counted, 161 of 243. One edge
    // either way is allowed for another CPU's rounding along 100 steps.
    let rejected_false = found.outlier_recall.unwrap() * 195.0;
    let rejected = rejected_false / found.outlier_precision.unwrap();
    assert!((rejected_false - 164.0).abs() < 1.5, "GTSAM's false closures rejected: {scores:?}");
    assert!((rejected - 243.0).abs() < 1.5, "GTSAM's edges rejected: {scores:?}");
}
