//! The web pages (askama templates in templates/, one stylesheet in static/).
//!
//! Plain HTML that reads without JavaScript. Handlers turn the database rows
//! and the API's views into small view structs with the numbers already
//! formatted, so the templates only lay them out. Templates escape every
//! value; the one exception is the SVG of a plot, made by `crate::plots`,
//! which escapes every text it writes itself (see that module): a field
//! rendered with `|safe` holds such an SVG and nothing else.

mod admin;
mod forms;
mod owners;
#[cfg(test)]
mod snapshots;

use std::collections::HashMap;
use std::sync::Arc;

use askama::Template;
use askama_web::WebTemplate;
use axum::Router;
use axum::extract::multipart::MultipartRejection;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Multipart, Path, Query, State};
use axum::http::{HeaderMap, StatusCode, Uri};
use axum::response::{IntoResponse, Redirect, Response};
use axum::routing::get;
use serde::Deserialize;
use serde_json::Value;

use super::api::{self, DatasetView};
use super::session::{self, Viewer};
use super::views::{DatasetResult, StepTiming, SubmissionView};
use super::{AppState, HttpError, pick_metric, read_submission_form};
use crate::db::{self, TracePoint};
use crate::leaderboard::{Leaderboard, Robustness, TIE_TOLERANCE};
use crate::metrics::{self, Metric};
use crate::model::{self, Accepts, AccountId, SuiteKind, TimedBy};
use crate::plots::{Axis, Chart, Series};
use crate::text::{NONE, fmt_num};
use mapbench_evaluator::studies::{overfit_ratio, predicted_overfit_ratio};

type Shared = State<Arc<AppState>>;

pub fn routes() -> Router<Arc<AppState>> {
    Router::new()
        .route("/", get(index))
        .route("/suites/{slug}", get(suite_page))
        .route("/datasets/{slug}", get(dataset_page))
        .route("/submit", get(submit_page).post(submit_upload))
        .route("/submissions/{id}", get(submission_page))
        .route("/docs/metrics", get(metrics_page))
        .route("/overfitting", get(overfitting_page))
        .merge(owners::routes())
        .merge(admin::routes())
        .fallback(not_found)
}

// ---- the signed-in account, on every page ----

/// What the header of every page shows of the viewer: their account and the
/// sign-out form (with its CSRF value), or a sign-in link.
#[derive(Debug, Default)]
pub struct Nav {
    pub account: Option<String>,
    /// The signed-in account's id (what it may see: its own challenge instances).
    pub account_id: Option<AccountId>,
    pub csrf: String,
    /// The header links the admin page.
    pub admin: bool,
}

impl From<&Viewer> for Nav {
    fn from(v: &Viewer) -> Self {
        Nav {
            account: v.account.as_ref().map(|a| a.name.clone()),
            account_id: v.id(),
            csrf: v.csrf.clone().unwrap_or_default(),
            admin: v.account.as_ref().is_some_and(|a| a.admin),
        }
    }
}

// ---- errors ----

/// An error shown as an HTML page with its status. Server-side failures show
/// only "internal server error" (the detail was logged where it happened).
#[derive(Debug)]
pub struct WebError {
    pub status: StatusCode,
    pub message: String,
    /// Seconds for a Retry-After header (429, 503).
    pub retry_after: Option<u64>,
}

impl WebError {
    pub fn new(status: StatusCode, message: impl Into<String>) -> Self {
        let message = if status.is_server_error() && status != StatusCode::SERVICE_UNAVAILABLE {
            "internal server error".to_owned()
        } else {
            message.into()
        };
        WebError { status, message, retry_after: None }
    }

    pub fn not_found(message: impl Into<String>) -> Self {
        WebError::new(StatusCode::NOT_FOUND, message)
    }
}

impl From<HttpError> for WebError {
    fn from(e: HttpError) -> Self {
        WebError { retry_after: e.retry_after, ..WebError::new(e.status, e.message) }
    }
}

impl From<sqlx::Error> for WebError {
    fn from(e: sqlx::Error) -> Self {
        HttpError::from(e).into()
    }
}

#[derive(Debug, Template, WebTemplate)]
#[template(path = "error.html")]
struct ErrorPage {
    nav: Nav,
    status: u16,
    reason: &'static str,
    message: String,
}

impl IntoResponse for WebError {
    fn into_response(self) -> Response {
        let page = ErrorPage {
            nav: Nav::default(),
            status: self.status.as_u16(),
            reason: self.status.canonical_reason().unwrap_or("error"),
            message: self.message,
        };
        let mut response = (self.status, page).into_response();
        if let Some(seconds) = self.retry_after {
            response.headers_mut().insert(axum::http::header::RETRY_AFTER, seconds.into());
        }
        response
    }
}

/// Unknown paths: an HTML page, or the API's JSON error under /api/.
async fn not_found(uri: Uri) -> Response {
    if uri.path().starts_with("/api/") {
        HttpError::not_found(format!("there is no API route {}", uri.path())).into_response()
    } else {
        WebError::not_found("there is no such page").into_response()
    }
}

// ---- formatting ----

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or_else(|| NONE.to_owned(), fmt_num)
}

/// An average rank: two decimals at most (1, 1.5, 2.33).
fn fmt_rank(a: f64) -> String {
    let s = format!("{a:.2}");
    s.trim_end_matches('0').trim_end_matches('.').to_owned()
}

fn fmt_bytes(n: i64) -> String {
    const UNITS: [&str; 4] = ["KiB", "MiB", "GiB", "TiB"];
    if n < 1024 {
        return format!("{n} bytes");
    }
    let mut v = n as f64;
    let mut unit = "bytes";
    for u in UNITS {
        if v < 1024.0 {
            break;
        }
        v /= 1024.0;
        unit = u;
    }
    format!("{v:.1} {unit} ({n} bytes)")
}

/// Unix milliseconds as "YYYY-MM-DD HH:MM:SS UTC".
pub fn fmt_time(ms: i64) -> String {
    let secs = ms.div_euclid(1000);
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02} UTC", rem / 3600, rem / 60 % 60, rem % 60)
}

// ---- suites (the front page) ----

#[derive(Debug, Template, WebTemplate)]
#[template(path = "index.html")]
struct IndexPage {
    nav: Nav,
    suites: Vec<api::SuiteView>,
}

async fn index(State(state): Shared, viewer: Viewer) -> Result<IndexPage, WebError> {
    Ok(IndexPage { nav: Nav::from(&viewer), suites: api::suite_views(&state, viewer.id()).await? })
}

// ---- leaderboard ----

#[derive(Debug, Deserialize)]
struct MetricQuery {
    metric: Option<String>,
}

#[derive(Debug)]
struct MetricOption {
    key: &'static str,
    label: &'static str,
    selected: bool,
}

#[derive(Debug)]
struct CellView {
    value: String,
    rank: Option<usize>,
    /// With the time metrics, the other time beside it: normalised time beside
    /// seconds ("×0.52"), and seconds beside normalised time ("3.2 s").
    other: Option<String>,
}

#[derive(Debug)]
struct RowView {
    rank: String,
    method: String,
    submission_id: Option<i64>,
    /// The method's page (not for baselines, nor anonymous rows but to their owner).
    method_id: Option<i64>,
    anonymous: bool,
    /// Shown only to its owner (the viewer): not published yet.
    private: bool,
    baseline: bool,
    ground_truth: bool,
    average_rank: String,
    cells: Vec<CellView>,
    /// The hardware in short ("server" for the baselines), and its full text in a tooltip.
    hardware: String,
    hardware_full: String,
    reference_seconds: String,
    /// Its times were measured by the server running a module (a code submission, the WASI baseline).
    sandbox_timed: bool,
}

#[derive(Debug, Template, WebTemplate)]
#[template(path = "leaderboard.html")]
struct LeaderboardPage {
    nav: Nav,
    slug: String,
    name: String,
    description: String,
    metric: &'static Metric,
    /// Shown with the "solved" metric.
    solved_epsilon: String,
    metrics: Vec<MetricOption>,
    columns: Vec<ColumnView>,
    rows: Vec<RowView>,
    ranked_rows: usize,
    json_url: String,
    csv_url: String,
    /// Robustness suites only.
    robustness: Option<RobustnessView>,
    /// The submission quota, where the suite's truth is hidden ("3 per account in 72 hours").
    quota: Option<String>,
    /// A challenge suite (each participant has problems of their own).
    challenge: bool,
    /// What it takes when that is code too (in words).
    takes: Option<&'static str>,
}

/// A dataset column's heading.
#[derive(Debug)]
struct ColumnView {
    slug: String,
    /// A dataset's column (it links to its page); not a challenge's mean.
    dataset: bool,
    /// "deg 3.20": the average node degree (the paper asks for it beside every result).
    degree: Option<String>,
    noise: Option<String>,
}

/// The robustness plot and table of a robustness suite.
#[derive(Debug)]
struct RobustnessView {
    /// An SVG made by `plots` (rendered with `|safe`).
    plot: String,
    levels: Vec<LevelHead>,
    rows: Vec<RobustRow>,
}

/// A noise level's column heading: the level and how many datasets it has.
#[derive(Debug)]
struct LevelHead {
    noise: String,
    datasets: usize,
}

#[derive(Debug)]
struct RobustRow {
    rank: String,
    method: String,
    submission_id: i64,
    baseline: bool,
    auc: String,
    /// Per level: "2 / 3".
    cells: Vec<String>,
}

/// "Fraction solved vs noise level": one curve per entry, the baselines hollow.
fn robustness_plot(r: &Robustness) -> String {
    let chart = Chart::new(
        "Fraction solved vs noise level",
        Axis::linear("noise level (rotation sigma, rad)"),
        Axis::linear("fraction solved").with_range(0.0, 1.0),
    )
    .with_dodge(3.0)
    .with_secondary_label("hollow: baselines");
    r.curves
        .iter()
        .fold(chart, |chart, c| {
            let points = r.levels.iter().map(|l| l.noise_level).zip(c.fractions.iter().copied()).collect();
            chart.with_series(
                Series::line_points(c.method.clone(), points)
                    .with_key(c.submission_id.to_string())
                    .secondary(c.baseline),
            )
        })
        .render()
}

fn robustness_view(r: &Robustness) -> RobustnessView {
    RobustnessView {
        plot: robustness_plot(r),
        levels: r
            .levels
            .iter()
            .map(|l| LevelHead { noise: fmt_num(l.noise_level), datasets: l.dataset_ids.len() })
            .collect(),
        rows: r
            .curves
            .iter()
            .map(|c| RobustRow {
                rank: c.rank.map_or_else(|| NONE.to_owned(), |k| k.to_string()),
                method: c.method.clone(),
                submission_id: c.submission_id,
                baseline: c.baseline,
                auc: c.auc.map_or_else(|| NONE.to_owned(), |a| format!("{a:.3}")),
                cells: c.solved.iter().zip(&r.levels).map(|(k, l)| format!("{k} / {}", l.dataset_ids.len())).collect(),
            })
            .collect(),
    }
}

fn row_views(board: &Leaderboard) -> Vec<RowView> {
    board
        .rows
        .iter()
        .map(|r| RowView {
            rank: match (r.ground_truth, r.rank) {
                (true, _) => String::new(),
                (false, Some(k)) => k.to_string(),
                (false, None) => NONE.to_owned(),
            },
            method: r.method.clone(),
            submission_id: r.submission_id,
            method_id: None,
            anonymous: false,
            private: false,
            baseline: r.baseline,
            ground_truth: r.ground_truth,
            average_rank: r.average_rank.map_or_else(|| NONE.to_owned(), fmt_rank),
            cells: r
                .values
                .iter()
                .map(|(_, c)| CellView { value: fmt_opt(c.value), rank: c.rank, other: None })
                .collect(),
            hardware: String::new(),
            hardware_full: String::new(),
            reference_seconds: String::new(),
            sandbox_timed: false,
        })
        .collect()
}

/// How a companion value is written in a cell.
type ShowValue = fn(f64) -> String;

/// The other time metric of `key`, shown beside it in the cells.
fn companion_metric(key: &str) -> Option<(&'static Metric, ShowValue)> {
    fn normalised(v: f64) -> String {
        format!("×{}", fmt_num(v))
    }
    fn seconds(v: f64) -> String {
        format!("{} s", fmt_num(v))
    }
    match key {
        "seconds" => Some((metrics::ranked_metric("normalized_seconds")?, normalised)),
        "normalized_seconds" => Some((metrics::ranked_metric("seconds")?, seconds)),
        _ => None,
    }
}

/// Fills in what each row shows of its submission: its method's page, its
/// privacy, its hardware and its reference seconds (a baseline's: the
/// server's Gauss-Newton baseline on the first dataset, as the leaderboard uses).
fn add_listings(rows: &mut [RowView], listings: &HashMap<i64, super::Listing>) {
    for row in rows.iter_mut().filter(|r| !r.ground_truth) {
        let Some(l) = row.submission_id.and_then(|id| listings.get(&id)) else { continue };
        row.method_id = l.method_id;
        row.anonymous = l.anonymous;
        row.private = !l.public;
        row.reference_seconds = fmt_opt(l.reference_seconds);
        row.sandbox_timed = l.timed_by == TimedBy::Sandbox;
        if row.sandbox_timed {
            row.hardware = "server, WASI sandbox".to_owned();
            row.hardware_full =
                "timed by the scoring server, which ran the module in its sandbox on each dataset".to_owned();
        } else if l.baseline {
            row.hardware = "server".to_owned();
            row.hardware_full = "the scoring server (baselines run there)".to_owned();
        } else {
            let hw = l
                .hardware
                .as_deref()
                .map(|t| serde_json::from_str::<Value>(t).unwrap_or_else(|_| Value::String(t.to_owned())))
                .unwrap_or(Value::Null);
            row.hardware = hardware_short(&hw, 60).unwrap_or_else(|| "hardware not given".to_owned());
            row.hardware_full = hardware_short(&hw, 400).unwrap_or_default();
        }
    }
}

async fn suite_page(
    State(state): Shared,
    viewer: Viewer,
    Path(slug): Path<String>,
    query: Result<Query<MetricQuery>, QueryRejection>,
) -> Result<Response, WebError> {
    let Query(q) = query.map_err(|e| WebError::new(StatusCode::BAD_REQUEST, e.body_text()))?;
    let metric = pick_metric(q.metric.as_deref())?;
    // Anybody who is not signed in sees the same page: it is kept until the
    // database's revision moves (any process's change to what it shows).
    let cache_key = viewer.account.is_none().then(|| (slug.clone(), metric.key));
    let revision = match cache_key {
        Some(_) => state.pages.revision(&state.pool).await?,
        None => 0,
    };
    if let Some(key) = &cache_key
        && let Some(html) = state.pages.get(key, revision)
    {
        return Ok(axum::response::Html(html).into_response());
    }
    let suite = api::find_suite(&state, &slug).await?;
    let mut metrics = vec![metric];
    metrics.extend(companion_metric(metric.key).map(|(other, _)| other));
    let boards = super::load_boards(&state.pool, &suite, metrics, viewer.id()).await?;
    let page = LeaderboardPage::new(Nav::from(&viewer), suite, metric, boards)?;
    let Some(key) = cache_key else { return Ok(page.into_response()) };
    let html = page.render().map_err(|e| WebError::from(HttpError::internal(format!("rendering: {e}"))))?;
    let html = state.pages.put(key, revision, html);
    Ok(axum::response::Html(html).into_response())
}

impl LeaderboardPage {
    /// The page of a suite's boards, ranked by `metric` (first) and by its
    /// companion time metric (second, when it has one).
    fn new(nav: Nav, suite: db::Suite, metric: &'static Metric, boards: super::Boards) -> Result<Self, WebError> {
        let super::Boards { boards, robustness, listings, datasets } = boards;
        let mut boards = boards.into_iter();
        let board = boards.next().ok_or_else(|| WebError::new(StatusCode::INTERNAL_SERVER_ERROR, "no leaderboard"))?;
        let mut rows = row_views(&board);
        if let (Some((_, show)), Some(other_board)) = (companion_metric(metric.key), boards.next()) {
            // The same rows ranked by the other time: only its values are used.
            for (row, r) in rows.iter_mut().zip(&board.rows) {
                let Some(o) = other_board
                    .rows
                    .iter()
                    .find(|o| o.submission_id == r.submission_id && o.ground_truth == r.ground_truth)
                else {
                    continue;
                };
                for (cell, (slug, _)) in row.cells.iter_mut().zip(&r.values) {
                    cell.other = o.values.iter().find(|(s, _)| s == slug).and_then(|(_, c)| c.value).map(show);
                }
            }
        }
        add_listings(&mut rows, &listings);
        let columns = board
            .columns
            .iter()
            .map(|slug| {
                let d = datasets.iter().find(|d| &d.slug == slug);
                ColumnView {
                    slug: slug.clone(),
                    dataset: d.is_some(),
                    degree: d.map(|d| format!("deg {:.2}", d.avg_degree)),
                    noise: d.and_then(|d| d.noise_level).map(|n| format!("σ {}", fmt_num(n))),
                }
            })
            .collect();
        let quota = crate::submission::limits_submissions(&suite, &datasets)
            .then(|| format!("{} per account in {} hours", suite.quota_count, fmt_num(suite.quota_hours)));
        let takes = (suite.accepts != Accepts::Files).then(|| accepts_in_words(suite.accepts, suite.problems_hidden));
        Ok(LeaderboardPage {
            nav,
            takes,
            json_url: format!("/api/v1/suites/{}/leaderboard?metric={}", suite.slug, metric.key),
            csv_url: format!("/api/v1/suites/{}/leaderboard?metric={}&format=csv", suite.slug, metric.key),
            slug: suite.slug,
            name: suite.name,
            description: suite.description,
            metric,
            solved_epsilon: fmt_num(suite.solved_epsilon),
            metrics: metrics::ranked_metrics()
                .map(|m| MetricOption { key: m.key, label: m.label, selected: m.key == metric.key })
                .collect(),
            columns,
            ranked_rows: rows.iter().filter(|r| !r.ground_truth).count(),
            rows,
            robustness: robustness.map(|r| robustness_view(&r)),
            challenge: suite.kind == SuiteKind::Challenge,
            quota,
        })
    }
}

// ---- dataset ----

#[derive(Debug, Template, WebTemplate)]
#[template(path = "dataset.html")]
struct DatasetPage {
    nav: Nav,
    d: DatasetView,
    suite_name: String,
    avg_degree: String,
    chi2_initial: String,
    chi2_truth: String,
    chi2_optimum: String,
    /// chi2_optimum / chi2_truth, and 1 - 2/d beside it (the overfitting page).
    overfit_ratio: Option<String>,
    overfit_predicted: Option<String>,
    noise_level: Option<String>,
    bytes: String,
}

async fn dataset_page(State(state): Shared, viewer: Viewer, Path(slug): Path<String>) -> Result<DatasetPage, WebError> {
    let (d, s) = api::find_dataset(&state, viewer.id(), &slug).await?;
    Ok(DatasetPage::new(Nav::from(&viewer), &d, &s))
}

impl DatasetPage {
    fn new(nav: Nav, d: &model::Dataset, s: &db::Suite) -> Self {
        let d = DatasetView::new(d, s);
        DatasetPage {
            nav,
            suite_name: s.name.clone(),
            avg_degree: fmt_num(d.avg_degree),
            chi2_initial: fmt_num(d.chi2_initial),
            chi2_truth: fmt_opt(d.chi2_truth),
            chi2_optimum: fmt_opt(d.chi2_optimum),
            overfit_ratio: overfit_ratio(d.chi2_optimum, d.chi2_truth).map(fmt_num),
            overfit_predicted: predicted_overfit_ratio(d.avg_degree).map(fmt_num),
            noise_level: d.noise_level.map(fmt_num),
            bytes: fmt_bytes(d.problem_bytes),
            d,
        }
    }
}

/// What a suite takes (`db::Suite::accepts`), in words.
fn accepts_in_words(accepts: Accepts, problems_hidden: bool) -> &'static str {
    match (accepts, problems_hidden) {
        (Accepts::Code, true) => "code only (its problems are hidden)",
        (Accepts::Code, false) => "code only",
        (Accepts::Both, _) => "posteriors or code",
        (Accepts::Files, _) => "posteriors",
    }
}

// ---- submit form ----

#[derive(Debug, Default)]
struct FormValues {
    suite: String,
    /// "files" or "code".
    kind: String,
    method: String,
    description: String,
    paper_url: String,
    code_url: String,
    bibtex: String,
    hardware: String,
    parameters: String,
    reference_seconds: String,
    publish: bool,
    anonymous: bool,
    same_parameters: bool,
}

impl FormValues {
    /// The typed values of a read form (never the token or the file).
    fn from_fields(fields: &serde_json::Map<String, Value>) -> Self {
        let text = |key: &str| match fields.get(key) {
            Some(Value::String(s)) => s.clone(),
            Some(Value::Number(n)) => n.to_string(),
            _ => String::new(),
        };
        FormValues {
            suite: text("suite"),
            kind: text("kind"),
            method: text("method"),
            description: text("description"),
            paper_url: text("paper_url"),
            code_url: text("code_url"),
            bibtex: text("bibtex"),
            hardware: text("hardware"),
            parameters: text("parameters"),
            reference_seconds: text("reference_seconds"),
            publish: fields.get("publish") == Some(&Value::Bool(true)),
            anonymous: fields.get("anonymous") == Some(&Value::Bool(true)),
            same_parameters: fields.get("same_parameters") == Some(&Value::Bool(true)),
        }
    }
}

#[derive(Debug)]
struct SuiteChoice {
    slug: String,
    name: String,
    selected: bool,
    /// The archive entries the suite needs.
    files: Vec<String>,
    /// What it takes, in words.
    accepts: &'static str,
}

#[derive(Debug, Template, WebTemplate)]
#[template(path = "submit.html")]
struct SubmitPage {
    nav: Nav,
    suites: Vec<SuiteChoice>,
    values: FormValues,
    error: Option<String>,
}

#[derive(Debug, Deserialize)]
struct SubmitQuery {
    suite: Option<String>,
}

async fn submit_form_page(
    state: &AppState,
    nav: Nav,
    values: FormValues,
    error: Option<String>,
) -> Result<SubmitPage, WebError> {
    let suites = api::suite_views(state, nav.account_id).await?;
    Ok(SubmitPage::new(nav, suites, values, error))
}

impl SubmitPage {
    fn new(nav: Nav, suites: Vec<api::SuiteView>, values: FormValues, error: Option<String>) -> Self {
        let suites = suites
            .into_iter()
            .map(|s| SuiteChoice {
                selected: s.slug == values.suite,
                files: s.datasets.iter().map(|d| format!("{}.g2o", d.slug)).collect(),
                accepts: accepts_in_words(s.accepts, s.problems_hidden),
                slug: s.slug,
                name: s.name,
            })
            .collect();
        SubmitPage { nav, suites, values, error }
    }
}

async fn submit_page(
    State(state): Shared,
    viewer: Viewer,
    query: Result<Query<SubmitQuery>, QueryRejection>,
) -> Result<SubmitPage, WebError> {
    let Query(q) = query.map_err(|e| WebError::new(StatusCode::BAD_REQUEST, e.body_text()))?;
    let values = FormValues { suite: q.suite.unwrap_or_default(), ..FormValues::default() };
    submit_form_page(&state, Nav::from(&viewer), values, None).await
}

/// The form again, with the refusal and what the user typed.
async fn refused(state: &AppState, nav: Nav, error: HttpError, values: FormValues) -> Response {
    let (status, retry_after) = (error.status, error.retry_after);
    let error = WebError::from(error);
    match submit_form_page(state, nav, values, Some(error.message)).await {
        Ok(page) => {
            let mut response = (status, page).into_response();
            if let Some(seconds) = retry_after {
                response.headers_mut().insert(axum::http::header::RETRY_AFTER, seconds.into());
            }
            response
        }
        Err(e) => e.into_response(),
    }
}

/// Accepts the form's upload. The token also signs this browser in as its
/// account (unless it already is), so that the private result shows on the
/// page the browser is taken to.
async fn submit_upload(
    State(state): Shared,
    viewer: Viewer,
    headers: HeaderMap,
    multipart: Result<Multipart, MultipartRejection>,
) -> Response {
    let nav = || Nav::from(&viewer);
    let mp = match multipart {
        Ok(mp) => mp,
        Err(e) => {
            let e = HttpError::new(e.status(), format!("the form could not be read: {}", e.body_text()));
            return refused(&state, nav(), e, FormValues::default()).await;
        }
    };
    let uploader = super::Uploader::Form { viewer: &viewer, headers: &headers };
    let (form, caller) = match read_submission_form(&state, mp, uploader).await {
        Ok(read) => read,
        Err(r) => return refused(&state, nav(), r.error, FormValues::from_fields(&r.fields)).await,
    };
    let values = FormValues::from_fields(&form.fields);
    let outcome = super::submit_as(&state, &caller, form).await.map(|id| (id, caller));
    match outcome {
        Ok((id, caller)) => {
            let to = Redirect::to(&format!("/submissions/{id}"));
            if viewer.id() == Some(caller.account_id) {
                return to.into_response();
            }
            let how = session::SignIn { account_id: caller.account_id, token_id: caller.token_id, headers: &headers };
            match session::sign_in(&state, how).await {
                Ok(cookie) => ([(axum::http::header::SET_COOKIE, cookie)], to).into_response(),
                // The submission is in: only the convenience failed.
                Err(_) => to.into_response(),
            }
        }
        Err(e) => refused(&state, nav(), e, values).await,
    }
}

// ---- submission ----

/// The per-dataset score columns of a submission page: (JSON key, heading):
/// the metrics with a column, then the evaluator's version.
fn score_columns() -> impl Iterator<Item = (&'static str, &'static str)> {
    let scores = metrics::ALL.iter().filter_map(|m| Some((m.key, m.column?)));
    scores.chain([("evaluator_version", "evaluator")])
}

#[derive(Debug)]
struct ResultView {
    dataset: String,
    cells: Vec<String>,
}

/// A plot of a submission page: an SVG made by `plots` (rendered with `|safe`).
#[derive(Debug)]
struct PlotView {
    /// An anchor-friendly identifier ("chi2-linear").
    kind: &'static str,
    svg: String,
}

/// A dataset's per-step timing (the paper's Fig. 6).
#[derive(Debug)]
struct StepsView {
    steps: String,
    mean: String,
    max: String,
    p99: String,
    total: String,
    /// max / mean: how far the worst step is above the amortised cost.
    peak_ratio: String,
    plots: Vec<PlotView>,
    /// Markers on every step (up to [`STEP_MARKERS`] steps), else the line only.
    markers: bool,
}

/// A dataset's plots on a submission page.
#[derive(Debug)]
struct DatasetPlots {
    dataset: String,
    /// Snapshots in the trace.
    snapshots: usize,
    chi2_plots: Vec<PlotView>,
    mse_plots: Vec<PlotView>,
    /// "chi2 of the ground truth: 1234.5" (the reference line), when known.
    truth_line: Option<String>,
    steps: Option<StepsView>,
}

/// Steps up to which each step gets a marker (and its exact values in the SVG).
const STEP_MARKERS: usize = 2000;

fn finite(x: Option<f64>) -> Option<f64> {
    x.filter(|x| x.is_finite())
}

/// A number of a result's scores (`DatasetResult::scores`).
fn score_at(r: &DatasetResult, key: &str) -> Option<f64> {
    finite(r.scores.get(key).and_then(Value::as_f64))
}

/// (seconds, value) of every trace point that has the value.
fn trace_points(trace: &[TracePoint], value: fn(&TracePoint) -> Option<f64>) -> Vec<(f64, f64)> {
    trace.iter().filter_map(|p| Some((finite(Some(p.seconds))?, finite(value(p))?))).collect()
}

/// chi2 vs time, linear and log y, with the ground truth's (and the optimum's) chi2 as reference lines.
fn chi2_plots(
    method: &str,
    dataset: &str,
    points: &[(f64, f64)],
    truth: Option<f64>,
    optimum: Option<f64>,
) -> Vec<PlotView> {
    let chart = |kind: &'static str, y: Axis, title: String| {
        let mut c = Chart::new(title, Axis::linear("time (s)"), y)
            .with_series(Series::line_points(method.to_owned(), points.to_vec()).with_key(dataset.to_owned()));
        if let Some(t) = truth {
            c = c.with_ref_line(t, "chi2 of the ground truth");
        }
        // On the log axis only: on the linear one both lines sit near 0, one label over the other.
        if let Some(o) = optimum.filter(|_| kind == "chi2-log") {
            c = c.with_ref_line(o, "chi2 of the optimum");
        }
        PlotView { kind, svg: c.render() }
    };
    vec![
        chart("chi2-linear", Axis::linear("chi2"), format!("{dataset}: chi2 vs time")),
        chart("chi2-log", Axis::log10("chi2 (log)"), format!("{dataset}: chi2 vs time (log chi2)")),
    ]
}

/// MSE_xy vs time, linear and log y.
fn mse_plots(method: &str, dataset: &str, points: &[(f64, f64)]) -> Vec<PlotView> {
    let chart = |kind: &'static str, y: Axis, title: String| PlotView {
        kind,
        svg: Chart::new(title, Axis::linear("time (s)"), y)
            .with_series(Series::line_points(method.to_owned(), points.to_vec()).with_key(dataset.to_owned()))
            .render(),
    };
    vec![
        chart("mse-linear", Axis::linear("MSE xy (m²)"), format!("{dataset}: MSE xy vs time")),
        chart("mse-log", Axis::log10("MSE xy (m², log)"), format!("{dataset}: MSE xy vs time (log MSE)")),
    ]
}

/// The cost of each step against its index (the paper's Fig. 6), linear and log y.
fn step_plots(method: &str, dataset: &str, seconds: &[f64], markers: bool) -> Vec<PlotView> {
    let points: Vec<(f64, f64)> = seconds.iter().enumerate().map(|(i, &s)| (i as f64, s)).collect();
    let chart = |kind: &'static str, y: Axis, title: String| {
        let series = if markers {
            Series::line_points(method.to_owned(), points.clone())
        } else {
            Series::line(method.to_owned(), points.clone())
        };
        PlotView {
            kind,
            svg: Chart::new(title, Axis::linear("step"), y).with_series(series.with_key(dataset.to_owned())).render(),
        }
    };
    vec![
        chart("steps-linear", Axis::linear("seconds per step"), format!("{dataset}: time per step")),
        chart("steps-log", Axis::log10("seconds per step (log)"), format!("{dataset}: time per step (log)")),
    ]
}

fn steps_view(method: &str, dataset: &str, steps: &StepTiming) -> StepsView {
    let seconds: Vec<f64> =
        steps.seconds.as_array().map(|a| a.iter().filter_map(Value::as_f64).collect()).unwrap_or_default();
    let markers = seconds.len() <= STEP_MARKERS;
    let (mean, max) = (finite(Some(steps.mean_seconds)), finite(Some(steps.max_seconds)));
    StepsView {
        steps: steps.steps.to_string(),
        mean: fmt_opt(mean),
        max: fmt_opt(max),
        p99: fmt_opt(finite(Some(steps.p99_seconds))),
        total: fmt_opt(finite(Some(steps.total_seconds))),
        peak_ratio: match (mean, max) {
            (Some(m), Some(x)) if m > 0.0 => fmt_num(x / m),
            _ => NONE.to_owned(),
        },
        plots: if seconds.is_empty() { Vec::new() } else { step_plots(method, dataset, &seconds, markers) },
        markers,
    }
}

fn dataset_plots(method: &str, r: &DatasetResult) -> Option<DatasetPlots> {
    let dataset = r.dataset.clone();
    let trace = &r.trace;
    let chi2 = trace_points(trace, |p| p.chi2);
    let mse = trace_points(trace, |p| p.mse_xy);
    let truth = score_at(r, "chi2_truth");
    let steps = r.steps.as_ref().map(|s| steps_view(method, &dataset, s));
    let chi2_plots = if chi2.len() >= 2 {
        chi2_plots(method, &dataset, &chi2, truth, score_at(r, "chi2_optimum"))
    } else {
        Vec::new()
    };
    let mse_plots = if mse.len() >= 2 { mse_plots(method, &dataset, &mse) } else { Vec::new() };
    if chi2_plots.is_empty() && mse_plots.is_empty() && steps.is_none() {
        return None;
    }
    Some(DatasetPlots {
        truth_line: truth.filter(|_| !chi2_plots.is_empty()).map(fmt_num),
        snapshots: trace.len(),
        dataset,
        chi2_plots,
        mse_plots,
        steps,
    })
}

/// A submission's hardware, in short: "CPU model, N cores" from the JSON the
/// `submit` command attaches, or the text as given (cut to `max` characters).
fn hardware_short(v: &Value, max: usize) -> Option<String> {
    let s = match v {
        Value::Object(m) => {
            let cpu = m.get("cpu").and_then(Value::as_str).map(str::trim).filter(|c| !c.is_empty());
            let cores = m.get("cores").and_then(Value::as_u64).map(|c| format!("{c} cores"));
            let parts: Vec<String> = cpu.map(str::to_owned).into_iter().chain(cores).collect();
            if parts.is_empty() { serde_json::to_string(v).ok()? } else { parts.join(", ") }
        }
        Value::String(s) if !s.trim().is_empty() => s.trim().to_owned(),
        Value::Null | Value::String(_) => return None,
        other => other.to_string(),
    };
    Some(match s.char_indices().nth(max) {
        Some((i, _)) => format!("{}…", &s[..i]),
        None => s,
    })
}

/// Every field of the hardware JSON, as (key, value) for a small table; a text as one row.
fn hardware_details(v: &Value) -> Vec<(String, String)> {
    match v {
        Value::Object(m) => m
            .iter()
            .map(|(k, v)| {
                (
                    k.clone(),
                    match v {
                        Value::String(s) => s.clone(),
                        other => other.to_string(),
                    },
                )
            })
            .collect(),
        Value::Null => Vec::new(),
        Value::String(s) if s.trim().is_empty() => Vec::new(),
        Value::String(s) => vec![("description".to_owned(), s.clone())],
        other => vec![("description".to_owned(), other.to_string())],
    }
}

#[derive(Debug, Template, WebTemplate)]
#[template(path = "submission.html")]
struct SubmissionPage {
    id: i64,
    suite: String,
    method: String,
    baseline: bool,
    description: String,
    paper_url: Option<String>,
    code_url: Option<String>,
    status: String,
    pending: bool,
    error: Option<String>,
    created_at: Option<String>,
    finished_at: Option<String>,
    headings: Vec<&'static str>,
    results: Vec<ResultView>,
    /// The hardware, in short ("server" for a baseline).
    hardware: Option<String>,
    hardware_details: Vec<(String, String)>,
    reference_seconds: Option<String>,
    /// Where the reference seconds come from.
    reference_note: &'static str,
    plots: Vec<DatasetPlots>,
    /// Posteriors over the public truth of training datasets.
    maps: Vec<MapView>,
    nav: Nav,
    /// The method's page (none for a baseline, or an anonymous submission but to its owner).
    method_id: Option<i64>,
    /// The owning account's name, unless anonymous (to anybody but the owner).
    owner: Option<String>,
    bibtex: Option<String>,
    anonymous: bool,
    /// The owner asked for it to be public.
    published: bool,
    /// Everybody sees it (published and scored).
    public: bool,
    /// The viewer owns it: the page shows the publish and withdraw forms.
    yours: bool,
    /// Scored but left off the leaderboard, and why.
    unranked_because: Option<String>,
    /// The server ran a module and measured the times (a code submission, the WASI baseline).
    sandbox_timed: bool,
    /// The module's run on each dataset.
    runs: Vec<RunView>,
}

/// One run of a module, as the submission page shows it.
#[derive(Debug)]
struct RunView {
    dataset: String,
    seconds: String,
    error: Option<String>,
    log: Option<String>,
}

/// A link target only if it is a plain web URL (the intake checks this too).
fn web_url(url: Option<&str>) -> Option<String> {
    url.filter(|u| u.starts_with("https://") || u.starts_with("http://")).map(str::to_owned)
}

/// A cell of a result's row: its own fields (solved, seconds), or one of its scores.
fn score_cell(r: &DatasetResult, key: &str) -> String {
    let yes_no = |b: bool| if b { "yes" } else { "no" }.to_owned();
    match key {
        "solved" => r.solved.map_or_else(|| NONE.to_owned(), yes_no),
        "seconds" => fmt_opt(finite(r.seconds)),
        _ => match r.scores.get(key) {
            Some(Value::Bool(b)) => yes_no(*b),
            Some(Value::String(s)) => s.clone(),
            Some(v) => fmt_opt(v.as_f64()),
            None => NONE.to_owned(),
        },
    }
}

impl SubmissionPage {
    /// The page of the API's answer for a submission; `server_reference` is the
    /// reference seconds of a baseline (the server's Gauss-Newton baseline on
    /// the suite's first dataset, as on the leaderboard).
    ///
    /// A module's times (`timed_by` "sandbox") divide by the WASI reference
    /// solver's on the same dataset instead: `sandbox_reference`, by slug.
    fn from_view(v: &SubmissionView, server_reference: Option<f64>, sandbox_reference: &HashMap<String, f64>) -> Self {
        let baseline = v.baseline;
        let sandbox_timed = v.timed_by == TimedBy::Sandbox;
        let reference = finite(v.reference_seconds).or(if baseline { server_reference } else { None });
        let results = v
            .results
            .iter()
            .map(|r| {
                let mut cells: Vec<String> = score_columns().map(|(key, _)| score_cell(r, key)).collect();
                let reference = match sandbox_timed {
                    true => sandbox_reference.get(&r.dataset).copied(),
                    false => reference,
                };
                let normalised = match (finite(r.seconds), reference) {
                    (Some(s), Some(rs)) if rs > 0.0 => Some(s / rs),
                    _ => None,
                };
                cells.push(fmt_opt(normalised));
                ResultView { dataset: r.dataset.clone(), cells }
            })
            .collect();
        let mut headings: Vec<&'static str> = score_columns().map(|(_, h)| h).collect();
        headings.push("normalised time");
        let runs = v
            .runs
            .iter()
            .map(|r| RunView {
                dataset: r.dataset.clone(),
                seconds: fmt_opt(finite(Some(r.seconds))),
                error: r.error.clone(),
                log: r.log.clone().filter(|l| !l.is_empty()),
            })
            .collect();
        SubmissionPage {
            hardware: if baseline || sandbox_timed {
                Some("server (the scoring machine)".to_owned())
            } else {
                hardware_short(&v.hardware, 120)
            },
            hardware_details: if baseline || sandbox_timed { Vec::new() } else { hardware_details(&v.hardware) },
            reference_seconds: if sandbox_timed { None } else { reference.map(fmt_num) },
            reference_note: if baseline && finite(v.reference_seconds).is_none() {
                "the server's Gauss-Newton baseline on the suite's first dataset"
            } else {
                "mapbench solve --reference on the suite's first dataset, on the submitter's machine"
            },
            sandbox_timed,
            runs,
            plots: v.results.iter().filter_map(|r| dataset_plots(&v.method, r)).collect(),
            maps: Vec::new(),
            nav: Nav::default(),
            method_id: v.method_id,
            owner: v.owner.clone(),
            bibtex: v.bibtex.clone(),
            anonymous: v.anonymous,
            published: v.published,
            public: v.public,
            yours: v.yours,
            unranked_because: v.unranked_because.clone(),
            method: v.method.clone(),
            baseline,
            results,
            headings,
            id: v.id,
            suite: v.suite.clone(),
            description: v.description.clone(),
            paper_url: web_url(v.paper_url.as_deref()),
            code_url: web_url(v.code_url.as_deref()),
            pending: !v.status.finished(),
            status: v.status.as_str().to_owned(),
            error: v.error.clone().filter(|e| !e.is_empty()),
            created_at: Some(fmt_time(v.created_at)),
            finished_at: v.finished_at.map(fmt_time),
        }
    }
}

/// What a suite's times divide by, loaded once: its baseline rows' reference
/// seconds (`http::baseline_reference_seconds`), and the WASI row's seconds on
/// each dataset by slug (`http::sandbox_reference_seconds`).
async fn reference_seconds(
    pool: &db::Pool,
    suite_slug: &str,
) -> Result<(Option<f64>, HashMap<String, f64>), sqlx::Error> {
    let mut conn = pool.acquire().await?;
    let Some(suite) = db::suite_by_slug(&mut conn, suite_slug).await? else { return Ok((None, HashMap::new())) };
    let datasets = db::datasets_of_suite(&mut conn, suite.id).await?;
    // Only the baselines matter here: no viewer's private rows are needed.
    let submissions = db::ranked_submissions(&mut conn, suite.id, None).await?;
    let evaluations = db::evaluations_of_suite(&mut conn, suite.id).await?;
    let server = super::baseline_reference_seconds(&datasets, &submissions, &evaluations);
    let by_id = super::sandbox_reference_seconds(&submissions, &evaluations);
    let sandbox = datasets.into_iter().filter_map(|d| Some((d.slug, *by_id.get(&d.id)?))).collect();
    Ok((server, sandbox))
}

async fn submission_page(
    State(state): Shared,
    viewer: Viewer,
    Path(id): Path<String>,
) -> Result<SubmissionPage, WebError> {
    let id = api::submission_id(&id)?;
    let v = api::submission_json(&state, &viewer, id).await?;
    let (server_reference, sandbox_reference) = match v.baseline || v.timed_by == TimedBy::Sandbox {
        true => reference_seconds(&state.pool, &v.suite).await?,
        false => (None, HashMap::new()),
    };
    // A map for each result the answer shows (its rules say which).
    let shown: Vec<String> = v.results.iter().map(|r| r.dataset.clone()).collect();
    let maps = map_views(&state, id, &v.suite, &shown).await?;
    // Rendering the plots (every trace point and step) is CPU work: off the executor.
    let mut page =
        tokio::task::spawn_blocking(move || SubmissionPage::from_view(&v, server_reference, &sandbox_reference))
            .await
            .map_err(|e| {
                WebError::new(StatusCode::INTERNAL_SERVER_ERROR, format!("rendering ended abnormally: {e}"))
            })?;
    page.maps = maps;
    page.nav = Nav::from(&viewer);
    Ok(page)
}

/// What a map is drawn against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum MapKind {
    /// Aligned onto the ground truth of a training dataset (it is public).
    Truth,
    /// Aligned onto the optimum of a dataset that has no ground truth.
    Optimum,
    /// As submitted, coloured by each vertex's share of chi2: the truth of
    /// this dataset is hidden, and a map aligned onto it (or coloured by its
    /// per-vertex errors) would reveal it.
    Residuals,
}

/// A submission's map of one dataset.
#[derive(Debug)]
struct MapView {
    dataset: String,
    svg: String,
    spatial: bool,
    kind: MapKind,
}

impl MapView {
    /// The template's switch (askama compares strings more simply than enums).
    fn kind_key(&self) -> &'static str {
        match self.kind {
            MapKind::Truth => "truth",
            MapKind::Optimum => "optimum",
            MapKind::Residuals => "residuals",
        }
    }
}

/// The maps of a submission, one per dataset: over the truth where it is
/// public, over the optimum where there is no truth, and by the map's own
/// residuals where the truth is hidden.
async fn map_views(
    state: &AppState,
    submission_id: i64,
    suite_slug: &str,
    shown: &[String],
) -> Result<Vec<MapView>, WebError> {
    let mut conn = state.pool.acquire().await?;
    let Some(suite) = db::suite_by_slug(&mut conn, suite_slug).await? else { return Ok(Vec::new()) };
    if suite.problems_hidden {
        // A map draws the problem's shape: none where the problems are hidden.
        return Ok(Vec::new());
    }
    let mut datasets = db::datasets_of_suite(&mut conn, suite.id).await?;
    datasets.retain(|d| shown.contains(&d.slug));
    let posteriors = db::posteriors(&mut conn, submission_id).await?;
    drop(conn);
    let paths = state.paths.clone();
    // Parsing and aligning are CPU work: off the executor.
    tokio::task::spawn_blocking(move || {
        datasets
            .iter()
            .filter_map(|d| {
                let p = posteriors.iter().find(|p| p.dataset_id == d.id)?;
                map_view(&paths, d, &p.content)
            })
            .collect()
    })
    .await
    .map_err(|e| WebError::new(StatusCode::INTERNAL_SERVER_ERROR, format!("rendering ended abnormally: {e}")))
}

/// One dataset's map, or none when a file is missing or does not read (the
/// scores say what went wrong; a map is an extra).
fn map_view(paths: &crate::config::Paths, d: &model::Dataset, posterior: &[u8]) -> Option<MapView> {
    use crate::truth::{Hidden, read};
    use mapbench_evaluator::Named;
    use mapbench_evaluator::evaluation::{aligned_map, residual_map};
    let name = format!("{}.g2o", d.slug);
    let problem =
        crate::files::read_problem(&paths.problem(&d.problem_file), Some(mapbench_evaluator::Format::G2o)).ok()?;
    let estimate = mapbench_evaluator::read_estimate(&name, posterior, None).ok()?;
    let posterior = Named { name: &name, estimate: &estimate };
    let (kind, svg) = if d.training && d.has_truth {
        let truth = read(paths, &d.slug, Hidden::Truth).ok()??;
        let map = aligned_map(&problem, posterior, Named { name: "truth", estimate: &truth }).ok()?;
        (MapKind::Truth, aligned_chart(&d.slug, &map, "ground truth"))
    } else if !d.has_truth {
        let optimum = read(paths, &d.slug, Hidden::Optimum).ok()??;
        let map = aligned_map(&problem, posterior, Named { name: "optimum", estimate: &optimum }).ok()?;
        (MapKind::Optimum, aligned_chart(&d.slug, &map, "optimum"))
    } else {
        (MapKind::Residuals, residual_chart(&d.slug, &residual_map(&problem, posterior).ok()?))
    };
    Some(MapView { dataset: d.slug.clone(), svg, spatial: d.dim == 3, kind })
}

/// The median and the 90th percentile of `values` (nearest rank): the edges
/// of a map's three colours.
fn colour_bins(mut values: Vec<f64>) -> (f64, f64) {
    values.sort_by(f64::total_cmp);
    let at = |q: f64| values.get(((values.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(0.0);
    (at(0.5), at(0.9))
}

/// Three series of (x, y) by `value`: up to the median, up to the 90th percentile, beyond.
fn binned_series(points: &[((f64, f64), f64)], what: &str, unit: &str) -> [Series; 3] {
    let (median, p90) = colour_bins(points.iter().map(|(_, v)| *v).collect());
    let bin = |keep: &dyn Fn(f64) -> bool| -> Vec<(f64, f64)> {
        points.iter().filter(|(_, v)| keep(*v)).map(|(xy, _)| *xy).collect()
    };
    [
        Series::points(format!("{what} <= {}{unit} (median)", fmt_num(median)), bin(&|e| e <= median)).with_key("near"),
        Series::points(format!("{what} <= {}{unit} (90th pct)", fmt_num(p90)), bin(&|e| e > median && e <= p90))
            .with_key("mid"),
        Series::points(format!("{what} > {}{unit}", fmt_num(p90)), bin(&|e| e > p90)).with_key("far"),
    ]
}

/// The posterior's vertices over the reference's (hollow), in three colours
/// by position error; x-y (a top view in 3D).
fn aligned_chart(slug: &str, map: &[mapbench_evaluator::accuracy::AlignedVertex], reference: &str) -> String {
    let reference_xy: Vec<(f64, f64)> = map.iter().map(|v| (v.reference[0], v.reference[1])).collect();
    let estimate: Vec<((f64, f64), f64)> = map.iter().map(|v| ((v.estimate[0], v.estimate[1]), v.error)).collect();
    let all: Vec<(f64, f64)> = reference_xy.iter().copied().chain(estimate.iter().map(|(xy, _)| *xy)).collect();
    let ((x0, x1), (y0, y1)) = map_ranges(&all);
    let mut chart = Chart::new(
        format!("{slug}: the posterior aligned onto the {reference}"),
        Axis::linear("x (m)").with_range(x0, x1),
        Axis::linear("y (m)").with_range(y0, y1),
    )
    .with_series(Series::points(reference, reference_xy).with_key("reference").secondary(true));
    for series in binned_series(&estimate, "error", " m") {
        chart = chart.with_series(series);
    }
    chart.render()
}

/// The posterior as submitted, in three colours by each vertex's share of chi2; x-y (a top view in 3D).
fn residual_chart(slug: &str, map: &[mapbench_evaluator::evaluation::ResidualVertex]) -> String {
    let points: Vec<((f64, f64), f64)> = map.iter().map(|v| ((v.position[0], v.position[1]), v.chi2)).collect();
    let all: Vec<(f64, f64)> = points.iter().map(|(xy, _)| *xy).collect();
    let ((x0, x1), (y0, y1)) = map_ranges(&all);
    let mut chart = Chart::new(
        format!("{slug}: the posterior by its share of chi2"),
        Axis::linear("x (m)").with_range(x0, x1),
        Axis::linear("y (m)").with_range(y0, y1),
    );
    for series in binned_series(&points, "chi2 share", "") {
        chart = chart.with_series(series);
    }
    chart.render()
}

// ---- overfitting ----

#[derive(Debug)]
struct OverfitRow {
    suite: String,
    suite_slug: String,
    slug: String,
    degree: String,
    chi2_truth: String,
    chi2_optimum: String,
    ratio: String,
    predicted: String,
}

#[derive(Debug, Template, WebTemplate)]
#[template(path = "overfitting.html")]
struct OverfittingPage {
    nav: Nav,
    /// An SVG made by `plots` (rendered with `|safe`).
    plot: String,
    rows: Vec<OverfitRow>,
    /// Datasets left out: no ground truth, or no optimum yet.
    left_out: usize,
}

/// The paper's Fig. 5: chi2_optimum / chi2_truth against the average node
/// degree, a point per dataset (a series per suite), and the curve 1 - 2/d.
fn overfitting_plot(points: &[(&model::Dataset, f64)], suites: &[db::Suite]) -> String {
    let mut chart = Chart::new(
        "Overfitting: chi2 of the optimum / chi2 of the ground truth",
        Axis::linear("average node degree d = 2 × edges / vertices"),
        Axis::linear("chi2 optimum / chi2 truth"),
    );
    for s in suites {
        let mine: Vec<&(&model::Dataset, f64)> = points.iter().filter(|(d, _)| d.suite_id == s.id).collect();
        if mine.is_empty() {
            continue;
        }
        chart = chart.with_series(
            Series::points(s.name.clone(), mine.iter().map(|(d, r)| (d.avg_degree, *r)).collect())
                .with_labels(mine.iter().map(|(d, _)| d.slug.clone()).collect())
                .with_key(s.slug.clone()),
        );
    }
    let max_degree = points.iter().map(|(d, _)| d.avg_degree).fold(f64::NAN, f64::max);
    if max_degree > 2.0 {
        const SAMPLES: usize = 120;
        let curve = (0..=SAMPLES)
            .filter_map(|i| {
                let d = 2.0 + (max_degree - 2.0) * i as f64 / SAMPLES as f64;
                predicted_overfit_ratio(d).map(|r| (d, r))
            })
            .collect();
        chart = chart.with_series(Series::line("1 − 2/d (prediction)", curve).with_key("prediction"));
    }
    chart.with_ref_line(1.0, "ground truth (ratio 1)").render()
}

async fn overfitting_page(State(state): Shared, viewer: Viewer) -> Result<OverfittingPage, WebError> {
    let suites = db::suites(&state.pool).await?;
    let mut datasets = db::all_datasets(&state.pool).await?;
    // The page is the same for everybody: challenge instances are their participants' own.
    datasets.retain(|d| d.visible_to(None));
    Ok(OverfittingPage::new(Nav::from(&viewer), &suites, &datasets))
}

impl OverfittingPage {
    fn new(nav: Nav, suites: &[db::Suite], datasets: &[model::Dataset]) -> Self {
        let points: Vec<(&model::Dataset, f64)> = datasets
            .iter()
            .filter_map(|d| overfit_ratio(d.chi2_optimum, d.chi2_truth).map(|r| (d, r)))
            .filter(|(d, _)| d.avg_degree.is_finite())
            .collect();
        let suite_of = |id: i64| suites.iter().find(|s| s.id == id);
        let rows = points
            .iter()
            .map(|(d, r)| OverfitRow {
                suite: suite_of(d.suite_id).map(|s| s.name.clone()).unwrap_or_default(),
                suite_slug: suite_of(d.suite_id).map(|s| s.slug.clone()).unwrap_or_default(),
                slug: d.slug.clone(),
                degree: fmt_num(d.avg_degree),
                chi2_truth: fmt_opt(d.chi2_truth),
                chi2_optimum: fmt_opt(d.chi2_optimum),
                ratio: fmt_num(*r),
                predicted: fmt_opt(predicted_overfit_ratio(d.avg_degree)),
            })
            .collect();
        OverfittingPage { nav, plot: overfitting_plot(&points, suites), rows, left_out: datasets.len() - points.len() }
    }
}

// ---- metrics ----

#[derive(Debug, Template, WebTemplate)]
#[template(path = "metrics.html")]
struct MetricsPage {
    nav: Nav,
    metrics: Vec<&'static Metric>,
    default_metric: &'static str,
    tie_tolerance: String,
    /// The chi2 anomaly (the paper's Fig. 3), computed once per process.
    anomaly: Option<&'static Anomaly>,
}

/// One map of the chi2 anomaly and its scores against the ground truth.
#[derive(Debug)]
struct AnomalyMap {
    /// "truth", "optimum" or "stretched".
    key: &'static str,
    name: &'static str,
    chi2: f64,
    mse_xy: f64,
    mse_theta: f64,
    chi2_text: String,
    mse_xy_text: String,
    mse_theta_text: String,
}

/// The paper's Fig. 3, live: a generated sparse Manhattan world, its ground
/// truth, its chi2 optimum, and the optimum stretched along x until its chi2
/// is 90 % of the truth's: lower chi2 than the truth, yet by far the larger MSE.
#[derive(Debug)]
struct Anomaly {
    poses: usize,
    edges: usize,
    avg_degree: String,
    seed: u64,
    /// The stretch, in per cent.
    stretch: String,
    maps: Vec<AnomalyMap>,
    /// SVGs made by `plots` (rendered with `|safe`): the truth, and the stretched map over it.
    plots: Vec<String>,
    chi2_ratio: String,
    mse_ratio: String,
}

/// Axis ranges holding every point, with the plot area's aspect ratio (so that a metre is as long on both axes).
fn map_ranges(points: &[(f64, f64)]) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in points {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    let pad = 0.5;
    let (mut x0, mut x1, mut y0, mut y1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);
    // The plot area of an 800 x 400 chart with a legend: about 456 x 290 pixels inside the insets.
    let aspect = 456.0 / 290.0;
    let (w, h) = (x1 - x0, y1 - y0);
    if w / h < aspect {
        let grow = (h * aspect - w) / 2.0;
        (x0, x1) = (x0 - grow, x1 + grow);
    } else {
        let grow = (w / aspect - h) / 2.0;
        (y0, y1) = (y0 - grow, y1 + grow);
    }
    ((x0, x1), (y0, y1))
}

/// The page's view of the evaluator's anomaly (`studies::chi2_anomaly`):
/// the numbers formatted, the two maps drawn.
fn compute_anomaly() -> Option<Anomaly> {
    use mapbench_evaluator::studies::{AnomalyStudy, MapScores, chi2_anomaly};
    let a = chi2_anomaly(&AnomalyStudy::default())
        .inspect_err(|e| tracing::error!(error = %e, "the chi2 anomaly of /metrics"))
        .ok()?;
    let map = |key, name, s: MapScores| AnomalyMap {
        key,
        name,
        chi2: s.chi2,
        mse_xy: s.mse_xy,
        mse_theta: s.mse_theta,
        chi2_text: fmt_num(s.chi2),
        mse_xy_text: fmt_num(s.mse_xy),
        mse_theta_text: fmt_num(s.mse_theta),
    };
    let truth_xy: Vec<(f64, f64)> = a.truth_xy.iter().map(|&[x, y]| (x, y)).collect();
    let stretched_xy: Vec<(f64, f64)> = a.stretched_xy.iter().map(|&[x, y]| (x, y)).collect();
    let all: Vec<(f64, f64)> = truth_xy.iter().chain(&stretched_xy).copied().collect();
    let ((x0, x1), (y0, y1)) = map_ranges(&all);
    let axes = || (Axis::linear("x (m)").with_range(x0, x1), Axis::linear("y (m)").with_range(y0, y1));
    let (ax, ay) = axes();
    let truth_plot = Chart::new(format!("A: the ground truth (chi2 {}, MSE xy 0)", fmt_num(a.truth.chi2)), ax, ay)
        .with_series(Series::line_points("ground truth", truth_xy.clone()).with_key("truth"))
        .render();
    let (ax, ay) = axes();
    let title = format!("B: lower chi2 ({}), MSE xy {}", fmt_num(a.stretched.chi2), fmt_num(a.stretched.mse_xy));
    let stretched_plot = Chart::new(title, ax, ay)
        .with_series(Series::points("ground truth", truth_xy).with_key("truth").secondary(true))
        .with_series(Series::line_points("map B (lower chi2)", stretched_xy).with_key("stretched"))
        .render();
    Some(Anomaly {
        poses: a.poses,
        edges: a.edges,
        avg_degree: fmt_num(2.0 * a.edges as f64 / a.poses.max(1) as f64),
        seed: a.seed,
        stretch: format!("{:.1}", a.stretch * 100.0),
        chi2_ratio: fmt_num(a.stretched.chi2 / a.truth.chi2),
        mse_ratio: fmt_num(a.stretched.mse_xy / a.optimum.mse_xy),
        maps: vec![
            map("truth", "A: the ground truth", a.truth),
            map("stretched", "B: the optimum, stretched along x", a.stretched),
            map("optimum", "the chi2 optimum (Gauss-Newton)", a.optimum),
        ],
        plots: vec![truth_plot, stretched_plot],
    })
}

static ANOMALY: std::sync::OnceLock<Option<Anomaly>> = std::sync::OnceLock::new();

async fn metrics_page(viewer: Viewer) -> MetricsPage {
    // Generating and solving the problem is CPU work: off the executor, once per process.
    let anomaly = match ANOMALY.get() {
        Some(a) => a.as_ref(),
        None => tokio::task::spawn_blocking(|| ANOMALY.get_or_init(compute_anomaly).as_ref()).await.ok().flatten(),
    };
    MetricsPage {
        nav: Nav::from(&viewer),
        metrics: metrics::ranked_metrics().collect(),
        default_metric: metrics::default_metric().key,
        tie_tolerance: format!("{TIE_TOLERANCE:e}"),
        anomaly,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_are_utc() {
        assert_eq!(fmt_time(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(fmt_time(1_700_000_000_123), "2023-11-14 22:13:20 UTC");
        assert_eq!(fmt_time(951_782_400_000), "2000-02-29 00:00:00 UTC");
    }

    #[test]
    fn average_ranks_have_two_decimals_at_most() {
        assert_eq!(fmt_rank(1.0), "1");
        assert_eq!(fmt_rank(1.5), "1.5");
        assert_eq!(fmt_rank(7.0 / 3.0), "2.33");
        assert_eq!(fmt_rank(10.0), "10");
    }

    #[test]
    fn bytes_are_readable() {
        assert_eq!(fmt_bytes(12), "12 bytes");
        assert_eq!(fmt_bytes(2048), "2.0 KiB (2048 bytes)");
    }

    #[test]
    fn server_errors_hide_their_detail() {
        let e = WebError::new(StatusCode::INTERNAL_SERVER_ERROR, "database: disk I/O error at /secret/path");
        assert_eq!(e.message, "internal server error");
    }
}
