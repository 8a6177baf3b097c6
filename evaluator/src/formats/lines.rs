//! Splitting a text file into significant lines and fields.

use crate::error::ParseError;

/// The most fields a line of any supported tag has (EDGE_SE3:QUAT: tag + 30).
pub const MAX_FIELDS: usize = 32;

/// One significant line: its 1-based number and its whitespace-separated fields.
#[derive(Debug)]
pub struct Line<'a> {
    pub number: usize,
    pub fields: [&'a str; MAX_FIELDS],
    pub len: usize,
}

impl<'a> Line<'a> {
    pub fn tag(&self) -> &'a str {
        self.fields[0]
    }
    /// The fields after the tag.
    pub fn args(&self) -> &[&'a str] {
        &self.fields[1..self.len]
    }
}

/// The bytes as text, or an error naming the line of the first byte that is
/// not UTF-8; the bytes start at line `first_line` of the file.
pub fn as_text<'a>(file: &str, bytes: &'a [u8], first_line: usize) -> Result<&'a str, ParseError> {
    std::str::from_utf8(bytes).map_err(|e| {
        let at = e.valid_up_to();
        let line = bytes[..at].iter().filter(|&&b| b == b'\n').count() + first_line;
        ParseError::new(file, line, "not a text file: invalid UTF-8")
    })
}

/// Splits a stream of chunks into whole lines: bytes after the last newline
/// wait for the next chunk.
#[derive(Debug, Default)]
pub struct LineChunks {
    carry: Vec<u8>,
    /// The file's line number of the next line to be handed out.
    pub next_line: usize,
}

impl LineChunks {
    pub fn new() -> Self {
        LineChunks { carry: Vec::new(), next_line: 1 }
    }

    /// Calls `f` with the whole lines that `chunk` completes (and their first
    /// line number): first the line that the carried bytes start, if any, on
    /// its own, then the chunk's whole lines in place (never copied).
    pub fn feed<E>(&mut self, chunk: &[u8], mut f: impl FnMut(&[u8], usize) -> Result<(), E>) -> Result<(), E> {
        let Some(last_nl) = memchr::memrchr(b'\n', chunk) else {
            self.carry.extend_from_slice(chunk);
            return Ok(());
        };
        let (mut whole, rest) = chunk.split_at(last_nl + 1);
        if !self.carry.is_empty() {
            let first_nl = memchr::memchr(b'\n', whole).unwrap_or(last_nl);
            let (end_of_carried, after) = whole.split_at(first_nl + 1);
            self.carry.extend_from_slice(end_of_carried);
            let line = self.next_line;
            self.next_line += 1;
            f(&self.carry, line)?;
            self.carry.clear();
            whole = after;
        }
        if !whole.is_empty() {
            let first = self.next_line;
            self.next_line += memchr::memchr_iter(b'\n', whole).count();
            f(whole, first)?;
        }
        self.carry.extend_from_slice(rest);
        Ok(())
    }

    /// Hands out the last line if the stream did not end with a newline.
    pub fn finish<E>(&mut self, mut f: impl FnMut(&[u8], usize) -> Result<(), E>) -> Result<(), E> {
        if !self.carry.is_empty() {
            let rest = std::mem::take(&mut self.carry);
            f(&rest, self.next_line)?;
            self.next_line += 1;
        }
        Ok(())
    }
}

/// Whether a byte separates fields within a line: ASCII whitespace but '\n'
/// (so CR, tab and form feed do; vertical tab does not).
pub(super) fn is_blank(b: u8) -> bool {
    b != b'\n' && b.is_ascii_whitespace()
}

/// Calls `f` for every line that is not blank and not a `#` comment; the
/// first line of `text` is line `first_line` of the file.
/// CRLF line ends are fine. A line with more than [`MAX_FIELDS`] fields is an error.
pub fn for_each_line<'a>(
    file: &str,
    text: &'a str,
    first_line: usize,
    mut f: impl FnMut(&Line<'a>) -> Result<(), ParseError>,
) -> Result<(), ParseError> {
    // One pass over the bytes: the same lines and fields as splitting at
    // '\n' and then with `split_ascii_whitespace`, without reading every byte twice.
    let bytes = text.as_bytes();
    let end = bytes.len();
    let mut line = Line { number: 0, fields: [""; MAX_FIELDS], len: 0 };
    let mut number = first_line;
    let mut i = 0;
    while i < end {
        // At the start of line `number`.
        line.len = 0;
        loop {
            while i < end && is_blank(bytes[i]) {
                i += 1;
            }
            if i == end || bytes[i] == b'\n' {
                break;
            }
            let start = i;
            i = field_end(bytes, i);
            // Both ends are at ASCII bytes (or the end), so on character boundaries.
            let field = &text[start..i];
            if line.len == 0 && field.starts_with('#') {
                // A comment: the rest of the line does not matter.
                i += bytes[i..].iter().position(|&b| b == b'\n').unwrap_or(end - i);
                break;
            }
            if line.len == MAX_FIELDS {
                return Err(ParseError::new(file, number, format!("{}: too many fields", line.fields[0])));
            }
            line.fields[line.len] = field;
            line.len += 1;
        }
        if line.len > 0 {
            line.number = number;
            f(&line)?;
        }
        // Past the '\n' (or the end).
        i += 1;
        number += 1;
    }
    Ok(())
}

/// The index of the first ASCII whitespace byte at or after `i` (or the
/// length): the end of a field. Eight bytes at a time: a word flags its bytes
/// below 0x21, and the lowest flag is exact (borrows only move upwards); a
/// flagged byte that is not whitespace (a control character) is part of the
/// field, and the search goes on after it.
fn field_end(bytes: &[u8], mut i: usize) -> usize {
    const ONES: u64 = 0x0101_0101_0101_0101;
    const HIGH: u64 = 0x8080_8080_8080_8080;
    while let Some(word) = bytes.get(i..).and_then(<[u8]>::first_chunk::<8>) {
        let w = u64::from_le_bytes(*word);
        let below = w.wrapping_sub(0x21 * ONES) & !w & HIGH;
        if below == 0 {
            i += 8;
            continue;
        }
        let k = i + (below.trailing_zeros() / 8) as usize;
        if bytes[k].is_ascii_whitespace() {
            return k;
        }
        i = k + 1;
    }
    while i < bytes.len() && !bytes[i].is_ascii_whitespace() {
        i += 1;
    }
    i
}

/// Reads the fields of one line with errors that say which field and why.
#[derive(Debug)]
pub struct Fields<'l, 'a> {
    file: &'l str,
    line: &'l Line<'a>,
}

impl<'l, 'a> Fields<'l, 'a> {
    /// Checks the field count: `expected` values after the tag.
    pub fn exact(file: &'l str, line: &'l Line<'a>, expected: usize) -> Result<Self, ParseError> {
        let got = line.len - 1;
        if got != expected {
            return Err(ParseError::new(
                file,
                line.number,
                format!("{} needs {expected} fields after the tag, found {got}", line.tag()),
            ));
        }
        Ok(Fields { file, line })
    }

    pub fn error(&self, reason: impl Into<String>) -> ParseError {
        ParseError::new(self.file, self.line.number, reason)
    }

    /// Field `k` (1-based, after the tag) as a vertex id.
    pub fn id(&self, k: usize) -> Result<u64, ParseError> {
        let s = self.line.fields[k];
        s.parse::<u64>().map_err(|_| {
            self.error(format!(
                "{} field {k} ('{}') is not a vertex id (a non-negative integer)",
                self.line.tag(),
                clip(s)
            ))
        })
    }

    /// Field `k` (1-based, after the tag) as a finite number.
    pub fn num(&self, k: usize) -> Result<f64, ParseError> {
        let s = self.line.fields[k];
        // fast-float2 reads the same numbers as str::parse (shortest round-trip
        // decimal in, the nearest f64 out), several times faster.
        match fast_float2::parse::<f64, _>(s) {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => Err(self.error(format!("{} field {k} ('{}') is not finite", self.line.tag(), clip(s)))),
            Err(_) => Err(self.error(format!("{} field {k} ('{}') is not a number", self.line.tag(), clip(s)))),
        }
    }

    /// `N` numbers starting at field `k`.
    pub fn nums<const N: usize>(&self, k: usize) -> Result<[f64; N], ParseError> {
        let mut out = [0.0; N];
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.num(k + i)?;
        }
        Ok(out)
    }
}

/// A field as it may be quoted in a message: at most 40 characters.
fn clip(s: &str) -> String {
    if s.chars().count() <= 40 { s.to_owned() } else { format!("{}...", s.chars().take(40).collect::<String>()) }
}
