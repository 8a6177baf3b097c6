//! The server's own rows on every leaderboard (DESIGN.md section 2): the
//! initial estimate as given, Gauss-Seidel relaxation, Gauss-Newton and
//! Levenberg-Marquardt; on a dataset with false loop closures also the robust
//! back-ends (Huber, Cauchy, DCS, GNC-TLS); and the optimum a dataset is
//! scored against, which is the lowest chi2 minimum GN and LM find.

use std::time::Duration;

use serde::Serialize;

use crate::chi2::chi2;
use crate::graph::{Estimate, PoseGraph};
use crate::solve::{Method, Options, Report, solve, solve_from};

/// One baseline row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Baseline {
    Initial,
    GaussSeidel,
    Gn,
    Lm,
    Huber,
    Cauchy,
    Dcs,
    GncTls,
}

impl Baseline {
    /// The rows on every dataset.
    pub const ALL: [Baseline; 4] = [Baseline::Initial, Baseline::GaussSeidel, Baseline::Gn, Baseline::Lm];
    /// The rows added on a dataset with false loop closures (one with an inlier set).
    pub const ROBUST: [Baseline; 4] = [Baseline::Huber, Baseline::Cauchy, Baseline::Dcs, Baseline::GncTls];

    /// The stable key stored with the row.
    pub fn key(self) -> &'static str {
        match self {
            Baseline::Initial => "initial",
            Baseline::GaussSeidel => "gauss-seidel",
            Baseline::Gn => "gn",
            Baseline::Lm => "lm",
            Baseline::Huber => "huber",
            Baseline::Cauchy => "cauchy",
            Baseline::Dcs => "dcs",
            Baseline::GncTls => "gnc-tls",
        }
    }

    /// The method name shown on the leaderboard (the row is marked as a baseline beside it).
    pub fn method_name(self) -> &'static str {
        match self {
            Baseline::Initial => "Initial estimate",
            Baseline::GaussSeidel => "Gauss-Seidel relaxation",
            Baseline::Gn => "Gauss-Newton, sparse Cholesky",
            Baseline::Lm => "Levenberg-Marquardt, sparse Cholesky",
            Baseline::Huber => "Huber M-estimator, reweighted LM",
            Baseline::Cauchy => "Cauchy M-estimator, reweighted LM",
            Baseline::Dcs => "Dynamic covariance scaling (DCS)",
            Baseline::GncTls => "Graduated non-convexity, truncated least squares",
        }
    }

    /// Whether it solves anything, and so has a time: the initial estimate
    /// is the problem's own, and is neither timed nor ranked by time.
    pub fn solves(self) -> bool {
        self.method().is_some()
    }

    pub fn from_key(key: &str) -> Option<Baseline> {
        Baseline::ALL.into_iter().chain(Baseline::ROBUST).find(|b| b.key() == key)
    }

    fn method(self) -> Option<Method> {
        match self {
            Baseline::Initial => None,
            Baseline::GaussSeidel => Some(Method::GaussSeidel),
            Baseline::Gn => Some(Method::GaussNewton),
            Baseline::Lm => Some(Method::LevenbergMarquardt),
            Baseline::Huber => Some(Method::Huber),
            Baseline::Cauchy => Some(Method::Cauchy),
            Baseline::Dcs => Some(Method::Dcs),
            Baseline::GncTls => Some(Method::GncTls),
        }
    }
}

/// What one baseline produced.
#[derive(Debug, Clone)]
pub struct BaselineRun {
    pub baseline: Baseline,
    pub estimate: Estimate,
    /// The solver's report (none for the initial estimate).
    pub report: Option<Report>,
    /// Solver seconds (0 for the initial estimate).
    pub seconds: f64,
}

/// Runs one baseline with its default options, within `time_limit`.
pub fn run_baseline(problem: &PoseGraph, baseline: Baseline, time_limit: Option<Duration>) -> BaselineRun {
    match baseline.method() {
        None => BaselineRun { baseline, estimate: initial_estimate(problem), report: None, seconds: 0.0 },
        Some(method) => {
            let options = Options { time_limit, ..Options::new(method) };
            let s = solve(problem, &options);
            BaselineRun { baseline, seconds: s.report.seconds, estimate: s.estimate, report: Some(s.report) }
        }
    }
}

/// The problem's own initial estimate, as an estimate.
pub fn initial_estimate(problem: &PoseGraph) -> Estimate {
    match problem {
        PoseGraph::Planar(g) => Estimate::Planar(g.vertices.clone()),
        PoseGraph::Spatial(g) => Estimate::Spatial(g.vertices.clone()),
    }
}

/// A dataset's optimum: the best chi2 minimum found, and how.
#[derive(Debug, Clone)]
pub struct Optimum {
    pub estimate: Estimate,
    pub chi2: f64,
    /// For example "lm from the initial estimate" or "gn from the ground truth".
    pub found_by: String,
}

fn chi2_of(problem: &PoseGraph, estimate: &Estimate) -> Option<f64> {
    let c = match (problem, estimate) {
        (PoseGraph::Planar(g), Estimate::Planar(e)) if e.ids == g.vertices.ids => chi2(g, &e.values).total,
        (PoseGraph::Spatial(g), Estimate::Spatial(e)) if e.ids == g.vertices.ids => chi2(g, &e.values).total,
        _ => return None,
    };
    c.is_finite().then_some(c)
}

/// The optimum: the lowest chi2 among the Gauss-Newton and Levenberg-Marquardt
/// baselines (from the initial estimate) and both solvers started from the
/// ground truth, when there is one (the minimum near the truth, which a good
/// method should reach). Gauss-Seidel and the initial estimate are not minima
/// and are not candidates. `None` when no candidate has a finite chi2.
pub fn optimum(
    problem: &PoseGraph,
    truth: Option<&Estimate>,
    runs: &[BaselineRun],
    time_limit: Option<Duration>,
) -> Option<Optimum> {
    let mut candidates: Vec<(Estimate, String)> = runs
        .iter()
        .filter(|r| matches!(r.baseline, Baseline::Gn | Baseline::Lm))
        .map(|r| (r.estimate.clone(), format!("{} from the initial estimate", r.baseline.key())))
        .collect();
    if let Some(truth) = truth {
        for method in [Method::GaussNewton, Method::LevenbergMarquardt] {
            let options = Options { time_limit, ..Options::new(method) };
            if let Ok(s) = solve_from(problem, truth, &options) {
                candidates.push((s.estimate, format!("{} from the ground truth", method.name())));
            }
        }
    }
    candidates
        .into_iter()
        .filter_map(|(estimate, found_by)| chi2_of(problem, &estimate).map(|chi2| Optimum { estimate, chi2, found_by }))
        .min_by(|a, b| a.chi2.total_cmp(&b.chi2))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{ManhattanConfig, manhattan};

    #[test]
    fn optimum_is_no_worse_than_any_minimising_baseline() {
        let g = manhattan(&ManhattanConfig { poses: 120, seed: 3, ..ManhattanConfig::default() }).unwrap();
        let runs: Vec<BaselineRun> = Baseline::ALL.iter().map(|&b| run_baseline(&g.problem, b, None)).collect();
        let opt = optimum(&g.problem, Some(&g.truth), &runs, None).unwrap();
        for r in &runs {
            let c = chi2_of(&g.problem, &r.estimate).unwrap();
            if matches!(r.baseline, Baseline::Gn | Baseline::Lm) {
                assert!(opt.chi2 <= c, "{:?}: {} < optimum {}", r.baseline, c, opt.chi2);
            }
        }
        // The initial estimate is far above any minimum.
        assert!(chi2_of(&g.problem, &runs[0].estimate).unwrap() > opt.chi2);
        assert_eq!(runs[0].seconds, 0.0);
    }

    #[test]
    fn keys_round_trip() {
        for b in Baseline::ALL.into_iter().chain(Baseline::ROBUST) {
            assert_eq!(Baseline::from_key(b.key()), Some(b));
        }
        assert_eq!(Baseline::from_key("truth"), None);
    }
}
