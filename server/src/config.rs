//! Where things live: the data dir (database, public problem files) and the
//! truth dir (hidden truth and optima, never served).

use std::path::{Path, PathBuf};

/// The server's two directories.
#[derive(Debug, Clone)]
pub struct Paths {
    pub data_dir: PathBuf,
    pub truth_dir: PathBuf,
}

impl Paths {
    pub fn new(data_dir: impl Into<PathBuf>, truth_dir: impl Into<PathBuf>) -> Self {
        Paths { data_dir: data_dir.into(), truth_dir: truth_dir.into() }
    }

    /// The SQLite database.
    pub fn database(&self) -> PathBuf {
        self.data_dir.join("mapbench.db")
    }

    /// The folder of the public problem files.
    pub fn problems_dir(&self) -> PathBuf {
        self.data_dir.join("problems")
    }

    /// A dataset's problem file, relative name as stored in `datasets.problem_file`.
    pub fn problem_file_name(slug: &str) -> String {
        format!("{slug}.g2o")
    }

    pub fn problem(&self, problem_file: &str) -> PathBuf {
        self.problems_dir().join(problem_file)
    }

    /// Creates both directories.
    pub fn create(&self) -> std::io::Result<()> {
        std::fs::create_dir_all(self.problems_dir())?;
        std::fs::create_dir_all(&self.truth_dir)
    }
}

/// Writes `bytes` to `path` through a temporary file in the same folder, so
/// that a crash never leaves a half-written file under the final name.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}
