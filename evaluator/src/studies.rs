//! Three experiments of the paper, reproduced on generated problems.
//!
//! - The chi2 anomaly (the paper's Fig. 3): on a sparse Manhattan world, the
//!   chi2 optimum stretched along x keeps a chi2 below the ground truth's
//!   (90 % of it) while its MSE is many times the optimum's: a lower chi2 is
//!   not a better map.
//! - Overfitting (the paper's Fig. 5): the numerical minimum of chi2 lies below
//!   the chi2 of the ground truth, by a fraction that the average node degree
//!   predicts. With m measurement dimensions and n free variables, the minimum
//!   of a linear(ised) least-squares problem with Gaussian noise of the declared
//!   covariance is chi2 with m - n degrees of freedom, the truth's chi2 with m:
//!   the ratio is (m - n) / m. A 2D pose graph has m = 3E and n = 3(N - 1), and
//!   d = 2E/N, so the ratio is 1 - 2/d (up to 2/(dN)). At d = 5 that is 0.6,
//!   where the paper's text says "about 40%": we follow the theory.
//! - A local minimum (the paper's Fig. 7): on a grid world with strong
//!   rotation noise (200 poses, seed 26, 0.15 rad), Gauss-Seidel relaxation
//!   stops (its chi2 no longer falls) at 18 times the optimum's chi2, with 30
//!   times its MSE, while Gauss-Newton from the same start reaches the
//!   optimum in a few iterations. Gauss-Newton started where Gauss-Seidel
//!   stopped stays there too: a true local minimum (a "knot" that the early,
//!   erratic relaxation steps tied), not slow progress.

use serde::Serialize;

use crate::generate::{LoopClosures, ManhattanConfig, manhattan, se2_information};
use crate::geometry::{pose2, pose2_to_vector};
use crate::graph::{Planar, Value, Vertices};
use crate::solve::{Method, Options, solve, solve_from};
use crate::{Named, evaluate};

/// How far below the truth's chi2 a minimum lies: chi2_optimum / chi2_truth
/// (the paper's Fig. 5), where both are known and the truth's is positive.
pub fn overfit_ratio(chi2_optimum: Option<f64>, chi2_truth: Option<f64>) -> Option<f64> {
    let (o, t) = (chi2_optimum?, chi2_truth?);
    (t > 0.0).then(|| o / t).filter(|r| r.is_finite())
}

/// What that ratio is expected to be at average node degree `d`: 1 - 2/d. A
/// least-squares minimum over E edges of m-dimensional residuals and N
/// vertices of m degrees of freedom has, in expectation, chi2 = m (E - N + 1),
/// the truth m E: the ratio is about 1 - N / E = 1 - 2 / d.
pub fn predicted_overfit_ratio(d: f64) -> Option<f64> {
    (d > 0.0 && d.is_finite()).then(|| 1.0 - 2.0 / d)
}

/// One point of the overfitting curve.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OverfittingRow {
    /// The degree asked of the generator.
    pub target_degree: f64,
    /// The mean average node degree of the generated graphs.
    pub avg_degree: f64,
    /// Mean over the graphs of chi2_min / chi2_truth.
    pub ratio: f64,
    /// Standard deviation of that ratio over the graphs.
    pub ratio_std: f64,
    /// The prediction 1 - 2/d at the graphs' mean degree.
    pub theory: f64,
    /// The exact degrees-of-freedom prediction, mean over the graphs of (m - n) / m.
    pub theory_exact: f64,
    pub graphs: usize,
    pub poses: usize,
}

/// Settings of the overfitting study.
#[derive(Debug, Clone, PartialEq)]
pub struct OverfittingStudy {
    pub degrees: Vec<f64>,
    /// Graphs averaged per point (the paper: 15).
    pub graphs: usize,
    pub poses: usize,
    pub seed: u64,
}

impl Default for OverfittingStudy {
    fn default() -> Self {
        OverfittingStudy {
            degrees: vec![3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0],
            graphs: 15,
            poses: 300,
            seed: 1,
        }
    }
}

/// Why a study could not run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct StudyError(pub String);

/// Runs the overfitting study: for each degree, `graphs` generated Manhattan
/// worlds, each solved by Gauss-Newton from its ground truth (the minimum in the
/// truth's basin), chi2_min / chi2_truth averaged.
pub fn overfitting(study: &OverfittingStudy) -> Result<Vec<OverfittingRow>, StudyError> {
    let mut rows = Vec::with_capacity(study.degrees.len());
    for (k, &degree) in study.degrees.iter().enumerate() {
        let (mut ratios, mut degrees, mut exact) = (Vec::new(), Vec::new(), Vec::new());
        for graph in 0..study.graphs {
            let config = ManhattanConfig {
                poses: study.poses,
                seed: study.seed.wrapping_mul(1_000_003).wrapping_add((k * 1000 + graph) as u64),
                loop_closures: LoopClosures::AvgDegree { avg_degree: degree, min_radius: 0 },
                information: se2_information(0.1, 0.02),
                ..ManhattanConfig::default()
            };
            let generated = manhattan(&config).map_err(|e| StudyError(format!("degree {degree}: {e}")))?;
            let summary = generated.summary();
            let minimum = solve_from(&generated.problem, &generated.truth, &Options::new(Method::GaussNewton))
                .map_err(|e| StudyError(e.to_string()))?;
            if !minimum.report.converged {
                return Err(StudyError(format!(
                    "degree {degree}, graph {graph}: Gauss-Newton {:?}",
                    minimum.report.stop
                )));
            }
            ratios.push(minimum.report.chi2 / summary.chi2_truth);
            degrees.push(summary.avg_degree);
            let m = summary.dimensions as f64;
            let n = 3.0 * (summary.poses as f64 - 1.0);
            exact.push((m - n) / m);
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let ratio = mean(&ratios);
        let var = ratios.iter().map(|r| (r - ratio).powi(2)).sum::<f64>() / (ratios.len().max(2) - 1) as f64;
        let avg_degree = mean(&degrees);
        rows.push(OverfittingRow {
            target_degree: degree,
            avg_degree,
            ratio,
            ratio_std: var.sqrt(),
            theory: predicted_overfit_ratio(avg_degree).unwrap_or(f64::NAN),
            theory_exact: mean(&exact),
            graphs: study.graphs,
            poses: study.poses,
        });
    }
    Ok(rows)
}

/// One method's result in the local-minimum study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LocalMinimumRow {
    pub method: Method,
    /// Where the solver started: the problem's initial estimate, or the ground
    /// truth (Gauss-Newton from the truth finds the optimum of the truth's basin).
    pub start: Start,
    pub iterations: usize,
    pub converged: bool,
    pub chi2: f64,
    pub chi2_truth: f64,
    /// Against the ground truth, after the best rigid alignment.
    pub mse_xy: f64,
    pub mse_theta: f64,
}

/// A solver's starting point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Start {
    /// The problem's initial estimate (dead reckoning).
    Initial,
    /// The ground truth: Gauss-Newton from there finds the optimum of the truth's basin.
    Truth,
    /// Where Gauss-Seidel stopped: Gauss-Newton from there shows whether it is a local minimum.
    GaussSeidel,
}

/// Settings of the local-minimum study.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalMinimumStudy {
    pub poses: usize,
    pub seed: u64,
    pub sigma_xy: f64,
    pub sigma_theta: f64,
    /// Gauss-Seidel sweeps.
    pub sweeps: usize,
}

impl Default for LocalMinimumStudy {
    fn default() -> Self {
        LocalMinimumStudy { poses: 200, seed: 26, sigma_xy: 0.1, sigma_theta: 0.15, sweeps: 20000 }
    }
}

/// Runs Gauss-Seidel relaxation and Gauss-Newton from the same dead-reckoning
/// start on one grid world and scores both against its ground truth.
pub fn local_minimum(study: &LocalMinimumStudy) -> Result<Vec<LocalMinimumRow>, StudyError> {
    let config = ManhattanConfig {
        poses: study.poses,
        seed: study.seed,
        information: se2_information(study.sigma_xy, study.sigma_theta),
        ..ManhattanConfig::default()
    };
    let generated = manhattan(&config).map_err(|e| StudyError(e.to_string()))?;
    let mut rows = Vec::new();
    let mut gauss_seidel_end = None;
    for (method, start) in [
        (Method::GaussSeidel, Start::Initial),
        (Method::GaussNewton, Start::Initial),
        (Method::LevenbergMarquardt, Start::Initial),
        (Method::GaussNewton, Start::Truth),
        (Method::GaussNewton, Start::GaussSeidel),
    ] {
        let mut options = Options::new(method);
        if method == Method::GaussSeidel {
            options.max_iterations = study.sweeps;
        }
        let from =
            |e: &crate::Estimate| solve_from(&generated.problem, e, &options).map_err(|e| StudyError(e.to_string()));
        let solution = match start {
            Start::Initial => solve(&generated.problem, &options),
            Start::Truth => from(&generated.truth)?,
            Start::GaussSeidel => match &gauss_seidel_end {
                Some(e) => from(e)?,
                None => return Err(StudyError("Gauss-Seidel has not run".into())),
            },
        };
        if method == Method::GaussSeidel {
            gauss_seidel_end = Some(solution.estimate.clone());
        }
        let e = evaluate(
            &generated.problem,
            Named { name: method.name(), estimate: &solution.estimate },
            Some(Named { name: "truth", estimate: &generated.truth }),
            None,
        )
        .map_err(|e| StudyError(e.to_string()))?;
        let Some(t) = e.truth else { return Err(StudyError("no truth scores".into())) };
        rows.push(LocalMinimumRow {
            method,
            start,
            iterations: solution.report.iterations,
            converged: solution.report.converged,
            chi2: e.chi2.total,
            chi2_truth: t.chi2_reference,
            mse_xy: t.accuracy.mse_xy,
            mse_theta: t.accuracy.mse_theta,
        });
    }
    Ok(rows)
}

/// Settings of the chi2 anomaly: a small, sparse world (few loop closures),
/// where long shallow valleys of chi2 exist.
#[derive(Debug, Clone, PartialEq)]
pub struct AnomalyStudy {
    pub poses: usize,
    pub seed: u64,
    /// The stretched map's chi2 as a fraction of the truth's.
    pub chi2_fraction: f64,
}

impl Default for AnomalyStudy {
    fn default() -> Self {
        AnomalyStudy { poses: 150, seed: 3, chi2_fraction: 0.9 }
    }
}

/// One map's scores against the ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MapScores {
    pub chi2: f64,
    pub mse_xy: f64,
    pub mse_theta: f64,
}

/// The chi2 anomaly, computed: the generated problem's size, the three maps'
/// scores, and the stretched map beside the truth for drawing.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Anomaly {
    pub poses: usize,
    pub edges: usize,
    pub seed: u64,
    /// How much the optimum is stretched along x about its centroid (0.1: 10 %).
    pub stretch: f64,
    pub truth: MapScores,
    pub optimum: MapScores,
    pub stretched: MapScores,
    /// Positions (x, y) of the truth and of the stretched map in the truth's
    /// frame (by the alignment the MSE uses), vertex by vertex.
    pub truth_xy: Vec<[f64; 2]>,
    pub stretched_xy: Vec<[f64; 2]>,
}

/// Generates the world, solves it with Gauss-Newton, and stretches the optimum
/// along x by the largest factor (bisected, chi2 grows with the stretch) whose
/// chi2 stays at `chi2_fraction` of the truth's.
pub fn chi2_anomaly(study: &AnomalyStudy) -> Result<Anomaly, StudyError> {
    let generated = manhattan(&ManhattanConfig {
        poses: study.poses,
        seed: study.seed,
        loop_closures: LoopClosures::Random { prob: 0.3, radius: 0, max_per_pose: 1 },
        ..ManhattanConfig::default()
    })
    .map_err(|e| StudyError(e.to_string()))?;
    let problem = &generated.problem;
    let optimum = solve(problem, &Options::new(Method::GaussNewton)).estimate;
    let crate::Estimate::Planar(planar) = &optimum else { return Err(StudyError("a planar world".into())) };
    let score = |e: &crate::Estimate| -> Result<MapScores, StudyError> {
        let ev = evaluate(
            problem,
            Named { name: "map", estimate: e },
            Some(Named { name: "truth", estimate: &generated.truth }),
            None,
        )
        .map_err(|e| StudyError(e.to_string()))?;
        let t = ev.truth.ok_or_else(|| StudyError("no truth scores".into()))?;
        Ok(MapScores { chi2: ev.chi2.total, mse_xy: t.accuracy.mse_xy, mse_theta: t.accuracy.mse_theta })
    };
    let truth = score(&generated.truth)?;
    let best = score(&optimum)?;
    let target = study.chi2_fraction * truth.chi2;
    if best.chi2 >= target {
        return Err(StudyError(format!("the optimum's chi2 {} is not below {target}", best.chi2)));
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    if score(&stretched_along_x(planar, hi))?.chi2 < target {
        lo = hi;
    } else {
        for _ in 0..40 {
            let mid = (lo + hi) / 2.0;
            if score(&stretched_along_x(planar, mid))?.chi2 < target { lo = mid } else { hi = mid }
        }
    }
    let deformed = stretched_along_x(planar, lo);
    let stretched = score(&deformed)?;
    let aligned = crate::evaluation::aligned_map(
        problem,
        Named { name: "map", estimate: &deformed },
        Named { name: "truth", estimate: &generated.truth },
    )
    .map_err(|e| StudyError(e.to_string()))?;
    let (poses, edges) = match problem {
        crate::PoseGraph::Planar(p) => (p.vertices.len(), p.edge_count()),
        crate::PoseGraph::Spatial(p) => (p.vertices.len(), p.edge_count()),
    };
    Ok(Anomaly {
        poses,
        edges,
        seed: study.seed,
        stretch: lo,
        truth,
        optimum: best,
        stretched,
        truth_xy: aligned.iter().map(|v| [v.reference[0], v.reference[1]]).collect(),
        stretched_xy: aligned.iter().map(|v| [v.estimate[0], v.estimate[1]]).collect(),
    })
}

/// A planar estimate's positions stretched by `1 + t` along x about their
/// centroid (headings kept).
fn stretched_along_x(e: &Vertices<Planar>, t: f64) -> crate::Estimate {
    let n = e.values.len().max(1) as f64;
    let cx = e.values.iter().map(|v| v.position().x).sum::<f64>() / n;
    let values = e
        .values
        .iter()
        .map(|v| match v {
            Value::Pose(p) => {
                let [x, y, theta] = pose2_to_vector(p);
                Value::Pose(pose2(cx + (1.0 + t) * (x - cx), y, theta))
            }
            Value::Landmark(l) => {
                let mut l = *l;
                l.x = cx + (1.0 + t) * (l.x - cx);
                Value::Landmark(l)
            }
        })
        .collect();
    crate::Estimate::Planar(Vertices::from_columns(e.ids.clone(), values, e.lines.clone()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_overfit_ratio_and_its_prediction() {
        assert_eq!(overfit_ratio(Some(60.0), Some(100.0)), Some(0.6));
        assert_eq!(overfit_ratio(None, Some(100.0)), None);
        assert_eq!(overfit_ratio(Some(60.0), None), None);
        assert_eq!(overfit_ratio(Some(60.0), Some(0.0)), None, "no truth chi2 to divide by");
        assert_eq!(predicted_overfit_ratio(5.0), Some(0.6));
        assert_eq!(predicted_overfit_ratio(2.0), Some(0.0));
        assert_eq!(predicted_overfit_ratio(0.0), None);
        assert_eq!(predicted_overfit_ratio(f64::INFINITY), None);
    }

    #[test]
    fn overfitting_follows_the_degrees_of_freedom() {
        let study = OverfittingStudy::default();
        let rows = overfitting(&study).expect("runs");
        assert_eq!(rows.len(), study.degrees.len());
        for r in &rows {
            assert!((r.avg_degree - r.target_degree).abs() < 0.05, "degree {} for {}", r.avg_degree, r.target_degree);
            assert!(
                (r.ratio - r.theory).abs() < 0.03,
                "degree {}: ratio {} theory {}",
                r.avg_degree,
                r.ratio,
                r.theory
            );
            assert!(r.ratio < 1.0, "the minimum lies below the truth");
        }
        // At degree 5 the theory gives 0.6 (the paper's text says "about 40%").
        let five = rows.iter().find(|r| r.target_degree == 5.0).expect("degree 5");
        assert!((five.ratio - 0.6).abs() < 0.03);
    }

    #[test]
    fn gauss_seidel_stops_in_a_local_minimum_that_gauss_newton_avoids() {
        let rows = local_minimum(&LocalMinimumStudy::default()).expect("runs");
        let find = |m: Method, s: Start| rows.iter().find(|r| r.method == m && r.start == s).expect("row");
        let gs = find(Method::GaussSeidel, Start::Initial);
        let gn = find(Method::GaussNewton, Start::Initial);
        let optimum = find(Method::GaussNewton, Start::Truth);
        let after_gs = find(Method::GaussNewton, Start::GaussSeidel);
        assert!(gn.converged && gs.converged, "both stop by their tolerance");
        assert!((gn.chi2 - optimum.chi2).abs() < 1e-6 * optimum.chi2, "GN reaches the optimum");
        assert!(gs.chi2 > 10.0 * optimum.chi2, "GS chi2 {} vs optimum {}", gs.chi2, optimum.chi2);
        assert!(gs.mse_xy > 10.0 * gn.mse_xy, "GS MSE {} vs GN {}", gs.mse_xy, gn.mse_xy);
        // Newton's method from where Gauss-Seidel stopped stays in that basin: a local minimum.
        assert!(after_gs.chi2 > 10.0 * optimum.chi2, "{} vs {}", after_gs.chi2, optimum.chi2);
    }

    #[test]
    fn a_stretched_optimum_has_a_lower_chi2_than_the_truth_and_a_larger_mse() {
        let study = AnomalyStudy::default();
        let a = chi2_anomaly(&study).expect("runs");
        assert_eq!((a.poses, a.seed), (150, 3));
        assert!(a.stretch > 0.0, "stretched");
        // Bisected to the target: 90 % of the truth's chi2, from below.
        let target = study.chi2_fraction * a.truth.chi2;
        assert!(a.stretched.chi2 < target && a.stretched.chi2 > 0.999 * target, "{} vs {target}", a.stretched.chi2);
        assert!(a.optimum.chi2 < a.stretched.chi2, "the optimum is lower still");
        assert_eq!(a.truth.mse_xy, 0.0, "the truth against itself");
        assert!(a.stretched.mse_xy > 10.0 * a.optimum.mse_xy, "{} vs {}", a.stretched.mse_xy, a.optimum.mse_xy);
        assert_eq!((a.truth_xy.len(), a.stretched_xy.len()), (150, 150));
    }

    #[test]
    fn stretching_moves_x_about_the_centroid_only() {
        let e = Vertices::from_columns(
            vec![0, 1],
            vec![Value::Pose(pose2(0.0, 1.0, 0.5)), Value::Pose(pose2(2.0, -1.0, -0.5))],
            vec![0, 0],
        );
        let crate::Estimate::Planar(s) = stretched_along_x(&e, 0.5) else { panic!("planar") };
        let got: Vec<[f64; 3]> = s
            .values
            .iter()
            .map(|v| match v {
                Value::Pose(p) => pose2_to_vector(p),
                Value::Landmark(_) => panic!("poses only"),
            })
            .collect();
        assert_eq!(got, vec![[-0.5, 1.0, 0.5], [2.5, -1.0, -0.5]]);
    }
}
