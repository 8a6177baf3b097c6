//! /api/v1/submissions: an upload, a submission's status and scores, publish and withdraw.

use axum::Json;
use axum::extract::{Multipart, Path, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde_json::Value;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::{Routes, Shared, stored_json};
use crate::db;
use crate::http::session::Viewer;
use crate::http::{self, AppState, HttpError, bearer, check_token, read_submission_form, views};
use crate::model::{self, Status};

pub(super) fn routes() -> Routes {
    OpenApiRouter::default()
        .routes(routes!(create_submission, own_submissions))
        .routes(routes!(submission, delete_submission))
        .routes(routes!(publish))
        .routes(routes!(withdraw))
}

/// A submission: a multipart form with the part "meta" (JSON: "suite",
/// "method" and the optional fields of the README) and the part "archive"
/// (zip, tar.gz or one .g2o file). Answers 202 at once; scoring runs in the
/// background.
#[utoipa::path(post, path = "/api/v1/submissions", tag = "results", security(("token" = [])),
    request_body(content = views::SubmissionUpload, content_type = "multipart/form-data", description = "parts: meta (JSON), archive (file)"),
    responses((status = 202, body = views::Accepted), (status = 400, body = views::ErrorBody), (status = 401, body = views::ErrorBody),
        (status = 403, body = views::ErrorBody, description = "not allowed now: a challenge's deadline, an account awaiting approval"),
        (status = 404, body = views::ErrorBody, description = "the metadata names no suite of this server"),
        (status = 408, body = views::ErrorBody, description = "the body came too slowly"),
        (status = 409, body = views::ErrorBody, description = "the same files as an earlier submission of the caller's on the suite (meta.allow_duplicate takes it)"),
        (status = 413, body = views::ErrorBody), (status = 422, body = views::ErrorBody), (status = 429, body = views::ErrorBody),
        (status = 503, body = views::ErrorBody)))]
pub(super) async fn create_submission(
    State(state): Shared,
    headers: HeaderMap,
    mp: Result<Multipart, axum::extract::multipart::MultipartRejection>,
) -> Result<Response, HttpError> {
    // The token is checked before the body is read: an unauthorised upload costs nothing.
    let caller = check_token(&state, bearer(&headers)).await?;
    let mp = mp.map_err(|e| {
        HttpError::new(e.status(), format!("the body is not a multipart form (meta and archive): {}", e.body_text()))
    })?;
    let (form, caller) = read_submission_form(&state, mp, http::Uploader::Token(caller)).await?;
    let accepted = http::submit_as(&state, &caller, form).await?;
    let (id, notices) = (accepted.id, accepted.notices);
    let url = format!("/api/v1/submissions/{id}");
    Ok((
        StatusCode::ACCEPTED,
        [(header::LOCATION, url.clone())],
        Json(views::Accepted { id, status_url: url, notices }),
    )
        .into_response())
}

#[derive(Debug, serde::Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub(super) struct ListQuery {
    /// The caller's own submissions: the one listing there is.
    #[allow(dead_code)]
    #[param(inline)]
    mine: Mine,
}

/// `?mine=true`, the only value.
#[derive(Debug, serde::Deserialize, utoipa::ToSchema)]
pub(super) enum Mine {
    #[serde(rename = "true")]
    True,
}

/// The caller's own submissions, newest first, with each suite's quota:
/// places used and left, and when the next one frees. Only `?mine=true` is
/// listed (anybody's public submissions are on the leaderboards).
#[utoipa::path(get, path = "/api/v1/submissions", tag = "results", security(("token" = [])), params(ListQuery),
    responses((status = 200, body = views::OwnSubmissions), (status = 400, body = views::ErrorBody), (status = 401, body = views::ErrorBody)))]
pub(super) async fn own_submissions(
    State(state): Shared,
    viewer: Viewer,
    query: Result<axum::extract::Query<ListQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<views::OwnSubmissions>, HttpError> {
    let account = super::account_of(&viewer)?;
    query.map_err(|_| {
        HttpError::new(
            StatusCode::BAD_REQUEST,
            "only your own submissions are listed: ?mine=true (anybody's public ones are on the leaderboards)",
        )
    })?;
    Ok(Json(own_json(&state, account).await?))
}

/// The caller's submissions and quotas (the API's answer, and /account's).
pub async fn own_json(state: &AppState, account: &db::Account) -> Result<views::OwnSubmissions, HttpError> {
    let own = crate::app::publication::own(&state.pool, account.id).await?;
    let submissions = own
        .submissions
        .iter()
        .map(|s| views::OwnSubmission {
            id: s.id,
            suite: own.suite_slugs.get(&s.suite_id).cloned().unwrap_or_default(),
            method: s.method.clone(),
            kind: s.kind,
            status: s.status,
            public: s.is_public(),
            published: s.published_at.is_some(),
            created_at: s.created_at,
            finished_at: s.finished_at,
            url: format!("/api/v1/submissions/{}", s.id),
            page: format!("/submissions/{}", s.id),
        })
        .collect();
    let quotas = own
        .quotas
        .iter()
        .map(|q| views::QuotaView {
            suite: q.suite.clone(),
            count: q.quota.count,
            window_hours: q.quota.window_ms as f64 / 3_600_000.0,
            used: q.used.used,
            left: (q.quota.count - q.used.used).max(0),
            next_free_at: q.used.next_at,
        })
        .collect();
    Ok(views::OwnSubmissions { account: account.name.clone(), submissions, quotas })
}

/// Deletes the caller's own private submission, with its files and scores
/// (a published one is withdrawn first; the quota place it took stays taken
/// until it leaves the window). Nothing else of the caller's changes.
#[utoipa::path(delete, path = "/api/v1/submissions/{id}", tag = "results", security(("token" = [])), params(("id" = i64, Path)),
    responses((status = 204, description = "deleted"), (status = 401, body = views::ErrorBody), (status = 404, body = views::ErrorBody),
        (status = 409, body = views::ErrorBody, description = "published (withdraw it first), still being scored, or a challenge entry")))]
pub(super) async fn delete_submission(
    State(state): Shared,
    viewer: Viewer,
    Path(id): Path<String>,
) -> Result<StatusCode, HttpError> {
    let id = submission_id(&id)?;
    let account = super::account_of(&viewer)?;
    crate::app::publication::delete(&state.pool, account.id, id).await?.map_err(|r| not_deleted(id, r))?;
    Ok(StatusCode::NO_CONTENT)
}

/// Why a submission was not deleted, as an answer (the API's and the page's).
pub fn not_deleted(id: i64, r: crate::app::publication::NotDeleted) -> HttpError {
    use crate::app::publication::NotDeleted;
    let conflict = |m: &str| HttpError::new(StatusCode::CONFLICT, format!("submission {id}: {m}"));
    match r {
        NotDeleted::NotYours => HttpError::not_found(format!("there is no submission {id} of yours")),
        NotDeleted::Published => conflict("it is published: withdraw it first, then delete it"),
        NotDeleted::Unfinished => conflict("it is still being scored: delete it once it is done"),
        NotDeleted::ChallengeEntry => {
            conflict("a challenge entry stays: a participant's one submission is not deleted")
        }
    }
}

/// A submission `viewer` may see: anybody else gets the 404 of a submission
/// that does not exist, so a private one's existence does not show.
pub async fn visible_submission(conn: &mut db::Conn, viewer: &Viewer, id: i64) -> Result<model::Submission, HttpError> {
    // Admins see every submission's page (to moderate it); leaderboards stay as anybody sees them.
    let admin = viewer.account.as_ref().is_some_and(|a| a.admin);
    db::submission(conn, id)
        .await?
        .filter(|s| admin || s.visible_to(viewer.id()))
        .ok_or_else(|| HttpError::not_found(format!("there is no submission {id}")))
}

/// A submission's status and per-dataset scores, as `viewer` may see them.
pub async fn submission_json(state: &AppState, viewer: &Viewer, id: i64) -> Result<views::SubmissionView, HttpError> {
    let mut conn = state.pool.acquire().await?;
    let s = visible_submission(&mut conn, viewer, id).await?;
    let owner = s.owned_by(viewer.id());
    // An anonymous submission shows nobody but its owner who made it.
    let named = owner || !s.anonymous;
    let suite = db::suite_by_id(&mut conn, s.suite_id).await?;
    // A queued submission has no results yet (requeueing deletes them first,
    // app::moderation): a client polling it reads its row and its suite, and no more.
    let queued = s.status == Status::Queued;
    let (datasets, evaluations, traces, steps) = if queued {
        Default::default()
    } else {
        (
            db::datasets_of_suite(&mut conn, s.suite_id).await?,
            db::evaluations_of_submission(&mut conn, id).await?,
            db::traces(&mut conn, id).await?,
            db::step_timings(&mut conn, id).await?,
        )
    };
    let shows =
        |dataset_id: i64| datasets.iter().find(|d| d.id == dataset_id).is_some_and(|d| d.result_shows(&s, viewer.id()));
    let results = evaluations
        .iter()
        .filter(|e| shows(e.dataset_id))
        .map(|e| {
            let mut scores = match serde_json::from_str(&e.scores) {
                Ok(Value::Object(m)) => m,
                _ => serde_json::Map::new(),
            };
            let dataset = datasets.iter().find(|d| d.id == e.dataset_id);
            if !dataset.is_some_and(|d| d.publishes_vertices(suite.problems_hidden)) {
                // Which vertex is worst, by how much, and the alignment to the
                // truth would locate hidden truth vertices, a submission at a time.
                scores.retain(|k, _| crate::metrics::shown_when_hidden(k));
            }
            // The answer's own keys win over a stored score of the same name.
            for key in ["dataset", "solved", "seconds", "trace", "steps"] {
                scores.remove(key);
            }
            views::DatasetResult {
                dataset: dataset.map(|d| d.slug.clone()).unwrap_or_default(),
                solved: e.solved,
                seconds: e.seconds,
                scores: scores.into_iter().collect(),
                trace: traces.iter().filter(|t| t.dataset_id == e.dataset_id).cloned().collect(),
                steps: steps.iter().find(|t| t.dataset_id == e.dataset_id).map(|t| views::StepTiming {
                    steps: t.steps,
                    total_seconds: t.total_seconds,
                    mean_seconds: t.mean_seconds,
                    max_seconds: t.max_seconds,
                    p99_seconds: t.p99_seconds,
                    timed_by: t.timed_by,
                    seconds: serde_json::from_str::<Value>(&t.seconds).unwrap_or(Value::Null),
                }),
            }
        })
        .collect();
    let runs = if queued { Vec::new() } else { db::code_runs(&mut conn, id).await? };
    let runs = runs
        .into_iter()
        .filter(|r| shows(r.dataset_id))
        .map(|r| views::CodeRun {
            dataset: datasets.iter().find(|d| d.id == r.dataset_id).map(|d| d.slug.clone()).unwrap_or_default(),
            seconds: r.seconds,
            error: r.error,
            log: Some(r.log).filter(|_| owner && !suite.problems_hidden),
        })
        .collect();
    let scored: std::collections::HashSet<i64> = evaluations.iter().map(|e| e.dataset_id).collect();
    let missing = datasets.iter().filter(|d| d.expected_of(&s) && !scored.contains(&d.id)).count();
    let unranked = (s.status == Status::Done).then(|| s.unranked_because(missing)).flatten();
    Ok(views::SubmissionView {
        id: s.id,
        suite: suite.slug,
        same_parameters: s.same_parameters || s.baseline.is_some(),
        ranked: s.status == Status::Done && unranked.is_none(),
        unranked_because: unranked,
        method: s.method.clone(),
        baseline: s.baseline.is_some(),
        method_id: s.method_id.filter(|_| named),
        owner: s.owner.clone().filter(|_| named),
        anonymous: s.anonymous,
        published: s.published_at.is_some(),
        published_at: s.published_at,
        public: s.is_public(),
        yours: owner,
        hidden: s.hidden_at.is_some(),
        hidden_reason: s.hidden_reason.clone(),
        description: s.description.clone(),
        paper_url: s.paper_url.clone().filter(|_| named),
        code_url: s.code_url.clone().filter(|_| named),
        bibtex: s.bibtex.clone().filter(|_| named),
        hardware: stored_json(s.hardware.as_deref()),
        parameters: stored_json(s.parameters.as_deref()),
        reference_seconds: s.reference_seconds,
        reference_timings: s.reference_timings(),
        notices: if owner { s.notices() } else { Vec::new() },
        status: s.status,
        error: s.error.clone(),
        created_at: s.created_at,
        finished_at: s.finished_at,
        results,
        kind: s.kind,
        timed_by: crate::app::boards::timed_by(&s),
        runs,
    })
}

/// A submission id from a path.
pub fn submission_id(id: &str) -> Result<i64, HttpError> {
    id.parse().map_err(|_| HttpError::not_found(format!("there is no submission '{}'", http::clip(id))))
}

/// A submission; a private one only with its owner's token (to anybody else: 404, as a missing one).
#[utoipa::path(get, path = "/api/v1/submissions/{id}", tag = "results", params(("id" = i64, Path)),
    responses((status = 200, body = views::SubmissionView), (status = 404, body = views::ErrorBody)))]
pub(super) async fn submission(
    State(state): Shared,
    viewer: Viewer,
    Path(id): Path<String>,
) -> Result<Json<views::SubmissionView>, HttpError> {
    Ok(Json(submission_json(&state, &viewer, submission_id(&id)?).await?))
}

/// The answer to publish and withdraw.
fn publication_json(s: &model::Submission) -> views::Publication {
    views::Publication {
        id: s.id,
        published: s.published_at.is_some(),
        published_at: s.published_at,
        public: s.is_public(),
        status: s.status,
    }
}

/// Publishes the caller's own submission (shown to everybody once scored).
#[utoipa::path(post, path = "/api/v1/submissions/{id}/publish", tag = "results", security(("token" = [])), params(("id" = i64, Path)),
    responses((status = 200, body = views::Publication), (status = 401, body = views::ErrorBody), (status = 404, body = views::ErrorBody)))]
pub(super) async fn publish(
    State(state): Shared,
    viewer: Viewer,
    Path(id): Path<String>,
) -> Result<Json<views::Publication>, HttpError> {
    let s = http::set_publication(&state, &viewer, submission_id(&id)?, true).await?;
    Ok(Json(publication_json(&s)))
}

/// Makes the caller's own submission private again.
#[utoipa::path(post, path = "/api/v1/submissions/{id}/withdraw", tag = "results", security(("token" = [])), params(("id" = i64, Path)),
    responses((status = 200, body = views::Publication), (status = 401, body = views::ErrorBody), (status = 404, body = views::ErrorBody)))]
pub(super) async fn withdraw(
    State(state): Shared,
    viewer: Viewer,
    Path(id): Path<String>,
) -> Result<Json<views::Publication>, HttpError> {
    let s = http::set_publication(&state, &viewer, submission_id(&id)?, false).await?;
    Ok(Json(publication_json(&s)))
}
