//! The leaderboard's read model: a suite's scores as a viewer may see them,
//! loaded once and ranked by the metrics asked for (the ranking itself is
//! `leaderboard`, pure). The API, the pages and the page cache read boards
//! through here.

use std::collections::{BTreeMap, HashMap};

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
    /// What its times divide by, on each dataset.
    pub references: References,
    /// Who measured its times: the submitter (self-reported), the server (a
    /// native baseline) or its sandbox (a code submission, the WASI baseline).
    pub timed_by: TimedBy,
}

impl Listing {
    /// `suite_references`: the suite's reference solvers' seconds per dataset.
    pub fn new(s: &model::Submission, viewer: Option<AccountId>, suite_references: &SuiteReferences) -> Self {
        let owner = s.owned_by(viewer);
        Listing {
            method_id: s.method_id.filter(|_| owner || !s.anonymous),
            baseline: s.baseline.is_some(),
            anonymous: s.anonymous,
            public: s.is_public(),
            hardware: s.hardware.clone(),
            references: References::of(timed_by(s), s.reference_seconds, s.reference_timings(), suite_references),
            timed_by: timed_by(s),
        }
    }
}

/// How a row's normalised times are made (shown on the board, and in the
/// leaderboard's JSON as `normalised`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Normalisation {
    /// Each dataset's time divides by the reference solver's on that
    /// dataset, on the same machine: the baselines (the server's
    /// Gauss-Newton), code (the WASI reference in the same sandbox), and
    /// submitters who timed the reference on every dataset.
    PerDataset,
    /// Every time divides by one reference time, on the suite's first dataset.
    FirstDataset,
    /// No reference: no normalised time.
    None,
}

/// The suite's reference solvers' seconds on each dataset, by slug: the
/// server's Gauss-Newton baseline (what the baselines divide by) and the WASI
/// reference row (what modules divide by).
#[derive(Debug, Clone, Default)]
pub struct SuiteReferences {
    pub server: HashMap<String, f64>,
    pub sandbox: HashMap<String, f64>,
}

impl SuiteReferences {
    /// From a suite's submissions and evaluations.
    pub fn of(
        datasets: &[model::Dataset],
        submissions: &[model::Submission],
        evaluations: &[db::EvaluationRow],
    ) -> Self {
        let by_slug = |key: &str| -> HashMap<String, f64> {
            let Some(row) = submissions.iter().find(|s| s.baseline.as_deref() == Some(key)) else {
                return HashMap::new();
            };
            evaluations
                .iter()
                .filter(|e| e.submission_id == row.id)
                .filter_map(|e| {
                    let slug = &datasets.iter().find(|d| d.id == e.dataset_id)?.slug;
                    Some((slug.clone(), e.seconds.filter(|s| s.is_finite() && *s > 0.0)?))
                })
                .collect()
        };
        SuiteReferences { server: by_slug(REFERENCE_BASELINE), sandbox: by_slug(crate::code::WASI_BASELINE_KEY) }
    }
}

/// A suite's [`SuiteReferences`], loaded on their own (for a submission's page).
pub async fn suite_references(pool: &Pool, suite: &db::Suite) -> Result<SuiteReferences, sqlx::Error> {
    let mut conn = pool.acquire().await?;
    let datasets = db::datasets_of_suite(&mut conn, suite.id).await?;
    // Only the baselines matter here: no viewer's private rows are needed.
    let submissions = db::ranked_submissions(&mut conn, suite.id, None).await?;
    let evaluations = db::evaluations_of_suite(&mut conn, suite.id).await?;
    Ok(SuiteReferences::of(&datasets, &submissions, &evaluations))
}

/// The baseline whose times the server's rows divide by: Gauss-Newton, the
/// reference solver's configuration (`mapbench solve --reference`).
const REFERENCE_BASELINE: &str = "gn";

/// What one row's times divide by, dataset by dataset: the one rule.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct References {
    /// A reference timed on that dataset, by slug.
    pub per_dataset: HashMap<String, f64>,
    /// The submitter's one reference time (on the suite's first dataset),
    /// for the datasets without their own.
    pub one: Option<f64>,
}

impl References {
    /// The references of a row timed by `timed_by`: the server's and the
    /// sandbox's rows divide by the suite's reference solver on each
    /// dataset, a submitter's by what they timed (on each dataset, else on
    /// the first).
    pub fn of(
        timed_by: TimedBy,
        reference_seconds: Option<f64>,
        reference_timings: BTreeMap<String, f64>,
        suite: &SuiteReferences,
    ) -> Self {
        match timed_by {
            TimedBy::Server => References { per_dataset: suite.server.clone(), one: None },
            TimedBy::Sandbox => References { per_dataset: suite.sandbox.clone(), one: None },
            TimedBy::Submitter => References {
                per_dataset: reference_timings.into_iter().filter(|(_, s)| s.is_finite() && *s > 0.0).collect(),
                one: reference_seconds.filter(|s| s.is_finite() && *s > 0.0),
            },
        }
    }

    /// The seconds a time on `slug` divides by.
    pub fn on(&self, slug: &str) -> Option<f64> {
        self.per_dataset.get(slug).copied().or(self.one)
    }

    pub fn normalisation(&self) -> Normalisation {
        if !self.per_dataset.is_empty() {
            Normalisation::PerDataset
        } else if self.one.is_some() {
            Normalisation::FirstDataset
        } else {
            Normalisation::None
        }
    }
}

/// Who measured a submission's times (`Listing::timed_by`): the one definition.
pub fn timed_by(s: &model::Submission) -> TimedBy {
    match (s.baseline.as_deref(), s.kind) {
        (Some(key), _) if crate::code::runs_in_sandbox(key) => TimedBy::Sandbox,
        (Some(_), _) => TimedBy::Server,
        (None, Kind::Code) => TimedBy::Sandbox,
        (None, Kind::Files) => TimedBy::Submitter,
    }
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
    let suite_references = SuiteReferences::of(&datasets, &submissions, &evaluations);
    let listings: HashMap<i64, Listing> =
        submissions.iter().map(|s| (s.id, Listing::new(s, viewer, &suite_references))).collect();
    let slugs: HashMap<i64, &str> = datasets.iter().map(|d| (d.id, d.slug.as_str())).collect();
    let mut scores: HashMap<i64, HashMap<i64, Score>> = HashMap::new();
    for e in evaluations {
        // An evaluation whose scores do not read is not shown.
        let Ok(serde_json::Value::Object(map)) = serde_json::from_str(&e.scores) else { continue };
        let Some(listing) = listings.get(&e.submission_id) else { continue };
        let reference_seconds = slugs.get(&e.dataset_id).and_then(|slug| listing.references.on(slug));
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
            let public = s.is_public();
            Some(Entry { submission_id: s.id, method: s.method, baseline: s.baseline.is_some(), scores: sc, public })
        })
        .collect();
    Ok(SuiteScores { datasets, columns, entries, listings })
}

/// A suite's tables from one load of its scores.
#[derive(Debug)]
pub struct Boards {
    /// The leaderboard by each metric asked for, in that order.
    pub boards: Vec<Leaderboard>,
    /// Whether their columns are noise levels ([`Layout::ByLevel`] on a
    /// robustness suite), not datasets.
    pub by_level: bool,
    /// Robustness suites: the fraction solved per noise level, and its area.
    pub robustness: Option<leaderboard::Robustness>,
    /// Datasets with false loop closures: per kind of closure, the fraction
    /// solved per ratio of false to true closures, and its area.
    pub outliers: Vec<OutlierCurves>,
    pub listings: HashMap<i64, Listing>,
    /// The suite's datasets, in column order.
    pub datasets: Vec<model::Dataset>,
    /// The suite's dimension, when its datasets agree on one (the headings' "xy" or "xyz").
    pub dim: Option<mapbench_evaluator::Dim>,
}

/// One kind of false closure's curves (the robustness curve's sibling): the
/// "noise level" is the ratio of false to true closures.
#[derive(Debug)]
pub struct OutlierCurves {
    pub kind: String,
    pub robustness: leaderboard::Robustness,
}

/// The curves of each kind of false closure that `datasets` have (the training
/// ones left out); the datasets without false closures belong to every kind's.
pub fn outlier_curves(datasets: &[model::Dataset], entries: &[Entry]) -> Vec<OutlierCurves> {
    let scored: Vec<&model::Dataset> = datasets.iter().filter(|d| !d.training && d.outlier_ratio.is_some()).collect();
    ["random", "local", "group"]
        .into_iter()
        .filter(|&kind| scored.iter().any(|d| d.outlier_kind.as_deref() == Some(kind) && d.outlier_ratio > Some(0.0)))
        .map(|kind| {
            let levels: Vec<(i64, Option<f64>)> = scored
                .iter()
                .filter(|d| d.outlier_kind.as_deref() == Some(kind) || d.outlier_ratio == Some(0.0))
                .map(|d| (d.id, d.outlier_ratio))
                .collect();
            OutlierCurves { kind: kind.to_owned(), robustness: leaderboard::robustness(&levels, entries) }
        })
        .collect()
}

/// A robustness suite's noise levels as the columns of its level board,
/// named "level k" in ascending order.
pub fn level_groups(noise: &[(i64, Option<f64>)]) -> Vec<leaderboard::Group> {
    leaderboard::noise_levels(noise)
        .into_iter()
        .enumerate()
        .map(|(k, l)| leaderboard::Group { name: format!("level {}", k + 1), dataset_ids: l.dataset_ids })
        .collect()
}

/// The dimension of `datasets`, when they all have the same.
pub fn dim_of(datasets: &[model::Dataset]) -> Option<mapbench_evaluator::Dim> {
    let first = datasets.first()?.dim;
    if datasets.iter().any(|d| d.dim != first) {
        return None;
    }
    match first {
        2 => Some(mapbench_evaluator::Dim::Two),
        3 => Some(mapbench_evaluator::Dim::Three),
        _ => None,
    }
}

/// The columns of a board.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// One per dataset (the API's JSON and CSV).
    Datasets,
    /// On a robustness suite, one per noise level, each row's mean over the
    /// level's datasets: what the page shows of a suite of a thousand
    /// problems (elsewhere, one per dataset).
    ByLevel,
}

/// Loads a suite's scores once, as `viewer` may see them, and ranks them by
/// each of `metrics` with the columns of `layout` (and, for a robustness
/// suite, computes its curves).
pub async fn load_boards(
    pool: &Pool,
    suite: &db::Suite,
    metrics: Vec<&'static Metric>,
    viewer: Option<AccountId>,
    layout: Layout,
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
        let noise: Vec<(i64, Option<f64>)> = datasets.iter().map(|d| (d.id, d.noise_level)).collect();
        let by_level = robust && layout == Layout::ByLevel;
        let boards = match by_level {
            true => {
                let groups = level_groups(&noise);
                metrics.into_iter().map(|m| leaderboard::rank_groups(m, &groups, &columns, &entries)).collect()
            }
            false => metrics.into_iter().map(|m| rank(m, &columns, &entries)).collect(),
        };
        let robustness = robust.then(|| leaderboard::robustness(&noise, &entries));
        let outliers = outlier_curves(&datasets, &entries);
        let dim = dim_of(&datasets);
        Boards { boards, by_level, robustness, outliers, listings, datasets, dim }
    })
    .await
    .map_err(|e| sqlx::Error::Protocol(format!("ranking ended abnormally: {e}")))
}
