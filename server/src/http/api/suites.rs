//! /api/v1/suites: the suites, one suite, a challenge participant's instances.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::{Routes, Shared, account_of};
use crate::app::challenges;
use crate::db::{self, Suite};
use crate::http::session::Viewer;
use crate::http::views::{self, SuiteView};
use crate::http::{AppState, HttpError};
use crate::model::{AccountId, Dataset, SuiteKind};

pub(super) fn routes() -> Routes {
    OpenApiRouter::default().routes(routes!(suites)).routes(routes!(suite)).routes(routes!(instances))
}

/// Every suite, with the datasets `viewer` sees.
pub async fn suite_views(state: &AppState, viewer: Option<AccountId>) -> Result<Vec<SuiteView>, HttpError> {
    let suites = db::suites(&state.pool).await?;
    let datasets = db::all_datasets(&state.pool).await?;
    let mut conn = state.pool.acquire().await?;
    let mut views = Vec::new();
    for s in &suites {
        let seen: Vec<Dataset> =
            datasets.iter().filter(|d| d.suite_id == s.id && d.visible_to(viewer)).cloned().collect();
        let challenge = match s.kind {
            SuiteKind::Challenge => challenges::of(&mut conn, s.id).await.map_err(HttpError::internal)?,
            SuiteKind::Standard | SuiteKind::Robustness => None,
        };
        views.push(SuiteView::new(s, &seen, challenge));
    }
    Ok(views)
}

/// Every suite, with its datasets.
#[utoipa::path(get, path = "/api/v1/suites", tag = "problems", responses((status = 200, body = views::Suites)))]
pub(super) async fn suites(State(state): Shared, viewer: Viewer) -> Result<Json<views::Suites>, HttpError> {
    Ok(Json(views::Suites { suites: suite_views(&state, viewer.id()).await? }))
}

pub async fn find_suite(state: &AppState, slug: &str) -> Result<Suite, HttpError> {
    let mut conn = state.pool.acquire().await?;
    db::suite_by_slug(&mut conn, slug).await?.ok_or_else(|| HttpError::not_found(format!("there is no suite '{slug}'")))
}

/// One suite, with its datasets.
#[utoipa::path(get, path = "/api/v1/suites/{slug}", tag = "problems", params(("slug" = String, Path)),
    responses((status = 200, body = SuiteView), (status = 404, body = views::ErrorBody)))]
pub(super) async fn suite(
    State(state): Shared,
    viewer: Viewer,
    Path(slug): Path<String>,
) -> Result<Json<SuiteView>, HttpError> {
    let s = find_suite(&state, &slug).await?;
    let mut conn = state.pool.acquire().await?;
    let datasets = db::datasets_seen_by(&mut conn, s.id, viewer.id()).await?;
    let challenge = challenges::of(&mut conn, s.id).await.map_err(HttpError::internal)?;
    Ok(Json(SuiteView::new(&s, &datasets, challenge)))
}

/// A participant's instances of a challenge suite. The first call with an
/// API token asks for them (a signed-in browser only looks; its page asks):
/// a worker draws them, and the answer is 202 with "status": "drawing" until
/// it has, then 200 with the instances. The deadline counts from the drawing.
/// Upload one `<dataset>.g2o` for each, once.
#[utoipa::path(get, path = "/api/v1/suites/{slug}/instances", tag = "problems", security(("token" = [])),
    params(("slug" = String, Path)),
    responses((status = 200, body = views::InstancesView), (status = 202, body = views::InstancesView),
        (status = 401, body = views::ErrorBody),
        (status = 404, body = views::ErrorBody)))]
pub(super) async fn instances(
    State(state): Shared,
    viewer: Viewer,
    Path(slug): Path<String>,
) -> Result<(StatusCode, Json<views::InstancesView>), HttpError> {
    let account = account_of(&viewer)?;
    let s = find_suite(&state, &slug).await?;
    if s.kind != SuiteKind::Challenge {
        return Err(HttpError::not_found(format!(
            "suite '{slug}' is not a challenge: its datasets are listed at /api/v1/suites/{slug}"
        )));
    }
    // A browser's session only looks: its page asks with a form (a
    // prefetched or followed link must not start anybody's clock).
    let set = if viewer.csrf.is_some() {
        let mut conn = state.pool.acquire().await?;
        challenges::set_of(&mut conn, s.id, account.id).await?.ok_or_else(|| {
            HttpError::not_found(format!(
                "you have no instances of '{slug}' yet: ask for them on /suites/{slug}/instances, or call this \
                 route with an API token"
            ))
        })?
    } else {
        let set = challenges::request(&state.pool, &s, account.id, false).await.map_err(HttpError::internal)?;
        // A worker draws the set.
        state.wake.notify_one();
        set
    };
    let status = if set.drawn() { StatusCode::OK } else { StatusCode::ACCEPTED };
    Ok((status, Json(views::InstancesView::new(&s, &set, db::now_ms()))))
}
