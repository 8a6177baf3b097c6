//! A real mapbench server for the tests: a SQLite file in a temporary folder,
//! the real router on 127.0.0.1 port 0, a real worker, and small generated
//! datasets imported the way `mapbench dataset import` does.

#![allow(dead_code, clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use mapbench::app::import::{ImportRequest, import};
use mapbench::app::intake::Intake;
use mapbench::archive::Limits;
use mapbench::config::Paths;
use mapbench::db::Pool;
use mapbench::http::{AppState, DEFAULT_MAX_BODY, router};
use mapbench::jobs::Worker;
use mapbench::jobs::prepare_here;
use mapbench_evaluator::formats::{write_estimate, write_problem};
use mapbench_evaluator::generate::{ManhattanConfig, manhattan};
use mapbench_evaluator::solve::{Method, Options, solve};
use mapbench_evaluator::{Estimate, PoseGraph};
use sqlx::SqlitePool;
use tokio::sync::{Notify, watch};

pub mod process;

/// A generated dataset: problem and truth files, and a good posterior.
pub struct Files {
    pub slug: String,
    pub problem_path: PathBuf,
    pub truth_path: PathBuf,
    pub problem: PoseGraph,
    pub truth: Estimate,
}

impl Files {
    /// The Gauss-Newton posterior, as g2o text.
    pub fn solved(&self) -> String {
        write_estimate(&solve(&self.problem, &Options::new(Method::GaussNewton)).estimate)
    }

    /// The ground truth as a posterior (chi2 above the optimum's).
    pub fn truth_text(&self) -> String {
        write_estimate(&self.truth)
    }

    /// The problem's own initial estimate.
    pub fn initial(&self) -> String {
        write_estimate(&mapbench_evaluator::baselines::initial_estimate(&self.problem))
    }
}

/// Writes a small Manhattan problem and its truth into `dir`.
pub fn generate(dir: &Path, slug: &str, poses: usize, seed: u64) -> Files {
    let g = manhattan(&ManhattanConfig { poses, seed, ..ManhattanConfig::default() }).unwrap();
    let problem_path = dir.join(format!("{slug}.problem.g2o"));
    let truth_path = dir.join(format!("{slug}.truth-source.g2o"));
    std::fs::write(&problem_path, write_problem(&g.problem)).unwrap();
    std::fs::write(&truth_path, write_estimate(&g.truth)).unwrap();
    Files { slug: slug.into(), problem_path, truth_path, problem: g.problem, truth: g.truth }
}

pub struct TestServer {
    pub base: String,
    pub dir: tempfile::TempDir,
    pub paths: Paths,
    /// The server's database, for the library's functions.
    pub db: Pool,
    /// The same SQLite file, for tests' own SQL.
    pub pool: SqlitePool,
    pub token: String,
    /// Suite "tiny-2d": tiny-a (training) and tiny-b. Suite "solo": solo-a.
    pub files: Vec<Files>,
    stop: watch::Sender<bool>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl TestServer {
    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// The server's address, for raw TCP.
    pub fn addr(&self) -> std::net::SocketAddr {
        self.base.trim_start_matches("http://").parse().unwrap()
    }

    pub fn file(&self, slug: &str) -> &Files {
        self.files.iter().find(|f| f.slug == slug).unwrap()
    }

    pub async fn stop(self) {
        let _ = self.stop.send(true);
        for t in self.tasks {
            t.abort();
        }
    }
}

pub fn static_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../static"))
}

/// The suites every test server has.
pub async fn import_test_suites(pool: &Pool, paths: &Paths, dir: &Path) -> Vec<Files> {
    let specs =
        [("tiny-2d", "tiny-a", 60, 1, true), ("tiny-2d", "tiny-b", 80, 2, false), ("solo", "solo-a", 50, 3, false)];
    let mut files = Vec::new();
    for (suite, slug, poses, seed, training) in specs {
        let f = generate(dir, slug, poses, seed);
        let req = ImportRequest {
            suite,
            suite_name: None,
            slug,
            problem: &f.problem_path,
            truth: Some(&f.truth_path),
            inliers: None,
            outliers: None,
            format: None,
            training,
            description: "test dataset",
        };
        let id = import(pool, paths, &req).await.unwrap();
        prepare_here(pool, paths, id).await.unwrap();
        files.push(f);
    }
    files
}

/// Starts a server with the test suites (prepared) and one token.
pub async fn start() -> TestServer {
    start_with(DEFAULT_MAX_BODY).await
}

/// The same, accepting request bodies of at most `max_body` bytes.
pub async fn start_with(max_body: usize) -> TestServer {
    start_opts(ServerOptions { max_body, ..ServerOptions::default() }).await
}

/// A test server's settings.
#[derive(Debug, Clone)]
pub struct ServerOptions {
    pub max_body: usize,
    /// Requests per second per client (0: no limit).
    pub rate_limit: u32,
    pub limits: Limits,
    pub timeouts: mapbench::http::connections::Timeouts,
    pub signup: mapbench::app::accounts::Signup,
    pub trusted_proxies: mapbench::http::client::TrustedProxies,
    /// Password hashes at once (`None`: sized from the memory, as `serve` does).
    pub password_slots: Option<usize>,
    pub upload_slots: usize,
    pub secure_cookies: bool,
    /// The program the worker's sandbox starts for its child processes
    /// (`None`: this package's binary, as `serve` starts itself).
    pub sandbox_exe: Option<PathBuf>,
}

impl Default for ServerOptions {
    fn default() -> Self {
        ServerOptions {
            max_body: DEFAULT_MAX_BODY,
            rate_limit: 0,
            limits: Limits::default(),
            timeouts: Default::default(),
            signup: Default::default(),
            trusted_proxies: Default::default(),
            password_slots: None,
            upload_slots: mapbench::http::DEFAULT_UPLOAD_SLOTS,
            secure_cookies: false,
            sandbox_exe: None,
        }
    }
}

pub async fn start_opts(o: ServerOptions) -> TestServer {
    let ServerOptions {
        max_body,
        rate_limit,
        limits,
        timeouts,
        signup,
        trusted_proxies,
        password_slots,
        upload_slots,
        secure_cookies,
        sandbox_exe,
    } = o;
    let dir = tempfile::tempdir().unwrap();
    let paths = Paths::new(dir.path().join("data"), dir.path().join("truth"));
    paths.create().unwrap();
    let db = mapbench::db::open(&paths.database()).await.unwrap();
    let pool = db.as_sqlite().unwrap().clone();
    let sources = dir.path().join("sources");
    std::fs::create_dir_all(&sources).unwrap();
    let files = import_test_suites(&db, &paths, &sources).await;
    // The test suites take any number of submissions (the quota tests set their own).
    sqlx::query("UPDATE suites SET quota_count = 0").execute(&pool).await.unwrap();
    let token = mapbench::app::tokens::create(&db, "tests").await.unwrap();
    let wake = Arc::new(Notify::new());
    let state = Arc::new(AppState {
        pool: db.clone(),
        paths: paths.clone(),
        intake: Arc::new(Intake { pool: db.clone(), paths: paths.clone(), limits }),
        wake: wake.clone(),
        upload_slots: Arc::new(tokio::sync::Semaphore::new(upload_slots)),
        secure_cookies,
        rate_limiter: mapbench::http::ratelimit::RateLimiter::new(rate_limit),
        pages: Default::default(),
        http_metrics: Default::default(),
        passwords: match password_slots {
            Some(n) => mapbench::app::accounts::PasswordGuard::new(n),
            None => mapbench::app::accounts::PasswordGuard::sized_from_memory(),
        },
        signup,
        trusted_proxies,
    });
    let app = router(state, &static_dir(), max_body);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let (stop, stop_rx) = watch::channel(false);
    let mut rx = stop_rx.clone();
    let server = tokio::spawn(async move {
        let shutdown = async move {
            let _ = rx.changed().await;
        };
        let _ = mapbench::http::connections::serve(listener, app, timeouts, shutdown).await;
    });
    let worker = Worker {
        pool: db.clone(),
        paths: paths.clone(),
        name: Worker::default_name(),
        lease: Duration::from_secs(30),
        poll: Duration::from_millis(100),
        wake,
        solver_time_limit: Some(Duration::from_secs(60)),
        // Batch runs in child processes of the binary, as `serve` runs them.
        code: Arc::new(
            mapbench::code::CodeRunner::new(code_limits(), online_settings())
                .with_children(sandbox_exe.unwrap_or_else(|| env!("CARGO_BIN_EXE_mapbench").into())),
        ),
        lanes: Default::default(),
    };
    let worker = tokio::spawn(async move { worker.run(stop_rx).await });
    TestServer { base, dir, paths, db, pool, token, files, stop, tasks: vec![server, worker] }
}

/// `$MAPBENCH_DATASETS`, or `../shared/datasets` beside the checkout; `None`
/// (with a message) when neither has them.
pub fn datasets_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("MAPBENCH_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/datasets"));
    if dir.join("SOURCES.md").is_file() {
        Some(dir)
    } else {
        eprintln!("skipping: no datasets (set MAPBENCH_DATASETS or put them at ../shared/datasets)");
        None
    }
}

/// Both ways the sandbox runs a module: in child processes of the binary
/// without epoch checks (as the worker runs every run), and in this process
/// with them (a host whose binary cannot find its own path). The sandbox
/// tests run on both.
pub fn sandboxes() -> [(&'static str, mapbench::sandbox::Sandbox); 2] {
    use mapbench::sandbox::Sandbox;
    [
        ("in a child process", Sandbox::with_children(env!("CARGO_BIN_EXE_mapbench").into()).unwrap()),
        ("in this process", Sandbox::new().unwrap()),
    ]
}

/// The sandbox's limits in tests: small, so the misbehaving modules stop soon.
pub fn code_limits() -> mapbench::sandbox::Limits {
    mapbench::sandbox::Limits { memory_bytes: 256 << 20, time: Duration::from_secs(5), ..Default::default() }
}

/// Online runs in tests: a step that takes more than 2 s fails (ONLINE.md).
pub fn online_settings() -> mapbench::code::OnlineSettings {
    mapbench::code::OnlineSettings { step_limit: Duration::from_secs(2), naive_max_vertices: 150 }
}

/// A WASI module of ../wasi, as build.rs built it (`gauss-newton`, `identity`, `spin`, `hog`, `peek`).
pub fn wasi_module(name: &str) -> Vec<u8> {
    let path = Path::new(env!("MAPBENCH_WASI_MODULES")).join(format!("{name}.wasm"));
    std::fs::read(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e}: the WASI modules are built with the wasm32-wasip1 target (rustup target add wasm32-wasip1)",
            path.display()
        )
    })
}

/// A zip archive of (name, content) pairs.
pub fn zip_of(files: &[(String, Vec<u8>)]) -> Vec<u8> {
    use std::io::Write;
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    for (name, content) in files {
        w.start_file(name.as_str(), zip::write::SimpleFileOptions::default()).unwrap();
        w.write_all(content).unwrap();
    }
    w.finish().unwrap().into_inner()
}

/// A tar.gz archive of (name, content) pairs.
pub fn targz_of(files: &[(String, Vec<u8>)]) -> Vec<u8> {
    let gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    let mut t = tar::Builder::new(gz);
    for (name, content) in files {
        let mut h = tar::Header::new_gnu();
        h.set_size(content.len() as u64);
        h.set_mode(0o644);
        h.set_cksum();
        t.append_data(&mut h, name, content.as_slice()).unwrap();
    }
    t.into_inner().unwrap().finish().unwrap()
}

/// Posts a submission through the API. It is published as soon as it is
/// scored and declares one parameter set (most tests read the public
/// leaderboard) unless `meta` says `"publish": false` or `"same_parameters": false`;
/// and it is taken even when the same files were sent before (most tests send
/// the solved tiny problems again and again) unless `"allow_duplicate": false`.
pub async fn post_submission(
    client: &reqwest::Client,
    server: &TestServer,
    token: Option<&str>,
    mut meta: serde_json::Value,
    archive: Vec<u8>,
    archive_name: &str,
) -> reqwest::Response {
    if let Some(m) = meta.as_object_mut() {
        m.entry("publish").or_insert(serde_json::Value::Bool(true));
        m.entry("same_parameters").or_insert(serde_json::Value::Bool(true));
        m.entry("allow_duplicate").or_insert(serde_json::Value::Bool(true));
    }
    let form = reqwest::multipart::Form::new()
        .part("meta", reqwest::multipart::Part::text(meta.to_string()).mime_str("application/json").unwrap())
        .part("archive", reqwest::multipart::Part::bytes(archive).file_name(archive_name.to_owned()));
    let mut req = client.post(server.url("/api/v1/submissions")).multipart(form);
    if let Some(t) = token {
        req = req.bearer_auth(t);
    }
    req.send().await.unwrap()
}

/// Polls a submission of the server's token until it is done or failed (at
/// most 60 s), as its owner (a private submission shows only to its owner).
/// A baseline's submission as the API answers it: the row of the suite's
/// leaderboard whose method starts with `method` ("Gauss-Newton", say).
pub async fn baseline_view(
    client: &reqwest::Client,
    server: &TestServer,
    suite: &str,
    method: &str,
) -> serde_json::Value {
    let get = |path: String| {
        let url = server.url(&path);
        async move { client.get(url).send().await.unwrap().json::<serde_json::Value>().await.unwrap() }
    };
    let board = get(format!("/api/v1/suites/{suite}/leaderboard")).await;
    let row = board["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["method"].as_str().unwrap().starts_with(method))
        .unwrap_or_else(|| panic!("no {method} row on {suite}: {board}"));
    get(format!("/api/v1/submissions/{}", row["submission_id"])).await
}

/// `GET path` without a token, its body as JSON (whatever the status).
pub async fn get_json(client: &reqwest::Client, server: &TestServer, path: &str) -> serde_json::Value {
    client.get(server.url(path)).send().await.unwrap().json().await.unwrap()
}

pub async fn wait_scored(client: &reqwest::Client, server: &TestServer, id: i64) -> serde_json::Value {
    wait_scored_as(client, server, id, &server.token).await
}

/// Polls a submission with `token` until it is done or failed (at most 60 s).
/// A token for the account `name` (created when it does not exist).
pub async fn token_for(server: &TestServer, name: &str) -> String {
    mapbench::app::tokens::create(&server.db, name).await.unwrap()
}

pub async fn wait_scored_as(client: &reqwest::Client, server: &TestServer, id: i64, token: &str) -> serde_json::Value {
    for _ in 0..600 {
        let v: serde_json::Value = client
            .get(server.url(&format!("/api/v1/submissions/{id}")))
            .bearer_auth(token)
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if v["status"] == "done" || v["status"] == "failed" {
            return v;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("submission {id} was not scored within 60 s");
}

/// The `name=value` of the cookie `name` that a response sets.
pub fn set_cookie(r: &reqwest::Response, name: &str) -> Option<String> {
    r.headers()
        .get_all("set-cookie")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .map(|v| v.split(';').next().unwrap_or_default().to_owned())
        .find(|kv| kv.starts_with(&format!("{name}=")))
}

/// The value of the hidden "csrf" input of a page.
pub fn csrf_in(page: &str) -> String {
    let key = r#"name="csrf" value=""#;
    let at = page.find(key).unwrap_or_else(|| panic!("no CSRF field: {page}"));
    let rest = &page[at + key.len()..];
    rest[..rest.find('"').unwrap()].to_owned()
}

/// A browser's first visit to a page with a form: its browser cookie (as a
/// `Cookie` header value) and the form's CSRF value.
pub async fn open_form(client: &reqwest::Client, server: &TestServer, path: &str) -> (String, String) {
    let r = client.get(server.url(path)).send().await.unwrap();
    let cookie = set_cookie(&r, "mapbench_browser").expect("a browser cookie on the first visit");
    let page = r.text().await.unwrap();
    (cookie, csrf_in(&page))
}

/// Signs a browser in with `token` the way the sign-in form does; returns the
/// response (a redirect that sets the session cookie).
pub async fn sign_in_with_token(
    client: &reqwest::Client,
    server: &TestServer,
    token: &str,
    next: &str,
) -> reqwest::Response {
    let (browser, csrf) = open_form(client, server, "/signin").await;
    client
        .post(server.url("/signin"))
        .header("cookie", browser)
        .form(&[("csrf", csrf.as_str()), ("token", token), ("next", next)])
        .send()
        .await
        .unwrap()
}

/// Polls until no job is open and every dataset is ready again (at most 60 s).
pub async fn wait_idle(s: &TestServer) {
    for _ in 0..600 {
        let open: i64 = sqlx::query_scalar(
            "SELECT (SELECT count(*) FROM jobs WHERE state IN ('queued', 'running'))
                  + (SELECT count(*) FROM datasets WHERE ready_at IS NULL)",
        )
        .fetch_one(&s.pool)
        .await
        .unwrap();
        if open == 0 {
            return;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("the jobs did not finish within 60 s");
}

/// Every number of a posterior's vertex lines with 6 significant digits, as `%g` writes them.
pub fn six_digits(text: &str) -> String {
    let line = |l: &str| {
        let mut words = l.split_whitespace();
        let head: Vec<&str> = words.by_ref().take(2).collect();
        let rest: Vec<String> =
            words.map(|w| w.parse::<f64>().map_or_else(|_| w.to_owned(), |v| format!("{v:.5e}"))).collect();
        format!("{} {}\n", head.join(" "), rest.join(" "))
    };
    text.lines().map(line).collect()
}
