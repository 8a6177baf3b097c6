//! Adding a dataset: its problem (served as canonical g2o, exactly what it is
//! scored on), its hidden truth, its public numbers, and the job that computes
//! its optimum and baselines. Used by `mapbench dataset import` and by the
//! default suites.

use mapbench_evaluator::generate::outliers::Kind;
use std::path::Path;

use crate::db::{Conn, Pool};
use anyhow::{Context, bail};
use mapbench_evaluator::formats::{write_estimate, write_problem};
use mapbench_evaluator::{
    Estimate, Format, Named, PoseGraph, ProblemStats, evaluate, problem_stats, read_estimate, read_problem,
};
use sha2::{Digest, Sha256};
use tracing::info;

use crate::config::{Paths, write_atomically};
use crate::db::{self, NewDataset, NewSuite};
use crate::model::AccountId;
use crate::truth::{self, Hidden};

/// A slug: 1 to 64 of letters, digits, '-' and '_', starting with a letter or
/// digit. Slugs name files (`<slug>.g2o` in an archive) and URLs.
pub fn check_slug(what: &str, slug: &str) -> anyhow::Result<()> {
    let ok = !slug.is_empty()
        && slug.len() <= 64
        && slug.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
        && slug.as_bytes()[0].is_ascii_alphanumeric();
    if !ok {
        bail!("{what} '{slug}': use 1 to 64 letters, digits, '-' and '_', starting with a letter or digit");
    }
    Ok(())
}

/// A dataset to add.
#[derive(Debug)]
pub struct DatasetFiles<'a> {
    pub slug: &'a str,
    pub description: &'a str,
    pub problem: &'a PoseGraph,
    pub truth: Option<&'a Estimate>,
    /// An outlier dataset's inlier set: one per edge, in the evaluator's edge order.
    pub inliers: Option<&'a [bool]>,
    /// How its false closures were made (public: the ratio and the kind), where known.
    pub outliers: Option<(f64, Kind)>,
    pub source_format: &'a str,
    pub training: bool,
    pub noise_level: Option<f64>,
    /// A challenge instance's participant (None: a dataset everybody sees).
    pub owner: Option<AccountId>,
}

/// A dataset's files as written, and the public numbers of the problem as
/// served: the canonical g2o file is read back, so that every number is that
/// of the file a researcher downloads and the worker scores on.
#[derive(Debug, Clone)]
pub struct Written {
    pub problem_file: String,
    pub sha256: String,
    pub bytes: i64,
    pub stats: ProblemStats,
    pub chi2_truth: Option<f64>,
    /// The ratio of false to true loop closures of its inlier set, if it has one.
    pub inlier_ratio: Option<f64>,
}

/// Writes a dataset's problem (public) and truth (hidden) files.
pub fn write_files(paths: &Paths, d: &DatasetFiles<'_>) -> anyhow::Result<Written> {
    let problem_file = Paths::problem_file_name(d.slug);
    let text = write_problem(d.problem);
    let canonical = read_problem(&problem_file, text.as_bytes(), Some(Format::G2o))
        .context("the problem does not read back from its g2o form")?;
    let truth = match d.truth {
        Some(t) => {
            let truth_text = write_estimate(t);
            let t = read_estimate("truth", truth_text.as_bytes(), Some(Format::G2o))?;
            // Also checks that the truth fits the problem.
            let e = evaluate(&canonical, Named { name: "truth", estimate: &t }, None, None)
                .context("the ground truth does not fit the problem")?;
            Some((t, e.chi2.total))
        }
        None => None,
    };
    write_atomically(&paths.problem(&problem_file), text.as_bytes())
        .with_context(|| format!("writing {}", paths.problem(&problem_file).display()))?;
    match &truth {
        Some((t, _)) => {
            truth::write(paths, d.slug, Hidden::Truth, t).context("writing the ground truth under the truth dir")?
        }
        None => truth::remove(paths, d.slug, Hidden::Truth).context("removing a stale ground truth")?,
    }
    match d.inliers {
        Some(i) if i.len() != mapbench_evaluator::outliers::edge_count(&canonical) => {
            anyhow::bail!(
                "the inlier set has {} entries for the problem's {} edges",
                i.len(),
                mapbench_evaluator::outliers::edge_count(&canonical)
            )
        }
        Some(i) => truth::write_inliers(paths, d.slug, i).context("writing the inlier set under the truth dir")?,
        None => truth::remove_inliers(paths, d.slug).context("removing a stale inlier set")?,
    }
    // An optimum left from an earlier dataset of this name would be scored against.
    truth::remove(paths, d.slug, Hidden::Optimum).context("removing a stale optimum")?;
    truth::remove(paths, d.slug, Hidden::CleanOptimum).context("removing a stale clean optimum")?;
    Ok(Written {
        problem_file,
        sha256: hex::encode(Sha256::digest(text.as_bytes())),
        bytes: text.len() as i64,
        stats: problem_stats(&canonical),
        chi2_truth: truth.map(|(_, c)| c),
        inlier_ratio: d.inliers.and_then(|i| mapbench_evaluator::outliers::false_closure_ratio(&canonical, i)),
    })
}

/// Inserts the dataset row (and its preparation job) in the caller's transaction.
pub async fn insert(db: &mut Conn, suite_id: i64, d: &DatasetFiles<'_>, w: &Written) -> anyhow::Result<i64> {
    let row = NewDataset {
        suite_id,
        slug: d.slug,
        description: d.description,
        training: d.training,
        source_format: d.source_format,
        problem_file: &w.problem_file,
        problem_sha256: &w.sha256,
        problem_bytes: w.bytes,
        noise_level: d.noise_level,
        // The ratio it was made with, else its inlier set's: every dataset
        // with an inlier set has one (what `metrics::offered_on` asks).
        outlier_ratio: d.outliers.map(|(ratio, _)| ratio).or(w.inlier_ratio),
        outlier_kind: d.outliers.map(|(_, kind)| kind.name()),
        stats: &w.stats,
        chi2_truth: w.chi2_truth,
        account_id: d.owner,
    };
    Ok(db::insert_dataset(db, &row).await?)
}

/// `mapbench dataset import`'s options.
#[derive(Debug)]
pub struct ImportRequest<'a> {
    pub suite: &'a str,
    pub suite_name: Option<&'a str>,
    pub slug: &'a str,
    pub problem: &'a Path,
    pub truth: Option<&'a Path>,
    /// An inlier set (`inliers.txt`, as `mapbench generate outliers` writes it): kept hidden.
    pub inliers: Option<&'a Path>,
    /// The ratio and kind its false closures were made with (shown; needs `inliers`).
    pub outliers: Option<(f64, Kind)>,
    pub format: Option<Format>,
    pub training: bool,
    pub description: &'a str,
}

/// Imports a dataset, then prepares it (optimum and baselines) in this
/// process, unless a running server's worker has already taken the job.
pub async fn import(pool: &Pool, paths: &Paths, req: &ImportRequest<'_>) -> anyhow::Result<i64> {
    check_slug("suite", req.suite)?;
    check_slug("dataset", req.slug)?;
    if req.outliers.is_some() && req.inliers.is_none() {
        bail!("an outlier ratio and kind describe a dataset with an inlier set (--inliers)");
    }
    {
        let mut conn = pool.acquire().await?;
        if db::dataset_slug_taken(&mut conn, req.slug).await? {
            bail!("dataset '{}' exists already (slugs are unique across suites)", req.slug);
        }
    }
    let problem_path = req.problem.to_owned();
    let truth_path = req.truth.map(Path::to_owned);
    let inliers_path = req.inliers.map(Path::to_owned);
    let format = req.format;
    let (problem, truth, inliers, source_format) = tokio::task::spawn_blocking(move || {
        let problem = crate::files::read_problem(&problem_path, format)?;
        let name = problem_path.display().to_string();
        let source = crate::files::format_of(&problem_path, &name, format)?;
        let truth = truth_path.map(|t| crate::files::read_estimate(&t, None)).transpose()?;
        let inliers = match inliers_path {
            Some(p) => {
                let name = p.display().to_string();
                let bytes = std::fs::read(&p)
                    .map_err(|e| mapbench_evaluator::ParseError::new(&name, 0, format!("cannot read: {e}")))?;
                let edges = mapbench_evaluator::outliers::edge_count(&problem);
                Some(mapbench_evaluator::outliers::read_inliers(&name, &bytes, edges)?)
            }
            None => None,
        };
        Ok::<_, mapbench_evaluator::ParseError>((problem, truth, inliers, source))
    })
    .await??;
    let d = DatasetFiles {
        slug: req.slug,
        description: req.description,
        problem: &problem,
        truth: truth.as_ref(),
        inliers: inliers.as_deref(),
        outliers: req.outliers,
        source_format: source_format.name(),
        training: req.training,
        noise_level: None,
        owner: None,
    };
    let files = write_files(paths, &d)?;
    let mut tx = db::write_tx(pool).await?;
    let suite_id = match db::suite_by_slug(&mut tx, req.suite).await? {
        Some(s) => s.id,
        None => {
            let name = req.suite_name.unwrap_or(req.suite);
            let s = NewSuite { slug: req.suite, name, description: "", kind: crate::model::SuiteKind::Standard };
            db::insert_suite(&mut tx, &s).await?
        }
    };
    let dataset_id = insert(&mut tx, suite_id, &d, &files).await?;
    tx.commit().await?;
    info!(dataset = req.slug, suite = req.suite, "dataset imported; computing its optimum and baselines");
    Ok(dataset_id)
}
