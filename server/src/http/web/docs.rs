//! /docs/metrics: the metrics' definitions and the chi2 anomaly drawn live.

use askama::Template;
use askama_web::WebTemplate;

use crate::http::session::Viewer;
use crate::leaderboard::TIE_TOLERANCE;
use crate::metrics::{self, Metric};
use crate::plots::{Axis, Chart, Series};
use crate::text::fmt_num;

use super::Nav;

#[derive(Debug, Template, WebTemplate)]
#[template(path = "metrics.html")]
pub(super) struct MetricsPage {
    pub(super) nav: Nav,
    pub(super) metrics: Vec<&'static Metric>,
    pub(super) default_metric: &'static str,
    pub(super) tie_tolerance: String,
    /// The chi2 anomaly (the paper's Fig. 3), computed once per process.
    pub(super) anomaly: Option<&'static Anomaly>,
}

/// One map of the chi2 anomaly and its scores against the ground truth.
#[derive(Debug)]
pub(super) struct AnomalyMap {
    /// "truth", "optimum" or "stretched".
    key: &'static str,
    name: &'static str,
    chi2: f64,
    mse_xy: f64,
    mse_theta: f64,
    chi2_text: String,
    mse_xy_text: String,
    mse_theta_text: String,
}

/// The paper's Fig. 3, live: a generated sparse Manhattan world, its ground
/// truth, its chi2 optimum, and the optimum stretched along x until its chi2
/// is 90 % of the truth's: lower chi2 than the truth, yet by far the larger MSE.
#[derive(Debug)]
pub(super) struct Anomaly {
    poses: usize,
    edges: usize,
    avg_degree: String,
    seed: u64,
    /// The stretch, in per cent.
    stretch: String,
    maps: Vec<AnomalyMap>,
    /// SVGs made by `plots` (rendered with `|safe`): the truth, and the stretched map over it.
    plots: Vec<String>,
    chi2_ratio: String,
    mse_ratio: String,
}

/// The page's view of the evaluator's anomaly (`studies::chi2_anomaly`):
/// the numbers formatted, the two maps drawn.
pub(super) fn compute_anomaly() -> Option<Anomaly> {
    use mapbench_evaluator::studies::{AnomalyStudy, MapScores, chi2_anomaly};
    let a = chi2_anomaly(&AnomalyStudy::default())
        .inspect_err(|e| tracing::error!(error = %e, "the chi2 anomaly of /metrics"))
        .ok()?;
    let map = |key, name, s: MapScores| AnomalyMap {
        key,
        name,
        chi2: s.chi2,
        mse_xy: s.mse_xy,
        mse_theta: s.mse_theta,
        chi2_text: fmt_num(s.chi2),
        mse_xy_text: fmt_num(s.mse_xy),
        mse_theta_text: fmt_num(s.mse_theta),
    };
    let truth_xy: Vec<(f64, f64)> = a.truth_xy.iter().map(|&[x, y]| (x, y)).collect();
    let stretched_xy: Vec<(f64, f64)> = a.stretched_xy.iter().map(|&[x, y]| (x, y)).collect();
    let all: Vec<(f64, f64)> = truth_xy.iter().chain(&stretched_xy).copied().collect();
    let ((x0, x1), (y0, y1)) = crate::plots::map::equal_aspect(&all);
    let axes = || (Axis::linear("x (m)").with_range(x0, x1), Axis::linear("y (m)").with_range(y0, y1));
    let (ax, ay) = axes();
    let truth_plot = Chart::new(format!("A: the ground truth (chi2 {}, MSE xy 0)", fmt_num(a.truth.chi2)), ax, ay)
        .with_series(Series::line_points("ground truth", truth_xy.clone()).with_key("truth"))
        .render();
    let (ax, ay) = axes();
    let title = format!("B: lower chi2 ({}), MSE xy {}", fmt_num(a.stretched.chi2), fmt_num(a.stretched.mse_xy));
    let stretched_plot = Chart::new(title, ax, ay)
        .with_series(Series::points("ground truth", truth_xy).with_key("truth").secondary(true))
        .with_series(Series::line_points("map B (lower chi2)", stretched_xy).with_key("stretched"))
        .render();
    Some(Anomaly {
        poses: a.poses,
        edges: a.edges,
        avg_degree: fmt_num(2.0 * a.edges as f64 / a.poses.max(1) as f64),
        seed: a.seed,
        stretch: format!("{:.1}", a.stretch * 100.0),
        chi2_ratio: fmt_num(a.stretched.chi2 / a.truth.chi2),
        mse_ratio: fmt_num(a.stretched.mse_xy / a.optimum.mse_xy),
        maps: vec![
            map("truth", "A: the ground truth", a.truth),
            map("stretched", "B: the optimum, stretched along x", a.stretched),
            map("optimum", "the chi2 optimum (Gauss-Newton)", a.optimum),
        ],
        plots: vec![truth_plot, stretched_plot],
    })
}

pub(super) static ANOMALY: std::sync::OnceLock<Option<Anomaly>> = std::sync::OnceLock::new();

pub(super) async fn metrics_page(viewer: Viewer) -> MetricsPage {
    // Generating and solving the problem is CPU work: off the executor, once per process.
    let anomaly = match ANOMALY.get() {
        Some(a) => a.as_ref(),
        None => tokio::task::spawn_blocking(|| ANOMALY.get_or_init(compute_anomaly).as_ref()).await.ok().flatten(),
    };
    MetricsPage {
        nav: Nav::from(&viewer),
        metrics: metrics::ranked_metrics().collect(),
        default_metric: metrics::default_metric().key,
        tie_tolerance: format!("{TIE_TOLERANCE:e}"),
        anomaly,
    }
}
