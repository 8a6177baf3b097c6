//! The prologue of every form a browser posts, written once: the form comes
//! from this site (a cross-site Origin is refused), it carries the CSRF value
//! of this browser (see `session`), and, as the route needs, the browser is
//! signed in or is an admin's. A handler takes one of the extractors below
//! instead of `Form`, so no form can forget a check.
//!
//! The order of the checks is the order of the answers: a cross-site post is
//! refused before its body is read; an admin route tells a non-admin so
//! before it looks at the CSRF value (as the API's admin routes do).

use std::sync::Arc;

use axum::Form;
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::StatusCode;
use serde::de::DeserializeOwned;

use super::WebError;
use crate::db::Account;
use crate::http::session::{Viewer, same_origin};
use crate::http::{AppState, HttpError, api};

/// A form's CSRF field: every form the pages post has one, named "csrf".
pub trait CsrfField {
    fn csrf(&self) -> Option<&str>;
}

/// A form from a browser of this site with its CSRF value: anybody's
/// (signing in and up, signing out).
#[derive(Debug)]
pub struct BrowserForm<T> {
    pub viewer: Viewer,
    pub form: T,
}

/// A form from a signed-in browser of this site: 401 for anybody else.
#[derive(Debug)]
pub struct AccountForm<T> {
    pub viewer: Viewer,
    pub account: Account,
    pub form: T,
}

/// A form from an admin's browser on this site: 401 signed out, 403 for
/// anybody but an admin.
#[derive(Debug)]
pub struct AdminForm<T> {
    pub admin: Account,
    pub form: T,
}

/// Same origin, then the viewer, then the body: the checks shared by all three.
async fn read<T: DeserializeOwned>(req: Request, state: &Arc<AppState>) -> Result<(Viewer, T), WebError> {
    let (mut parts, body) = req.into_parts();
    same_origin(&parts.headers)?;
    let viewer = Viewer::from_request_parts(&mut parts, state).await?;
    let Form(form) = Form::<T>::from_request(Request::from_parts(parts, body), state)
        .await
        .map_err(|rejection| WebError::new(rejection.status(), format!("the form: {}", rejection.body_text())))?;
    Ok((viewer, form))
}

impl<T: DeserializeOwned + CsrfField + Send> FromRequest<Arc<AppState>> for BrowserForm<T> {
    type Rejection = WebError;

    async fn from_request(req: Request, state: &Arc<AppState>) -> Result<Self, Self::Rejection> {
        let (viewer, form) = read::<T>(req, state).await?;
        viewer.check_csrf(form.csrf())?;
        Ok(BrowserForm { viewer, form })
    }
}

impl<T: DeserializeOwned + CsrfField + Send> FromRequest<Arc<AppState>> for AccountForm<T> {
    type Rejection = WebError;

    async fn from_request(req: Request, state: &Arc<AppState>) -> Result<Self, Self::Rejection> {
        let BrowserForm { viewer, form } = BrowserForm::<T>::from_request(req, state).await?;
        let account =
            viewer.account.clone().ok_or_else(|| HttpError::new(StatusCode::UNAUTHORIZED, "sign in first"))?;
        Ok(AccountForm { viewer, account, form })
    }
}

impl<T: DeserializeOwned + CsrfField + Send> FromRequest<Arc<AppState>> for AdminForm<T> {
    type Rejection = WebError;

    async fn from_request(req: Request, state: &Arc<AppState>) -> Result<Self, Self::Rejection> {
        let (viewer, form) = read::<T>(req, state).await?;
        let admin = api::admin_of(&viewer)?.clone();
        viewer.check_csrf(form.csrf())?;
        Ok(AdminForm { admin, form })
    }
}

/// The form that is only its CSRF value (a button).
#[derive(Debug, serde::Deserialize)]
pub struct CsrfForm {
    csrf: Option<String>,
}

/// Implements [`CsrfField`] for forms whose field is `csrf: Option<String>`.
macro_rules! csrf_field {
    ($($form:ty),* $(,)?) => {
        $(impl $crate::http::web::forms::CsrfField for $form {
            fn csrf(&self) -> Option<&str> {
                self.csrf.as_deref()
            }
        })*
    };
}
pub(crate) use csrf_field;

csrf_field!(CsrfForm);
