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
}

impl Hidden {
    fn suffix(self) -> &'static str {
        match self {
            Hidden::Truth => "truth",
            Hidden::Optimum => "optimum",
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
