//! A dataset's page: its problem, numbers and references.

use askama::Template;
use askama_web::WebTemplate;
use axum::extract::{Path, State};

use crate::db::{self};
use crate::http::api;
use crate::http::session::Viewer;
use crate::http::views::DatasetView;
use crate::model::{self, Accepts};
use crate::text::fmt_num;
use mapbench_evaluator::studies::{overfit_ratio, predicted_overfit_ratio};

use super::{Nav, Shared, WebError, fmt_bytes, fmt_opt};

#[derive(Debug, Template, WebTemplate)]
#[template(path = "dataset.html")]
pub(super) struct DatasetPage {
    nav: Nav,
    d: DatasetView,
    suite_name: String,
    avg_degree: String,
    chi2_initial: String,
    chi2_truth: String,
    chi2_optimum: String,
    /// chi2_optimum / chi2_truth, and 1 - 2/d beside it (the overfitting page).
    overfit_ratio: Option<String>,
    overfit_predicted: Option<String>,
    noise_level: Option<String>,
    bytes: String,
}

pub(super) async fn dataset_page(
    State(state): Shared,
    viewer: Viewer,
    Path(slug): Path<String>,
) -> Result<DatasetPage, WebError> {
    let (d, s) = api::find_dataset(&state, viewer.id(), &slug).await?;
    Ok(DatasetPage::new(Nav::from(&viewer), &d, &s))
}

impl DatasetPage {
    pub(super) fn new(nav: Nav, d: &model::Dataset, s: &db::Suite) -> Self {
        let d = DatasetView::new(d, s);
        DatasetPage {
            nav,
            suite_name: s.name.clone(),
            avg_degree: fmt_num(d.avg_degree),
            chi2_initial: fmt_num(d.chi2_initial),
            chi2_truth: fmt_opt(d.chi2_truth),
            chi2_optimum: fmt_opt(d.chi2_optimum),
            overfit_ratio: overfit_ratio(d.chi2_optimum, d.chi2_truth).map(fmt_num),
            overfit_predicted: predicted_overfit_ratio(d.avg_degree).map(fmt_num),
            noise_level: d.noise_level.map(fmt_num),
            bytes: fmt_bytes(d.problem_bytes),
            d,
        }
    }
}

/// What a suite takes (`db::Suite::accepts`), in words.
pub(super) fn accepts_in_words(accepts: Accepts, problems_hidden: bool) -> &'static str {
    match (accepts, problems_hidden) {
        (Accepts::Code, true) => "code only (its problems are hidden)",
        (Accepts::Code, false) => "code only",
        (Accepts::Both, _) => "posteriors or code",
        (Accepts::Files, _) => "posteriors",
    }
}
