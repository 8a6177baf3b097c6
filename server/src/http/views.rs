//! What the API answers, one type per answer: the handlers serialize these,
//! and the OpenAPI document at /api/v1/openapi.json is generated from the
//! same types (each handler's `#[utoipa::path]` names them), so the two
//! cannot drift apart.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::ToSchema;

use crate::app::boards::Normalisation;
use crate::app::challenges;
use crate::app::moderation::SuiteRerun;
use crate::db::queue::Counts;
use crate::db::{Suite, TokenRow, TracePoint};
use crate::leaderboard::{Cell, Curve};
use crate::model::{Accepts, Dataset, Kind, Status, TimedBy};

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
    /// Suites with false loop closures only: per kind of closure (random,
    /// local, group), the fraction solved per ratio of false to true
    /// closures (its `levels`), ranked by the area under it.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub outliers: Vec<OutlierCurvesView>,
}

/// One kind of false closure's curves on a leaderboard.
#[derive(Debug, Serialize, ToSchema)]
pub struct OutlierCurvesView {
    /// "random", "local" or "group".
    pub kind: String,
    /// Its `levels` are ratios of false to true closures (0 included: the datasets without false ones).
    pub curves: RobustnessView,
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
    /// How its normalised times are made: "per_dataset" (each dataset's time
    /// by the reference solver's on that dataset, on the same machine),
    /// "first_dataset" (every time by one reference, timed on the suite's
    /// first dataset) or "none"; null for the ground-truth row.
    pub normalised: Option<Normalisation>,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct RobustnessView {
    /// Noise levels (rotation sigma, rad) or, for false closures, ratios; ascending.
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
    /// What the upload's check tidied and let pass: entries an archiver
    /// added (macOS's `__MACOSX/`, `.DS_Store`), a folder around everything.
    #[serde(default)]
    pub notices: Vec<String>,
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
    /// The reference solver's seconds per dataset slug, as the submitter
    /// timed them (empty when not given).
    #[serde(default)]
    pub reference_timings: BTreeMap<String, f64>,
    /// What the upload's checks noticed and let through (as the upload's
    /// 202 said): to the owner only, empty to anybody else.
    #[serde(default)]
    pub notices: Vec<String>,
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
    /// Who measured them: the submitter (`<dataset>.steps.csv`) or the
    /// sandbox (an online suite, where each is also divided by
    /// incremental-batch's in the `step_*_normalised` scores).
    pub timed_by: TimedBy,
    /// Every step's seconds.
    #[schema(value_type = Vec<f64>)]
    pub seconds: Value,
}

/// The caller's own submissions and quotas (`GET /api/v1/submissions?mine=true`).
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct OwnSubmissions {
    pub account: String,
    /// Newest first.
    pub submissions: Vec<OwnSubmission>,
    /// Every suite whose uploads the caller's quota limits (suites with hidden truth or problems).
    pub quotas: Vec<QuotaView>,
}

/// One of the caller's submissions, in short.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct OwnSubmission {
    pub id: i64,
    pub suite: String,
    pub method: String,
    /// "files" or "code".
    pub kind: Kind,
    /// "queued", "running", "done" or "failed".
    pub status: Status,
    /// Shown to everybody (published and scored, not hidden).
    pub public: bool,
    pub published: bool,
    /// Milliseconds since 1970.
    pub created_at: i64,
    pub finished_at: Option<i64>,
    /// Its status and scores (`GET`), and where it is deleted (`DELETE`, private ones only).
    pub url: String,
    /// Its web page.
    pub page: String,
}

/// A suite's quota, as the caller has used it now.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct QuotaView {
    pub suite: String,
    /// At most this many submissions ...
    pub count: i64,
    /// ... in any window of this many hours.
    pub window_hours: f64,
    /// Places taken now (submissions that did not fail on the server's side, deleted ones too).
    pub used: i64,
    pub left: i64,
    /// When the next place frees (milliseconds since 1970); null while places are left.
    pub next_free_at: Option<i64>,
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
    /// Its main scores per dataset, in suite order (the caller may see them:
    /// a challenge instance's only to its participant).
    #[serde(default)]
    pub scores: Vec<MethodScore>,
}

/// A submission's main scores on one dataset, for a method's page.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct MethodScore {
    pub dataset: String,
    pub chi2: Option<f64>,
    pub chi2_ratio_optimum: Option<f64>,
    pub solved: Option<bool>,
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
    pub rules: challenges::Challenge,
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
    pub fn new(suite: &Suite, set: &challenges::InstanceSet, now_ms: i64) -> Self {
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
    pub meta: crate::app::intake::Meta,
    /// A zip or tar.gz with one `<dataset>.g2o` per dataset (and optional timings and traces), one
    /// `.g2o` file for a one-dataset suite, or for a code submission the `.wasm` module.
    #[schema(value_type = String, format = Binary)]
    pub archive: Vec<u8>,
}

/// A dataset's public numbers: nothing hidden but aggregate chi2 values.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct DatasetView {
    pub slug: String,
    pub suite: String,
    pub description: String,
    pub training: bool,
    pub dim: i64,
    pub poses: i64,
    pub landmarks: i64,
    pub edges: i64,
    pub avg_degree: f64,
    pub chi2_initial: f64,
    pub chi2_truth: Option<f64>,
    pub chi2_optimum: Option<f64>,
    pub has_truth: bool,
    pub noise_level: Option<f64>,
    /// A dataset with false loop closures: how many over the true ones, and
    /// how they were placed (random, local, group); null elsewhere, or where not told.
    #[serde(default)]
    pub outlier_ratio: Option<f64>,
    #[serde(default)]
    pub outlier_kind: Option<String>,
    /// The optimum and baselines are computed.
    pub ready: bool,
    pub source_format: String,
    /// Null on a suite whose problems are hidden (code submissions read them in the sandbox).
    pub problem_url: Option<String>,
    pub problem_sha256: String,
    pub problem_bytes: i64,
    /// Training datasets only.
    pub truth_url: Option<String>,
}

impl DatasetView {
    pub fn new(d: &Dataset, suite: &Suite) -> Self {
        DatasetView {
            slug: d.slug.clone(),
            suite: suite.slug.clone(),
            description: d.description.clone(),
            training: d.training,
            dim: d.dim,
            poses: d.poses,
            landmarks: d.landmarks,
            edges: d.edges,
            avg_degree: d.avg_degree,
            chi2_initial: d.chi2_initial,
            chi2_truth: d.chi2_truth,
            chi2_optimum: d.chi2_optimum,
            has_truth: d.has_truth,
            noise_level: d.noise_level,
            outlier_ratio: d.outlier_ratio,
            outlier_kind: d.outlier_kind.clone(),
            ready: d.ready_at.is_some(),
            source_format: d.source_format.clone(),
            problem_url: (!suite.problems_hidden).then(|| format!("/api/v1/datasets/{}/problem", d.slug)),
            problem_sha256: d.problem_sha256.clone(),
            problem_bytes: d.problem_bytes,
            truth_url: d.publishes_truth(suite.problems_hidden).then(|| format!("/api/v1/datasets/{}/truth", d.slug)),
        }
    }
}

#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct SuiteView {
    pub slug: String,
    pub name: String,
    pub description: String,
    pub kind: String,
    pub solved_epsilon: f64,
    /// "solved" on an outlier dataset: MSE_xy against the clean optimum within this many m^2.
    #[serde(default)]
    pub outlier_epsilon: f64,
    pub leaderboard_url: String,
    /// A challenge suite's rules: each participant gets instances of their own
    /// (`instances_url`), and the listed datasets are only the caller's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub challenge: Option<ChallengeView>,
    /// What it takes: "files" (posteriors), "code" (WASI modules the server
    /// runs and times) or "both".
    pub accepts: Accepts,
    /// Its problems are served to nobody: code submissions read them in the sandbox.
    pub problems_hidden: bool,
    /// Its datasets are fed to modules a step at a time (ONLINE.md) and each
    /// step is timed in the sandbox; its board ranks `step_mean_normalised`.
    pub online: bool,
    /// A suite whose datasets the workers generate in the background (the
    /// robustness suite at the paper's scale): how many it will have, how
    /// many are there and how many are prepared (the boards rank those); it
    /// takes submissions once `generated` reaches `planned`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub progress: Option<ProgressView>,
    pub datasets: Vec<DatasetView>,
}

/// A planned suite's progress.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct ProgressView {
    pub planned: usize,
    pub generated: usize,
    pub ready: usize,
}

impl SuiteView {
    pub fn new(s: &Suite, datasets: &[Dataset], challenge: Option<challenges::Challenge>) -> Self {
        SuiteView {
            slug: s.slug.clone(),
            name: s.name.clone(),
            description: s.description.clone(),
            kind: s.kind.as_str().to_owned(),
            solved_epsilon: s.solved_epsilon,
            outlier_epsilon: s.outlier_epsilon,
            leaderboard_url: format!("/api/v1/suites/{}/leaderboard", s.slug),
            challenge: challenge
                .map(|rules| ChallengeView { rules, instances_url: format!("/api/v1/suites/{}/instances", s.slug) }),
            accepts: s.accepts,
            problems_hidden: s.problems_hidden,
            online: s.online,
            progress: crate::app::planned::Progress::of(s, datasets).map(|p| ProgressView {
                planned: p.planned,
                generated: p.generated,
                ready: p.ready,
            }),
            datasets: datasets.iter().map(|d| DatasetView::new(d, s)).collect(),
        }
    }
}
