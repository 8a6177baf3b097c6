//! `mapbench submit`: the REST client. It packs a folder of posteriors (and
//! their per-step timings and traces) into a zip, attaches this machine's
//! hardware and its reference timing, uploads the lot to a server, and polls
//! until it is scored.
//!
//! Exit codes as everywhere: 2 for what the submitter can fix (missing files, a
//! 4xx answer, a failed scoring), 1 for the server's or the network's failures.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use mapbench_evaluator::Format;
use mapbench_evaluator::solve::{reference_options, solve};
use serde_json::{Map, Value, json};

use crate::cli::Failure;
use crate::http::api::SuiteView;
use crate::http::views::{Accepted, DatasetResult, SubmissionView};
use crate::model::Status;

#[derive(Debug, clap::Args)]
pub struct SubmitArgs {
    /// The server's base URL, e.g. http://127.0.0.1:8080.
    #[arg(long, env = "MAPBENCH_SERVER")]
    server: String,
    /// The API token (mb_...).
    #[arg(long, env = "MAPBENCH_TOKEN", hide_env_values = true)]
    token: String,
    /// The suite the posteriors are for.
    #[arg(long)]
    suite: String,
    /// The method's name, as shown on the leaderboard.
    #[arg(long)]
    method: String,
    /// A description of the method.
    #[arg(long)]
    description: Option<String>,
    /// A link to the method's paper.
    #[arg(long)]
    paper_url: Option<String>,
    /// A link to the method's code.
    #[arg(long)]
    code_url: Option<String>,
    /// A BibTeX file: how to cite the method, shown on its page.
    #[arg(long)]
    bibtex: Option<PathBuf>,
    /// Publish the results as soon as they are scored (otherwise they stay
    /// private until you publish them on the submission's page).
    #[arg(long)]
    publish: bool,
    /// List the submission anonymously (double-blind review): without your
    /// account, paper, code and BibTeX.
    #[arg(long)]
    anonymous: bool,
    /// Declare that one parameter set was used, unchanged, on every dataset of
    /// the suite; only such submissions are ranked.
    #[arg(long)]
    same_parameters: bool,
    /// The one set of parameters used on every dataset: free text, or a JSON object.
    #[arg(long)]
    parameters: Option<String>,
    /// A JSON file {"<dataset>": seconds, ...}: the method's wall time per dataset.
    #[arg(long)]
    timings: Option<PathBuf>,
    /// Do not measure and send the reference seconds on this machine.
    #[arg(long)]
    no_reference: bool,
    /// Upload and print the submission's id without waiting for its scores.
    #[arg(long)]
    no_wait: bool,
    /// Print the submission's JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Wait at most this many seconds for the scores.
    #[arg(long, default_value_t = 600.0)]
    timeout: f64,
    /// The folder with <dataset>.g2o for each of the suite's datasets, and optionally
    /// <dataset>.steps.csv, <dataset>.trace.csv and <dataset>.trace/*.g2o.
    dir: PathBuf,
}

/// Messages that are not the result: on stdout, unless stdout holds JSON.
struct Say {
    to_stderr: bool,
}

impl Say {
    fn line(&self, text: &str) {
        if self.to_stderr {
            eprintln!("{text}");
        } else {
            let mut out = std::io::stdout().lock();
            let _ = writeln!(out, "{text}").and_then(|()| out.flush());
        }
    }
}

pub fn submit(a: SubmitArgs) -> Result<(), Failure> {
    let base = a.server.trim().trim_end_matches('/').to_owned();
    if base.starts_with("https://") {
        return Err(Failure::Input(format!(
            "--server {base}: this build of mapbench speaks plain HTTP only (no TLS); use an http:// URL"
        )));
    }
    if !base.starts_with("http://") {
        return Err(Failure::Input(format!("--server: expected an http:// URL, got '{}'", a.server)));
    }
    let timeout = Duration::try_from_secs_f64(a.timeout).ok().filter(|d| !d.is_zero()).ok_or_else(|| {
        Failure::Input(format!("--timeout: expected a positive number of seconds, got {}", a.timeout))
    })?;
    if a.method.trim().is_empty() {
        return Err(Failure::Input("--method: a method name is required".into()));
    }
    if !a.dir.is_dir() {
        return Err(Failure::Input(format!("{}: not a folder", a.dir.display())));
    }
    let timings = a.timings.as_deref().map(read_timings).transpose()?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| Failure::Internal(format!("starting the async runtime: {e}")))?;
    rt.block_on(run(a, base, timeout, timings))
}

fn read_timings(path: &Path) -> Result<BTreeMap<String, f64>, Failure> {
    let text = std::fs::read_to_string(path).map_err(|e| Failure::Input(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| {
        Failure::Input(format!("{}: expected a JSON object {{\"<dataset>\": seconds, ...}}: {e}", path.display()))
    })
}

async fn run(
    a: SubmitArgs,
    base: String,
    timeout: Duration,
    timings: Option<BTreeMap<String, f64>>,
) -> Result<(), Failure> {
    let say = Say { to_stderr: a.json };
    let client = reqwest::Client::builder()
        .connect_timeout(Duration::from_secs(15))
        .user_agent(concat!("mapbench/", env!("CARGO_PKG_VERSION")))
        .build()
        .map_err(|e| Failure::Internal(format!("creating the HTTP client: {}", chain(&e))))?;

    let bibtex = a
        .bibtex
        .as_deref()
        .map(|p| std::fs::read_to_string(p).map_err(|e| Failure::Input(format!("--bibtex {}: {e}", p.display()))))
        .transpose()?;

    // The suite's datasets, then the files for them: all before any upload.
    let suite_url = format!("{base}/api/v1/suites/{}", a.suite);
    let what = format!("suite '{}'", a.suite);
    let suite: SuiteView = typed(get_json(&client, &suite_url, None, &what).await?, &what)?;
    let slugs: Vec<String> = suite.datasets.into_iter().map(|d| d.slug).collect();
    if slugs.is_empty() {
        return Err(Failure::Input(format!("suite '{}' has no datasets on {base}", a.suite)));
    }
    if let Some(t) = &timings {
        let unknown: Vec<&str> = t.keys().map(String::as_str).filter(|k| !slugs.iter().any(|s| s == k)).collect();
        if !unknown.is_empty() {
            return Err(Failure::Input(format!(
                "--timings: suite '{}' has no dataset(s) {} (its datasets: {})",
                a.suite,
                unknown.join(", "),
                slugs.join(", ")
            )));
        }
    }
    let packed = collect(&a.dir, &slugs)?;
    for note in &packed.ignored {
        eprintln!("note: ignoring {note}");
    }
    if !packed.missing.is_empty() {
        return Err(Failure::Input(format!(
            "{}: no posterior for dataset(s) {} of suite '{}' (expected {}); nothing was uploaded",
            a.dir.display(),
            packed.missing.join(", "),
            a.suite,
            packed.missing.iter().map(|s| format!("{s}.g2o")).collect::<Vec<_>>().join(", ")
        )));
    }
    let archive = zip(&packed.files)?;
    say.line(&format!(
        "packed {} files for {} dataset(s) of suite '{}' ({} bytes zipped)",
        packed.files.len(),
        slugs.len(),
        a.suite,
        archive.len()
    ));

    probe_token(&client, &base, &a.token).await?;

    let hardware = hardware();
    say.line(&format!("hardware: {hardware}"));

    let reference_seconds = if a.no_reference { None } else { Some(reference(&client, &base, &slugs[0], &say).await?) };

    let mut meta = Map::new();
    meta.insert("suite".into(), a.suite.clone().into());
    meta.insert("method".into(), a.method.trim().into());
    for (key, value) in [("description", &a.description), ("paper_url", &a.paper_url), ("code_url", &a.code_url)] {
        if let Some(v) = value {
            meta.insert(key.into(), v.clone().into());
        }
    }
    if let Some(p) = &a.parameters {
        meta.insert("parameters".into(), parameters(p));
    }
    if let Some(b) = &bibtex {
        meta.insert("bibtex".into(), b.clone().into());
    }
    if a.publish {
        meta.insert("publish".into(), true.into());
    }
    if a.anonymous {
        meta.insert("anonymous".into(), true.into());
    }
    if a.same_parameters {
        meta.insert("same_parameters".into(), true.into());
    }
    meta.insert("hardware".into(), hardware);
    if let Some(t) = timings {
        meta.insert("timings".into(), json!(t));
    }
    if let Some(s) = reference_seconds {
        meta.insert("reference_seconds".into(), json!(s));
    }
    let (id, status_url) = upload(&client, &base, &a.token, Value::Object(meta), archive).await?;
    let page = format!("{base}/submissions/{id}");
    if a.no_wait {
        if a.json {
            return crate::cli::print(&crate::cli::json(&json!({ "id": id, "status_url": status_url }))?);
        }
        say.line(&format!("submitted: submission {id}, status at {status_url} (page {page})"));
        return Ok(());
    }
    say.line(&format!("submitted: submission {id}; waiting for its scores ({page})"));
    let answer = wait(&client, &status_url, &a.token, id, slugs.len(), timeout).await?;
    let done: SubmissionView = typed(answer.clone(), &format!("submission {id}"))?;
    if a.json {
        // The server's answer as it came.
        crate::cli::print(&crate::cli::json(&answer)?)?;
    } else if done.status == Status::Done {
        crate::cli::print(&scores_table(&done.results))?;
        if let Some(why) = &done.unranked_because {
            say.line(&format!("not ranked: {why}"));
        }
        if !done.public {
            say.line(&format!(
                "private: only you see these results; publish them at {page} (or submit with --publish)"
            ));
        }
    }
    if done.status == Status::Failed {
        return Err(Failure::Input(format!(
            "submission {id} failed: {}",
            done.error.as_deref().unwrap_or("(the server gave no reason)")
        )));
    }
    Ok(())
}

/// `--parameters`: a JSON object when it is one, free text otherwise.
fn parameters(text: &str) -> Value {
    match serde_json::from_str::<Value>(text) {
        Ok(v @ Value::Object(_)) => v,
        _ => Value::String(text.to_owned()),
    }
}

/// An error and its causes, on one line.
fn chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut source = e.source();
    while let Some(cause) = source {
        let text = cause.to_string();
        if !out.contains(&text) {
            out.push_str(": ");
            out.push_str(&text);
        }
        source = cause.source();
    }
    out
}

/// Turns a non-2xx answer into a failure with the server's own message: a 4xx
/// is the submitter's to fix (exit 2), anything else the server's (exit 1).
async fn check(r: reqwest::Response, what: &str) -> Result<reqwest::Response, Failure> {
    let status = r.status();
    if status.is_success() {
        return Ok(r);
    }
    let body = r.text().await.unwrap_or_default();
    let message = serde_json::from_str::<Value>(&body)
        .ok()
        .and_then(|v| v["error"].as_str().map(str::to_owned))
        .unwrap_or_else(|| body.trim().chars().take(500).collect());
    let text = format!("{what}: the server answered {status}: {message}");
    if status.is_client_error() { Err(Failure::Input(text)) } else { Err(Failure::Internal(text)) }
}

fn network(what: &str, e: &reqwest::Error) -> Failure {
    Failure::Internal(format!("{what}: {}", chain(e)))
}

/// GETs JSON; with a token, as its account (which sees its private submissions).
async fn get_json(client: &reqwest::Client, url: &str, token: Option<&str>, what: &str) -> Result<Value, Failure> {
    let mut request = client.get(url).timeout(Duration::from_secs(60));
    if let Some(t) = token {
        request = request.bearer_auth(t.trim());
    }
    let r = request.send().await.map_err(|e| network(what, &e))?;
    check(r, what).await?.json().await.map_err(|e| network(what, &e))
}

/// What goes into the archive, what is missing, and what is left out.
#[derive(Debug, Default)]
struct Packed {
    /// (path in the archive, file on disk), sorted by path.
    files: Vec<(String, PathBuf)>,
    missing: Vec<String>,
    ignored: Vec<String>,
}

/// Picks the suite's files out of `dir`.
fn collect(dir: &Path, slugs: &[String]) -> Result<Packed, Failure> {
    let read = |d: &Path| -> Result<Vec<(String, PathBuf)>, Failure> {
        let mut names = Vec::new();
        for entry in std::fs::read_dir(d).map_err(|e| Failure::Input(format!("{}: {e}", d.display())))? {
            let entry = entry.map_err(|e| Failure::Input(format!("{}: {e}", d.display())))?;
            names.push((entry.file_name().to_string_lossy().into_owned(), entry.path()));
        }
        names.sort();
        Ok(names)
    };
    let slug_set: BTreeSet<&str> = slugs.iter().map(String::as_str).collect();
    let mut packed = Packed::default();
    let mut posteriors = BTreeSet::new();
    for (name, path) in read(dir)? {
        if path.is_dir() {
            if let Some(slug) = name.strip_suffix(".trace").filter(|s| slug_set.contains(s)) {
                for (file, p) in read(&path)? {
                    if p.is_file() && file.ends_with(".g2o") {
                        packed.files.push((format!("{slug}.trace/{file}"), p));
                    } else {
                        packed.ignored.push(format!("{name}/{file} (a trace holds <name>.g2o files only)"));
                    }
                }
            } else {
                packed.ignored.push(format!("{name}/ (not a trace folder of the suite's datasets)"));
            }
            continue;
        }
        let slug = [".g2o", ".steps.csv", ".trace.csv"]
            .iter()
            .find_map(|ext| name.strip_suffix(ext).map(|s| (s, *ext)))
            .filter(|(s, _)| slug_set.contains(s));
        match slug {
            Some((s, ext)) if path.is_file() => {
                if ext == ".g2o" {
                    posteriors.insert(s.to_owned());
                }
                packed.files.push((name, path));
            }
            _ => packed.ignored.push(format!("{name} (not a file for the suite's datasets)")),
        }
    }
    packed.missing = slugs.iter().filter(|s| !posteriors.contains(*s)).cloned().collect();
    packed.files.sort();
    Ok(packed)
}

/// A zip of the files, deflated.
fn zip(files: &[(String, PathBuf)]) -> Result<Vec<u8>, Failure> {
    let zip_error = |e: zip::result::ZipError| Failure::Internal(format!("writing the zip: {e}"));
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated).large_file(true);
    for (name, path) in files {
        let bytes = std::fs::read(path).map_err(|e| Failure::Input(format!("{}: {e}", path.display())))?;
        w.start_file(name.as_str(), options).map_err(zip_error)?;
        w.write_all(&bytes).map_err(|e| Failure::Internal(format!("writing the zip: {e}")))?;
    }
    Ok(w.finish().map_err(zip_error)?.into_inner())
}

/// This machine: CPU model, MHz, logical cores, memory, OS.
fn hardware() -> Value {
    let mut hw = Map::new();
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").ok().map(|t| parse_cpuinfo(&t)).unwrap_or_default();
    let model = cpuinfo.model.or_else(macos_cpu);
    if let Some(m) = model {
        hw.insert("cpu".into(), m.into());
    }
    if let Some(mhz) = cpuinfo.mhz {
        hw.insert("mhz".into(), json!(mhz));
    }
    let cores = Some(cpuinfo.processors)
        .filter(|&n| n > 0)
        .or_else(|| std::thread::available_parallelism().ok().map(|n| n.get()));
    if let Some(c) = cores {
        hw.insert("cores".into(), json!(c));
    }
    let memory = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| parse_meminfo(&t));
    if let Some(gb) = memory {
        hw.insert("memory_gb".into(), json!(gb));
    }
    hw.insert("os".into(), std::env::consts::OS.into());
    hw.insert("arch".into(), std::env::consts::ARCH.into());
    Value::Object(hw)
}

#[cfg(target_os = "macos")]
fn macos_cpu() -> Option<String> {
    let out = std::process::Command::new("sysctl").args(["-n", "machdep.cpu.brand_string"]).output().ok()?;
    let s = String::from_utf8_lossy(&out.stdout).trim().to_owned();
    (out.status.success() && !s.is_empty()).then_some(s)
}

#[cfg(not(target_os = "macos"))]
fn macos_cpu() -> Option<String> {
    None
}

#[derive(Debug, Default, PartialEq)]
struct CpuInfo {
    model: Option<String>,
    mhz: Option<f64>,
    processors: usize,
}

/// /proc/cpuinfo: the first processor's model name and MHz, and the number of processors.
fn parse_cpuinfo(text: &str) -> CpuInfo {
    let mut info = CpuInfo::default();
    // x86 says "model name"; other architectures name their CPU otherwise.
    let mut fallback = None;
    for line in text.lines() {
        let Some((key, value)) = line.split_once(':') else { continue };
        let (key, value) = (key.trim(), value.trim());
        match key {
            "processor" => info.processors += 1,
            "model name" if info.model.is_none() && !value.is_empty() => info.model = Some(value.to_owned()),
            "Hardware" | "Model" | "cpu model" | "uarch" | "cpu" if fallback.is_none() && !value.is_empty() => {
                fallback = Some(value.to_owned());
            }
            "cpu MHz" if info.mhz.is_none() => info.mhz = value.parse().ok().filter(|m: &f64| m.is_finite()),
            _ => {}
        }
    }
    info.model = info.model.or(fallback);
    info
}

/// /proc/meminfo: MemTotal in GiB, to a tenth.
fn parse_meminfo(text: &str) -> Option<f64> {
    let line = text.lines().find_map(|l| l.strip_prefix("MemTotal:"))?;
    let kib: f64 = line.trim().strip_suffix("kB")?.trim().parse().ok()?;
    Some((kib / (1024.0 * 1024.0) * 10.0).round() / 10.0)
}

/// Downloads the suite's first problem and times the reference solver on it.
async fn reference(client: &reqwest::Client, base: &str, slug: &str, say: &Say) -> Result<f64, Failure> {
    let what = format!("downloading problem {slug}");
    let url = format!("{base}/api/v1/datasets/{slug}/problem");
    let r = client.get(&url).timeout(Duration::from_secs(600)).send().await.map_err(|e| network(&what, &e))?;
    let bytes = check(r, &what).await?.bytes().await.map_err(|e| network(&what, &e))?;
    eprintln!("measuring the reference time on {slug} ...");
    let name = format!("{slug}.g2o");
    let report = tokio::task::spawn_blocking(move || {
        let problem = mapbench_evaluator::read_problem(&name, &bytes, Some(Format::G2o))
            .map_err(|e| Failure::Internal(format!("the server's problem {name} does not parse: {e}")))?;
        Ok::<_, Failure>(solve(&problem, &reference_options()).report)
    })
    .await
    .map_err(|e| Failure::Internal(format!("the reference solver ended abnormally: {e}")))??;
    say.line(&format!(
        "reference seconds: {:.6} (the reference solver, {}, {} iterations on {slug}, on this machine)",
        report.seconds,
        report.method.name(),
        report.iterations
    ));
    Ok(report.seconds)
}

/// Checks the token with a submission that has no parts, which the server
/// refuses without storing anything: 401 for a bad token, 400 otherwise. A
/// server refuses a bad token before it reads the body, so the real upload
/// would otherwise end in a broken pipe instead of the server's message (and
/// after the reference run).
async fn probe_token(client: &reqwest::Client, base: &str, token: &str) -> Result<(), Failure> {
    let what = "checking the token";
    let r = client
        .post(format!("{base}/api/v1/submissions"))
        .bearer_auth(token.trim())
        .multipart(reqwest::multipart::Form::new())
        .timeout(Duration::from_secs(60))
        .send()
        .await
        .map_err(|e| network(what, &e))?;
    match r.status().as_u16() {
        401 | 403 => check(r, what).await.map(drop),
        _ => Ok(()),
    }
}

/// Posts the submission; returns its id and absolute status URL.
async fn upload(
    client: &reqwest::Client,
    base: &str,
    token: &str,
    meta: Value,
    archive: Vec<u8>,
) -> Result<(i64, String), Failure> {
    let what = "uploading the submission";
    let bar = spinner(format!("uploading {} KiB ...", archive.len().div_ceil(1024)));
    let part = |e: reqwest::Error| Failure::Internal(format!("{what}: {}", chain(&e)));
    let form = reqwest::multipart::Form::new()
        .part("meta", reqwest::multipart::Part::text(meta.to_string()).mime_str("application/json").map_err(part)?)
        .part(
            "archive",
            reqwest::multipart::Part::bytes(archive)
                .file_name("results.zip")
                .mime_str("application/zip")
                .map_err(part)?,
        );
    let sent = client
        .post(format!("{base}/api/v1/submissions"))
        .bearer_auth(token.trim())
        .multipart(form)
        .timeout(Duration::from_secs(3600))
        .send()
        .await;
    bar.finish_and_clear();
    let sent = sent.map_err(|e| {
        Failure::Internal(format!(
            "{what}: {} (a server may close the connection before reading an archive over its upload limit)",
            chain(&e)
        ))
    })?;
    let r = check(sent, what).await?;
    let v: Value = r.json().await.map_err(|e| network(what, &e))?;
    let accepted: Accepted = typed(v, what)?;
    let status_url = match accepted.status_url {
        u if u.starts_with("http://") || u.starts_with("https://") => u,
        u => format!("{base}{u}"),
    };
    Ok((accepted.id, status_url))
}

fn spinner(message: String) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_message(message);
    bar.enable_steady_tick(Duration::from_millis(120));
    bar
}

/// Polls the status URL until the submission is done or failed.
async fn wait(
    client: &reqwest::Client,
    url: &str,
    token: &str,
    id: i64,
    datasets: usize,
    timeout: Duration,
) -> Result<Value, Failure> {
    let bar = indicatif::ProgressBar::new(datasets as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {msg} [{bar:20}] {pos}/{len} datasets scored, {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.enable_steady_tick(Duration::from_millis(120));
    let what = format!("polling submission {id}");
    let start = Instant::now();
    let mut errors = 0;
    let mut pause = Duration::from_millis(200);
    let result = loop {
        match get_json(client, url, Some(token), &what).await {
            Ok(v) => {
                errors = 0;
                let status = v["status"].as_str().unwrap_or("?").to_owned();
                bar.set_message(format!("submission {id}: {status}"));
                bar.set_position(v["results"].as_array().map_or(0, Vec::len) as u64);
                if status == "done" || status == "failed" {
                    break Ok(v);
                }
            }
            Err(e @ Failure::Input(_)) => break Err(e),
            // A server restarting or a network hiccup: try again a few times.
            Err(e) => {
                errors += 1;
                if errors >= 5 {
                    break Err(e);
                }
            }
        }
        if start.elapsed() >= timeout {
            break Err(Failure::Internal(format!(
                "submission {id} was not scored within {} s; it stays queued on the server: see {url}",
                timeout.as_secs_f64()
            )));
        }
        tokio::time::sleep(pause.min(timeout.saturating_sub(start.elapsed()))).await;
        pause = (pause * 3 / 2).min(Duration::from_secs(2));
    };
    bar.finish_and_clear();
    result
}

/// An answer of the API as the type the server answers with: a field
/// renamed or missing is an error that says so, not a blank.
fn typed<T: serde::de::DeserializeOwned>(v: Value, what: &str) -> Result<T, Failure> {
    serde_json::from_value(v).map_err(|e| Failure::Internal(format!("{what}: the server's answer does not read: {e}")))
}

fn number(v: &Value) -> String {
    match v {
        Value::Null => "-".into(),
        Value::Bool(b) => if *b { "yes" } else { "no" }.into(),
        Value::Number(n) => match n.as_f64() {
            Some(x) if x == 0.0 || (1e-3..1e7).contains(&x.abs()) => format!("{x:.6}"),
            Some(x) => format!("{x:.4e}"),
            None => n.to_string(),
        },
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// The per-dataset scores, one row per dataset.
fn scores_table(results: &[DatasetResult]) -> String {
    const COLUMNS: [&str; 9] =
        ["dataset", "chi2", "chi2_truth", "chi2_ratio", "chi2_optimum", "mse_xy", "mse_theta", "solved", "seconds"];
    let cell = |r: &DatasetResult, c: &str| match c {
        "dataset" => r.dataset.clone(),
        "solved" => number(&json!(r.solved)),
        "seconds" => number(&json!(r.seconds)),
        score => number(r.scores.get(score).unwrap_or(&Value::Null)),
    };
    let rows: Vec<Vec<String>> = results.iter().map(|r| COLUMNS.iter().map(|c| cell(r, c)).collect()).collect();
    let widths: Vec<usize> = COLUMNS
        .iter()
        .enumerate()
        .map(|(i, c)| rows.iter().map(|r| r[i].len()).chain([c.len()]).max().unwrap_or(0))
        .collect();
    let line = |cells: Vec<&str>| -> String {
        let mut out = String::new();
        for (i, (cell, w)) in cells.iter().zip(&widths).enumerate() {
            if i == 0 {
                out.push_str(&format!("{cell:<w$}"));
            } else {
                out.push_str(&format!("  {cell:>w$}"));
            }
        }
        out.trim_end().to_owned() + "\n"
    };
    let mut out = line(COLUMNS.to_vec());
    for r in &rows {
        out.push_str(&line(r.iter().map(String::as_str).collect()));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpuinfo_gives_the_model_the_mhz_and_the_processors() {
        let text = "processor\t: 0\nvendor_id\t: GenuineIntel\nmodel name\t: Intel(R) Xeon(R) CPU @ 2.60GHz\n\
                    cpu MHz\t\t: 2600.000\n\nprocessor\t: 1\nmodel name\t: Intel(R) Xeon(R) CPU @ 2.60GHz\n\
                    cpu MHz\t\t: 2599.998\n";
        assert_eq!(
            parse_cpuinfo(text),
            CpuInfo { model: Some("Intel(R) Xeon(R) CPU @ 2.60GHz".into()), mhz: Some(2600.0), processors: 2 }
        );
        // An ARM board names its hardware, not a model.
        let arm =
            "processor\t: 0\nBogoMIPS\t: 48.00\n\nprocessor\t: 1\n\nHardware\t: BCM2835\nModel\t: Raspberry Pi 4\n";
        assert_eq!(parse_cpuinfo(arm), CpuInfo { model: Some("BCM2835".into()), mhz: None, processors: 2 });
        assert_eq!(parse_cpuinfo(""), CpuInfo::default());
    }

    #[test]
    fn meminfo_gives_gibibytes() {
        assert_eq!(parse_meminfo("MemTotal:       24536428 kB\nMemFree: 1 kB\n"), Some(23.4));
        assert_eq!(parse_meminfo("MemFree: 1 kB\n"), None);
    }

    #[test]
    fn parameters_are_an_object_or_text() {
        assert_eq!(parameters(r#"{"lambda": 1}"#), json!({"lambda": 1}));
        assert_eq!(parameters("defaults"), json!("defaults"));
        assert_eq!(parameters("3"), json!("3"));
    }

    #[test]
    fn the_folder_is_sorted_into_files_missing_and_ignored() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        for f in ["a.g2o", "a.steps.csv", "a.trace.csv", "notes.txt", "c.g2o", "a.truth.g2o"] {
            std::fs::write(d.join(f), "x").unwrap();
        }
        std::fs::create_dir(d.join("a.trace")).unwrap();
        std::fs::write(d.join("a.trace/0.g2o"), "x").unwrap();
        std::fs::write(d.join("a.trace/readme"), "x").unwrap();
        std::fs::create_dir(d.join("other")).unwrap();
        let p = collect(d, &["a".into(), "b".into()]).unwrap();
        let names: Vec<&str> = p.files.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["a.g2o", "a.steps.csv", "a.trace.csv", "a.trace/0.g2o"]);
        assert_eq!(p.missing, ["b"]);
        assert_eq!(p.ignored.len(), 5, "{:?}", p.ignored);
        let zipped = zip(&p.files).unwrap();
        let z = zip::ZipArchive::new(std::io::Cursor::new(zipped)).unwrap();
        assert_eq!(z.len(), 4);
    }

    #[test]
    fn the_table_has_a_row_per_dataset() {
        let row = json!({"dataset": "a", "chi2": 12.5, "chi2_truth": 13.0, "chi2_ratio": 0.96, "chi2_optimum": 12.5,
             "mse_xy": 1.5e-5, "mse_theta": 0.0, "solved": true, "seconds": null, "trace": [], "steps": null});
        let t = scores_table(&[serde_json::from_value(row).unwrap()]);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 2);
        assert!(lines[0].starts_with("dataset"));
        assert!(lines[1].starts_with("a ") && lines[1].contains("1.5000e-5") && lines[1].contains("yes"), "{t}");
        assert!(lines[1].ends_with('-'));
    }
}
