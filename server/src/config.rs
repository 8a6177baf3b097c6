//! Where things live: the data dir (the embedded database, public problem
//! files), the truth dir (hidden truth and optima, never served), and the
//! database when it is elsewhere (PostgreSQL).

use std::path::{Path, PathBuf};

use crate::db::Location;

/// The server's two directories, and its database.
#[derive(Debug, Clone)]
pub struct Paths {
    pub data_dir: PathBuf,
    pub truth_dir: PathBuf,
    /// `None`: the embedded SQLite file under the data dir.
    pub database: Option<Location>,
}

impl Paths {
    pub fn new(data_dir: impl Into<PathBuf>, truth_dir: impl Into<PathBuf>) -> Self {
        Paths { data_dir: data_dir.into(), truth_dir: truth_dir.into(), database: None }
    }

    /// The same dirs with the database elsewhere (`--database-url`).
    pub fn with_database(self, database: Location) -> Self {
        Paths { database: Some(database), ..self }
    }

    /// The database: the one named, or SQLite's `mapbench.db` in the data dir.
    pub fn database(&self) -> Location {
        self.database.clone().unwrap_or_else(|| Location::Sqlite(self.data_dir.join("mapbench.db")))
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
