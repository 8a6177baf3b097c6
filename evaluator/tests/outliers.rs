//! GNC-TLS on the real M3500 with as many false loop closures as half its
//! true ones (issue 20's "done means"): the inlier set is recovered and the
//! clean optimum reached.

#![allow(clippy::panic, clippy::unwrap_used)]

mod common;

use mapbench_evaluator::generate::outliers::{Corruption, Kind, corrupt};
use mapbench_evaluator::outliers::{clean, outlier_scores};
use mapbench_evaluator::solve::{Method, Options, solve};
use mapbench_evaluator::{Named, read_problem};

#[test]
fn gnc_tls_recovers_m3500s_inlier_set_at_half_random_false_closures() {
    let Some(dir) = common::datasets_dir() else { return };
    let text = std::fs::read(dir.join("2d/m3500_carlone.g2o")).unwrap();
    let problem = read_problem("m3500_carlone.g2o", &text, None).unwrap();
    let c = Corruption { ratio: 0.5, kind: Kind::Random, seed: 7, ..Corruption::default() };
    let out = corrupt(&problem, &c, &mut |_| {}).unwrap();
    assert_eq!(out.added, 977);
    let clean_optimum = solve(&clean(&out.problem, &out.inliers), &Options::new(Method::GaussNewton)).estimate;

    // M3500's information matrices overstate its noise about elevenfold (chi2
    // per edge at the optimum is 0.025, against 3 for its three degrees of
    // freedom), so a width set by the chi-square quantile of the file's own
    // scale (3.4) lets false closures through that bend the map by less than
    // that; half a unit of its Mahalanobis distance is about 5 of the real sigmas.
    let options = Options { kernel_width: Some(0.5), ..Options::new(Method::GncTls) };
    let s = solve(&out.problem, &options);
    let scores = outlier_scores(
        &out.problem,
        Named { name: "gnc-tls", estimate: &s.estimate },
        &out.inliers,
        Some(Named { name: "clean optimum", estimate: &clean_optimum }),
        s.report.weights.as_deref(),
    )
    .unwrap();
    let found = scores.classification;
    assert_eq!(found.outlier_recall, Some(1.0), "every false closure rejected: {scores:?}");
    assert!(found.outlier_precision.unwrap() > 0.95, "few true ones with them: {scores:?}");
    assert!(scores.mse_xy_clean.unwrap() < 1e-2, "the clean optimum reached: {scores:?}");
}
