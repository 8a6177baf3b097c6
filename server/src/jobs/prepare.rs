//! Preparing a dataset: the baselines, the optimum, the WASI reference row.

use mapbench_evaluator::PoseGraph;
use tracing::{info, warn};

use super::{JobError, Worker, blocking, crash_point, online, read_hidden, read_problem};
use crate::code::{self, CodeRunner, OnlineReference};
use crate::config::Paths;
use crate::db;
use crate::db::queue::{self, Claim, Ended, MAX_ATTEMPTS};
use crate::model::TimedBy;
use crate::scoring::{self, References};
use crate::truth::{self, Hidden};

impl Worker {
    pub(super) async fn prepare_dataset(&self, claim: &Claim, dataset_id: i64) -> Result<(), JobError> {
        let mut conn = self.pool.acquire().await?;
        let dataset = db::dataset_by_id(&mut conn, dataset_id).await?;
        let suite = db::suite_by_id(&mut conn, dataset.suite_id).await?;
        drop(conn);
        info!(job = claim.job_id, dataset = %dataset.slug, "preparing dataset: baselines and optimum");
        let paths = self.paths.clone();
        let (slug, file) = (dataset.slug.clone(), dataset.problem_file.clone());
        let time_limit = self.solver_time_limit;
        let thresholds = scoring::Thresholds::of(&suite);
        let job = claim.job_id;
        let has_truth = dataset.has_truth;
        let runner = suite.takes_code().then(|| self.code.clone());
        let online_runner = suite.online.then(|| self.code.clone());
        let last_attempt = claim.attempts >= MAX_ATTEMPTS;
        let (prepared, wasi, online_rows) = blocking(&self.lanes, move || {
            let problem = read_problem(&paths, &file)?;
            truth::remove(&paths, &slug, Hidden::Optimum)
                .map_err(|e| JobError::Internal(format!("removing an old optimum: {}", e.kind())))?;
            let truth = match has_truth {
                true => Some(read_hidden(&paths, &slug, Hidden::Truth)?),
                false => None,
            };
            truth::remove(&paths, &slug, Hidden::CleanOptimum)
                .map_err(|e| JobError::Internal(format!("removing an old clean optimum: {}", e.kind())))?;
            let edges = mapbench_evaluator::outliers::edge_count(&problem);
            let inliers = truth::read_inliers(&paths, &slug, edges).map_err(|e| JobError::Internal(e.to_string()))?;
            let prepared =
                scoring::prepare(&problem, truth.as_deref(), inliers.as_deref(), thresholds, time_limit, |step| {
                    info!(job, dataset = %slug, "preparing: {step}");
                })
                .map_err(|e| JobError::Internal(e.to_string()))?;
            if let Some(o) = &prepared.optimum {
                truth::write(&paths, &slug, Hidden::Optimum, &o.estimate)
                    .map_err(|e| JobError::Internal(format!("writing the optimum: {}", e.kind())))?;
            }
            if let Some(clean) = &prepared.clean_optimum {
                truth::write(&paths, &slug, Hidden::CleanOptimum, clean)
                    .map_err(|e| JobError::Internal(format!("writing the clean optimum: {}", e.kind())))?;
            }
            // A suite that takes code also gets the reference solver run as a module, in the sandbox.
            let wasi = match runner {
                None => None,
                Some(runner) => {
                    info!(job, dataset = %slug, "preparing: {}", code::WASI_BASELINE_KEY);
                    let refs = References {
                        truth: truth.as_deref(),
                        optimum: prepared.optimum.as_ref().map(|o| &o.estimate),
                        thresholds,
                        outliers: inliers.as_deref().map(|inliers| scoring::OutlierReferences {
                            inliers,
                            clean_optimum: prepared.clean_optimum.as_ref(),
                        }),
                    };
                    sandbox_row(last_attempt, code::WASI_BASELINE_KEY, &slug, || {
                        wasi_baseline(&runner, &paths, &file, &problem, &slug, refs)
                    })?
                }
            };
            // An online dataset: the reference online solvers, each step timed in the sandbox,
            // their times divided by incremental-batch's (the first to run).
            let mut online_rows = Vec::new();
            if let Some(runner) = online_runner {
                let refs = References {
                    truth: truth.as_deref(),
                    optimum: prepared.optimum.as_ref().map(|o| &o.estimate),
                    thresholds,
                    outliers: None,
                };
                let mut batch = None;
                for which in online::references_for(&runner, problem_vertices(&problem)) {
                    info!(job, dataset = %slug, "preparing: {} (online)", which.key());
                    let run = sandbox_row(last_attempt, which.key(), &slug, || {
                        online::reference_run(&runner, which, &problem, &slug)
                    })?;
                    let Some(run) = run else { continue };
                    let own = mapbench_evaluator::timing::step_timing(&run.step_seconds);
                    let reference = match which {
                        OnlineReference::Batch => own,
                        _ => batch,
                    };
                    let name = format!("{}.g2o", which.key());
                    let r = online::score(run, &problem, dataset_id, &name, refs, reference.as_ref(), false);
                    if which == OnlineReference::Batch {
                        batch = own;
                    }
                    online_rows.push((which, r));
                }
            }
            Ok((prepared, wasi, online_rows))
        })
        .await?;
        crash_point("scored");
        let mut tx = db::write_tx(&self.pool).await?;
        // A dataset prepared again (a suite's rerun) replaces every baseline row's
        // scores, and a row not made again this time keeps none.
        db::clear_baseline_scores(&mut tx, dataset.suite_id, dataset_id).await?;
        for b in &prepared.baselines {
            let (key, name) = (b.baseline.key(), b.baseline.method_name());
            let submission_id = db::baseline_submission(&mut tx, dataset.suite_id, key, name).await?;
            let seconds = b.baseline.solves().then_some(b.seconds);
            db::insert_posterior(&mut tx, submission_id, dataset_id, b.posterior.as_bytes(), seconds).await?;
            let row = b.scored.clone().evaluation(submission_id, dataset_id, seconds, TimedBy::Server);
            db::insert_evaluation(&mut tx, &row).await?;
            if let Some(report) = &b.report {
                db::insert_trace(&mut tx, submission_id, &scoring::solver_trace(dataset_id, report)).await?;
                // A robust baseline's weights: what a training dataset's map draws as
                // its rejections (kept like a submitter's `<dataset>.weights.csv`).
                if let Some(w) = &report.weights {
                    let text = mapbench_evaluator::outliers::write_weights(w);
                    db::put_submission_file(
                        &mut tx,
                        submission_id,
                        &format!("{}.weights.csv", dataset.slug),
                        text.as_bytes(),
                    )
                    .await?;
                }
            }
        }
        if suite.takes_code() {
            let submission_id =
                db::baseline_submission(&mut tx, dataset.suite_id, code::WASI_BASELINE_KEY, code::WASI_BASELINE_NAME)
                    .await?;
            if let Some(w) = &wasi {
                db::insert_posterior(&mut tx, submission_id, dataset_id, &w.posterior, Some(w.seconds)).await?;
                let row = w.scored.clone().sandbox_evaluation(submission_id, dataset_id, Some(w.seconds), w.sandbox);
                db::insert_evaluation(&mut tx, &row).await?;
                let run =
                    db::CodeRun { submission_id, dataset_id, seconds: w.seconds, error: None, log: w.log.clone() };
                db::insert_code_run(&mut tx, &run).await?;
            }
        }
        for (which, r) in &online_rows {
            let submission_id = db::baseline_submission(&mut tx, dataset.suite_id, which.key(), which.name()).await?;
            online::store(&mut tx, submission_id, dataset_id, r).await?;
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
}

/// The reference solver's WASI row on one dataset, scored like a baseline.
#[derive(Debug)]
struct WasiBaseline {
    posterior: Vec<u8>,
    seconds: f64,
    /// The version of the sandbox that timed it.
    sandbox: &'static str,
    log: String,
    scored: scoring::Scored,
}

/// Runs the embedded reference module on a problem. A server that cannot
/// (built without it, or the run failed) logs why and shows no such row: the
/// dataset is usable without it, and a re-run of the suite brings it. `Err`:
/// the host's error (reading the problem, a sandbox process that died).
fn wasi_baseline(
    runner: &CodeRunner,
    paths: &Paths,
    file: &str,
    problem: &PoseGraph,
    slug: &str,
    refs: References<'_>,
) -> Result<Option<WasiBaseline>, String> {
    let no_row = |e: &str| warn!(dataset = %slug, "no {} row: {e}", code::WASI_BASELINE_KEY);
    let module = match runner.reference() {
        Ok(module) => module,
        Err(e) => {
            no_row(&e);
            return Ok(None);
        }
    };
    let bytes = std::fs::read(paths.problem(file)).map_err(|e| format!("reading the problem: {}", e.kind()))?;
    let outcome = runner.run(module, problem, bytes, slug, false)?;
    let scored = outcome.posterior.and_then(|(estimate, posterior)| {
        let scored = scoring::score(problem, code::WASI_BASELINE_KEY, &estimate, refs, None);
        Ok((posterior, scored.map_err(|e| e.to_string())?))
    });
    Ok(match scored {
        Ok((posterior, scored)) => Some(WasiBaseline {
            posterior,
            seconds: outcome.seconds,
            sandbox: outcome.sandbox,
            log: outcome.log,
            scored,
        }),
        Err(e) => {
            no_row(&e);
            None
        }
    })
}

/// A reference row run in the sandbox (`run`'s `Err`: the host's error, a
/// child process that died, say). After the host's error it runs once more
/// at once, in a fresh child: a child killed from outside (an operator, the
/// out-of-memory killer) costs that run, not the preparation's solvers. If
/// that fails too, the preparation is tried again, except on its last
/// attempt, where the row is left out so that a host whose sandbox keeps
/// failing still gets the dataset.
fn sandbox_row<T>(
    last_attempt: bool,
    row: &str,
    slug: &str,
    mut run: impl FnMut() -> Result<Option<T>, String>,
) -> Result<Option<T>, JobError> {
    let first = match run() {
        Ok(done) => return Ok(done),
        Err(e) => e,
    };
    warn!(dataset = %slug, "the sandbox failed on the {row} row (trying once more): {first}");
    match run() {
        Ok(done) => Ok(done),
        Err(e) if !last_attempt => Err(JobError::Internal(format!("the {row} row: {e}"))),
        Err(e) => {
            warn!(dataset = %slug, "no {row} row, the sandbox failed on the last attempt: {e}");
            Ok(None)
        }
    }
}

/// How many vertices a problem has (what the naive reference's bound counts).
fn problem_vertices(problem: &PoseGraph) -> usize {
    match problem {
        PoseGraph::Planar(g) => g.vertices.len(),
        PoseGraph::Spatial(g) => g.vertices.len(),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::panic)]
    use super::*;
    use std::cell::Cell;
    use std::rc::Rc;

    /// A run that fails with the host's error `failures` times, then gives 7.
    fn flaky(failures: usize) -> (impl FnMut() -> Result<Option<i32>, String>, Rc<Cell<usize>>) {
        let calls = Rc::new(Cell::new(0));
        let counted = calls.clone();
        let run = move || {
            counted.set(counted.get() + 1);
            if counted.get() <= failures { Err(format!("child died ({})", counted.get())) } else { Ok(Some(7)) }
        };
        (run, calls)
    }

    /// The retry every sandbox row takes (the WASI reference row and each online reference's).
    #[test]
    fn a_sandbox_row_runs_once_more_after_the_hosts_error_and_is_left_out_only_on_the_last_attempt() {
        for last_attempt in [false, true] {
            let (run, calls) = flaky(0);
            assert_eq!(sandbox_row(last_attempt, "gn-wasi", "d", run).ok(), Some(Some(7)));
            assert_eq!(calls.get(), 1, "a run that works runs once");

            let (run, calls) = flaky(1);
            assert_eq!(sandbox_row(last_attempt, "gn-wasi", "d", run).ok(), Some(Some(7)));
            assert_eq!(calls.get(), 2, "one failure: a second run, and the row");
        }
        let (run, calls) = flaky(2);
        match sandbox_row(false, "incremental-batch", "d", run) {
            Err(JobError::Internal(e)) => assert!(e.contains("incremental-batch") && e.contains("(2)"), "{e}"),
            _ => panic!("two failures before the last attempt: the preparation is tried again"),
        }
        assert_eq!(calls.get(), 2);
        let (run, calls) = flaky(2);
        assert_eq!(sandbox_row(true, "incremental-batch", "d", run).ok(), Some(None), "left out on the last attempt");
        assert_eq!(calls.get(), 2);
    }
}
