//! The server's commands: `serve`, `worker`, `dataset import`, `token create`.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use mapbench_evaluator::Format;

use crate::archive::Limits;
use crate::cli::Failure;
use crate::config::Paths;
use crate::model;
use crate::serve::{ServeSettings, Settings};

/// Where the database, the problems and the hidden truth live.
#[derive(Debug, Clone, clap::Args)]
pub struct Dirs {
    /// The data dir: the public problem files, and the SQLite database (mapbench.db) unless --database-url names one.
    #[arg(long, env = "MAPBENCH_DATA_DIR", default_value = "data")]
    data_dir: PathBuf,
    /// The truth dir: ground truth and optima. Never served; keep it out of any web root.
    #[arg(long, env = "MAPBENCH_TRUTH_DIR", default_value = "hidden_truth")]
    truth_dir: PathBuf,
    /// The database: sqlite://PATH, or postgres://USER:PASSWORD@HOST:PORT/DATABASE for workers on many machines
    /// [default: sqlite://DATA_DIR/mapbench.db]
    #[arg(long, env = "DATABASE_URL", hide_env_values = true)]
    database_url: Option<String>,
}

impl Dirs {
    fn paths(&self) -> Result<Paths, Failure> {
        let paths = Paths::new(&self.data_dir, &self.truth_dir);
        match &self.database_url {
            None => Ok(paths),
            Some(url) => crate::db::Location::parse(url)
                .map(|l| paths.with_database(l))
                .map_err(|e| Failure::Input(format!("--database-url: {e}"))),
        }
    }
}

/// Opens the database that `paths` names, saying which when it cannot.
pub(crate) async fn open_database(paths: &Paths) -> Result<crate::db::Pool, Failure> {
    let location = paths.database();
    crate::db::open(&location).await.map_err(|e| Failure::Internal(format!("database {}: {e}", location.redacted())))
}

/// The worker's knobs (serve runs workers too).
#[derive(Debug, Clone, clap::Args)]
pub struct WorkerArgs {
    #[command(flatten)]
    dirs: Dirs,
    /// Workers in this process, each running one job's CPU work at a time and
    /// claiming the next job meanwhile (serve: 0 runs none, for a server beside
    /// separate `mapbench worker` processes). One by default: the times a
    /// worker stores are measured with no other job's CPU work beside it.
    #[arg(long, env = "MAPBENCH_WORKERS", default_value_t = 1)]
    workers: usize,
    /// A claimed job is claimed again by another worker this many seconds after its worker last renewed its lease.
    #[arg(long, env = "MAPBENCH_LEASE_SECONDS", default_value_t = 60.0)]
    lease_seconds: f64,
    /// How often an idle worker looks for jobs queued by other processes (seconds).
    #[arg(long, env = "MAPBENCH_POLL_SECONDS", default_value_t = 1.0)]
    poll_seconds: f64,
    /// Each reference solver stops after this many seconds.
    #[arg(long, env = "MAPBENCH_SOLVER_TIME_LIMIT", default_value_t = 600.0)]
    solver_time_limit: f64,
    /// Each run of a submitted module (and of the WASI reference solver) on a dataset stops after this many seconds.
    #[arg(long, env = "MAPBENCH_CODE_TIME_LIMIT", default_value_t = 600.0)]
    code_time_limit: f64,
    /// The most memory a submitted module may use, in MiB.
    #[arg(long, env = "MAPBENCH_CODE_MEMORY_MB", default_value_t = 2048)]
    code_memory_mb: usize,
    /// On an online suite, each step of a module (its DONE after the step's lines) must come within this many seconds.
    #[arg(long, env = "MAPBENCH_ONLINE_STEP_LIMIT", default_value_t = 60.0)]
    online_step_limit: f64,
    /// The online reference incremental-naive (a solve from scratch at every step) runs on problems of at most this many vertices.
    #[arg(long, env = "MAPBENCH_ONLINE_NAIVE_MAX_VERTICES", default_value_t = 1000)]
    online_naive_max_vertices: usize,
}

fn seconds(what: &str, s: f64) -> Result<Duration, Failure> {
    Duration::try_from_secs_f64(s)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| Failure::Input(format!("{what}: expected a positive number of seconds, got {s}")))
}

impl WorkerArgs {
    /// `in_server`: the workers of `serve`, which may be none.
    fn settings(&self, in_server: bool) -> Result<Settings, Failure> {
        if self.workers == 0 && !in_server {
            return Err(Failure::Input("--workers: at least 1 (a worker process with no workers does nothing)".into()));
        }
        Ok(Settings {
            paths: self.dirs.paths()?,
            workers: self.workers,
            lease: seconds("--lease-seconds", self.lease_seconds)?,
            poll: seconds("--poll-seconds", self.poll_seconds)?,
            solver_time_limit: Some(seconds("--solver-time-limit", self.solver_time_limit)?),
            code_limits: crate::sandbox::Limits {
                time: seconds("--code-time-limit", self.code_time_limit)?,
                memory_bytes: match self.code_memory_mb {
                    // wasm32 addresses 4 GiB at most.
                    m @ 1..=4096 => m << 20,
                    m => return Err(Failure::Input(format!("--code-memory-mb: expected 1 to 4096, got {m}"))),
                },
                ..Default::default()
            },
            online: crate::code::OnlineSettings {
                step_limit: seconds("--online-step-limit", self.online_step_limit)?,
                naive_max_vertices: self.online_naive_max_vertices,
            },
        })
    }
}

#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on (port 0: any free port; the address is printed on stdout).
    #[arg(long, env = "MAPBENCH_ADDR", default_value = "127.0.0.1:8080")]
    addr: SocketAddr,
    /// The folder served under /static (CSS, icons): nothing else is served as files.
    #[arg(long, env = "MAPBENCH_STATIC_DIR")]
    static_dir: Option<PathBuf>,
    /// Do not create the default suites on the first start (for a server that imports its own).
    #[arg(long, env = "MAPBENCH_NO_DEFAULT_SUITES")]
    no_default_suites: bool,
    /// Problems per noise level (of 10) of the default robustness suite, which
    /// the workers generate and prepare in the background after the first start.
    #[arg(long, env = "MAPBENCH_ROBUSTNESS_PER_LEVEL", default_value_t = 100, value_parser = clap::value_parser!(u32).range(1..=1000))]
    robustness_per_level: u32,
    /// Poses of the largest problem of the default online suite (five, from a fifth of this up).
    #[arg(long, env = "MAPBENCH_ONLINE_LARGEST_POSES", default_value_t = 5000, value_parser = clap::value_parser!(u32).range(10..=100_000))]
    online_largest_poses: u32,
    /// The largest upload accepted (the request body), in MiB.
    #[arg(long, env = "MAPBENCH_MAX_UPLOAD_MB", default_value_t = 256)]
    max_upload_mb: usize,
    /// The most files an uploaded archive may hold.
    #[arg(long, env = "MAPBENCH_MAX_ARCHIVE_ENTRIES", default_value_t = Limits::default().max_entries)]
    max_archive_entries: usize,
    /// The most an uploaded archive may decompress to, all files together, in MiB.
    #[arg(long, env = "MAPBENCH_MAX_UNPACKED_MB", default_value_t = Limits::default().max_total_bytes >> 20)]
    max_unpacked_mb: u64,
    /// The largest single file in an upload, decompressed, in MiB.
    #[arg(long, env = "MAPBENCH_MAX_FILE_MB", default_value_t = Limits::default().max_file_bytes >> 20)]
    max_file_mb: u64,
    /// Requests per second per client address (0: no limit, as for benchmarks or behind a proxy that limits).
    #[arg(long, env = "MAPBENCH_RATE_LIMIT", default_value_t = crate::http::ratelimit::DEFAULT_RATE_LIMIT)]
    rate_limit: u32,
    /// Mark session cookies Secure and send Strict-Transport-Security: set it when browsers reach the
    /// server over HTTPS (behind a proxy).
    #[arg(long, env = "MAPBENCH_SECURE_COOKIES")]
    secure_cookies: bool,
    /// How accounts come to be: open (anybody signs up and submits), approve (an admin approves an
    /// account before it submits to suites with hidden data: mapbench account approve NAME), or closed
    /// (no sign-up; accounts from mapbench token create --name).
    #[arg(long, env = "MAPBENCH_SIGNUP", value_enum, default_value_t = crate::app::accounts::Signup::Open)]
    signup: crate::app::accounts::Signup,
    /// A reverse proxy (an address or a CIDR, repeatable, or comma-separated) whose X-Forwarded-For
    /// names the client for the rate limits, the sign-in throttle and the logs.
    #[arg(long, env = "MAPBENCH_TRUSTED_PROXY", value_delimiter = ',')]
    trusted_proxy: Vec<String>,
    /// Seconds a client has to send a request's headers (and to start the next request on a kept-alive
    /// connection).
    #[arg(long, env = "MAPBENCH_HEADER_TIMEOUT", default_value_t = crate::http::connections::Timeouts::default().headers.as_secs())]
    header_timeout: u64,
    /// The least average rate of a request body, in KiB/s, after its first 20 s.
    #[arg(long, env = "MAPBENCH_BODY_MIN_RATE_KB", default_value_t = crate::http::connections::Timeouts::default().body_min_rate >> 10)]
    body_min_rate_kb: u64,
    #[command(flatten)]
    worker: WorkerArgs,
}

#[derive(Debug, clap::Subcommand)]
pub enum DatasetCommand {
    /// Add a dataset (problem and hidden ground truth) to a suite, and compute its optimum and baselines.
    Import {
        /// The suite (created if it does not exist).
        #[arg(long)]
        suite: String,
        /// The suite's display name, when the import creates it.
        #[arg(long)]
        suite_name: Option<String>,
        /// The dataset's slug: its name in URLs and archives (<slug>.g2o).
        #[arg(long)]
        slug: String,
        /// The problem file (g2o, TORO or iSAM); it is served as canonical g2o.
        #[arg(long)]
        problem: PathBuf,
        /// The ground truth (vertex lines with the problem's ids): kept under the truth dir.
        #[arg(long)]
        truth: Option<PathBuf>,
        /// An outlier dataset's inlier set (inliers.txt of `mapbench generate outliers`: one line per
        /// edge, 1 true, 0 false): kept under the truth dir, never served; preparing the dataset also
        /// solves its true edges alone (the clean optimum).
        #[arg(long)]
        inliers: Option<PathBuf>,
        /// The false closures' ratio (false over true loop closures, as `generate outliers
        /// --ratio`), shown with the dataset; with --outlier-kind and --inliers.
        #[arg(long, requires_all = ["outlier_kind", "inliers"])]
        outlier_ratio: Option<f64>,
        /// How they were placed: random, local or group (as `generate outliers --kind`).
        #[arg(long, requires_all = ["outlier_ratio", "inliers"], value_parser = parse_kind)]
        outlier_kind: Option<mapbench_evaluator::generate::outliers::Kind>,
        /// The problem's format, when its tags do not tell.
        #[arg(long)]
        format: Option<Format>,
        /// A training dataset: its ground truth is published too.
        #[arg(long)]
        training: bool,
        /// One line about the dataset, shown on its page.
        #[arg(long, default_value = "")]
        description: String,
        #[command(flatten)]
        dirs: Dirs,
    },
}

#[derive(Debug, clap::Subcommand)]
pub enum TokenCommand {
    /// Print a new API token (stored hashed: this is the only time it is shown).
    Create {
        /// The account the token is for (created when it does not exist).
        #[arg(long)]
        name: String,
        #[command(flatten)]
        dirs: Dirs,
    },
}

#[derive(Debug, clap::Subcommand)]
pub enum SuiteCommand {
    /// Create the default suites (generated from a secret random seed) when the
    /// database has none, as `serve` does on its first start: for a server that
    /// runs with --no-default-suites beside separate workers. The workers then
    /// compute their optima and baselines.
    Defaults {
        #[command(flatten)]
        dirs: Dirs,
        /// Problems per noise level (of 10) of the robustness suite, generated
        /// by the workers in the background.
        #[arg(long, env = "MAPBENCH_ROBUSTNESS_PER_LEVEL", default_value_t = 100, value_parser = clap::value_parser!(u32).range(1..=1000))]
        robustness_per_level: u32,
        /// Poses of the largest problem of the online suite (five, from a fifth of this up).
        #[arg(long, env = "MAPBENCH_ONLINE_LARGEST_POSES", default_value_t = 5000, value_parser = clap::value_parser!(u32).range(10..=100_000))]
        online_largest_poses: u32,
    },
    /// Set how many submissions an account may make to a suite with hidden
    /// truth per window (the default is 3 per 72 hours; 0 lifts the limit).
    Quota {
        /// The suite's slug.
        suite: String,
        /// Submissions per account per window (0: unlimited).
        #[arg(long)]
        count: i64,
        /// The window, in hours.
        #[arg(long, default_value_t = 72.0)]
        hours: f64,
        #[command(flatten)]
        dirs: Dirs,
    },
    /// Set what a suite takes: posteriors ("files", the default), WASI
    /// modules that the server runs and times on its own hardware ("code"),
    /// or either ("both"). A suite that takes code gets the reference
    /// solver's WASI row, computed now (again) for each of its datasets.
    Accept {
        /// The suite's slug.
        suite: String,
        #[arg(value_enum)]
        accepts: Accepts,
        /// Serve its problems to nobody (with "code" only): modules read them
        /// inside the sandbox, and no map drawn over one is shown.
        #[arg(long)]
        hide_problems: bool,
        /// Make it online (with "code" only; ONLINE.md): its datasets are fed
        /// to modules a step at a time and every step is timed in the
        /// sandbox, beside the online reference solvers run on each dataset.
        #[arg(long)]
        online: bool,
        #[command(flatten)]
        dirs: Dirs,
    },
    /// Create a challenge suite: each participant who asks for it (GET
    /// /api/v1/suites/SLUG/instances) gets problems of their own, generated
    /// then from a seed nobody keeps, and has until the deadline to upload
    /// once. Its leaderboard ranks the mean over each row's own instances.
    Challenge {
        /// The suite's slug.
        suite: String,
        /// The suite's display name.
        #[arg(long)]
        name: String,
        #[arg(long, default_value = "")]
        description: String,
        /// Problems per participant.
        #[arg(long, default_value_t = 3)]
        instances: i64,
        /// Poses of each problem (2D Manhattan worlds).
        #[arg(long, default_value_t = 500)]
        poses: usize,
        /// Average node degree of each problem (loop closures on top of odometry).
        #[arg(long, default_value_t = 3.0)]
        avg_degree: f64,
        /// Hours from the drawing of a participant's set (soon after they ask) to their deadline.
        #[arg(long, default_value_t = 72.0)]
        deadline_hours: f64,
        #[command(flatten)]
        dirs: Dirs,
    },
}

/// What a suite takes (`mapbench suite accept`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Accepts {
    /// Posteriors computed by the submitter (the default).
    Files,
    /// WASI modules that the server runs on each problem and times.
    Code,
    /// Either.
    Both,
}

#[derive(Debug, clap::Subcommand)]
pub enum AdminCommand {
    /// Make an existing account an admin.
    Grant {
        /// The account's name.
        name: String,
        #[command(flatten)]
        dirs: Dirs,
    },
    /// Take the admin role away from an account.
    Revoke {
        /// The account's name.
        name: String,
        #[command(flatten)]
        dirs: Dirs,
    },
    /// Approve an account (serve --signup approve): it may then submit to suites with hidden data.
    Approve {
        /// The account's name.
        name: String,
        #[command(flatten)]
        dirs: Dirs,
    },
}

fn approve(name: &str, dirs: &Dirs) -> Result<(), Failure> {
    let paths = dirs.paths()?;
    runtime()?.block_on(async {
        let pool = open_database(&paths).await?;
        if !crate::db::approve_account(&pool, name).await.map_err(|e| Failure::Internal(format!("database: {e}")))? {
            return Err(Failure::Input(format!("there is no account '{name}'")));
        }
        crate::cli::print(&format!("{name} is approved: it may submit to suites with hidden data\n"))
    })
}

fn runtime() -> Result<tokio::runtime::Runtime, Failure> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| Failure::Internal(format!("starting the async runtime: {e}")))
}

fn internal(e: anyhow::Error) -> Failure {
    Failure::Internal(format!("{e:#}"))
}

/// The static folder: the one given, or the repository's `static/`.
fn static_dir(given: Option<PathBuf>) -> PathBuf {
    given.unwrap_or_else(|| {
        let here = PathBuf::from("static");
        if here.is_dir() { here } else { PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../static")) }
    })
}

pub fn serve(a: ServeArgs) -> Result<(), Failure> {
    crate::serve::init_logging();
    let settings = a.worker.settings(true)?;
    let web = ServeSettings {
        addr: a.addr,
        static_dir: static_dir(a.static_dir),
        default_suites: (!a.no_default_suites).then_some(crate::app::suites::Defaults {
            robustness_per_level: a.robustness_per_level as usize,
            online_largest_poses: a.online_largest_poses as usize,
        }),
        max_body: a.max_upload_mb.saturating_mul(1 << 20),
        limits: Limits {
            max_entries: a.max_archive_entries,
            max_total_bytes: a.max_unpacked_mb.saturating_mul(1 << 20),
            max_file_bytes: a.max_file_mb.saturating_mul(1 << 20),
            ..Limits::default()
        },
        secure_cookies: a.secure_cookies,
        rate_limit: a.rate_limit,
        signup: a.signup,
        trusted_proxies: crate::http::client::TrustedProxies::parse(&a.trusted_proxy).map_err(Failure::Input)?,
        timeouts: crate::http::connections::Timeouts {
            headers: Duration::from_secs(a.header_timeout.max(1)),
            body_min_rate: a.body_min_rate_kb.max(1) << 10,
            ..Default::default()
        },
    };
    run_to_end(crate::serve::serve(settings, web))
}

/// Runs a long-running process's future, then stops the runtime without
/// waiting for a solver still running on the blocking pool (its job was given
/// back to the queue).
fn run_to_end(f: impl Future<Output = anyhow::Result<()>>) -> Result<(), Failure> {
    let rt = runtime()?;
    let result = rt.block_on(f);
    rt.shutdown_timeout(Duration::from_secs(1));
    result.map_err(internal)
}

pub fn worker(a: WorkerArgs) -> Result<(), Failure> {
    crate::serve::init_logging();
    let settings = a.settings(false)?;
    run_to_end(crate::serve::worker(settings))
}

pub fn dataset(cmd: DatasetCommand) -> Result<(), Failure> {
    crate::serve::init_logging();
    let DatasetCommand::Import {
        suite,
        suite_name,
        slug,
        problem,
        truth,
        inliers,
        outlier_ratio,
        outlier_kind,
        format,
        training,
        description,
        dirs,
    } = cmd;
    if let Some(r) = outlier_ratio.filter(|r| !(r.is_finite() && *r >= 0.0)) {
        return Err(Failure::Input(format!("--outlier-ratio must be a number of at least 0, not {r}")));
    }
    let paths = dirs.paths()?;
    runtime()?.block_on(async {
        paths.create().map_err(|e| Failure::Internal(format!("creating the data and truth dirs: {e}")))?;
        let pool = open_database(&paths).await?;
        let req = crate::app::import::ImportRequest {
            suite: &suite,
            suite_name: suite_name.as_deref(),
            slug: &slug,
            problem: &problem,
            truth: truth.as_deref(),
            inliers: inliers.as_deref(),
            outliers: outlier_ratio.zip(outlier_kind),
            format,
            training,
            description: &description,
        };
        let id = crate::app::import::import(&pool, &paths, &req).await.map_err(|e| Failure::Input(format!("{e:#}")))?;
        crate::jobs::prepare_here(&pool, &paths, id).await.map_err(internal)?;
        let mut conn = pool.acquire().await.map_err(|e| Failure::Internal(e.to_string()))?;
        let d = crate::db::dataset_by_id(&mut conn, id).await.map_err(|e| Failure::Internal(e.to_string()))?;
        crate::cli::print(&format!(
            "imported {} into suite {}: {} poses, {} landmarks, {} edges; chi2 initial {:.6e}, truth {}, optimum {}\n",
            d.slug,
            suite,
            d.poses,
            d.landmarks,
            d.edges,
            d.chi2_initial,
            d.chi2_truth.map_or("-".into(), |c| format!("{c:.6e}")),
            d.chi2_optimum.map_or("-".into(), |c| format!("{c:.6e}")),
        ))
    })
}

pub fn token(cmd: TokenCommand) -> Result<(), Failure> {
    let TokenCommand::Create { name, dirs } = cmd;
    let name = name.trim();
    crate::app::accounts::check_name(name).map_err(|e| Failure::Input(format!("--name '{name}': {e}")))?;
    let paths = dirs.paths()?;
    runtime()?.block_on(async {
        std::fs::create_dir_all(&paths.data_dir)
            .map_err(|e| Failure::Internal(format!("creating the data dir: {e}")))?;
        let pool = open_database(&paths).await?;
        let token = crate::app::tokens::create(&pool, name).await.map_err(internal)?;
        crate::cli::print(&format!("{token}\n"))
    })
}

pub fn suite(cmd: SuiteCommand) -> Result<(), Failure> {
    let (suite, count, hours, dirs) = match cmd {
        SuiteCommand::Defaults { dirs, robustness_per_level, online_largest_poses } => {
            return default_suites(
                &dirs,
                crate::app::suites::Defaults {
                    robustness_per_level: robustness_per_level as usize,
                    online_largest_poses: online_largest_poses as usize,
                },
            );
        }
        SuiteCommand::Quota { suite, count, hours, dirs } => (suite, count, hours, dirs),
        SuiteCommand::Accept { suite, accepts, hide_problems, online, dirs } => {
            let accepts = match accepts {
                Accepts::Files => model::Accepts::Files,
                Accepts::Code => model::Accepts::Code,
                Accepts::Both => model::Accepts::Both,
            };
            if hide_problems && accepts != model::Accepts::Code {
                return Err(Failure::Input(format!(
                    "--hide-problems: a suite with hidden problems takes code only (got '{}')",
                    accepts.as_str()
                )));
            }
            let paths = dirs.paths()?;
            return runtime()?.block_on(async {
                let pool = open_database(&paths).await?;
                let queued = crate::app::suites::set_accepts_online(&pool, &suite, accepts, hide_problems, online)
                    .await
                    .map_err(|e| Failure::Input(format!("{e:#}")))?;
                let problems = if hide_problems { "; its problems are hidden" } else { "" };
                let online = if online { ", online (a step at a time)" } else { "" };
                crate::cli::print(&format!(
                    "{suite}: takes {}{online}{problems}{}\n",
                    accepts.as_str(),
                    match queued {
                        0 => String::new(),
                        n => format!("; the WASI reference row is queued for {n} datasets"),
                    }
                ))
            });
        }
        SuiteCommand::Challenge { suite, name, description, instances, poses, avg_degree, deadline_hours, dirs } => {
            let generator = crate::app::challenges::Generator { poses, avg_degree };
            let rules = crate::app::challenges::Challenge { generator, instances, deadline_hours };
            rules.check().map_err(|e| Failure::Input(format!("--{}", e.replace('_', "-"))))?;
            let paths = dirs.paths()?;
            return runtime()?.block_on(async {
                paths.create().map_err(|e| Failure::Internal(format!("creating the data and truth dirs: {e}")))?;
                let pool = open_database(&paths).await?;
                crate::app::challenges::create(&pool, &suite, &name, &description, &rules)
                    .await
                    .map_err(|e| Failure::Input(format!("{e:#}")))?;
                crate::cli::print(&format!(
                    "created challenge {suite}: {instances} problems of {poses} poses per participant, \
                     {deadline_hours} hours from the drawing of their set (GET /api/v1/suites/{suite}/instances)\n"
                ))
            });
        }
    };
    if count < 0 {
        return Err(Failure::Input(format!("--count: expected 0 (unlimited) or more, got {count}")));
    }
    if !(hours.is_finite() && hours > 0.0) {
        return Err(Failure::Input(format!("--hours: expected a positive number of hours, got {hours}")));
    }
    let paths = dirs.paths()?;
    runtime()?.block_on(async {
        let pool = open_database(&paths).await?;
        if !crate::app::suites::set_quota(&pool, &suite, count, hours)
            .await
            .map_err(|e| Failure::Internal(format!("database: {e}")))?
        {
            return Err(Failure::Input(format!("there is no suite '{suite}'")));
        }
        let what =
            if count == 0 { "no limit".to_owned() } else { format!("at most {count} per account in {hours} hours") };
        crate::cli::print(&format!("{suite}: {what} (applies while the suite has hidden truth)\n"))
    })
}

fn default_suites(dirs: &Dirs, defaults: crate::app::suites::Defaults) -> Result<(), Failure> {
    let paths = dirs.paths()?;
    paths.create().map_err(|e| Failure::Internal(format!("creating the data and truth dirs: {e}")))?;
    runtime()?.block_on(async {
        let pool = open_database(&paths).await?;
        let created = crate::app::suites::create_defaults_if_empty(&pool, &paths, defaults).await.map_err(internal)?;
        pool.close().await;
        crate::cli::print(if created {
            "created the default suites; a worker now computes their optima and baselines\n"
        } else {
            "the database has suites already: nothing to do\n"
        })
    })
}

pub fn admin(cmd: AdminCommand) -> Result<(), Failure> {
    let (name, dirs, grant) = match cmd {
        AdminCommand::Grant { name, dirs } => (name, dirs, true),
        AdminCommand::Revoke { name, dirs } => (name, dirs, false),
        AdminCommand::Approve { name, dirs } => return approve(&name, &dirs),
    };
    let paths = dirs.paths()?;
    runtime()?.block_on(async {
        let pool = open_database(&paths).await?;
        if !crate::db::set_admin(&pool, &name, grant).await.map_err(|e| Failure::Internal(format!("database: {e}")))? {
            return Err(Failure::Input(format!(
                "there is no account '{name}' (sign up on the web, or: mapbench token create --name {name})"
            )));
        }
        let what = if grant { "is now an admin" } else { "is no longer an admin" };
        crate::cli::print(&format!("{name} {what}\n"))
    })
}

#[derive(Debug, clap::Args)]
pub struct BackupArgs {
    /// The archive to write (a tar.gz; written beside it first, then moved into place).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    dirs: Dirs,
}

pub fn backup(a: BackupArgs) -> Result<(), Failure> {
    let paths = a.dirs.paths()?;
    let manifest = runtime()?.block_on(crate::app::backup::backup(&paths, &a.out)).map_err(internal)?;
    let bytes: u64 = manifest.files.iter().map(|f| f.bytes).sum();
    let note =
        if manifest.database == "postgres" { " (the database is PostgreSQL's: back it up with pg_dump)" } else { "" };
    crate::cli::print(&format!("{}: {} files, {} bytes{note}\n", a.out.display(), manifest.files.len(), bytes))
}

#[derive(Debug, clap::Args)]
pub struct RestoreArgs {
    /// The archive `mapbench backup` wrote.
    file: PathBuf,
    /// Replace what the data and truth dirs hold.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    dirs: Dirs,
}

pub fn restore(a: RestoreArgs) -> Result<(), Failure> {
    let paths = a.dirs.paths()?;
    let manifest =
        crate::app::backup::restore(&a.file, &paths, a.force).map_err(|e| Failure::Input(format!("{e:#}")))?;
    crate::cli::print(&format!(
        "restored {} files (backup of {}) into {} and {}\n{}",
        manifest.files.len(),
        crate::http::web::fmt_time(manifest.created_at),
        paths.data_dir.display(),
        paths.truth_dir.display(),
        another_evaluator(&manifest.evaluator_version, mapbench_evaluator::VERSION).unwrap_or_default()
    ))
}

/// What a restore says when the backup was taken by a binary of another
/// evaluator version than this one. The scores in it carry their own
/// versions (a backup may hold older ones still), which /admin lists per suite.
fn another_evaluator(archive: &str, this: &str) -> Option<String> {
    (archive != this).then(|| {
        format!(
            "the backup was taken by evaluator {archive}, and this binary's is {this}: /admin flags each suite \
             that holds scores of another version than the server's\n"
        )
    })
}

#[derive(Debug, clap::Args)]
pub struct HealthcheckArgs {
    /// The readiness URL [default: /readyz on MAPBENCH_ADDR's port at 127.0.0.1, or 127.0.0.1:8080]
    #[arg(long)]
    url: Option<String>,
    /// Seconds to wait for the answer.
    #[arg(long, default_value_t = 3.0)]
    timeout: f64,
}

/// The readiness URL of the server this machine (or container) runs.
fn local_readyz() -> String {
    let port =
        std::env::var("MAPBENCH_ADDR").ok().and_then(|a| a.parse::<SocketAddr>().ok()).map_or(8080, |a| a.port());
    format!("http://127.0.0.1:{port}/readyz")
}

pub fn healthcheck(a: HealthcheckArgs) -> Result<(), Failure> {
    let url = a.url.unwrap_or_else(local_readyz);
    let timeout = Duration::from_secs_f64(a.timeout.clamp(0.1, 600.0));
    runtime()?.block_on(async {
        let client =
            reqwest::Client::builder().timeout(timeout).build().map_err(|e| Failure::Internal(e.to_string()))?;
        let r = client.get(&url).send().await.map_err(|e| Failure::Internal(format!("{url}: {e}")))?;
        let status = r.status();
        let body = r.text().await.unwrap_or_default();
        if status.is_success() {
            crate::cli::print(&format!("{url}: {status} {}\n", body.trim()))
        } else {
            Err(Failure::Internal(format!("{url}: {status} {}", body.trim())))
        }
    })
}

/// `--outlier-kind`: one of `generate outliers --kind`'s.
fn parse_kind(s: &str) -> Result<mapbench_evaluator::generate::outliers::Kind, String> {
    mapbench_evaluator::generate::outliers::Kind::parse(s)
        .ok_or_else(|| format!("'{s}' is not a kind of false closure (random, local or group)"))
}

#[cfg(test)]
mod tests {
    use super::another_evaluator;

    #[test]
    fn a_restore_says_when_the_backup_is_of_another_evaluator() {
        assert_eq!(another_evaluator("0.2.0", "0.2.0"), None);
        let note = another_evaluator("0.1.0", "0.2.0").unwrap_or_default();
        assert!(note.contains("evaluator 0.1.0, and this binary's is 0.2.0"), "{note}");
        assert!(note.contains("/admin flags each suite") && note.ends_with('\n'), "{note}");
    }
}
