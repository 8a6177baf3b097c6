//! What the bench binaries share.

use std::path::PathBuf;

/// The shared datasets: `$MAPBENCH_DATASETS`, or ../shared/datasets beside the checkout.
pub fn datasets_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("MAPBENCH_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/datasets"));
    dir.is_dir().then_some(dir)
}
