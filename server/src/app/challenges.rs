//! Challenge suites: each participant's problems are generated for them
//! alone, when they first ask, by a worker, from a random seed that is never
//! stored. The deadline starts when they are drawn; they upload once, and are scored against a
//! truth that never left the server. Per-dataset tuning cannot pay off: no
//! two participants share a problem, and nobody sees one before their clock
//! starts. The leaderboard ranks each row by the mean of a metric over its
//! own instances (a baseline's: over every participant's).

use anyhow::{Context, bail};
use mapbench_evaluator::generate::{Generated, LoopClosures, ManhattanConfig, manhattan};
use serde::{Deserialize, Serialize};

use crate::app::import::{self, DatasetFiles};
use crate::config::Paths;
use crate::db::queue;
use crate::db::{self, Conn, NewSuite, Pool};
use crate::model::{self, AccountId, SuiteKind};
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
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Challenge {
    pub generator: Generator,
    /// Problems in each participant's set.
    pub instances: i64,
    /// Hours from the drawing of a participant's set (soon after they ask) to their deadline.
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
    pub id: i64,
    /// When a worker drew it (the clock's start); `None` while it is being drawn.
    pub issued_at: Option<i64>,
    pub deadline_at: Option<i64>,
    /// Why the server could not draw it.
    pub error: Option<String>,
    pub datasets: Vec<model::Dataset>,
}

impl InstanceSet {
    pub fn drawn(&self) -> bool {
        self.issued_at.is_some()
    }

    pub fn closed(&self, now_ms: i64) -> bool {
        self.deadline_at.is_some_and(|d| now_ms > d)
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
    let new = NewSuite { slug, name, description, kind: SuiteKind::Challenge };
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

/// A participant's instance set, if they have asked for one.
pub async fn set_of(conn: &mut Conn, suite_id: i64, account_id: AccountId) -> Result<Option<InstanceSet>, sqlx::Error> {
    let Some(row) = db::challenge_set(conn, suite_id, account_id).await? else { return Ok(None) };
    // The instances show once the set is drawn, as its row said when it was
    // read: a worker that commits the drawing between the two reads must not
    // show them to a participant whose clock has not started.
    let datasets = match row.issued_at {
        Some(_) => db::datasets_seen_by(conn, suite_id, Some(account_id))
            .await?
            .into_iter()
            .filter(|d| d.account_id == Some(account_id))
            .collect(),
        None => Vec::new(),
    };
    Ok(Some(InstanceSet {
        id: row.id,
        issued_at: row.issued_at,
        deadline_at: row.deadline_at,
        error: row.error,
        datasets,
    }))
}

/// Asks for a participant's instance set, once: a worker draws it (only the
/// workers write the truth), and their clock starts when it is drawn. With
/// `retry`, a set the server failed to draw is drawn again. Returns the set
/// as it stands (being drawn, failed, or drawn).
pub async fn request(
    pool: &Pool,
    suite: &db::Suite,
    account_id: AccountId,
    retry: bool,
) -> anyhow::Result<InstanceSet> {
    let mut tx = db::write_tx(pool).await?;
    if of(&mut tx, suite.id).await?.is_none() {
        bail!("suite '{}' is not a challenge", suite.slug);
    }
    match db::request_challenge_set(&mut tx, suite.id, account_id).await? {
        Some(id) => {
            queue::enqueue(&mut tx, queue::JobKind::DrawInstances(id)).await?;
        }
        None => {
            // A set whose drawing failed on the server's side (the job gave up)
            // is drawn again when asked to (`retry`: the page's button; a
            // polling GET only reports the failure).
            let row = db::challenge_set(&mut tx, suite.id, account_id).await?.context("the set asked for")?;
            if retry && row.issued_at.is_none() && row.error.is_some() {
                db::finish_challenge_set(&mut tx, row.id, None, None, None).await?;
                queue::enqueue(&mut tx, queue::JobKind::DrawInstances(row.id)).await?;
            }
        }
    }
    tx.commit().await?;
    let mut conn = pool.acquire().await?;
    set_of(&mut conn, suite.id, account_id).await?.context("the instance set just asked for")
}

/// The worker's part: draws set `set_id`'s problems from fresh seeds, writes
/// their files, and stores them with the job's completion in one
/// transaction that starts the participant's clock. False when the lease was
/// lost (nothing is stored; the files are removed).
pub async fn draw(pool: &Pool, paths: &Paths, claim: &queue::Claim, set_id: i64) -> anyhow::Result<bool> {
    let mut conn = pool.acquire().await?;
    let set = db::challenge_set_by_id(&mut conn, set_id).await?.context("the instance set to draw")?;
    let suite = db::suite_by_id(&mut conn, set.suite_id).await?;
    let challenge = of(&mut conn, suite.id).await?.context("the challenge of the set")?;
    drop(conn);
    if set.issued_at.is_some() {
        // Drawn by an earlier attempt that committed: only the job is left to end.
        let mut tx = db::write_tx(pool).await?;
        let mine = queue::complete(&mut tx, claim, queue::Ended::Done).await?;
        tx.commit().await?;
        return Ok(mine);
    }
    let account_id = set.account_id;
    // The nonce keeps a slug from naming its participant, and a retried
    // attempt's files off an earlier attempt's.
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
    let stored = async {
        let mut tx = db::write_tx(pool).await?;
        if !queue::complete(&mut tx, claim, queue::Ended::Done).await? {
            return Ok(false);
        }
        for ((slug, g), w) in slugs.iter().zip(&problems).zip(&written) {
            import::insert(&mut tx, suite.id, &files_of(slug, g, account_id), w).await?;
        }
        let now = db::now_ms();
        let deadline = now + (challenge.deadline_hours * 3_600_000.0).round() as i64;
        db::finish_challenge_set(&mut tx, set_id, Some(now), Some(deadline), None).await?;
        tx.commit().await?;
        Ok::<_, anyhow::Error>(true)
    }
    .await;
    if !matches!(stored, Ok(true)) {
        // The lease was lost, or storing failed: these files belong to no dataset.
        for slug in &slugs {
            remove_files(paths, slug);
        }
    }
    stored
}

const DESCRIPTION: &str = "a challenge instance, drawn for one participant";

fn files_of<'a>(slug: &'a str, g: &'a Generated, account_id: AccountId) -> DatasetFiles<'a> {
    DatasetFiles {
        slug,
        description: DESCRIPTION,
        problem: &g.problem,
        truth: Some(&g.truth),
        inliers: None,
        outliers: None,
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
