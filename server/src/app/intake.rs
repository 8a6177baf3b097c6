//! Accepting a submission: its metadata, its archive, and the check of every
//! posterior against its problem, all before anything is stored. A refused
//! upload stores nothing; an accepted one is stored with its scoring job in one
//! transaction. Shared by the REST API and the web form.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::db::Pool;
use mapbench_evaluator::{Named, check_estimate, read_estimate_of, timing};
use serde::Deserialize;

use crate::archive::{self, Limits};
use crate::config::Paths;
use crate::db::{self, NewSubmission};
use crate::model::{AccountId, Dataset, Kind, SuiteKind};
use crate::text::clip;

/// Why an upload was refused: 400 for a request that is malformed as such
/// (bad JSON, an unreadable archive), 422 for content that does not fit the
/// suite. The message says what, where and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    #[error("{0}")]
    BadRequest(String),
    #[error("{0}")]
    Unprocessable(String),
    /// The metadata names a suite that does not exist.
    #[error("{0}")]
    NotFound(String),
    /// Not allowed now: a challenge's deadline passed, or its one upload is made.
    #[error("{0}")]
    Forbidden(String),
    /// The same as an earlier submission of the caller's, or a suite still
    /// being generated (409).
    #[error("{0}")]
    Conflict(String),
    /// Over a quota: try again after `retry_after` seconds.
    #[error("{message}")]
    TooMany { message: String, retry_after: u64 },
    /// The server failed (the message is for the log, not the client).
    #[error("{0}")]
    Internal(String),
}

impl From<sqlx::Error> for Refusal {
    fn from(e: sqlx::Error) -> Self {
        Refusal::Internal(format!("database: {e}"))
    }
}

/// The "meta" part of a submission.
#[derive(Debug, Clone, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Meta {
    /// The suite's slug.
    pub suite: String,
    /// "files" (posteriors, the default) or "code" (a WASI module the server runs).
    #[serde(default)]
    #[schema(pattern = "^(files|code)$")]
    pub kind: Option<String>,
    /// The method's name, 1 to 200 characters (not only spaces).
    #[schema(min_length = 1, max_length = 200, pattern = "\\S")]
    pub method: String,
    #[serde(default)]
    #[schema(max_length = 10000)]
    pub description: Option<String>,
    /// An http:// or https:// URL.
    #[serde(default)]
    #[schema(pattern = "^\\s*(https?://\\S{1,1990})?\\s*$")]
    pub paper_url: Option<String>,
    /// An http:// or https:// URL.
    #[serde(default)]
    #[schema(pattern = "^\\s*(https?://\\S{1,1990})?\\s*$")]
    pub code_url: Option<String>,
    /// Free text or an object (CPU model, GHz, cores, GPU).
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    pub hardware: Option<serde_json::Value>,
    /// The one set of parameters used on every dataset: text or an object.
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    pub parameters: Option<serde_json::Value>,
    /// Wall seconds per dataset slug.
    #[serde(default)]
    pub timings: Option<BTreeMap<String, f64>>,
    /// `mapbench solve --reference` seconds on the submitter's machine, on
    /// the suite's first dataset: every time without its own reference
    /// (`reference_timings`) divides by it.
    #[serde(default)]
    #[schema(minimum = 0)]
    pub reference_seconds: Option<f64>,
    /// `mapbench solve --reference` seconds on each dataset (by slug), on the
    /// submitter's machine: each dataset's time divides by its own
    /// (`mapbench submit` measures them all).
    #[serde(default)]
    pub reference_timings: Option<BTreeMap<String, f64>>,
    /// How to cite the method (one or more BibTeX entries).
    #[serde(default)]
    pub bibtex: Option<String>,
    /// Publish as soon as it is scored (otherwise it stays private until the owner publishes it).
    #[serde(default)]
    pub publish: bool,
    /// List it without its owner, paper, code and BibTeX (double-blind review).
    #[serde(default)]
    pub anonymous: bool,
    /// One parameter set for every dataset of the suite: only such submissions are ranked.
    #[serde(default)]
    pub same_parameters: bool,
    /// Take it even when it uploads the same bytes as one of the caller's
    /// earlier submissions on the suite (a re-run on purpose; else a 409).
    #[serde(default)]
    pub allow_duplicate: bool,
}

const MAX_TEXT: usize = 10_000;

fn unprocessable(msg: impl Into<String>) -> Refusal {
    Refusal::Unprocessable(msg.into())
}

fn check_url(key: &str, url: &Option<String>) -> Result<Option<String>, Refusal> {
    let Some(url) = url.as_deref().map(str::trim).filter(|u| !u.is_empty()) else { return Ok(None) };
    if !(url.starts_with("https://") || url.starts_with("http://"))
        || url.len() > 2000
        || url.contains(char::is_whitespace)
    {
        return Err(unprocessable(format!("meta.{key}: expected an http:// or https:// URL, got '{}'", clip(url))));
    }
    Ok(Some(url.to_owned()))
}

/// BibTeX as given, if it looks like BibTeX: entries start with '@' and the braces balance.
fn check_bibtex(bibtex: &Option<String>) -> Result<Option<String>, Refusal> {
    let Some(b) = bibtex.as_deref().map(str::trim).filter(|b| !b.is_empty()) else { return Ok(None) };
    if b.len() > MAX_TEXT {
        return Err(unprocessable(format!("meta.bibtex: longer than {MAX_TEXT} bytes")));
    }
    if !b.starts_with('@') {
        return Err(unprocessable(format!(
            "meta.bibtex: expected BibTeX entries (@article{{...}}), got '{}'",
            clip(b)
        )));
    }
    let mut depth = 0i64;
    for (i, c) in b.char_indices() {
        depth += match c {
            '{' => 1,
            '}' => -1,
            _ => 0,
        };
        if depth < 0 {
            let line = b[..i].matches('\n').count() + 1;
            return Err(unprocessable(format!("meta.bibtex: line {line}: a '}}' closes nothing")));
        }
    }
    if depth != 0 {
        return Err(unprocessable(format!("meta.bibtex: {depth} '{{' left open at the end")));
    }
    Ok(Some(b.to_owned()))
}

fn check_seconds(what: &str, s: f64) -> Result<f64, Refusal> {
    if s.is_finite() && s >= 0.0 {
        Ok(s)
    } else {
        Err(unprocessable(format!("{what}: expected a number of seconds >= 0, got {s}")))
    }
}

/// Free text or JSON, stored as JSON text.
fn json_text(key: &str, v: &Option<serde_json::Value>) -> Result<Option<String>, Refusal> {
    let Some(v) = v.as_ref().filter(|v| !v.is_null() && v.as_str() != Some("")) else { return Ok(None) };
    let text = v.to_string();
    if text.len() > MAX_TEXT {
        return Err(unprocessable(format!("meta.{key}: longer than {MAX_TEXT} bytes")));
    }
    // JSON escapes NUL, not the bidirectional controls, which pages would show.
    if let Some(what) = crate::text::refused_char(&text) {
        return Err(unprocessable(format!("meta.{key}: contains {what}")));
    }
    Ok(Some(text))
}

/// Parses the "meta" part.
pub fn parse_meta(json: &[u8]) -> Result<Meta, Refusal> {
    serde_json::from_slice(json)
        .map_err(|e| Refusal::BadRequest(format!("the \"meta\" part is not valid metadata JSON: {e}")))
}

/// An archive's posteriors (by dataset, in suite order) and its other files (path, bytes).
type Sorted<'d> = (Vec<(&'d Dataset, Vec<u8>)>, Vec<(String, Vec<u8>)>);

/// What the archive's reader tidied, in words, for the answer.
fn notices_of(u: &archive::Unpacked) -> Vec<String> {
    let mut notices = Vec::new();
    if !u.ignored.is_empty() {
        let shown: Vec<String> = u.ignored.iter().take(3).map(|p| clip(p)).collect();
        let more = if u.ignored.len() > shown.len() { ", ..." } else { "" };
        notices.push(format!(
            "ignored {} entries that the archiver added ({}{more})",
            u.ignored.len(),
            shown.join(", ")
        ));
    }
    if let Some(folder) = &u.folder {
        notices.push(format!("read the archive's folder '{}' as its top level", clip(folder)));
    }
    notices
}

fn sort_entries<'d>(entries: Vec<archive::Entry>, suite: &str, datasets: &'d [Dataset]) -> Result<Sorted<'d>, Refusal> {
    let by_slug: BTreeMap<&str, &Dataset> = datasets.iter().map(|d| (d.slug.as_str(), d)).collect();
    let expected = || datasets.iter().map(|d| format!("{}.g2o", d.slug)).collect::<Vec<_>>().join(", ");
    let known = |slug: &str| -> Result<(), Refusal> {
        if by_slug.contains_key(slug) {
            Ok(())
        } else {
            let slug = clip(slug);
            Err(unprocessable(format!(
                "archive entry for '{slug}': suite '{suite}' has no dataset '{slug}' (it expects {})",
                expected()
            )))
        }
    };
    let mut posteriors: BTreeMap<&str, Vec<u8>> = BTreeMap::new();
    let mut files = Vec::new();
    for e in entries {
        if let Some(slug) = e.path.strip_suffix(".g2o").filter(|s| !s.contains('/')) {
            known(slug)?;
            posteriors.insert(by_slug[slug].slug.as_str(), e.content);
        } else if let Some(slug) = [".steps.csv", ".trace.csv", ".weights.csv"]
            .iter()
            .find_map(|ext| e.path.strip_suffix(ext))
            .filter(|s| !s.contains('/'))
        {
            known(slug)?;
            files.push((e.path, e.content));
        } else if let Some((folder, file)) = e.path.split_once('/')
            && let Some(slug) = folder.strip_suffix(".trace")
            && file.ends_with(".g2o")
            && !file.contains('/')
        {
            known(slug)?;
            files.push((e.path, e.content));
        } else {
            return Err(unprocessable(format!(
                "archive entry '{}': not a posterior (<dataset>.g2o), per-step timings (<dataset>.steps.csv), \
                 a trace (<dataset>.trace.csv, <dataset>.trace/<name>.g2o) or edge weights (<dataset>.weights.csv); \
                 suite '{suite}' expects {}",
                clip(&e.path),
                expected()
            )));
        }
    }
    let missing: Vec<&str> = datasets.iter().map(|d| d.slug.as_str()).filter(|s| !posteriors.contains_key(s)).collect();
    if !missing.is_empty() {
        return Err(unprocessable(format!(
            "the archive has no posterior for dataset(s) {} of suite '{suite}' (expected {})",
            missing.join(", "),
            missing.iter().map(|s| format!("{s}.g2o")).collect::<Vec<_>>().join(", ")
        )));
    }
    let posteriors = datasets.iter().filter_map(|d| posteriors.remove(d.slug.as_str()).map(|p| (d, p))).collect();
    Ok((posteriors, files))
}

/// Checks that each posterior parses and fits its problem (ids, kinds, dimension).
/// Also checks each dataset's per-step timings and convergence trace: the
/// files parse, the trace names exactly the snapshots in its folder, and every
/// snapshot fits the problem as a posterior must.
///
/// Returns a notice for each posterior written with few significant digits
/// (`evaluator::precision`): taken, and said at once, since its chi2 cannot
/// reach a minimum exactly (its page says what full precision would reach).
fn check_posteriors(
    paths: &Paths,
    posteriors: &[(&Dataset, Vec<u8>)],
    files: &[(String, Vec<u8>)],
) -> Result<Vec<String>, Refusal> {
    let mut notices = Vec::new();
    let file = |path: &str| files.iter().find(|(p, _)| p == path).map(|(_, c)| c.as_slice());
    for (d, bytes) in posteriors {
        let refuse = |e: &dyn std::fmt::Display| unprocessable(format!("dataset {}: {e}", d.slug));
        let name = format!("{}.g2o", d.slug);
        let problem = crate::parsed::problem(&paths.problem(&d.problem_file))
            .map_err(|e| Refusal::Internal(format!("reading problem {}: {e}", d.slug)))?;
        // Checks one estimate; returns the significant digits it was written with.
        let fits = |name: &str, bytes: &[u8]| {
            let estimate = read_estimate_of(name, bytes, None, problem.vertex_count()).map_err(|e| refuse(&e))?;
            check_estimate(&problem, Named { name, estimate: &estimate }).map_err(|e| refuse(&e))?;
            Ok::<_, Refusal>(mapbench_evaluator::precision::position_digits(&estimate))
        };
        let digits = fits(&name, bytes)?;
        if digits <= mapbench_evaluator::precision::FEW_DIGITS {
            notices.push(format!(
                "{name} is written with {digits} significant digits: its chi2 cannot reach a minimum exactly \
                 (its page will say what full precision would likely reach; write 17 digits, %.17g)"
            ));
        }
        let steps = format!("{}.steps.csv", d.slug);
        if let Some(b) = file(&steps) {
            timing::parse_steps(&steps, b).map_err(|e| refuse(&e))?;
        }
        // A robust method's weight per edge (evaluator::outliers): one per edge of the problem, in [0, 1].
        let weights = format!("{}.weights.csv", d.slug);
        if let Some(b) = file(&weights) {
            let edges = mapbench_evaluator::outliers::edge_count(&problem);
            mapbench_evaluator::outliers::read_weights(&weights, b, edges).map_err(|e| refuse(&e))?;
        }
        let trace = format!("{}.trace.csv", d.slug);
        let folder = format!("{}.trace/", d.slug);
        let snapshots: Vec<&str> = files.iter().filter_map(|(p, _)| p.strip_prefix(&folder)).collect();
        let Some(b) = file(&trace) else {
            if let Some(s) = snapshots.first() {
                return Err(refuse(&format!(
                    "{folder}{} is in the archive but there is no {trace} naming it",
                    clip(s)
                )));
            }
            continue;
        };
        let entries = timing::parse_trace(&trace, &d.slug, b).map_err(|e| refuse(&e))?;
        for e in &entries {
            let path = format!("{folder}{}", e.file);
            let Some(snapshot) = file(&path) else {
                return Err(refuse(&format!("{trace}:{}: names {path}, which is not in the archive", e.line)));
            };
            fits(&path, snapshot)?;
        }
        if let Some(extra) = snapshots.iter().find(|s| !entries.iter().any(|e| e.file == **s)) {
            return Err(refuse(&format!("{folder}{} is not named by {trace}", clip(extra))));
        }
    }
    Ok(notices)
}

/// Everything a submission needs besides the request.
#[derive(Debug, Clone)]
pub struct Intake {
    pub pool: Pool,
    pub paths: Paths,
    pub limits: Limits,
}

/// The uploaded "archive" part.
#[derive(Debug, Clone)]
pub struct Upload {
    pub bytes: axum::body::Bytes,
    /// Its file name, as the client sent it.
    pub file_name: Option<String>,
}

/// What is submitted (`meta.kind`): posteriors, or a module that computes them on the server.
fn kind_of(meta: &Meta) -> Result<Kind, Refusal> {
    match meta.kind.as_deref().map(str::trim) {
        None | Some("files") => Ok(Kind::Files),
        Some("code") => Ok(Kind::Code),
        Some(other) => Err(unprocessable(format!(
            "meta.kind: expected \"files\" (posteriors) or \"code\" (a WASI module), got '{}'",
            clip(other)
        ))),
    }
}

/// Refuses a kind the suite does not take, and the self-timing keys on code
/// (the server times a module).
fn check_kind(kind: Kind, meta: &Meta, suite: &db::Suite) -> Result<(), Refusal> {
    match kind {
        Kind::Files if !suite.takes_files() => Err(unprocessable(format!(
            "suite '{}' takes code submissions only (\"kind\": \"code\", a WASI module): its problems are {}",
            suite.slug,
            if suite.problems_hidden {
                "hidden, and only a module reads them, on the server"
            } else {
                "run on the server"
            }
        ))),
        Kind::Code if !suite.takes_code() => Err(unprocessable(format!(
            "suite '{}' takes posteriors only (\"kind\": \"files\"), not code submissions",
            suite.slug
        ))),
        Kind::Code
            if meta.timings.is_some() || meta.reference_seconds.is_some() || meta.reference_timings.is_some() =>
        {
            Err(unprocessable(
                "meta.timings, meta.reference_seconds, meta.reference_timings: a code submission is timed by the \
                 server; leave them out",
            ))
        }
        _ => Ok(()),
    }
}

/// Checks a code submission's module (without compiling it): the part's
/// name ends in .wasm, and it is a WASI command module.
fn check_module(upload: &Upload) -> Result<(), Refusal> {
    let name = upload.file_name.as_deref().unwrap_or_default();
    if !name.ends_with(".wasm") {
        return Err(Refusal::BadRequest(format!(
            "a code submission's \"archive\" part is the WASI module, a file ending in .wasm (got '{}')",
            clip(name)
        )));
    }
    crate::sandbox::Sandbox::check(&upload.bytes).map_err(|e| unprocessable(format!("{}: {e}", clip(name))))
}

/// A stored submission: its id, and what the upload's check tidied (an
/// archiver's own entries ignored, say), for the answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Accepted {
    pub id: i64,
    pub notices: Vec<String>,
}

/// Validates and stores a submission.
pub async fn accept(
    intake: Arc<Intake>,
    caller: &db::Caller,
    meta_json: &[u8],
    upload: Upload,
) -> Result<Accepted, Refusal> {
    let meta = parse_meta(meta_json)?;
    // The suite first: metadata for a suite that is not there is answered 404, whatever else it says.
    let mut conn = intake.pool.acquire().await?;
    let Some(suite) = db::suite_by_slug(&mut conn, &meta.suite).await? else {
        return Err(Refusal::NotFound(format!("meta.suite: there is no suite '{}'", clip(&meta.suite))));
    };
    drop(conn);
    let kind = kind_of(&meta)?;
    let method = meta.method.trim();
    if method.is_empty() || method.chars().count() > 200 {
        return Err(unprocessable("meta.method: a method name of 1 to 200 characters is required"));
    }
    let description = meta.description.clone().unwrap_or_default();
    if description.chars().count() > MAX_TEXT {
        return Err(unprocessable(format!("meta.description: longer than {MAX_TEXT} bytes")));
    }
    let (paper_url, code_url) = (check_url("paper_url", &meta.paper_url)?, check_url("code_url", &meta.code_url)?);
    let bibtex = check_bibtex(&meta.bibtex)?;
    // NUL (PostgreSQL's text holds none) and bidirectional controls: refused on either backend.
    for (key, text) in
        [("method", Some(method)), ("description", Some(description.as_str())), ("bibtex", bibtex.as_deref())]
    {
        if let Some(what) = text.and_then(crate::text::refused_char) {
            return Err(unprocessable(format!("meta.{key}: contains {what}")));
        }
    }
    check_kind(kind, &meta, &suite)?;
    if suite.problems_hidden && !caller.approved {
        return Err(awaiting_approval(&suite));
    }
    let mut conn = intake.pool.acquire().await?;
    let (datasets, set) = if suite.kind == SuiteKind::Challenge {
        let set = challenge_instances(&mut conn, &suite, caller.account_id).await?;
        let (Some(issued), Some(deadline)) = (set.issued_at, set.deadline_at) else {
            return Err(Refusal::Forbidden(format!(
                "suite '{}': your instances are still being drawn; upload once they are listed at \
                 /api/v1/suites/{}/instances",
                suite.slug, suite.slug
            )));
        };
        (set.datasets.clone(), Some((issued, deadline)))
    } else {
        (db::datasets_seen_by(&mut conn, suite.id, Some(caller.account_id)).await?, None)
    };
    drop(conn);
    if datasets.is_empty() {
        return Err(unprocessable(format!("suite '{}' has no datasets yet", suite.slug)));
    }
    // A suite generated in the background takes submissions once it is whole:
    // a submission made before would miss the datasets that came after it.
    if let Some(p) = crate::app::planned::Progress::of(&suite, &datasets)
        && !p.complete()
    {
        return Err(Refusal::Conflict(format!(
            "suite '{}' is still being generated: {} of its {} datasets are there (the workers add them in \
             the background); it takes submissions once all are",
            suite.slug, p.generated, p.planned
        )));
    }
    if hides_truth(&datasets) && !caller.approved {
        return Err(awaiting_approval(&suite));
    }
    let timings = meta.timings.clone().unwrap_or_default();
    for (slug, &s) in &timings {
        if !datasets.iter().any(|d| &d.slug == slug) {
            return Err(unprocessable(format!("meta.timings: suite '{}' has no dataset '{}'", suite.slug, clip(slug))));
        }
        check_seconds(&format!("meta.timings.{slug}"), s)?;
    }
    let reference_seconds = meta.reference_seconds.map(|s| check_seconds("meta.reference_seconds", s)).transpose()?;
    for (slug, &s) in meta.reference_timings.iter().flatten() {
        if !datasets.iter().any(|d| &d.slug == slug) {
            return Err(unprocessable(format!(
                "meta.reference_timings: suite '{}' has no dataset '{}'",
                suite.slug,
                clip(slug)
            )));
        }
        check_seconds(&format!("meta.reference_timings.{slug}"), s)?;
    }
    // Kept as given (checked): the leaderboard divides each dataset's time by its own.
    let reference_timings = match &meta.reference_timings {
        Some(t) if !t.is_empty() => Some(serde_json::to_string(t).map_err(|e| Refusal::Internal(e.to_string()))?),
        _ => None,
    };
    if upload.bytes.is_empty() {
        return Err(Refusal::BadRequest("the \"archive\" part is empty".into()));
    }
    let (posteriors, files, notices) = match kind {
        Kind::Code => {
            if upload.bytes.len() as u64 > intake.limits.max_file_bytes {
                return Err(Refusal::BadRequest(format!(
                    "the module is {} MiB, more than the largest file taken ({} MiB)",
                    upload.bytes.len() >> 20,
                    intake.limits.max_file_bytes >> 20
                )));
            }
            // Parsing a module is CPU work: off the async executor.
            let module = upload.clone();
            tokio::task::spawn_blocking(move || check_module(&module))
                .await
                .map_err(|e| Refusal::Internal(format!("module check ended abnormally: {e}")))??;
            (Vec::new(), vec![(crate::code::MODULE_FILE.to_owned(), upload.bytes.to_vec())], Vec::new())
        }
        Kind::Files => check_archive(&intake, upload.bytes, &suite.slug, &datasets).await?,
    };
    let slug_of = |id: i64| datasets.iter().find(|d| d.id == id).map(|d| d.slug.as_str()).unwrap_or_default();
    let content_sha256 = content_sha256(&posteriors, &files, slug_of);
    let new = NewSubmission {
        suite_id: suite.id,
        kind,
        token_id: caller.token_id,
        account_id: caller.account_id,
        method: method.to_owned(),
        bibtex,
        anonymous: meta.anonymous,
        publish: meta.publish,
        same_parameters: meta.same_parameters,
        quota: quota_of(&suite, &datasets),
        challenge_deadline: set.map(|(_, deadline)| deadline),
        description,
        paper_url,
        code_url,
        hardware: json_text("hardware", &meta.hardware)?,
        parameters: json_text("parameters", &meta.parameters)?,
        reference_seconds,
        reference_timings,
        content_sha256,
        allow_duplicate: meta.allow_duplicate,
        notices: (!notices.is_empty())
            .then(|| serde_json::to_string(&notices))
            .transpose()
            .map_err(|e| Refusal::Internal(e.to_string()))?,
        meta: String::from_utf8_lossy(meta_json).into_owned(),
        posteriors: posteriors.into_iter().map(|(id, p)| (id, p, timings.get(slug_of(id)).copied())).collect(),
        files,
    };
    let mut tx = db::write_tx(&intake.pool).await?;
    let inserted = db::insert_submission(&mut tx, &new).await?;
    tx.commit().await?;
    match inserted {
        db::Inserted::Stored(id) => Ok(Accepted { id, notices }),
        db::Inserted::OverQuota { next_at } => Err(over_quota(&suite, next_at)),
        db::Inserted::Closed => {
            let (issued, deadline) = set.unwrap_or_default();
            Err(closed(&suite, issued, deadline))
        }
        db::Inserted::Duplicate { submission_id } => Err(Refusal::Conflict(format!(
            "submission {submission_id} of yours on suite '{}' uploaded exactly these files: the same again would \
             take a quota place and rank twice (send \"allow_duplicate\": true in meta, or mapbench submit --force, \
             to run it again on purpose)",
            suite.slug
        ))),
        db::Inserted::AlreadyEntered { submission_id } => Err(Refusal::Forbidden(format!(
            "suite '{}' is a challenge: it takes one submission per participant, and yours is submission \
             {submission_id} (one that failed on the server's side would not count)",
            suite.slug
        ))),
    }
}

/// Unpacks an archive and checks each posterior against its problem (CPU
/// work, off the async executor); returns the posteriors by dataset id and
/// the other files.
async fn check_archive(
    intake: &Intake,
    upload: axum::body::Bytes,
    suite_slug: &str,
    datasets: &[Dataset],
) -> Result<(Vec<(i64, Vec<u8>)>, Vec<(String, Vec<u8>)>, Vec<String>), Refusal> {
    if archive::kind(&upload) == archive::Kind::Plain && datasets.len() > 1 {
        return Err(Refusal::BadRequest(format!(
            "suite '{}' has {} datasets: upload a zip or tar.gz with one <dataset>.g2o for each",
            suite_slug,
            datasets.len()
        )));
    }
    let plain_name = format!("{}.g2o", datasets[0].slug);
    let limits = intake.limits;
    let paths = intake.paths.clone();
    let suite_slug = suite_slug.to_owned();
    let datasets_for_check = datasets.to_vec();
    // Unpacking and parsing are CPU work: off the async executor.
    tokio::task::spawn_blocking(move || {
        let unpacked = archive::unpack_noted(&upload, &plain_name, &limits).map_err(|e| Refusal::BadRequest(e.0))?;
        let mut notices = notices_of(&unpacked);
        let (posteriors, files) = sort_entries(unpacked.entries, &suite_slug, &datasets_for_check)?;
        notices.extend(check_posteriors(&paths, &posteriors, &files)?);
        let posteriors: Vec<(i64, Vec<u8>)> = posteriors.into_iter().map(|(d, p)| (d.id, p)).collect();
        Ok::<_, Refusal>((posteriors, files, notices))
    })
    .await
    .map_err(|e| Refusal::Internal(format!("upload check ended abnormally: {e}")))?
}

/// The datasets a challenge participant uploads: their own instances, before their deadline.
async fn challenge_instances(
    conn: &mut db::Conn,
    suite: &db::Suite,
    account_id: AccountId,
) -> Result<crate::app::challenges::InstanceSet, Refusal> {
    let Some(set) = crate::app::challenges::set_of(conn, suite.id, account_id).await? else {
        return Err(Refusal::Forbidden(format!(
            "suite '{0}' is a challenge: get your own instances first (GET /api/v1/suites/{0}/instances), \
             then upload one <dataset>.g2o for each",
            suite.slug
        )));
    };
    if let (true, Some(issued), Some(deadline)) = (set.closed(db::now_ms()), set.issued_at, set.deadline_at) {
        return Err(closed(suite, issued, deadline));
    }
    Ok(set)
}

fn closed(suite: &db::Suite, issued_at: i64, deadline_at: i64) -> Refusal {
    Refusal::Forbidden(format!(
        "suite '{}': the deadline of your instance set passed {} min ago (it was {} hours after your set \
         was drawn); uploads are closed",
        suite.slug,
        ((db::now_ms() - deadline_at).max(0) as u64).div_ceil(60_000),
        crate::text::fmt_num((deadline_at - issued_at) as f64 / 3_600_000.0),
    ))
}

/// The refusal of an account that awaits approval (`--signup approve`) on a suite with hidden data.
fn awaiting_approval(suite: &db::Suite) -> Refusal {
    Refusal::Forbidden(format!(
        "suite '{}' has hidden data: your account awaits an admin's approval before it may submit there \
         (suites whose data is public take your submissions now)",
        suite.slug
    ))
}

/// Whether a suite has hidden truth: a dataset with a ground truth that is
/// not training. Only those limit submissions (tuning against a public truth
/// teaches nothing about a hidden one).
pub fn hides_truth(datasets: &[Dataset]) -> bool {
    datasets.iter().any(|d| d.has_truth && !d.training)
}

/// Whether a suite limits submissions: it hides a truth, or its problems
/// (then each run of a module could learn something of them).
pub fn limits_submissions(suite: &db::Suite, datasets: &[Dataset]) -> bool {
    (hides_truth(datasets) || suite.problems_hidden) && suite.quota_count > 0
}

/// The quota an account has on `suite`, if one applies.
pub fn quota_of(suite: &db::Suite, datasets: &[Dataset]) -> Option<db::Quota> {
    (limits_submissions(suite, datasets) && suite.quota_hours > 0.0)
        .then(|| db::Quota { count: suite.quota_count, window_ms: (suite.quota_hours * 3_600_000.0).round() as i64 })
}

/// The sha256 of what a submission uploads: each posterior with its
/// dataset's slug and length, and every other file with its path, in name
/// order, so that two uploads have the same hash only when they carry the
/// same bytes for the same datasets.
fn content_sha256<'d>(
    posteriors: &[(i64, Vec<u8>)],
    files: &[(String, Vec<u8>)],
    slug_of: impl Fn(i64) -> &'d str,
) -> String {
    use sha2::{Digest, Sha256};
    let mut parts: Vec<(&str, &[u8])> = posteriors.iter().map(|(id, p)| (slug_of(*id), p.as_slice())).collect();
    parts.extend(files.iter().map(|(path, c)| (path.as_str(), c.as_slice())));
    parts.sort_by(|a, b| a.0.cmp(b.0));
    let mut hash = Sha256::new();
    for (name, bytes) in parts {
        hash.update((name.len() as u64).to_le_bytes());
        hash.update(name.as_bytes());
        hash.update((bytes.len() as u64).to_le_bytes());
        hash.update(bytes);
    }
    hex::encode(hash.finalize())
}

fn over_quota(suite: &db::Suite, next_at: i64) -> Refusal {
    let wait_s = ((next_at - db::now_ms()).max(0) as u64).div_ceil(1000);
    let minutes = wait_s.div_ceil(60);
    let (h, m) = (minutes / 60, minutes % 60);
    Refusal::TooMany {
        message: format!(
            "suite '{}' takes at most {} submissions per account in {} hours, and its truth or its problems are hidden: \
             your next submission is possible in {h} h {m} min (submissions that failed on the server do not count)",
            suite.slug,
            suite.quota_count,
            crate::text::fmt_num(suite.quota_hours),
        ),
        retry_after: wait_s.max(1),
    }
}
