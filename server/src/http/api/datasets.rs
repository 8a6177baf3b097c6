//! /api/v1/datasets: a dataset's numbers, its problem, a training dataset's truth.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::{Routes, Shared};
use crate::db::{self, Suite};
use crate::http::session::Viewer;
use crate::http::views::{self, DatasetView};
use crate::http::{AppState, HttpError};
use crate::model::{AccountId, Dataset};
use crate::truth::{self, Hidden};
use mapbench_evaluator::formats::convention::{Convention, in_convention};
use mapbench_evaluator::formats::write_problem;

pub(super) fn routes() -> Routes {
    OpenApiRouter::default()
        .routes(routes!(dataset))
        .routes(routes!(problem))
        .routes(routes!(truth_file))
        .routes(routes!(inliers_file))
}

/// A dataset that `viewer` may see: a challenge instance shows to its participant only.
pub async fn find_dataset(
    state: &AppState,
    viewer: Option<AccountId>,
    slug: &str,
) -> Result<(Dataset, Suite), HttpError> {
    let mut conn = state.pool.acquire().await?;
    let d = db::dataset_by_slug(&mut conn, slug)
        .await?
        .filter(|d| d.visible_to(viewer))
        .ok_or_else(|| HttpError::not_found(format!("there is no dataset '{slug}'")))?;
    let s = db::suite_by_id(&mut conn, d.suite_id).await?;
    Ok((d, s))
}

/// A dataset's public numbers.
#[utoipa::path(get, path = "/api/v1/datasets/{slug}", tag = "problems", params(("slug" = String, Path)),
    responses((status = 200, body = DatasetView), (status = 404, body = views::ErrorBody)))]
pub(super) async fn dataset(
    State(state): Shared,
    viewer: Viewer,
    Path(slug): Path<String>,
) -> Result<Json<DatasetView>, HttpError> {
    let (d, s) = find_dataset(&state, viewer.id(), &slug).await?;
    Ok(Json(DatasetView::new(&d, &s)))
}

fn text_download(name: &str, bytes: Vec<u8>) -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/plain; charset=utf-8".to_owned()),
            (header::CONTENT_DISPOSITION, format!("attachment; filename=\"{name}\"")),
        ],
        bytes,
    )
        .into_response()
}

/// Whose residuals a served problem's information matrices are for.
#[derive(Debug, Clone, Copy, Default, serde::Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub(super) enum ConventionName {
    /// g2o's, the scored cost: the problem as it is stored.
    #[default]
    G2o,
    /// GTSAM's readG2o: the 3D rotation information a quarter (cross terms a
    /// half), so that GTSAM minimises the scored cost; 2D as it is.
    Gtsam,
}

impl From<ConventionName> for Convention {
    fn from(c: ConventionName) -> Self {
        match c {
            ConventionName::G2o => Convention::G2o,
            ConventionName::Gtsam => Convention::Gtsam,
        }
    }
}

#[derive(Debug, Default, serde::Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub(super) struct ConventionQuery {
    /// `g2o` (the default) or `gtsam` (/docs/metrics#conventions says why).
    #[param(inline)]
    convention: Option<ConventionName>,
}

impl ConventionQuery {
    /// The convention asked for: a 400 names the known ones.
    pub(super) fn read(
        q: Result<axum::extract::Query<ConventionQuery>, axum::extract::rejection::QueryRejection>,
    ) -> Result<Convention, HttpError> {
        let axum::extract::Query(q) =
            q.map_err(|_| HttpError::new(axum::http::StatusCode::BAD_REQUEST, "convention: expected g2o or gtsam"))?;
        Ok(q.convention.unwrap_or_default().into())
    }
}

/// A dataset's problem as the server stores it (canonical g2o), or in another
/// library's convention (parsed, its information rescaled, written again: CPU
/// work, off the executor).
pub(super) async fn problem_bytes(state: &AppState, d: &Dataset, convention: Convention) -> Result<Vec<u8>, HttpError> {
    let bytes = tokio::fs::read(state.paths.problem(&d.problem_file))
        .await
        .map_err(|e| HttpError::internal(format!("reading problem {}: {e}", d.slug)))?;
    if convention == Convention::G2o {
        return Ok(bytes);
    }
    let name = format!("{}.g2o", d.slug);
    tokio::task::spawn_blocking(move || {
        let problem = mapbench_evaluator::read_problem(&name, &bytes, Some(mapbench_evaluator::Format::G2o))
            .map_err(|e| HttpError::internal(format!("the stored problem {name} does not read: {e}")))?;
        Ok(write_problem(&in_convention(&problem, convention)).into_bytes())
    })
    .await
    .map_err(|e| HttpError::internal(format!("converting a problem ended abnormally: {e}")))?
}

/// The problem to solve, as canonical g2o (what the posterior is scored on),
/// or with `?convention=gtsam` its information rescaled for GTSAM's readG2o.
#[utoipa::path(get, path = "/api/v1/datasets/{slug}/problem", tag = "problems", params(("slug" = String, Path), ConventionQuery),
    responses((status = 200, content_type = "text/plain", body = String, description = "g2o"),
        (status = 400, body = views::ErrorBody), (status = 404, body = views::ErrorBody)))]
pub(super) async fn problem(
    State(state): Shared,
    viewer: Viewer,
    Path(slug): Path<String>,
    query: Result<axum::extract::Query<ConventionQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, HttpError> {
    let convention = ConventionQuery::read(query)?;
    let (d, suite) = find_dataset(&state, viewer.id(), &slug).await?;
    if suite.problems_hidden {
        return Err(HttpError::not_found(format!(
            "dataset '{slug}' is in suite '{}', whose problems are hidden: submit a WASI module (\"kind\": \"code\"), \
             which reads them on the server, in its sandbox",
            suite.slug
        )));
    }
    let bytes = problem_bytes(&state, &d, convention).await?;
    Ok(text_download(&format!("{}.g2o", d.slug), bytes))
}

/// The ground truth of a training dataset, as g2o (other datasets keep theirs hidden: 404).
#[utoipa::path(get, path = "/api/v1/datasets/{slug}/truth", tag = "problems", params(("slug" = String, Path)),
    responses((status = 200, content_type = "text/plain", body = String, description = "g2o"), (status = 404, body = views::ErrorBody)))]
pub(super) async fn truth_file(
    State(state): Shared,
    viewer: Viewer,
    Path(slug): Path<String>,
) -> Result<Response, HttpError> {
    let (d, suite) = find_dataset(&state, viewer.id(), &slug).await?;
    if !d.publishes_truth(suite.problems_hidden) {
        return Err(HttpError::not_found(format!(
            "dataset '{slug}' does not publish its ground truth (only training datasets do)"
        )));
    }
    let bytes = tokio::fs::read(truth::path(&state.paths, &d.slug, Hidden::Truth))
        .await
        .map_err(|e| HttpError::internal(format!("reading a training truth: {}", e.kind())))?;
    Ok(text_download(&format!("{}.truth.g2o", d.slug), bytes))
}

/// The inlier set of a training outlier dataset (`inliers.txt`: one line per
/// edge of its problem, 1 true, 0 false); any other dataset keeps its own
/// hidden, or has none: 404.
#[utoipa::path(get, path = "/api/v1/datasets/{slug}/inliers", tag = "problems", params(("slug" = String, Path)),
    responses((status = 200, content_type = "text/plain", body = String, description = "inliers.txt"), (status = 404, body = views::ErrorBody)))]
pub(super) async fn inliers_file(
    State(state): Shared,
    viewer: Viewer,
    Path(slug): Path<String>,
) -> Result<Response, HttpError> {
    let (d, suite) = find_dataset(&state, viewer.id(), &slug).await?;
    let none = || {
        HttpError::not_found(format!(
            "dataset '{slug}' publishes no inlier set (only training datasets with false loop closures do)"
        ))
    };
    if !d.publishes_inliers(suite.problems_hidden) {
        return Err(none());
    }
    match tokio::fs::read(truth::inliers_path(&state.paths, &d.slug)).await {
        Ok(bytes) => Ok(text_download(&format!("{}.inliers.txt", d.slug), bytes)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(none()),
        Err(e) => Err(HttpError::internal(format!("reading a training inlier set: {}", e.kind()))),
    }
}
