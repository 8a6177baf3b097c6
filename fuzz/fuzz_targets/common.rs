//! Shared by the fuzz targets: the file name, the error check, the split point.

use mapbench_evaluator::ParseError;

/// The file name the targets hand to the readers.
pub const FILE: &str = "fuzz/input";

/// Every error names the file first and gives a reason.
pub fn check(e: &ParseError) {
    let s = e.to_string();
    assert!(s.starts_with(FILE) && !e.reason.trim().is_empty(), "badly formed error: {s:?}");
}

/// Where to cut the input in two for the chunked readers: a hash of its
/// first bytes, so that the input stays a plain file (seeds are the real
/// datasets) and a mutation near its start moves the cut.
pub fn split(data: &[u8]) -> usize {
    let h = data.iter().take(64).fold(0usize, |h, &b| h.wrapping_mul(31).wrapping_add(usize::from(b)));
    h % (data.len() + 1)
}

/// A whole read and a chunked read of the same bytes: both fail, or both succeed.
pub fn agree<T, U>(whole: &Result<T, ParseError>, chunked: &Result<U, ParseError>) {
    match (whole, chunked) {
        (Ok(_), Ok(_)) => {}
        (Err(_), Err(e)) => check(e),
        (Ok(_), Err(e)) => panic!("whole input reads, chunked read fails: {e}"),
        (Err(e), Ok(_)) => panic!("chunked read succeeds, whole input fails: {e}"),
    }
}
