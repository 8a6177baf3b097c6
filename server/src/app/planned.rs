//! Suites whose datasets a worker generates in the background: the paper's
//! robustness suite at its scale ("a large number of synthetic data problems
//! (thousands)"). The suite row carries its plan (`suites.generator`: the
//! generator and its knobs, never a seed), and a `fill_suite` job generates
//! the next [`BATCH`] of the missing datasets, stores them with their
//! preparation jobs and queues the next fill, in the transaction that ends
//! it. So the first start creates the suite and returns, the boards fill in
//! as datasets are prepared, and a restart, a crash or a lost lease resumes
//! where the last committed batch ended ([`resume`]).
//!
//! Every batch draws a fresh seed that nobody stores: the problems are
//! public, their truth is not.

use anyhow::Context;
use mapbench_evaluator::generate::robustness::RobustnessConfig;
use serde::{Deserialize, Serialize};
use tracing::{info, warn};

use crate::app::generated::{GeneratedDataset, files_of, robustness_dataset};
use crate::app::import;
use crate::config::Paths;
use crate::db::{self, Pool, queue};

/// Datasets generated per `fill_suite` job: a fraction of a second of
/// generating and writing under the writers' lock.
pub const BATCH: usize = 50;

/// What a planned suite's datasets are (`suites.generator`, as JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "generator", rename_all = "snake_case")]
pub enum Plan {
    /// `per_level` Manhattan worlds of `poses` poses at each of `levels`
    /// rotation noise levels (`sigma_theta_step` times the level), named
    /// `{prefix}-l{level}-p{index}`.
    Robustness { prefix: String, levels: usize, per_level: usize, poses: usize, sigma_xy: f64, sigma_theta_step: f64 },
}

impl Plan {
    /// The plan of `suite`, if it has one; one that does not read is logged and ignored.
    pub fn of(suite: &db::Suite) -> Option<Plan> {
        let text = suite.generator.as_deref()?;
        serde_json::from_str(text)
            .inspect_err(|e| warn!(suite = %suite.slug, "the suite's generator does not read: {e}"))
            .ok()
    }

    /// How many datasets the suite has when it is complete.
    pub fn planned(&self) -> usize {
        match self {
            Plan::Robustness { levels, per_level, .. } => levels * per_level,
        }
    }

    /// Every dataset's slug with its place, in the order they are made:
    /// index by index across the levels, so that every level grows alike
    /// and a partial suite already has a whole curve.
    fn datasets(&self) -> Vec<(String, usize, usize)> {
        match self {
            Plan::Robustness { prefix, levels, per_level, .. } => (0..*per_level)
                .flat_map(|index| (1..=*levels).map(move |level| (format!("{prefix}-l{level}-p{index}"), level, index)))
                .collect(),
        }
    }

    /// The slugs of the plan's datasets.
    pub fn slugs(&self) -> std::collections::HashSet<String> {
        self.datasets().into_iter().map(|(slug, ..)| slug).collect()
    }

    /// The plan's datasets that `have` (slugs) lacks, in the order they are made.
    fn missing(&self, have: &[String]) -> Vec<(String, usize, usize)> {
        let have: std::collections::HashSet<&str> = have.iter().map(String::as_str).collect();
        self.datasets().into_iter().filter(|(slug, ..)| !have.contains(slug.as_str())).collect()
    }

    /// The dataset at `(level, index)`, from `seed`.
    fn generate(&self, level: usize, index: usize, seed: u64) -> anyhow::Result<GeneratedDataset> {
        match self {
            Plan::Robustness { prefix, levels, per_level, poses, sigma_xy, sigma_theta_step } => {
                let config = RobustnessConfig {
                    levels: *levels,
                    per_level: *per_level,
                    poses: *poses,
                    seed,
                    sigma_xy: *sigma_xy,
                    sigma_theta_step: *sigma_theta_step,
                };
                robustness_dataset(&config, prefix, level, index)
            }
        }
    }
}

/// A planned suite's progress, for its pages: datasets there, prepared, planned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    pub generated: usize,
    pub ready: usize,
    pub planned: usize,
}

impl Progress {
    /// Of `suite` with `datasets` (those the plan names count): `None` for a
    /// suite without a plan.
    pub fn of(suite: &db::Suite, datasets: &[crate::model::Dataset]) -> Option<Progress> {
        let plan = Plan::of(suite)?;
        let slugs = plan.slugs();
        let planned: Vec<&crate::model::Dataset> = datasets.iter().filter(|d| slugs.contains(&d.slug)).collect();
        Some(Progress {
            generated: planned.len(),
            ready: planned.iter().filter(|d| d.ready_at.is_some()).count(),
            planned: plan.planned(),
        })
    }

    /// Whether every planned dataset is there (submissions are taken then).
    pub fn complete(&self) -> bool {
        self.generated >= self.planned
    }
}

/// Stores `plan` on the suite and queues its first fill, in the caller's transaction.
pub async fn plan(tx: &mut db::Conn, suite_id: i64, plan: &Plan) -> anyhow::Result<()> {
    db::set_suite_generator(tx, suite_id, &serde_json::to_string(plan)?).await?;
    queue::enqueue(tx, queue::JobKind::FillSuite(suite_id)).await?;
    Ok(())
}

/// Queues a fill for every planned suite that misses datasets and has no
/// fill queued (its chain ended: a job failed for good); returns how many.
pub async fn resume(pool: &Pool) -> anyhow::Result<usize> {
    let suites = db::suites(pool).await?;
    let mut tx = db::write_tx(pool).await?;
    let mut queued = 0;
    for suite in suites {
        let Some(plan) = Plan::of(&suite) else { continue };
        let have: Vec<String> = db::datasets_of_suite(&mut tx, suite.id).await?.into_iter().map(|d| d.slug).collect();
        if !plan.missing(&have).is_empty() && !queue::has_open_job(&mut tx, "suite_id", suite.id).await? {
            queue::enqueue(&mut tx, queue::JobKind::FillSuite(suite.id)).await?;
            queued += 1;
        }
    }
    tx.commit().await?;
    Ok(queued)
}

/// What one fill did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Filled {
    pub added: usize,
    /// Still missing after this batch (another fill is queued when > 0).
    pub missing: usize,
}

/// The worker's `fill_suite` job: generates up to [`BATCH`] of the suite's
/// missing datasets and stores them, their preparation jobs and the next
/// fill, in the transaction that ends `claim`. The files are written under
/// the writers' lock once the lease is known to be this claim's, so that a
/// worker that lost its lease writes nothing. `None`: the lease was lost.
pub async fn fill(pool: &Pool, paths: &Paths, claim: &queue::Claim, suite_id: i64) -> anyhow::Result<Option<Filled>> {
    let mut conn = pool.acquire().await?;
    let suite = db::suite_by_id(&mut conn, suite_id).await?;
    let have: Vec<String> = db::datasets_of_suite(&mut conn, suite_id).await?.into_iter().map(|d| d.slug).collect();
    drop(conn);
    let plan = Plan::of(&suite).context("the suite has no plan to fill")?;
    let batch: Vec<(String, usize, usize)> = plan.missing(&have).into_iter().take(BATCH).collect();
    let seed = getrandom::u64().map_err(|e| anyhow::anyhow!("no randomness for the suite's seed: {e}"))?;
    // Generating is CPU work: off the executor, before the lock.
    let generated = {
        let (plan, batch) = (plan.clone(), batch.clone());
        tokio::task::spawn_blocking(move || {
            batch
                .iter()
                .map(|(_, level, index)| plan.generate(*level, *index, seed))
                .collect::<anyhow::Result<Vec<_>>>()
        })
        .await??
    };
    let mut tx = db::write_tx(pool).await?;
    if !queue::complete(&mut tx, claim, queue::Ended::Done).await? {
        return Ok(None);
    }
    // Under the lock, again: what another process added meanwhile is left alone.
    let mut now: Vec<String> = db::datasets_of_suite(&mut tx, suite_id).await?.into_iter().map(|d| d.slug).collect();
    let fresh: Vec<GeneratedDataset> = generated.into_iter().filter(|d| !now.contains(&d.slug)).collect();
    let (fresh, written) = {
        let paths = paths.clone();
        tokio::task::spawn_blocking(move || {
            let written = fresh
                .iter()
                .map(|d| import::write_files(&paths, &files_of(d)).with_context(|| d.slug.clone()))
                .collect::<anyhow::Result<Vec<_>>>()?;
            Ok::<_, anyhow::Error>((fresh, written))
        })
        .await??
    };
    for (d, w) in fresh.iter().zip(&written) {
        import::insert(&mut tx, suite_id, &files_of(d), w).await?;
    }
    now.extend(fresh.iter().map(|d| d.slug.clone()));
    let missing = plan.missing(&now).len();
    if missing > 0 {
        queue::enqueue(&mut tx, queue::JobKind::FillSuite(suite_id)).await?;
    }
    tx.commit().await?;
    info!(suite = %suite.slug, added = fresh.len(), missing, "planned suite filled in");
    Ok(Some(Filled { added: fresh.len(), missing }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan() -> Plan {
        Plan::Robustness {
            prefix: "t".into(),
            levels: 3,
            per_level: 40,
            poses: 30,
            sigma_xy: 0.1,
            sigma_theta_step: 0.05,
        }
    }

    #[test]
    fn a_batch_takes_every_level_alike_and_skips_what_is_there() {
        let p = plan();
        assert_eq!(p.planned(), 120);
        let have = vec!["t-l1-p0".to_owned(), "t-l2-p0".to_owned()];
        let missing = p.missing(&have);
        assert_eq!(missing.len(), 118);
        assert_eq!(missing[0], ("t-l3-p0".to_owned(), 3, 0), "index by index across the levels");
        // With the two there, the batch leaves the levels within one of each other.
        let mut per_level = [1usize, 1, 0];
        for (_, level, _) in missing.iter().take(BATCH) {
            per_level[level - 1] += 1;
        }
        assert_eq!(per_level, [18, 17, 17]);
        assert!(p.slugs().contains("t-l3-p39") && !p.slugs().contains("t-l4-p0"));
    }

    #[test]
    fn a_plan_reads_back_as_stored_and_a_bad_one_is_none() {
        let text = serde_json::to_string(&plan()).unwrap();
        assert!(text.starts_with(r#"{"generator":"robustness","#), "{text}");
        assert_eq!(serde_json::from_str::<Plan>(&text).unwrap(), plan());
        assert!(serde_json::from_str::<Plan>(r#"{"generator":"sphere"}"#).is_err());
    }
}
