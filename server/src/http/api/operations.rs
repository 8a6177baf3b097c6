//! The operations' routes: liveness, readiness, metrics and this document.

use axum::Json;
use axum::extract::State;
use serde_json::Value;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::{Routes, Shared};
use crate::db;
use crate::http::{HttpError, observe, views};

pub(super) fn routes() -> Routes {
    OpenApiRouter::default()
        .routes(routes!(healthz))
        // The alias of load balancers' habit, left out of the document.
        .route("/healthz", axum::routing::get(healthz))
        .routes(routes!(openapi))
        .routes(routes!(observe::readyz))
        .routes(routes!(observe::metrics))
}

/// This document.
#[utoipa::path(get, path = "/api/v1/openapi.json", tag = "operations",
    responses((status = 200, content_type = "application/json", body = Object, description = "OpenAPI 3.1")))]
pub(super) async fn openapi() -> Json<Value> {
    Json(super::document::served().clone())
}

/// The process answers (liveness), with the job counts.
#[utoipa::path(get, path = "/api/v1/healthz", tag = "operations", responses((status = 200, body = views::Health)))]
pub(super) async fn healthz(State(state): Shared) -> Result<Json<views::Health>, HttpError> {
    let jobs = db::queue::counts(&state.pool).await?;
    Ok(Json(views::Health { status: "ok".into(), jobs, evaluator_version: mapbench_evaluator::VERSION.into() }))
}
