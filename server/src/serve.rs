//! `mapbench serve` and `mapbench worker`: the long-running processes.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use tokio::sync::{Notify, watch};
use tracing::{info, warn};

use crate::app::intake::Intake;
use crate::archive::Limits;
use crate::config::Paths;
use crate::http::{AppState, router};
use crate::jobs::Worker;

/// The settings of both processes.
#[derive(Debug, Clone)]
pub struct Settings {
    pub paths: Paths,
    /// In-process workers (serve) or workers of this process (worker).
    pub workers: usize,
    pub lease: Duration,
    pub poll: Duration,
    pub solver_time_limit: Option<Duration>,
    /// The bounds of each run of a module (code submissions, the WASI baseline).
    pub code_limits: crate::sandbox::Limits,
    pub online: crate::code::OnlineSettings,
}

/// `serve`'s own settings.
#[derive(Debug, Clone)]
pub struct ServeSettings {
    pub addr: SocketAddr,
    pub static_dir: PathBuf,
    /// Create the default suites on the first start, with these knobs.
    pub default_suites: Option<crate::app::suites::Defaults>,
    pub max_body: usize,
    pub limits: Limits,
    pub secure_cookies: bool,
    /// Requests per second per client (0: no limit).
    pub rate_limit: u32,
    pub signup: crate::app::accounts::Signup,
    pub trusted_proxies: crate::http::client::TrustedProxies,
    /// How long a client may take to send a request.
    pub timeouts: crate::http::connections::Timeouts,
}

/// Logs to stderr; RUST_LOG overrides the default level (info). Colours only
/// on a terminal: a log file or a container's log stays plain text.
pub fn init_logging() {
    use std::io::IsTerminal as _;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,sqlx=warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
    info!("shutting down");
}

fn spawn_workers(
    s: &Settings,
    pool: &crate::db::Pool,
    wake: &Arc<Notify>,
    stop: &watch::Receiver<bool>,
) -> Vec<tokio::task::JoinHandle<()>> {
    // One sandbox (an engine, its ticker, the reference modules) for the process's workers;
    // its runs in child processes of this binary (`mapbench sandbox-process`).
    let code = crate::code::CodeRunner::new(s.code_limits, s.online);
    let code = Arc::new(match std::env::current_exe() {
        Ok(exe) => code.with_children(exe),
        Err(e) => {
            warn!("modules run in the worker's threads, with epoch checks: this binary's path: {e}");
            code
        }
    });
    (0..s.workers)
        .map(|_| {
            let w = Worker {
                pool: pool.clone(),
                paths: s.paths.clone(),
                name: Worker::default_name(),
                lease: s.lease,
                poll: s.poll,
                wake: wake.clone(),
                solver_time_limit: s.solver_time_limit,
                code: code.clone(),
                lanes: Default::default(),
            };
            let stop = stop.clone();
            tokio::spawn(async move { w.run(stop).await })
        })
        .collect()
}

/// Stops the workers between jobs; a job still running after a grace period
/// is abandoned (its lease expires and it is claimed again).
async fn stop_workers(tx: watch::Sender<bool>, handles: Vec<tokio::task::JoinHandle<()>>) {
    let _ = tx.send(true);
    for h in handles {
        if tokio::time::timeout(Duration::from_secs(5), h).await.is_err() {
            info!("a job is still running: leaving it to its lease");
        }
    }
}

/// Refuses a truth dir inside the served static dir (it would serve the hidden files).
fn check_truth_not_served(paths: &Paths, static_dir: &std::path::Path) -> anyhow::Result<()> {
    let truth = std::fs::canonicalize(&paths.truth_dir)?;
    if let Ok(served) = std::fs::canonicalize(static_dir)
        && (truth.starts_with(&served) || served.starts_with(&truth))
    {
        anyhow::bail!(
            "the truth dir {} and the static dir {} overlap: the hidden files would be served",
            truth.display(),
            served.display()
        );
    }
    Ok(())
}

/// Runs the HTTP server and its in-process workers until a shutdown signal.
pub async fn serve(s: Settings, web: ServeSettings) -> anyhow::Result<()> {
    s.paths
        .create()
        .with_context(|| format!("creating {} and {}", s.paths.data_dir.display(), s.paths.truth_dir.display()))?;
    check_truth_not_served(&s.paths, &web.static_dir)?;
    let location = s.paths.database();
    let pool =
        crate::db::open(&location).await.with_context(|| format!("opening the database {}", location.redacted()))?;
    if let Some(defaults) = web.default_suites
        && crate::app::suites::create_defaults_if_empty(&pool, &s.paths, defaults).await?
    {
        info!("default suites created; the worker now computes their optima and baselines");
    }
    // A planned suite whose chain of fills ended short (a job failed for good) goes on.
    let resumed = crate::app::planned::resume(&pool).await?;
    if resumed > 0 {
        info!(suites = resumed, "planned suites missing datasets: their generation is queued again");
    }
    let wake = Arc::new(Notify::new());
    let state = Arc::new(AppState {
        pool: pool.clone(),
        paths: s.paths.clone(),
        intake: Arc::new(Intake { pool: pool.clone(), paths: s.paths.clone(), limits: web.limits }),
        wake: wake.clone(),
        upload_slots: Arc::new(tokio::sync::Semaphore::new(crate::http::DEFAULT_UPLOAD_SLOTS)),
        secure_cookies: web.secure_cookies,
        rate_limiter: crate::http::ratelimit::RateLimiter::new(web.rate_limit),
        pages: Default::default(),
        http_metrics: Default::default(),
        passwords: crate::app::accounts::PasswordGuard::sized_from_memory(),
        signup: web.signup,
        trusted_proxies: web.trusted_proxies.clone(),
    });
    info!(
        password_hashes = state.passwords.size(),
        signup = ?web.signup,
        "at most {} password hashes at once",
        state.passwords.size()
    );
    let app = router(state, &web.static_dir, web.max_body);
    let listener = tokio::net::TcpListener::bind(web.addr).await.with_context(|| format!("binding {}", web.addr))?;
    let addr = listener.local_addr()?;
    info!("listening on http://{addr}");
    // Scripts (and the tests) read the address from the first line of stdout.
    println!("listening on http://{addr}");
    let (stop_tx, stop_rx) = watch::channel(false);
    let workers = spawn_workers(&s, &pool, &wake, &stop_rx);
    crate::http::connections::serve(listener, app, web.timeouts, shutdown_signal()).await?;
    stop_workers(stop_tx, workers).await;
    pool.close().await;
    Ok(())
}

/// Runs workers only, on the same database as a server.
pub async fn worker(s: Settings) -> anyhow::Result<()> {
    s.paths.create()?;
    let location = s.paths.database();
    let pool =
        crate::db::open(&location).await.with_context(|| format!("opening the database {}", location.redacted()))?;
    let wake = Arc::new(Notify::new());
    let (stop_tx, stop_rx) = watch::channel(false);
    let workers = spawn_workers(&s, &pool, &wake, &stop_rx);
    shutdown_signal().await;
    stop_workers(stop_tx, workers).await;
    pool.close().await;
    Ok(())
}
