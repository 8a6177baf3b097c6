//! Errors that name the file, the line and the reason.

use std::fmt;

/// A problem or estimate file that cannot be read: where and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseError {
    /// The file's name as the caller gave it.
    pub file: String,
    /// 1-based line, or 0 when the reason concerns the whole file.
    pub line: usize,
    pub reason: String,
}

impl ParseError {
    pub fn new(file: &str, line: usize, reason: impl Into<String>) -> Self {
        ParseError { file: file.to_owned(), line, reason: reason.into() }
    }
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line > 0 {
            write!(f, "{}:{}: {}", self.file, self.line, self.reason)
        } else {
            write!(f, "{}: {}", self.file, self.reason)
        }
    }
}

impl std::error::Error for ParseError {}

/// An estimate that does not fit its problem, or a metric that cannot be computed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EvalError {
    /// The estimate's vertices differ from the problem's: the first offenders are listed.
    #[error("{0}")]
    Mismatch(ParseError),
    /// The rigid alignment is not unique (for example all points coincide or are collinear in 3D).
    #[error("alignment is undefined: {0}")]
    DegenerateAlignment(String),
}
