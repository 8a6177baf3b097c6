//! The words the database stores for states and kinds, as types, and the
//! rules of who sees what, in one place.
//!
//! Each enum is a TEXT column on both backends (sqlx encodes its lowercase
//! word, `type_name = "text"` so that PostgreSQL binds it as text and not as
//! an enum type of its own) and the same word in the API's JSON. A typo in a
//! state is a compile error, and a match names every case.
//!
//! The visibility rules live beside them, on the rows they judge:
//! [`Submission::visible_to`] (results), [`Dataset::visible_to`] (challenge
//! instances). Which scores a hidden dataset withholds is
//! `metrics::shown_when_hidden`, next to the table of metrics it reads.

use serde::{Deserialize, Serialize};

/// Where a submission is in its scoring (`submissions.status`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, sqlx::Type, utoipa::ToSchema)]
#[sqlx(type_name = "text", rename_all = "lowercase")]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Queued,
    Running,
    Done,
    Failed,
}

/// What a submission is (`submissions.kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, sqlx::Type, utoipa::ToSchema)]
#[sqlx(type_name = "text", rename_all = "lowercase")]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// Posteriors computed by the submitter.
    Files,
    /// A WASI module the server runs on each problem and times.
    Code,
}

/// What a suite is (`suites.kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, sqlx::Type)]
#[sqlx(type_name = "text", rename_all = "lowercase")]
#[serde(rename_all = "lowercase")]
pub enum SuiteKind {
    /// Datasets imported or generated once, the same for everybody.
    Standard,
    /// The robustness suite: problems at growing noise, ranked by curves.
    Robustness,
    /// Each participant gets problems of their own (`challenges`).
    Challenge,
}

impl SuiteKind {
    pub fn as_str(self) -> &'static str {
        match self {
            SuiteKind::Standard => "standard",
            SuiteKind::Robustness => "robustness",
            SuiteKind::Challenge => "challenge",
        }
    }
}

/// What a suite takes (`suites.accepts`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, sqlx::Type, utoipa::ToSchema)]
#[sqlx(type_name = "text", rename_all = "lowercase")]
#[serde(rename_all = "lowercase")]
pub enum Accepts {
    Files,
    Code,
    Both,
}

/// Who measured an evaluation's seconds (`evaluations.timed_by`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, sqlx::Type, utoipa::ToSchema)]
#[sqlx(type_name = "text", rename_all = "lowercase")]
#[serde(rename_all = "lowercase")]
pub enum TimedBy {
    /// Self-reported by a file submission.
    Submitter,
    /// A baseline's native solver on the server.
    Server,
    /// The server ran a module in the sandbox.
    Sandbox,
}

impl Status {
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Queued => "queued",
            Status::Running => "running",
            Status::Done => "done",
            Status::Failed => "failed",
        }
    }

    /// Done or failed: nothing more will happen to it.
    pub fn finished(self) -> bool {
        matches!(self, Status::Done | Status::Failed)
    }
}

impl Kind {
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Files => "files",
            Kind::Code => "code",
        }
    }
}

impl Accepts {
    pub fn as_str(self) -> &'static str {
        match self {
            Accepts::Files => "files",
            Accepts::Code => "code",
            Accepts::Both => "both",
        }
    }

    pub fn takes(self, kind: Kind) -> bool {
        match kind {
            Kind::Files => self != Accepts::Code,
            Kind::Code => self != Accepts::Files,
        }
    }
}

impl TimedBy {
    pub fn as_str(self) -> &'static str {
        match self {
            TimedBy::Submitter => "submitter",
            TimedBy::Server => "server",
            TimedBy::Sandbox => "sandbox",
        }
    }
}

/// An account's id (`accounts.id`), a type of its own so that an account is
/// never passed where a submission, a token or a dataset is meant. The same
/// integer in the database and in JSON.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, sqlx::Type)]
#[sqlx(transparent)]
#[serde(transparent)]
pub struct AccountId(pub i64);

// ---- the rows the rules judge ----

/// A dataset of a suite (`datasets`).
#[derive(Debug, Clone, sqlx::FromRow, Serialize)]
pub struct Dataset {
    pub id: i64,
    pub suite_id: i64,
    pub slug: String,
    pub position: i64,
    pub description: String,
    pub training: bool,
    pub source_format: String,
    #[serde(skip)]
    pub problem_file: String,
    pub problem_sha256: String,
    pub problem_bytes: i64,
    pub has_truth: bool,
    pub noise_level: Option<f64>,
    /// An outlier dataset's false closures over its true ones, and their kind
    /// (random, local, group), where known.
    pub outlier_ratio: Option<f64>,
    pub outlier_kind: Option<String>,
    pub dim: i64,
    pub poses: i64,
    pub landmarks: i64,
    pub edges: i64,
    pub avg_degree: f64,
    pub chi2_initial: f64,
    pub chi2_truth: Option<f64>,
    pub chi2_optimum: Option<f64>,
    pub ready_at: Option<i64>,
    pub prepare_error: Option<String>,
    pub created_at: i64,
    /// A challenge instance's participant: only they (and the baselines) see it.
    #[serde(skip)]
    pub account_id: Option<AccountId>,
}

/// A submission, with its owner (`db::SELECT_SUBMISSION`).
#[derive(Debug, Clone, sqlx::FromRow, Serialize)]
pub struct Submission {
    pub id: i64,
    pub suite_id: i64,
    #[serde(skip)]
    pub token_id: Option<i64>,
    pub method: String,
    pub baseline: Option<String>,
    pub description: String,
    pub paper_url: Option<String>,
    pub code_url: Option<String>,
    pub hardware: Option<String>,
    pub parameters: Option<String>,
    pub reference_seconds: Option<f64>,
    /// `meta.reference_timings` as given: JSON, dataset slug -> seconds.
    #[serde(skip)]
    pub reference_timings: Option<String>,
    /// What the upload's checks noticed: a JSON array of strings, or NULL.
    #[serde(skip)]
    pub notices: Option<String>,
    pub meta: String,
    pub status: Status,
    pub error: Option<String>,
    pub created_at: i64,
    pub finished_at: Option<i64>,
    pub method_id: Option<i64>,
    pub bibtex: Option<String>,
    pub anonymous: bool,
    /// When the owner published it (it shows once it is also scored).
    pub published_at: Option<i64>,
    /// Declared one parameter set for every dataset.
    pub same_parameters: bool,
    /// Hidden by an admin (shown to admins only).
    pub hidden_at: Option<i64>,
    pub hidden_reason: Option<String>,
    /// Uploaded posteriors, or a WASI module the server runs.
    pub kind: Kind,
    /// The owning account (NULL for a baseline).
    #[serde(skip)]
    pub owner_id: Option<AccountId>,
    #[serde(skip)]
    pub owner: Option<String>,
}

/// Who may see a dataset: the one definition. Challenge instances belong to
/// their participant; every other dataset to everybody.
impl Dataset {
    /// Whether `viewer` may see this dataset, its problem and its numbers
    /// (`None`: somebody not signed in, or a page that is the same for everybody).
    pub fn visible_to(&self, viewer: Option<AccountId>) -> bool {
        self.account_id.is_none() || self.account_id == viewer
    }

    /// Whether `submission` must cover this dataset to be ranked (a challenge
    /// participant covers their own instances only).
    pub fn expected_of(&self, submission: &Submission) -> bool {
        self.visible_to(submission.owner_id)
    }

    /// Whether `submission`'s result on this dataset shows to `viewer`: a
    /// challenge instance's results show on its participant's own submission
    /// (as that submission shows) and to the participant, never on another
    /// row (a baseline's map of an instance would draw its shape).
    pub fn result_shows(&self, submission: &Submission, viewer: Option<AccountId>) -> bool {
        self.visible_to(submission.owner_id) || self.visible_to(viewer)
    }

    /// Whether what locates single vertices of this dataset's reference may
    /// be published: the per-vertex scores (`metrics::shown_when_hidden`
    /// says which those are) and the alignment onto the reference. Training
    /// datasets only, and none in a suite whose problems are hidden
    /// (`problems_hidden`), whose shape they would draw.
    pub fn publishes_vertices(&self, problems_hidden: bool) -> bool {
        self.training && !problems_hidden
    }

    /// Whether its inlier set, if it has one (an outlier dataset), is public:
    /// as its truth, a training dataset's whose problem is public. Anywhere
    /// else the set is the answer the scores are kept against.
    pub fn publishes_inliers(&self, problems_hidden: bool) -> bool {
        self.publishes_vertices(problems_hidden)
    }

    /// Whether its ground truth itself is public (served as a file, drawn
    /// under the maps): a dataset that has one and publishes its vertices.
    pub fn publishes_truth(&self, problems_hidden: bool) -> bool {
        self.has_truth && self.publishes_vertices(problems_hidden)
    }
}

impl Submission {
    /// What the upload's checks noticed (archive litter ignored, few digits, ...).
    pub fn notices(&self) -> Vec<String> {
        self.notices.as_deref().and_then(|t| serde_json::from_str(t).ok()).unwrap_or_default()
    }

    /// The reference solver's seconds on each dataset, as the submitter
    /// timed them (`meta.reference_timings`; checked at upload).
    pub fn reference_timings(&self) -> std::collections::BTreeMap<String, f64> {
        self.reference_timings.as_deref().and_then(|t| serde_json::from_str(t).ok()).unwrap_or_default()
    }
}

/// Who may see a submission: the one definition. Anybody sees the baselines
/// and a published submission once it is scored; its owner sees it always.
impl Submission {
    /// Hidden submissions (by an admin) show to their owner only (and to
    /// admins, on the admin pages).
    pub fn visible_to(&self, viewer: Option<AccountId>) -> bool {
        self.baseline.is_some()
            || (self.published_at.is_some() && self.status == Status::Done && self.hidden_at.is_none())
            || self.owned_by(viewer)
    }

    /// The viewer owns it (and sees it whatever its state).
    pub fn owned_by(&self, viewer: Option<AccountId>) -> bool {
        self.owner_id.is_some() && self.owner_id == viewer
    }

    /// Public (shown to everybody), not only to its owner.
    pub fn is_public(&self) -> bool {
        self.visible_to(None)
    }

    /// Why a scored submission is left off the ranking, if it is: the one
    /// rule. `missing` is how many of the suite's datasets it has no scores for.
    pub fn unranked_because(&self, missing: usize) -> Option<String> {
        if self.baseline.is_some() {
            return None;
        }
        if self.hidden_at.is_some() {
            return Some(format!(
                "an admin hid it{}",
                self.hidden_reason.as_deref().map(|r| format!(": {r}")).unwrap_or_default()
            ));
        }
        if !self.same_parameters {
            return Some(
                "it does not declare one parameter set for every dataset (\"same_parameters\": true)".to_owned(),
            );
        }
        (missing > 0).then(|| match self.kind {
            Kind::Code => format!(
                "it has no scores for {missing} of the suite's datasets (its module failed there, or they were added \
                 after it)"
            ),
            Kind::Files => format!("it has no scores for {missing} of the suite's datasets (added after it)"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The words are the database's and the API's: they never change.
    #[test]
    fn each_word_is_its_serde_word() {
        for s in [Status::Queued, Status::Running, Status::Done, Status::Failed] {
            assert_eq!(serde_json::to_value(s).unwrap(), s.as_str());
            assert_eq!(serde_json::from_value::<Status>(s.as_str().into()).unwrap(), s);
        }
        for k in [Kind::Files, Kind::Code] {
            assert_eq!(serde_json::to_value(k).unwrap(), k.as_str());
        }
        for a in [Accepts::Files, Accepts::Code, Accepts::Both] {
            assert_eq!(serde_json::to_value(a).unwrap(), a.as_str());
        }
        for k in [SuiteKind::Standard, SuiteKind::Robustness, SuiteKind::Challenge] {
            assert_eq!(serde_json::to_value(k).unwrap(), k.as_str());
        }
        for t in [TimedBy::Submitter, TimedBy::Server, TimedBy::Sandbox] {
            assert_eq!(serde_json::to_value(t).unwrap(), t.as_str());
        }
        assert_eq!(
            [Status::Queued, Status::Running, Status::Done, Status::Failed].map(Status::finished),
            [false, false, true, true]
        );
    }

    #[test]
    fn what_a_suite_takes() {
        assert!(Accepts::Files.takes(Kind::Files) && !Accepts::Files.takes(Kind::Code));
        assert!(!Accepts::Code.takes(Kind::Files) && Accepts::Code.takes(Kind::Code));
        assert!(Accepts::Both.takes(Kind::Files) && Accepts::Both.takes(Kind::Code));
    }

    fn dataset(training: bool, has_truth: bool) -> Dataset {
        Dataset {
            id: 1,
            suite_id: 1,
            slug: "d".into(),
            position: 0,
            description: String::new(),
            training,
            source_format: "g2o".into(),
            problem_file: "d.g2o".into(),
            problem_sha256: String::new(),
            problem_bytes: 0,
            has_truth,
            noise_level: None,
            outlier_ratio: None,
            outlier_kind: None,
            dim: 2,
            poses: 2,
            landmarks: 0,
            edges: 1,
            avg_degree: 1.0,
            chi2_initial: 0.0,
            chi2_truth: None,
            chi2_optimum: None,
            ready_at: None,
            prepare_error: None,
            created_at: 0,
            account_id: None,
        }
    }

    /// What locates single vertices of a reference shows for training
    /// datasets only, and never where the problems are hidden; the truth
    /// itself only where there is one.
    #[test]
    fn only_training_datasets_of_open_suites_publish_their_vertices() {
        let cases = [
            // (training, has truth, problems hidden) -> (vertices, truth)
            ((true, true, false), (true, true)),
            ((true, false, false), (true, false)),
            ((true, true, true), (false, false)),
            ((false, true, false), (false, false)),
            ((false, false, false), (false, false)),
        ];
        for ((training, has_truth, hidden), want) in cases {
            let d = dataset(training, has_truth);
            assert_eq!(
                (d.publishes_vertices(hidden), d.publishes_truth(hidden)),
                want,
                "{training} {has_truth} {hidden}"
            );
        }
    }
}
