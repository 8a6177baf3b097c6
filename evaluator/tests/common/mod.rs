//! Shared by the integration tests: where the real datasets are.

#![allow(dead_code)]

use std::path::PathBuf;

/// `$MAPBENCH_DATASETS`, or `../shared/datasets` beside the checkout; `None`
/// (and a message saying so) when neither exists.
pub fn datasets_dir() -> Option<PathBuf> {
    let candidates = [
        std::env::var_os("MAPBENCH_DATASETS").map(PathBuf::from),
        Some(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/datasets")),
    ];
    for dir in candidates.into_iter().flatten() {
        if dir.join("SOURCES.md").is_file() {
            return Some(dir);
        }
    }
    eprintln!("skipping: no datasets (set MAPBENCH_DATASETS or put them at ../shared/datasets)");
    None
}

/// The folder of the golden files.
pub fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}
