//! Conditional requests: an ETag on what does not change between two
//! requests unless something it shows changed, and 304 Not Modified when the
//! client already has it. The leaderboard's JSON and CSV are named by the
//! database revision (which moves on every change a board shows), the metric,
//! the format and the viewer; the static files by their size and modification
//! time. Tags are weak (`W/`): the compression layer may send the same
//! content in another encoding.

use axum::extract::Request;
use axum::http::header::{CACHE_CONTROL, CONTENT_LENGTH, ETAG, IF_NONE_MATCH, LAST_MODIFIED, VARY};
use axum::http::{HeaderMap, HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

/// How long a browser may keep the stylesheet before asking again.
const STATIC_MAX_AGE: &str = "public, max-age=3600";

/// A weak tag for `parts` (plain ASCII, no quotes).
pub fn weak_etag(parts: &str) -> String {
    format!("W/\"{parts}\"")
}

/// Whether the request's If-None-Match names `etag` (or is `*`).
pub fn matches(headers: &HeaderMap, etag: &str) -> bool {
    let bare = |t: &str| t.trim().trim_start_matches("W/").to_owned();
    let wanted = bare(etag);
    headers
        .get_all(IF_NONE_MATCH)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|t| t.trim() == "*" || bare(t) == wanted)
}

/// The 304 for `etag`, with the same caching headers as the full answer.
pub fn not_modified(etag: &str, cache_control: &'static str) -> Response {
    let mut r = StatusCode::NOT_MODIFIED.into_response();
    set(r.headers_mut(), etag, cache_control);
    r
}

/// Sets the ETag, Cache-Control and Vary of an answer that may differ per viewer.
pub fn set(headers: &mut HeaderMap, etag: &str, cache_control: &'static str) {
    if let Ok(v) = HeaderValue::from_str(etag) {
        headers.insert(ETAG, v);
    }
    headers.insert(CACHE_CONTROL, HeaderValue::from_static(cache_control));
    headers.insert(VARY, HeaderValue::from_static("cookie, authorization, accept-encoding"));
}

/// Middleware for /static: an ETag from the file's size and modification
/// time, a max-age, and 304 when the browser has that file.
pub async fn static_files(request: Request, next: Next) -> Response {
    let asked = request.headers().clone();
    let mut response = next.run(request).await;
    if response.status() != StatusCode::OK {
        return response;
    }
    let header = |name| response.headers().get(name).and_then(|v: &HeaderValue| v.to_str().ok()).map(str::to_owned);
    let (Some(length), Some(modified)) = (header(CONTENT_LENGTH), header(LAST_MODIFIED)) else { return response };
    let stamp: String = modified.chars().filter(char::is_ascii_alphanumeric).collect();
    let etag = weak_etag(&format!("{length}-{stamp}"));
    if matches(&asked, &etag) {
        let mut r = StatusCode::NOT_MODIFIED.into_response();
        r.headers_mut().insert(CACHE_CONTROL, HeaderValue::from_static(STATIC_MAX_AGE));
        if let Ok(v) = HeaderValue::from_str(&etag) {
            r.headers_mut().insert(ETAG, v);
        }
        return r;
    }
    if let Ok(v) = HeaderValue::from_str(&etag) {
        response.headers_mut().insert(ETAG, v);
    }
    response.headers_mut().insert(CACHE_CONTROL, HeaderValue::from_static(STATIC_MAX_AGE));
    response
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn if_none_match_is_read_as_a_list_of_weak_or_strong_tags() {
        let mut h = HeaderMap::new();
        assert!(!matches(&h, "W/\"r1\""));
        h.insert(IF_NONE_MATCH, HeaderValue::from_static("\"r0\", W/\"r1\""));
        assert!(matches(&h, "W/\"r1\"") && matches(&h, "\"r0\"") && !matches(&h, "W/\"r2\""));
        h.insert(IF_NONE_MATCH, HeaderValue::from_static("*"));
        assert!(matches(&h, "W/\"anything\""));
    }
}
