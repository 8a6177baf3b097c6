//! The worker's CPU work, as plain functions: scoring a posterior, and
//! preparing a dataset (its baselines and its optimum). No I/O but what the
//! caller hands in; the worker runs these off the async runtime.

use std::time::Duration;

use mapbench_evaluator::baselines::{Baseline, Optimum, optimum, run_baseline};
use mapbench_evaluator::formats::write_estimate;
use mapbench_evaluator::{Estimate, EvalError, Evaluation, Named, PoseGraph, evaluate, solved};

/// One posterior's scores, ready to store.
#[derive(Debug, Clone)]
pub struct Scored {
    /// The Evaluation as JSON: exactly what `mapbench score --json` prints.
    pub scores: String,
    pub solved: Option<bool>,
    pub evaluator_version: &'static str,
}

/// The hidden references a posterior is scored against.
#[derive(Debug, Clone, Copy)]
pub struct References<'a> {
    pub truth: Option<&'a Estimate>,
    pub optimum: Option<&'a Estimate>,
    /// The suite's epsilon for "solved".
    pub solved_epsilon: f64,
}

/// Scores one posterior. `name` is the posterior's file name, for messages;
/// the references are named only by their role.
pub fn score(problem: &PoseGraph, name: &str, posterior: &Estimate, refs: References<'_>) -> Result<Scored, EvalError> {
    let e = evaluate(
        problem,
        Named { name, estimate: posterior },
        refs.truth.map(|t| Named { name: "truth", estimate: t }),
        refs.optimum.map(|o| Named { name: "optimum", estimate: o }),
    )?;
    Ok(stored(&e, refs.solved_epsilon))
}

fn stored(e: &Evaluation, epsilon: f64) -> Scored {
    Scored {
        // An Evaluation holds numbers and strings only: serialising cannot fail.
        scores: serde_json::to_string(e).unwrap_or_default(),
        solved: e.optimum.map(|o| solved(e.chi2.total, o.chi2_reference, epsilon)),
        evaluator_version: e.evaluator_version,
    }
}

/// One baseline's row on one dataset.
#[derive(Debug, Clone)]
pub struct BaselineResult {
    pub baseline: Baseline,
    /// Its posterior, as g2o.
    pub posterior: String,
    pub seconds: f64,
    pub scored: Scored,
}

/// A prepared dataset.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub optimum: Option<Optimum>,
    pub baselines: Vec<BaselineResult>,
}

/// Runs the baselines, finds the optimum, and scores the baselines against the
/// truth and the optimum. Each solver stops at `time_limit`.
pub fn prepare(
    problem: &PoseGraph,
    truth: Option<&Estimate>,
    solved_epsilon: f64,
    time_limit: Option<Duration>,
    mut progress: impl FnMut(&str),
) -> Result<Prepared, EvalError> {
    let mut runs = Vec::new();
    for b in Baseline::ALL {
        progress(b.key());
        runs.push(run_baseline(problem, b, time_limit));
    }
    progress("optimum");
    let optimum = optimum(problem, truth, &runs, time_limit);
    let refs = References { truth, optimum: optimum.as_ref().map(|o| &o.estimate), solved_epsilon };
    let mut baselines = Vec::new();
    for run in runs {
        let scored = score(problem, run.baseline.key(), &run.estimate, refs)?;
        baselines.push(BaselineResult {
            baseline: run.baseline,
            posterior: write_estimate(&run.estimate),
            seconds: run.seconds,
            scored,
        });
    }
    Ok(Prepared { optimum, baselines })
}
