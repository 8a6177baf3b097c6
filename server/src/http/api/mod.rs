//! The REST API under /api/v1 (JSON; CSV for leaderboards on request): a
//! file per resource, each registering its routes once with their OpenAPI
//! paths (utoipa-axum), so a route and its documentation cannot part.

use std::sync::Arc;

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use serde_json::Value;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;

use super::session::Viewer;
use super::{AppState, HttpError};
use crate::db;

mod admin;
mod datasets;
mod document;
mod leaderboard;
mod methods;
mod operations;
mod submissions;
mod suites;
mod tokens;

pub use admin::admin_of;
pub use datasets::find_dataset;
pub use leaderboard::board_json;
pub use methods::method_json;
pub use submissions::{not_deleted, own_json, submission_id, submission_json, visible_submission};
pub use suites::{find_suite, suite_views};

type Shared = State<Arc<AppState>>;

/// A resource's routes, with their part of the OpenAPI document.
type Routes = OpenApiRouter<Arc<AppState>>;

/// Every route of the API, and the OpenAPI document of them (`document::served`).
pub fn router() -> Routes {
    OpenApiRouter::with_openapi(document::ApiDoc::openapi())
        .merge(operations::routes())
        .merge(suites::routes())
        .merge(datasets::routes())
        .merge(leaderboard::routes())
        .merge(submissions::routes())
        .merge(methods::routes())
        .merge(tokens::routes())
        .merge(admin::routes())
}

/// An optional JSON object body: none or `null` is the default; an object
/// must read as `T`; anything else (an array, a number) is a 422.
fn optional_object<T: serde::de::DeserializeOwned + Default>(body: Option<Json<Value>>) -> Result<T, HttpError> {
    match body.map(|b| b.0) {
        None | Some(Value::Null) => Ok(T::default()),
        Some(v @ Value::Object(_)) => serde_json::from_value(v)
            .map_err(|e| HttpError::new(StatusCode::UNPROCESSABLE_ENTITY, format!("the JSON body does not read: {e}"))),
        Some(_) => Err(HttpError::new(StatusCode::UNPROCESSABLE_ENTITY, "the JSON body must be an object, or null")),
    }
}

/// The caller's account, or a 401.
fn account_of(viewer: &Viewer) -> Result<&db::Account, HttpError> {
    viewer.account.as_ref().ok_or_else(super::session::token_required)
}

/// A JSON text stored as the submitter gave it.
fn stored_json(text: Option<&str>) -> Value {
    text.and_then(|t| serde_json::from_str(t).ok()).unwrap_or(Value::Null)
}
