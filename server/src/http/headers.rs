//! What every answer tells a browser so that it can defend the pages: a
//! Content-Security-Policy (no script at all, styles and images from this
//! site, forms posted only here, never framed), no content sniffing, no
//! referrer to other sites, and Strict-Transport-Security when the server
//! says it is reached over HTTPS (`--secure-cookies`). And the one check of
//! a request's URL that holds for every route: no NUL in it.

use std::sync::Arc;

use axum::extract::{Request, State};
use axum::http::header::{
    CONTENT_SECURITY_POLICY, REFERRER_POLICY, STRICT_TRANSPORT_SECURITY, X_CONTENT_TYPE_OPTIONS, X_FRAME_OPTIONS,
};
use axum::http::{HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::{AppState, HttpError};

/// The pages have no script, no inline style and no frame; plots are inline
/// SVG (markup, not script). `form-action` keeps even an injected form from
/// posting elsewhere. `connect-src 'self'` lets tools that run in the page
/// (Lighthouse reads /robots.txt so) fetch from this site; no script of the
/// page's own can run to use it.
pub const CONTENT_SECURITY_POLICY_VALUE: &str = "default-src 'none'; style-src 'self'; img-src 'self' data:; \
     connect-src 'self'; form-action 'self'; frame-ancestors 'none'; base-uri 'none'";

/// A year, as the HSTS preload list asks.
const HSTS: &str = "max-age=31536000";

/// Middleware: refuses a URL with a NUL in it, and sets the headers above on every answer.
pub async fn secure(State(state): State<Arc<AppState>>, request: Request, next: Next) -> Response {
    let nul = |s: &str| s.as_bytes().windows(3).any(|w| w[0] == b'%' && w[1] == b'0' && w[2] == b'0');
    let mut response = if nul(request.uri().path()) || request.uri().query().is_some_and(nul) {
        HttpError::new(StatusCode::BAD_REQUEST, "the URL contains a NUL character (%00)").into_response()
    } else {
        next.run(request).await
    };
    let h = response.headers_mut();
    h.insert(X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    h.insert(REFERRER_POLICY, HeaderValue::from_static("same-origin"));
    h.insert(X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    // On every answer, not only HTML: an SVG or a JSON opened in a tab is a document too.
    h.insert(CONTENT_SECURITY_POLICY, HeaderValue::from_static(CONTENT_SECURITY_POLICY_VALUE));
    if state.secure_cookies {
        h.insert(STRICT_TRANSPORT_SECURITY, HeaderValue::from_static(HSTS));
    }
    response
}
