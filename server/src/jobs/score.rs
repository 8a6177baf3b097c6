//! Scoring a submission: its uploaded posteriors, or its module run on each dataset.

use mapbench_evaluator::{Estimate, Format, Named, check_estimate, read_estimate};
use tracing::{info, warn};

use super::{JobError, Outliers, Worker, blocking, crash_point, online, outliers_of, read_problem, references_of};
use crate::code;
use crate::db;
use crate::db::queue::{self, Claim, Ended};
use crate::model::{self, Kind, Status, TimedBy};
use crate::scoring::{self, References};

impl Worker {
    pub(super) async fn score_submission(&self, claim: &Claim, submission_id: i64) -> Result<(), JobError> {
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
        // Its status is running since the claim (`Worker::claim`).
        info!(job = claim.job_id, submission = submission_id, suite = %suite.slug, "scoring submission");
        let paths = self.paths.clone();
        let thresholds = scoring::Thresholds::of(&suite);
        let scored = blocking(&self.lanes, move || {
            let mut out = Vec::new();
            for p in posteriors {
                let Some(d) = datasets.iter().find(|d| d.id == p.dataset_id) else { continue };
                let problem = read_problem(&paths, &d.problem_file)?;
                let (truth, optimum) = references_of(&paths, d)?;
                let outliers = outliers_of(&paths, d, &problem)?;
                let name = format!("{}.g2o", d.slug);
                // The submitter's faults: a posterior that does not parse or fit.
                let rejected = |e: &dyn std::fmt::Display| JobError::Rejected(format!("dataset {}: {e}", d.slug));
                let posterior: Estimate = read_estimate(&name, &p.content, None).map_err(|e| rejected(&e))?;
                check_estimate(&problem, Named { name: &name, estimate: &posterior }).map_err(|e| rejected(&e))?;
                // Past that check a failure concerns the references (hidden): the server's fault,
                // and its message is not shown to the submitter.
                let weights_file = format!("{}.weights.csv", d.slug);
                let weights = match files.iter().find(|(path, _)| *path == weights_file) {
                    Some((_, b)) => Some(
                        mapbench_evaluator::outliers::read_weights(
                            &weights_file,
                            b,
                            mapbench_evaluator::outliers::edge_count(&problem),
                        )
                        .map_err(|e| rejected(&e))?,
                    ),
                    None => None,
                };
                let refs = References {
                    truth: truth.as_deref(),
                    optimum: optimum.as_deref(),
                    thresholds,
                    outliers: outliers.as_ref().map(Outliers::references),
                };
                let against = |e: &dyn std::fmt::Display| {
                    JobError::Internal(format!("dataset {}: scoring against the references: {e}", d.slug))
                };
                let base =
                    crate::parsed::prepared(&problem, truth.as_ref(), optimum.as_ref()).map_err(|e| against(&e))?;
                let s =
                    scoring::score_on(&problem, &base, &name, &posterior, refs, weights.as_deref()).map_err(|e| {
                        match e {
                            // All of the posterior's points in one place: no alignment, the upload's fault.
                            mapbench_evaluator::EvalError::DegenerateAlignment(_) => rejected(&e),
                            _ => against(&e),
                        }
                    })?;
                let extras = scoring::extras(&problem, &base, d.id, &d.slug, &files, refs).map_err(|e| match e {
                    mapbench_evaluator::EvalError::Mismatch(_) => rejected(&e),
                    _ => JobError::Internal(format!("dataset {}: scoring a trace against the references: {e}", d.slug)),
                })?;
                out.push((d.id, s, p.reported_seconds, extras));
            }
            Ok(out)
        })
        .await?;
        crash_point("scored");
        // Scores lost to a power loss are scored again (their job is still running on its lease).
        let mut tx = db::rerunnable_tx(&self.pool).await?;
        // The lease first: a job taken back (a suite's re-run) may be scored by another
        // worker by now, whose rows these would collide with.
        if !queue::complete(&mut tx, claim, Ended::Done).await? {
            warn!(job = claim.job_id, "lease lost before commit: results dropped");
            return Ok(());
        }
        for (dataset_id, s, seconds, extras) in scored {
            db::insert_trace(&mut tx, submission_id, &extras.trace).await?;
            if let Some(steps) = &extras.steps {
                db::insert_step_timing(&mut tx, submission_id, steps).await?;
            }
            db::insert_evaluation(&mut tx, &s.evaluation(submission_id, dataset_id, seconds, TimedBy::Submitter))
                .await?;
        }
        db::set_submission_status(&mut tx, submission_id, Status::Done, None).await?;
        tx.commit().await?;
        info!(job = claim.job_id, submission = submission_id, "submission scored");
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
        info!(job = claim.job_id, submission = submission_id, suite = %suite.slug, "running a code submission");
        let (runner, paths, job) = (self.code.clone(), self.paths.clone(), claim.job_id);
        let (thresholds, hidden, is_online) = (scoring::Thresholds::of(suite), suite.problems_hidden, suite.online);
        let runs = blocking(&self.lanes, move || {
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
                let outliers = outliers_of(&paths, d, &problem)?;
                let refs = References {
                    truth: truth.as_deref(),
                    optimum: optimum.as_deref(),
                    thresholds,
                    outliers: outliers.as_ref().map(Outliers::references),
                };
                let name = format!("{}.g2o", d.slug);
                if is_online {
                    let run = runner.run_online(&module, &problem, &d.slug, hidden).map_err(JobError::Internal)?;
                    // The reference right after it, on this worker: what its step times divide by.
                    // A host error (a child process that died) is tried again with the job.
                    let reference = online::batch_timing(&runner, &problem, &d.slug).map_err(JobError::Internal)?;
                    let r = online::score(run, &problem, d.id, &name, refs, reference.as_ref(), hidden);
                    match &r.scored {
                        Err(e) => info!(job, dataset = %d.slug, seconds = r.seconds, "online module failed: {e}"),
                        Ok(_) => info!(job, dataset = %d.slug, seconds = r.seconds, "online module ran"),
                    }
                    out.push((d.id, Ran::Online(r)));
                    continue;
                }
                let mut outcome = runner.run(&module, &problem, bytes, &d.slug, hidden).map_err(JobError::Internal)?;
                let mut scored = None;
                if let Ok((estimate, _)) = &outcome.posterior {
                    match scoring::score(&problem, &name, estimate, refs, None) {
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
                out.push((d.id, Ran::Batch(outcome, scored)));
            }
            Ok(out)
        })
        .await?;
        crash_point("scored");
        let total = runs.len();
        // Lost to a power loss, the module runs again (its times measured anew).
        let mut tx = db::rerunnable_tx(&self.pool).await?;
        // The lease first, as for uploaded posteriors.
        if !queue::complete(&mut tx, claim, Ended::Done).await? {
            warn!(job = claim.job_id, "lease lost before commit: results dropped");
            return Ok(());
        }
        // A run again (a re-run) replaces every earlier result of the module.
        db::delete_posteriors(&mut tx, submission_id).await?;
        let mut failed = 0;
        for (dataset_id, ran) in runs {
            let (outcome, scored) = match ran {
                Ran::Online(r) => {
                    failed += usize::from(r.scored.is_err());
                    online::store(&mut tx, submission_id, dataset_id, &r).await?;
                    continue;
                }
                Ran::Batch(outcome, scored) => (outcome, scored),
            };
            db::clear_scores(&mut tx, submission_id, dataset_id).await?;
            let error = outcome.posterior.as_ref().err().cloned();
            failed += usize::from(error.is_some());
            let run = db::CodeRun { submission_id, dataset_id, seconds: outcome.seconds, error, log: outcome.log };
            db::insert_code_run(&mut tx, &run).await?;
            if let (Ok((_, posterior)), Some(s)) = (&outcome.posterior, scored) {
                db::insert_posterior(&mut tx, submission_id, dataset_id, posterior, Some(outcome.seconds)).await?;
                let row = s.sandbox_evaluation(submission_id, dataset_id, Some(outcome.seconds), outcome.sandbox);
                db::insert_evaluation(&mut tx, &row).await?;
            }
        }
        let summary = (failed > 0).then(|| format!("the module failed on {failed} of {total} datasets (see each run)"));
        db::set_submission_status(&mut tx, submission_id, Status::Done, summary.as_deref()).await?;
        tx.commit().await?;
        info!(job = claim.job_id, submission = submission_id, failed, "code submission scored");
        Ok(())
    }
}

/// A module's run on one dataset: the whole problem at once, or online.
enum Ran {
    Batch(code::Outcome, Option<scoring::Scored>),
    Online(online::OnlineResult),
}
