//! Online runs (ONLINE.md), shared by the two kinds of job that make them:
//! scoring a module submitted to an online suite, and preparing an online
//! dataset's reference rows. Each run is scored (its posterior, every
//! checkpoint, every step's time) with its times divided by
//! `incremental-batch`'s, run beside it on the same worker.

use mapbench_evaluator::PoseGraph;
use mapbench_evaluator::timing::{StepTiming, step_timing};
use tracing::{info, warn};

use super::JobError;
use crate::code::{CodeRunner, OnlineOutcome, OnlineReference};
use crate::db;
use crate::sandbox::Program;
use crate::scoring::{self, Extras, References, Scored};

/// One online run on one dataset, scored and ready to store.
#[derive(Debug)]
pub(super) struct OnlineResult {
    /// Wall seconds of the whole run (the code run's), and its log.
    pub seconds: f64,
    pub log: String,
    /// The posterior as the server writes it with its scores, or why there is none.
    pub scored: Result<(Vec<u8>, Scored, Extras), String>,
    /// The version of the sandbox that timed it.
    pub sandbox: &'static str,
}

impl OnlineResult {
    /// The sum of the steps' times: the run's seconds on the board.
    fn step_seconds(&self) -> Option<f64> {
        match &self.scored {
            Ok((_, _, extras)) => extras.steps.as_ref().map(|s| s.total_seconds),
            Err(_) => None,
        }
    }
}

/// Scores an online run on `problem`, its times divided by `reference`'s.
pub(super) fn score(
    run: OnlineOutcome,
    problem: &PoseGraph,
    dataset_id: i64,
    name: &str,
    refs: References<'_>,
    reference: Option<&StepTiming>,
    hidden: bool,
) -> OnlineResult {
    let OnlineOutcome { seconds, step_seconds, checkpoints, log, posterior, sandbox } = run;
    let scored = posterior.and_then(|(estimate, written)| {
        let own = step_timing(&step_seconds).ok_or_else(|| "the problem has no steps".to_owned())?;
        let unscorable = |e: mapbench_evaluator::EvalError| match hidden {
            false => format!("its estimate cannot be scored: {e}"),
            true => "its estimate cannot be scored (no rigid alignment to the references)".to_owned(),
        };
        let s = scoring::score(problem, name, &estimate, refs, None).map_err(unscorable)?;
        let extras = scoring::online_extras(dataset_id, &step_seconds, &checkpoints, refs).map_err(unscorable)?;
        Ok((written, s.with_steps(&own, reference), extras))
    });
    OnlineResult { seconds, log, scored, sandbox }
}

/// Runs an online reference on a problem; `Ok(None)` (with a warning) when
/// it cannot (a binary built without it, or its run failed: the server's
/// module, so the server's fault, logged and shown as no row). `Err`: the
/// sandbox could not run it (a child process that died, say), which may
/// pass: the caller decides whether to try again.
pub(super) fn reference_run(
    runner: &CodeRunner,
    which: OnlineReference,
    problem: &PoseGraph,
    slug: &str,
) -> Result<Option<OnlineOutcome>, String> {
    let no_row = |e: &str| warn!(dataset = %slug, "no {} row: {e}", which.key());
    let module: &Program = match runner.online_reference(which) {
        Ok(m) => m,
        Err(e) => {
            no_row(&e);
            return Ok(None);
        }
    };
    let run = runner.run_online(module, problem, slug, false)?;
    Ok(match &run.posterior {
        Ok(_) => Some(run),
        Err(e) => {
            no_row(e);
            None
        }
    })
}

/// The step times of `incremental-batch` on `problem`, run now: what an
/// online run's are divided by (`Err` as for [`reference_run`]).
pub(super) fn batch_timing(runner: &CodeRunner, problem: &PoseGraph, slug: &str) -> Result<Option<StepTiming>, String> {
    Ok(reference_run(runner, OnlineReference::Batch, problem, slug)?.and_then(|run| step_timing(&run.step_seconds)))
}

/// The references that run on a problem of `vertices`: all but the naive
/// one above the host's size.
pub(super) fn references_for(runner: &CodeRunner, vertices: usize) -> Vec<OnlineReference> {
    OnlineReference::ALL
        .into_iter()
        .filter(|r| *r != OnlineReference::Naive || vertices <= runner.online.naive_max_vertices)
        .collect()
}

/// Stores an online run's result for a submission on a dataset: its code
/// run and, when it scored, its posterior, evaluation (timed by the
/// sandbox), trace and step times.
pub(super) async fn store(
    tx: &mut db::Conn,
    submission_id: i64,
    dataset_id: i64,
    r: &OnlineResult,
) -> Result<(), JobError> {
    db::clear_scores(tx, submission_id, dataset_id).await?;
    let error = r.scored.as_ref().err().cloned();
    let run = db::CodeRun { submission_id, dataset_id, seconds: r.seconds, error, log: r.log.clone() };
    db::insert_code_run(tx, &run).await?;
    if let Ok((posterior, s, extras)) = &r.scored {
        let seconds = r.step_seconds();
        db::insert_posterior(tx, submission_id, dataset_id, posterior, seconds).await?;
        db::insert_evaluation(tx, &s.clone().sandbox_evaluation(submission_id, dataset_id, seconds, r.sandbox)).await?;
        db::insert_trace(tx, submission_id, &extras.trace).await?;
        if let Some(steps) = &extras.steps {
            db::insert_step_timing(tx, submission_id, steps).await?;
        }
    }
    info!(submission = submission_id, dataset = dataset_id, "online run stored");
    Ok(())
}
