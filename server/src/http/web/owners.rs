//! The pages of owners: signing in with a token, a method's page, and
//! publishing or withdrawing one's own submissions.
//!
//! Results are private until their owner publishes them. A browser signs in
//! with an API token (or by submitting through the form) and then sees its
//! account's private results; every form it posts carries the session's CSRF
//! value, and a cross-site Origin is refused on top of that.

use std::sync::Arc;

use askama::Template;
use askama_web::WebTemplate;
use axum::Router;
use axum::extract::{Path, State};
use axum::http::header::SET_COOKIE;
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Redirect, Response};
use axum::routing::{get, post};
use serde::Deserialize;
use serde_json::Value;

use super::forms::{AccountForm, BrowserForm, CsrfForm, csrf_field};
use super::{Nav, WebError, fmt_time};
use crate::http::client::ClientAddr;
use crate::http::session::{self, SignIn, Viewer};
use crate::http::views::MethodView;
use crate::http::{AppState, HttpError, api};
use crate::text::{NONE, clip, fmt_num};

type Shared = State<Arc<AppState>>;

pub fn routes() -> Router<Arc<AppState>> {
    Router::new()
        .route("/signup", get(signup_page).post(signup))
        .route("/signin", get(signin_page).post(signin))
        .route("/signout", post(signout))
        .route("/account", get(account_page))
        .route("/account/tokens", post(create_token))
        .route("/account/tokens/{id}/revoke", post(revoke_token))
        .route("/account/sessions/{key}/end", post(end_session))
        .route("/methods/{id}", get(method_page))
        .route("/submissions/{id}/publish", post(publish))
        .route("/submissions/{id}/withdraw", post(withdraw))
        .route("/submissions/{id}/delete", post(delete))
        .route("/suites/{slug}/instances", get(instances_page).post(issue_instances))
}

/// A path on this site to go back to after signing in (never another
/// site): printable ASCII only, so that no tab, CR, LF or other character
/// a browser drops or a header refuses can turn "/\t/host" into "//host".
fn local_path(next: Option<&str>) -> String {
    match next {
        Some(p)
            if p.starts_with('/')
                && !p.starts_with("//")
                && p.len() < 500
                && p.bytes().all(|b| b.is_ascii_graphic() && b != b'\\') =>
        {
            p.to_owned()
        }
        _ => "/".to_owned(),
    }
}

// ---- signing up, in and out ----

#[derive(Debug, Template, WebTemplate)]
#[template(path = "signin.html")]
struct SigninPage {
    nav: Nav,
    next: String,
    /// The name typed (kept when a password was wrong).
    name: String,
    error: Option<String>,
}

#[derive(Debug, Deserialize)]
struct NextQuery {
    next: Option<String>,
}

async fn signin_page(viewer: Viewer, query: axum::extract::Query<NextQuery>) -> SigninPage {
    SigninPage { nav: Nav::from(&viewer), next: local_path(query.next.as_deref()), name: String::new(), error: None }
}

/// The sign-in form: a name and password, or an API token.
#[derive(Debug, Deserialize)]
struct SigninForm {
    csrf: Option<String>,
    next: Option<String>,
    #[serde(default)]
    name: String,
    #[serde(default)]
    password: String,
    #[serde(default)]
    token: String,
}

csrf_field!(SigninForm, SignupForm, NewTokenForm);

/// An account error as the web answers it: 503 or 429 with Retry-After
/// when hashing is busy or the sign-ins are throttled.
fn account_error(e: crate::app::accounts::AccountError) -> WebError {
    use crate::app::accounts::AccountError as E;
    let (status, retry_after) = match &e {
        E::Busy(s) => (StatusCode::SERVICE_UNAVAILABLE, Some(*s)),
        E::Throttled(s) => (StatusCode::TOO_MANY_REQUESTS, Some(*s)),
        E::Invalid(_) => (StatusCode::UNPROCESSABLE_ENTITY, None),
        E::Taken(_) => (StatusCode::CONFLICT, None),
        E::Internal(m) => return HttpError::internal(m).into(),
    };
    WebError { retry_after, ..WebError::new(status, e.to_string()) }
}

async fn signin(
    State(state): Shared,
    headers: HeaderMap,
    client: Option<axum::Extension<ClientAddr>>,
    BrowserForm { viewer, form }: BrowserForm<SigninForm>,
) -> Result<Response, WebError> {
    let next = local_path(form.next.as_deref());
    let signed_in = if form.token.trim().is_empty() {
        let name = form.name.trim();
        let client = client.map(|c| c.0.0);
        crate::app::accounts::sign_in(&state.pool, &state.passwords, name, &form.password, client)
            .await
            .map_err(account_error)?
            .map(|a| (a.id, None))
    } else {
        crate::app::tokens::verify(&state.pool, &form.token).await?.map(|c| (c.account_id, c.token_id))
    };
    let Some((account_id, token_id)) = signed_in else {
        let error = if form.token.trim().is_empty() {
            "That name and password do not match an account."
        } else {
            "That API token is not valid."
        };
        let page =
            SigninPage { nav: Nav::from(&viewer), next, name: form.name.trim().to_owned(), error: Some(error.into()) };
        return Ok((StatusCode::UNAUTHORIZED, page).into_response());
    };
    let cookie = session::sign_in(&state, SignIn { account_id, token_id, headers: &headers }).await?;
    Ok(([(SET_COOKIE, cookie)], Redirect::to(&next)).into_response())
}

#[derive(Debug, Template, WebTemplate)]
#[template(path = "signup.html")]
struct SignupPage {
    nav: Nav,
    name: String,
    min_password: usize,
    error: Option<String>,
    /// `--signup`: "open", "approve" (says so on the form) or "closed" (no form).
    signup: &'static str,
}

fn signup_mode(s: crate::app::accounts::Signup) -> &'static str {
    match s {
        crate::app::accounts::Signup::Open => "open",
        crate::app::accounts::Signup::Approve => "approve",
        crate::app::accounts::Signup::Closed => "closed",
    }
}

async fn signup_page(State(state): Shared, viewer: Viewer) -> Response {
    let page = SignupPage {
        nav: Nav::from(&viewer),
        name: String::new(),
        min_password: crate::app::accounts::MIN_PASSWORD,
        error: None,
        signup: signup_mode(state.signup),
    };
    let status =
        if state.signup == crate::app::accounts::Signup::Closed { StatusCode::FORBIDDEN } else { StatusCode::OK };
    (status, page).into_response()
}

#[derive(Debug, Deserialize)]
struct SignupForm {
    csrf: Option<String>,
    name: String,
    password: String,
    password_again: String,
}

async fn signup(
    State(state): Shared,
    headers: HeaderMap,
    BrowserForm { viewer, form }: BrowserForm<SignupForm>,
) -> Result<Response, WebError> {
    use crate::app::accounts::AccountError;
    let name = form.name.trim();
    let refused = |status: StatusCode, error: String| {
        let page = SignupPage {
            nav: Nav::from(&viewer),
            name: name.to_owned(),
            min_password: crate::app::accounts::MIN_PASSWORD,
            error: Some(error),
            signup: signup_mode(state.signup),
        };
        Ok((status, page).into_response())
    };
    if form.password != form.password_again {
        return refused(StatusCode::UNPROCESSABLE_ENTITY, "the two passwords differ".into());
    }
    match crate::app::accounts::sign_up(&state.pool, &state.passwords, state.signup, name, &form.password).await {
        Ok(account) => {
            tracing::info!(account = account.id.0, approved = account.approved, "account created");
            let how = SignIn { account_id: account.id, token_id: None, headers: &headers };
            let cookie = session::sign_in(&state, how).await?;
            Ok(([(SET_COOKIE, cookie)], Redirect::to("/account")).into_response())
        }
        // The form again, with the reason, for what the person typed; the rest is an error page.
        Err(e @ (AccountError::Invalid(_) | AccountError::Taken(_))) => {
            let message = e.to_string();
            refused(account_error(e).status, message)
        }
        Err(e) => Err(account_error(e)),
    }
}

// ---- the account page: tokens ----

#[derive(Debug)]
struct TokenView {
    id: i64,
    label: String,
    created_at: String,
    revoked_at: Option<String>,
}

#[derive(Debug, Template, WebTemplate)]
#[template(path = "account.html")]
struct AccountPage {
    nav: Nav,
    name: String,
    admin: bool,
    /// Awaiting an admin's approval (`--signup approve`): no hidden suites yet.
    awaiting_approval: bool,
    tokens: Vec<TokenView>,
    sessions: Vec<SessionView>,
    /// A token just created: shown this once.
    new_token: Option<String>,
    submissions: Vec<OwnRow>,
    quotas: Vec<QuotaRow>,
}

/// One of the account's submissions, on /account.
#[derive(Debug)]
struct OwnRow {
    id: i64,
    suite: String,
    method: String,
    status: &'static str,
    created_at: String,
    /// "public", "private", or "published, not scored yet".
    visibility: &'static str,
    /// Private and finished: it may be deleted.
    deletable: bool,
}

/// A suite's quota, on /account.
#[derive(Debug)]
struct QuotaRow {
    suite: String,
    count: i64,
    window_hours: String,
    left: i64,
    /// When the next place frees, while none is left.
    next_free_at: Option<String>,
}

#[derive(Debug)]
struct SessionView {
    key: String,
    client: String,
    created_at: String,
    expires_at: String,
    /// "password", or the token's label.
    opened_with: String,
    /// The session of this request.
    current: bool,
}

async fn account_page_for(
    state: &AppState,
    viewer: &Viewer,
    headers: &HeaderMap,
    new_token: Option<String>,
) -> Result<Response, WebError> {
    let Some(account) = &viewer.account else {
        return Ok(Redirect::to("/signin?next=/account").into_response());
    };
    let own = session::own_session_key(headers);
    let sessions = crate::db::sessions_of_account(&state.pool, account.id)
        .await?
        .into_iter()
        .map(|s| SessionView {
            current: own.as_deref() == Some(s.key.as_str()),
            opened_with: match (&s.token_id, &s.token_label) {
                (None, _) => "password".to_owned(),
                (Some(id), Some(l)) if !l.is_empty() => format!("token #{id} ({l})"),
                (Some(id), _) => format!("token #{id}"),
            },
            key: s.key,
            client: if s.client.is_empty() { "unknown browser".to_owned() } else { s.client },
            created_at: fmt_time(s.created_at),
            expires_at: fmt_time(s.expires_at),
        })
        .collect();
    let tokens = crate::db::tokens_of_account(&state.pool, account.id)
        .await?
        .into_iter()
        .map(|t| TokenView {
            id: t.id,
            label: t.label,
            created_at: fmt_time(t.created_at),
            revoked_at: t.revoked_at.map(fmt_time),
        })
        .collect();
    let own = api::own_json(state, account).await?;
    let page = AccountPage {
        nav: Nav::from(viewer),
        name: account.name.clone(),
        admin: account.admin,
        awaiting_approval: !account.approved,
        tokens,
        sessions,
        new_token,
        submissions: own
            .submissions
            .into_iter()
            .map(|s| OwnRow {
                visibility: match (s.public, s.published) {
                    (true, _) => "public",
                    (false, true) => "published, not scored yet",
                    (false, false) => "private",
                },
                deletable: !s.published && s.status.finished(),
                id: s.id,
                suite: s.suite,
                method: s.method,
                status: s.status.as_str(),
                created_at: fmt_time(s.created_at),
            })
            .collect(),
        quotas: own
            .quotas
            .into_iter()
            .map(|q| QuotaRow {
                suite: q.suite,
                count: q.count,
                window_hours: fmt_num(q.window_hours),
                left: q.left,
                next_free_at: q.next_free_at.map(fmt_time),
            })
            .collect(),
    };
    Ok(page.into_response())
}

async fn account_page(State(state): Shared, viewer: Viewer, headers: HeaderMap) -> Result<Response, WebError> {
    account_page_for(&state, &viewer, &headers, None).await
}

/// Ends one of the account's sessions (this browser's own too: then it is signed out).
async fn end_session(
    State(state): Shared,
    Path(key): Path<String>,
    AccountForm { account, .. }: AccountForm<CsrfForm>,
) -> Result<Response, WebError> {
    if !crate::db::end_session(&state.pool, account.id, &key).await? {
        return Err(WebError::not_found(format!("you have no session {}", clip(&key))));
    }
    tracing::info!(account = account.id.0, "session ended from /account");
    Ok(Redirect::to("/account").into_response())
}

#[derive(Debug, Deserialize)]
struct NewTokenForm {
    csrf: Option<String>,
    #[serde(default)]
    label: String,
}

/// Creates a token and shows it on the account page (this response only).
async fn create_token(
    State(state): Shared,
    headers: HeaderMap,
    AccountForm { viewer, account, form }: AccountForm<NewTokenForm>,
) -> Result<Response, WebError> {
    let token = crate::app::tokens::create_for(&state.pool, &account, &form.label).await?;
    let mut response = account_page_for(&state, &viewer, &headers, Some(token)).await?;
    // The token is in this page: keep it out of caches.
    response.headers_mut().insert(axum::http::header::CACHE_CONTROL, axum::http::HeaderValue::from_static("no-store"));
    Ok(response)
}

async fn revoke_token(
    State(state): Shared,
    Path(id): Path<String>,
    AccountForm { account, .. }: AccountForm<CsrfForm>,
) -> Result<Response, WebError> {
    let missing = || WebError::not_found(format!("you have no live token {}", clip(&id)));
    let id: i64 = id.parse().map_err(|_| missing())?;
    if !crate::app::tokens::revoke(&state.pool, account.id, id).await? {
        return Err(missing());
    }
    Ok(Redirect::to("/account").into_response())
}

async fn signout(State(state): Shared, headers: HeaderMap, _: BrowserForm<CsrfForm>) -> Result<Response, WebError> {
    let cookie = session::sign_out(&state, &headers).await?;
    Ok(([(SET_COOKIE, cookie)], Redirect::to("/")).into_response())
}

// ---- publishing ----

async fn set_publication(state: &AppState, viewer: &Viewer, id: &str, publish: bool) -> Result<Response, WebError> {
    let id = api::submission_id(id)?;
    crate::http::set_publication(state, viewer, id, publish).await?;
    Ok(Redirect::to(&format!("/submissions/{id}")).into_response())
}

async fn publish(
    State(state): Shared,
    Path(id): Path<String>,
    BrowserForm { viewer, .. }: BrowserForm<CsrfForm>,
) -> Result<Response, WebError> {
    set_publication(&state, &viewer, &id, true).await
}

async fn withdraw(
    State(state): Shared,
    Path(id): Path<String>,
    BrowserForm { viewer, .. }: BrowserForm<CsrfForm>,
) -> Result<Response, WebError> {
    set_publication(&state, &viewer, &id, false).await
}

/// Deletes the viewer's own private submission (`app::publication::delete`).
async fn delete(
    State(state): Shared,
    Path(id): Path<String>,
    AccountForm { account, .. }: AccountForm<CsrfForm>,
) -> Result<Response, WebError> {
    let id = api::submission_id(&id)?;
    crate::app::publication::delete(&state.pool, account.id, id).await?.map_err(|r| api::not_deleted(id, r))?;
    Ok(Redirect::to("/account#submissions").into_response())
}

// ---- a method's page ----

#[derive(Debug)]
struct MethodSubmission {
    id: i64,
    suite: String,
    status: &'static str,
    created_at: String,
    anonymous: bool,
    /// "public", or for the owner "private" / "published, not scored yet".
    visibility: &'static str,
    /// Its chi2 per dataset, with the ratio to the optimum ("tiny-a 120.25 (×1.0001, solved)").
    scores: Vec<String>,
}

#[derive(Debug, Template, WebTemplate)]
#[template(path = "method.html")]
struct MethodPage {
    nav: Nav,
    id: i64,
    name: String,
    owner: String,
    description: String,
    paper_url: Option<String>,
    code_url: Option<String>,
    bibtex: Option<String>,
    hardware: Option<String>,
    parameters: Option<String>,
    submissions: Vec<MethodSubmission>,
    /// The viewer owns the method (and sees its private and anonymous submissions).
    yours: bool,
}

/// A stored JSON value as text: a string as it is, anything else as compact JSON.
fn shown(v: &Value) -> Option<String> {
    match v {
        Value::Null => None,
        Value::String(s) => Some(s.clone()),
        other => Some(other.to_string()),
    }
}

async fn method_page(State(state): Shared, viewer: Viewer, Path(id): Path<String>) -> Result<MethodPage, WebError> {
    let id: i64 = id.parse().map_err(|_| WebError::not_found(format!("there is no method '{}'", clip(&id))))?;
    let v = api::method_json(&state, &viewer, id).await?;
    Ok(MethodPage::from_view(Nav::from(&viewer), id, &v))
}

impl MethodPage {
    /// The page of the API's answer for a method, for the viewer in `nav`.
    fn from_view(nav: Nav, id: i64, v: &MethodView) -> Self {
        let url = |u: &Option<String>| u.clone().filter(|u| u.starts_with("https://") || u.starts_with("http://"));
        // Account names are unique: the viewer owns the method when the names match.
        let yours = nav.account.as_deref() == Some(v.owner.as_str());
        let submissions = v
            .submissions
            .iter()
            .map(|s| MethodSubmission {
                id: s.id,
                suite: s.suite.clone().unwrap_or_default(),
                status: s.status.as_str(),
                created_at: fmt_time(s.created_at),
                anonymous: s.anonymous,
                visibility: match (s.public, s.published) {
                    (true, _) => "public",
                    (_, true) => "published, shown once scored",
                    _ => "private",
                },
                scores: s
                    .scores
                    .iter()
                    .map(|c| {
                        let ratio = c.chi2_ratio_optimum.map(|r| format!("×{} of the optimum", fmt_num(r)));
                        let solved = c.solved.map(|s| if s { "solved" } else { "not solved" }.to_owned());
                        let detail: Vec<String> = ratio.into_iter().chain(solved).collect();
                        let chi2 = c.chi2.map_or_else(|| NONE.to_owned(), fmt_num);
                        if detail.is_empty() {
                            format!("{} {chi2}", c.dataset)
                        } else {
                            format!("{} {chi2} ({})", c.dataset, detail.join(", "))
                        }
                    })
                    .collect(),
            })
            .collect();
        MethodPage {
            nav,
            id,
            name: v.name.clone(),
            owner: v.owner.clone(),
            description: v.description.clone(),
            paper_url: url(&v.paper_url),
            code_url: url(&v.code_url),
            bibtex: v.bibtex.clone(),
            hardware: shown(&v.hardware),
            parameters: shown(&v.parameters),
            submissions,
            yours,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::http::session::same_origin;
    use crate::model::AccountId;
    use askama::Template;

    /// The API's answer for method 3, with `submissions` (each with the keys the pages do not read).
    fn method_view(mut submissions: Value) -> MethodView {
        for s in submissions.as_array_mut().unwrap() {
            for key in ["finished_at", "hardware", "parameters", "reference_seconds"] {
                s[key] = Value::Null;
            }
        }
        serde_json::from_value(serde_json::json!({
            "id": 3, "name": "Ada's <solver>", "owner": "ada", "created_at": 0,
            "description": "Gauss-Newton with <care>.", "paper_url": "https://example.org/paper",
            "code_url": "javascript:alert(1)", "bibtex": "@misc{ada,\n  title = {<Ada>}\n}",
            "hardware": {"cpu": "Test CPU", "cores": 8}, "parameters": "iterations = 20",
            "submissions": submissions,
        }))
        .unwrap()
    }

    #[test]
    fn method_page_snapshot_for_anybody_and_for_its_owner() {
        let public = serde_json::json!([
            {"id": 9, "suite": "tiny-2d", "status": "done", "anonymous": false, "published": true, "public": true,
             "created_at": 1_700_000_000_000_i64},
        ]);
        let page = MethodPage::from_view(Nav::default(), 3, &method_view(public));
        insta::assert_snapshot!("method_page_public", page.render().unwrap());
        let mine = serde_json::json!([
            {"id": 11, "suite": "tiny-2d", "status": "queued", "anonymous": true, "published": true, "public": false,
             "created_at": 1_700_000_100_000_i64},
            {"id": 10, "suite": "tiny-2d", "status": "done", "anonymous": false, "published": false, "public": false,
             "created_at": 1_700_000_050_000_i64},
            {"id": 9, "suite": "tiny-2d", "status": "done", "anonymous": false, "published": true, "public": true,
             "created_at": 1_700_000_000_000_i64},
        ]);
        let nav =
            Nav { account: Some("ada".into()), account_id: Some(AccountId(1)), csrf: "c".repeat(64), admin: false };
        let page = MethodPage::from_view(nav, 3, &method_view(mine));
        assert!(page.yours);
        insta::assert_snapshot!("method_page_of_its_owner", page.render().unwrap());
    }

    #[test]
    fn signin_page_snapshot() {
        let page = SigninPage {
            nav: Nav { account: None, account_id: None, csrf: "b".repeat(64), admin: false },
            next: "/suites/tiny-2d".into(),
            name: "ada".into(),
            error: Some("That name and password do not match an account.".into()),
        };
        insta::assert_snapshot!(page.render().unwrap());
    }

    #[test]
    fn signup_page_snapshot() {
        let page = SignupPage {
            nav: Nav { account: None, account_id: None, csrf: "b".repeat(64), admin: false },
            name: "ada <".into(),
            min_password: crate::app::accounts::MIN_PASSWORD,
            error: Some("the two passwords differ".into()),
            signup: "approve",
        };
        insta::assert_snapshot!(page.render().unwrap());
    }

    #[test]
    fn account_page_snapshot_with_a_new_token() {
        let token = |id: i64, label: &str, revoked: Option<i64>| TokenView {
            id,
            label: label.into(),
            created_at: fmt_time(1_700_000_000_000 + id),
            revoked_at: revoked.map(fmt_time),
        };
        let page = AccountPage {
            nav: Nav {
                account: Some("ada".into()),
                account_id: Some(AccountId(1)),
                csrf: "c".repeat(64),
                admin: false,
            },
            name: "ada".into(),
            admin: true,
            awaiting_approval: true,
            tokens: vec![token(1, "laptop", Some(1_700_000_500_000)), token(2, "CI <x>", None)],
            sessions: vec![
                SessionView {
                    key: "0123456789abcdef".into(),
                    client: "Mozilla/5.0 <b>".into(),
                    created_at: fmt_time(1_700_000_000_000),
                    expires_at: fmt_time(1_702_592_000_000),
                    opened_with: "password".into(),
                    current: true,
                },
                SessionView {
                    key: "fedcba9876543210".into(),
                    client: "curl/8".into(),
                    created_at: fmt_time(1_700_000_100_000),
                    expires_at: fmt_time(1_702_592_100_000),
                    opened_with: "token #2 (CI <x>)".into(),
                    current: false,
                },
            ],
            new_token: Some(format!("mb_{}", "0".repeat(64))),
            submissions: vec![
                OwnRow {
                    id: 12,
                    suite: "hidden-2d".into(),
                    method: "Ada's <GN>".into(),
                    status: "done",
                    created_at: fmt_time(1_700_000_200_000),
                    visibility: "private",
                    deletable: true,
                },
                OwnRow {
                    id: 11,
                    suite: "tiny-2d".into(),
                    method: "Ada's <GN>".into(),
                    status: "done",
                    created_at: fmt_time(1_700_000_100_000),
                    visibility: "public",
                    deletable: false,
                },
            ],
            quotas: vec![QuotaRow {
                suite: "hidden-2d".into(),
                count: 3,
                window_hours: "24".into(),
                left: 0,
                next_free_at: Some(fmt_time(1_700_086_600_000)),
            }],
        };
        insta::assert_snapshot!(page.render().unwrap());
    }

    #[test]
    fn sign_in_returns_only_to_this_site() {
        assert_eq!(local_path(Some("/submissions/3")), "/submissions/3");
        assert_eq!(local_path(Some("//evil.example/x")), "/");
        assert_eq!(local_path(Some("https://evil.example/")), "/");
        assert_eq!(local_path(Some("/\\evil")), "/");
        assert_eq!(local_path(None), "/");
        // Browsers drop tabs and newlines: "/\t/host" would be "//host".
        for bad in ["/\t/evil.example/", "/\n/evil.example", "/\r\nSet-Cookie: x", "/caf\u{e9}", "/ x"] {
            assert_eq!(local_path(Some(bad)), "/", "{bad:?}");
        }
        assert_eq!(local_path(Some("/suites/a?metric=chi2&x=%09")), "/suites/a?metric=chi2&x=%09");
    }

    #[test]
    fn forms_from_other_sites_are_refused() {
        let mut h = HeaderMap::new();
        h.insert(axum::http::header::HOST, "127.0.0.1:8080".parse().unwrap());
        assert!(same_origin(&h).is_ok(), "no Origin: an old browser or a script");
        h.insert(axum::http::header::ORIGIN, "http://127.0.0.1:8080".parse().unwrap());
        assert!(same_origin(&h).is_ok());
        h.insert(axum::http::header::ORIGIN, "https://evil.example".parse().unwrap());
        assert_eq!(same_origin(&h).unwrap_err().status, StatusCode::FORBIDDEN);
    }
}

// ---- a challenge participant's instances ----

/// A challenge suite's page for a participant: the button that asks for
/// their instance set (a POST: a GET never starts anybody's clock; a worker
/// draws it), then its downloads and deadline.
#[derive(Debug, Template, WebTemplate)]
#[template(path = "instances.html")]
pub struct InstancesPage {
    pub nav: Nav,
    pub slug: String,
    pub name: String,
    pub instances: i64,
    pub poses: usize,
    pub deadline_hours: String,
    pub set: Option<InstanceSetView>,
}

#[derive(Debug)]
pub struct InstanceSetView {
    /// `None` while a worker draws the set.
    pub issued: Option<String>,
    pub deadline: Option<String>,
    pub closed: bool,
    pub error: Option<String>,
    pub datasets: Vec<InstanceView>,
}

#[derive(Debug)]
pub struct InstanceView {
    pub slug: String,
    pub poses: i64,
    pub edges: i64,
    pub ready: bool,
}

async fn challenge_suite(
    state: &AppState,
    slug: &str,
) -> Result<(crate::db::Suite, crate::app::challenges::Challenge), WebError> {
    let suite = api::find_suite(state, slug).await?;
    let mut conn = state.pool.acquire().await?;
    match crate::app::challenges::of(&mut conn, suite.id).await.map_err(HttpError::internal)? {
        Some(rules) => Ok((suite, rules)),
        None => Err(WebError::not_found(format!("suite '{}' is not a challenge", clip(slug)))),
    }
}

async fn instances_page(
    State(state): Shared,
    viewer: Viewer,
    Path(slug): Path<String>,
) -> Result<InstancesPage, WebError> {
    let (suite, rules) = challenge_suite(&state, &slug).await?;
    let set = match viewer.id() {
        Some(account) => {
            let mut conn = state.pool.acquire().await?;
            crate::app::challenges::set_of(&mut conn, suite.id, account).await?
        }
        None => None,
    };
    let now = crate::db::now_ms();
    Ok(InstancesPage {
        nav: Nav::from(&viewer),
        slug: suite.slug,
        name: suite.name,
        instances: rules.instances,
        poses: rules.generator.poses,
        deadline_hours: fmt_num(rules.deadline_hours),
        set: set.map(|set| InstanceSetView {
            issued: set.issued_at.map(fmt_time),
            deadline: set.deadline_at.map(fmt_time),
            closed: set.closed(now),
            error: set.error.clone(),
            datasets: set
                .datasets
                .iter()
                .map(|d| InstanceView {
                    slug: d.slug.clone(),
                    poses: d.poses,
                    edges: d.edges,
                    ready: d.ready_at.is_some(),
                })
                .collect(),
        }),
    })
}

/// Asks for the participant's instance set (once; later posts change nothing).
async fn issue_instances(
    State(state): Shared,
    Path(slug): Path<String>,
    AccountForm { account, .. }: AccountForm<CsrfForm>,
) -> Result<Response, WebError> {
    let (suite, _) = challenge_suite(&state, &slug).await?;
    crate::app::challenges::request(&state.pool, &suite, account.id, true).await.map_err(HttpError::internal)?;
    state.wake.notify_one();
    Ok(Redirect::to(&format!("/suites/{}/instances", suite.slug)).into_response())
}
