//! `mapbench backup` and `mapbench restore`: one tar.gz that holds a
//! consistent copy of the embedded database, the data dir's other files (the
//! public problems), the truth dir's files (hidden truth and optima), and a
//! manifest of every file's size and SHA-256.
//!
//! The database is copied with SQLite's `VACUUM INTO`, which reads it in one
//! transaction: a snapshot as of one moment, taken while a server and its
//! workers go on writing. The files are copied after it: a file is written
//! before the row that names it commits, so every file the snapshot names is
//! there (a file newer than the snapshot is carried along and harmless). On
//! PostgreSQL the database is the host's `pg_dump`; the archive then holds the
//! files only, and its manifest says so.
//!
//! A restore unpacks into folders beside the targets, checks every file
//! against the manifest, and only then puts them in place: a damaged archive
//! changes nothing. It refuses a target that holds anything unless `force`.

use std::io::{Read, Write};
use std::path::{Component, Path, PathBuf};

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::config::Paths;
use crate::db::Location;

/// The manifest's name in the archive (its last entry).
const MANIFEST: &str = "manifest.json";
/// Where the database, the data dir's files and the truth dir's files go in the archive.
const DATABASE: &str = "database/mapbench.db";
const DATA: &str = "data/";
const TRUTH: &str = "truth/";

/// What an archive holds.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Manifest {
    /// The archive's layout version.
    pub format: u32,
    /// Milliseconds since the epoch when the backup began.
    pub created_at: i64,
    pub evaluator_version: String,
    /// "sqlite" (in the archive) or "postgres" (not: use pg_dump).
    pub database: String,
    pub files: Vec<FileEntry>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FileEntry {
    pub path: String,
    pub bytes: u64,
    pub sha256: String,
}

/// Reads through to `inner` and hashes what it reads.
struct Hashing<R> {
    inner: R,
    hash: Sha256,
    bytes: u64,
}

impl<R: Read> Read for Hashing<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.hash.update(&buf[..n]);
        self.bytes += n as u64;
        Ok(n)
    }
}

/// The files under `dir`, as paths relative to it, sorted; `skip` leaves some out.
fn files_under(dir: &Path, skip: &dyn Fn(&Path) -> bool) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut todo = vec![dir.to_owned()];
    while let Some(d) = todo.pop() {
        let entries = match std::fs::read_dir(&d) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(e).with_context(|| format!("reading {}", d.display())),
        };
        for entry in entries {
            let entry = entry?;
            let path = entry.path();
            let kind = entry.file_type()?;
            if kind.is_dir() {
                todo.push(path);
            } else if kind.is_file() {
                let rel = path.strip_prefix(dir)?.to_owned();
                // Files being written (config::write_atomically's) are not yet files.
                let name = rel.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                let being_written = name.starts_with('.') && name.ends_with(".tmp");
                if !being_written && !skip(&rel) {
                    out.push(rel);
                }
            }
        }
    }
    out.sort();
    Ok(out)
}

/// The archive's name of a file: `/`-separated, UTF-8.
fn archive_name(prefix: &str, rel: &Path) -> anyhow::Result<String> {
    let parts: Option<Vec<&str>> = rel.components().map(|c| c.as_os_str().to_str()).collect();
    let parts = parts.with_context(|| format!("{}: a file name that is not UTF-8", rel.display()))?;
    Ok(format!("{prefix}{}", parts.join("/")))
}

fn append(
    tar: &mut tar::Builder<impl Write>,
    name: &str,
    file: &Path,
    manifest: &mut Vec<FileEntry>,
) -> anyhow::Result<()> {
    let f = std::fs::File::open(file).with_context(|| format!("opening {}", file.display()))?;
    let size = f.metadata()?.len();
    let mut header = tar::Header::new_gnu();
    header.set_size(size);
    header.set_mode(0o644);
    header.set_mtime(0);
    let mut reader = Hashing { inner: f.take(size), hash: Sha256::new(), bytes: 0 };
    tar.append_data(&mut header, name, &mut reader).with_context(|| format!("archiving {}", file.display()))?;
    manifest.push(FileEntry {
        path: name.to_owned(),
        bytes: reader.bytes,
        sha256: hex::encode(reader.hash.finalize()),
    });
    Ok(())
}

/// Writes the backup of `paths` to `out` (through a temporary file beside it).
pub async fn backup(paths: &Paths, out: &Path) -> anyhow::Result<Manifest> {
    let created_at = crate::db::now_ms();
    let dir = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let staging = tempfile::Builder::new().prefix(".mapbench-backup").tempdir_in(dir)?;
    let location = paths.database();
    let snapshot = staging.path().join("mapbench.db");
    let database = match &location {
        Location::Sqlite(file) => {
            if !file.is_file() {
                bail!("there is no database at {}", file.display());
            }
            let pool = crate::db::open(&location).await.with_context(|| format!("opening {}", location.redacted()))?;
            crate::db::vacuum_into(&pool, &snapshot).await.context("copying the database (VACUUM INTO)")?;
            pool.close().await;
            "sqlite"
        }
        Location::Postgres(_) => "postgres",
    };
    let sqlite_file = match &location {
        Location::Sqlite(f) => f.file_name().map(|n| n.to_string_lossy().into_owned()),
        Location::Postgres(_) => None,
    };
    let (data, truth) = (paths.data_dir.clone(), paths.truth_dir.clone());
    let out = out.to_owned();
    tokio::task::spawn_blocking(move || -> anyhow::Result<Manifest> {
        let tmp = out.with_extension("partial");
        let file = std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        let mut tar = tar::Builder::new(flate2::write::GzEncoder::new(file, flate2::Compression::fast()));
        let mut files = Vec::new();
        if database == "sqlite" {
            append(&mut tar, DATABASE, &snapshot, &mut files)?;
        }
        // The live database and its journal are the snapshot's business.
        let is_database = |rel: &Path| {
            let name = rel.to_string_lossy();
            sqlite_file.as_deref().is_some_and(|db| {
                rel.parent().is_none_or(|p| p.as_os_str().is_empty())
                    && (name == db || name == format!("{db}-wal") || name == format!("{db}-shm"))
            })
        };
        for rel in files_under(&data, &is_database)? {
            append(&mut tar, &archive_name(DATA, &rel)?, &data.join(&rel), &mut files)?;
        }
        for rel in files_under(&truth, &|_| false)? {
            append(&mut tar, &archive_name(TRUTH, &rel)?, &truth.join(&rel), &mut files)?;
        }
        let manifest = Manifest {
            format: 1,
            created_at,
            evaluator_version: mapbench_evaluator::VERSION.to_owned(),
            database: database.to_owned(),
            files,
        };
        let json = serde_json::to_vec_pretty(&manifest)?;
        let mut header = tar::Header::new_gnu();
        header.set_size(json.len() as u64);
        header.set_mode(0o644);
        tar.append_data(&mut header, MANIFEST, json.as_slice())?;
        let gz = tar.into_inner()?;
        gz.finish()?.sync_all()?;
        std::fs::rename(&tmp, &out).with_context(|| format!("moving the backup to {}", out.display()))?;
        drop(staging);
        Ok(manifest)
    })
    .await
    .context("the backup ended abnormally")?
}

/// Whether `dir` holds anything.
fn holds_anything(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|mut d| d.next().is_some())
}

/// A checked relative path from the archive (no absolute part, no `..`).
fn relative(name: &str) -> anyhow::Result<PathBuf> {
    let path = Path::new(name);
    if name.is_empty() || !path.components().all(|c| matches!(c, Component::Normal(_))) {
        bail!("the archive names '{name}': not a plain relative path");
    }
    Ok(path.to_owned())
}

/// Restores `archive` into `paths` (the SQLite file in the data dir).
/// Refuses targets that hold anything unless `force`.
pub fn restore(archive: &Path, paths: &Paths, force: bool) -> anyhow::Result<Manifest> {
    let Location::Sqlite(db_file) = paths.database() else {
        bail!("restore writes the embedded SQLite database: restore a PostgreSQL database with pg_restore or psql");
    };
    let db_name = match (db_file.parent(), db_file.file_name()) {
        (Some(parent), Some(name)) if parent == paths.data_dir => PathBuf::from(name),
        _ => bail!("restore puts the database in the data dir: leave out --database-url"),
    };
    for dir in [&paths.data_dir, &paths.truth_dir] {
        if holds_anything(dir) && !force {
            bail!(
                "{} is not empty: restore into empty folders, or pass --force to replace what is there",
                dir.display()
            );
        }
    }
    let staged = |dir: &Path| -> anyhow::Result<tempfile::TempDir> {
        let parent = dir.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent)?;
        Ok(tempfile::Builder::new().prefix(".mapbench-restore").tempdir_in(parent)?)
    };
    let (data, truth) = (staged(&paths.data_dir)?, staged(&paths.truth_dir)?);
    let file = std::fs::File::open(archive).with_context(|| format!("opening {}", archive.display()))?;
    let mut tar = tar::Archive::new(flate2::read::GzDecoder::new(file));
    let mut found = Vec::new();
    let mut manifest: Option<Manifest> = None;
    for entry in tar.entries().context("not a readable tar.gz archive")? {
        let mut entry = entry.context("not a readable tar.gz archive")?;
        let name = String::from_utf8_lossy(&entry.path_bytes()).into_owned();
        if !entry.header().entry_type().is_file() {
            bail!("the archive's entry '{name}' is not a file");
        }
        if name == MANIFEST {
            let mut json = Vec::new();
            entry.read_to_end(&mut json)?;
            manifest = Some(serde_json::from_slice(&json).context("the manifest does not read")?);
            continue;
        }
        let target = if name == DATABASE {
            data.path().join(&db_name)
        } else if let Some(rel) = name.strip_prefix(DATA) {
            data.path().join(relative(rel)?)
        } else if let Some(rel) = name.strip_prefix(TRUTH) {
            truth.path().join(relative(rel)?)
        } else {
            bail!("the archive's entry '{name}' is not a mapbench backup's");
        };
        if let Some(parent) = target.parent() {
            std::fs::create_dir_all(parent)?;
        }
        let mut out = std::fs::File::create(&target).with_context(|| format!("writing {}", target.display()))?;
        let mut reader = Hashing { inner: &mut entry, hash: Sha256::new(), bytes: 0 };
        std::io::copy(&mut reader, &mut out).with_context(|| format!("unpacking '{name}'"))?;
        out.sync_all()?;
        found.push(FileEntry { path: name, bytes: reader.bytes, sha256: hex::encode(reader.hash.finalize()) });
    }
    let Some(manifest) = manifest else { bail!("the archive has no {MANIFEST}: not a complete mapbench backup") };
    if manifest.files != found {
        let differs = manifest
            .files
            .iter()
            .find(|f| !found.contains(f))
            .map(|f| f.path.clone())
            .or_else(|| found.iter().find(|f| !manifest.files.contains(f)).map(|f| f.path.clone()))
            .unwrap_or_default();
        bail!("the archive does not match its manifest (first at '{differs}'): nothing was restored");
    }
    if manifest.database != "sqlite" {
        bail!("the archive holds no database (it was taken on PostgreSQL): restore that with pg_restore");
    }
    for (staging, dir) in [(data, &paths.data_dir), (truth, &paths.truth_dir)] {
        if dir.exists() {
            std::fs::remove_dir_all(dir).with_context(|| format!("clearing {}", dir.display()))?;
        }
        std::fs::rename(staging.keep(), dir)
            .with_context(|| format!("moving the restored files to {}", dir.display()))?;
    }
    Ok(manifest)
}
