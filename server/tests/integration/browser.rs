//! The web submission form in a real browser: headless Chromium driven through
//! ChromeDriver (WebDriver), against a real server with a real worker.
//!
//! Needs /usr/bin/chromium and /usr/bin/chromedriver (or `$CHROME` and
//! `$CHROMEDRIVER`); without them the test says it is skipping and passes.

#![cfg(unix)]
#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use std::future::Future;
use std::io::Read;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail, ensure};
use fantoccini::wd::TimeoutConfiguration;
use fantoccini::{Client, ClientBuilder, Locator};
use hyper_util::client::legacy::connect::HttpConnector;
use mapbench::model::Accepts;

/// The whole test, browser start to browser close.
const TEST_TIMEOUT: Duration = Duration::from_secs(240);
/// Until a submission is scored (the page refreshes itself meanwhile).
const SCORING_TIMEOUT: Duration = Duration::from_secs(60);
/// Until ChromeDriver answers /status.
const DRIVER_START_TIMEOUT: Duration = Duration::from_secs(20);
/// One WebDriver command, and a page load inside the browser.
const COMMAND_TIMEOUT: Duration = Duration::from_secs(30);

const METHOD: &str = "Browser GN";
const WRONG_TOKEN_METHOD: &str = "Browser wrong token";
const SIGNED_IN_METHOD: &str = "Browser signed-in GN";
const CODE_METHOD: &str = "Browser WASI";
const ACCOUNT: &str = "browser-researcher";
const PASSWORD: &str = "a browser's long password";

fn program(var: &str, default: &str) -> PathBuf {
    std::env::var_os(var).map_or_else(|| PathBuf::from(default), PathBuf::from)
}

/// A ChromeDriver process in its own process group, with the browsers it
/// starts. Dropping it kills the group, so that no Chromium outlives the test,
/// even when the test fails or times out before the session is closed.
struct Driver {
    child: Child,
    port: u16,
    log: PathBuf,
}

impl Driver {
    /// Starts ChromeDriver on a free port of 127.0.0.1 and waits until it is ready.
    async fn start(chromedriver: &Path, log: &Path) -> Result<Driver> {
        let mut last = anyhow!("no attempt");
        for _ in 0..3 {
            let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
            let child = Command::new(chromedriver)
                .arg(format!("--port={port}"))
                .arg(format!("--log-path={}", log.display()))
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .process_group(0)
                .spawn()
                .with_context(|| format!("starting {}", chromedriver.display()))?;
            let mut driver = Driver { child, port, log: log.to_owned() };
            match driver.wait_ready().await {
                Ok(()) => return Ok(driver),
                // Dropping the driver kills it; another port may do better.
                Err(e) => last = e,
            }
        }
        Err(last.context("ChromeDriver did not start"))
    }

    fn url(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }

    async fn wait_ready(&mut self) -> Result<()> {
        let http = reqwest::Client::builder().no_proxy().timeout(Duration::from_secs(2)).build()?;
        let deadline = Instant::now() + DRIVER_START_TIMEOUT;
        loop {
            if let Some(status) = self.child.try_wait()? {
                bail!("chromedriver exited with {status} on port {}:\n{}", self.port, self.log_tail());
            }
            if let Ok(r) = http.get(format!("{}/status", self.url())).send().await {
                let status: serde_json::Value = r.json().await.unwrap_or_default();
                if status["value"]["ready"] == true {
                    return Ok(());
                }
            }
            if Instant::now() > deadline {
                bail!("chromedriver did not answer on port {} within {DRIVER_START_TIMEOUT:?}", self.port);
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    /// The end of ChromeDriver's log, to explain a failure.
    fn log_tail(&self) -> String {
        let mut text = String::new();
        if let Ok(mut f) = std::fs::File::open(&self.log) {
            let _ = f.read_to_string(&mut text);
        }
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(30)..].join("\n")
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("chromedriver log (last lines):\n{}", self.log_tail());
        }
        // The group's id is ChromeDriver's pid (process_group(0)); Chromium
        // and its helpers are in it too.
        let pgid = self.child.id();
        let _ = Command::new("sh")
            .arg("-c")
            .arg(format!("kill -9 -{pgid}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A WebDriver session on headless Chromium with its profile in `profile`.
async fn browser(driver: &Driver, chromium: &Path, profile: &Path) -> Result<Client> {
    let caps = serde_json::json!({
        "browserName": "chrome",
        "pageLoadStrategy": "normal",
        "goog:chromeOptions": {
            "binary": chromium,
            "args": [
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--disable-dev-shm-usage",
                "--no-proxy-server",
                "--window-size=1280,1024",
                format!("--user-data-dir={}", profile.display()),
            ],
        },
    });
    let caps = caps.as_object().cloned().context("capabilities are an object")?;
    let client = ClientBuilder::new(HttpConnector::new())
        .capabilities(caps)
        .connect(&driver.url())
        .await
        .context("creating a Chromium session")?;
    client
        .update_timeouts(TimeoutConfiguration::new(Some(COMMAND_TIMEOUT), Some(COMMAND_TIMEOUT), Some(Duration::ZERO)))
        .await?;
    Ok(client)
}

/// `fut`, or an error naming `what` after `limit`.
async fn within<T>(limit: Duration, what: &str, fut: impl Future<Output = Result<T>>) -> Result<T> {
    tokio::time::timeout(limit, fut).await.map_err(|_| anyhow!("{what}: no answer within {limit:?}"))?
}

/// The path of the page the browser shows.
async fn path(client: &Client) -> Result<String> {
    Ok(within(COMMAND_TIMEOUT, "current URL", async { Ok(client.current_url().await?) }).await?.path().to_owned())
}

/// Fills the submit form (already open) and clicks its button. Without a
/// token the browser submits as its signed-in account. A screenshot named
/// `shot` is taken of the filled form.
async fn fill_and_submit(client: &Client, method: &str, token: Option<&str>, archive: &Path, shot: &str) -> Result<()> {
    let step = async {
        client.find(Locator::Css("select#suite")).await?.select_by_value("tiny-2d").await?;
        client.find(Locator::Css("input#method")).await?.send_keys(method).await?;
        client.find(Locator::Css("input#same_parameters")).await?.click().await?;
        if let Some(token) = token {
            client.find(Locator::Css("input#token")).await?.send_keys(token).await?;
        }
        // ChromeDriver sets a file input from the absolute path typed into it.
        client.find(Locator::Css("input#archive")).await?.send_keys(&archive.display().to_string()).await?;
        screenshot(client, shot).await?;
        client.find(Locator::Css("form.submit button[type=submit]")).await?.click().await?;
        Ok(())
    };
    within(COMMAND_TIMEOUT * 2, "filling and submitting the form", step).await
}

/// Waits until the browser has left `from` (a form's POST answered with a
/// redirect and the next page loaded); returns the new page's path.
async fn wait_left(client: &Client, from: &str) -> Result<String> {
    let deadline = Instant::now() + COMMAND_TIMEOUT;
    loop {
        // A URL request may meet the page mid-navigation: retry until the deadline.
        if let Ok(now) = path(client).await
            && now != from
        {
            return Ok(now);
        }
        if Instant::now() > deadline {
            bail!("the browser is still on {from} after {COMMAND_TIMEOUT:?}");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Where the screenshots are kept after the test: `target/tmp/browser/`.
fn screenshots() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("browser")
}

/// Saves what the browser shows as `<name>.png` in [`screenshots`].
async fn screenshot(client: &Client, name: &str) -> Result<()> {
    let png = within(COMMAND_TIMEOUT, "a screenshot", async { Ok(client.screenshot().await?) }).await?;
    ensure!(png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 1000, "{name}: the screenshot is not a PNG picture");
    let dir = screenshots();
    std::fs::create_dir_all(&dir)?;
    std::fs::write(dir.join(format!("{name}.png")), png)?;
    Ok(())
}

/// Polls the page source (without navigating: the page reloads itself) until
/// the submission is done or failed. Returns the source and whether a pending
/// page was seen first.
async fn wait_scored_page(client: &Client) -> Result<(String, bool)> {
    let deadline = Instant::now() + SCORING_TIMEOUT;
    let mut saw_pending = false;
    loop {
        // A source request may meet the page mid-reload: retry until the deadline.
        let last = match within(COMMAND_TIMEOUT, "page source", async { Ok(client.source().await?) }).await {
            Ok(source) if source.contains("status status-done") || source.contains("status status-failed") => {
                return Ok((source, saw_pending));
            }
            Ok(source) => {
                saw_pending |= source.contains(r#"http-equiv="refresh""#);
                source
            }
            Err(e) => format!("(no source: {e:#})"),
        };
        if Instant::now() > deadline {
            bail!("the submission page did not show scores within {SCORING_TIMEOUT:?}; last page:\n{last}");
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
}

/// Polls until an element matching `css` is on the page.
async fn wait_element(client: &Client, css: &str) -> Result<fantoccini::elements::Element> {
    let step = async {
        Ok(client
            .wait()
            .at_most(COMMAND_TIMEOUT)
            .every(Duration::from_millis(100))
            .for_element(Locator::Css(css))
            .await?)
    };
    match within(COMMAND_TIMEOUT + Duration::from_secs(5), css, step).await {
        Ok(e) => Ok(e),
        Err(e) => {
            let source = client.source().await.unwrap_or_default();
            Err(e.context(format!("waiting for {css}; the page is:\n{source}")))
        }
    }
}

async fn texts(client: &Client, css: &str) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for e in client.find_all(Locator::Css(css)).await? {
        out.push(e.text().await?.trim().to_owned());
    }
    Ok(out)
}

/// A WASI module through the form ("Code"): the server runs it and times it.
async fn code_submission(client: &Client, server: &common::TestServer, module: &Path) -> Result<()> {
    client.goto(&server.url("/submit")).await?;
    client.find(Locator::Css("select#kind")).await?.select_by_value("code").await?;
    fill_and_submit(client, CODE_METHOD, Some(&server.token), module, "code-1-form").await?;
    let landed = wait_left(client, "/submit").await?;
    ensure!(landed.starts_with("/submissions/"), "after submitting code the browser is on {landed}");
    let (source, _) = wait_scored_page(client).await?;
    screenshot(client, "code-2-scored").await?;
    ensure!(source.contains("status status-done"), "the code submission is done:\n{source}");
    let h1 = client.find(Locator::Css("h1")).await?.text().await?;
    ensure!(h1.contains(CODE_METHOD) && h1.contains("timed by the server"), "the heading says who timed it: {h1}");
    let runs = texts(client, "table.runs tbody th").await?;
    ensure!(runs == ["tiny-a", "tiny-b"], "a run per dataset: {runs:?}");
    let outcomes = texts(client, "table.runs tbody tr:not(.run-log) td:last-child").await?;
    ensure!(outcomes.iter().all(|o| o == "scored"), "every run scored: {outcomes:?}");
    Ok(())
}

async fn good_submission(client: &Client, server: &common::TestServer, archive: &Path) -> Result<()> {
    client.goto(&server.url("/submit")).await?;
    fill_and_submit(client, METHOD, Some(&server.token), archive, "token-1-form").await?;

    // POST /submit answers 303 to the submission's page.
    let landed = wait_left(client, "/submit").await?;
    let id: i64 = landed
        .strip_prefix("/submissions/")
        .and_then(|id| id.parse().ok())
        .with_context(|| format!("after submitting the browser is on {landed}, not /submissions/N"))?;

    let started = Instant::now();
    let (source, saw_pending) = wait_scored_page(client).await?;
    println!(
        "submission {id}: scored page after {:.1} s ({})",
        started.elapsed().as_secs_f64(),
        if saw_pending { "the browser showed it pending first and reloaded by itself" } else { "scored on arrival" }
    );
    ensure!(path(client).await? == landed, "the refreshes stay on {landed}");
    ensure!(source.contains("status status-done"), "the submission is done:\n{source}");
    // Under the Content-Security-Policy the stylesheet still applies (styles
    // from this site) and the page runs no script of its own.
    let styled = client
        .execute(
            "return [document.styleSheets.length, document.styleSheets[0].cssRules.length, document.scripts.length];",
            vec![],
        )
        .await?;
    let styled: Vec<u64> = serde_json::from_value(styled)?;
    ensure!(styled[0] == 1 && styled[1] > 10 && styled[2] == 0, "the stylesheet applies, no script: {styled:?}");
    // And the browser enforces it: an injected inline style is refused.
    let injected = client
        .execute(
            "document.body.insertAdjacentHTML('beforeend', '<p id=\"csp-probe\" style=\"color: rgb(1, 2, 3)\">x</p>'); \
             return getComputedStyle(document.getElementById('csp-probe')).color;",
            vec![],
        )
        .await?;
    ensure!(injected != serde_json::json!("rgb(1, 2, 3)"), "an inline style applied despite the CSP: {injected}");
    let h1 = client.find(Locator::Css("h1")).await?.text().await?;
    ensure!(h1.contains(&format!("Submission {id}: {METHOD}")), "the heading names the submission: {h1}");

    // The scores table: one row per dataset, each solved.
    let headings = texts(client, "table.scores thead th").await?;
    let solved = headings.iter().position(|h| h == "solved").context("a 'solved' column")?;
    let mut datasets = Vec::new();
    for row in client.find_all(Locator::Css("table.scores tbody tr")).await? {
        let dataset = row.find(Locator::Css("th")).await?.text().await?;
        let mut cells = Vec::new();
        for td in row.find_all(Locator::Css("td")).await? {
            cells.push(td.text().await?.trim().to_owned());
        }
        // The dataset is the row's first cell (its <th>), so column k is td k-1.
        ensure!(
            solved.checked_sub(1).and_then(|k| cells.get(k)).map(String::as_str) == Some("yes"),
            "{dataset} is solved: {headings:?} / {cells:?}"
        );
        datasets.push(dataset.trim().to_owned());
    }
    datasets.sort();
    ensure!(datasets == ["tiny-a", "tiny-b"], "the scores table lists both datasets: {datasets:?}");

    // What the upload's checks noticed, as the API's 202 says it: on the owner's page.
    let notices = texts(client, "section.upload-notices li").await?;
    ensure!(
        notices.len() == 1
            && notices[0].contains("ignored 2 entries that the archiver added")
            && notices[0].contains("__MACOSX"),
        "the page says the archive's litter was ignored: {notices:?}"
    );

    // Submitting signed the browser in: it sees its private result and publishes it.
    let header = client.find(Locator::Css("header.site .account")).await?.text().await?;
    ensure!(header.contains("Signed in as tests"), "the header names the account: {header}");
    let notice = client.find(Locator::Css("section.publication .notice")).await?.text().await?;
    ensure!(notice.starts_with("Private"), "a private result says so: {notice}");
    client.find(Locator::Css("section.publication button[type=submit]")).await?.click().await?;
    // Only the published page has the withdraw form: waiting for it waits for the new page.
    wait_element(client, "section.publication form[action$='/withdraw']").await?;
    let notice = client.find(Locator::Css("section.publication .notice")).await?.text().await?;
    ensure!(notice.starts_with("Published"), "after Publish the page says published: {notice}");
    ensure!(path(client).await? == landed, "publishing returns to the submission's page");

    // The leaderboard lists the method, linked to the submission.
    client.goto(&server.url("/suites/tiny-2d")).await?;
    let link = client
        .find(Locator::Css(&format!("th.method a[href='/submissions/{id}']")))
        .await
        .context("the leaderboard links the submission")?;
    ensure!(link.text().await? == METHOD, "the leaderboard shows the method name");
    Ok(())
}

/// A researcher with a password: signs in on /signin, submits through the
/// form without a token, waits until the submission is scored, and reads its
/// rank on the leaderboard, which must be the rank the API gives.
async fn signed_in_submission(client: &Client, server: &common::TestServer, archive: &Path) -> Result<()> {
    let guard = mapbench::app::accounts::PasswordGuard::new(1);
    mapbench::app::accounts::sign_up(&server.db, &guard, Default::default(), ACCOUNT, PASSWORD).await?;
    client.goto(&server.url("/signin")).await?;
    client.find(Locator::Css("form.signin input#name")).await?.send_keys(ACCOUNT).await?;
    client.find(Locator::Css("form.signin input#password")).await?.send_keys(PASSWORD).await?;
    screenshot(client, "signed-in-1-signin").await?;
    client.find(Locator::Css("form.signin button[type=submit]")).await?.click().await?;
    wait_left(client, "/signin").await?;
    let header = wait_element(client, "header.site .account .signed-in").await?.text().await?;
    ensure!(header.contains(&format!("Signed in as {ACCOUNT}")), "the header names the account: {header}");

    client.goto(&server.url("/submit")).await?;
    let hint = client.find(Locator::Css("input#token + .hint")).await?.text().await?;
    ensure!(hint.contains(&format!("signed in as {ACCOUNT}")), "the form offers to submit as the account: {hint}");
    client.find(Locator::Css("input#publish")).await?.click().await?;
    fill_and_submit(client, SIGNED_IN_METHOD, None, archive, "signed-in-2-form").await?;
    let landed = wait_left(client, "/submit").await?;
    let id: i64 = landed
        .strip_prefix("/submissions/")
        .and_then(|id| id.parse().ok())
        .with_context(|| format!("after submitting the browser is on {landed}, not /submissions/N"))?;
    let (source, _) = wait_scored_page(client).await?;
    ensure!(source.contains("status status-done"), "the submission is done:\n{source}");
    screenshot(client, "signed-in-3-scored").await?;

    // Its row on the leaderboard, and the rank in its first cell.
    client.goto(&server.url("/suites/tiny-2d")).await?;
    let row = format!("//table[@class='leaderboard']/tbody/tr[th/a[@href='/submissions/{id}']]");
    let rank = client
        .find(Locator::XPath(&format!("{row}/td[@class='rank']")))
        .await
        .with_context(|| format!("the leaderboard has a row for submission {id}"))?
        .text()
        .await?;
    screenshot(client, "signed-in-4-leaderboard").await?;
    let rank: u64 = rank.trim().parse().with_context(|| format!("the rank cell holds a number: {rank:?}"))?;
    let board: serde_json::Value = reqwest::get(server.url("/api/v1/suites/tiny-2d/leaderboard")).await?.json().await?;
    let api_rank = board["rows"]
        .as_array()
        .and_then(|rows| rows.iter().find(|r| r["submission_id"] == id))
        .and_then(|r| r["rank"].as_u64())
        .with_context(|| format!("the published submission {id} is ranked in the API's leaderboard: {board}"))?;
    ensure!(rank == api_rank, "the page's rank {rank} is the API's {api_rank}");
    println!("submission {id} by {ACCOUNT}: rank {rank} on the leaderboard");

    // Signing out leaves the browser as anybody for the scenarios after this one.
    client.find(Locator::Css("header.site form[action='/signout'] button[type=submit]")).await?.click().await?;
    wait_left(client, "/suites/tiny-2d").await?;
    wait_element(client, "header.site .account a[href='/signin']").await?;
    Ok(())
}

async fn wrong_token(client: &Client, server: &common::TestServer, archive: &Path) -> Result<()> {
    client.goto(&server.url("/submit")).await?;
    fill_and_submit(client, WRONG_TOKEN_METHOD, Some("not-a-token"), archive, "wrong-token-1-form").await?;

    // The form again (no redirect), with the refusal and the typed values.
    let error = wait_element(client, ".error-box .error").await?.text().await?;
    ensure!(error.contains("the API token is not valid"), "the error is about the token: {error}");
    ensure!(path(client).await? == "/submit", "the browser stays on /submit");
    let method = client.find(Locator::Css("input#method")).await?.prop("value").await?;
    ensure!(method.as_deref() == Some(WRONG_TOKEN_METHOD), "the method name is kept: {method:?}");
    let suite = client.find(Locator::Css("select#suite")).await?.prop("value").await?;
    ensure!(suite.as_deref() == Some("tiny-2d"), "the suite is kept: {suite:?}");
    let token = client.find(Locator::Css("input#token")).await?.prop("value").await?;
    ensure!(token.as_deref() == Some(""), "the token is not echoed back: {token:?}");

    client.goto(&server.url("/suites/tiny-2d")).await?;
    let board = client.source().await?;
    ensure!(!board.contains(WRONG_TOKEN_METHOD), "a refused submission is not on the leaderboard");
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_submit_form_works_in_a_browser() {
    let chromedriver = program("CHROMEDRIVER", "/usr/bin/chromedriver");
    let chromium = program("CHROME", "/usr/bin/chromium");
    for (what, p) in [("chromedriver", &chromedriver), ("chromium", &chromium)] {
        if !p.is_file() {
            eprintln!(
                "skipping: {what} not found at {} (apt-get install chromium chromium-driver, or set {})",
                p.display(),
                if what == "chromium" { "$CHROME" } else { "$CHROMEDRIVER" }
            );
            return;
        }
    }

    let started = Instant::now();
    // Declared before the driver, so dropped after it: the profile outlives Chromium.
    let tmp = tempfile::tempdir().unwrap();
    let server = common::start().await;
    let archive = tmp.path().join("posteriors.zip");
    let mut files: Vec<(String, Vec<u8>)> = ["tiny-a", "tiny-b"]
        .iter()
        .map(|slug| (format!("{slug}.g2o"), server.file(slug).solved().into_bytes()))
        .collect();
    // As macOS's Finder zips: the upload's notices say these were ignored.
    files.push(("__MACOSX/._tiny-a.g2o".to_owned(), b"\0\x05\x16\x07".to_vec()));
    files.push((".DS_Store".to_owned(), b"Bud1".to_vec()));
    std::fs::write(&archive, common::zip_of(&files)).unwrap();
    let archive = archive.canonicalize().unwrap();
    let module = tmp.path().join("identity.wasm");
    std::fs::write(&module, common::wasi_module("identity")).unwrap();
    let module = module.canonicalize().unwrap();
    mapbench::app::suites::set_accepts(&server.db, "tiny-2d", Accepts::Both, false).await.unwrap();
    let profile = tmp.path().join("profile");
    std::fs::create_dir_all(&profile).unwrap();

    let driver = Driver::start(&chromedriver, &tmp.path().join("chromedriver.log")).await.unwrap();
    let run = async {
        let client = within(COMMAND_TIMEOUT * 2, "starting Chromium", browser(&driver, &chromium, &profile)).await?;
        let outcome = async {
            signed_in_submission(&client, &server, &archive).await.context("signed in with a password")?;
            good_submission(&client, &server, &archive).await.context("a good submission")?;
            wrong_token(&client, &server, &archive).await.context("a wrong token")?;
            code_submission(&client, &server, &module).await.context("a code submission")
        }
        .await;
        // Ends the session (ChromeDriver closes Chromium) whatever happened.
        let closed = within(COMMAND_TIMEOUT, "closing the browser", async { Ok(client.close().await?) }).await;
        outcome?;
        closed
    };
    let result = tokio::time::timeout(TEST_TIMEOUT, run).await;
    if !matches!(result, Ok(Ok(()))) {
        eprintln!("chromedriver log (last lines):\n{}", driver.log_tail());
    }
    drop(driver);
    server.stop().await;
    match result {
        Ok(Ok(())) => println!("browser test took {:.1} s", started.elapsed().as_secs_f64()),
        Ok(Err(e)) => panic!("{e:#}"),
        Err(_) => panic!("the browser test did not finish within {TEST_TIMEOUT:?}"),
    }
}
