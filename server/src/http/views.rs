//! What the API answers, one type per answer: the handlers serialize these,
//! and the OpenAPI document at /api/v1/openapi.json is generated from the
//! same types (`ApiDoc`), so the two cannot drift apart.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::{OpenApi, ToSchema};

pub use super::api::{DatasetView, SuiteView};
use crate::db::queue::Counts;
use crate::db::{TokenRow, TracePoint};
use crate::leaderboard::{Cell, Curve};
use crate::model::{Kind, Status, TimedBy};
use crate::moderation::SuiteRerun;

/// Every error: a status and this body.
#[derive(Debug, Serialize, ToSchema)]
pub struct ErrorBody {
    /// What went wrong, where, and why.
    pub error: String,
    /// The request's id (its `x-request-id`), which the server's log lines of it name.
    pub request_id: String,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Health {
    /// Always "ok": the process answers.
    pub status: String,
    pub jobs: Counts,
    pub evaluator_version: String,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Suites {
    pub suites: Vec<SuiteView>,
}

/// A leaderboard: rows in rank order, one value per dataset column.
#[derive(Debug, Serialize, ToSchema)]
pub struct LeaderboardView {
    pub suite: String,
    /// The metric ranked by (`?metric=`).
    pub metric: String,
    pub metric_label: String,
    pub lower_is_better: bool,
    /// The dataset slugs, in column order.
    pub datasets: Vec<String>,
    pub rows: Vec<BoardRow>,
    /// Robustness suites only: the fraction solved per noise level.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robustness: Option<RobustnessView>,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct BoardRow {
    /// Competition rank (1, 1, 3, ...); null for the ground-truth row.
    pub rank: Option<usize>,
    pub method: String,
    /// Null for the ground-truth row.
    pub submission_id: Option<i64>,
    pub baseline: bool,
    pub ground_truth: bool,
    pub average_rank: Option<f64>,
    /// The value and per-dataset rank, by dataset slug.
    pub values: BTreeMap<String, Cell>,
    /// Null for a baseline and for an anonymous submission (to anybody but its owner).
    pub method_id: Option<i64>,
    pub anonymous: bool,
    /// False only in the owner's own view of a private submission.
    pub public: bool,
    /// Who measured the row's seconds: "submitter" (self-reported),
    /// "server" (a baseline's native solver) or "sandbox" (the server ran a
    /// WASI module: a code submission or the gn-wasi baseline); null for
    /// the ground-truth row.
    pub timed_by: Option<&'static str>,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct RobustnessView {
    /// Noise levels (rotation sigma, rad), ascending.
    pub levels: Vec<f64>,
    pub datasets_per_level: Vec<usize>,
    /// Best AUC first.
    pub curves: Vec<Curve>,
}

/// The answer to an accepted upload (202).
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct Accepted {
    pub id: i64,
    /// Poll it until "status" is "done" or "failed".
    pub status_url: String,
}

/// A submission's status and per-dataset scores, as the caller may see them.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct SubmissionView {
    pub id: i64,
    pub suite: String,
    pub same_parameters: bool,
    /// Scored and on the leaderboard.
    pub ranked: bool,
    /// Why a scored submission is not ranked (its scores still show here).
    pub unranked_because: Option<String>,
    pub method: String,
    pub baseline: bool,
    /// Null when anonymous (to anybody but the owner).
    pub method_id: Option<i64>,
    /// Null when anonymous (to anybody but the owner) and for baselines.
    pub owner: Option<String>,
    pub anonymous: bool,
    pub published: bool,
    /// Milliseconds since 1970.
    pub published_at: Option<i64>,
    pub public: bool,
    /// The caller owns it (and may publish or withdraw it).
    pub yours: bool,
    pub hidden: bool,
    pub hidden_reason: Option<String>,
    pub description: String,
    pub paper_url: Option<String>,
    pub code_url: Option<String>,
    pub bibtex: Option<String>,
    /// As submitted: any JSON value (an object, or text).
    pub hardware: Value,
    /// As submitted: any JSON value (an object, or text).
    pub parameters: Value,
    pub reference_seconds: Option<f64>,
    /// "queued", "running", "done" or "failed".
    pub status: Status,
    pub error: Option<String>,
    /// Milliseconds since 1970.
    pub created_at: i64,
    pub finished_at: Option<i64>,
    pub results: Vec<DatasetResult>,
    /// "files" (posteriors uploaded) or "code" (a WASI module the server ran).
    pub kind: Kind,
    /// Who measured the results' seconds: "submitter", "server" (a native
    /// baseline) or "sandbox" (the server ran a module).
    pub timed_by: TimedBy,
    /// A module's run on each dataset (code submissions and the WASI baseline).
    pub runs: Vec<CodeRun>,
}

/// One run of a module on one dataset.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct CodeRun {
    pub dataset: String,
    /// Wall seconds, measured by the server.
    pub seconds: f64,
    /// Why the run gave no scored posterior (a trap, a limit, an exit status,
    /// output that is no posterior of the problem); null when it did.
    pub error: Option<String>,
    /// The start of its stderr (64 KiB): to its owner only, and never on a
    /// suite whose problems are hidden (the module may have printed the problem).
    pub log: Option<String>,
}

/// One dataset's scores.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct DatasetResult {
    pub dataset: String,
    pub solved: Option<bool>,
    /// Seconds as reported by the submitter, or measured by the server (see the submission's `timed_by`).
    pub seconds: Option<f64>,
    /// The evaluation's numbers, flat: chi2, chi2_ratio, mse_xy, rmse_xy,
    /// ..., the `_optimum` comparisons and `evaluator_version`. The keys that
    /// would locate single vertices of a hidden truth are left out.
    #[serde(flatten)]
    pub scores: BTreeMap<String, Value>,
    /// The convergence trace (chi2 and MSE per snapshot; chi2 per iteration for a baseline).
    pub trace: Vec<TracePoint>,
    /// Per-step timing of an online method.
    pub steps: Option<StepTiming>,
}

#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct StepTiming {
    pub steps: i64,
    pub total_seconds: f64,
    /// Amortised.
    pub mean_seconds: f64,
    /// Worst case.
    pub max_seconds: f64,
    pub p99_seconds: f64,
    /// Every step's seconds.
    #[schema(value_type = Vec<f64>)]
    pub seconds: Value,
}

/// The answer to publish and withdraw.
#[derive(Debug, Serialize, ToSchema)]
pub struct Publication {
    pub id: i64,
    pub published: bool,
    pub published_at: Option<i64>,
    pub public: bool,
    pub status: Status,
}

/// A method: who made it, how to cite it, and its submissions the caller may see.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct MethodView {
    pub id: i64,
    pub name: String,
    pub owner: String,
    pub created_at: i64,
    pub description: String,
    pub paper_url: Option<String>,
    pub code_url: Option<String>,
    pub bibtex: Option<String>,
    pub hardware: Value,
    pub parameters: Value,
    pub submissions: Vec<MethodSubmission>,
}

#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct MethodSubmission {
    pub id: i64,
    pub suite: Option<String>,
    pub status: Status,
    pub anonymous: bool,
    pub published: bool,
    pub public: bool,
    pub created_at: i64,
    pub finished_at: Option<i64>,
    pub hardware: Value,
    pub parameters: Value,
    pub reference_seconds: Option<f64>,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Tokens {
    pub account: String,
    pub tokens: Vec<TokenRow>,
}

/// A new token: the only time it is shown.
#[derive(Debug, Serialize, ToSchema)]
pub struct NewTokenView {
    pub token: String,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Revoked {
    pub id: i64,
    pub revoked: bool,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Hidden {
    pub id: i64,
    pub hidden: bool,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Deleted {
    pub id: i64,
    pub deleted: bool,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Requeued {
    pub id: i64,
    /// "queued".
    pub status: Status,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct SuiteRequeued {
    pub suite: String,
    /// The version that will make the new scores.
    pub evaluator_version: String,
    pub queued: SuiteRerun,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Ready {
    /// "ready" (200) or "not ready" (503).
    pub status: String,
    /// 200: the migrations applied.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub migrations: Option<i64>,
    /// 503: why not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// A challenge suite's rules, and where a participant gets their instances.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct ChallengeView {
    #[serde(flatten)]
    pub rules: crate::challenges::Challenge,
    pub instances_url: String,
}

/// Where a participant's instance set is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum SetStatus {
    /// A worker is drawing the set: ask again in a moment.
    Drawing,
    Ready,
    /// See "error".
    Failed,
}

/// A participant's instance set of a challenge suite.
#[derive(Debug, Serialize, ToSchema)]
pub struct InstancesView {
    pub suite: String,
    pub status: SetStatus,
    /// When a worker drew the set (the clock's start), Unix ms.
    pub issued_at: Option<i64>,
    /// Uploads are refused after this (Unix ms).
    pub deadline_at: Option<i64>,
    /// The deadline has passed.
    pub closed: bool,
    pub error: Option<String>,
    /// Each instance: download its problem, upload its posterior as `<slug>.g2o`.
    pub datasets: Vec<DatasetView>,
}

impl InstancesView {
    pub fn new(suite: &crate::db::Suite, set: &crate::challenges::InstanceSet, now_ms: i64) -> Self {
        InstancesView {
            suite: suite.slug.clone(),
            status: match (set.drawn(), &set.error) {
                (true, _) => SetStatus::Ready,
                (false, Some(_)) => SetStatus::Failed,
                (false, None) => SetStatus::Drawing,
            },
            issued_at: set.issued_at,
            deadline_at: set.deadline_at,
            closed: set.closed(now_ms),
            error: set.error.clone(),
            datasets: set.datasets.iter().map(|d| DatasetView::new(d, suite)).collect(),
        }
    }
}

/// The body of POST /api/v1/submissions: a multipart form of these two parts only.
#[derive(Debug, ToSchema, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubmissionUpload {
    /// The submission's metadata, as JSON.
    pub meta: crate::submission::Meta,
    /// A zip or tar.gz with one `<dataset>.g2o` per dataset (and optional timings and traces), one
    /// `.g2o` file for a one-dataset suite, or for a code submission the `.wasm` module.
    #[schema(value_type = String, format = Binary)]
    pub archive: Vec<u8>,
}

/// The OpenAPI document.
#[derive(Debug, OpenApi)]
#[openapi(
    info(
        title = "mapbench",
        description = "Benchmark problems for map optimization, submissions of posterior maps, and their scores. \
                       Writes need `Authorization: Bearer TOKEN` (`mapbench token create`, or /account)."
    ),
    paths(
        super::api::healthz,
        super::api::suites,
        super::api::suite,
        super::api::instances,
        super::api::leaderboard,
        super::api::dataset,
        super::api::problem,
        super::api::truth_file,
        super::api::create_submission,
        super::api::submission,
        super::api::publish,
        super::api::withdraw,
        super::api::method,
        super::api::list_tokens,
        super::api::create_token,
        super::api::revoke_token,
        super::api::admin_hide,
        super::api::admin_unhide,
        super::api::admin_delete,
        super::api::admin_rerun,
        super::api::admin_rerun_suite,
        super::api::openapi,
        super::observe::readyz,
        super::observe::metrics,
    ),
    modifiers(&BearerAuth, &Contract)
)]
pub struct ApiDoc;

/// What holds for every operation, written once instead of on each: the
/// answers any of them may give, and the links from one operation's answer
/// to the next (so that a client, or Schemathesis's stateful phase, can
/// follow an upload to its status, a suite to its datasets).
#[derive(Debug)]
struct Contract;

impl utoipa::Modify for Contract {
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

/// The document as served. utoipa 5 writes a link's fields in snake case
/// (`operation_id`); OpenAPI's are camel case (`operationId`), so they are
/// renamed here.
pub fn document() -> Value {
    let mut doc = serde_json::to_value(ApiDoc::openapi()).unwrap_or_default();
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

impl utoipa::Modify for BearerAuth {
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
