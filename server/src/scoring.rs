//! The worker's CPU work, as plain functions: scoring a posterior, and
//! preparing a dataset (its baselines and its optimum). No I/O but what the
//! caller hands in; the worker runs these off the async runtime.

use std::time::Duration;

use mapbench_evaluator::baselines::{Baseline, Optimum, optimum, run_baseline};
use mapbench_evaluator::formats::write_estimate;
use mapbench_evaluator::precision;
use mapbench_evaluator::solve::Report;
use mapbench_evaluator::{
    Estimate, EvalError, Evaluation, EvaluationBase, Named, ParseError, PoseGraph, evaluate, evaluate_prepared,
    read_estimate, solved, solved_clean, timing,
};

use crate::db::{EvaluationRow, StepTimingRow, TracePoint};
use crate::model::TimedBy;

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
    /// The suite's thresholds for "solved".
    pub thresholds: Thresholds,
    /// An outlier dataset's inlier set and clean optimum.
    pub outliers: Option<OutlierReferences<'a>>,
}

/// A suite's thresholds for "solved" (DESIGN.md section 3): chi2 within
/// `solved_epsilon` of the optimum's; on an outlier dataset, MSE_xy within
/// `outlier_epsilon` (m^2) of the clean optimum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thresholds {
    pub solved_epsilon: f64,
    pub outlier_epsilon: f64,
}

impl<'a> References<'a> {
    /// The truth, named by its role (the only name a hidden reference has in messages).
    pub fn truth_named(&self) -> Option<Named<'a>> {
        self.truth.map(|t| Named { name: "truth", estimate: t })
    }

    /// The optimum, named by its role.
    pub fn optimum_named(&self) -> Option<Named<'a>> {
        self.optimum.map(|o| Named { name: "optimum", estimate: o })
    }
}

impl Thresholds {
    pub fn of(suite: &crate::db::Suite) -> Self {
        Thresholds { solved_epsilon: suite.solved_epsilon, outlier_epsilon: suite.outlier_epsilon }
    }
}

/// What an outlier dataset is scored against besides (DESIGN.md section 3).
#[derive(Debug, Clone, Copy)]
pub struct OutlierReferences<'a> {
    pub inliers: &'a [bool],
    pub clean_optimum: Option<&'a Estimate>,
}

/// An outlier dataset's clean optimum: the optimum (as [`optimum`] finds it:
/// Gauss-Newton and Levenberg-Marquardt from the initial estimate and from
/// the truth) of the problem's true edges alone. `None` when no candidate has
/// a finite chi2.
pub fn clean_optimum(
    problem: &PoseGraph,
    inliers: &[bool],
    truth: Option<&Estimate>,
    time_limit: Option<Duration>,
) -> Option<Estimate> {
    let clean = mapbench_evaluator::outliers::clean(problem, inliers);
    let runs: Vec<_> = [Baseline::Gn, Baseline::Lm].iter().map(|&b| run_baseline(&clean, b, time_limit)).collect();
    optimum(&clean, truth, &runs, time_limit).map(|o| o.estimate)
}

/// What a posterior's digits tell, when it was written with few
/// ([`precision::FEW_DIGITS`] or less): how many, and the chi2 that the same
/// map would likely have scored at full precision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FewDigits {
    pub significant_digits: u32,
    pub chi2_full_precision: f64,
}

/// The posterior's [`FewDigits`], or `None` when it carries enough of them.
pub fn few_digits(problem: &PoseGraph, posterior: &Estimate) -> Option<FewDigits> {
    let digits = precision::position_digits(posterior);
    if digits > precision::FEW_DIGITS {
        return None;
    }
    let full = precision::chi2_at_full_precision(problem, posterior, digits).ok()?;
    Some(FewDigits { significant_digits: digits, chi2_full_precision: full })
}

/// An evaluation's scores as JSON, with `significant_digits` and
/// `chi2_full_precision` when the posterior had few digits: what the server
/// stores and `mapbench score --json` prints.
pub fn scores_json(e: &Evaluation, few: Option<FewDigits>) -> serde_json::Value {
    // An Evaluation holds numbers and strings only: serialising cannot fail.
    let mut value = serde_json::to_value(e).unwrap_or_default();
    if let (Some(f), serde_json::Value::Object(scores)) = (few, &mut value) {
        scores.insert("significant_digits".into(), f.significant_digits.into());
        scores.insert("chi2_full_precision".into(), f.chi2_full_precision.into());
    }
    value
}

/// An outlier dataset's keys added to a posterior's scores (as
/// [`scores_json`] gives them): what the server stores and `mapbench score` prints.
pub fn add_outlier_scores(scores: &mut serde_json::Value, o: &mapbench_evaluator::outliers::OutlierScores) {
    if let (serde_json::Value::Object(keys), Ok(serde_json::Value::Object(more))) = (scores, serde_json::to_value(o)) {
        keys.extend(more);
    }
}

/// Scores one posterior. `name` is the posterior's file name, for messages;
/// the references are named only by their role.
///
/// A posterior written with few digits also gets the [`FewDigits`] keys, so
/// that its page can say why its chi2 sits above the optimum.
///
/// On an outlier dataset the scores also hold `chi2_inliers`,
/// `chi2_inliers_ratio`, `mse_xy_clean`, `mse_theta_clean` and the
/// `outlier_*` keys of `weights` (the posterior's declared weights; null without).
pub fn score(
    problem: &PoseGraph,
    name: &str,
    posterior: &Estimate,
    refs: References<'_>,
    weights: Option<&[f64]>,
) -> Result<Scored, EvalError> {
    let base = mapbench_evaluator::prepare(problem, refs.truth_named(), refs.optimum_named())?;
    score_on(problem, &base, name, posterior, refs, weights)
}

/// [`score`] with the part every posterior of the dataset shares computed
/// beforehand (`base`, by [`mapbench_evaluator::prepare`] for this problem and
/// `refs`' truth and optimum: the worker keeps it with the parsed files).
pub fn score_on(
    problem: &PoseGraph,
    base: &EvaluationBase,
    name: &str,
    posterior: &Estimate,
    refs: References<'_>,
    weights: Option<&[f64]>,
) -> Result<Scored, EvalError> {
    let estimate = Named { name, estimate: posterior };
    let e = evaluate_prepared(problem, base, estimate, refs.truth_named(), refs.optimum_named())?;
    let mut scores = scores_json(&e, few_digits(problem, posterior));
    let mut solved = e.optimum.map(|o| solved(e.chi2.total, o.chi2_reference, refs.thresholds.solved_epsilon));
    if let Some(o) = refs.outliers {
        let clean = o.clean_optimum.map(|c| Named { name: "clean optimum", estimate: c });
        let more = mapbench_evaluator::outliers::outlier_scores(problem, estimate, o.inliers, clean, weights)?;
        add_outlier_scores(&mut scores, &more);
        // The full chi2's optimum fits the false edges too: the clean optimum is the minimum to find.
        solved = more.mse_xy_clean.map(|m| solved_clean(m, refs.thresholds.outlier_epsilon));
    }
    Ok(Scored { scores: scores.to_string(), solved, evaluator_version: e.evaluator_version })
}

/// One number of a run's step times.
pub type StepNumber = fn(&timing::StepTiming) -> f64;

/// The keys an online run's per-step times add to its scores: each of the
/// amortised (mean), p99, worst-case (max) and total step time, in seconds
/// and divided by `incremental-batch`'s on the same dataset, run beside it
/// (ONLINE.md).
pub const STEP_KEYS: [(&str, StepNumber); 4] = [
    ("step_mean", |t| t.mean_seconds),
    ("step_p99", |t| t.p99_seconds),
    ("step_max", |t| t.max_seconds),
    ("step_total", |t| t.total_seconds),
];

impl Scored {
    /// These scores with an online run's step times (`own`), each also
    /// normalised by the reference's (`reference`; null without one, or
    /// where the reference's is 0).
    pub fn with_steps(mut self, own: &timing::StepTiming, reference: Option<&timing::StepTiming>) -> Scored {
        if let Ok(serde_json::Value::Object(mut keys)) = serde_json::from_str::<serde_json::Value>(&self.scores) {
            for (key, of) in STEP_KEYS {
                let normalised = reference.map(of).filter(|r| *r > 0.0).map(|r| of(own) / r);
                keys.insert(format!("{key}_seconds"), of(own).into());
                keys.insert(format!("{key}_normalised"), normalised.into());
            }
            self.scores = serde_json::Value::Object(keys).to_string();
        }
        self
    }

    /// The row that stores these scores for one submission on one dataset,
    /// with its seconds and who measured them (not the sandbox: see
    /// [`Scored::sandbox_evaluation`]).
    pub fn evaluation(
        self,
        submission_id: i64,
        dataset_id: i64,
        seconds: Option<f64>,
        timed_by: TimedBy,
    ) -> EvaluationRow {
        debug_assert_ne!(timed_by, TimedBy::Sandbox, "a time the sandbox measured carries its version");
        self.row(submission_id, dataset_id, seconds, timed_by, None)
    }

    /// The row for scores whose seconds the sandbox measured: the one place
    /// such a time is stamped with the version of the sandbox that measured
    /// it (`Sandbox::version`), since times of two versions are not comparable.
    pub fn sandbox_evaluation(
        self,
        submission_id: i64,
        dataset_id: i64,
        seconds: Option<f64>,
        sandbox: &str,
    ) -> EvaluationRow {
        self.row(submission_id, dataset_id, seconds, TimedBy::Sandbox, Some(sandbox.to_owned()))
    }

    fn row(
        self,
        submission_id: i64,
        dataset_id: i64,
        seconds: Option<f64>,
        timed_by: TimedBy,
        sandbox_version: Option<String>,
    ) -> EvaluationRow {
        EvaluationRow {
            submission_id,
            dataset_id,
            scores: self.scores,
            solved: self.solved,
            seconds,
            evaluator_version: self.evaluator_version.to_owned(),
            timed_by,
            sandbox_version,
        }
    }
}

/// The files of a submission besides the posteriors, by path.
pub type Files = [(String, Vec<u8>)];

/// A dataset's trace and step timing, scored.
#[derive(Debug, Clone, Default)]
pub struct Extras {
    pub trace: Vec<TracePoint>,
    pub steps: Option<StepTimingRow>,
}

/// Scores a dataset's convergence trace (every snapshot, against the same
/// references as the posterior) and its per-step timings, when the archive
/// has them. The upload check has already parsed them, so a failure here is
/// the input's. `base` is the dataset's, as [`score_on`] takes it.
pub fn extras(
    problem: &PoseGraph,
    base: &EvaluationBase,
    dataset_id: i64,
    slug: &str,
    files: &Files,
    refs: References<'_>,
) -> Result<Extras, EvalError> {
    let file = |path: &str| files.iter().find(|(p, _)| p == path).map(|(_, c)| c.as_slice());
    let mismatch = EvalError::Mismatch;
    let mut out = Extras::default();
    let steps_name = format!("{slug}.steps.csv");
    if let Some(bytes) = file(&steps_name) {
        let seconds = timing::parse_steps(&steps_name, bytes).map_err(mismatch)?;
        out.steps = step_timing_row(dataset_id, &seconds, TimedBy::Submitter);
    }
    let trace_name = format!("{slug}.trace.csv");
    if let Some(bytes) = file(&trace_name) {
        for entry in timing::parse_trace(&trace_name, slug, bytes).map_err(mismatch)? {
            let path = format!("{slug}.trace/{}", entry.file);
            let Some(snapshot) = file(&path) else {
                return Err(mismatch(ParseError::new(&trace_name, entry.line, format!("{path} is missing"))));
            };
            let estimate = read_estimate(&path, snapshot, None).map_err(mismatch)?;
            let e = evaluate_prepared(
                problem,
                base,
                Named { name: &path, estimate: &estimate },
                refs.truth_named(),
                refs.optimum_named(),
            )?;
            out.trace.push(TracePoint {
                dataset_id,
                seconds: entry.seconds,
                chi2: Some(e.chi2.total),
                mse_xy: e.truth.map(|c| c.accuracy.mse_xy),
                mse_theta: e.truth.map(|c| c.accuracy.mse_theta),
                mse_xy_optimum: e.optimum.map(|c| c.accuracy.mse_xy),
                mse_theta_optimum: e.optimum.map(|c| c.accuracy.mse_theta),
                step: None,
            });
        }
    }
    Ok(out)
}

/// Each step's seconds and their summary as stored; `None` without steps.
fn step_timing_row(dataset_id: i64, seconds: &[f64], timed_by: TimedBy) -> Option<StepTimingRow> {
    let t = timing::step_timing(seconds)?;
    Some(StepTimingRow {
        dataset_id,
        steps: t.steps as i64,
        total_seconds: t.total_seconds,
        mean_seconds: t.mean_seconds,
        max_seconds: t.max_seconds,
        p99_seconds: t.p99_seconds,
        seconds: serde_json::to_string(seconds).unwrap_or_default(),
        timed_by,
    })
}

/// An online run's trace and step timing (ONLINE.md): each checkpoint's
/// estimate scored like a snapshot, at the step it followed and the seconds
/// of the steps up to it; every step's time as the sandbox measured it.
pub fn online_extras(
    dataset_id: i64,
    step_seconds: &[f64],
    checkpoints: &[crate::code::Checkpoint],
    refs: References<'_>,
) -> Result<Extras, EvalError> {
    use mapbench_evaluator::online::first_vertices;
    let mut out = Extras { trace: Vec::new(), steps: step_timing_row(dataset_id, step_seconds, TimedBy::Sandbox) };
    for c in checkpoints {
        let (k, n) = (c.step, c.estimate.len());
        let name = format!("the estimate after step {k}");
        // The references cut to the vertices sent so far (the optimum's are the whole problem's).
        let (truth, optimum) = (refs.truth.map(|t| first_vertices(t, n)), refs.optimum.map(|o| first_vertices(o, n)));
        let e = evaluate(
            &c.problem,
            Named { name: &name, estimate: &c.estimate },
            truth.as_ref().map(|t| Named { name: "truth", estimate: t }),
            optimum.as_ref().map(|o| Named { name: "optimum", estimate: o }),
        )?;
        out.trace.push(TracePoint {
            dataset_id,
            seconds: step_seconds.iter().take(k + 1).sum(),
            chi2: Some(e.chi2.total),
            mse_xy: e.truth.map(|c| c.accuracy.mse_xy),
            mse_theta: e.truth.map(|c| c.accuracy.mse_theta),
            mse_xy_optimum: e.optimum.map(|c| c.accuracy.mse_xy),
            mse_theta_optimum: e.optimum.map(|c| c.accuracy.mse_theta),
            step: Some(k as i64),
        });
    }
    Ok(out)
}

/// A solver's iterations as a trace (chi2 only: the solvers do not keep their estimates).
pub fn solver_trace(dataset_id: i64, report: &Report) -> Vec<TracePoint> {
    report
        .trace
        .iter()
        .map(|t| TracePoint {
            dataset_id,
            seconds: t.seconds,
            chi2: Some(t.chi2),
            mse_xy: None,
            mse_theta: None,
            mse_xy_optimum: None,
            mse_theta_optimum: None,
            step: None,
        })
        .collect()
}

/// One baseline's row on one dataset.
#[derive(Debug, Clone)]
pub struct BaselineResult {
    pub baseline: Baseline,
    /// Its posterior, as g2o.
    pub posterior: String,
    pub seconds: f64,
    pub scored: Scored,
    /// The solver's report (none for the initial estimate).
    pub report: Option<Report>,
}

/// A prepared dataset.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub optimum: Option<Optimum>,
    /// An outlier dataset's clean optimum.
    pub clean_optimum: Option<Estimate>,
    pub baselines: Vec<BaselineResult>,
}

/// Runs the baselines, finds the optimum (and on an outlier dataset, given
/// its `inliers`, the clean optimum), and scores the baselines against them.
/// Each solver stops at `time_limit`.
pub fn prepare(
    problem: &PoseGraph,
    truth: Option<&Estimate>,
    inliers: Option<&[bool]>,
    thresholds: Thresholds,
    time_limit: Option<Duration>,
    mut progress: impl FnMut(&str),
) -> Result<Prepared, EvalError> {
    let mut runs = Vec::new();
    // The robust back-ends on a dataset with false loop closures: there plain
    // least squares fails, and their weights put precision and recall on the board.
    let robust = if inliers.is_some() { &Baseline::ROBUST[..] } else { &[] };
    for &b in Baseline::ALL.iter().chain(robust) {
        progress(b.key());
        runs.push(run_baseline(problem, b, time_limit));
    }
    progress("optimum");
    let optimum = optimum(problem, truth, &runs, time_limit);
    let clean = inliers.and_then(|i| {
        progress("clean optimum");
        clean_optimum(problem, i, truth, time_limit)
    });
    let outliers = inliers.map(|inliers| OutlierReferences { inliers, clean_optimum: clean.as_ref() });
    let refs = References { truth, optimum: optimum.as_ref().map(|o| &o.estimate), thresholds, outliers };
    let mut baselines = Vec::new();
    for run in runs {
        let weights = run.report.as_ref().and_then(|r| r.weights.as_deref());
        let scored = score(problem, run.baseline.key(), &run.estimate, refs, weights)?;
        baselines.push(BaselineResult {
            baseline: run.baseline,
            posterior: write_estimate(&run.estimate),
            seconds: run.seconds,
            scored,
            report: run.report,
        });
    }
    Ok(Prepared { optimum, clean_optimum: clean, baselines })
}
