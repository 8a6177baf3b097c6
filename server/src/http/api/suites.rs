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
    OpenApiRouter::default()
        .routes(routes!(suites))
        .routes(routes!(suite))
        .routes(routes!(problems))
        .routes(routes!(instances))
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

/// Every problem of a suite that the caller sees, in one zip: `<dataset>.g2o`
/// for each (canonical g2o, as `/api/v1/datasets/{slug}/problem` serves it)
/// and `manifest.json` with each one's slug, SHA-256, size and the name its
/// posterior must have in the results archive.
#[utoipa::path(get, path = "/api/v1/suites/{slug}/problems", tag = "problems",
    params(("slug" = String, Path), super::datasets::ConventionQuery),
    responses((status = 200, content_type = "application/zip", body = Vec<u8>, description = "a zip: manifest.json and <dataset>.g2o"),
        (status = 400, body = views::ErrorBody),
        (status = 404, body = views::ErrorBody, description = "no such suite, or its problems are hidden")))]
pub(super) async fn problems(
    State(state): Shared,
    viewer: Viewer,
    Path(slug): Path<String>,
    query: Result<axum::extract::Query<super::datasets::ConventionQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<axum::response::Response, HttpError> {
    use axum::http::header;
    use axum::response::IntoResponse;
    let convention = super::datasets::ConventionQuery::read(query)?;
    let s = find_suite(&state, &slug).await?;
    if s.problems_hidden {
        return Err(HttpError::not_found(format!(
            "suite '{slug}' hides its problems: submit a WASI module (\"kind\": \"code\"), which reads them on the \
             server, in its sandbox"
        )));
    }
    let mut conn = state.pool.acquire().await?;
    let datasets = db::datasets_seen_by(&mut conn, s.id, viewer.id()).await?;
    drop(conn);
    let mut files = Vec::with_capacity(datasets.len());
    for d in &datasets {
        files.push((d.clone(), super::datasets::problem_bytes(&state, d, convention).await?));
    }
    // Hashing and compressing are CPU work: off the executor.
    let suite_slug = s.slug.clone();
    let zip = tokio::task::spawn_blocking(move || problems_zip(&suite_slug, convention.name(), &files))
        .await
        .map_err(|e| HttpError::internal(format!("packing the problems ended abnormally: {e}")))?
        .map_err(|e| HttpError::internal(format!("packing the problems: {e}")))?;
    Ok((
        [
            (header::CONTENT_TYPE, "application/zip".to_owned()),
            (header::CONTENT_DISPOSITION, format!("attachment; filename=\"{}-problems.zip\"", s.slug)),
        ],
        zip,
    )
        .into_response())
}

/// The zip of [`problems`].
fn problems_zip(suite: &str, convention: &str, files: &[(Dataset, Vec<u8>)]) -> Result<Vec<u8>, zip::result::ZipError> {
    use sha2::{Digest, Sha256};
    use std::io::Write;
    let manifest = serde_json::json!({
        "suite": suite,
        "convention": convention,
        "results": "one <dataset>.g2o posterior per dataset (the names below), in a zip or a tar.gz, \
                    or the one .g2o file of a one-dataset suite",
        "datasets": files.iter().map(|(d, bytes)| serde_json::json!({
            "slug": d.slug,
            "problem": format!("{}.g2o", d.slug),
            "sha256": hex::encode(Sha256::digest(bytes)),
            "bytes": bytes.len(),
            "posterior": format!("{}.g2o", d.slug),
            "training": d.training,
        })).collect::<Vec<_>>(),
    });
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    zip.start_file("manifest.json", options)?;
    zip.write_all(serde_json::to_string_pretty(&manifest).unwrap_or_default().as_bytes())?;
    for (d, bytes) in files {
        zip.start_file(format!("{}.g2o", d.slug), options)?;
        zip.write_all(bytes)?;
    }
    Ok(zip.finish()?.into_inner())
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
