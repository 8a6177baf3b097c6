//! The hidden files: a dataset's ground truth and optimum, under the truth
//! dir, named by the dataset's slug. Only the worker and the import command
//! read them; no route serves them (but a training dataset's truth, which is
//! public by definition).

use std::path::PathBuf;

use mapbench_evaluator::{Estimate, Format, ParseError, read_estimate};

use crate::config::{Paths, write_atomically};

/// Which hidden file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hidden {
    Truth,
    Optimum,
    /// The optimum of an outlier dataset's true edges alone (`evaluator::outliers::clean`).
    CleanOptimum,
}

impl Hidden {
    fn suffix(self) -> &'static str {
        match self {
            Hidden::Truth => "truth",
            Hidden::Optimum => "optimum",
            Hidden::CleanOptimum => "clean-optimum",
        }
    }
}

pub fn path(paths: &Paths, slug: &str, which: Hidden) -> PathBuf {
    paths.truth_dir.join(format!("{slug}.{}.g2o", which.suffix()))
}

/// Writes a hidden file (vertex lines, full precision).
pub fn write(paths: &Paths, slug: &str, which: Hidden, estimate: &Estimate) -> std::io::Result<()> {
    let text = mapbench_evaluator::formats::write_estimate(estimate);
    write_atomically(&path(paths, slug, which), text.as_bytes())
}

/// Removes a hidden file if it exists (a stale one must never be scored against).
pub fn remove(paths: &Paths, slug: &str, which: Hidden) -> std::io::Result<()> {
    match std::fs::remove_file(path(paths, slug, which)) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
        _ => Ok(()),
    }
}

/// Reads a hidden file, `None` when it does not exist. Errors name the file
/// only by its role ("truth", "optimum"), never by its path or contents.
pub fn read(paths: &Paths, slug: &str, which: Hidden) -> Result<Option<Estimate>, ParseError> {
    let p = path(paths, slug, which);
    let bytes = match std::fs::read(&p) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(ParseError::new(which.suffix(), 0, format!("cannot read: {}", e.kind()))),
    };
    read_estimate(which.suffix(), &bytes, Some(Format::G2o)).map(Some)
}

/// [`read`], parsed once for the process while the file stays the same (`crate::parsed`).
pub fn read_shared(paths: &Paths, slug: &str, which: Hidden) -> Result<Option<std::sync::Arc<Estimate>>, ParseError> {
    crate::parsed::estimate(&path(paths, slug, which), which.suffix())
}

/// Where an outlier dataset's inlier set is kept (one line per edge, 1 true, 0 false).
pub fn inliers_path(paths: &Paths, slug: &str) -> PathBuf {
    paths.truth_dir.join(format!("{slug}.inliers.txt"))
}

/// Keeps a dataset's inlier set under the truth dir.
pub fn write_inliers(paths: &Paths, slug: &str, inliers: &[bool]) -> std::io::Result<()> {
    write_atomically(&inliers_path(paths, slug), mapbench_evaluator::outliers::write_inliers(inliers).as_bytes())
}

/// Removes a dataset's inlier set if it has one.
pub fn remove_inliers(paths: &Paths, slug: &str) -> std::io::Result<()> {
    match std::fs::remove_file(inliers_path(paths, slug)) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
        _ => Ok(()),
    }
}

/// A dataset's inlier set for a problem of `edges` edges, `None` when it has
/// none. Errors name it only as "inliers".
pub fn read_inliers(paths: &Paths, slug: &str, edges: usize) -> Result<Option<Vec<bool>>, ParseError> {
    match std::fs::read(inliers_path(paths, slug)) {
        Ok(b) => mapbench_evaluator::outliers::read_inliers("inliers", &b, edges).map(Some),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(ParseError::new("inliers", 0, format!("cannot read: {}", e.kind()))),
    }
}
