//! What an operator watches: request ids in the logs, /readyz, and the
//! Prometheus metrics at /metrics.
//!
//! Each request gets an `x-request-id` (a client's own is kept), which the
//! response carries back and every log line of the request names (the
//! `request` span). The queue's numbers on /metrics are read from the
//! database at each scrape, so they count the jobs of every worker process,
//! not only this one's; the HTTP latencies are this process's.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use axum::extract::{MatchedPath, Request, State};
use axum::http::header::{ACCEPT, CONTENT_TYPE};
use axum::http::{HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Redirect, Response};
use prometheus_client::encoding::{EncodeLabelSet, EncodeMetric, MetricEncoder, NoLabelSet};
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::Histogram;
use prometheus_client::metrics::{MetricType, TypedMetric};
use prometheus_client::registry::{Registry, Unit};
use tower_http::request_id::{MakeRequestId, RequestId};

use super::views::Ready;
use super::{AppState, HttpError};
use crate::db::{self, queue};
use crate::model::Status;

/// The header that carries a request's id.
pub const REQUEST_ID: &str = "x-request-id";

/// Request ids: a random prefix per process and a counter, so that ids are
/// unique across restarts without a random draw per request.
#[derive(Debug, Clone)]
pub struct RequestIds {
    prefix: Arc<str>,
    next: Arc<AtomicU64>,
}

impl RequestIds {
    pub fn new() -> Self {
        let mut bytes = [0u8; 4];
        // Without randomness the ids are still unique within the process.
        let _ = getrandom::fill(&mut bytes);
        RequestIds { prefix: hex::encode(bytes).into(), next: Arc::new(AtomicU64::new(1)) }
    }
}

impl Default for RequestIds {
    fn default() -> Self {
        Self::new()
    }
}

impl MakeRequestId for RequestIds {
    fn make_request_id<B>(&mut self, _: &axum::http::Request<B>) -> Option<RequestId> {
        let n = self.next.fetch_add(1, Ordering::Relaxed);
        HeaderValue::from_str(&format!("{}-{n}", self.prefix)).ok().map(RequestId::new)
    }
}

/// The longest request id a client may choose.
const MAX_CLIENT_ID: usize = 64;

/// Middleware, outside the id layers: a client's `x-request-id` is kept only
/// when it is short and plain (letters, digits, `.`, `_`, `-`), so that an id
/// cannot flood or forge log lines; otherwise the server makes one.
pub async fn drop_unfit_request_id(mut request: Request, next: Next) -> Response {
    let fit = |v: &HeaderValue| {
        let b = v.as_bytes();
        !b.is_empty() && b.len() <= MAX_CLIENT_ID && b.iter().all(|c| c.is_ascii_alphanumeric() || b"._-".contains(c))
    };
    if request.headers().get(REQUEST_ID).is_some_and(|v| !fit(v)) {
        request.headers_mut().remove(REQUEST_ID);
    }
    next.run(request).await
}

/// The span of one request: its id, client, method and path (not the query, which
/// may hold a token in a link somebody pasted).
pub fn request_span<B>(request: &axum::http::Request<B>) -> tracing::Span {
    let id = request.headers().get(REQUEST_ID).and_then(|v| v.to_str().ok()).unwrap_or("-");
    let client = request.extensions().get::<super::client::ClientAddr>().map(|c| c.0);
    tracing::info_span!(
        "request",
        id = %id,
        client = %client.map_or_else(|| "-".to_owned(), |c| c.to_string()),
        method = %request.method(),
        path = %request.uri().path()
    )
}

/// Upper bounds of the HTTP latency buckets, in seconds.
const HTTP_BUCKETS: [f64; 14] = [0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0];

/// Upper bounds of the scoring-time buckets, in seconds.
const SCORING_BUCKETS: [f64; 12] = [0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0, 600.0];

#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct HttpLabels {
    method: String,
    /// The route as the router declares it (`/submissions/{id}`), so that the
    /// number of series is bounded by the routes, not by the URLs asked for.
    route: String,
    status: u16,
}

fn http_histogram() -> Histogram {
    Histogram::new(HTTP_BUCKETS)
}

/// This process's HTTP latencies, by method, route and status.
#[derive(Debug, Clone)]
pub struct HttpMetrics {
    latencies: Family<HttpLabels, Histogram, fn() -> Histogram>,
}

impl Default for HttpMetrics {
    fn default() -> Self {
        HttpMetrics { latencies: Family::new_with_constructor(http_histogram) }
    }
}

/// Middleware: times each request into [`HttpMetrics`].
pub async fn record(State(state): State<Arc<AppState>>, request: Request, next: Next) -> Response {
    let started = Instant::now();
    let method = request.method().as_str().to_owned();
    let route = request.extensions().get::<MatchedPath>().map_or("unmatched", MatchedPath::as_str).to_owned();
    let response = next.run(request).await;
    let labels = HttpLabels { method, route, status: response.status().as_u16() };
    state.http_metrics.latencies.get_or_create(&labels).observe(started.elapsed().as_secs_f64());
    response
}

/// A histogram whose buckets were counted elsewhere (here: by a query).
#[derive(Debug)]
struct CountedHistogram {
    sum: f64,
    count: u64,
    /// (upper bound, the count in that bucket alone); the last bound is `f64::MAX` (+Inf).
    buckets: Vec<(f64, u64)>,
}

impl TypedMetric for CountedHistogram {
    const TYPE: MetricType = MetricType::Histogram;
}

impl EncodeMetric for CountedHistogram {
    fn encode(&self, mut encoder: MetricEncoder) -> Result<(), std::fmt::Error> {
        encoder.encode_histogram::<NoLabelSet>(self.sum, self.count, &self.buckets, None)
    }

    fn metric_type(&self) -> MetricType {
        Self::TYPE
    }
}

#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct JobLabels {
    kind: String,
    state: String,
}

/// GET /metrics: Prometheus metrics in the OpenMetrics text format. A
/// browser (which asks for HTML) is sent to the page that explains the
/// benchmark's metrics instead.
#[utoipa::path(get, path = "/metrics", tag = "operations",
    responses((status = 200, content_type = "application/openmetrics-text", body = String, description = "OpenMetrics text"),
        (status = 303, description = "a browser (Accept: text/html) is sent to /docs/metrics")))]
pub async fn metrics(
    State(state): State<Arc<AppState>>,
    headers: axum::http::HeaderMap,
) -> Result<Response, HttpError> {
    let wants_html = headers.get(ACCEPT).and_then(|v| v.to_str().ok()).is_some_and(|a| a.contains("text/html"));
    if wants_html {
        return Ok(Redirect::to("/docs/metrics").into_response());
    }
    let mut registry = Registry::with_prefix("mapbench");

    let jobs = Family::<JobLabels, Gauge>::default();
    let mut queued = 0;
    for (kind, state, n) in queue::counts_by_kind(&state.pool).await? {
        if state == Status::Queued {
            queued += n;
        }
        jobs.get_or_create(&JobLabels { kind, state: state.as_str().to_owned() }).set(n);
    }
    let depth = Gauge::<i64>::default();
    depth.set(queued);
    registry.register("queue_depth", "Jobs waiting for a worker (every kind)", depth);
    registry.register("jobs", "Jobs by kind and state, in every worker process", jobs);

    let (sum, count, counts) = queue::scoring_seconds(&state.pool, &SCORING_BUCKETS).await?;
    let bounds = SCORING_BUCKETS.iter().copied().chain([f64::MAX]);
    let scoring = CountedHistogram { sum, count, buckets: bounds.zip(counts).collect() };
    registry.register_with_unit(
        "scoring",
        "Time a worker took to score a submission (its latest attempt), over every submission scored",
        Unit::Seconds,
        scoring,
    );

    let (running, most) = (Gauge::<i64>::default(), Gauge::<i64>::default());
    running.set(state.passwords.running() as i64);
    most.set(state.passwords.most_at_once() as i64);
    registry.register("password_hashes_running", "Password hashes (argon2) running now in this process", running);
    registry.register(
        "password_hashes_most_at_once",
        "The most password hashes that ran at once in this process (bounded by the memory)",
        most,
    );

    registry.register_with_unit(
        "http_request_duration",
        "Time to answer an HTTP request, in this server process",
        Unit::Seconds,
        state.http_metrics.latencies.clone(),
    );

    let mut body = String::new();
    prometheus_client::encoding::text::encode(&mut body, &registry).map_err(HttpError::internal)?;
    Ok(([(CONTENT_TYPE, "application/openmetrics-text; version=1.0.0; charset=utf-8")], body).into_response())
}

/// How long /readyz waits for the database.
const READY_TIMEOUT: Duration = Duration::from_secs(2);

/// GET /readyz: 200 when this server can answer requests: the database
/// answers, within 2 s, with every migration this build knows applied, and
/// the data folder is there. 503 with the reason otherwise. (/healthz only
/// says the process runs.)
#[utoipa::path(get, path = "/readyz", tag = "operations",
    responses((status = 200, body = Ready), (status = 503, body = Ready)))]
pub async fn readyz(State(state): State<Arc<AppState>>) -> Response {
    let expected = state.pool.migrator().iter().count() as i64;
    let not_ready = |reason: String| {
        tracing::warn!("not ready: {reason}");
        let body = Ready { status: "not ready".into(), migrations: None, reason: Some(reason) };
        (StatusCode::SERVICE_UNAVAILABLE, axum::Json(body)).into_response()
    };
    match tokio::time::timeout(READY_TIMEOUT, db::applied_migrations(&state.pool)).await {
        Err(_) => return not_ready(format!("the database did not answer within {} s", READY_TIMEOUT.as_secs())),
        Ok(Err(e)) => {
            tracing::error!("readiness: database: {e}");
            return not_ready("the database did not answer (see the server's log)".to_owned());
        }
        Ok(Ok(applied)) if applied != expected => {
            return not_ready(format!("the database has {applied} of this build's {expected} migrations"));
        }
        Ok(Ok(_)) => {}
    }
    if !state.paths.data_dir.is_dir() {
        return not_ready("the data folder is missing".to_owned());
    }
    axum::Json(Ready { status: "ready".into(), migrations: Some(expected), reason: None }).into_response()
}
