//! The folder of posteriors (with their timings and traces) sorted and packed into one zip.

use std::collections::BTreeSet;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::cli::Failure;

/// What goes into the archive, what is missing, and what is left out.
#[derive(Debug, Default)]
pub(super) struct Packed {
    /// (path in the archive, file on disk), sorted by path.
    pub(super) files: Vec<(String, PathBuf)>,
    pub(super) missing: Vec<String>,
    pub(super) ignored: Vec<String>,
}

/// Picks the suite's files out of `dir`.
pub(super) fn collect(dir: &Path, slugs: &[String]) -> Result<Packed, Failure> {
    let read = |d: &Path| -> Result<Vec<(String, PathBuf)>, Failure> {
        let mut names = Vec::new();
        for entry in std::fs::read_dir(d).map_err(|e| Failure::Input(format!("{}: {e}", d.display())))? {
            let entry = entry.map_err(|e| Failure::Input(format!("{}: {e}", d.display())))?;
            names.push((entry.file_name().to_string_lossy().into_owned(), entry.path()));
        }
        names.sort();
        Ok(names)
    };
    let slug_set: BTreeSet<&str> = slugs.iter().map(String::as_str).collect();
    let mut packed = Packed::default();
    let mut posteriors = BTreeSet::new();
    for (name, path) in read(dir)? {
        if path.is_dir() {
            if let Some(slug) = name.strip_suffix(".trace").filter(|s| slug_set.contains(s)) {
                for (file, p) in read(&path)? {
                    if p.is_file() && file.ends_with(".g2o") {
                        packed.files.push((format!("{slug}.trace/{file}"), p));
                    } else {
                        packed.ignored.push(format!("{name}/{file} (a trace holds <name>.g2o files only)"));
                    }
                }
            } else {
                packed.ignored.push(format!("{name}/ (not a trace folder of the suite's datasets)"));
            }
            continue;
        }
        let slug = [".g2o", ".steps.csv", ".trace.csv", ".weights.csv"]
            .iter()
            .find_map(|ext| name.strip_suffix(ext).map(|s| (s, *ext)))
            .filter(|(s, _)| slug_set.contains(s));
        match slug {
            Some((s, ext)) if path.is_file() => {
                if ext == ".g2o" {
                    posteriors.insert(s.to_owned());
                }
                packed.files.push((name, path));
            }
            _ => packed.ignored.push(format!("{name} (not a file for the suite's datasets)")),
        }
    }
    packed.missing = slugs.iter().filter(|s| !posteriors.contains(*s)).cloned().collect();
    packed.files.sort();
    Ok(packed)
}

/// A zip of the files, deflated.
pub(super) fn zip(files: &[(String, PathBuf)]) -> Result<Vec<u8>, Failure> {
    let zip_error = |e: zip::result::ZipError| Failure::Internal(format!("writing the zip: {e}"));
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated).large_file(true);
    for (name, path) in files {
        let bytes = std::fs::read(path).map_err(|e| Failure::Input(format!("{}: {e}", path.display())))?;
        w.start_file(name.as_str(), options).map_err(zip_error)?;
        w.write_all(&bytes).map_err(|e| Failure::Internal(format!("writing the zip: {e}")))?;
    }
    Ok(w.finish().map_err(zip_error)?.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_folder_is_sorted_into_files_missing_and_ignored() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        for f in ["a.g2o", "a.steps.csv", "a.trace.csv", "a.weights.csv", "notes.txt", "c.g2o", "a.truth.g2o"] {
            std::fs::write(d.join(f), "x").unwrap();
        }
        std::fs::create_dir(d.join("a.trace")).unwrap();
        std::fs::write(d.join("a.trace/0.g2o"), "x").unwrap();
        std::fs::write(d.join("a.trace/readme"), "x").unwrap();
        std::fs::create_dir(d.join("other")).unwrap();
        let p = collect(d, &["a".into(), "b".into()]).unwrap();
        let names: Vec<&str> = p.files.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["a.g2o", "a.steps.csv", "a.trace.csv", "a.trace/0.g2o", "a.weights.csv"]);
        assert_eq!(p.missing, ["b"]);
        assert_eq!(p.ignored.len(), 5, "{:?}", p.ignored);
        let zipped = zip(&p.files).unwrap();
        let z = zip::ZipArchive::new(std::io::Cursor::new(zipped)).unwrap();
        assert_eq!(z.len(), 5);
    }
}
