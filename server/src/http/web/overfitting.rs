//! The overfitting page: the ratio of each dataset beside its prediction.

use askama::Template;
use askama_web::WebTemplate;
use axum::extract::State;

use crate::db::{self};
use crate::http::session::Viewer;
use crate::model::{self};
use crate::plots::{Axis, Chart, Series};
use crate::text::fmt_num;
use mapbench_evaluator::studies::{overfit_ratio, predicted_overfit_ratio};

use super::{Nav, Shared, WebError, fmt_opt};

#[derive(Debug)]
pub(super) struct OverfitRow {
    suite: String,
    suite_slug: String,
    slug: String,
    degree: String,
    chi2_truth: String,
    chi2_optimum: String,
    ratio: String,
    predicted: String,
}

#[derive(Debug, Template, WebTemplate)]
#[template(path = "overfitting.html")]
pub(super) struct OverfittingPage {
    nav: Nav,
    /// An SVG made by `plots` (rendered with `|safe`).
    plot: String,
    rows: Vec<OverfitRow>,
    /// Datasets left out: no ground truth, or no optimum yet.
    left_out: usize,
}

/// The paper's Fig. 5: chi2_optimum / chi2_truth against the average node
/// degree, a point per dataset (a series per suite), and the curve 1 - 2/d.
pub(super) fn overfitting_plot(points: &[(&model::Dataset, f64)], suites: &[db::Suite]) -> String {
    let mut chart = Chart::new(
        "Overfitting: chi2 of the optimum / chi2 of the ground truth",
        Axis::linear("average node degree d = 2 × edges / vertices"),
        Axis::linear("chi2 optimum / chi2 truth"),
    );
    for s in suites {
        let mine: Vec<&(&model::Dataset, f64)> = points.iter().filter(|(d, _)| d.suite_id == s.id).collect();
        if mine.is_empty() {
            continue;
        }
        chart = chart.with_series(
            Series::points(s.name.clone(), mine.iter().map(|(d, r)| (d.avg_degree, *r)).collect())
                .with_labels(mine.iter().map(|(d, _)| d.slug.clone()).collect())
                .with_key(s.slug.clone()),
        );
    }
    let max_degree = points.iter().map(|(d, _)| d.avg_degree).fold(f64::NAN, f64::max);
    if max_degree > 2.0 {
        const SAMPLES: usize = 120;
        let curve = (0..=SAMPLES)
            .filter_map(|i| {
                let d = 2.0 + (max_degree - 2.0) * i as f64 / SAMPLES as f64;
                predicted_overfit_ratio(d).map(|r| (d, r))
            })
            .collect();
        chart = chart.with_series(Series::line("1 − 2/d (prediction)", curve).with_key("prediction"));
    }
    chart.with_ref_line(1.0, "ground truth (ratio 1)").render()
}

pub(super) async fn overfitting_page(State(state): Shared, viewer: Viewer) -> Result<OverfittingPage, WebError> {
    let suites = db::suites(&state.pool).await?;
    let mut datasets = db::all_datasets(&state.pool).await?;
    // The page is the same for everybody: challenge instances are their participants' own.
    datasets.retain(|d| d.visible_to(None));
    Ok(OverfittingPage::new(Nav::from(&viewer), &suites, &datasets))
}

impl OverfittingPage {
    pub(super) fn new(nav: Nav, suites: &[db::Suite], datasets: &[model::Dataset]) -> Self {
        let points: Vec<(&model::Dataset, f64)> = datasets
            .iter()
            .filter_map(|d| overfit_ratio(d.chi2_optimum, d.chi2_truth).map(|r| (d, r)))
            .filter(|(d, _)| d.avg_degree.is_finite())
            .collect();
        let suite_of = |id: i64| suites.iter().find(|s| s.id == id);
        let rows = points
            .iter()
            .map(|(d, r)| OverfitRow {
                suite: suite_of(d.suite_id).map(|s| s.name.clone()).unwrap_or_default(),
                suite_slug: suite_of(d.suite_id).map(|s| s.slug.clone()).unwrap_or_default(),
                slug: d.slug.clone(),
                degree: fmt_num(d.avg_degree),
                chi2_truth: fmt_opt(d.chi2_truth),
                chi2_optimum: fmt_opt(d.chi2_optimum),
                ratio: fmt_num(*r),
                predicted: fmt_opt(predicted_overfit_ratio(d.avg_degree)),
            })
            .collect();
        OverfittingPage { nav, plot: overfitting_plot(&points, suites), rows, left_out: datasets.len() - points.len() }
    }
}
