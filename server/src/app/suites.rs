//! The default suites, generated on the first start from a secret random seed
//! (never stored: the problems are public, their truth is not, and the seed
//! would give the truth away). Sizes are chosen so that generating them,
//! finding their optima and scoring the baselines takes well under a minute on
//! two cores.

use crate::db::Pool;
use anyhow::Context;
use mapbench_evaluator::generate::robustness::RobustnessConfig;
use mapbench_evaluator::generate::{
    Generated, LandmarksConfig, LoopClosures, ManhattanConfig, SphereConfig, landmarks, manhattan, sphere,
};
use tracing::info;

use crate::app::generated::files_of;
pub use crate::app::generated::{GeneratedDataset, robustness_dataset};
use crate::app::import;
use crate::config::Paths;
use crate::db::{self, NewSuite};
use crate::model::{Accepts, Kind, SuiteKind};

/// A generated suite, before it is stored.
#[derive(Debug)]
pub struct GeneratedSuite {
    pub slug: String,
    pub name: String,
    pub description: String,
    pub kind: SuiteKind,
    /// What it takes (`db::Suite::accepts`).
    pub accepts: Accepts,
    /// Whether it is online (`db::Suite::online`).
    pub online: bool,
    pub datasets: Vec<GeneratedDataset>,
}

fn dataset(slug: &str, description: String, generated: Generated) -> GeneratedDataset {
    GeneratedDataset {
        slug: slug.to_owned(),
        description,
        generated,
        training: false,
        noise_level: None,
        inliers: None,
        outliers: None,
    }
}

fn manhattan_world(poses: usize, avg_degree: f64, seed: u64) -> anyhow::Result<Generated> {
    Ok(manhattan(&ManhattanConfig {
        poses,
        seed,
        loop_closures: LoopClosures::AvgDegree { avg_degree, min_radius: 0 },
        ..ManhattanConfig::default()
    })?)
}

/// Sets a suite's submission quota (`count` uploads per `hours`); false when
/// there is no such suite.
pub async fn set_quota(pool: &Pool, slug: &str, count: i64, hours: f64) -> Result<bool, sqlx::Error> {
    let mut tx = db::write_tx(pool).await?;
    let set = db::set_quota(&mut tx, slug, count, hours).await?;
    tx.commit().await?;
    Ok(set)
}

/// Sets what a suite takes ('files', 'code' or 'both') and whether its
/// problems are hidden. When it now takes code, each of its datasets is
/// prepared again (its baselines with the reference solver's WASI row),
/// and is not ready meanwhile, so that no submission is scored while its
/// optimum is rewritten; returns how many were queued.
pub async fn set_accepts(pool: &Pool, slug: &str, accepts: Accepts, problems_hidden: bool) -> anyhow::Result<usize> {
    set_accepts_online(pool, slug, accepts, problems_hidden, false).await
}

/// [`set_accepts`], and whether the suite is online (ONLINE.md: its datasets
/// are fed to modules a step at a time, each step timed in the sandbox, with
/// the online references run on each), which takes modules only.
pub async fn set_accepts_online(
    pool: &Pool,
    slug: &str,
    accepts: Accepts,
    problems_hidden: bool,
    online: bool,
) -> anyhow::Result<usize> {
    let mut tx = pool.write_tx().await?;
    let Some(suite) = db::suite_by_slug(&mut tx, slug).await? else { anyhow::bail!("there is no suite '{slug}'") };
    if suite.kind == SuiteKind::Challenge {
        anyhow::bail!("suite '{slug}' is a challenge: it takes its participants' posteriors only");
    }
    if online && accepts != Accepts::Code {
        anyhow::bail!("an online suite takes modules only (code), not '{}'", accepts.as_str());
    }
    db::set_suite_accepts(&mut tx, suite.id, accepts, problems_hidden, online).await?;
    let mut queued = 0;
    if accepts.takes(Kind::Code) {
        for d in db::datasets_of_suite(&mut tx, suite.id).await? {
            if !db::queue::has_open_job(&mut tx, "dataset_id", d.id).await? {
                db::mark_dataset_unready(&mut tx, d.id).await?;
                db::queue::enqueue(&mut tx, db::queue::JobKind::PrepareDataset(d.id)).await?;
                queued += 1;
            }
        }
    }
    tx.commit().await?;
    info!(suite = slug, accepts = accepts.as_str(), problems_hidden, queued, "suite's submissions set");
    Ok(queued)
}

/// The `k`th problem's own stream of the suites' seed.
fn stream(seed: u64, k: u64) -> u64 {
    seed.wrapping_add(k.wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// Generates every default suite from `seed`.
fn generate(seed: u64, defaults: Defaults) -> anyhow::Result<Vec<GeneratedSuite>> {
    let s = |k: u64| stream(seed, k);
    let mut small = dataset(
        "manhattan-small",
        "500 poses, average degree 2.6 (training: its ground truth is public)".into(),
        manhattan_world(500, 2.6, s(1))?,
    );
    small.training = true;
    let manhattan_suite = GeneratedSuite {
        slug: "manhattan-2d".into(),
        name: "2D Manhattan worlds".into(),
        description: "Synthetic 2D pose graphs on a grid world (Olson's Manhattan world), of growing size and \
                      loop-closure density."
            .into(),
        kind: SuiteKind::Standard,
        accepts: Accepts::Both,
        online: false,
        datasets: vec![
            small,
            dataset("manhattan-medium", "1500 poses, average degree 3.2".into(), manhattan_world(1500, 3.2, s(2))?),
            dataset("manhattan-large", "3000 poses, average degree 4.0".into(), manhattan_world(3000, 4.0, s(3))?),
        ],
    };
    let sphere_of = |poses, k| sphere(&SphereConfig { poses, seed: s(k), ..SphereConfig::default() });
    let sphere_suite = GeneratedSuite {
        slug: "sphere-3d".into(),
        name: "3D spheres".into(),
        description: "Synthetic 3D pose graphs: a spiral over a sphere with loop closures to the ring below \
                      (like sphere2500)."
            .into(),
        kind: SuiteKind::Standard,
        accepts: Accepts::Both,
        online: false,
        datasets: vec![
            dataset("sphere-small", "400 poses".into(), sphere_of(400, 4)?),
            dataset("sphere-medium", "1000 poses".into(), sphere_of(1000, 5)?),
        ],
    };
    let landmarks_of = |poses, landmarks_n, k| {
        landmarks(&LandmarksConfig { poses, landmarks: landmarks_n, seed: s(k), ..LandmarksConfig::default() })
    };
    let landmark_suite = GeneratedSuite {
        slug: "landmarks-2d".into(),
        name: "2D landmarks".into(),
        description: "Synthetic 2D pose/feature graphs: odometry and range-limited point observations.".into(),
        kind: SuiteKind::Standard,
        accepts: Accepts::Both,
        online: false,
        datasets: vec![
            dataset("landmarks-small", "300 poses, 60 landmarks".into(), landmarks_of(300, 60, 6)?),
            dataset("landmarks-medium", "1000 poses, 150 landmarks".into(), landmarks_of(1000, 150, 7)?),
        ],
    };
    let outliers_suite = outliers(s(9))?;
    let online_suite = online(s(10), defaults.online_largest_poses)?;
    Ok(vec![manhattan_suite, sphere_suite, landmark_suite, outliers_suite, online_suite])
}

/// The online track's default suite (ONLINE.md): five Manhattan worlds of
/// `largest` / 5 to `largest` poses (1,000 to 5,000 by default), fed to
/// modules a step at a time.
fn online(seed: u64, largest: usize) -> anyhow::Result<GeneratedSuite> {
    let s = |k: u64| stream(seed, k);
    let mut datasets = Vec::new();
    for k in 1..=5 {
        let poses = (largest * k as usize / 5).max(2);
        let world = manhattan(&ManhattanConfig::sized(poses, s(k)))?;
        datasets.push(dataset(&format!("online-{poses}"), format!("{poses} poses, fed one at a time"), world));
    }
    Ok(GeneratedSuite {
        slug: "online-2d".into(),
        name: "2D online".into(),
        description: "Manhattan worlds fed to a module one pose at a time with the edges it completes \
                      (ONLINE.md); the server times every step in its sandbox. Ranked by the amortised step \
                      time over the incremental-batch reference's on the same dataset, the worst case beside \
                      it. Submit one module."
            .into(),
        kind: SuiteKind::Standard,
        accepts: Accepts::Code,
        online: true,
        datasets,
    })
}

/// The false-loop-closure track's default suite: small Manhattan worlds with
/// false closures at each ratio (false over true closures) and kind, two
/// problems each, and one training problem whose truth and inlier set are public.
fn outliers(seed: u64) -> anyhow::Result<GeneratedSuite> {
    use mapbench_evaluator::generate::outliers::{Corruption, Kind, corrupt};
    let s = |k: u64| stream(seed, k);
    const POSES: usize = 200;
    const GROUP: usize = 5;
    let corrupted = |slug: String, ratio: f64, kind: Kind, k: u64| -> anyhow::Result<GeneratedDataset> {
        let world = manhattan_world(POSES, 3.0, s(k))?;
        let c = Corruption { ratio, kind, group_size: GROUP, seed: s(k + 1000) };
        let out = corrupt(&world.problem, &c, &mut |_| {})?;
        let what = match (ratio, kind) {
            (0.0, _) => "no false loop closures".to_owned(),
            (_, Kind::Group) => format!("{} false loop closures in groups of {GROUP} (ratio {ratio})", out.added),
            (_, Kind::Local) => format!("{} false loop closures a few steps long (ratio {ratio})", out.added),
            (_, Kind::Random) => format!("{} false loop closures between random poses (ratio {ratio})", out.added),
        };
        let description = format!("{POSES} poses, {} true loop closures, {what}", out.true_closures);
        let generated = Generated { problem: out.problem, ..world };
        Ok(GeneratedDataset {
            slug,
            description,
            generated,
            training: false,
            noise_level: None,
            inliers: Some(out.inliers),
            outliers: Some((ratio, kind)),
        })
    };
    let mut training = corrupted("outliers-training".into(), 0.2, Kind::Random, 1)?;
    training.training = true;
    training.description.push_str(" (training: its ground truth and inlier set are public)");
    let mut datasets = vec![training];
    let mut k = 2;
    for index in 0..2 {
        datasets.push(corrupted(format!("outliers-r0-p{index}"), 0.0, Kind::Random, k)?);
        k += 1;
    }
    for ratio in [0.1, 0.2, 0.5, 1.0] {
        for (kind, name) in [(Kind::Random, "random"), (Kind::Local, "local"), (Kind::Group, "group")] {
            for index in 0..2 {
                let slug = format!("outliers-r{}-{name}-p{index}", (ratio * 100.0_f64).round());
                datasets.push(corrupted(slug, ratio, kind, k)?);
                k += 1;
            }
        }
    }
    Ok(GeneratedSuite {
        slug: "outliers-2d".into(),
        name: "2D false loop closures".into(),
        description: "Small Manhattan worlds with false loop closures mixed in (random, local, or in mutually \
                      consistent groups), from none to as many as true ones. The inlier sets are hidden; a \
                      method solves a problem when its map is within 0.1 m^2 (MSE) of the optimum of the true \
                      edges alone. Archives may declare each edge's weight (<dataset>.weights.csv) for precision \
                      and recall."
            .into(),
        kind: SuiteKind::Standard,
        accepts: Accepts::Files,
        online: false,
        datasets,
    })
}

/// A robustness suite: `config.per_level` problems at each noise level
/// ([`robustness_dataset`]), generated at once.
pub fn robustness(
    slug: &str,
    prefix: &str,
    name: &str,
    description: &str,
    config: &RobustnessConfig,
) -> anyhow::Result<GeneratedSuite> {
    let mut datasets = Vec::new();
    for level in 1..=config.levels {
        for index in 0..config.per_level {
            datasets.push(robustness_dataset(config, prefix, level, index)?);
        }
    }
    Ok(GeneratedSuite {
        slug: slug.to_owned(),
        name: name.to_owned(),
        description: description.to_owned(),
        kind: SuiteKind::Robustness,
        accepts: Accepts::Files,
        online: false,
        datasets,
    })
}

/// The default robustness suite's plan: the paper's scale, 10 rotation noise
/// levels of 0.032 to 0.32 rad with `per_level` small Manhattan worlds each
/// (100 by default: a thousand problems), generated in the background.
pub fn default_robustness_plan(per_level: usize) -> crate::app::planned::Plan {
    crate::app::planned::Plan::Robustness {
        prefix: "robust".into(),
        levels: 10,
        per_level,
        poses: 150,
        sigma_xy: 0.1,
        sigma_theta_step: 0.032,
    }
}

/// The default suites' knobs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Defaults {
    /// Problems per noise level of `robustness-2d` (`serve --robustness-per-level`).
    pub robustness_per_level: usize,
    /// Poses of the largest dataset of `online-2d` (`serve --online-largest-poses`).
    pub online_largest_poses: usize,
}

impl Default for Defaults {
    fn default() -> Self {
        Defaults { robustness_per_level: 100, online_largest_poses: 5000 }
    }
}

/// Creates the default suites when the database has none. The worker then
/// prepares each dataset (optimum and baselines).
pub async fn create_defaults_if_empty(pool: &Pool, paths: &Paths, defaults: Defaults) -> anyhow::Result<bool> {
    if db::suite_count(pool).await? > 0 {
        return Ok(false);
    }
    let seed = getrandom::u64().map_err(|e| anyhow::anyhow!("no randomness for the suites' seed: {e}"))?;
    info!("first start: generating the default suites from a secret random seed");
    let suites = tokio::task::spawn_blocking(move || generate(seed, defaults)).await??;
    // Under the writers' lock from the second look to the commit: two
    // processes starting at once on one database (and shared folders) must
    // not both write the files, nor both insert.
    let mut tx = db::write_tx(pool).await?;
    if db::suite_count_in(&mut tx).await? > 0 {
        return Ok(false);
    }
    let (suites, files) = write_files(paths, suites).await?;
    insert(&mut tx, &suites, &files).await?;
    // The robustness suite at the paper's scale: its datasets come in batches
    // from the workers (`app::planned`), after this start.
    let new = NewSuite {
        slug: "robustness-2d",
        name: "2D robustness",
        description: "Small Manhattan worlds at growing rotation noise (the paper's section VI), many per noise \
                      level. A method solves a problem when its chi2 is within 1% of the optimum's; the fraction \
                      solved per noise level is its robustness curve, with a 95% binomial interval. Submit one \
                      archive of posteriors, or one module.",
        kind: SuiteKind::Robustness,
    };
    let robustness_id = db::insert_suite(&mut tx, &new).await?;
    db::set_suite_accepts(&mut tx, robustness_id, Accepts::Both, false, false).await?;
    let plan = default_robustness_plan(defaults.robustness_per_level);
    crate::app::planned::plan(&mut tx, robustness_id, &plan).await?;
    info!(
        suite = "robustness-2d",
        planned = plan.planned(),
        "suite created: its datasets are generated in the background"
    );
    let rules = crate::app::challenges::Challenge {
        generator: crate::app::challenges::Generator { poses: 500, avg_degree: 3.0 },
        instances: 3,
        deadline_hours: 72.0,
    };
    crate::app::challenges::insert(
        &mut tx,
        "challenge-2d",
        "2D challenge",
        "Three Manhattan worlds of 500 poses drawn for each participant alone when they ask for them; 72 hours \
         from then to upload once. Nobody has seen the problems or their truth, so tuning cannot pay.",
        &rules,
    )
    .await?;
    tx.commit().await?;
    info!(suite = "challenge-2d", "challenge suite created: its instances are drawn for each participant");
    Ok(true)
}

/// Writes generated suites' files and stores them, each dataset with its
/// preparation job, in one transaction (a worker then prepares them).
pub async fn store(pool: &Pool, paths: &Paths, suites: Vec<GeneratedSuite>) -> anyhow::Result<()> {
    let (suites, files) = write_files(paths, suites).await?;
    let mut tx = db::write_tx(pool).await?;
    insert(&mut tx, &suites, &files).await?;
    tx.commit().await?;
    Ok(())
}

/// Writes each dataset's problem and truth (blocking I/O: off the executor).
async fn write_files(
    paths: &Paths,
    suites: Vec<GeneratedSuite>,
) -> anyhow::Result<(Vec<GeneratedSuite>, Vec<import::Written>)> {
    let paths = paths.clone();
    tokio::task::spawn_blocking(move || {
        let mut files = Vec::new();
        for suite in &suites {
            for d in &suite.datasets {
                files.push(import::write_files(&paths, &files_of(d)).with_context(|| d.slug.clone())?);
            }
        }
        Ok::<_, anyhow::Error>((suites, files))
    })
    .await?
}

async fn insert(tx: &mut db::Conn, suites: &[GeneratedSuite], files: &[import::Written]) -> anyhow::Result<()> {
    let mut files = files.iter();
    for suite in suites {
        let new = NewSuite { slug: &suite.slug, name: &suite.name, description: &suite.description, kind: suite.kind };
        let suite_id = db::insert_suite(tx, &new).await?;
        db::set_suite_accepts(tx, suite_id, suite.accepts, false, suite.online).await?;
        for d in &suite.datasets {
            let f = files.next().context("one set of files per dataset")?;
            import::insert(tx, suite_id, &files_of(d), f).await?;
        }
        info!(suite = suite.slug, datasets = suite.datasets.len(), "suite created");
    }
    Ok(())
}
