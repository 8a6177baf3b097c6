//! Challenge suites: each participant's problems are generated for them
//! alone, on their first download, from a random seed that is never stored.
//! The deadline starts then; they upload once, and are scored against a
//! truth that never left the server. Per-dataset tuning cannot pay off: no
//! two participants share a problem, and nobody sees one before their clock
//! starts. The leaderboard ranks each row by the mean of a metric over its
//! own instances (a baseline's: over every participant's).

use anyhow::{Context, bail};
use mapbench_evaluator::generate::{Generated, LoopClosures, ManhattanConfig, manhattan};
use serde::{Deserialize, Serialize};

use crate::config::Paths;
use crate::db::{self, Conn, NewSuite, Pool};
use crate::import::{self, DatasetFiles};
use crate::truth::{self, Hidden};

/// How each participant's problems are drawn: 2D Manhattan worlds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Generator {
    pub poses: usize,
    /// Average node degree: 2 * edges / vertices (loop closures on top of odometry).
    pub avg_degree: f64,
}

impl Generator {
    pub fn check(&self) -> Result<(), String> {
        if !(10..=20_000).contains(&self.poses) {
            return Err(format!("poses: expected 10 to 20000, got {}", self.poses));
        }
        if !(self.avg_degree.is_finite() && (2.0..=10.0).contains(&self.avg_degree)) {
            return Err(format!("avg_degree: expected 2 to 10, got {}", self.avg_degree));
        }
        Ok(())
    }

    fn generate(&self, seed: u64) -> anyhow::Result<Generated> {
        Ok(manhattan(&ManhattanConfig {
            poses: self.poses,
            seed,
            loop_closures: LoopClosures::AvgDegree { avg_degree: self.avg_degree, min_radius: 0 },
            ..ManhattanConfig::default()
        })?)
    }
}

/// A challenge's rules.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Challenge {
    pub generator: Generator,
    /// Problems in each participant's set.
    pub instances: i64,
    /// Hours from a participant's first download to their deadline.
    pub deadline_hours: f64,
}

impl Challenge {
    pub fn check(&self) -> Result<(), String> {
        self.generator.check()?;
        if !(1..=100).contains(&self.instances) {
            return Err(format!("instances: expected 1 to 100, got {}", self.instances));
        }
        if !(self.deadline_hours.is_finite() && self.deadline_hours > 0.0 && self.deadline_hours <= 24.0 * 366.0) {
            return Err(format!(
                "deadline_hours: expected more than 0 and at most a year, got {}",
                self.deadline_hours
            ));
        }
        Ok(())
    }
}

/// A participant's problems and their deadline.
#[derive(Debug, Clone)]
pub struct InstanceSet {
    pub issued_at: i64,
    pub deadline_at: i64,
    pub datasets: Vec<db::Dataset>,
}

impl InstanceSet {
    pub fn closed(&self, now_ms: i64) -> bool {
        now_ms > self.deadline_at
    }
}

/// Creates a challenge suite; its instances are made as participants come.
pub async fn create(pool: &Pool, slug: &str, name: &str, description: &str, c: &Challenge) -> anyhow::Result<i64> {
    let mut tx = db::write_tx(pool).await?;
    let id = insert(&mut tx, slug, name, description, c).await?;
    tx.commit().await?;
    Ok(id)
}

/// Creates a challenge suite in the caller's write transaction.
pub async fn insert(tx: &mut Conn, slug: &str, name: &str, description: &str, c: &Challenge) -> anyhow::Result<i64> {
    import::check_slug("suite", slug)?;
    c.check().map_err(anyhow::Error::msg)?;
    if db::suite_by_slug(tx, slug).await?.is_some() {
        bail!("there is a suite '{slug}' already");
    }
    let new = NewSuite { slug, name, description, kind: "challenge" };
    let id = db::insert_suite(tx, &new).await?;
    let generator = serde_json::to_string(&c.generator)?;
    db::insert_challenge(tx, id, &generator, c.instances, c.deadline_hours).await?;
    Ok(id)
}

/// A challenge suite's rules; `None` for any other suite.
pub async fn of(conn: &mut Conn, suite_id: i64) -> anyhow::Result<Option<Challenge>> {
    let Some(row) = db::challenge(conn, suite_id).await? else { return Ok(None) };
    let generator = serde_json::from_str(&row.generator).context("a challenge's generator settings")?;
    Ok(Some(Challenge { generator, instances: row.instances, deadline_hours: row.deadline_hours }))
}

/// A participant's instance set, if they have one.
pub async fn set_of(conn: &mut Conn, suite_id: i64, account_id: i64) -> Result<Option<InstanceSet>, sqlx::Error> {
    let Some((issued_at, deadline_at)) = db::challenge_set(conn, suite_id, account_id).await? else {
        return Ok(None);
    };
    let datasets = db::datasets_seen_by(conn, suite_id, Some(account_id))
        .await?
        .into_iter()
        .filter(|d| d.account_id == Some(account_id))
        .collect();
    Ok(Some(InstanceSet { issued_at, deadline_at, datasets }))
}

/// A participant's instance set, made on the first call (their deadline
/// starts then); an error when the suite is no challenge. The worker then
/// prepares each instance (optimum and baselines).
pub async fn issue(pool: &Pool, paths: &Paths, suite: &db::Suite, account_id: i64) -> anyhow::Result<InstanceSet> {
    let mut conn = pool.acquire().await?;
    if let Some(set) = set_of(&mut conn, suite.id, account_id).await? {
        return Ok(set);
    }
    let Some(challenge) = of(&mut conn, suite.id).await? else { bail!("suite '{}' is not a challenge", suite.slug) };
    drop(conn);
    // The nonce keeps two first downloads at once (one set wins) off each
    // other's files; it also keeps a slug from naming its participant.
    let nonce = getrandom::u64().context("no randomness for the instances")?;
    let stem: String = suite.slug.chars().take(40).collect();
    let slugs: Vec<String> = (1..=challenge.instances).map(|k| format!("{stem}-{nonce:016x}-{k}")).collect();
    let paths_w = paths.clone();
    let slugs_w = slugs.clone();
    let generator = challenge.generator;
    let (problems, written) = tokio::task::spawn_blocking(move || {
        let mut problems = Vec::new();
        let mut written = Vec::new();
        for slug in &slugs_w {
            // A fresh seed per problem, never stored: nobody can draw the truth again.
            let seed = getrandom::u64().context("no randomness for the instances")?;
            let g = generator.generate(seed)?;
            let files = files_of(slug, &g, account_id);
            written.push(import::write_files(&paths_w, &files).with_context(|| slug.clone())?);
            problems.push(g);
        }
        Ok::<_, anyhow::Error>((problems, written))
    })
    .await??;
    let now = db::now_ms();
    let deadline = now + (challenge.deadline_hours * 3_600_000.0).round() as i64;
    let stored = async {
        let mut tx = db::write_tx(pool).await?;
        if !db::insert_challenge_set(&mut tx, suite.id, account_id, now, deadline).await? {
            return Ok(false);
        }
        for ((slug, g), w) in slugs.iter().zip(&problems).zip(&written) {
            import::insert(&mut tx, suite.id, &files_of(slug, g, account_id), w).await?;
        }
        tx.commit().await?;
        Ok::<_, anyhow::Error>(true)
    }
    .await;
    if !matches!(stored, Ok(true)) {
        // Another request made the set first, or storing failed: these files belong to no dataset.
        for slug in &slugs {
            remove_files(paths, slug);
        }
        stored?;
        let mut conn = pool.acquire().await?;
        return set_of(&mut conn, suite.id, account_id).await?.context("the instance set made beside this one");
    }
    let mut conn = pool.acquire().await?;
    set_of(&mut conn, suite.id, account_id).await?.context("the instance set just stored")
}

const DESCRIPTION: &str = "a challenge instance, drawn for one participant";

fn files_of<'a>(slug: &'a str, g: &'a Generated, account_id: i64) -> DatasetFiles<'a> {
    DatasetFiles {
        slug,
        description: DESCRIPTION,
        problem: &g.problem,
        truth: Some(&g.truth),
        source_format: "g2o",
        training: false,
        noise_level: None,
        owner: Some(account_id),
    }
}

/// Removes the files of an instance that was never stored.
fn remove_files(paths: &Paths, slug: &str) {
    let _ = std::fs::remove_file(paths.problem(&Paths::problem_file_name(slug)));
    let _ = truth::remove(paths, slug, Hidden::Truth);
}
