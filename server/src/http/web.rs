//! The web pages (askama templates in templates/, one stylesheet in static/).
//!
//! Plain HTML that reads without JavaScript. Handlers turn the database rows
//! and the API's views into small view structs with the numbers already
//! formatted, so the templates only lay them out. Templates escape every
//! value; the one exception is the SVG of a plot, made by `crate::plots`,
//! which escapes every text it writes itself (see that module): a field
//! rendered with `|safe` holds such an SVG and nothing else.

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
use super::{AppState, HttpError, bearer, load_leaderboard, pick_metric, read_submission_form, submit};
use crate::db;
use crate::leaderboard::{self, Entry, Leaderboard, METRICS, Metric, Robustness, Score, TIE_TOLERANCE};
use crate::plots::{Axis, Chart, Series};

type Shared = State<Arc<AppState>>;

pub fn routes() -> Router<Arc<AppState>> {
    Router::new()
        .route("/", get(index))
        .route("/suites/{slug}", get(suite_page))
        .route("/datasets/{slug}", get(dataset_page))
        .route("/submit", get(submit_page).post(submit_upload))
        .route("/submissions/{id}", get(submission_page))
        .route("/metrics", get(metrics_page))
        .route("/overfitting", get(overfitting_page))
        .fallback(not_found)
}

// ---- errors ----

/// An error shown as an HTML page with its status. Server-side failures show
/// only "internal server error" (the detail was logged where it happened).
#[derive(Debug)]
pub struct WebError {
    pub status: StatusCode,
    pub message: String,
}

impl WebError {
    pub fn new(status: StatusCode, message: impl Into<String>) -> Self {
        let message = if status.is_server_error() { "internal server error".to_owned() } else { message.into() };
        WebError { status, message }
    }

    pub fn not_found(message: impl Into<String>) -> Self {
        WebError::new(StatusCode::NOT_FOUND, message)
    }
}

impl From<HttpError> for WebError {
    fn from(e: HttpError) -> Self {
        WebError::new(e.status, e.message)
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
    status: u16,
    reason: &'static str,
    message: String,
}

impl IntoResponse for WebError {
    fn into_response(self) -> Response {
        let page = ErrorPage {
            status: self.status.as_u16(),
            reason: self.status.canonical_reason().unwrap_or("error"),
            message: self.message,
        };
        (self.status, page).into_response()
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

const NONE: &str = "—";

/// A number with 6 significant digits, plainly written where that is short
/// (1e-4 <= |v| < 1e6) and in scientific notation otherwise.
pub fn fmt_num(v: f64) -> String {
    if !v.is_finite() {
        return NONE.to_owned();
    }
    if v == 0.0 {
        return "0".to_owned();
    }
    let a = v.abs();
    if (1e-4..1e6).contains(&a) {
        // Digits after the point for 6 significant digits.
        let exponent = a.log10().floor() as i32;
        let decimals = (5 - exponent).max(0) as usize;
        let s = format!("{v:.decimals$}");
        let s = if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_owned() } else { s };
        // Rounding can carry to 1e6 (999999.7): fall through to scientific then.
        if s.trim_start_matches('-').split('.').next().is_some_and(|int| int.len() <= 6) {
            return s;
        }
    }
    let s = format!("{v:.5e}");
    match s.split_once('e') {
        Some((mantissa, exp)) => {
            let mantissa =
                if mantissa.contains('.') { mantissa.trim_end_matches('0').trim_end_matches('.') } else { mantissa };
            format!("{mantissa}e{exp}")
        }
        None => s,
    }
}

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
fn fmt_time(ms: i64) -> String {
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
    suites: Vec<api::SuiteView>,
}

async fn index(State(state): Shared) -> Result<IndexPage, WebError> {
    Ok(IndexPage { suites: api::suite_views(&state).await? })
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
}

#[derive(Debug)]
struct RowView {
    rank: String,
    method: String,
    submission_id: Option<i64>,
    baseline: bool,
    ground_truth: bool,
    average_rank: String,
    cells: Vec<CellView>,
}

#[derive(Debug, Template, WebTemplate)]
#[template(path = "leaderboard.html")]
struct LeaderboardPage {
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
}

/// A dataset column's heading.
#[derive(Debug)]
struct ColumnView {
    slug: String,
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

/// A robustness suite's curves (`None` for other suites), from the same rows
/// as its leaderboard: the submissions that are done, and the baselines, with
/// their evaluations. The API's leaderboard publishes them too.
pub(crate) async fn load_robustness(
    pool: &sqlx::SqlitePool,
    suite: &db::Suite,
) -> Result<Option<Robustness>, sqlx::Error> {
    if suite.kind != "robustness" {
        return Ok(None);
    }
    let mut conn = pool.acquire().await?;
    let datasets = db::datasets_of_suite(&mut conn, suite.id).await?;
    let submissions = db::ranked_submissions(&mut conn, suite.id).await?;
    let evaluations = db::evaluations_of_suite(&mut conn, suite.id).await?;
    drop(conn);
    let mut scores: std::collections::HashMap<i64, std::collections::HashMap<i64, Score>> = Default::default();
    for e in evaluations {
        // As on the leaderboard: an evaluation whose scores do not read is not shown.
        let Ok(Value::Object(_)) = serde_json::from_str::<Value>(&e.scores) else { continue };
        let score =
            Score { scores: serde_json::Map::new(), solved: e.solved, seconds: e.seconds, reference_seconds: None };
        scores.entry(e.submission_id).or_default().insert(e.dataset_id, score);
    }
    let entries: Vec<Entry> = submissions
        .into_iter()
        .filter_map(|s| {
            let sc = scores.remove(&s.id)?;
            Some(Entry { submission_id: s.id, method: s.method, baseline: s.baseline.is_some(), scores: sc })
        })
        .collect();
    let noise: Vec<(i64, Option<f64>)> = datasets.iter().map(|d| (d.id, d.noise_level)).collect();
    Ok(Some(leaderboard::robustness(&noise, &entries)))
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
            baseline: r.baseline,
            ground_truth: r.ground_truth,
            average_rank: r.average_rank.map_or_else(|| NONE.to_owned(), fmt_rank),
            cells: r.values.iter().map(|(_, c)| CellView { value: fmt_opt(c.value), rank: c.rank }).collect(),
        })
        .collect()
}

async fn suite_page(
    State(state): Shared,
    Path(slug): Path<String>,
    query: Result<Query<MetricQuery>, QueryRejection>,
) -> Result<LeaderboardPage, WebError> {
    let Query(q) = query.map_err(|e| WebError::new(StatusCode::BAD_REQUEST, e.body_text()))?;
    let suite = api::find_suite(&state, &slug).await?;
    let metric = pick_metric(q.metric.as_deref())?;
    let board = load_leaderboard(&state.pool, &suite, metric).await?;
    let rows = row_views(&board);
    let datasets = {
        let mut conn = state.pool.acquire().await?;
        db::datasets_of_suite(&mut conn, suite.id).await?
    };
    let columns = board
        .columns
        .iter()
        .map(|slug| {
            let d = datasets.iter().find(|d| &d.slug == slug);
            ColumnView {
                slug: slug.clone(),
                degree: d.map(|d| format!("deg {:.2}", d.avg_degree)),
                noise: d.and_then(|d| d.noise_level).map(|n| format!("σ {}", fmt_num(n))),
            }
        })
        .collect();
    let robustness = load_robustness(&state.pool, &suite).await?.map(|r| robustness_view(&r));
    Ok(LeaderboardPage {
        json_url: format!("/api/v1/suites/{}/leaderboard?metric={}", suite.slug, metric.key),
        csv_url: format!("/api/v1/suites/{}/leaderboard?metric={}&format=csv", suite.slug, metric.key),
        slug: suite.slug,
        name: suite.name,
        description: suite.description,
        metric,
        solved_epsilon: fmt_num(suite.solved_epsilon),
        metrics: METRICS
            .iter()
            .map(|m| MetricOption { key: m.key, label: m.label, selected: m.key == metric.key })
            .collect(),
        columns,
        ranked_rows: rows.iter().filter(|r| !r.ground_truth).count(),
        rows,
        robustness,
    })
}

// ---- dataset ----

#[derive(Debug, Template, WebTemplate)]
#[template(path = "dataset.html")]
struct DatasetPage {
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

async fn dataset_page(State(state): Shared, Path(slug): Path<String>) -> Result<DatasetPage, WebError> {
    let (d, s) = api::find_dataset(&state, &slug).await?;
    let d = DatasetView::new(&d, &s.slug);
    Ok(DatasetPage {
        suite_name: s.name,
        avg_degree: fmt_num(d.avg_degree),
        chi2_initial: fmt_num(d.chi2_initial),
        chi2_truth: fmt_opt(d.chi2_truth),
        chi2_optimum: fmt_opt(d.chi2_optimum),
        overfit_ratio: overfit_ratio(d.chi2_optimum, d.chi2_truth).map(fmt_num),
        overfit_predicted: predicted_ratio(d.avg_degree).map(fmt_num),
        noise_level: d.noise_level.map(fmt_num),
        bytes: fmt_bytes(d.problem_bytes),
        d,
    })
}

// ---- submit form ----

#[derive(Debug, Default)]
struct FormValues {
    suite: String,
    method: String,
    description: String,
    paper_url: String,
    code_url: String,
    hardware: String,
    parameters: String,
    reference_seconds: String,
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
            method: text("method"),
            description: text("description"),
            paper_url: text("paper_url"),
            code_url: text("code_url"),
            hardware: text("hardware"),
            parameters: text("parameters"),
            reference_seconds: text("reference_seconds"),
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
}

#[derive(Debug, Template, WebTemplate)]
#[template(path = "submit.html")]
struct SubmitPage {
    suites: Vec<SuiteChoice>,
    values: FormValues,
    error: Option<String>,
}

#[derive(Debug, Deserialize)]
struct SubmitQuery {
    suite: Option<String>,
}

async fn submit_form_page(state: &AppState, values: FormValues, error: Option<String>) -> Result<SubmitPage, WebError> {
    let suites = api::suite_views(state)
        .await?
        .into_iter()
        .map(|s| SuiteChoice {
            selected: s.slug == values.suite,
            files: s.datasets.iter().map(|d| format!("{}.g2o", d.slug)).collect(),
            slug: s.slug,
            name: s.name,
        })
        .collect();
    Ok(SubmitPage { suites, values, error })
}

async fn submit_page(
    State(state): Shared,
    query: Result<Query<SubmitQuery>, QueryRejection>,
) -> Result<SubmitPage, WebError> {
    let Query(q) = query.map_err(|e| WebError::new(StatusCode::BAD_REQUEST, e.body_text()))?;
    let values = FormValues { suite: q.suite.unwrap_or_default(), ..FormValues::default() };
    submit_form_page(&state, values, None).await
}

/// The form again, with the refusal and what the user typed.
async fn refused(state: &AppState, error: HttpError, values: FormValues) -> Response {
    let status = error.status;
    let error = WebError::from(error);
    match submit_form_page(state, values, Some(error.message)).await {
        Ok(page) => (status, page).into_response(),
        Err(e) => e.into_response(),
    }
}

async fn submit_upload(
    State(state): Shared,
    headers: HeaderMap,
    multipart: Result<Multipart, MultipartRejection>,
) -> Response {
    let mp = match multipart {
        Ok(mp) => mp,
        Err(e) => {
            let e = HttpError::new(e.status(), format!("the form could not be read: {}", e.body_text()));
            return refused(&state, e, FormValues::default()).await;
        }
    };
    let form = match read_submission_form(&state, mp).await {
        Ok(form) => form,
        Err(e) => return refused(&state, e, FormValues::default()).await,
    };
    let values = FormValues::from_fields(&form.fields);
    let token = form.token.clone().filter(|t| !t.trim().is_empty()).or_else(|| bearer(&headers).map(str::to_owned));
    match submit(&state, token.as_deref(), form).await {
        Ok(id) => Redirect::to(&format!("/submissions/{id}")).into_response(),
        Err(e) => refused(&state, e, values).await,
    }
}

// ---- submission ----

/// The per-dataset score columns of a submission page: (JSON key, heading).
const SCORE_COLUMNS: &[(&str, &str)] = &[
    ("chi2", "chi2"),
    ("chi2_truth", "chi2 truth"),
    ("chi2_ratio", "chi2 / chi2 truth"),
    ("chi2_optimum", "chi2 optimum"),
    ("chi2_ratio_optimum", "chi2 / chi2 optimum"),
    ("mse_xy", "MSE xy (m²)"),
    ("mse_theta", "MSE θ (rad²)"),
    ("rmse_xy", "RMSE xy (m)"),
    ("rmse_theta", "RMSE θ (rad)"),
    ("mse_xy_optimum", "MSE xy vs optimum (m²)"),
    ("mse_theta_optimum", "MSE θ vs optimum (rad²)"),
    ("solved", "solved"),
    ("seconds", "seconds"),
];

#[derive(Debug)]
struct ResultView {
    dataset: String,
    cells: Vec<String>,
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
}

fn json_str(v: &Value, key: &str) -> String {
    v.get(key).and_then(Value::as_str).unwrap_or_default().to_owned()
}

/// A link target only if it is a plain web URL (the intake checks this too).
fn web_url(v: &Value, key: &str) -> Option<String> {
    v.get(key)
        .and_then(Value::as_str)
        .filter(|u| u.starts_with("https://") || u.starts_with("http://"))
        .map(str::to_owned)
}

fn score_cell(result: &Value, key: &str) -> String {
    match result.get(key) {
        Some(Value::Bool(true)) => "yes".to_owned(),
        Some(Value::Bool(false)) => "no".to_owned(),
        Some(v) => fmt_opt(v.as_f64()),
        None => NONE.to_owned(),
    }
}

impl SubmissionPage {
    fn from_json(v: &Value) -> Self {
        let status = json_str(v, "status");
        let results = v
            .get("results")
            .and_then(Value::as_array)
            .map(|rs| {
                rs.iter()
                    .map(|r| ResultView {
                        dataset: json_str(r, "dataset"),
                        cells: SCORE_COLUMNS.iter().map(|(key, _)| score_cell(r, key)).collect(),
                    })
                    .collect()
            })
            .unwrap_or_default();
        SubmissionPage {
            id: v.get("id").and_then(Value::as_i64).unwrap_or_default(),
            suite: json_str(v, "suite"),
            method: json_str(v, "method"),
            baseline: v.get("baseline").and_then(Value::as_bool).unwrap_or(false),
            description: json_str(v, "description"),
            paper_url: web_url(v, "paper_url"),
            code_url: web_url(v, "code_url"),
            pending: !matches!(status.as_str(), "done" | "failed"),
            status,
            error: v.get("error").and_then(Value::as_str).filter(|e| !e.is_empty()).map(str::to_owned),
            created_at: v.get("created_at").and_then(Value::as_i64).map(fmt_time),
            finished_at: v.get("finished_at").and_then(Value::as_i64).map(fmt_time),
            headings: SCORE_COLUMNS.iter().map(|(_, h)| *h).collect(),
            results,
        }
    }
}

async fn submission_page(State(state): Shared, Path(id): Path<String>) -> Result<SubmissionPage, WebError> {
    let id: i64 = id.parse().map_err(|_| WebError::not_found(format!("there is no submission '{id}'")))?;
    let v = api::submission_json(&state, id).await?;
    Ok(SubmissionPage::from_json(&v))
}

// ---- overfitting ----

/// chi2_optimum / chi2_truth, where both are known and the truth's is positive.
fn overfit_ratio(chi2_optimum: Option<f64>, chi2_truth: Option<f64>) -> Option<f64> {
    let (o, t) = (chi2_optimum?, chi2_truth?);
    (t > 0.0).then(|| o / t).filter(|r| r.is_finite())
}

/// What the ratio is expected to be at average node degree `d`: 1 - 2/d. A
/// least-squares minimum over E edges of m-dimensional residuals and N
/// vertices of m degrees of freedom has, in expectation, chi2 = m (E - N + 1),
/// the truth m E: the ratio is about 1 - N / E = 1 - 2 / d.
fn predicted_ratio(d: f64) -> Option<f64> {
    (d > 0.0 && d.is_finite()).then(|| 1.0 - 2.0 / d)
}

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
    /// An SVG made by `plots` (rendered with `|safe`).
    plot: String,
    rows: Vec<OverfitRow>,
    /// Datasets left out: no ground truth, or no optimum yet.
    left_out: usize,
}

/// The paper's Fig. 5: chi2_optimum / chi2_truth against the average node
/// degree, a point per dataset (a series per suite), and the curve 1 - 2/d.
fn overfitting_plot(points: &[(&db::Dataset, f64)], suites: &[db::Suite]) -> String {
    let mut chart = Chart::new(
        "Overfitting: chi2 of the optimum / chi2 of the ground truth",
        Axis::linear("average node degree d = 2 × edges / vertices"),
        Axis::linear("chi2 optimum / chi2 truth"),
    );
    for s in suites {
        let mine: Vec<&(&db::Dataset, f64)> = points.iter().filter(|(d, _)| d.suite_id == s.id).collect();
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
                predicted_ratio(d).map(|r| (d, r))
            })
            .collect();
        chart = chart.with_series(Series::line("1 − 2/d (prediction)", curve).with_key("prediction"));
    }
    chart.with_ref_line(1.0, "ground truth (ratio 1)").render()
}

async fn overfitting_page(State(state): Shared) -> Result<OverfittingPage, WebError> {
    let suites = db::suites(&state.pool).await?;
    let datasets = db::all_datasets(&state.pool).await?;
    let points: Vec<(&db::Dataset, f64)> = datasets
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
            predicted: fmt_opt(predicted_ratio(d.avg_degree)),
        })
        .collect();
    Ok(OverfittingPage { plot: overfitting_plot(&points, &suites), rows, left_out: datasets.len() - points.len() })
}

// ---- metrics ----

#[derive(Debug, Template, WebTemplate)]
#[template(path = "metrics.html")]
struct MetricsPage {
    metrics: &'static [Metric],
    default_metric: &'static str,
    tie_tolerance: String,
}

async fn metrics_page() -> MetricsPage {
    MetricsPage {
        metrics: METRICS,
        default_metric: leaderboard::default_metric().key,
        tie_tolerance: format!("{TIE_TOLERANCE:e}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_have_six_significant_digits() {
        assert_eq!(fmt_num(9035.64931507507), "9035.65");
        assert_eq!(fmt_num(1.0), "1");
        assert_eq!(fmt_num(0.0), "0");
        assert_eq!(fmt_num(-2.5), "-2.5");
        assert_eq!(fmt_num(0.000123456789), "0.000123457");
        assert_eq!(fmt_num(123456.4), "123456");
        assert_eq!(fmt_num(999999.7), "1e6");
        assert_eq!(fmt_num(1234567.8), "1.23457e6");
        assert_eq!(fmt_num(1.5e-9), "1.5e-9");
        assert_eq!(fmt_num(f64::NAN), NONE);
    }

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
