//! The HTTP server: the REST API under /api/v1 and the web pages, over one
//! shared state. Handlers are thin: they read the database, hand uploads to
//! `submission::accept`, and never run a solver.

pub mod api;
pub mod caching;
pub mod client;
pub mod connections;
pub mod headers;
pub mod observe;
pub mod ratelimit;
pub mod session;
pub mod views;
pub mod web;

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::Arc;

use crate::db::Pool;
use crate::model;
use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use tokio::sync::Notify;
use tower_http::request_id::{PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::services::ServeDir;
use tower_http::trace::TraceLayer;

use crate::app::intake::{Intake, Refusal};
use crate::config::Paths;
use crate::db;
use crate::metrics::{self, Metric};
use crate::text::clip;

/// What every handler shares.
#[derive(Debug)]
pub struct AppState {
    pub pool: Pool,
    pub paths: Paths,
    pub intake: Arc<Intake>,
    /// Wakes this process's worker when a submission is queued.
    pub wake: Arc<Notify>,
    /// Uploads read and checked at once: each may hold its archive and its
    /// decompressed files in memory, so their number bounds the memory used.
    pub upload_slots: Arc<tokio::sync::Semaphore>,
    /// Session cookies are marked Secure (the server is reached over HTTPS).
    pub secure_cookies: bool,
    /// Requests per second per client; `None`: no limit.
    pub rate_limiter: Option<ratelimit::RateLimiter>,
    /// Leaderboard pages as anybody sees them, until the revision moves.
    pub pages: PageCache,
    /// This process's HTTP latencies (on /metrics).
    pub http_metrics: observe::HttpMetrics,
    /// Bounds the password hashes at once; throttles failing sign-ins.
    pub passwords: crate::app::accounts::PasswordGuard,
    /// How new accounts come to be.
    pub signup: crate::app::accounts::Signup,
    /// Reverse proxies whose X-Forwarded-For names the client.
    pub trusted_proxies: client::TrustedProxies,
}

/// Rendered pages by (suite, metric), each with the database revision it was
/// rendered at. A page is served again only at that same revision: every
/// change to what a leaderboard shows (evaluations, submissions, datasets,
/// suites, in any process) moves the revision (migration 0005's triggers).
///
/// Reading the revision is itself a query, and a query is a round trip to a
/// connection's thread: it cost a kept page most of its time. So the last
/// revision read is believed while this process has committed nothing since
/// (`db::commits`), for at most [`PageCache::POLL`]: the time within which
/// another process's change (a separate worker's scores) shows.
///
/// A page is kept both as it is and gzip-compressed (once, when it is kept):
/// compressing it again for every client that asks took half the server's
/// time under load (BENCHMARKS.md section 6).
#[derive(Debug, Default)]
pub struct PageCache {
    pages: std::sync::Mutex<HashMap<PageKey, (i64, KeptPage)>>,
    known: std::sync::Mutex<Option<KnownRevision>>,
}

/// A kept page: its HTML, and the same gzip-compressed (reference-counted
/// buffers: serving either copies nothing).
#[derive(Debug, Clone)]
pub struct KeptPage {
    pub html: axum::body::Bytes,
    pub gzip: axum::body::Bytes,
}

impl KeptPage {
    fn new(html: String) -> Self {
        use std::io::Write;
        let mut gz = flate2::write::GzEncoder::new(Vec::with_capacity(html.len() / 4), flate2::Compression::default());
        // Writing to a Vec cannot fail.
        let gzip = gz.write_all(html.as_bytes()).and_then(|()| gz.finish()).unwrap_or_default();
        KeptPage { html: html.into(), gzip: gzip.into() }
    }

    /// The page as an HTML answer: compressed when the request takes gzip.
    pub fn response(self, request: &axum::http::HeaderMap) -> Response {
        use axum::http::{HeaderValue, header};
        let html = HeaderValue::from_static("text/html; charset=utf-8");
        let vary = [(header::VARY, HeaderValue::from_static("accept-encoding"))];
        if accepts_gzip(request) && !self.gzip.is_empty() {
            let gzip = HeaderValue::from_static("gzip");
            ([(header::CONTENT_TYPE, html), (header::CONTENT_ENCODING, gzip)], vary, self.gzip).into_response()
        } else {
            ([(header::CONTENT_TYPE, html)], vary, self.html).into_response()
        }
    }
}

/// Whether a request's Accept-Encoding takes gzip (not with q=0).
fn accepts_gzip(headers: &axum::http::HeaderMap) -> bool {
    headers.get_all(axum::http::header::ACCEPT_ENCODING).iter().filter_map(|v| v.to_str().ok()).any(|v| {
        v.split(',').any(|item| {
            let mut parts = item.split(';').map(str::trim);
            let coding = parts.next().unwrap_or_default();
            let refused = parts.any(|p| p.strip_prefix("q=").and_then(|q| q.parse::<f64>().ok()) == Some(0.0));
            (coding.eq_ignore_ascii_case("gzip") || coding == "*") && !refused
        })
    })
}

/// A kept page's key: (suite slug, metric key).
pub type PageKey = (String, &'static str);

/// The revision as last read, with this process's commit count and the time
/// just before the read.
#[derive(Debug, Clone, Copy)]
struct KnownRevision {
    revision: i64,
    commits: u64,
    read_at: std::time::Instant,
}

fn lock<T>(m: &std::sync::Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl PageCache {
    /// Suites times metrics bound the size; this only guards against a flood of unknown keys.
    const MAX_PAGES: usize = 1024;

    /// How long a revision read is believed while this process commits nothing.
    pub const POLL: std::time::Duration = std::time::Duration::from_millis(10);

    /// The database's revision, read at most every [`Self::POLL`] unless this
    /// process has committed since the last read.
    pub async fn revision(&self, pool: &Pool) -> Result<i64, sqlx::Error> {
        // Both taken before the read: a commit during it moves the count, and
        // the next call reads again.
        let commits = db::commits();
        let read_at = std::time::Instant::now();
        if let Some(k) = *lock(&self.known)
            && k.commits == commits
            && read_at.duration_since(k.read_at) < Self::POLL
        {
            return Ok(k.revision);
        }
        let revision = db::revision(pool).await?;
        let mut known = lock(&self.known);
        // Concurrent reads finish in any order: the one that started last wins.
        if known.is_none_or(|k| k.read_at <= read_at) {
            *known = Some(KnownRevision { revision, commits, read_at });
        }
        Ok(revision)
    }

    /// The kept page.
    pub fn get(&self, key: &PageKey, revision: i64) -> Option<KeptPage> {
        lock(&self.pages).get(key).filter(|(r, _)| *r == revision).map(|(_, page)| page.clone())
    }

    /// Keeps `html` for `key` at `revision` (and compresses it); returns it.
    pub fn put(&self, key: PageKey, revision: i64, html: String) -> KeptPage {
        let page = KeptPage::new(html);
        let mut pages = lock(&self.pages);
        if pages.len() >= Self::MAX_PAGES {
            pages.retain(|_, (r, _)| *r == revision);
        }
        pages.insert(key, (revision, page.clone()));
        page
    }
}

/// How many uploads are read and checked at once by default.
pub const DEFAULT_UPLOAD_SLOTS: usize = 2;

/// The largest request body accepted (a submission's archive).
pub const DEFAULT_MAX_BODY: usize = 256 << 20;

/// The whole application. `static_dir` is the only folder served as files.
pub fn router(state: Arc<AppState>, static_dir: &Path, max_body: usize) -> Router {
    // Pages give browsers their CSRF cookie; the API has no forms.
    let pages = web::routes().layer(axum::middleware::from_fn_with_state(state.clone(), session::browser_cookie));
    // From the outside in: a request id is set (or kept), copied onto the
    // response, and named by the request's log span; then the request is timed,
    // limited, and routed.
    // (The last layer added is the outermost.)
    Router::new()
        .merge(Router::from(api::router()))
        .merge(pages)
        .nest_service(
            "/static",
            tower::ServiceBuilder::new()
                .layer(axum::middleware::from_fn(caching::static_files))
                .service(ServeDir::new(static_dir)),
        )
        .layer(DefaultBodyLimit::max(max_body))
        .layer(axum::middleware::from_fn_with_state(state.clone(), ratelimit::limit))
        .layer(axum::middleware::from_fn_with_state(state.clone(), headers::secure))
        .layer(axum::middleware::from_fn(api_errors))
        // Text answers (HTML, JSON, CSV, SVG, CSS) for clients that ask for gzip.
        .layer(tower_http::compression::CompressionLayer::new())
        .layer(axum::middleware::from_fn_with_state(state.clone(), observe::record))
        .layer(TraceLayer::new_for_http().make_span_with(observe::request_span::<axum::body::Body>))
        .layer(PropagateRequestIdLayer::new(REQUEST_ID.clone()))
        .layer(SetRequestIdLayer::new(REQUEST_ID.clone(), observe::RequestIds::new()))
        .layer(axum::middleware::from_fn(observe::drop_unfit_request_id))
        .layer(axum::middleware::from_fn_with_state(state.clone(), client::remember))
        .with_state(state)
}

/// The request-id header, as tower-http's layers take it.
static REQUEST_ID: axum::http::HeaderName = axum::http::HeaderName::from_static(observe::REQUEST_ID);

/// An error as a client sees it: a status and a message. Internal errors are
/// logged in full and shown only as "internal error".
#[derive(Debug)]
pub struct HttpError {
    pub status: StatusCode,
    pub message: String,
    /// Seconds for a Retry-After header (429, 503).
    pub retry_after: Option<u64>,
}

impl HttpError {
    pub fn new(status: StatusCode, message: impl Into<String>) -> Self {
        HttpError { status, message: message.into(), retry_after: None }
    }

    pub fn not_found(message: impl Into<String>) -> Self {
        HttpError::new(StatusCode::NOT_FOUND, message)
    }

    pub fn internal(detail: impl std::fmt::Display) -> Self {
        tracing::error!("internal error: {detail}");
        HttpError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal server error")
    }
}

impl From<sqlx::Error> for HttpError {
    fn from(e: sqlx::Error) -> Self {
        HttpError::internal(format!("database: {e}"))
    }
}

impl From<Refusal> for HttpError {
    fn from(r: Refusal) -> Self {
        match r {
            Refusal::BadRequest(m) => HttpError::new(StatusCode::BAD_REQUEST, m),
            Refusal::Unprocessable(m) => HttpError::new(StatusCode::UNPROCESSABLE_ENTITY, m),
            Refusal::NotFound(m) => HttpError::not_found(m),
            Refusal::Forbidden(m) => HttpError::new(StatusCode::FORBIDDEN, m),
            Refusal::Conflict(m) => HttpError::new(StatusCode::CONFLICT, m),
            Refusal::TooMany { message, retry_after } => {
                HttpError { status: StatusCode::TOO_MANY_REQUESTS, message, retry_after: Some(retry_after) }
            }
            Refusal::Internal(m) => HttpError::internal(m),
        }
    }
}

impl IntoResponse for HttpError {
    fn into_response(self) -> Response {
        let mut response =
            (self.status, axum::Json(serde_json::json!({ "error": self.message.clone() }))).into_response();
        if let Some(seconds) = self.retry_after {
            response.headers_mut().insert(axum::http::header::RETRY_AFTER, seconds.into());
        }
        // [`api_errors`] adds the request's id to the body.
        response.extensions_mut().insert(ApiErrorMessage(self.message));
        response
    }
}

/// An API error's message, for [`api_errors`] to write with the request id.
#[derive(Debug, Clone)]
struct ApiErrorMessage(String);

/// Middleware for /api/: every error answer is the JSON error body,
/// `{"error": ..., "request_id": ...}`, also those that the router and the
/// extractors write themselves (405, a body that is not JSON, ...).
pub async fn api_errors(request: axum::extract::Request, next: axum::middleware::Next) -> Response {
    let api = request.uri().path().starts_with("/api/");
    let id = request.headers().get(observe::REQUEST_ID).and_then(|v| v.to_str().ok()).unwrap_or("-").to_owned();
    let response = next.run(request).await;
    if !api || !(response.status().is_client_error() || response.status().is_server_error()) {
        return response;
    }
    let (mut parts, body) = response.into_parts();
    let message = match parts.extensions.remove::<ApiErrorMessage>() {
        Some(ApiErrorMessage(m)) => m,
        None => {
            // A rejection's text (short): the reason, or the status's name.
            let text = axum::body::to_bytes(body, 4096).await.unwrap_or_default();
            let text = String::from_utf8_lossy(&text).trim().to_owned();
            if text.is_empty() || text.starts_with('{') {
                parts.status.canonical_reason().unwrap_or("error").to_owned()
            } else {
                text
            }
        }
    };
    let body = serde_json::json!({ "error": message, "request_id": id }).to_string();
    parts.headers.insert(axum::http::header::CONTENT_TYPE, axum::http::HeaderValue::from_static("application/json"));
    parts.headers.remove(axum::http::header::CONTENT_LENGTH);
    Response::from_parts(parts, axum::body::Body::from(body))
}

/// The metric named in a query, or the default (an `online` suite's is its
/// amortised step time); an unknown name is a 400 listing the known ones.
pub fn pick_metric(key: Option<&str>, online: bool) -> Result<&'static Metric, HttpError> {
    match key {
        None | Some("") if online => Ok(metrics::default_online_metric()),
        None | Some("") => Ok(metrics::default_metric()),
        Some(k) => metrics::ranked_metric(k).ok_or_else(|| {
            let known: Vec<&str> = metrics::ranked_metrics().map(|m| m.key).collect();
            HttpError::new(StatusCode::BAD_REQUEST, format!("unknown metric '{k}' (known: {})", known.join(", ")))
        }),
    }
}

/// The token of an `Authorization: Bearer` header.
pub fn bearer(headers: &axum::http::HeaderMap) -> Option<&str> {
    headers.get(axum::http::header::AUTHORIZATION)?.to_str().ok()?.strip_prefix("Bearer ").map(str::trim)
}

/// Reads a submission's multipart body: "meta" (JSON) and "archive", or, from
/// the web form, the metadata as separate fields and a "token" field.
#[derive(Debug)]
pub struct SubmissionForm {
    pub meta: Option<axum::body::Bytes>,
    pub fields: serde_json::Map<String, serde_json::Value>,
    pub archive: Option<axum::body::Bytes>,
    /// The archive part's file name, as the client sent it.
    pub archive_name: Option<String>,
    pub token: Option<String>,
    /// The web form's CSRF value.
    pub csrf: Option<String>,
    /// Taken once the uploader is known, before the archive is read, and held
    /// until the upload is checked and stored.
    slot: Option<tokio::sync::OwnedSemaphorePermit>,
}

/// The largest "meta" part or form field accepted.
const MAX_META_BYTES: usize = 64 << 10;

/// The most parts a submission's body may have (the form has 16 fields).
const MAX_PARTS: usize = 64;

/// The form fields that become metadata keys.
const META_FIELDS: &[&str] = &[
    "suite",
    "kind",
    "method",
    "description",
    "paper_url",
    "code_url",
    "bibtex",
    "hardware",
    "parameters",
    "reference_seconds",
    "timings",
    "reference_timings",
    "publish",
    "anonymous",
    "same_parameters",
    "allow_duplicate",
];

/// The form's checkboxes: sent (as "on", or any value) when ticked, absent when not.
const CHECKBOX_FIELDS: &[&str] = &["publish", "anonymous", "same_parameters", "allow_duplicate"];

/// The web form's fields of seconds per dataset (`meta.timings`, `meta.reference_timings`).
const SECONDS_BY_DATASET_FIELDS: &[&str] = &["timings", "reference_timings"];

/// A web form's seconds per dataset: one `<dataset> <seconds>` per line (a
/// colon, a comma or a tab may stand for the space), or a JSON object as the
/// API takes it. Whether the datasets are the suite's is the upload's check.
fn seconds_by_dataset(field: &str, text: &str) -> Result<serde_json::Value, HttpError> {
    let refused = |m: String| HttpError::new(StatusCode::UNPROCESSABLE_ENTITY, format!("{field}: {m}"));
    if text.trim_start().starts_with('{') {
        return serde_json::from_str::<BTreeMap<String, f64>>(text)
            .map(|m| serde_json::json!(m))
            .map_err(|e| refused(format!("expected {{\"<dataset>\": seconds, ...}}: {e}")));
    }
    let mut out = serde_json::Map::new();
    for (k, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let line = line.trim();
        let parsed = line
            .rsplit_once(|c: char| c.is_whitespace() || matches!(c, ':' | ',' | '='))
            .map(|(slug, s)| (slug.trim_end_matches([':', ',', '=']).trim(), s.trim().parse::<f64>()));
        match parsed {
            Some((slug, Ok(seconds))) if !slug.is_empty() => {
                if out.insert(slug.to_owned(), serde_json::json!(seconds)).is_some() {
                    return Err(refused(format!("line {}: dataset '{}' is given twice", k + 1, clip(slug))));
                }
            }
            _ => {
                return Err(refused(format!("line {}: expected '<dataset> <seconds>', got '{}'", k + 1, clip(line))));
            }
        }
    }
    Ok(serde_json::Value::Object(out))
}

/// Who an upload is for. It is settled before the archive is read and
/// before an upload slot is taken, so that nobody who may not upload can
/// hold a slot (or make the server read a body).
#[derive(Debug)]
pub enum Uploader<'a> {
    /// The API: the bearer token, checked before the body was touched.
    Token(db::Caller),
    /// The web form: its CSRF value must match the browser's (always, also
    /// with a token: else another site could sign a browser in as its own
    /// account), from this site; then the "token" field's account, or the
    /// session's.
    Form { viewer: &'a session::Viewer, headers: &'a axum::http::HeaderMap },
}

impl Uploader<'_> {
    /// The caller, from the parts read so far (the form's credentials come
    /// before its file).
    async fn settle(&self, state: &AppState, form: &SubmissionForm) -> Result<db::Caller, HttpError> {
        let (viewer, headers) = match self {
            Uploader::Token(caller) => return Ok(caller.clone()),
            Uploader::Form { viewer, headers } => (*viewer, *headers),
        };
        session::same_origin(headers)?;
        // A browser's form cannot carry an Authorization header: a script that
        // sends one needs no CSRF value. Anything else must match the browser's.
        if bearer(headers).is_none() {
            viewer.check_csrf(form.csrf.as_deref())?;
        }
        let token = form.token.as_deref().filter(|t| !t.trim().is_empty()).or_else(|| bearer(headers));
        match (token, &viewer.account) {
            (Some(token), signed_in) => {
                let caller = check_token(state, Some(token)).await?;
                match signed_in {
                    Some(a) if a.id != caller.account_id => Err(HttpError::new(
                        StatusCode::FORBIDDEN,
                        format!(
                            "this browser is signed in as '{}', and the token is another account's: sign out \
                             first, or leave the token field empty to submit as '{}'",
                            a.name, a.name
                        ),
                    )),
                    _ => Ok(caller),
                }
            }
            (None, Some(account)) => Ok(db::Caller::of_session(account)),
            (None, None) => Err(session::token_required()),
        }
    }
}

/// The status of a body that could not be read: 408 when it came too slowly.
fn multipart_error(e: axum::extract::multipart::MultipartError) -> HttpError {
    if connections::BodyTooSlow::caused(&e) || e.to_string().contains("came too slowly") {
        return HttpError::new(StatusCode::REQUEST_TIMEOUT, format!("the multipart body could not be read: {e}"));
    }
    let status = match e.status() {
        // A body that broke off is the client's doing, not the server's.
        StatusCode::INTERNAL_SERVER_ERROR => StatusCode::BAD_REQUEST,
        s => s,
    };
    HttpError::new(status, format!("the multipart body could not be read: {}", e.body_text()))
}

/// A form that was refused while it was read, with the fields read so far
/// (the web form shows them again).
#[derive(Debug)]
pub struct FormRefused {
    pub error: HttpError,
    pub fields: serde_json::Map<String, serde_json::Value>,
}

impl From<FormRefused> for HttpError {
    fn from(r: FormRefused) -> Self {
        r.error
    }
}

/// Reads the form's small parts, settles who uploads, then waits for an
/// upload slot and reads the archive; returns the form and its uploader.
pub async fn read_submission_form(
    state: &AppState,
    mp: axum::extract::Multipart,
    uploader: Uploader<'_>,
) -> Result<(SubmissionForm, db::Caller), FormRefused> {
    let mut form = SubmissionForm {
        meta: None,
        fields: serde_json::Map::new(),
        archive: None,
        archive_name: None,
        token: None,
        csrf: None,
        slot: None,
    };
    match read_parts(state, mp, &uploader, &mut form).await {
        Ok(caller) => Ok((form, caller)),
        Err(error) => Err(FormRefused { error, fields: form.fields }),
    }
}

async fn read_parts(
    state: &AppState,
    mut mp: axum::extract::Multipart,
    uploader: &Uploader<'_>,
    form: &mut SubmissionForm,
) -> Result<db::Caller, HttpError> {
    let too_long = |part: &str| {
        HttpError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            format!("the \"{part}\" part is longer than {MAX_META_BYTES} bytes"),
        )
    };
    let mut caller = None;
    let mut parts = 0;
    while let Some(mut field) = mp.next_field().await.map_err(multipart_error)? {
        parts += 1;
        if parts > MAX_PARTS {
            return Err(HttpError::new(
                StatusCode::BAD_REQUEST,
                format!("the multipart body has more than {MAX_PARTS} parts"),
            ));
        }
        let name = field.name().unwrap_or_default().to_owned();
        if name == "archive" {
            if form.archive.is_some() {
                return Err(HttpError::new(StatusCode::BAD_REQUEST, "the \"archive\" part is sent twice"));
            }
            if caller.is_none() {
                caller = Some(uploader.settle(state, form).await?);
            }
            let slot = state.upload_slots.clone().acquire_owned().await.map_err(HttpError::internal)?;
            form.slot = Some(slot);
            form.archive_name = field.file_name().map(str::to_owned);
            form.archive = Some(field.bytes().await.map_err(multipart_error)?);
            continue;
        }
        // Every other part is small: read in bounded chunks, never more than the limit.
        let mut bytes = Vec::new();
        while let Some(chunk) = field.chunk().await.map_err(multipart_error)? {
            if bytes.len() + chunk.len() > MAX_META_BYTES {
                return Err(too_long(&clip(&name)));
            }
            bytes.extend_from_slice(&chunk);
        }
        let text = || {
            std::str::from_utf8(&bytes).map(str::to_owned).map_err(|_| {
                HttpError::new(StatusCode::BAD_REQUEST, format!("the \"{}\" part is not UTF-8 text", clip(&name)))
            })
        };
        match name.as_str() {
            "meta" => form.meta = Some(axum::body::Bytes::from(bytes)),
            "token" => form.token = Some(text()?),
            "csrf" => form.csrf = Some(text()?),
            n if META_FIELDS.contains(&n) => {
                let text = text()?;
                if text.trim().is_empty() {
                    continue;
                }
                let value = if CHECKBOX_FIELDS.contains(&n) {
                    serde_json::Value::Bool(true)
                } else if SECONDS_BY_DATASET_FIELDS.contains(&n) {
                    seconds_by_dataset(n, &text)?
                } else if n == "reference_seconds" {
                    match text.trim().parse::<f64>() {
                        Ok(v) => serde_json::json!(v),
                        Err(_) => {
                            return Err(HttpError::new(
                                StatusCode::UNPROCESSABLE_ENTITY,
                                format!("reference_seconds: expected a number of seconds, got '{}'", clip(&text)),
                            ));
                        }
                    }
                } else {
                    serde_json::Value::String(text)
                };
                form.fields.insert(n.to_owned(), value);
            }
            other => {
                return Err(HttpError::new(
                    StatusCode::BAD_REQUEST,
                    format!("unexpected multipart part '{}' (expected \"meta\" and \"archive\")", clip(other)),
                ));
            }
        }
    }
    match caller {
        Some(c) => Ok(c),
        None => uploader.settle(state, form).await,
    }
}

impl SubmissionForm {
    /// The metadata JSON: the "meta" part, or the form's fields.
    pub fn meta_json(&self) -> Result<Vec<u8>, HttpError> {
        match &self.meta {
            Some(m) => Ok(m.to_vec()),
            None if !self.fields.is_empty() => {
                Ok(serde_json::Value::Object(self.fields.clone()).to_string().into_bytes())
            }
            None => {
                Err(HttpError::new(StatusCode::BAD_REQUEST, "the \"meta\" part (submission metadata JSON) is missing"))
            }
        }
    }
}

/// Publishes (or withdraws) a submission of the viewer's own. Anybody
/// else's, private or not, answers 404, as does a baseline.
pub async fn set_publication(
    state: &AppState,
    viewer: &session::Viewer,
    id: i64,
    publish: bool,
) -> Result<model::Submission, HttpError> {
    let Some(account) = viewer.id() else {
        return Err(HttpError::new(StatusCode::UNAUTHORIZED, "an API token is required (Authorization: Bearer TOKEN)"));
    };
    crate::app::publication::set(&state.pool, account, id, publish)
        .await?
        .ok_or_else(|| HttpError::not_found(format!("there is no submission {id} of yours")))
}

/// Checks an API token; returns who holds it.
pub async fn check_token(state: &AppState, token: Option<&str>) -> Result<db::Caller, HttpError> {
    let Some(token) = token.filter(|t| !t.trim().is_empty()) else {
        return Err(HttpError::new(StatusCode::UNAUTHORIZED, "an API token is required (Authorization: Bearer TOKEN)"));
    };
    crate::app::tokens::verify(&state.pool, token)
        .await?
        .ok_or_else(|| HttpError::new(StatusCode::UNAUTHORIZED, "the API token is not valid"))
}

/// Accepts the submission for `caller` (already authenticated); returns its id.
pub async fn submit_as(
    state: &AppState,
    caller: &db::Caller,
    form: SubmissionForm,
) -> Result<crate::app::intake::Accepted, HttpError> {
    let meta = form.meta_json()?;
    let Some(archive) = form.archive else {
        return Err(HttpError::new(
            StatusCode::BAD_REQUEST,
            "the \"archive\" part (zip, tar.gz or one g2o file; for a code submission, the .wasm module) is missing",
        ));
    };
    let upload = crate::app::intake::Upload { bytes: archive, file_name: form.archive_name };
    let accepted = crate::app::intake::accept(state.intake.clone(), caller, &meta, upload).await?;
    drop(form.slot);
    state.wake.notify_one();
    tracing::info!(submission = accepted.id, notices = accepted.notices.len(), "submission queued");
    Ok(accepted)
}
