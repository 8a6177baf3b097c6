//! The OpenAPI document of /api/v1: the paths come from the router (each
//! route's `#[utoipa::path]`, registered once by `api::router`); what holds
//! for every operation is added here.

use std::sync::LazyLock;

use serde_json::Value;
use utoipa::{Modify, OpenApi};

/// The document's head: what the router's paths are added to.
#[derive(Debug, OpenApi)]
#[openapi(
    info(
        title = "mapbench",
        description = "Benchmark problems for map optimization, submissions of posterior maps, and their scores. \
                       Writes need `Authorization: Bearer TOKEN` (`mapbench token create`, or /account)."
    ),
    modifiers(&BearerAuth)
)]
pub(super) struct ApiDoc;

/// What holds for every operation, written once instead of on each: the
/// answers any of them may give, and the links from one operation's answer
/// to the next (so that a client, or Schemathesis's stateful phase, can
/// follow an upload to its status, a suite to its datasets).
#[derive(Debug)]
struct Contract;

impl Modify for Contract {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::{ContentBuilder, Ref, RefOr, ResponseBuilder};
        let error = |what: &str| {
            ResponseBuilder::new()
                .description(what)
                .content(
                    "application/json",
                    ContentBuilder::new().schema(Some(Ref::from_schema_name("ErrorBody"))).build(),
                )
                .build()
        };
        for (path, item) in doc.paths.paths.iter_mut() {
            if !path.starts_with("/api/v1/") || path == "/api/v1/openapi.json" || path == "/api/v1/healthz" {
                continue;
            }
            for op in [&mut item.get, &mut item.post, &mut item.delete].into_iter().flatten() {
                for p in op.parameters.iter_mut().flatten() {
                    if let Some(schema) = parameter_schema(&p.name) {
                        p.schema = Some(RefOr::T(schema));
                    }
                }
                let answers = &mut op.responses.responses;
                let mut add = |code: &str, what: &str| {
                    answers.entry(code.to_owned()).or_insert_with(|| RefOr::T(error(what)));
                };
                add("400", "the URL or the body cannot be read (a NUL in the URL, a malformed body)");
                add("401", "a token is needed, or the one sent is not valid (a public read with no token is answered)");
                add("429", "too many requests from this client: Retry-After says when to come back");
                if op.request_body.is_some() {
                    add("415", "the body is not of the media type the operation takes");
                    add("422", "the body reads, but a value in it is not what the operation takes");
                }
                if path.starts_with("/api/v1/admin/") {
                    add("409", "the action does not apply to it now (a baseline, or a job of it is running)");
                }
            }
        }
        link(
            doc,
            "/api/v1/submissions",
            "post",
            "202",
            &[
                ("status", "submission", "id", "$response.body#/id"),
                ("publish", "publish", "id", "$response.body#/id"),
                ("withdraw", "withdraw", "id", "$response.body#/id"),
            ],
        );
        link(doc, "/api/v1/suites", "get", "200", &[("suite", "suite", "slug", "$response.body#/suites/0/slug")]);
        link(
            doc,
            "/api/v1/suites/{slug}",
            "get",
            "200",
            &[
                ("leaderboard", "leaderboard", "slug", "$request.path.slug"),
                ("dataset", "dataset", "slug", "$response.body#/datasets/0/slug"),
                ("problem", "problem", "slug", "$response.body#/datasets/0/slug"),
            ],
        );
        link(
            doc,
            "/api/v1/datasets/{slug}",
            "get",
            "200",
            &[
                ("problem", "problem", "slug", "$request.path.slug"),
                ("truth", "truth_file", "slug", "$request.path.slug"),
            ],
        );
        link(doc, "/api/v1/submissions/{id}", "get", "200", &[("method", "method", "id", "$response.body#/method_id")]);
    }
}

/// The document as served, built once from the router's paths.
pub fn served() -> &'static Value {
    static DOCUMENT: LazyLock<Value> = LazyLock::new(|| {
        let mut doc = super::router().into_openapi();
        Contract.modify(&mut doc);
        with_camel_case_links(serde_json::to_value(doc).unwrap_or_default())
    });
    &DOCUMENT
}

/// utoipa 5 writes a link's fields in snake case (`operation_id`); OpenAPI's
/// are camel case (`operationId`), so they are renamed here.
fn with_camel_case_links(mut doc: Value) -> Value {
    let operations = doc.get_mut("paths").and_then(Value::as_object_mut).into_iter().flat_map(|p| p.values_mut());
    for op in operations.filter_map(Value::as_object_mut).flat_map(|item| item.values_mut()) {
        let answers = op.get_mut("responses").and_then(Value::as_object_mut).into_iter().flat_map(|r| r.values_mut());
        for link in
            answers.filter_map(|a| a.get_mut("links")).filter_map(Value::as_object_mut).flat_map(|l| l.values_mut())
        {
            if let Some(l) = link.as_object_mut() {
                for (from, to) in [
                    ("operation_id", "operationId"),
                    ("operation_ref", "operationRef"),
                    ("request_body", "requestBody"),
                ] {
                    if let Some(v) = l.remove(from) {
                        l.insert(to.to_owned(), v);
                    }
                }
            }
        }
    }
    doc
}

/// The values a parameter takes, where the handlers' types say less: a slug
/// (`import::check_slug`), a leaderboard's format and metric. Anything else
/// is refused (400, or the 404 of a slug that is no suite's or dataset's).
fn parameter_schema(name: &str) -> Option<utoipa::openapi::schema::Schema> {
    use utoipa::openapi::schema::{ObjectBuilder, Schema, Type};
    let text = || ObjectBuilder::new().schema_type(Type::String);
    let choice = |values: Vec<&str>| Schema::Object(text().enum_values(Some(values)).build());
    match name {
        "slug" => Some(Schema::Object(text().pattern(Some("^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")).build())),
        "format" => Some(choice(vec!["", "json", "csv"])),
        "metric" => {
            let keys = std::iter::once("").chain(crate::metrics::ranked_metrics().map(|m| m.key)).collect();
            Some(choice(keys))
        }
        _ => None,
    }
}

/// Adds links (name, operationId, parameter, expression) to an operation's answer.
fn link(
    doc: &mut utoipa::openapi::OpenApi,
    path: &str,
    method: &str,
    status: &str,
    links: &[(&str, &str, &str, &str)],
) {
    use utoipa::openapi::RefOr;
    use utoipa::openapi::link::LinkBuilder;
    let Some(item) = doc.paths.paths.get_mut(path) else { return };
    let op = match method {
        "get" => item.get.as_mut(),
        "post" => item.post.as_mut(),
        _ => item.delete.as_mut(),
    };
    let Some(RefOr::T(response)) = op.and_then(|op| op.responses.responses.get_mut(status)) else { return };
    for (name, operation, parameter, expression) in links {
        let l = LinkBuilder::new().operation_id(*operation).parameter(*parameter, *expression).build();
        response.links.insert((*name).to_owned(), RefOr::T(l));
    }
}

/// Declares the bearer token scheme the paths name.
#[derive(Debug)]
struct BearerAuth;

impl Modify for BearerAuth {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
        let components = doc.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "token",
            SecurityScheme::Http(
                HttpBuilder::new().scheme(HttpAuthScheme::Bearer).description(Some("an API token")).build(),
            ),
        );
    }
}
