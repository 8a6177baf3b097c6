//! The worker: claims jobs from the queue and runs them. CPU work (solving,
//! scoring) runs on the blocking pool, never on the async executor; a lease
//! heartbeat runs beside it. Results and the job's completion commit in one
//! transaction, so a crash at any point either leaves the job to be claimed
//! again (its lease expires) or has finished it: nothing is lost and nothing
//! is scored twice.

use std::sync::Arc;
use std::time::Duration;

use crate::db::Pool;
use crate::model::{self, Kind, Status, TimedBy};
use mapbench_evaluator::{Estimate, Format, Named, PoseGraph, check_estimate, read_estimate};
use tokio::sync::{Notify, watch};
use tracing::{error, info, warn};

use crate::code::{self, CodeRunner};
use crate::config::Paths;
use crate::db;
use crate::db::queue::{self, Claim, Ended, JobKind, MAX_ATTEMPTS, MAX_CLAIMS};
use crate::scoring::{self, References};
use crate::truth::{self, Hidden};

/// A worker's settings and handles.
#[derive(Debug, Clone)]
pub struct Worker {
    pub pool: Pool,
    pub paths: Paths,
    /// Names this worker in leases and logs.
    pub name: String,
    pub lease: Duration,
    /// How often an idle worker looks for work enqueued by other processes.
    pub poll: Duration,
    /// Woken when this process enqueues work.
    pub wake: Arc<Notify>,
    /// Each reference solver stops after this long.
    pub solver_time_limit: Option<Duration>,
    /// Runs modules: code submissions, and the reference solver's WASI row.
    pub code: Arc<CodeRunner>,
}

/// Why a job did not complete.
enum JobError {
    /// The input's fault (a submission that cannot be scored): the job ends, the submission fails with this message.
    Rejected(String),
    /// The server's fault: the job is tried again later.
    Internal(String),
}

impl From<sqlx::Error> for JobError {
    fn from(e: sqlx::Error) -> Self {
        JobError::Internal(format!("database: {e}"))
    }
}

/// A test hook: with MAPBENCH_CRASH_AT set to `claimed` or `scored`, the
/// process aborts at that point of every job (the tests crash a real worker
/// mid-job and check that the job is neither lost nor scored twice).
fn crash_point(point: &str) {
    if std::env::var("MAPBENCH_CRASH_AT").is_ok_and(|p| p == point) {
        eprintln!("mapbench: MAPBENCH_CRASH_AT={point}: aborting");
        std::process::abort();
    }
}

impl Worker {
    /// A worker name unique to this process.
    pub fn default_name() -> String {
        format!("worker-{}-{:08x}", std::process::id(), getrandom::u32().unwrap_or(0))
    }

    /// Runs jobs until `shutdown` turns true.
    pub async fn run(&self, mut shutdown: watch::Receiver<bool>) {
        info!(worker = %self.name, "worker started");
        loop {
            if *shutdown.borrow() {
                break;
            }
            match queue::claim(&self.pool, &self.name, self.lease).await {
                Ok(Some(claim)) => {
                    // A shutdown gives the job back (not counted as an attempt)
                    // rather than leaving it to its lease.
                    tokio::select! {
                        r = self.run_claim(claim.clone()) => {
                            if let Err(e) = r {
                                error!(worker = %self.name, "worker: {e}");
                            }
                        }
                        _ = shutdown.changed() => {
                            match queue::release(&self.pool, &claim).await {
                                Ok(()) => info!(job = claim.job_id, "shutting down: job given back to the queue"),
                                Err(e) => warn!(job = claim.job_id, "shutting down: could not give the job back: {e}"),
                            }
                            break;
                        }
                    }
                    continue;
                }
                Ok(None) => {}
                Err(e) => error!(worker = %self.name, "worker: {e}"),
            }
            tokio::select! {
                _ = self.wake.notified() => {}
                _ = tokio::time::sleep(self.poll) => {}
                _ = shutdown.changed() => {}
            }
        }
        info!(worker = %self.name, "worker stopped");
    }

    /// Runs a claimed job to its end (done, failed, or given back for a retry).
    pub async fn run_claim(&self, claim: Claim) -> Result<(), sqlx::Error> {
        if claim.attempts > MAX_CLAIMS {
            warn!(job = claim.job_id, attempts = claim.attempts, "job: giving up after repeated crashes");
            return self.give_up(&claim, "it stopped its worker every time").await;
        }
        crash_point("claimed");
        let heartbeat = self.heartbeat(claim.clone());
        let result = match claim.kind {
            JobKind::PrepareDataset(id) => self.prepare_dataset(&claim, id).await,
            JobKind::ScoreSubmission(id) => self.score_submission(&claim, id).await,
            JobKind::DrawInstances(id) => self.draw_instances(&claim, id).await,
        };
        heartbeat.abort();
        match result {
            Ok(()) => Ok(()),
            Err(JobError::Rejected(msg)) => {
                let JobKind::ScoreSubmission(id) = claim.kind else { return self.give_up(&claim, &msg).await };
                info!(job = claim.job_id, submission = id, "submission failed: {msg}");
                let mut tx = db::write_tx(&self.pool).await?;
                if queue::complete(&mut tx, &claim, Ended::Failed(&msg)).await? {
                    db::set_submission_status(&mut tx, id, Status::Failed, Some(&msg)).await?;
                    tx.commit().await?;
                }
                Ok(())
            }
            Err(JobError::Internal(msg)) => {
                if claim.attempts >= MAX_ATTEMPTS {
                    error!(job = claim.job_id, "job failed {} times, giving up: {msg}", claim.attempts);
                    self.give_up(&claim, &msg).await
                } else {
                    warn!(job = claim.job_id, attempt = claim.attempts, "job failed, will retry: {msg}");
                    queue::retry_later(&self.pool, &claim, &msg).await
                }
            }
        }
    }

    /// Ends a job the server could not run. The subject is marked so that
    /// nothing waits on it forever; the message a submitter sees says that the
    /// fault was the server's, not which internal error it was.
    async fn give_up(&self, claim: &Claim, internal: &str) -> Result<(), sqlx::Error> {
        let mut tx = db::write_tx(&self.pool).await?;
        if !queue::complete(&mut tx, claim, Ended::Failed(internal)).await? {
            return Ok(());
        }
        match claim.kind {
            JobKind::ScoreSubmission(id) => {
                let msg = "the server could not score this submission (an internal error, not a fault of the \
                           upload); it does not count against any limit";
                db::set_submission_status(&mut tx, id, Status::Failed, Some(msg)).await?;
            }
            JobKind::PrepareDataset(id) => {
                db::mark_dataset_ready(&mut tx, id, None, Some("the optimum could not be computed")).await?;
            }
            JobKind::DrawInstances(id) => {
                let msg = "the server could not draw these instances (an internal error); ask the host";
                db::finish_challenge_set(&mut tx, id, None, None, Some(msg)).await?;
            }
        }
        tx.commit().await
    }

    fn heartbeat(&self, claim: Claim) -> tokio::task::JoinHandle<()> {
        let pool = self.pool.clone();
        let lease = self.lease;
        tokio::spawn(async move {
            loop {
                tokio::time::sleep(lease / 3).await;
                match queue::renew(&pool, &claim, lease).await {
                    Ok(true) => {}
                    Ok(false) => {
                        warn!(job = claim.job_id, "lease lost: the job's results will not be committed");
                        return;
                    }
                    Err(e) => warn!(job = claim.job_id, "lease renewal failed: {e}"),
                }
            }
        })
    }

    async fn prepare_dataset(&self, claim: &Claim, dataset_id: i64) -> Result<(), JobError> {
        let mut conn = self.pool.acquire().await?;
        let dataset = db::dataset_by_id(&mut conn, dataset_id).await?;
        let suite = db::suite_by_id(&mut conn, dataset.suite_id).await?;
        drop(conn);
        info!(job = claim.job_id, dataset = %dataset.slug, "preparing dataset: baselines and optimum");
        let paths = self.paths.clone();
        let (slug, file) = (dataset.slug.clone(), dataset.problem_file.clone());
        let time_limit = self.solver_time_limit;
        let epsilon = suite.solved_epsilon;
        let job = claim.job_id;
        let has_truth = dataset.has_truth;
        let runner = suite.takes_code().then(|| self.code.clone());
        let (prepared, wasi) = blocking(move || {
            let problem = read_problem(&paths, &file)?;
            truth::remove(&paths, &slug, Hidden::Optimum)
                .map_err(|e| JobError::Internal(format!("removing an old optimum: {}", e.kind())))?;
            let truth = match has_truth {
                true => Some(read_hidden(&paths, &slug, Hidden::Truth)?),
                false => None,
            };
            let prepared = scoring::prepare(&problem, truth.as_ref(), epsilon, time_limit, |step| {
                info!(job, dataset = %slug, "preparing: {step}");
            })
            .map_err(|e| JobError::Internal(e.to_string()))?;
            if let Some(o) = &prepared.optimum {
                truth::write(&paths, &slug, Hidden::Optimum, &o.estimate)
                    .map_err(|e| JobError::Internal(format!("writing the optimum: {}", e.kind())))?;
            }
            // A suite that takes code also gets the reference solver run as a module, in the sandbox.
            let wasi = match runner {
                None => None,
                Some(runner) => {
                    info!(job, dataset = %slug, "preparing: {}", code::WASI_BASELINE_KEY);
                    let refs = References {
                        truth: truth.as_ref(),
                        optimum: prepared.optimum.as_ref().map(|o| &o.estimate),
                        solved_epsilon: epsilon,
                    };
                    wasi_baseline(&runner, &paths, &file, &problem, &slug, refs)
                }
            };
            Ok((prepared, wasi))
        })
        .await?;
        crash_point("scored");
        let mut tx = db::write_tx(&self.pool).await?;
        for b in &prepared.baselines {
            let (key, name) = (b.baseline.key(), b.baseline.method_name());
            let submission_id = db::baseline_submission(&mut tx, dataset.suite_id, key, name).await?;
            // A dataset prepared again (a suite re-run) replaces its baselines' scores.
            db::clear_scores(&mut tx, submission_id, dataset_id).await?;
            db::insert_posterior(&mut tx, submission_id, dataset_id, b.posterior.as_bytes(), Some(b.seconds)).await?;
            let row = b.scored.clone().evaluation(submission_id, dataset_id, Some(b.seconds), TimedBy::Server);
            db::insert_evaluation(&mut tx, &row).await?;
            if let Some(report) = &b.report {
                db::insert_trace(&mut tx, submission_id, &scoring::solver_trace(dataset_id, report)).await?;
            }
        }
        if suite.takes_code() {
            // Cleared even when the run failed: an old score was against the old optimum.
            let submission_id =
                db::baseline_submission(&mut tx, dataset.suite_id, code::WASI_BASELINE_KEY, code::WASI_BASELINE_NAME)
                    .await?;
            db::clear_scores(&mut tx, submission_id, dataset_id).await?;
            if let Some(w) = &wasi {
                db::insert_posterior(&mut tx, submission_id, dataset_id, &w.posterior, Some(w.seconds)).await?;
                let row = w.scored.clone().evaluation(submission_id, dataset_id, Some(w.seconds), TimedBy::Sandbox);
                db::insert_evaluation(&mut tx, &row).await?;
                let run =
                    db::CodeRun { submission_id, dataset_id, seconds: w.seconds, error: None, log: w.log.clone() };
                db::insert_code_run(&mut tx, &run).await?;
            }
        }
        let chi2_optimum = prepared.optimum.as_ref().map(|o| o.chi2);
        let error = prepared.optimum.is_none().then_some("no solver reached a finite chi2");
        db::mark_dataset_ready(&mut tx, dataset_id, chi2_optimum, error).await?;
        if queue::complete(&mut tx, claim, Ended::Done).await? {
            tx.commit().await?;
            info!(
                job = claim.job_id,
                dataset = %dataset.slug,
                chi2_optimum = chi2_optimum.unwrap_or(f64::NAN),
                found_by = prepared.optimum.as_ref().map_or("none", |o| o.found_by.as_str()),
                "dataset ready"
            );
        } else {
            warn!(job = claim.job_id, "lease lost before commit: results dropped");
        }
        Ok(())
    }

    /// Draws a challenge participant's instances (the worker writes their truth).
    async fn draw_instances(&self, claim: &Claim, set_id: i64) -> Result<(), JobError> {
        info!(job = claim.job_id, set = set_id, "drawing a participant's challenge instances");
        match crate::challenges::draw(&self.pool, &self.paths, claim, set_id).await {
            Ok(true) => {
                info!(job = claim.job_id, set = set_id, "instances drawn: their preparation is queued");
                Ok(())
            }
            Ok(false) => {
                warn!(job = claim.job_id, "lease lost before commit: the instances were not stored");
                Ok(())
            }
            Err(e) => Err(JobError::Internal(format!("drawing instances: {e:#}"))),
        }
    }

    async fn score_submission(&self, claim: &Claim, submission_id: i64) -> Result<(), JobError> {
        let mut conn = self.pool.acquire().await?;
        let Some(submission) = db::submission(&mut conn, submission_id).await? else {
            return Err(JobError::Internal(format!("submission {submission_id} does not exist")));
        };
        let suite = db::suite_by_id(&mut conn, submission.suite_id).await?;
        let datasets = db::datasets_of_suite(&mut conn, suite.id).await?;
        let posteriors = db::posteriors(&mut conn, submission_id).await?;
        let files = db::submission_files(&mut conn, submission_id).await?;
        drop(conn);
        if submission.kind == Kind::Code {
            return self.score_code(claim, &submission, &suite, datasets, files).await;
        }
        // A write to submissions takes the writers' lock, as every such write does.
        let mut tx = db::write_tx(&self.pool).await?;
        db::set_submission_status(&mut tx, submission_id, Status::Running, None).await?;
        tx.commit().await?;
        info!(job = claim.job_id, submission = submission_id, suite = %suite.slug, "scoring submission");
        let paths = self.paths.clone();
        let epsilon = suite.solved_epsilon;
        let scored = blocking(move || {
            let mut out = Vec::new();
            for p in posteriors {
                let Some(d) = datasets.iter().find(|d| d.id == p.dataset_id) else { continue };
                let problem = read_problem(&paths, &d.problem_file)?;
                let (truth, optimum) = references_of(&paths, d)?;
                let name = format!("{}.g2o", d.slug);
                // The submitter's faults: a posterior that does not parse or fit.
                let rejected = |e: &dyn std::fmt::Display| JobError::Rejected(format!("dataset {}: {e}", d.slug));
                let posterior: Estimate = read_estimate(&name, &p.content, None).map_err(|e| rejected(&e))?;
                check_estimate(&problem, Named { name: &name, estimate: &posterior }).map_err(|e| rejected(&e))?;
                // Past that check a failure concerns the references (hidden): the server's fault,
                // and its message is not shown to the submitter.
                let refs = References { truth: truth.as_ref(), optimum: optimum.as_ref(), solved_epsilon: epsilon };
                let s = scoring::score(&problem, &name, &posterior, refs).map_err(|e| match e {
                    // All of the posterior's points in one place: no alignment, the upload's fault.
                    mapbench_evaluator::EvalError::DegenerateAlignment(_) => rejected(&e),
                    _ => JobError::Internal(format!("dataset {}: scoring against the references: {e}", d.slug)),
                })?;
                let extras = scoring::extras(&problem, d.id, &d.slug, &files, refs).map_err(|e| match e {
                    mapbench_evaluator::EvalError::Mismatch(_) => rejected(&e),
                    _ => JobError::Internal(format!("dataset {}: scoring a trace against the references: {e}", d.slug)),
                })?;
                out.push((d.id, s, p.reported_seconds, extras));
            }
            Ok(out)
        })
        .await?;
        crash_point("scored");
        let mut tx = db::write_tx(&self.pool).await?;
        for (dataset_id, s, seconds, extras) in scored {
            db::insert_trace(&mut tx, submission_id, &extras.trace).await?;
            if let Some(steps) = &extras.steps {
                db::insert_step_timing(&mut tx, submission_id, steps).await?;
            }
            db::insert_evaluation(&mut tx, &s.evaluation(submission_id, dataset_id, seconds, TimedBy::Submitter))
                .await?;
        }
        db::set_submission_status(&mut tx, submission_id, Status::Done, None).await?;
        if queue::complete(&mut tx, claim, Ended::Done).await? {
            tx.commit().await?;
            info!(job = claim.job_id, submission = submission_id, "submission scored");
        } else {
            warn!(job = claim.job_id, "lease lost before commit: results dropped");
        }
        Ok(())
    }

    /// Runs a code submission's module on each of the suite's datasets, in
    /// the sandbox, and scores what it printed. Where the module fails (a
    /// trap, a limit, an exit status, output that is no posterior of the
    /// problem) the dataset gets that failure and the next one is run; the
    /// submission is done either way (a module's failures are its own, so
    /// they count against the quota), and ranked when every dataset scored.
    async fn score_code(
        &self,
        claim: &Claim,
        submission: &model::Submission,
        suite: &db::Suite,
        datasets: Vec<model::Dataset>,
        files: Vec<(String, Vec<u8>)>,
    ) -> Result<(), JobError> {
        let submission_id = submission.id;
        let Some((_, module)) = files.into_iter().find(|(p, _)| p == code::MODULE_FILE) else {
            return Err(JobError::Internal(format!("submission {submission_id}: its module is not stored")));
        };
        let mut tx = db::write_tx(&self.pool).await?;
        db::set_submission_status(&mut tx, submission_id, Status::Running, None).await?;
        tx.commit().await?;
        info!(job = claim.job_id, submission = submission_id, suite = %suite.slug, "running a code submission");
        let (runner, paths, job) = (self.code.clone(), self.paths.clone(), claim.job_id);
        let (epsilon, hidden) = (suite.solved_epsilon, suite.problems_hidden);
        let runs = blocking(move || {
            let module = match runner.compile(&module).map_err(JobError::Internal)? {
                Ok(m) => m,
                Err(e) => return Err(JobError::Rejected(format!("the module cannot run: {e}"))),
            };
            let mut out = Vec::new();
            for d in &datasets {
                let bytes = std::fs::read(paths.problem(&d.problem_file)).map_err(|e| {
                    JobError::Internal(format!("dataset {}: reading its problem: {}", d.slug, e.kind()))
                })?;
                let problem = mapbench_evaluator::read_problem(&d.problem_file, &bytes, Some(Format::G2o))
                    .map_err(|e| JobError::Internal(e.to_string()))?;
                let (truth, optimum) = references_of(&paths, d)?;
                let mut outcome = runner.run(&module, &problem, bytes, &d.slug, hidden).map_err(JobError::Internal)?;
                let refs = References { truth: truth.as_ref(), optimum: optimum.as_ref(), solved_epsilon: epsilon };
                let name = format!("{}.g2o", d.slug);
                let mut scored = None;
                if let Ok((estimate, _)) = &outcome.posterior {
                    match scoring::score(&problem, &name, estimate, refs) {
                        Ok(s) => scored = Some(s),
                        // A posterior that fits but cannot be scored (all its points in
                        // one place: no alignment) is the module's failure, not the server's.
                        Err(e) => {
                            outcome.posterior = Err(match hidden {
                                false => format!("its posterior cannot be scored: {e}"),
                                true => "its posterior cannot be scored (no rigid alignment to the references)".into(),
                            })
                        }
                    }
                }
                match &outcome.posterior {
                    Err(e) => info!(job, dataset = %d.slug, seconds = outcome.seconds, "module failed: {e}"),
                    Ok(_) => info!(job, dataset = %d.slug, seconds = outcome.seconds, "module ran"),
                }
                out.push((d.id, outcome, scored));
            }
            Ok(out)
        })
        .await?;
        crash_point("scored");
        let total = runs.len();
        let mut tx = db::write_tx(&self.pool).await?;
        // A run again (a re-run) replaces every earlier result of the module.
        db::delete_posteriors(&mut tx, submission_id).await?;
        let mut failed = 0;
        for (dataset_id, outcome, scored) in runs {
            db::clear_scores(&mut tx, submission_id, dataset_id).await?;
            let error = outcome.posterior.as_ref().err().cloned();
            failed += usize::from(error.is_some());
            let run = db::CodeRun { submission_id, dataset_id, seconds: outcome.seconds, error, log: outcome.log };
            db::insert_code_run(&mut tx, &run).await?;
            if let (Ok((_, posterior)), Some(s)) = (&outcome.posterior, scored) {
                db::insert_posterior(&mut tx, submission_id, dataset_id, posterior, Some(outcome.seconds)).await?;
                let row = s.evaluation(submission_id, dataset_id, Some(outcome.seconds), TimedBy::Sandbox);
                db::insert_evaluation(&mut tx, &row).await?;
            }
        }
        let summary = (failed > 0).then(|| format!("the module failed on {failed} of {total} datasets (see each run)"));
        db::set_submission_status(&mut tx, submission_id, Status::Done, summary.as_deref()).await?;
        if queue::complete(&mut tx, claim, Ended::Done).await? {
            tx.commit().await?;
            info!(job = claim.job_id, submission = submission_id, failed, "code submission scored");
        } else {
            warn!(job = claim.job_id, "lease lost before commit: results dropped");
        }
        Ok(())
    }
}

/// The reference solver's WASI row on one dataset, scored like a baseline.
#[derive(Debug)]
struct WasiBaseline {
    posterior: Vec<u8>,
    seconds: f64,
    log: String,
    scored: scoring::Scored,
}

/// Runs the embedded reference module on a problem. A server that cannot
/// (built without it, or the run failed) logs why and shows no such row.
fn wasi_baseline(
    runner: &CodeRunner,
    paths: &Paths,
    file: &str,
    problem: &PoseGraph,
    slug: &str,
    refs: References<'_>,
) -> Option<WasiBaseline> {
    let attempt = || -> Result<WasiBaseline, String> {
        let module = runner.reference()?;
        let bytes = std::fs::read(paths.problem(file)).map_err(|e| format!("reading the problem: {}", e.kind()))?;
        let outcome = runner.run(module, problem, bytes, slug, false)?;
        let (estimate, posterior) = outcome.posterior?;
        let scored = scoring::score(problem, code::WASI_BASELINE_KEY, &estimate, refs).map_err(|e| e.to_string())?;
        Ok(WasiBaseline { posterior, seconds: outcome.seconds, log: outcome.log, scored })
    };
    attempt().map_err(|e| warn!(dataset = %slug, "no {} row: {e}", code::WASI_BASELINE_KEY)).ok()
}

fn read_problem(paths: &Paths, file: &str) -> Result<PoseGraph, JobError> {
    crate::files::read_problem(&paths.problem(file), Some(Format::G2o)).map_err(|e| JobError::Internal(e.to_string()))
}

/// Runs CPU work on the blocking pool; a panic there is an internal error, not a crash.
async fn blocking<T: Send + 'static>(f: impl FnOnce() -> Result<T, JobError> + Send + 'static) -> Result<T, JobError> {
    match tokio::task::spawn_blocking(f).await {
        Ok(r) => r,
        Err(e) => Err(JobError::Internal(format!("the job's task ended abnormally: {e}"))),
    }
}

/// A dataset's truth and optimum, those its row says exist.
fn references_of(paths: &Paths, d: &model::Dataset) -> Result<(Option<Estimate>, Option<Estimate>), JobError> {
    let read = |which, present: bool| match present {
        true => read_hidden(paths, &d.slug, which).map(Some),
        false => Ok(None),
    };
    Ok((read(Hidden::Truth, d.has_truth)?, read(Hidden::Optimum, d.chi2_optimum.is_some())?))
}

/// A dataset's truth or optimum, which its row says exists. A missing file
/// (a truth dir that is not shared with this worker's machine, say) fails the
/// job, to be retried, rather than scoring without the reference.
fn read_hidden(paths: &Paths, slug: &str, which: Hidden) -> Result<Estimate, JobError> {
    truth::read(paths, slug, which)
        .map_err(|e| JobError::Internal(e.to_string()))?
        .ok_or_else(|| JobError::Internal(format!("dataset {slug}: its {which:?} is missing under the truth dir")))
}

/// Runs the dataset's preparation job here, or waits for the worker that claimed it.
pub async fn prepare_here(pool: &Pool, paths: &Paths, dataset_id: i64) -> anyhow::Result<()> {
    let worker = Worker {
        pool: pool.clone(),
        paths: paths.clone(),
        name: Worker::default_name(),
        lease: Duration::from_secs(60),
        poll: Duration::from_millis(500),
        wake: Default::default(),
        solver_time_limit: Some(Duration::from_secs(600)),
        code: Arc::new(CodeRunner::new(Default::default())),
    };
    loop {
        let Some((job_id, state)) = queue::prepare_job_state(pool, dataset_id).await? else {
            anyhow::bail!("dataset {dataset_id} has no preparation job");
        };
        match state {
            Status::Done => return Ok(()),
            Status::Failed => anyhow::bail!("preparing the dataset failed (see the log)"),
            Status::Queued | Status::Running => {}
        }
        if let Some(claim) = queue::claim_job(pool, &worker.name, worker.lease, job_id).await? {
            worker.run_claim(claim).await?;
        } else {
            tokio::time::sleep(worker.poll).await;
        }
    }
}
