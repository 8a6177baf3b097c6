//! Every score a submission gets on a dataset, in one table: its key (in the
//! stored evaluation, the API and `?metric=`), its headings, which way is
//! better, whether the leaderboard ranks by it, and whether it locates single
//! vertices or edges of the reference (then it is never published for a
//! hidden dataset). A new score of the evaluator is one row here; a key that
//! an [`mapbench_evaluator::Evaluation`] has and this table neither lists nor
//! excludes ([`NOT_SCORES`]) fails a test, and is withheld from hidden
//! datasets until it is listed.

use mapbench_evaluator::Dim;

use crate::text::fmt_num;

/// A heading with its "xy" (positions) as "xyz" in space.
fn in_dimension(heading: &str, dim: Option<Dim>) -> String {
    match dim {
        Some(Dim::Three) => heading.split(' ').map(|w| if w == "xy" { "xyz" } else { w }).collect::<Vec<_>>().join(" "),
        Some(Dim::Two) | None => heading.to_owned(),
    }
}

/// Where a metric's value comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// The key of the stored evaluation (the evaluator's JSON).
    Evaluation,
    /// 1 when the evaluation counts as solved, else 0.
    Solved,
    /// The seconds reported (or, for code and baselines, measured).
    Seconds,
    /// Seconds divided by the submission's reference seconds.
    NormalizedSeconds,
}

/// The ground truth's own value of a metric (the leaderboard's reference row),
/// where it is known from the public chi2_truth alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TruthValue {
    /// Not shown.
    Unknown,
    /// chi2_truth itself.
    Chi2,
    /// chi2_truth / chi2_truth.
    One,
    /// The truth against itself.
    Zero,
    /// chi2_truth / chi2_optimum.
    Chi2OverOptimum,
}

/// One score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Metric {
    pub key: &'static str,
    /// The leaderboard's heading (ASCII: it is also the CSV's and the API's `metric_label`).
    pub label: &'static str,
    /// The submission page's column heading; `None`: not a column there.
    pub column: Option<&'static str>,
    pub lower_is_better: bool,
    /// Whether a leaderboard can be ranked by it (`?metric=`).
    pub ranked: bool,
    /// Whether it locates single vertices or edges of the reference (the worst
    /// vertex and its id, the transform onto the reference): never published
    /// for a hidden dataset, where a submission at a time would find them.
    pub locates_vertices: bool,
    pub source: Source,
    pub truth: TruthValue,
    pub explanation: &'static str,
    /// When two values rank equal ([`Metric::ties`]).
    pub tie: Tie,
    /// Ranked only on a suite with false loop closures ([`offered_on`]):
    /// elsewhere no result has it.
    pub outliers_only: bool,
    /// Ranked only on an online suite ([`offered_on`]): elsewhere no result has it.
    pub online_only: bool,
}

/// When two values of a metric are equal for the ranking: within a relative
/// tolerance, or a difference below an absolute floor, or printed alike.
///
/// The tolerances are what a posterior file can carry: a writer of 6
/// significant digits (GTSAM's writeG2o, C's `%g`) at the optimum must tie
/// with the optimum. Rounding the optimum of five shared datasets with ground
/// truth to 6 digits (BENCHMARKS.md, "Ties") changed chi2 by 4e-7
/// (sphere2500), 4.4e-6 (m3500) and 5.6e-6 (city10000) relative, MSE against
/// the truth by up to 2.2e-5, RMSE by half that, and the MSE against the
/// optimum from 0 to at most 4.5e-8 m^2 and 6.4e-12 rad^2. Each tolerance is
/// about twice the largest of these. Problems with very precise edges cannot
/// be carried by 6 digits at all (chi2 rose 2.5e-4 on ringcity, 1.6e-3 on
/// ring): the submission page says so (`evaluator::precision`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tie {
    pub relative: f64,
    pub floor: f64,
}

impl Tie {
    /// The tolerance in words, for /docs/metrics ("1e-5 relative, or 1e-6").
    pub fn describe(&self) -> String {
        let relative = format!("{:e} relative", self.relative);
        if self.floor > 0.0 { format!("{relative}, or {:e}", self.floor) } else { relative }
    }

    /// Equal to rounding in the last bits: for values the server computes itself.
    pub const EXACT: Tie = Tie { relative: 1e-9, floor: 0.0 };
    /// chi2 and its ratios.
    const CHI2: Tie = Tie { relative: 1e-5, floor: 0.0 };
    /// Mean squared errors against the ground truth.
    const MSE: Tie = Tie { relative: 5e-5, floor: 0.0 };
    /// Their square roots: half the relative change.
    const RMSE: Tie = Tie { relative: 2.5e-5, floor: 0.0 };
    /// Mean squared position error against the optimum, where the optimum's
    /// own value is 0: a millimetre's RMS is below what a file can carry.
    const MSE_XY_OPTIMUM: Tie = Tie { relative: 5e-5, floor: 1e-6 };
    /// The same for angles: 1e-5 rad RMS.
    const MSE_THETA_OPTIMUM: Tie = Tie { relative: 5e-5, floor: 1e-10 };
}

impl Metric {
    /// Its leaderboard heading on a suite of dimension `dim`: positions are
    /// "xy" in the plane and "xyz" in space (the key stays `mse_xy`).
    pub fn label_in(&self, dim: Option<Dim>) -> String {
        in_dimension(self.label, dim)
    }

    /// Its submission page heading, as [`Metric::label_in`].
    pub fn column_in(&self, dim: Option<Dim>) -> Option<String> {
        self.column.map(|c| in_dimension(c, dim))
    }

    /// Whether `a` and `b` rank equal: within the metric's [`Tie`], or equal
    /// as the pages print them (two equal printed values never rank apart).
    pub fn ties(&self, a: f64, b: f64) -> bool {
        let d = (a - b).abs();
        d <= self.tie.relative * a.abs().max(b.abs()) || d <= self.tie.floor || fmt_num(a) == fmt_num(b)
    }

    const fn with_tie(self, tie: Tie) -> Metric {
        Metric { tie, ..self }
    }

    /// An online run's step time (`scoring::STEP_KEYS`), ranked on online suites.
    const fn ranked_online(self) -> Metric {
        Metric { ranked: true, online_only: true, ..self }
    }

    /// A score of the outlier datasets, ranked on the suites that have them.
    const fn ranked_on_outliers(self, lower_is_better: bool) -> Metric {
        Metric { ranked: true, outliers_only: true, lower_is_better, ..self }
    }
}

/// A score of the evaluator that is shown on the submission page but not ranked.
const fn shown(key: &'static str, label: &'static str, column: &'static str, explanation: &'static str) -> Metric {
    Metric {
        key,
        label,
        column: Some(column),
        lower_is_better: true,
        ranked: false,
        locates_vertices: false,
        source: Source::Evaluation,
        truth: TruthValue::Unknown,
        explanation,
        tie: Tie::EXACT,
        outliers_only: false,
        online_only: false,
    }
}

/// A score of the evaluator that the leaderboard ranks, lower is better.
const fn ranked(
    key: &'static str,
    label: &'static str,
    column: Option<&'static str>,
    truth: TruthValue,
    explanation: &'static str,
) -> Metric {
    Metric {
        key,
        label,
        column,
        lower_is_better: true,
        ranked: true,
        locates_vertices: false,
        source: Source::Evaluation,
        truth,
        explanation,
        tie: Tie::EXACT,
        outliers_only: false,
        online_only: false,
    }
}

/// A score of the evaluator kept in the API's answer (where the data is public) only.
const fn stored(key: &'static str, label: &'static str, locates_vertices: bool, explanation: &'static str) -> Metric {
    Metric {
        key,
        label,
        column: None,
        lower_is_better: true,
        ranked: false,
        locates_vertices,
        source: Source::Evaluation,
        truth: TruthValue::Unknown,
        explanation,
        tie: Tie::EXACT,
        outliers_only: false,
        online_only: false,
    }
}

/// Every score, in the submission page's column order; the ranked ones in
/// this order are the leaderboard's choices, the first its default.
pub const ALL: &[Metric] = &[
    ranked("chi2", "chi2", Some("chi2"), TruthValue::Chi2, "sum of e^T Omega e over the problem's edges")
        .with_tie(Tie::CHI2),
    stored("chi2_odometry", "chi2 of the odometry edges", false, "chi2 over the edges between consecutive poses"),
    stored("chi2_loop_closure", "chi2 of the loop closures", false, "chi2 over the other pose-pose edges"),
    stored("chi2_landmark", "chi2 of the landmark edges", false, "chi2 over the pose-landmark edges"),
    shown("chi2_truth", "chi2_truth", "chi2 truth", "chi2 of the ground truth on the problem's edges"),
    ranked(
        "chi2_ratio",
        "chi2 / chi2_truth",
        Some("chi2 / chi2 truth"),
        TruthValue::One,
        "below 1 means the method fit the noise (overfitting)",
    )
    .with_tie(Tie::CHI2),
    shown("chi2_optimum", "chi2_optimum", "chi2 optimum", "chi2 of the best minimum the server's solvers found"),
    ranked(
        "chi2_ratio_optimum",
        "chi2 / chi2_optimum",
        Some("chi2 / chi2 optimum"),
        TruthValue::Chi2OverOptimum,
        "1 is the best minimum the server's solvers found",
    )
    .with_tie(Tie::CHI2),
    ranked(
        "mse_xy",
        "MSE xy (m^2)",
        Some("MSE xy (m²)"),
        TruthValue::Zero,
        "mean squared position error against the ground truth, after rigid alignment",
    )
    .with_tie(Tie::MSE),
    ranked(
        "mse_theta",
        "MSE theta (rad^2)",
        Some("MSE θ (rad²)"),
        TruthValue::Zero,
        "mean squared rotation error against the ground truth, after rigid alignment",
    )
    .with_tie(Tie::MSE),
    ranked("rmse_xy", "RMSE xy (m)", Some("RMSE xy (m)"), TruthValue::Zero, "sqrt(MSE xy): evo's APE translation RMSE")
        .with_tie(Tie::RMSE),
    ranked(
        "rmse_theta",
        "RMSE theta (rad)",
        Some("RMSE θ (rad)"),
        TruthValue::Zero,
        "sqrt(MSE theta): evo's APE rotation-angle RMSE",
    )
    .with_tie(Tie::RMSE),
    ranked(
        "mse_xy_optimum",
        "MSE xy vs optimum (m^2)",
        Some("MSE xy vs optimum (m²)"),
        TruthValue::Unknown,
        "mean squared position error against the optimum",
    )
    .with_tie(Tie::MSE_XY_OPTIMUM),
    ranked(
        "mse_theta_optimum",
        "MSE theta vs optimum (rad^2)",
        Some("MSE θ vs optimum (rad²)"),
        TruthValue::Unknown,
        "mean squared rotation error against the optimum",
    )
    .with_tie(Tie::MSE_THETA_OPTIMUM),
    stored("rmse_xy_optimum", "RMSE xy vs optimum (m)", false, "sqrt(MSE xy vs optimum)"),
    stored("rmse_theta_optimum", "RMSE theta vs optimum (rad)", false, "sqrt(MSE theta vs optimum)"),
    // Outlier datasets (false loop closures; DESIGN.md section 3): ranked on
    // the suites that have such datasets ([`offered_on`]), where every result
    // has them (precision and recall where the method declared its weights).
    stored("chi2_inliers", "chi2 of the true edges", false, "chi2 over the true edges only (the hidden inlier set)"),
    stored(
        "chi2_inliers_ratio",
        "chi2 inliers / clean optimum",
        false,
        "chi2_inliers over the clean optimum's (the optimum of the true edges alone)",
    )
    .with_tie(Tie::CHI2)
    .ranked_on_outliers(true),
    stored(
        "mse_xy_clean",
        "MSE xy vs clean optimum (m^2)",
        false,
        "mean squared position error against the clean optimum",
    )
    .with_tie(Tie::MSE_XY_OPTIMUM)
    .ranked_on_outliers(true),
    stored(
        "mse_theta_clean",
        "MSE theta vs clean optimum (rad^2)",
        false,
        "mean squared rotation error against the clean optimum",
    )
    .with_tie(Tie::MSE_THETA_OPTIMUM)
    .ranked_on_outliers(true),
    stored(
        "outlier_precision",
        "outlier precision",
        false,
        "of the edges the declared weights reject (< 0.5), the share that are false; null without weights",
    )
    .ranked_on_outliers(false),
    stored(
        "outlier_recall",
        "outlier recall",
        false,
        "of the false edges, the share the weights reject; null without weights",
    )
    .ranked_on_outliers(false),
    stored("outlier_f1", "outlier F1", false, "the harmonic mean of outlier precision and recall")
        .ranked_on_outliers(false),
    stored(
        "outlier_ap",
        "outlier AP",
        false,
        "average precision of the edges ranked by ascending weight, the false edges the positives",
    )
    .ranked_on_outliers(false),
    // Online suites (ONLINE.md): each step timed by the server, in the sandbox.
    stored(
        "step_mean_normalised",
        "amortised step time / incremental-batch",
        false,
        "the mean time per step over incremental-batch's on the same dataset, run beside it in the same sandbox",
    )
    .ranked_online(),
    stored(
        "step_max_normalised",
        "worst step time / incremental-batch",
        false,
        "the longest step's time over incremental-batch's longest on the same dataset",
    )
    .ranked_online(),
    stored(
        "step_p99_normalised",
        "p99 step time / incremental-batch",
        false,
        "the 99th percentile step time over incremental-batch's",
    ),
    stored(
        "step_total_normalised",
        "total step time / incremental-batch",
        false,
        "the sum of the step times over incremental-batch's",
    ),
    stored("step_mean_seconds", "amortised step time (s)", false, "the mean time per step, measured by the server")
        .ranked_online(),
    stored("step_max_seconds", "worst step time (s)", false, "the longest step's time, measured by the server")
        .ranked_online(),
    stored("step_p99_seconds", "p99 step time (s)", false, "the 99th percentile of the step times (nearest rank)"),
    stored("step_total_seconds", "total step time (s)", false, "the sum of the step times"),
    stored("max_error_xy", "max error xy (m)", true, "the largest position error against the ground truth"),
    stored("max_error_xy_id", "vertex of the max error xy", true, "the vertex with the largest position error"),
    stored("max_error_theta", "max error theta (rad)", true, "the largest rotation error against the ground truth"),
    stored("max_error_theta_id", "pose of the max error theta", true, "the pose with the largest rotation error"),
    stored("alignment_angle", "alignment angle (rad)", true, "the rotation of the alignment onto the ground truth"),
    stored("alignment_translation", "alignment translation (m)", true, "the translation of that alignment"),
    stored(
        "max_error_xy_optimum",
        "max error xy vs optimum (m)",
        true,
        "the largest position error against the optimum",
    ),
    stored(
        "max_error_theta_optimum",
        "max error theta vs optimum (rad)",
        true,
        "the largest rotation error against the optimum",
    ),
    Metric {
        key: "solved",
        label: "solved",
        column: Some("solved"),
        lower_is_better: false,
        ranked: true,
        locates_vertices: false,
        source: Source::Solved,
        truth: TruthValue::Unknown,
        tie: Tie::EXACT,
        outliers_only: false,
        online_only: false,
        explanation: "1 when chi2 <= (1 + eps) chi2_optimum; on a dataset with false loop closures, when \
                      MSE xy vs the clean optimum <= eps_outlier",
    },
    Metric {
        key: "seconds",
        label: "seconds",
        column: Some("seconds"),
        lower_is_better: true,
        ranked: true,
        locates_vertices: false,
        source: Source::Seconds,
        truth: TruthValue::Unknown,
        tie: Tie::EXACT,
        outliers_only: false,
        online_only: false,
        explanation: "wall seconds, reported by the submitter (measured by the server for code submissions \
                      and baselines)",
    },
    Metric {
        key: "normalized_seconds",
        label: "normalised time",
        column: None,
        lower_is_better: true,
        ranked: true,
        locates_vertices: false,
        source: Source::NormalizedSeconds,
        truth: TruthValue::Unknown,
        tie: Tie::EXACT,
        outliers_only: false,
        online_only: false,
        explanation: "seconds / the reference solver's seconds on the same machine and, wherever one was \
                      timed, the same dataset (the baselines: the server's Gauss-Newton; code: the WASI \
                      reference in the same sandbox; a submitter: mapbench solve --reference on each dataset, \
                      else on the suite's first)",
    },
];

/// Keys of a stored evaluation that are no scores of the estimate: the
/// problem's public numbers, the evaluator's version, and what the file's
/// own precision tells (`scoring::score`: the digits it was written with, and
/// the chi2 it would likely have had with all of them; chi2 is public, since
/// anybody can compute it on the public problem). Published everywhere.
pub const NOT_SCORES: &[&str] = &[
    "dim",
    "poses",
    "landmarks",
    "vertices",
    "edges",
    "odometry_edges",
    "loop_closure_edges",
    "landmark_edges",
    "avg_degree",
    "chi2_initial",
    "fixed",
    "equivalences",
    "initial_from_edges",
    "non_positive_definite_information",
    "evaluator_version",
    "significant_digits",
    "chi2_full_precision",
];

/// The metric of a key.
pub fn metric(key: &str) -> Option<&'static Metric> {
    ALL.iter().find(|m| m.key == key)
}

/// The metrics a leaderboard can rank by, in order.
pub fn ranked_metrics() -> impl Iterator<Item = &'static Metric> + Clone {
    ALL.iter().filter(|m| m.ranked)
}

/// The scores of an outlier dataset (false loop closures; DESIGN.md section 3),
/// which only such a dataset's results have: the submission page shows them
/// in a table of their own, where a result has them.
pub const OUTLIER_KEYS: &[&str] = &[
    "chi2_inliers",
    "chi2_inliers_ratio",
    "mse_xy_clean",
    "mse_theta_clean",
    "outlier_precision",
    "outlier_recall",
    "outlier_f1",
    "outlier_ap",
];

/// Whether a suite (`online` or not) whose datasets are `datasets` offers `metric` among its
/// board's choices: the outlier scores only where some dataset has false loop
/// closures (an inlier set, whose ratio every such dataset row records), the
/// step times only on an online suite. Asked for elsewhere (`?metric=`), such a metric ranks nothing: no result
/// there has it.
pub fn offered_on(metric: &Metric, online: bool, datasets: &[crate::model::Dataset]) -> bool {
    (!metric.outliers_only || datasets.iter().any(|d| d.outlier_ratio.is_some())) && (!metric.online_only || online)
}

/// A ranked metric by its key (`?metric=`).
pub fn ranked_metric(key: &str) -> Option<&'static Metric> {
    ranked_metrics().find(|m| m.key == key)
}

/// The leaderboard's default metric.
pub fn default_metric() -> &'static Metric {
    &ALL[0]
}

/// An online suite's default metric: the amortised step time over the reference's.
pub fn default_online_metric() -> &'static Metric {
    ranked_metric("step_mean_normalised").unwrap_or(default_metric())
}

/// Whether a stored key may be shown for a dataset whose truth and optimum
/// are hidden: a listed score that locates no vertex, or no score at all.
/// A key nobody listed is withheld: a new score is hidden until its row says otherwise.
pub fn shown_when_hidden(key: &str) -> bool {
    metric(key).map_or_else(|| NOT_SCORES.contains(&key), |m| !m.locates_vertices)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mapbench_evaluator::{Format, Named, evaluate, read_estimate, read_problem};

    /// A 2D problem with truth and optimum, so that every key is present.
    fn evaluation_keys() -> Vec<String> {
        let problem = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 2 0.1 0\n\
                       EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n\
                       EDGE_SE2 0 2 2 0 0 1 0 0 1 0 1\n";
        let p = read_problem("p.g2o", problem.as_bytes(), Some(Format::G2o)).unwrap();
        let truth =
            read_estimate("t.g2o", "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 2 0 0\n".as_bytes(), None)
                .unwrap();
        let estimate = read_estimate(
            "e.g2o",
            "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1.1 0 0\nVERTEX_SE2 2 2 0.05 0.01\n".as_bytes(),
            None,
        )
        .unwrap();
        let e = evaluate(
            &p,
            Named { name: "e.g2o", estimate: &estimate },
            Some(Named { name: "t.g2o", estimate: &truth }),
            Some(Named { name: "o.g2o", estimate: &truth }),
        )
        .unwrap();
        // And an outlier dataset's (`scoring::score` adds them to the evaluation's).
        let outliers = mapbench_evaluator::outliers::outlier_scores(
            &p,
            Named { name: "e.g2o", estimate: &estimate },
            &[true, true, false],
            Some(Named { name: "t.g2o", estimate: &truth }),
            Some(&[1.0, 1.0, 0.2]),
        )
        .unwrap();
        let mut keys = Vec::new();
        for value in [serde_json::to_value(&e).unwrap(), serde_json::to_value(outliers).unwrap()] {
            match value {
                serde_json::Value::Object(m) => keys.extend(m.keys().cloned()),
                other => panic!("an evaluation is an object, not {other}"),
            }
        }
        // And an online run's (`scoring::Scored::with_steps`).
        for (key, _) in crate::scoring::STEP_KEYS {
            keys.extend([format!("{key}_seconds"), format!("{key}_normalised")]);
        }
        keys
    }

    #[test]
    fn every_key_of_an_evaluation_is_listed_or_excluded() {
        let keys = evaluation_keys();
        assert!(keys.len() > 30, "{keys:?}");
        for key in &keys {
            let listed = metric(key).is_some_and(|m| m.source == Source::Evaluation);
            assert!(
                listed != NOT_SCORES.contains(&key.as_str()),
                "{key}: list it in metrics::ALL (with whether it locates vertices) or in NOT_SCORES, once"
            );
        }
        // And nothing listed as the evaluator's is missing from it.
        for m in ALL.iter().filter(|m| m.source == Source::Evaluation) {
            assert!(keys.iter().any(|k| k == m.key), "{} is not a key of the evaluation", m.key);
        }
    }

    #[test]
    fn positions_are_xyz_in_space() {
        let mse = metric("mse_xy").unwrap();
        assert_eq!(mse.label_in(Some(Dim::Three)), "MSE xyz (m^2)");
        assert_eq!(mse.column_in(Some(Dim::Three)).as_deref(), Some("MSE xyz (m²)"));
        assert_eq!(mse.label_in(Some(Dim::Two)), mse.label);
        assert_eq!(metric("max_error_xy_optimum").unwrap().label_in(Some(Dim::Three)), "max error xyz vs optimum (m)");
        assert_eq!(metric("mse_theta").unwrap().label_in(Some(Dim::Three)), "MSE theta (rad^2)");
    }

    #[test]
    fn the_outlier_keys_are_listed_scores() {
        for key in OUTLIER_KEYS {
            let m = metric(key).unwrap_or_else(|| panic!("{key} has a row"));
            assert!(!m.locates_vertices && m.column.is_none(), "{key}: not a column of every dataset");
        }
    }

    #[test]
    fn keys_are_unique_and_the_default_is_ranked() {
        for (i, m) in ALL.iter().enumerate() {
            assert!(ALL[..i].iter().all(|o| o.key != m.key), "{} twice", m.key);
            assert!(!NOT_SCORES.contains(&m.key), "{} is a score and not one", m.key);
            assert!(
                !(m.ranked && m.locates_vertices),
                "{}: a ranked score would show the order of hidden values",
                m.key
            );
        }
        assert!(default_metric().ranked && !default_metric().outliers_only);
        for m in ALL.iter().filter(|m| m.outliers_only) {
            assert!(m.ranked && OUTLIER_KEYS.contains(&m.key), "{}: an outlier score, ranked where it exists", m.key);
        }
        let precision = metric("outlier_precision").unwrap();
        assert!(!precision.lower_is_better, "the more false edges found, the better");
    }

    #[test]
    fn what_locates_vertices_and_what_nobody_listed_is_withheld_when_hidden() {
        for key in ["max_error_xy", "max_error_xy_id", "alignment_translation", "max_error_theta_optimum"] {
            assert!(!shown_when_hidden(key), "{key}");
        }
        for key in ["chi2", "mse_xy", "rmse_theta_optimum", "poses", "evaluator_version"] {
            assert!(shown_when_hidden(key), "{key}");
        }
        assert!(!shown_when_hidden("worst_edge_id"), "a score nobody listed");
    }
}
