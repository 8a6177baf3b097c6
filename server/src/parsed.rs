//! Parsed problem and reference files, kept in memory for the process.
//!
//! Every upload's check parses its datasets' problems, and every scoring
//! parses the problem again with its hidden references (truth, optimum, clean
//! optimum): under load that was a quarter of the server's CPU (BENCHMARKS.md
//! section 15), for files that change only when a dataset is imported or
//! prepared again. So a parsed file is kept and shared, keyed by its path and
//! its identity on disk (device, inode, length, modification time): the
//! server replaces a file by renaming a new one over it (`write_atomically`),
//! which gives it a new inode, so an entry is never used for a file that has
//! changed since it was parsed; a file that is gone is reported gone, as
//! before. The files held are bounded by their size on disk, the least
//! recently used going first. What is kept is what the worker would have read
//! itself, in the same process, so nothing hidden goes anywhere new.

use std::collections::HashMap;
use std::fs::Metadata;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock, Weak};
use std::time::SystemTime;

use mapbench_evaluator::{Estimate, EvalError, EvaluationBase, Format, Named, ParseError, PoseGraph};

/// The files' total size on disk each kind's cache holds at most.
const BUDGET_BYTES: u64 = 256 << 20;

/// A file's identity on disk: any change to it (a rename over it, a write) changes this.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Stamp {
    device: u64,
    inode: u64,
    len: u64,
    modified: Option<SystemTime>,
}

impl Stamp {
    fn of(m: &Metadata) -> Self {
        #[cfg(unix)]
        let (device, inode) = {
            use std::os::unix::fs::MetadataExt;
            (m.dev(), m.ino())
        };
        #[cfg(not(unix))]
        let (device, inode) = (0, 0);
        Stamp { device, inode, len: m.len(), modified: m.modified().ok() }
    }
}

struct Entry<T> {
    stamp: Stamp,
    value: Arc<T>,
    /// When it was last used, on the cache's own counter.
    used: u64,
}

/// Parsed files of one kind, by path.
struct Cache<T> {
    entries: HashMap<PathBuf, Entry<T>>,
    bytes: u64,
    clock: u64,
}

impl<T> Default for Cache<T> {
    fn default() -> Self {
        Cache { entries: HashMap::new(), bytes: 0, clock: 0 }
    }
}

impl<T> Cache<T> {
    fn get(&mut self, path: &Path, stamp: Stamp) -> Option<Arc<T>> {
        self.clock += 1;
        let clock = self.clock;
        let entry = self.entries.get_mut(path)?;
        if entry.stamp != stamp {
            return None;
        }
        entry.used = clock;
        Some(entry.value.clone())
    }

    fn insert(&mut self, path: &Path, stamp: Stamp, value: Arc<T>, budget: u64) {
        if stamp.len > budget {
            return;
        }
        self.clock += 1;
        if let Some(old) = self.entries.insert(path.to_owned(), Entry { stamp, value, used: self.clock }) {
            self.bytes -= old.stamp.len;
        }
        self.bytes += stamp.len;
        while self.bytes > budget {
            let Some(oldest) = self.entries.iter().min_by_key(|(_, e)| e.used).map(|(p, _)| p.clone()) else { break };
            if let Some(e) = self.entries.remove(&oldest) {
                self.bytes -= e.stamp.len;
            }
        }
    }
}

/// The file's value from `cache`, or `parse`d and kept; `None` when the file
/// does not exist (or `parse` found it gone).
fn shared<T>(
    cache: &Mutex<Cache<T>>,
    path: &Path,
    name: &str,
    parse: impl FnOnce() -> Result<Option<T>, ParseError>,
) -> Result<Option<Arc<T>>, ParseError> {
    let stamp = match std::fs::metadata(path) {
        Ok(m) => Stamp::of(&m),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(ParseError::new(name, 0, format!("cannot read: {}", e.kind()))),
    };
    // A poisoned lock only means another thread panicked while holding it: the map is still whole.
    if let Some(v) = cache.lock().unwrap_or_else(|e| e.into_inner()).get(path, stamp) {
        return Ok(Some(v));
    }
    // Parsed outside the lock. The stamp is the one taken before reading, so a
    // file replaced meanwhile does not match it next time and is parsed again.
    let Some(value) = parse()? else { return Ok(None) };
    let value = Arc::new(value);
    cache.lock().unwrap_or_else(|e| e.into_inner()).insert(path, stamp, value.clone(), BUDGET_BYTES);
    Ok(Some(value))
}

/// A dataset's problem file (g2o), shared.
pub fn problem(path: &Path) -> Result<Arc<PoseGraph>, ParseError> {
    static PROBLEMS: OnceLock<Mutex<Cache<PoseGraph>>> = OnceLock::new();
    let name = path.display().to_string();
    let parse = || crate::files::read_problem(path, Some(Format::G2o)).map(Some);
    shared(PROBLEMS.get_or_init(Default::default), path, &name, parse)?
        .ok_or_else(|| ParseError::new(&name, 0, "cannot open: the file does not exist"))
}

/// An estimate file (g2o vertex lines), named `name` in errors, shared;
/// `None` when it does not exist.
pub fn estimate(path: &Path, name: &str) -> Result<Option<Arc<Estimate>>, ParseError> {
    static ESTIMATES: OnceLock<Mutex<Cache<Estimate>>> = OnceLock::new();
    let parse = || match std::fs::read(path) {
        Ok(bytes) => mapbench_evaluator::read_estimate(name, &bytes, Some(Format::G2o)).map(Some),
        // Removed between the look and the read: gone, as if it had never been there.
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(ParseError::new(name, 0, format!("cannot read: {}", e.kind()))),
    };
    shared(ESTIMATES.get_or_init(Default::default), path, name, parse)
}

/// How many problems' [`prepared`] parts are kept.
const PREPARED_ENTRIES: usize = 64;

/// One [`prepared`] part and the parsed files it was computed from. Holding
/// a `Weak` keeps each file's allocation, so no other parse can take its
/// address while the entry exists: the same pointer is the same parse.
struct PreparedEntry {
    problem: Weak<PoseGraph>,
    truth: Option<Weak<Estimate>>,
    optimum: Option<Weak<Estimate>>,
    value: Arc<EvaluationBase>,
}

impl PreparedEntry {
    fn is_for(&self, problem: &Arc<PoseGraph>, truth: Option<&Arc<Estimate>>, optimum: Option<&Arc<Estimate>>) -> bool {
        fn same<T>(w: Option<&Weak<T>>, a: Option<&Arc<T>>) -> bool {
            match (w, a) {
                (Some(w), Some(a)) => std::ptr::eq(w.as_ptr(), Arc::as_ptr(a)),
                (None, None) => true,
                _ => false,
            }
        }
        std::ptr::eq(self.problem.as_ptr(), Arc::as_ptr(problem))
            && same(self.truth.as_ref(), truth)
            && same(self.optimum.as_ref(), optimum)
    }

    /// Whether every file it was computed from is still held by the caches (or a caller).
    fn alive(&self) -> bool {
        let alive = |w: &Option<Weak<Estimate>>| w.as_ref().is_none_or(|w| w.strong_count() > 0);
        self.problem.strong_count() > 0 && alive(&self.truth) && alive(&self.optimum)
    }
}

/// The part of scoring on `problem` against `truth` and `optimum` that every
/// submission shares (the problem's numbers, each reference's chi2: see
/// [`EvaluationBase`]), computed once for these parses. A file parsed again (it
/// changed, or left the cache) is a new parse, so its part is computed again.
pub fn prepared(
    problem: &Arc<PoseGraph>,
    truth: Option<&Arc<Estimate>>,
    optimum: Option<&Arc<Estimate>>,
) -> Result<Arc<EvaluationBase>, EvalError> {
    static PREPARED: OnceLock<Mutex<Vec<PreparedEntry>>> = OnceLock::new();
    let cache = PREPARED.get_or_init(Default::default);
    let found = {
        let entries = cache.lock().unwrap_or_else(|e| e.into_inner());
        entries.iter().find(|e| e.is_for(problem, truth, optimum)).map(|e| e.value.clone())
    };
    if let Some(value) = found {
        return Ok(value);
    }
    let truth_named = truth.map(|t| Named { name: "truth", estimate: t });
    let optimum_named = optimum.map(|o| Named { name: "optimum", estimate: o });
    let value = Arc::new(mapbench_evaluator::prepare(problem, truth_named, optimum_named)?);
    let mut entries = cache.lock().unwrap_or_else(|e| e.into_inner());
    entries.retain(PreparedEntry::alive);
    if entries.len() >= PREPARED_ENTRIES {
        entries.remove(0);
    }
    entries.push(PreparedEntry {
        problem: Arc::downgrade(problem),
        truth: truth.map(Arc::downgrade),
        optimum: optimum.map(Arc::downgrade),
        value: value.clone(),
    });
    Ok(value)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::panic)]
    use super::*;
    use crate::config::write_atomically;

    const PROBLEM: &str = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n";

    #[test]
    fn a_file_is_parsed_once_until_it_is_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.g2o");
        write_atomically(&path, PROBLEM.as_bytes()).unwrap();
        let a = problem(&path).unwrap();
        let b = problem(&path).unwrap();
        assert!(Arc::ptr_eq(&a, &b), "the second read is the first's parse");
        // Replaced as the server replaces files: parsed again, and the new content is what is seen.
        write_atomically(&path, format!("{PROBLEM}VERTEX_SE2 2 2 0 0\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n").as_bytes())
            .unwrap();
        let c = problem(&path).unwrap();
        assert!(!Arc::ptr_eq(&a, &c));
        assert_eq!(c.vertex_count(), 3);
        // Written in place (not renamed): the length changes, and so does the entry.
        std::fs::write(&path, PROBLEM).unwrap();
        assert_eq!(problem(&path).unwrap().vertex_count(), 2);
    }

    #[test]
    fn a_missing_estimate_is_none_and_a_bad_one_is_an_error_named_by_its_role() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.optimum.g2o");
        assert!(estimate(&path, "optimum").unwrap().is_none());
        write_atomically(&path, b"VERTEX_SE2 0 0 0 zero\n").unwrap();
        let e = estimate(&path, "optimum").unwrap_err();
        assert_eq!(e.file, "optimum", "{e}");
        write_atomically(&path, b"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n").unwrap();
        let first = estimate(&path, "optimum").unwrap().unwrap();
        assert!(Arc::ptr_eq(&first, &estimate(&path, "optimum").unwrap().unwrap()));
        std::fs::remove_file(&path).unwrap();
        assert!(estimate(&path, "optimum").unwrap().is_none(), "a removed file is gone, not served from memory");
        assert!(problem(&path).is_err());
    }

    #[test]
    fn the_prepared_part_is_computed_once_per_parse_of_its_files() {
        let dir = tempfile::tempdir().unwrap();
        let (p, t) = (dir.path().join("p.g2o"), dir.path().join("p.truth.g2o"));
        write_atomically(&p, PROBLEM.as_bytes()).unwrap();
        write_atomically(&t, b"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 2 0 0\n").unwrap();
        let (graph, truth) = (problem(&p).unwrap(), estimate(&t, "truth").unwrap().unwrap());
        let a = prepared(&graph, Some(&truth), None).unwrap();
        assert!(Arc::ptr_eq(&a, &prepared(&graph, Some(&truth), None).unwrap()), "computed once");
        let without = prepared(&graph, None, None).unwrap();
        assert!(!Arc::ptr_eq(&a, &without), "other references, another part");
        // The truth replaced: a new parse, and the part computed from it.
        write_atomically(&t, b"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n").unwrap();
        let moved = estimate(&t, "truth").unwrap().unwrap();
        let b = prepared(&graph, Some(&moved), None).unwrap();
        assert!(!Arc::ptr_eq(&a, &b));
        let fresh = mapbench_evaluator::prepare(&graph, Some(Named { name: "truth", estimate: &moved }), None).unwrap();
        assert_eq!(*b, fresh);
        assert_ne!(*a, *b, "the truth's chi2 moved with it");
    }

    #[test]
    fn the_least_recently_used_files_go_first_when_over_the_budget() {
        let dir = tempfile::tempdir().unwrap();
        let paths: Vec<PathBuf> = (0..3).map(|i| dir.path().join(format!("{i}.g2o"))).collect();
        let mut c = Cache::<Estimate>::default();
        let stamps: Vec<Stamp> = paths
            .iter()
            .map(|p| {
                write_atomically(p, PROBLEM.as_bytes()).unwrap();
                Stamp::of(&std::fs::metadata(p).unwrap())
            })
            .collect();
        let value = || Arc::new(mapbench_evaluator::read_estimate("e", b"VERTEX_SE2 0 0 0 0\n", None).unwrap());
        let len = stamps[0].len;
        let budget = 2 * len;
        c.insert(&paths[0], stamps[0], value(), budget);
        c.insert(&paths[1], stamps[1], value(), budget);
        assert!(c.get(&paths[0], stamps[0]).is_some());
        // The third pushes the least recently used (1, since 0 was just read) out.
        c.insert(&paths[2], stamps[2], value(), budget);
        assert!(c.get(&paths[1], stamps[1]).is_none());
        assert!(c.get(&paths[0], stamps[0]).is_some() && c.get(&paths[2], stamps[2]).is_some());
        assert_eq!(c.bytes, budget);
        // A file larger than the budget is not kept at all.
        c.insert(&paths[1], Stamp { len: budget + 1, ..stamps[1] }, value(), budget);
        assert!(c.get(&paths[1], Stamp { len: budget + 1, ..stamps[1] }).is_none());
        assert_eq!(c.entries.len(), 2);
    }
}
