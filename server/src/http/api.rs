//! The REST API under /api/v1 (JSON; CSV for leaderboards on request).

use std::sync::Arc;

use axum::Json;
use axum::Router;
use axum::extract::{Multipart, Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::session::{ApiAccount, ApiAdmin, Viewer};
use super::views;
use super::{AppState, HttpError, Listing, bearer, check_token, pick_metric, read_submission_form};
use crate::challenges;
use crate::db::{self, Suite};
use crate::leaderboard::{self, Leaderboard};
use crate::model::{self, Accepts, AccountId, Dataset, Status, SuiteKind};
use crate::truth::{self, Hidden};

type Shared = State<Arc<AppState>>;

pub fn routes() -> Router<Arc<AppState>> {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/api/v1/healthz", get(healthz))
        .route("/api/v1/openapi.json", get(openapi))
        .route("/api/v1/suites", get(suites))
        .route("/api/v1/suites/{slug}", get(suite))
        .route("/api/v1/suites/{slug}/leaderboard", get(leaderboard))
        .route("/api/v1/suites/{slug}/instances", get(instances))
        .route("/api/v1/datasets/{slug}", get(dataset))
        .route("/api/v1/datasets/{slug}/problem", get(problem))
        .route("/api/v1/datasets/{slug}/truth", get(truth_file))
        .route("/api/v1/submissions", post(create_submission))
        .route("/api/v1/submissions/{id}", get(submission))
        .route("/api/v1/submissions/{id}/publish", post(publish))
        .route("/api/v1/submissions/{id}/withdraw", post(withdraw))
        .route("/api/v1/methods/{id}", get(method))
        .route("/api/v1/tokens", get(list_tokens).post(create_token))
        .route("/api/v1/admin/submissions/{id}", axum::routing::delete(admin_delete))
        .route("/api/v1/admin/submissions/{id}/hide", post(admin_hide))
        .route("/api/v1/admin/submissions/{id}/unhide", post(admin_unhide))
        .route("/api/v1/admin/submissions/{id}/rerun", post(admin_rerun))
        .route("/api/v1/admin/suites/{slug}/rerun", post(admin_rerun_suite))
        .route("/api/v1/tokens/{id}", axum::routing::delete(revoke_token))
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
    let token = crate::tokens::create_for(&state.pool, &account, &label).await?;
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
    let missing = || HttpError::not_found(format!("you have no live token {}", super::clip(&id)));
    let id: i64 = id.parse().map_err(|_| missing())?;
    if !crate::tokens::revoke(&state.pool, account.id, id).await? {
        return Err(missing());
    }
    Ok(Json(views::Revoked { id, revoked: true }))
}

/// This document.
#[utoipa::path(get, path = "/api/v1/openapi.json", tag = "operations",
    responses((status = 200, content_type = "application/json", body = Object, description = "OpenAPI 3.1")))]
pub(super) async fn openapi() -> Json<Value> {
    Json(views::document())
}

/// The process answers (liveness), with the job counts.
#[utoipa::path(get, path = "/api/v1/healthz", tag = "operations", responses((status = 200, body = views::Health)))]
pub(super) async fn healthz(State(state): Shared) -> Result<Json<views::Health>, HttpError> {
    let jobs = db::queue::counts(&state.pool).await?;
    Ok(Json(views::Health { status: "ok".into(), jobs, evaluator_version: mapbench_evaluator::VERSION.into() }))
}

/// A dataset's public numbers: nothing hidden but aggregate chi2 values.
#[derive(Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct DatasetView {
    pub slug: String,
    pub suite: String,
    pub description: String,
    pub training: bool,
    pub dim: i64,
    pub poses: i64,
    pub landmarks: i64,
    pub edges: i64,
    pub avg_degree: f64,
    pub chi2_initial: f64,
    pub chi2_truth: Option<f64>,
    pub chi2_optimum: Option<f64>,
    pub has_truth: bool,
    pub noise_level: Option<f64>,
    /// The optimum and baselines are computed.
    pub ready: bool,
    pub source_format: String,
    /// Null on a suite whose problems are hidden (code submissions read them in the sandbox).
    pub problem_url: Option<String>,
    pub problem_sha256: String,
    pub problem_bytes: i64,
    /// Training datasets only.
    pub truth_url: Option<String>,
}

impl DatasetView {
    pub fn new(d: &Dataset, suite: &Suite) -> Self {
        DatasetView {
            slug: d.slug.clone(),
            suite: suite.slug.clone(),
            description: d.description.clone(),
            training: d.training,
            dim: d.dim,
            poses: d.poses,
            landmarks: d.landmarks,
            edges: d.edges,
            avg_degree: d.avg_degree,
            chi2_initial: d.chi2_initial,
            chi2_truth: d.chi2_truth,
            chi2_optimum: d.chi2_optimum,
            has_truth: d.has_truth,
            noise_level: d.noise_level,
            ready: d.ready_at.is_some(),
            source_format: d.source_format.clone(),
            problem_url: (!suite.problems_hidden).then(|| format!("/api/v1/datasets/{}/problem", d.slug)),
            problem_sha256: d.problem_sha256.clone(),
            problem_bytes: d.problem_bytes,
            truth_url: (d.training && d.has_truth && !suite.problems_hidden)
                .then(|| format!("/api/v1/datasets/{}/truth", d.slug)),
        }
    }
}

#[derive(Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SuiteView {
    pub slug: String,
    pub name: String,
    pub description: String,
    pub kind: String,
    pub solved_epsilon: f64,
    pub leaderboard_url: String,
    /// A challenge suite's rules: each participant gets instances of their own
    /// (`instances_url`), and the listed datasets are only the caller's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub challenge: Option<views::ChallengeView>,
    /// What it takes: "files" (posteriors), "code" (WASI modules the server
    /// runs and times) or "both".
    pub accepts: Accepts,
    /// Its problems are served to nobody: code submissions read them in the sandbox.
    pub problems_hidden: bool,
    pub datasets: Vec<DatasetView>,
}

impl SuiteView {
    pub fn new(s: &Suite, datasets: &[Dataset], challenge: Option<challenges::Challenge>) -> Self {
        SuiteView {
            slug: s.slug.clone(),
            name: s.name.clone(),
            description: s.description.clone(),
            kind: s.kind.as_str().to_owned(),
            solved_epsilon: s.solved_epsilon,
            leaderboard_url: format!("/api/v1/suites/{}/leaderboard", s.slug),
            challenge: challenge.map(|rules| views::ChallengeView {
                rules,
                instances_url: format!("/api/v1/suites/{}/instances", s.slug),
            }),
            accepts: s.accepts,
            problems_hidden: s.problems_hidden,
            datasets: datasets.iter().map(|d| DatasetView::new(d, s)).collect(),
        }
    }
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
    // A truth draws its problem's shape: none where the problems are hidden.
    if !(d.training && d.has_truth) || suite.problems_hidden {
        return Err(HttpError::not_found(format!(
            "dataset '{slug}' does not publish its ground truth (only training datasets do)"
        )));
    }
    let bytes = tokio::fs::read(truth::path(&state.paths, &d.slug, Hidden::Truth))
        .await
        .map_err(|e| HttpError::internal(format!("reading a training truth: {}", e.kind())))?;
    Ok(g2o_download(&format!("{}.truth.g2o", d.slug), bytes))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct BoardQuery {
    /// The metric to rank by (default chi2; /docs/metrics lists them).
    pub metric: Option<String>,
    /// "json" (the default) or "csv".
    pub format: Option<String>,
}

/// The leaderboard as JSON; a robustness suite's has its curves under "robustness".
pub fn board_json(
    suite: &Suite,
    board: &Leaderboard,
    robustness: Option<&leaderboard::Robustness>,
    listings: &std::collections::HashMap<i64, Listing>,
) -> views::LeaderboardView {
    let rows = board
        .rows
        .iter()
        .map(|r| {
            let listing = r.submission_id.and_then(|id| listings.get(&id));
            views::BoardRow {
                rank: r.rank,
                method: r.method.clone(),
                submission_id: r.submission_id,
                baseline: r.baseline,
                ground_truth: r.ground_truth,
                average_rank: r.average_rank,
                values: r.values.iter().map(|(slug, cell)| (slug.clone(), *cell)).collect(),
                method_id: listing.and_then(|l| l.method_id),
                anonymous: listing.is_some_and(|l| l.anonymous),
                public: listing.is_none_or(|l| l.public),
                timed_by: listing.map(|l| l.timed_by.as_str()),
            }
        })
        .collect();
    let robustness = robustness.map(|r| views::RobustnessView {
        levels: r.levels.iter().map(|l| l.noise_level).collect(),
        datasets_per_level: r.levels.iter().map(|l| l.dataset_ids.len()).collect(),
        curves: r.curves.clone(),
    });
    views::LeaderboardView {
        suite: suite.slug.clone(),
        metric: board.metric.key.to_owned(),
        metric_label: board.metric.label.to_owned(),
        lower_is_better: board.metric.lower_is_better,
        datasets: board.columns.clone(),
        rows,
        robustness,
    }
}

/// The leaderboard; with the owner's token it also has the owner's private submissions.
#[utoipa::path(get, path = "/api/v1/suites/{slug}/leaderboard", tag = "results", params(("slug" = String, Path), BoardQuery),
    responses((status = 200, description = "JSON, or CSV with ?format=csv; an ETag that changes with the board",
            content((views::LeaderboardView = "application/json"), (String = "text/csv"))),
        (status = 304, description = "the client's If-None-Match names this board: it has not changed"),
        (status = 400, body = views::ErrorBody), (status = 404, body = views::ErrorBody)))]
pub(super) async fn leaderboard(
    State(state): Shared,
    viewer: Viewer,
    headers: HeaderMap,
    Path(slug): Path<String>,
    Query(q): Query<BoardQuery>,
) -> Result<Response, HttpError> {
    let suite = find_suite(&state, &slug).await?;
    let metric = pick_metric(q.metric.as_deref())?;
    let csv = match q.format.as_deref() {
        None | Some("" | "json") => false,
        Some("csv") => true,
        Some(other) => {
            return Err(HttpError::new(StatusCode::BAD_REQUEST, format!("unknown format '{other}' (json or csv)")));
        }
    };
    // The revision moves on every change a board shows: the same tag is the same board.
    let revision = state.pages.revision(&state.pool).await?;
    let who = viewer.id().map_or_else(|| "anybody".to_owned(), |id| format!("account{}", id.0));
    let etag = super::caching::weak_etag(&format!(
        "{revision}-{}-{}-{}-{who}",
        suite.id,
        metric.key,
        if csv { "csv" } else { "json" }
    ));
    let cache = if viewer.id().is_some() { "private, no-cache" } else { "public, no-cache" };
    if super::caching::matches(&headers, &etag) {
        return Ok(super::caching::not_modified(&etag, cache));
    }
    let super::Boards { mut boards, robustness, listings, .. } =
        super::load_boards(&state.pool, &suite, vec![metric], viewer.id()).await?;
    let board = boards.pop().ok_or_else(|| HttpError::internal("no leaderboard was ranked"))?;
    let mut response = if csv {
        (
            [
                (header::CONTENT_TYPE, "text/csv; charset=utf-8".to_owned()),
                (header::CONTENT_DISPOSITION, format!("attachment; filename=\"{}-{}.csv\"", suite.slug, metric.key)),
            ],
            leaderboard::to_csv(&board),
        )
            .into_response()
    } else {
        Json(board_json(&suite, &board, robustness.as_ref(), &listings)).into_response()
    };
    super::caching::set(response.headers_mut(), &etag, cache);
    Ok(response)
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
    let (form, caller) = read_submission_form(&state, mp, super::Uploader::Token(caller)).await?;
    let id = super::submit_as(&state, &caller, form).await?;
    let url = format!("/api/v1/submissions/{id}");
    Ok((StatusCode::ACCEPTED, [(header::LOCATION, url.clone())], Json(views::Accepted { id, status_url: url }))
        .into_response())
}

/// A JSON text stored as the submitter gave it.
fn stored_json(text: Option<&str>) -> Value {
    text.and_then(|t| serde_json::from_str(t).ok()).unwrap_or(Value::Null)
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
    let datasets = db::datasets_of_suite(&mut conn, s.suite_id).await?;
    let evaluations = db::evaluations_of_submission(&mut conn, id).await?;
    let traces = db::traces(&mut conn, id).await?;
    let steps = db::step_timings(&mut conn, id).await?;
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
            if suite.problems_hidden || !dataset.is_some_and(|d| d.training) {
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
                    seconds: serde_json::from_str::<Value>(&t.seconds).unwrap_or(Value::Null),
                }),
            }
        })
        .collect();
    let runs = db::code_runs(&mut conn, id)
        .await?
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
        status: s.status,
        error: s.error.clone(),
        created_at: s.created_at,
        finished_at: s.finished_at,
        results,
        kind: s.kind,
        timed_by: super::timed_by(&s),
        runs,
    })
}

/// A submission id from a path.
pub fn submission_id(id: &str) -> Result<i64, HttpError> {
    id.parse().map_err(|_| HttpError::not_found(format!("there is no submission '{}'", super::clip(id))))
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
    let s = super::set_publication(&state, &viewer, submission_id(&id)?, true).await?;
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
    let s = super::set_publication(&state, &viewer, submission_id(&id)?, false).await?;
    Ok(Json(publication_json(&s)))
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
    drop(conn);
    let shown: Vec<&model::Submission> = all.iter().filter(|s| owner || (s.is_public() && !s.anonymous)).collect();
    if shown.is_empty() && !owner {
        return Err(missing());
    }
    // The newest submission describes the method.
    let latest = shown.first();
    let text = |f: fn(&model::Submission) -> Option<&String>| latest.and_then(|s| f(s)).cloned();
    let suite_slug = |suite_id: i64| suites.iter().find(|x| x.id == suite_id).map(|x| x.slug.clone());
    let submissions = shown
        .iter()
        .map(|s| views::MethodSubmission {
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

/// A method: its description, citation and the submissions the caller may see.
#[utoipa::path(get, path = "/api/v1/methods/{id}", tag = "results", params(("id" = i64, Path)),
    responses((status = 200, body = views::MethodView), (status = 404, body = views::ErrorBody)))]
pub(super) async fn method(
    State(state): Shared,
    viewer: Viewer,
    Path(id): Path<String>,
) -> Result<Json<views::MethodView>, HttpError> {
    let id: i64 = id.parse().map_err(|_| HttpError::not_found(format!("there is no method '{}'", super::clip(&id))))?;
    Ok(Json(method_json(&state, &viewer, id).await?))
}

// ---- moderation (admins) ----

/// The caller, if an admin; anybody else gets a 403.
pub fn admin_of(viewer: &Viewer) -> Result<&db::Account, HttpError> {
    let account = account_of(viewer)?;
    if account.admin { Ok(account) } else { Err(HttpError::new(StatusCode::FORBIDDEN, "admins only")) }
}

impl From<crate::moderation::ModerationError> for HttpError {
    fn from(e: crate::moderation::ModerationError) -> Self {
        use crate::moderation::ModerationError as M;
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
    crate::moderation::set_hidden(&state.pool, id, Some(&reason)).await?;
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
    crate::moderation::set_hidden(&state.pool, id, None).await?;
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
    crate::moderation::delete(&state.pool, id).await?;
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
    crate::moderation::rerun(&state.pool, id).await?;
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
    let queued = crate::moderation::rerun_suite(&state.pool, &slug).await?;
    state.wake.notify_one();
    tracing::info!(suite = %slug, admin = %admin.name, ?queued, "suite queued to be scored again");
    Ok((
        StatusCode::ACCEPTED,
        Json(views::SuiteRequeued { suite: slug, evaluator_version: mapbench_evaluator::VERSION.into(), queued }),
    )
        .into_response())
}
