//! /api/v1/methods: a method, its citation and the submissions the caller may see.

use axum::Json;
use axum::extract::{Path, State};
use serde_json::Value;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::{Routes, Shared, stored_json};
use crate::db;
use crate::http::session::Viewer;
use crate::http::{self, AppState, HttpError, views};
use crate::model;

pub(super) fn routes() -> Routes {
    OpenApiRouter::default().routes(routes!(method))
}

/// A method's page as JSON: who made it, how to cite it, and every
/// submission `viewer` may see (anonymous ones only to their owner).
pub async fn method_json(state: &AppState, viewer: &Viewer, id: i64) -> Result<views::MethodView, HttpError> {
    let missing = || HttpError::not_found(format!("there is no method {id}"));
    let mut conn = state.pool.acquire().await?;
    let m = db::method(&mut conn, id).await?.ok_or_else(missing)?;
    let owner = viewer.id() == Some(m.account_id);
    let all = db::submissions_of_method(&mut conn, id).await?;
    let suites = db::suites(&state.pool).await?;
    let shown: Vec<&model::Submission> = all.iter().filter(|s| owner || (s.is_public() && !s.anonymous)).collect();
    if shown.is_empty() && !owner {
        return Err(missing());
    }
    // Each suite's datasets once, however many of its submissions are shown.
    let mut datasets: std::collections::HashMap<i64, Vec<model::Dataset>> = std::collections::HashMap::new();
    let mut scores = Vec::with_capacity(shown.len());
    for s in &shown {
        if let std::collections::hash_map::Entry::Vacant(slot) = datasets.entry(s.suite_id) {
            slot.insert(db::datasets_of_suite(&mut conn, s.suite_id).await?);
        }
        let evaluations = db::evaluations_of_submission(&mut conn, s.id).await?;
        scores.push(main_scores(&datasets[&s.suite_id], &evaluations, viewer));
    }
    drop(conn);
    // The newest submission describes the method; its links and its BibTeX
    // are the newest given (a re-run without them does not take them away).
    let latest = shown.first();
    let text = |f: fn(&model::Submission) -> Option<&String>| shown.iter().find_map(|s| f(s)).cloned();
    let suite_slug = |suite_id: i64| suites.iter().find(|x| x.id == suite_id).map(|x| x.slug.clone());
    let submissions = shown
        .iter()
        .zip(scores)
        .map(|(s, scores)| views::MethodSubmission {
            scores,
            id: s.id,
            suite: suite_slug(s.suite_id),
            status: s.status,
            anonymous: s.anonymous,
            published: s.published_at.is_some(),
            public: s.is_public(),
            created_at: s.created_at,
            finished_at: s.finished_at,
            hardware: stored_json(s.hardware.as_deref()),
            parameters: stored_json(s.parameters.as_deref()),
            reference_seconds: s.reference_seconds,
        })
        .collect();
    Ok(views::MethodView {
        id: m.id,
        name: m.name,
        owner: m.owner,
        created_at: m.created_at,
        description: latest.map(|s| s.description.clone()).unwrap_or_default(),
        paper_url: text(|s| s.paper_url.as_ref()),
        code_url: text(|s| s.code_url.as_ref()),
        bibtex: text(|s| s.bibtex.as_ref()),
        hardware: latest.map_or(Value::Null, |s| stored_json(s.hardware.as_deref())),
        parameters: latest.map_or(Value::Null, |s| stored_json(s.parameters.as_deref())),
        submissions,
    })
}

/// A submission's chi2, chi2 / chi2_optimum and solved per dataset, in suite
/// order, of the datasets `viewer` sees (`Dataset::visible_to`): a challenge
/// instance's name and scores stay on its participant's own submission page,
/// never on the method's page where others would read them.
fn main_scores(
    datasets: &[model::Dataset],
    evaluations: &[db::EvaluationRow],
    viewer: &Viewer,
) -> Vec<views::MethodScore> {
    datasets
        .iter()
        .filter(|d| d.visible_to(viewer.id()))
        .filter_map(|d| {
            let e = evaluations.iter().find(|e| e.dataset_id == d.id)?;
            let scores: serde_json::Map<String, Value> = serde_json::from_str(&e.scores).unwrap_or_default();
            Some(views::MethodScore {
                dataset: d.slug.clone(),
                chi2: scores.get("chi2").and_then(Value::as_f64),
                chi2_ratio_optimum: scores.get("chi2_ratio_optimum").and_then(Value::as_f64),
                solved: e.solved,
            })
        })
        .collect()
}

/// A method: its description, citation and the submissions the caller may see.
#[utoipa::path(get, path = "/api/v1/methods/{id}", tag = "results", params(("id" = i64, Path)),
    responses((status = 200, body = views::MethodView), (status = 404, body = views::ErrorBody)))]
pub(super) async fn method(
    State(state): Shared,
    viewer: Viewer,
    Path(id): Path<String>,
) -> Result<Json<views::MethodView>, HttpError> {
    let id: i64 = id.parse().map_err(|_| HttpError::not_found(format!("there is no method '{}'", http::clip(&id))))?;
    Ok(Json(method_json(&state, &viewer, id).await?))
}
