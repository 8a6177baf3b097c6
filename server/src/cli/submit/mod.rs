//! `mapbench submit`: the REST client. It packs a folder of posteriors (and
//! their per-step timings and traces) into a zip, attaches this machine's
//! hardware and its reference timing, uploads the lot to a server, and polls
//! until it is scored.
//!
//! Exit codes as everywhere: 2 for what the submitter can fix (missing files, a
//! 4xx answer, a failed scoring), 1 for the server's or the network's failures.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::{Map, Value, json};

use crate::cli::Failure;
use crate::http::views::SubmissionView;
use crate::http::views::SuiteView;
use crate::model::Status;

pub mod fetch;
mod hardware;
mod pack;
mod upload;

use upload::{chain, get_json, probe_token, scores_table, typed, wait};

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
    /// Time the reference solver on every dataset of the suite, not only the
    /// first, so that each dataset's time divides by its own reference (as
    /// the server's rows do); takes one reference solve per dataset.
    #[arg(long, conflicts_with = "no_reference")]
    reference_per_dataset: bool,
    /// Submit even when the same files were submitted before to the suite
    /// (a re-run on purpose; the server refuses a duplicate otherwise).
    #[arg(long)]
    force: bool,
    /// Upload and print the submission's id without waiting for its scores.
    #[arg(long)]
    no_wait: bool,
    /// Print the submission's JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Wait at most this many seconds for the scores.
    #[arg(long, default_value_t = 600.0)]
    timeout: f64,
    /// A WASI module to submit instead of posteriors, for a suite that takes
    /// code: the server runs it on every dataset in its sandbox, and times it.
    #[arg(long, value_name = "FILE.wasm", conflicts_with_all = ["dir", "timings", "reference_per_dataset"])]
    code: Option<PathBuf>,
    /// The folder with <dataset>.g2o for each of the suite's datasets, and optionally
    /// <dataset>.steps.csv, <dataset>.trace.csv, <dataset>.trace/*.g2o and <dataset>.weights.csv.
    #[arg(required_unless_present = "code")]
    dir: Option<PathBuf>,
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

/// A server's base URL as the client takes it: plain http://, no trailing slash.
fn http_base(server: &str) -> Result<String, Failure> {
    let base = server.trim().trim_end_matches('/').to_owned();
    if base.starts_with("https://") {
        return Err(Failure::Input(format!(
            "--server {base}: this build of mapbench speaks plain HTTP only (no TLS); use an http:// URL"
        )));
    }
    if !base.starts_with("http://") {
        return Err(Failure::Input(format!("--server: expected an http:// URL, got '{server}'")));
    }
    Ok(base)
}

pub fn submit(a: SubmitArgs) -> Result<(), Failure> {
    let base = http_base(&a.server)?;
    let timeout = Duration::try_from_secs_f64(a.timeout).ok().filter(|d| !d.is_zero()).ok_or_else(|| {
        Failure::Input(format!("--timeout: expected a positive number of seconds, got {}", a.timeout))
    })?;
    if a.method.trim().is_empty() {
        return Err(Failure::Input("--method: a method name is required".into()));
    }
    match (&a.code, &a.dir) {
        (Some(module), _) if !module.is_file() => {
            return Err(Failure::Input(format!("--code {}: not a file", module.display())));
        }
        (None, Some(dir)) if !dir.is_dir() => return Err(Failure::Input(format!("{}: not a folder", dir.display()))),
        _ => {}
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
    let (archive, file_name) = match (&a.code, &a.dir) {
        (Some(module), _) => {
            let bytes =
                std::fs::read(module).map_err(|e| Failure::Input(format!("--code {}: {e}", module.display())))?;
            say.line(&format!(
                "submitting the module {} ({} bytes) to suite '{}'",
                module.display(),
                bytes.len(),
                a.suite
            ));
            (bytes, "module.wasm")
        }
        (None, dir) => {
            let dir = dir.as_deref().unwrap_or(Path::new("."));
            (pack_folder(dir, &slugs, &a.suite, &say)?, "results.zip")
        }
    };

    probe_token(&client, &base, &a.token).await?;

    let hardware = hardware::describe();
    say.line(&format!("hardware: {hardware}"));

    // The first dataset's reference, and, when asked, every dataset's.
    let mut reference_timings = Map::new();
    // A module is timed by the server, beside its own reference in the same sandbox.
    let reference_seconds = match (a.no_reference || a.code.is_some(), a.reference_per_dataset) {
        (true, _) => None,
        (false, false) => Some(hardware::reference(&client, &base, &slugs[0], &say).await?),
        (false, true) => {
            for slug in &slugs {
                let seconds = hardware::reference(&client, &base, slug, &say).await?;
                reference_timings.insert(slug.clone(), json!(seconds));
            }
            reference_timings.get(&slugs[0]).and_then(Value::as_f64)
        }
    };

    let mut meta = Map::new();
    meta.insert("suite".into(), a.suite.clone().into());
    meta.insert("method".into(), a.method.trim().into());
    if a.code.is_some() {
        meta.insert("kind".into(), "code".into());
    }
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
    if a.force {
        meta.insert("allow_duplicate".into(), true.into());
    }
    meta.insert("hardware".into(), hardware);
    if let Some(t) = timings {
        meta.insert("timings".into(), json!(t));
    }
    if let Some(s) = reference_seconds {
        meta.insert("reference_seconds".into(), json!(s));
    }
    if !reference_timings.is_empty() {
        meta.insert("reference_timings".into(), Value::Object(reference_timings));
    }
    let (id, status_url) = upload::upload(&client, &base, &a.token, Value::Object(meta), archive, file_name).await?;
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

/// Packs a folder's posteriors (and traces) for the suite's datasets into a zip.
fn pack_folder(dir: &Path, slugs: &[String], suite: &str, say: &Say) -> Result<Vec<u8>, Failure> {
    let packed = pack::collect(dir, slugs)?;
    for note in &packed.ignored {
        eprintln!("note: ignoring {note}");
    }
    if !packed.missing.is_empty() {
        return Err(Failure::Input(format!(
            "{}: no posterior for dataset(s) {} of suite '{}' (expected {}); nothing was uploaded",
            dir.display(),
            packed.missing.join(", "),
            suite,
            packed.missing.iter().map(|s| format!("{s}.g2o")).collect::<Vec<_>>().join(", ")
        )));
    }
    let archive = pack::zip(&packed.files)?;
    say.line(&format!(
        "packed {} files for {} dataset(s) of suite '{}' ({} bytes zipped)",
        packed.files.len(),
        slugs.len(),
        suite,
        archive.len()
    ));
    Ok(archive)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_are_an_object_or_text() {
        assert_eq!(parameters(r#"{"lambda": 1}"#), json!({"lambda": 1}));
        assert_eq!(parameters("defaults"), json!("defaults"));
        assert_eq!(parameters("3"), json!("3"));
    }
}
