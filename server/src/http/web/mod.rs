//! The web pages (askama templates in templates/, one stylesheet in static/).
//!
//! Plain HTML that reads without JavaScript. Handlers turn the database rows
//! and the API's views into small view structs with the numbers already
//! formatted, so the templates only lay them out. Templates escape every
//! value; the one exception is the SVG of a plot, made by `crate::plots`,
//! which escapes every text it writes itself (see that module): a field
//! rendered with `|safe` holds such an SVG and nothing else.

mod admin;
mod board;
mod compare;
mod dataset;
mod docs;
mod forms;
mod overfitting;
mod owners;
#[cfg(test)]
mod snapshots;
mod submission;
mod submit;

use std::sync::Arc;

use askama::Template;
use askama_web::WebTemplate;
use axum::Router;
use axum::extract::State;
use axum::http::{StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::routing::get;

use super::session::Viewer;
use super::{AppState, HttpError};
use crate::model::AccountId;
use crate::text::{NONE, fmt_num};

type Shared = State<Arc<AppState>>;

pub fn routes() -> Router<Arc<AppState>> {
    Router::new()
        .route("/", get(board::index))
        .route("/suites/{slug}", get(board::suite_page))
        .route("/datasets/{slug}", get(dataset::dataset_page))
        .route("/submit", get(submit::submit_page).post(submit::submit_upload))
        .route("/submissions/{id}", get(submission::submission_page))
        .route("/compare", get(compare::compare_page))
        .route("/docs/metrics", get(docs::metrics_page))
        .route("/overfitting", get(overfitting::overfitting_page))
        .route("/robots.txt", get(robots))
        .merge(owners::routes())
        .merge(admin::routes())
        .fallback(not_found)
}

/// What crawlers may read: every page (a crawler that follows a link to a
/// form or an account page meets a sign-in page), not the API, whose answers
/// are the pages' numbers again, and not the host's own pages.
const ROBOTS: &str = "User-agent: *\nDisallow: /api/\nDisallow: /admin\nAllow: /\n";

async fn robots() -> impl IntoResponse {
    ([(axum::http::header::CONTENT_TYPE, "text/plain; charset=utf-8")], ROBOTS)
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
