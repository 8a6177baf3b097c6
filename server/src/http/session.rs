//! Who is asking: the account behind an `Authorization: Bearer` token (the
//! API) or behind a session cookie (the web pages, after signing in with a
//! token). Anybody else is anonymous and sees public results only.
//!
//! A session cookie holds 256 random bits; the database keeps their SHA-256,
//! as it does for tokens. The cookie is HttpOnly and SameSite=Strict, and
//! Secure when the server is told it is reached over HTTPS.
//!
//! Every form carries a CSRF value that another site can neither read nor
//! forge: derived from the session's secret for a signed-in browser, and
//! before signing in (the sign-in and sign-up forms) from a second random
//! cookie that [`browser_cookie`] gives every browser on its first page.
//!
//! The API's writes (any method but GET and HEAD under /api/) take a bearer
//! token only: a cookie there is not looked at, so no page of another origin
//! (another port of the same host is same-site to a browser) can make a
//! signed-in browser publish, withdraw, mint a token or moderate.
//!
//! A session opened with a token ends with it (`db::session_account`), and
//! lasts [`SESSION_DAYS`] at most.

use std::sync::Arc;

use axum::extract::FromRequestParts;
use axum::http::header::COOKIE;
use axum::http::request::Parts;
use axum::http::{HeaderMap, HeaderValue, StatusCode};
use sha2::{Digest, Sha256};

use super::{AppState, HttpError, bearer};
use crate::db::{self, Account};
use crate::model::AccountId;

/// The session cookie's name.
pub const COOKIE_NAME: &str = "mapbench_session";

/// The browser cookie's name: the CSRF secret of a browser that is not signed in.
pub const BROWSER_COOKIE: &str = "mapbench_browser";

/// The browser secret of this request, put there by [`browser_cookie`].
#[derive(Debug, Clone)]
struct BrowserSecret(String);

/// How long a session lasts.
const SESSION_DAYS: i64 = 30;

/// The account asking, if any.
#[derive(Debug, Clone, Default)]
pub struct Viewer {
    pub account: Option<Account>,
    /// Set for a browser session: the value its forms must post as "csrf".
    pub csrf: Option<String>,
}

impl Viewer {
    /// The viewer's account id (what `Submission::visible_to` takes).
    pub fn id(&self) -> Option<AccountId> {
        self.account.as_ref().map(|a| a.id)
    }

    /// Checks a posted form's CSRF value against this session's.
    pub fn check_csrf(&self, posted: Option<&str>) -> Result<(), HttpError> {
        match (&self.csrf, posted) {
            (Some(expected), Some(posted)) if constant_time_eq(expected.as_bytes(), posted.as_bytes()) => Ok(()),
            (None, _) => Err(HttpError::new(
                StatusCode::FORBIDDEN,
                "this form needs the browser's cookies (reload the page with cookies on, and try again)",
            )),
            _ => Err(HttpError::new(
                StatusCode::FORBIDDEN,
                "the form's CSRF value does not match this session (reload the page and try again)",
            )),
        }
    }
}

/// Refuses a form posted from another site (when the browser says where it came from).
pub fn same_origin(headers: &HeaderMap) -> Result<(), HttpError> {
    let Some(origin) = headers.get(axum::http::header::ORIGIN).and_then(|o| o.to_str().ok()) else { return Ok(()) };
    let host = headers.get(axum::http::header::HOST).and_then(|h| h.to_str().ok()).unwrap_or_default();
    let origin_host = origin.split_once("://").map_or(origin, |(_, rest)| rest);
    if origin_host.eq_ignore_ascii_case(host) {
        Ok(())
    } else {
        Err(HttpError::new(
            StatusCode::FORBIDDEN,
            format!("a form posted from another site ({}) is refused", super::clip(origin)),
        ))
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

fn sha256_hex(parts: &[&[u8]]) -> String {
    let mut h = Sha256::new();
    for p in parts {
        h.update(p);
    }
    hex::encode(h.finalize())
}

/// What the database stores of a session secret.
fn session_hash(secret: &str) -> String {
    sha256_hex(&[b"session:", secret.as_bytes()])
}

/// The CSRF value of a session: derived from its secret, so it needs no storage.
fn csrf_of(secret: &str) -> String {
    sha256_hex(&[b"csrf:", secret.as_bytes()])
}

/// A secret (64 hex digits) in a request's cookies.
fn cookie_secret<'h>(headers: &'h HeaderMap, name: &str) -> Option<&'h str> {
    headers
        .get_all(COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|kv| kv.trim().split_once('='))
        .find(|(k, _)| *k == name)
        .map(|(_, v)| v.trim())
        .filter(|v| v.len() == 64 && v.bytes().all(|b| b.is_ascii_hexdigit()))
}

/// The session secret in a request's cookies.
fn session_secret(headers: &HeaderMap) -> Option<&str> {
    cookie_secret(headers, COOKIE_NAME)
}

fn random_secret() -> Result<String, HttpError> {
    let mut bytes = [0u8; 32];
    getrandom::fill(&mut bytes).map_err(|e| HttpError::internal(format!("no randomness for a cookie: {e}")))?;
    Ok(hex::encode(bytes))
}

/// The pages whose forms a browser posts before it has a session: only their
/// GETs give a browser its browser cookie (the other pages have no such form,
/// and making a secret for every cookieless request costs the leaderboard).
const FORMS_BEFORE_SIGN_IN: &[&str] = &["/signin", "/signup", "/submit"];

/// Middleware for the web pages: gives a browser without one its browser
/// cookie (the CSRF secret of forms posted before signing in) on the pages
/// with such forms, and hands the secret to [`Viewer`] through the request's
/// extensions.
pub async fn browser_cookie(
    axum::extract::State(state): axum::extract::State<Arc<AppState>>,
    mut request: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    let (secret, new) = match cookie_secret(request.headers(), BROWSER_COOKIE) {
        Some(s) => (s.to_owned(), false),
        None if FORMS_BEFORE_SIGN_IN.contains(&request.uri().path()) => match random_secret() {
            Ok(s) => (s, true),
            Err(e) => return e.into_response(),
        },
        None => return next.run(request).await,
    };
    request.extensions_mut().insert(BrowserSecret(secret.clone()));
    let mut response = next.run(request).await;
    if new && let Ok(cookie) = cookie_header(BROWSER_COOKIE, &secret, 365 * 86_400, state.secure_cookies) {
        response.headers_mut().append(axum::http::header::SET_COOKIE, cookie);
    }
    response
}

/// Whether a request is one of the API's writes, which take a bearer token only.
fn api_write(parts: &Parts) -> bool {
    parts.uri.path().starts_with("/api/") && !parts.method.is_safe()
}

impl FromRequestParts<Arc<AppState>> for Viewer {
    type Rejection = HttpError;

    /// A bearer token wins over a cookie. A token that is not valid is a 401
    /// (a caller who meant to be somebody should not silently be nobody); a
    /// stale cookie is only ignored, and so is any cookie on the API's writes.
    async fn from_request_parts(parts: &mut Parts, state: &Arc<AppState>) -> Result<Self, Self::Rejection> {
        if let Some(token) = bearer(&parts.headers) {
            let caller = crate::app::tokens::verify(&state.pool, token)
                .await?
                .ok_or_else(|| HttpError::new(StatusCode::UNAUTHORIZED, "the API token is not valid"))?;
            return Ok(Viewer { account: Some(caller.account()), csrf: None });
        }
        if api_write(parts) {
            return Ok(Viewer::default());
        }
        let browser = parts.extensions.get::<BrowserSecret>().map(|b| csrf_of(&b.0));
        let Some(secret) = session_secret(&parts.headers) else { return Ok(Viewer { account: None, csrf: browser }) };
        match db::session_account(&state.pool, &session_hash(secret)).await? {
            Some(account) => Ok(Viewer { account: Some(account), csrf: Some(csrf_of(secret)) }),
            None => Ok(Viewer { account: None, csrf: browser }),
        }
    }
}

/// The caller of an API route that needs an account: a 401 before the body
/// is read (an extractor from the parts runs before the body's).
#[derive(Debug, Clone)]
pub struct ApiAccount(pub Account);

impl FromRequestParts<Arc<AppState>> for ApiAccount {
    type Rejection = HttpError;

    async fn from_request_parts(parts: &mut Parts, state: &Arc<AppState>) -> Result<Self, Self::Rejection> {
        Viewer::from_request_parts(parts, state).await?.account.map(ApiAccount).ok_or_else(token_required)
    }
}

/// The caller of an admin route: 401 without a token, 403 for anybody but an admin.
#[derive(Debug, Clone)]
pub struct ApiAdmin(pub Account);

impl FromRequestParts<Arc<AppState>> for ApiAdmin {
    type Rejection = HttpError;

    async fn from_request_parts(parts: &mut Parts, state: &Arc<AppState>) -> Result<Self, Self::Rejection> {
        let ApiAccount(account) = ApiAccount::from_request_parts(parts, state).await?;
        if account.admin { Ok(ApiAdmin(account)) } else { Err(HttpError::new(StatusCode::FORBIDDEN, "admins only")) }
    }
}

/// The 401 of a route that needs a token.
pub fn token_required() -> HttpError {
    HttpError::new(StatusCode::UNAUTHORIZED, "an API token is required (Authorization: Bearer TOKEN)")
}

/// How a browser signs in: the account, the token it used (the session ends
/// with that token; `None`: a password), and the request's headers (its
/// User-Agent names the session on /account).
#[derive(Debug)]
pub struct SignIn<'a> {
    pub account_id: AccountId,
    pub token_id: Option<i64>,
    pub headers: &'a HeaderMap,
}

/// Starts a session; returns its Set-Cookie header.
pub async fn sign_in(state: &AppState, how: SignIn<'_>) -> Result<HeaderValue, HttpError> {
    let secret = random_secret()?;
    let expires_at = db::now_ms() + SESSION_DAYS * 86_400_000;
    let agent = how.headers.get(axum::http::header::USER_AGENT).and_then(|v| v.to_str().ok()).unwrap_or_default();
    let client: String = agent.chars().filter(|c| !c.is_control()).take(200).collect();
    let new = db::NewSession {
        hash: &session_hash(&secret),
        account_id: how.account_id,
        token_id: how.token_id,
        client: &client,
        expires_at,
    };
    crate::app::accounts::open_session(&state.pool, &new).await?;
    cookie_header(COOKIE_NAME, &secret, SESSION_DAYS * 86_400, state.secure_cookies)
}

/// The key (`db::SessionRow::key`) of the request's own session, to mark it on /account.
pub fn own_session_key(headers: &HeaderMap) -> Option<String> {
    session_secret(headers).map(|s| session_hash(s)[..db::SESSION_KEY_LEN].to_owned())
}

/// Ends the request's session (if any); returns the Set-Cookie header that clears it.
pub async fn sign_out(state: &AppState, headers: &HeaderMap) -> Result<HeaderValue, HttpError> {
    if let Some(secret) = session_secret(headers) {
        db::delete_session(&state.pool, &session_hash(secret)).await?;
    }
    cookie_header(COOKIE_NAME, "", 0, state.secure_cookies)
}

fn cookie_header(name: &str, value: &str, max_age: i64, secure: bool) -> Result<HeaderValue, HttpError> {
    let secure = if secure { "; Secure" } else { "" };
    HeaderValue::from_str(&format!("{name}={value}; Path=/; Max-Age={max_age}; HttpOnly; SameSite=Strict{secure}"))
        .map_err(HttpError::internal)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_only_a_well_formed_session_cookie() {
        let mut h = HeaderMap::new();
        let secret = "ab".repeat(32);
        h.insert(COOKIE, HeaderValue::from_str(&format!("other=1; {COOKIE_NAME}={secret}")).unwrap());
        assert_eq!(session_secret(&h), Some(secret.as_str()));
        h.insert(COOKIE, HeaderValue::from_static("mapbench_session=../../etc"));
        assert_eq!(session_secret(&h), None);
        assert_eq!(session_secret(&HeaderMap::new()), None);
    }

    #[test]
    fn csrf_values_differ_from_the_stored_hash_and_between_sessions() {
        let (a, b) = ("ab".repeat(32), "cd".repeat(32));
        assert_ne!(csrf_of(&a), session_hash(&a));
        assert_ne!(csrf_of(&a), csrf_of(&b));
        let v = Viewer {
            account: Some(Account { id: AccountId(1), name: "x".into(), admin: false, approved: true }),
            csrf: Some(csrf_of(&a)),
        };
        assert!(v.check_csrf(Some(&csrf_of(&a))).is_ok());
        assert_eq!(v.check_csrf(Some(&csrf_of(&b))).unwrap_err().status, StatusCode::FORBIDDEN);
        assert_eq!(v.check_csrf(None).unwrap_err().status, StatusCode::FORBIDDEN);
        assert_eq!(Viewer::default().check_csrf(Some("x")).unwrap_err().status, StatusCode::FORBIDDEN);
    }
}
