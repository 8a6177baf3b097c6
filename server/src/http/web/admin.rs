//! The admin page: every suite with the evaluator versions of its scores and
//! a re-run button, and the newest submissions with hide, show, re-run and
//! delete. Admins only (`mapbench admin grant NAME`); each form carries the
//! session's CSRF value. The same actions are in the API under /api/v1/admin.

use std::sync::Arc;

use askama::Template;
use askama_web::WebTemplate;
use axum::Router;
use axum::extract::{Path, State};
use axum::response::{IntoResponse, Redirect, Response};
use axum::routing::{get, post};
use serde::Deserialize;

use super::forms::{AdminForm, CsrfForm, csrf_field};
use super::{Nav, WebError, fmt_time};
use crate::db;
use crate::http::session::Viewer;
use crate::http::{AppState, HttpError, api};

type Shared = State<Arc<AppState>>;

pub fn routes() -> Router<Arc<AppState>> {
    Router::new()
        .route("/admin", get(admin_page))
        .route("/admin/submissions/{id}/{action}", post(submission_action))
        .route("/admin/suites/{slug}/rerun", post(rerun_suite))
        .route("/admin/accounts/{name}/approve", post(approve_account))
}

#[derive(Debug)]
struct AwaitingRow {
    name: String,
    created_at: String,
}

/// How many of the newest submissions the page lists.
const LISTED: i64 = 200;

#[derive(Debug)]
struct SuiteRow {
    slug: String,
    name: String,
    /// "0.4.0 × 12, 0.3.0 × 2"
    versions: String,
    /// Of the times the sandbox measured: "1 × 3, 2 × 12" (empty: none).
    sandbox_versions: String,
    /// Some scores were made by another evaluator than this server's.
    scores_stale: bool,
    /// Some times were measured by another sandbox than this server's.
    times_stale: bool,
}

#[derive(Debug)]
struct SubmissionRow {
    id: i64,
    suite: String,
    method: String,
    owner: String,
    status: String,
    /// "public", "private", "hidden: reason".
    visibility: String,
    hidden: bool,
    created_at: String,
}

#[derive(Debug, Template, WebTemplate)]
#[template(path = "admin.html")]
struct AdminPage {
    nav: Nav,
    evaluator_version: &'static str,
    sandbox_version: &'static str,
    suites: Vec<SuiteRow>,
    submissions: Vec<SubmissionRow>,
    /// Accounts awaiting approval (`--signup approve`).
    awaiting: Vec<AwaitingRow>,
}

async fn admin_page(State(state): Shared, viewer: Viewer) -> Result<AdminPage, WebError> {
    api::admin_of(&viewer)?;
    let suites = db::suites(&state.pool).await?;
    let mut rows = Vec::new();
    for s in &suites {
        let versions = crate::app::moderation::evaluator_versions(&state.pool, s.id).await?;
        let sandbox = crate::app::moderation::sandbox_versions(&state.pool, s.id).await?;
        rows.push(SuiteRow {
            slug: s.slug.clone(),
            name: s.name.clone(),
            scores_stale: versions.iter().any(|(v, _)| v != mapbench_evaluator::VERSION),
            times_stale: sandbox.iter().any(|(v, _)| v != crate::sandbox::VERSION),
            sandbox_versions: sandbox.iter().map(|(v, n)| format!("{v} × {n}")).collect::<Vec<_>>().join(", "),
            versions: if versions.is_empty() {
                "no scores yet".to_owned()
            } else {
                versions.iter().map(|(v, n)| format!("{v} × {n}")).collect::<Vec<_>>().join(", ")
            },
        });
    }
    let mut conn = state.pool.acquire().await?;
    let recent = db::recent_submissions(&mut conn, LISTED).await?;
    drop(conn);
    let submissions = recent
        .iter()
        .map(|s| SubmissionRow {
            id: s.id,
            suite: suites.iter().find(|x| x.id == s.suite_id).map(|x| x.slug.clone()).unwrap_or_default(),
            method: s.method.clone(),
            owner: s.owner.clone().unwrap_or_default(),
            status: s.status.as_str().to_owned(),
            visibility: match (&s.hidden_at, s.is_public()) {
                (Some(_), _) => {
                    format!("hidden{}", s.hidden_reason.as_deref().map(|r| format!(": {r}")).unwrap_or_default())
                }
                (None, true) => "public".to_owned(),
                (None, false) => "private".to_owned(),
            },
            hidden: s.hidden_at.is_some(),
            created_at: fmt_time(s.created_at),
        })
        .collect();
    let awaiting = db::accounts_awaiting_approval(&state.pool)
        .await?
        .into_iter()
        .map(|(a, created_at)| AwaitingRow { name: a.name, created_at: fmt_time(created_at) })
        .collect();
    Ok(AdminPage {
        nav: Nav::from(&viewer),
        evaluator_version: mapbench_evaluator::VERSION,
        sandbox_version: crate::sandbox::VERSION,
        suites: rows,
        submissions,
        awaiting,
    })
}

#[derive(Debug, Deserialize)]
struct ActionForm {
    csrf: Option<String>,
    #[serde(default)]
    reason: String,
}

csrf_field!(ActionForm);

async fn submission_action(
    State(state): Shared,
    Path((id, action)): Path<(String, String)>,
    AdminForm { admin, form }: AdminForm<ActionForm>,
) -> Result<Response, WebError> {
    let id = api::submission_id(&id)?;
    let pool = &state.pool;
    match action.as_str() {
        "hide" => crate::app::moderation::set_hidden(pool, id, Some(&form.reason)).await,
        "unhide" => crate::app::moderation::set_hidden(pool, id, None).await,
        "rerun" => crate::app::moderation::rerun(pool, id).await.inspect(|()| state.wake.notify_one()),
        "delete" => crate::app::moderation::delete(pool, id).await,
        other => return Err(WebError::not_found(format!("there is no admin action '{}'", crate::text::clip(other)))),
    }
    .map_err(HttpError::from)?;
    tracing::info!(submission = id, admin = %admin.name, action, "admin action");
    Ok(Redirect::to("/admin").into_response())
}

async fn rerun_suite(
    State(state): Shared,
    Path(slug): Path<String>,
    AdminForm { admin, .. }: AdminForm<CsrfForm>,
) -> Result<Response, WebError> {
    let queued = crate::app::moderation::rerun_suite(&state.pool, &slug).await.map_err(HttpError::from)?;
    state.wake.notify_one();
    tracing::info!(suite = %slug, admin = %admin.name, ?queued, "suite queued to be scored again");
    Ok(Redirect::to("/admin").into_response())
}

async fn approve_account(
    State(state): Shared,
    Path(name): Path<String>,
    AdminForm { admin, .. }: AdminForm<CsrfForm>,
) -> Result<Response, WebError> {
    if !db::approve_account(&state.pool, &name).await? {
        return Err(WebError::not_found(format!("there is no account '{}'", crate::text::clip(&name))));
    }
    tracing::info!(account = %name, admin = %admin.name, "account approved");
    Ok(Redirect::to("/admin").into_response())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::AccountId;

    #[test]
    fn admin_page_snapshot() {
        let page = AdminPage {
            nav: Nav {
                account: Some("boss".into()),
                account_id: Some(AccountId(1)),
                csrf: "c".repeat(64),
                admin: true,
            },
            evaluator_version: "9.9.9",
            sandbox_version: "2",
            suites: vec![
                SuiteRow {
                    slug: "tiny-2d".into(),
                    name: "Tiny <2D>".into(),
                    versions: "9.9.8 × 2, 9.9.9 × 10".into(),
                    sandbox_versions: String::new(),
                    scores_stale: true,
                    times_stale: false,
                },
                SuiteRow {
                    slug: "code-2d".into(),
                    name: "Code 2D".into(),
                    versions: "9.9.9 × 10".into(),
                    sandbox_versions: "1 × 2, 2 × 3".into(),
                    scores_stale: false,
                    times_stale: true,
                },
            ],
            submissions: vec![
                SubmissionRow {
                    id: 9,
                    suite: "tiny-2d".into(),
                    method: "Ada's <solver>".into(),
                    owner: "ada".into(),
                    status: "done".into(),
                    visibility: "public".into(),
                    hidden: false,
                    created_at: fmt_time(1_700_000_000_000),
                },
                SubmissionRow {
                    id: 10,
                    suite: "tiny-2d".into(),
                    method: "Copied".into(),
                    owner: "eve".into(),
                    status: "done".into(),
                    visibility: "hidden: posteriors copied from the truth".into(),
                    hidden: true,
                    created_at: fmt_time(1_700_000_100_000),
                },
            ],
            awaiting: vec![AwaitingRow { name: "newcomer".into(), created_at: fmt_time(1_700_000_200_000) }],
        };
        insta::assert_snapshot!(page.render().unwrap());
    }
}
