//! /api/v1/admin: moderation (hide, delete, re-run), for admins' tokens.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::Value;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::submissions::submission_id;
use super::{Routes, Shared, account_of, optional_object};
use crate::db;
use crate::http::session::{ApiAdmin, Viewer};
use crate::http::{HttpError, views};
use crate::model::Status;

pub(super) fn routes() -> Routes {
    OpenApiRouter::default()
        .routes(routes!(admin_delete))
        .routes(routes!(admin_hide))
        .routes(routes!(admin_unhide))
        .routes(routes!(admin_rerun))
        .routes(routes!(admin_rerun_suite))
}

/// The caller, if an admin; anybody else gets a 403.
pub fn admin_of(viewer: &Viewer) -> Result<&db::Account, HttpError> {
    let account = account_of(viewer)?;
    if account.admin { Ok(account) } else { Err(HttpError::new(StatusCode::FORBIDDEN, "admins only")) }
}

impl From<crate::app::moderation::ModerationError> for HttpError {
    fn from(e: crate::app::moderation::ModerationError) -> Self {
        use crate::app::moderation::ModerationError as M;
        match e {
            M::NotFound(m) => HttpError::not_found(m),
            M::Conflict(m) => HttpError::new(StatusCode::CONFLICT, m),
            M::Database(m) => HttpError::internal(m),
        }
    }
}

#[derive(Debug, Default, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct HideBody {
    /// Shown to the owner.
    #[serde(default)]
    reason: String,
}

/// Hides a submission from everybody but its owner (who sees the reason) and admins.
#[utoipa::path(post, path = "/api/v1/admin/submissions/{id}/hide", tag = "admin", security(("token" = [])), params(("id" = i64, Path)),
    request_body(content = Option<HideBody>, content_type = "application/json"),
    responses((status = 200, body = views::Hidden), (status = 403, body = views::ErrorBody), (status = 404, body = views::ErrorBody)))]
pub(super) async fn admin_hide(
    State(state): Shared,
    ApiAdmin(admin): ApiAdmin,
    Path(id): Path<String>,
    body: Option<Json<Value>>,
) -> Result<Json<views::Hidden>, HttpError> {
    let id = submission_id(&id)?;
    let reason = optional_object::<HideBody>(body)?.reason;
    crate::app::moderation::set_hidden(&state.pool, id, Some(&reason)).await?;
    tracing::info!(submission = id, admin = %admin.name, "submission hidden");
    Ok(Json(views::Hidden { id, hidden: true }))
}

/// Shows a hidden submission again.
#[utoipa::path(post, path = "/api/v1/admin/submissions/{id}/unhide", tag = "admin", security(("token" = [])), params(("id" = i64, Path)),
    responses((status = 200, body = views::Hidden), (status = 403, body = views::ErrorBody), (status = 404, body = views::ErrorBody)))]
pub(super) async fn admin_unhide(
    State(state): Shared,
    viewer: Viewer,
    Path(id): Path<String>,
) -> Result<Json<views::Hidden>, HttpError> {
    let admin = admin_of(&viewer)?;
    let id = submission_id(&id)?;
    crate::app::moderation::set_hidden(&state.pool, id, None).await?;
    tracing::info!(submission = id, admin = %admin.name, "submission shown again");
    Ok(Json(views::Hidden { id, hidden: false }))
}

/// Deletes a submission, its scores and its files.
#[utoipa::path(delete, path = "/api/v1/admin/submissions/{id}", tag = "admin", security(("token" = [])), params(("id" = i64, Path)),
    responses((status = 200, body = views::Deleted), (status = 403, body = views::ErrorBody), (status = 404, body = views::ErrorBody)))]
pub(super) async fn admin_delete(
    State(state): Shared,
    viewer: Viewer,
    Path(id): Path<String>,
) -> Result<Json<views::Deleted>, HttpError> {
    let admin = admin_of(&viewer)?;
    let id = submission_id(&id)?;
    crate::app::moderation::delete(&state.pool, id).await?;
    tracing::info!(submission = id, admin = %admin.name, "submission deleted");
    Ok(Json(views::Deleted { id, deleted: true }))
}

/// Scores a submission again.
#[utoipa::path(post, path = "/api/v1/admin/submissions/{id}/rerun", tag = "admin", security(("token" = [])), params(("id" = i64, Path)),
    responses((status = 202, body = views::Requeued), (status = 403, body = views::ErrorBody), (status = 404, body = views::ErrorBody)))]
pub(super) async fn admin_rerun(
    State(state): Shared,
    viewer: Viewer,
    Path(id): Path<String>,
) -> Result<Response, HttpError> {
    let admin = admin_of(&viewer)?;
    let id = submission_id(&id)?;
    crate::app::moderation::rerun(&state.pool, id).await?;
    state.wake.notify_one();
    tracing::info!(submission = id, admin = %admin.name, "submission queued to be scored again");
    Ok((StatusCode::ACCEPTED, Json(views::Requeued { id, status: Status::Queued })).into_response())
}

/// Recomputes a suite's optima and baselines and scores every submission again (after an evaluator upgrade).
#[utoipa::path(post, path = "/api/v1/admin/suites/{slug}/rerun", tag = "admin", security(("token" = [])), params(("slug" = String, Path)),
    responses((status = 202, body = views::SuiteRequeued), (status = 403, body = views::ErrorBody), (status = 404, body = views::ErrorBody)))]
pub(super) async fn admin_rerun_suite(
    State(state): Shared,
    viewer: Viewer,
    Path(slug): Path<String>,
) -> Result<Response, HttpError> {
    let admin = admin_of(&viewer)?;
    let queued = crate::app::moderation::rerun_suite(&state.pool, &slug).await?;
    state.wake.notify_one();
    tracing::info!(suite = %slug, admin = %admin.name, ?queued, "suite queued to be scored again");
    Ok((
        StatusCode::ACCEPTED,
        Json(views::SuiteRequeued { suite: slug, evaluator_version: mapbench_evaluator::VERSION.into(), queued }),
    )
        .into_response())
}
