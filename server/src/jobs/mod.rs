//! The worker: claims jobs from the queue and runs them. CPU work (solving,
//! scoring) runs on the blocking pool, never on the async executor; a lease
//! heartbeat runs beside it. Results and the job's completion commit in one
//! transaction, so a crash at any point either leaves the job to be claimed
//! again (its lease expires) or has finished it: nothing is lost and nothing
//! is scored twice.
//!
//! This file is the runner (claim, heartbeat, retry, give up) and the helpers
//! every kind shares; each kind of job is a file: `prepare` (a dataset's
//! baselines and optimum), `score` (a submission's posteriors or module),
//! `draw` (a challenge participant's instances). A new kind is a file, a
//! variant of `queue::JobKind` with its word in `queue::KINDS`, and the arms
//! the compiler then asks for in `run_claim` and `give_up`.

mod draw;
mod online;
mod prepare;
mod score;

use std::sync::Arc;
use std::time::Duration;

use crate::db::Pool;
use crate::model::{self, Status};
use mapbench_evaluator::{Estimate, PoseGraph};
use tokio::sync::{Notify, watch};
use tracing::{error, info, warn};

use crate::code::CodeRunner;
use crate::config::Paths;
use crate::db;
use crate::db::queue::{self, Claim, Ended, JobKind, MAX_ATTEMPTS, MAX_CLAIMS};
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
    /// The worker's one CPU slot, which its two lanes share (see [`Worker::run`]).
    pub lanes: Lanes,
}

/// What a worker's two lanes share: one slot for CPU work (a job's solving or
/// scoring runs only while it holds it), and the turn to claim (see [`Worker::run`]).
#[derive(Debug, Clone)]
pub struct Lanes {
    cpu: Arc<tokio::sync::Semaphore>,
    claiming: Arc<tokio::sync::Mutex<()>>,
}

impl Default for Lanes {
    fn default() -> Self {
        Lanes { cpu: Arc::new(tokio::sync::Semaphore::new(1)), claiming: Arc::default() }
    }
}

impl Lanes {
    /// The turn to claim: one lane at a time. A lane that claims a job that
    /// runs alone keeps it until that job ends.
    async fn turn_to_claim(&self) -> tokio::sync::OwnedMutexGuard<()> {
        self.claiming.clone().lock_owned().await
    }

    /// The CPU slot; [`blocking`] takes it for the work it runs.
    async fn slot(&self) -> Result<tokio::sync::OwnedSemaphorePermit, JobError> {
        self.cpu.clone().acquire_owned().await.map_err(|_| JobError::Internal("the worker's CPU slot is closed".into()))
    }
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

    /// Runs jobs until `shutdown` turns true, in two lanes that share one CPU
    /// slot: while one lane's job holds the slot, the other claims the next job
    /// and reads its rows, so that back-to-back submissions do not wait for the
    /// database between their scorings (8 clients uploading at once: BENCHMARKS.md
    /// section 15). A worker still runs one job's CPU work at a time, as before.
    ///
    /// Some jobs run alone: no lane claims while one is in flight. Those are
    /// the long ones (a dataset to prepare, instances to draw, a suite to fill,
    /// a module to run), so that no job sits claimed here for their length
    /// while another process's worker is idle; and any job claimed before
    /// that did not end (a crash, a lost lease, a retry), so that a job that
    /// stops its worker does not take a job claimed beside it down with it
    /// (its attempts would count towards giving up). A job claimed ahead shows
    /// as running while it waits for the slot.
    pub async fn run(&self, shutdown: watch::Receiver<bool>) {
        info!(worker = %self.name, "worker started");
        tokio::join!(self.lane(shutdown.clone()), self.lane(shutdown));
        info!(worker = %self.name, "worker stopped");
    }

    async fn lane(&self, mut shutdown: watch::Receiver<bool>) {
        loop {
            if *shutdown.borrow() {
                break;
            }
            let turn = tokio::select! {
                t = self.lanes.turn_to_claim() => t,
                r = shutdown.changed() => match r {
                    Ok(()) => continue,
                    // No sender: nobody can ask for a shutdown, nor let it go on.
                    Err(_) => break,
                },
            };
            let claimed = self.claim().await;
            // A job that runs alone keeps the turn until it ends; any other lets it go now.
            let alone = matches!(claimed, Ok(Some((_, true)))).then_some(turn);
            match claimed {
                Ok(Some((claim, _))) => {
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
                    drop(alone);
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
    }

    /// Claims the next job; a submission to score is marked running in the
    /// same transaction (its status is what the submitter polls, and one
    /// write is one wait for the writers' lock, not two).
    ///
    /// With it: whether the job runs alone (see [`Worker::run`]).
    async fn claim(&self) -> Result<Option<(Claim, bool)>, sqlx::Error> {
        // A claim lost to a power loss leaves the job queued.
        let mut tx = db::rerunnable_tx(&self.pool).await?;
        let Some(claim) = queue::claim(&mut tx, &self.name, self.lease).await? else {
            tx.commit().await?;
            return Ok(None);
        };
        let long = match claim.kind {
            JobKind::ScoreSubmission(id) => {
                db::set_submission_status(&mut tx, id, Status::Running, None).await?;
                db::submission_kind(&mut tx, id).await? == Some(model::Kind::Code)
            }
            JobKind::PrepareDataset(_) | JobKind::DrawInstances(_) | JobKind::FillSuite(_) => true,
        };
        tx.commit().await?;
        let alone = long || claim.attempts > 1;
        Ok(Some((claim, alone)))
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
            JobKind::FillSuite(id) => self.fill_suite(&claim, id).await,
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
            // The suite stays short until the next start queues its fill again (`planned::resume`).
            JobKind::FillSuite(_) => {}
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
}

/// A dataset's problem, parsed once for the process (`crate::parsed`).
fn read_problem(paths: &Paths, file: &str) -> Result<Arc<PoseGraph>, JobError> {
    crate::parsed::problem(&paths.problem(file)).map_err(|e| JobError::Internal(e.to_string()))
}

/// Runs CPU work on the blocking pool once the worker's CPU slot (of its
/// `lanes`) is free; a panic there is an internal error, not a crash. The
/// slot is held by the work itself, so a job abandoned at shutdown keeps it
/// until its work ends.
async fn blocking<T: Send + 'static>(
    lanes: &Lanes,
    f: impl FnOnce() -> Result<T, JobError> + Send + 'static,
) -> Result<T, JobError> {
    let slot = lanes.slot().await?;
    let work = move || {
        let _slot = slot;
        f()
    };
    match tokio::task::spawn_blocking(work).await {
        Ok(r) => r,
        Err(e) => Err(JobError::Internal(format!("the job's task ended abnormally: {e}"))),
    }
}

/// A hidden reference, when the dataset has it, as `crate::parsed` shares it.
type Reference = Option<Arc<Estimate>>;

/// A dataset's truth and optimum, those its row says exist.
fn references_of(paths: &Paths, d: &model::Dataset) -> Result<(Reference, Reference), JobError> {
    let read = |which, present: bool| match present {
        true => read_hidden(paths, &d.slug, which).map(Some),
        false => Ok(None),
    };
    Ok((read(Hidden::Truth, d.has_truth)?, read(Hidden::Optimum, d.chi2_optimum.is_some())?))
}

/// An outlier dataset's inlier set and clean optimum, `None` for any other dataset.
fn outliers_of(paths: &Paths, d: &model::Dataset, problem: &PoseGraph) -> Result<Option<Outliers>, JobError> {
    let edges = mapbench_evaluator::outliers::edge_count(problem);
    let Some(inliers) = truth::read_inliers(paths, &d.slug, edges).map_err(|e| JobError::Internal(e.to_string()))?
    else {
        return Ok(None);
    };
    let clean =
        truth::read_shared(paths, &d.slug, Hidden::CleanOptimum).map_err(|e| JobError::Internal(e.to_string()))?;
    Ok(Some(Outliers { inliers, clean }))
}

/// What [`outliers_of`] reads.
struct Outliers {
    inliers: Vec<bool>,
    clean: Reference,
}

impl Outliers {
    fn references(&self) -> crate::scoring::OutlierReferences<'_> {
        crate::scoring::OutlierReferences { inliers: &self.inliers, clean_optimum: self.clean.as_deref() }
    }
}

/// A dataset's truth or optimum, which its row says exists. A missing file
/// (a truth dir that is not shared with this worker's machine, say) fails the
/// job, to be retried, rather than scoring without the reference.
fn read_hidden(paths: &Paths, slug: &str, which: Hidden) -> Result<Arc<Estimate>, JobError> {
    truth::read_shared(paths, slug, which)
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
        code: Arc::new(CodeRunner::new(Default::default(), Default::default())),
        lanes: Lanes::default(),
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
        let mut tx = db::write_tx(pool).await?;
        let claimed = queue::claim_job(&mut tx, &worker.name, worker.lease, job_id).await?;
        tx.commit().await?;
        if let Some(claim) = claimed {
            worker.run_claim(claim).await?;
        } else {
            tokio::time::sleep(worker.poll).await;
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::panic)]
    use super::*;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::mpsc;

    /// CPU work that runs until `release` sends, flagging when it starts.
    fn held(started: Arc<AtomicBool>, release: mpsc::Receiver<()>) -> impl FnOnce() -> Result<(), JobError> {
        move || {
            started.store(true, Ordering::SeqCst);
            release.recv().map_err(|e| JobError::Internal(e.to_string()))
        }
    }

    async fn until(flag: &AtomicBool) {
        while !flag.load(Ordering::SeqCst) {
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_workers_lanes_run_one_cpu_work_at_a_time_even_when_a_job_is_abandoned() {
        let lanes = Lanes::default();
        let (first_started, second_started) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicBool::new(false)));
        let (release_first, first_rx) = mpsc::channel();
        let (release_second, second_rx) = mpsc::channel();
        let l = lanes.clone();
        let first = tokio::spawn({
            let f = held(first_started.clone(), first_rx);
            async move { blocking(&l, f).await }
        });
        until(&first_started).await;
        // The first job is abandoned (a shutdown drops it) while its work runs: the slot stays taken.
        first.abort();
        let l = lanes.clone();
        let second = tokio::spawn({
            let f = held(second_started.clone(), second_rx);
            async move { blocking(&l, f).await }
        });
        tokio::time::sleep(Duration::from_millis(100)).await;
        assert!(!second_started.load(Ordering::SeqCst), "the second work waits for the first's to end");
        release_first.send(()).unwrap();
        until(&second_started).await;
        release_second.send(()).unwrap();
        assert!(second.await.unwrap().is_ok());
    }

    #[tokio::test]
    async fn one_lane_claims_at_a_time() {
        let lanes = Lanes::default();
        let gets_turn = |lanes: &Lanes| {
            let lanes = lanes.clone();
            async move { tokio::time::timeout(Duration::from_millis(50), lanes.turn_to_claim()).await.is_ok() }
        };
        let turn = lanes.turn_to_claim().await;
        assert!(!gets_turn(&lanes).await, "the other lane is claiming, or runs a job that runs alone");
        drop(turn);
        assert!(gets_turn(&lanes).await, "nobody claiming: a lane may claim");
    }
}
