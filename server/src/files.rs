//! Reading problem and estimate files from disk in chunks, so that a large
//! file is never in memory whole (the evaluator itself does no I/O).

use std::fs::File;
use std::io::Read;
use std::path::Path;

use mapbench_evaluator::formats::{Detector, Reader};
use mapbench_evaluator::{Estimate, Format, ParseError, PoseGraph};

// 128 KiB: the chunk is still in the core's L2 cache when the parser reads it
// after the copy out of the page cache (1 MiB chunks made `mapbench info` on a
// 240 MB file spend a third more time in the kernel; BENCHMARKS.md section 2).
const CHUNK: usize = 1 << 17;

/// Feeds the file to `feed` chunk by chunk until the end, or until `feed` answers `Ok(false)`.
fn stream(path: &Path, name: &str, mut feed: impl FnMut(&[u8]) -> Result<bool, ParseError>) -> Result<(), ParseError> {
    let mut file = File::open(path).map_err(|e| ParseError::new(name, 0, format!("cannot open: {e}")))?;
    let mut buf = vec![0u8; CHUNK];
    loop {
        let n = match file.read(&mut buf) {
            Ok(0) => return Ok(()),
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(ParseError::new(name, 0, format!("cannot read: {e}"))),
        };
        if !feed(&buf[..n])? {
            return Ok(());
        }
    }
}

/// The file's format: the one given, or the one its tags show.
pub fn format_of(path: &Path, name: &str, format: Option<Format>) -> Result<Format, ParseError> {
    if let Some(f) = format {
        return Ok(f);
    }
    // Usually the first chunk decides (a g2o file's first line does), so a large
    // file is not read twice.
    let mut detector = Detector::new(name);
    let mut decided = None;
    stream(path, name, |chunk| {
        detector.feed(chunk)?;
        decided = detector.decided();
        Ok(decided.is_none())
    })?;
    match decided {
        Some(f) => Ok(f),
        None => detector.finish(),
    }
}

/// Reads a problem file.
pub fn read_problem(path: &Path, format: Option<Format>) -> Result<PoseGraph, ParseError> {
    let name = path.display().to_string();
    let format = format_of(path, &name, format)?;
    let mut reader = Reader::problem(&name, format);
    stream(path, &name, |chunk| reader.feed(chunk).map(|()| true))?;
    reader.finish_problem()
}

/// Reads an estimate file (vertex lines only).
pub fn read_estimate(path: &Path, format: Option<Format>) -> Result<Estimate, ParseError> {
    let name = path.display().to_string();
    let format = format_of(path, &name, format).map_err(|e| {
        if e.line == 0 && !e.reason.starts_with("cannot") {
            ParseError::new(&name, 0, "no vertex lines: an estimate lists its vertices")
        } else {
            e
        }
    })?;
    let mut reader = Reader::estimate(&name, format);
    stream(path, &name, |chunk| reader.feed(chunk).map(|()| true))?;
    reader.finish_estimate()
}
