//! The robustness suite (the paper's section VI): K noise levels x M small
//! Manhattan worlds, each with its ground truth and its reference optimum (the
//! minimum that Gauss-Newton, or else Levenberg-Marquardt, finds from the
//! truth). A method "solves" a problem when its chi2 is within (1 + eps) of the
//! optimum's; the fraction solved per level is the robustness curve.

use serde::Serialize;

use super::{GenerateError, Generated, ManhattanConfig, manhattan, se2_information};
use crate::Estimate;
use crate::solve::{Method, Options, Report, solve_from};

/// The suite's knobs.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustnessConfig {
    pub levels: usize,
    pub per_level: usize,
    pub poses: usize,
    pub seed: u64,
    pub sigma_xy: f64,
    /// The rotation noise of level 1; level k has k times it.
    pub sigma_theta_step: f64,
}

impl Default for RobustnessConfig {
    fn default() -> Self {
        RobustnessConfig { levels: 10, per_level: 100, poses: 300, seed: 0, sigma_xy: 0.1, sigma_theta_step: 0.01 }
    }
}

impl RobustnessConfig {
    /// The rotation noise (radians) of level `level` (1-based).
    pub fn sigma_theta(&self, level: usize) -> f64 {
        self.sigma_theta_step * level as f64
    }

    /// The seed of problem `index` (0-based) of level `level` (1-based): distinct for every problem.
    pub fn problem_seed(&self, level: usize, index: usize) -> u64 {
        self.seed.wrapping_mul(1_000_000_007).wrapping_add((level as u64) << 32 | index as u64)
    }

    pub fn check(&self) -> Result<(), GenerateError> {
        if self.levels == 0 || self.per_level == 0 {
            return Err(GenerateError("levels and problems per level must be at least 1".into()));
        }
        if !(self.sigma_theta_step > 0.0 && self.sigma_theta(self.levels) <= 1.0) {
            return Err(GenerateError(format!(
                "the rotation noise must be positive and at most 1 rad at the last level (it would be {})",
                self.sigma_theta(self.levels)
            )));
        }
        Ok(())
    }
}

/// One problem of the suite.
#[derive(Debug, Clone)]
pub struct RobustnessProblem {
    pub level: usize,
    pub index: usize,
    pub seed: u64,
    pub sigma_theta: f64,
    pub generated: Generated,
    pub optimum: Estimate,
    /// How the optimum was found.
    pub optimum_report: Report,
}

/// Generates problem `index` of level `level` and finds its optimum.
pub fn robustness_problem(
    config: &RobustnessConfig,
    level: usize,
    index: usize,
) -> Result<RobustnessProblem, GenerateError> {
    let sigma_theta = config.sigma_theta(level);
    let seed = config.problem_seed(level, index);
    let generated = manhattan(&ManhattanConfig {
        poses: config.poses,
        seed,
        information: se2_information(config.sigma_xy, sigma_theta),
        ..ManhattanConfig::default()
    })?;
    let mut best = None;
    for method in [Method::GaussNewton, Method::LevenbergMarquardt] {
        let s = solve_from(&generated.problem, &generated.truth, &Options::new(method))
            .map_err(|e| GenerateError(e.to_string()))?;
        let converged = s.report.converged;
        best = Some(s);
        if converged {
            break;
        }
    }
    let Some(optimum) = best else { return Err(GenerateError("no solver ran".into())) };
    if !optimum.report.converged {
        return Err(GenerateError(format!(
            "level {level} problem {index}: neither Gauss-Newton nor Levenberg-Marquardt converged from the truth ({:?})",
            optimum.report.stop
        )));
    }
    Ok(RobustnessProblem {
        level,
        index,
        seed,
        sigma_theta,
        generated,
        optimum: optimum.estimate,
        optimum_report: optimum.report,
    })
}

/// The index entry of one problem.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobustnessEntry {
    pub name: String,
    pub level: usize,
    pub seed: u64,
    pub sigma_xy: f64,
    pub sigma_theta: f64,
    pub problem: String,
    pub truth: String,
    pub optimum: String,
    pub poses: usize,
    pub edges: usize,
    pub avg_degree: f64,
    pub chi2_initial: f64,
    pub chi2_truth: f64,
    pub chi2_optimum: f64,
    pub optimum_method: Method,
}

impl RobustnessProblem {
    /// The index entry, with the file names (relative to the suite folder) the caller writes.
    pub fn entry(&self, config: &RobustnessConfig, name: &str) -> RobustnessEntry {
        let s = self.generated.summary();
        RobustnessEntry {
            name: name.to_owned(),
            level: self.level,
            seed: self.seed,
            sigma_xy: config.sigma_xy,
            sigma_theta: self.sigma_theta,
            problem: format!("{name}.g2o"),
            truth: format!("{name}.truth.g2o"),
            optimum: format!("{name}.optimum.g2o"),
            poses: s.poses,
            edges: s.edges,
            avg_degree: s.avg_degree,
            chi2_initial: s.chi2_initial,
            chi2_truth: s.chi2_truth,
            chi2_optimum: self.optimum_report.chi2,
            optimum_method: self.optimum_report.method,
        }
    }
}

/// The file name stem of a problem: `level03/p042`.
pub fn problem_name(level: usize, index: usize) -> String {
    format!("level{level:02}/p{index:03}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn problems_are_deterministic_and_their_optimum_is_below_the_truth() {
        let config = RobustnessConfig { levels: 3, per_level: 2, ..RobustnessConfig::default() };
        let a = robustness_problem(&config, 3, 1).expect("generates");
        let b = robustness_problem(&config, 3, 1).expect("generates");
        let text = |p: &RobustnessProblem| crate::formats::write_problem(&p.generated.problem);
        assert_eq!(text(&a), text(&b));
        assert_ne!(config.problem_seed(3, 1), config.problem_seed(3, 0));
        assert_ne!(config.problem_seed(2, 1), config.problem_seed(3, 1));
        let e = a.entry(&config, &problem_name(3, 1));
        assert_eq!(e.problem, "level03/p001.g2o");
        assert!((e.sigma_theta - 0.03).abs() < 1e-15);
        assert!(a.optimum_report.converged);
        assert!(e.chi2_optimum < e.chi2_truth, "overfitting: the minimum lies below the truth");
        assert!(config.check().is_ok());
        assert!(RobustnessConfig { sigma_theta_step: 0.5, ..config }.check().is_err());
    }
}
