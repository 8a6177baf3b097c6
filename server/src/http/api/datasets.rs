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

pub(super) fn routes() -> Routes {
    OpenApiRouter::default().routes(routes!(dataset)).routes(routes!(problem)).routes(routes!(truth_file))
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

fn g2o_download(name: &str, bytes: Vec<u8>) -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/plain; charset=utf-8".to_owned()),
            (header::CONTENT_DISPOSITION, format!("attachment; filename=\"{name}\"")),
        ],
        bytes,
    )
        .into_response()
}

/// The problem to solve, as canonical g2o (what the posterior is scored on).
#[utoipa::path(get, path = "/api/v1/datasets/{slug}/problem", tag = "problems", params(("slug" = String, Path)),
    responses((status = 200, content_type = "text/plain", body = String, description = "g2o"), (status = 404, body = views::ErrorBody)))]
pub(super) async fn problem(
    State(state): Shared,
    viewer: Viewer,
    Path(slug): Path<String>,
) -> Result<Response, HttpError> {
    let (d, suite) = find_dataset(&state, viewer.id(), &slug).await?;
    if suite.problems_hidden {
        return Err(HttpError::not_found(format!(
            "dataset '{slug}' is in suite '{}', whose problems are hidden: submit a WASI module (\"kind\": \"code\"), \
             which reads them on the server, in its sandbox",
            suite.slug
        )));
    }
    let bytes = tokio::fs::read(state.paths.problem(&d.problem_file))
        .await
        .map_err(|e| HttpError::internal(format!("reading problem {}: {e}", d.slug)))?;
    Ok(g2o_download(&format!("{}.g2o", d.slug), bytes))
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
    Ok(g2o_download(&format!("{}.truth.g2o", d.slug), bytes))
}
