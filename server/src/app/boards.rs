//! The leaderboard's read model: a suite's scores as a viewer may see them,
//! loaded once and ranked by the metrics asked for (the ranking itself is
//! `leaderboard`, pure). The API, the pages and the page cache read boards
//! through here.

use std::collections::HashMap;

use crate::db::{self, Pool};
use crate::leaderboard::{self, Column, Entry, Leaderboard, Score};
use crate::metrics::Metric;
use crate::model::{self, AccountId, Kind, SuiteKind, TimedBy};

/// A suite's columns and scored rows, as the ranking functions take them.
#[derive(Debug)]
pub struct SuiteScores {
    pub datasets: Vec<model::Dataset>,
    pub columns: Vec<Column>,
    pub entries: Vec<Entry>,
    /// What a leaderboard shows of each row's submission, by submission id.
    pub listings: HashMap<i64, Listing>,
}

/// What a leaderboard row shows of its submission, for one viewer.
#[derive(Debug, Clone, PartialEq)]
pub struct Listing {
    /// The method's page; `None` for a baseline, and for an anonymous
    /// submission shown to anybody but its owner.
    pub method_id: Option<i64>,
    pub baseline: bool,
    pub anonymous: bool,
    /// Shown to everybody (else only to its owner, who is the viewer).
    pub public: bool,
    /// The hardware as the submitter gave it (JSON text).
    pub hardware: Option<String>,
    /// The seconds normalised times divide by (the server's for a baseline).
    pub reference_seconds: Option<f64>,
    /// Who measured its times: the submitter (self-reported), the server (a
    /// native baseline) or its sandbox (a code submission, the WASI baseline).
    pub timed_by: TimedBy,
}

impl Listing {
    pub fn new(s: &model::Submission, viewer: Option<AccountId>, server_reference: Option<f64>) -> Self {
        let owner = s.owned_by(viewer);
        Listing {
            method_id: s.method_id.filter(|_| owner || !s.anonymous),
            baseline: s.baseline.is_some(),
            anonymous: s.anonymous,
            public: s.is_public(),
            hardware: s.hardware.clone(),
            // A module's times divide by the WASI row's on each dataset, not by one number.
            reference_seconds: match (timed_by(s), s.baseline.is_some()) {
                (TimedBy::Sandbox, _) => None,
                (_, true) => server_reference,
                (_, false) => s.reference_seconds,
            },
            timed_by: timed_by(s),
        }
    }
}

/// Who measured a submission's times (`Listing::timed_by`): the one definition.
pub fn timed_by(s: &model::Submission) -> TimedBy {
    match (s.baseline.as_deref(), s.kind) {
        (Some(crate::code::WASI_BASELINE_KEY), _) => TimedBy::Sandbox,
        (Some(_), _) => TimedBy::Server,
        (None, Kind::Code) => TimedBy::Sandbox,
        (None, Kind::Files) => TimedBy::Submitter,
    }
}

/// The WASI baseline's seconds on each dataset: the reference a module's
/// time on that dataset divides by (both measured in the same sandbox).
pub fn sandbox_reference_seconds(
    submissions: &[model::Submission],
    evaluations: &[db::EvaluationRow],
) -> HashMap<i64, f64> {
    let Some(wasi) = submissions.iter().find(|s| s.baseline.as_deref() == Some(crate::code::WASI_BASELINE_KEY)) else {
        return HashMap::new();
    };
    evaluations.iter().filter(|e| e.submission_id == wasi.id).filter_map(|e| Some((e.dataset_id, e.seconds?))).collect()
}

/// The reference seconds of a suite's baseline rows: its Gauss-Newton
/// baseline's seconds on the suite's first dataset (the reference solver is
/// that configuration, and `mapbench submit` times it on that dataset). The
/// one definition, used by the leaderboard and the submission page.
pub fn baseline_reference_seconds(
    datasets: &[model::Dataset],
    submissions: &[model::Submission],
    evaluations: &[db::EvaluationRow],
) -> Option<f64> {
    let gn = submissions.iter().find(|s| s.baseline.as_deref() == Some("gn"))?.id;
    let first = datasets.first()?.id;
    evaluations.iter().find(|e| e.submission_id == gn && e.dataset_id == first)?.seconds
}

/// A suite's datasets as the ranking functions' columns, in suite order.
pub fn columns(datasets: &[model::Dataset]) -> Vec<Column> {
    datasets
        .iter()
        .map(|d| Column {
            dataset_id: d.id,
            slug: d.slug.clone(),
            chi2_truth: d.chi2_truth,
            chi2_optimum: d.chi2_optimum,
        })
        .collect()
}

/// Loads a suite's scores: every done submission `viewer` may see (the
/// baselines too) with its evaluations.
pub async fn load_suite_scores(
    pool: &Pool,
    suite: &db::Suite,
    viewer: Option<AccountId>,
) -> Result<SuiteScores, sqlx::Error> {
    let mut conn = pool.acquire().await?;
    let datasets = db::datasets_of_suite(&mut conn, suite.id).await?;
    let submissions = db::ranked_submissions(&mut conn, suite.id, viewer).await?;
    let evaluations = db::evaluations_of_suite(&mut conn, suite.id).await?;
    drop(conn);
    let columns = columns(&datasets);
    let server_reference = baseline_reference_seconds(&datasets, &submissions, &evaluations);
    let listings: HashMap<i64, Listing> =
        submissions.iter().map(|s| (s.id, Listing::new(s, viewer, server_reference))).collect();
    let sandbox_reference = sandbox_reference_seconds(&submissions, &evaluations);
    let mut scores: HashMap<i64, HashMap<i64, Score>> = HashMap::new();
    for e in evaluations {
        // An evaluation whose scores do not read is not shown.
        let Ok(serde_json::Value::Object(map)) = serde_json::from_str(&e.scores) else { continue };
        let Some(listing) = listings.get(&e.submission_id) else { continue };
        let reference_seconds = match listing.timed_by {
            TimedBy::Sandbox => sandbox_reference.get(&e.dataset_id).copied(),
            TimedBy::Server | TimedBy::Submitter => listing.reference_seconds,
        };
        scores
            .entry(e.submission_id)
            .or_default()
            .insert(e.dataset_id, Score { scores: map, solved: e.solved, seconds: e.seconds, reference_seconds });
    }
    let entries: Vec<Entry> = submissions
        .into_iter()
        .filter_map(|s| {
            let sc = scores.remove(&s.id)?;
            // A challenge participant covers their own instances only.
            let missing = datasets.iter().filter(|d| d.expected_of(&s) && !sc.contains_key(&d.id)).count();
            if s.unranked_because(missing).is_some() {
                return None;
            }
            Some(Entry { submission_id: s.id, method: s.method, baseline: s.baseline.is_some(), scores: sc })
        })
        .collect();
    Ok(SuiteScores { datasets, columns, entries, listings })
}

/// A suite's tables from one load of its scores.
#[derive(Debug)]
pub struct Boards {
    /// The leaderboard by each metric asked for, in that order.
    pub boards: Vec<Leaderboard>,
    /// Robustness suites: the fraction solved per noise level, and its area.
    pub robustness: Option<leaderboard::Robustness>,
    pub listings: HashMap<i64, Listing>,
    /// The suite's datasets, in column order.
    pub datasets: Vec<model::Dataset>,
}

/// Loads a suite's scores once, as `viewer` may see them, and ranks them by
/// each of `metrics` (and, for a robustness suite, computes its curves).
pub async fn load_boards(
    pool: &Pool,
    suite: &db::Suite,
    metrics: Vec<&'static Metric>,
    viewer: Option<AccountId>,
) -> Result<Boards, sqlx::Error> {
    let SuiteScores { mut datasets, columns, entries, listings } = load_suite_scores(pool, suite, viewer).await?;
    let robust = suite.kind == SuiteKind::Robustness;
    let challenge = suite.kind == SuiteKind::Challenge;
    if challenge {
        // The other participants' instances stay theirs: only their means show.
        datasets.retain(|d| d.visible_to(viewer));
    }
    // Ranking is CPU work: off the executor.
    tokio::task::spawn_blocking(move || {
        let rank: fn(&'static Metric, &[Column], &[Entry]) -> Leaderboard =
            if challenge { leaderboard::rank_means } else { leaderboard::rank };
        let boards = metrics.into_iter().map(|m| rank(m, &columns, &entries)).collect();
        let robustness = robust.then(|| {
            let noise: Vec<(i64, Option<f64>)> = datasets.iter().map(|d| (d.id, d.noise_level)).collect();
            leaderboard::robustness(&noise, &entries)
        });
        Boards { boards, robustness, listings, datasets }
    })
    .await
    .map_err(|e| sqlx::Error::Protocol(format!("ranking ended abnormally: {e}")))
}
