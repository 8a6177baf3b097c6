//! The submit form, and its upload (refusals keep what was typed).

use askama::Template;
use askama_web::WebTemplate;
use axum::extract::multipart::MultipartRejection;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Multipart, Query, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Redirect, Response};
use serde::Deserialize;
use serde_json::Value;

use crate::http::api::{self};
use crate::http::session::{self, Viewer};
use crate::http::{AppState, HttpError, read_submission_form, views};

use super::dataset::accepts_in_words;
use super::{Nav, Shared, WebError};

#[derive(Debug, Default)]
pub(super) struct FormValues {
    pub(super) suite: String,
    /// "files" or "code".
    pub(super) kind: String,
    pub(super) method: String,
    pub(super) description: String,
    pub(super) paper_url: String,
    pub(super) code_url: String,
    pub(super) bibtex: String,
    pub(super) hardware: String,
    pub(super) parameters: String,
    pub(super) reference_seconds: String,
    /// Seconds per dataset, one `<dataset> <seconds>` a line.
    pub(super) timings: String,
    pub(super) reference_timings: String,
    pub(super) publish: bool,
    pub(super) anonymous: bool,
    pub(super) same_parameters: bool,
    pub(super) allow_duplicate: bool,
}

impl FormValues {
    /// The typed values of a read form (never the token or the file).
    fn from_fields(fields: &serde_json::Map<String, Value>) -> Self {
        let text = |key: &str| match fields.get(key) {
            Some(Value::String(s)) => s.clone(),
            Some(Value::Number(n)) => n.to_string(),
            // Seconds per dataset, as the form takes them again.
            Some(Value::Object(m)) => m.iter().map(|(slug, s)| format!("{slug} {s}\n")).collect(),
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
            timings: text("timings"),
            reference_timings: text("reference_timings"),
            publish: fields.get("publish") == Some(&Value::Bool(true)),
            anonymous: fields.get("anonymous") == Some(&Value::Bool(true)),
            same_parameters: fields.get("same_parameters") == Some(&Value::Bool(true)),
            allow_duplicate: fields.get("allow_duplicate") == Some(&Value::Bool(true)),
        }
    }
}

#[derive(Debug)]
pub(super) struct SuiteChoice {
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
pub(super) struct SubmitPage {
    nav: Nav,
    suites: Vec<SuiteChoice>,
    values: FormValues,
    error: Option<String>,
}

#[derive(Debug, Deserialize)]
pub(super) struct SubmitQuery {
    suite: Option<String>,
}

pub(super) async fn submit_form_page(
    state: &AppState,
    nav: Nav,
    values: FormValues,
    error: Option<String>,
) -> Result<SubmitPage, WebError> {
    let suites = api::suite_views(state, nav.account_id).await?;
    Ok(SubmitPage::new(nav, suites, values, error))
}

impl SubmitPage {
    pub(super) fn new(nav: Nav, suites: Vec<views::SuiteView>, values: FormValues, error: Option<String>) -> Self {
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

pub(super) async fn submit_page(
    State(state): Shared,
    viewer: Viewer,
    query: Result<Query<SubmitQuery>, QueryRejection>,
) -> Result<SubmitPage, WebError> {
    let Query(q) = query.map_err(|e| WebError::new(StatusCode::BAD_REQUEST, e.body_text()))?;
    let values = FormValues { suite: q.suite.unwrap_or_default(), ..FormValues::default() };
    submit_form_page(&state, Nav::from(&viewer), values, None).await
}

/// The form again, with the refusal and what the user typed.
pub(super) async fn refused(state: &AppState, nav: Nav, error: HttpError, values: FormValues) -> Response {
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
pub(super) async fn submit_upload(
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
    let uploader = crate::http::Uploader::Form { viewer: &viewer, headers: &headers };
    let (form, caller) = match read_submission_form(&state, mp, uploader).await {
        Ok(read) => read,
        Err(r) => return refused(&state, nav(), r.error, FormValues::from_fields(&r.fields)).await,
    };
    let values = FormValues::from_fields(&form.fields);
    let outcome = crate::http::submit_as(&state, &caller, form).await.map(|a| (a.id, caller));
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
