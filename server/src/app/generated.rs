//! A generated dataset before it is stored: what the default suites and a
//! planned suite's batches (`app::planned`) are made of, and how it becomes
//! an import's files.

use mapbench_evaluator::generate::Generated;
use mapbench_evaluator::generate::robustness::{RobustnessConfig, robustness_problem};

use crate::app::import::DatasetFiles;

/// One generated dataset.
#[derive(Debug)]
pub struct GeneratedDataset {
    pub slug: String,
    pub description: String,
    pub generated: Generated,
    pub training: bool,
    pub noise_level: Option<f64>,
    /// An outlier dataset's inlier set (its problem has false loop closures),
    /// and the ratio and kind they were made with.
    pub inliers: Option<Vec<bool>>,
    pub outliers: Option<(f64, mapbench_evaluator::generate::outliers::Kind)>,
}

/// One robustness problem: level `level` (1-based), problem `index`, named
/// `{prefix}-l{level}-p{index}` (dataset slugs are unique across suites).
pub fn robustness_dataset(
    config: &RobustnessConfig,
    prefix: &str,
    level: usize,
    index: usize,
) -> anyhow::Result<GeneratedDataset> {
    let p = robustness_problem(config, level, index)?;
    Ok(GeneratedDataset {
        slug: format!("{prefix}-l{level}-p{index}"),
        description: format!("noise level {level}: rotation sigma {:.3} rad, {} poses", p.sigma_theta, config.poses),
        generated: p.generated,
        training: false,
        noise_level: Some(p.sigma_theta),
        inliers: None,
        outliers: None,
    })
}

/// The files an import writes for `d`.
pub(crate) fn files_of(d: &GeneratedDataset) -> DatasetFiles<'_> {
    DatasetFiles {
        slug: &d.slug,
        description: &d.description,
        problem: &d.generated.problem,
        truth: Some(&d.generated.truth),
        inliers: d.inliers.as_deref(),
        outliers: d.outliers,
        source_format: "g2o",
        training: d.training,
        noise_level: d.noise_level,
        owner: None,
    }
}
