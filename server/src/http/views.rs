//! What the API answers, one type per answer: the handlers serialize these,
//! and the OpenAPI document at /api/v1/openapi.json is generated from the
//! same types (`ApiDoc`), so the two cannot drift apart.

use std::collections::BTreeMap;

use serde::Serialize;
use serde_json::Value;
use utoipa::{OpenApi, ToSchema};

pub use super::api::{DatasetView, SuiteView};
use crate::db::{TokenRow, TracePoint};
use crate::leaderboard::{Cell, Curve};
use crate::moderation::SuiteRerun;
use crate::queue::Counts;

/// Every error: a status and this body.
#[derive(Debug, Serialize, ToSchema)]
pub struct ErrorBody {
    /// What went wrong, where, and why.
    pub error: String,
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
#[derive(Debug, Serialize, ToSchema)]
pub struct Accepted {
    pub id: i64,
    /// Poll it until "status" is "done" or "failed".
    pub status_url: String,
}

/// A submission's status and per-dataset scores, as the caller may see them.
#[derive(Debug, Serialize, ToSchema)]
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
    pub status: String,
    pub error: Option<String>,
    /// Milliseconds since 1970.
    pub created_at: i64,
    pub finished_at: Option<i64>,
    pub results: Vec<DatasetResult>,
    /// "files" (posteriors uploaded) or "code" (a WASI module the server ran).
    pub kind: String,
    /// Who measured the results' seconds: "submitter", "server" (a native
    /// baseline) or "sandbox" (the server ran a module).
    pub timed_by: String,
    /// A module's run on each dataset (code submissions and the WASI baseline).
    pub runs: Vec<CodeRun>,
}

/// One run of a module on one dataset.
#[derive(Debug, Serialize, ToSchema)]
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
#[derive(Debug, Serialize, ToSchema)]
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

#[derive(Debug, Serialize, ToSchema)]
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
    pub status: String,
}

/// A method: who made it, how to cite it, and its submissions the caller may see.
#[derive(Debug, Serialize, ToSchema)]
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

#[derive(Debug, Serialize, ToSchema)]
pub struct MethodSubmission {
    pub id: i64,
    pub suite: Option<String>,
    pub status: String,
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
    pub status: String,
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
#[derive(Debug, Serialize, ToSchema)]
pub struct ChallengeView {
    #[serde(flatten)]
    pub rules: crate::challenges::Challenge,
    pub instances_url: String,
}

/// A participant's instance set of a challenge suite.
#[derive(Debug, Serialize, ToSchema)]
pub struct InstancesView {
    pub suite: String,
    /// "drawing" (a worker is drawing the set: ask again in a moment),
    /// "ready", or "failed" (see "error").
    pub status: String,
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
                (true, _) => "ready",
                (false, Some(_)) => "failed",
                (false, None) => "drawing",
            }
            .to_owned(),
            issued_at: set.issued_at,
            deadline_at: set.deadline_at,
            closed: set.closed(now_ms),
            error: set.error.clone(),
            datasets: set.datasets.iter().map(|d| DatasetView::new(d, suite)).collect(),
        }
    }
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
    modifiers(&BearerAuth)
)]
pub struct ApiDoc;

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
