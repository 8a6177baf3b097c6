//! /api/v1/tokens: the caller's API tokens.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::Value;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::{Routes, Shared, account_of, optional_object};
use crate::db;
use crate::http::session::{ApiAccount, Viewer};
use crate::http::{HttpError, views};

pub(super) fn routes() -> Routes {
    OpenApiRouter::default().routes(routes!(list_tokens, create_token)).routes(routes!(revoke_token))
}

/// The caller's tokens (never the tokens themselves: only their ids, labels and times).
#[utoipa::path(get, path = "/api/v1/tokens", tag = "tokens", security(("token" = [])),
    responses((status = 200, body = views::Tokens), (status = 401, body = views::ErrorBody)))]
pub(super) async fn list_tokens(State(state): Shared, viewer: Viewer) -> Result<Json<views::Tokens>, HttpError> {
    let account = account_of(&viewer)?;
    let tokens = db::tokens_of_account(&state.pool, account.id).await?;
    Ok(Json(views::Tokens { account: account.name.clone(), tokens }))
}

#[derive(Debug, Default, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct NewToken {
    /// What the token is for (shown on /account).
    #[serde(default)]
    label: String,
}

/// Another token for the caller's account; the answer is the only time it is shown.
#[utoipa::path(post, path = "/api/v1/tokens", tag = "tokens", security(("token" = [])),
    request_body(content = Option<NewToken>, content_type = "application/json"),
    responses((status = 201, body = views::NewTokenView), (status = 401, body = views::ErrorBody)))]
pub(super) async fn create_token(
    State(state): Shared,
    ApiAccount(account): ApiAccount,
    body: Option<Json<Value>>,
) -> Result<Response, HttpError> {
    let label = optional_object::<NewToken>(body)?.label;
    let token = crate::app::tokens::create_for(&state.pool, &account, &label).await?;
    Ok((StatusCode::CREATED, [(header::CACHE_CONTROL, "no-store")], Json(views::NewTokenView { token }))
        .into_response())
}

/// Revokes one of the caller's tokens.
#[utoipa::path(delete, path = "/api/v1/tokens/{id}", tag = "tokens", security(("token" = [])),
    params(("id" = i64, Path, description = "the token's id (from GET /api/v1/tokens)")),
    responses((status = 200, body = views::Revoked), (status = 401, body = views::ErrorBody), (status = 404, body = views::ErrorBody)))]
pub(super) async fn revoke_token(
    State(state): Shared,
    viewer: Viewer,
    Path(id): Path<String>,
) -> Result<Json<views::Revoked>, HttpError> {
    let account = account_of(&viewer)?;
    let missing = || HttpError::not_found(format!("you have no live token {}", crate::http::clip(&id)));
    let id: i64 = id.parse().map_err(|_| missing())?;
    if !crate::app::tokens::revoke(&state.pool, account.id, id).await? {
        return Err(missing());
    }
    Ok(Json(views::Revoked { id, revoked: true }))
}
