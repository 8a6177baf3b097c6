//! Reading and writing pose-graph files: g2o (2D and 3D), TORO 2D/3D
//! (HOG-Man), and iSAM text. DESIGN.md section 4 lists the tags and rules.
//!
//! Reading is strict: an unknown tag, a wrong field count, a non-finite
//! number, a zero quaternion, a duplicate vertex id or an edge to a missing
//! vertex is an error naming the file, the line and the reason. Nothing
//! panics on any input.

mod build;
pub mod convention;
mod fast;
pub mod lines;
pub mod records;
mod write;

use crate::error::ParseError;
use crate::graph::{Estimate, PoseGraph};

pub use write::{write_estimate, write_problem};

/// A file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Format {
    G2o,
    Toro,
    Isam,
}

impl Format {
    pub fn name(self) -> &'static str {
        match self {
            Format::G2o => "g2o",
            Format::Toro => "toro",
            Format::Isam => "isam",
        }
    }

    pub fn from_name(name: &str) -> Option<Format> {
        match name.to_ascii_lowercase().as_str() {
            "g2o" => Some(Format::G2o),
            "toro" | "hogman" | "graph" => Some(Format::Toro),
            "isam" => Some(Format::Isam),
            _ => None,
        }
    }
}

impl std::str::FromStr for Format {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Format::from_name(s).ok_or_else(|| format!("unknown format '{s}' (expected g2o, toro or isam)"))
    }
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Which format a file is in, from its tags.
///
/// g2o's tags are its own; VERTEX2, VERTEX3 and EQUIV are TORO's; ODOMETRY,
/// LANDMARK and POINT3 are iSAM's. A file of EDGE2/EDGE3 lines alone is
/// either TORO or iSAM (their information matrices mean different things), so
/// it needs an explicit format.
pub fn detect(file: &str, bytes: &[u8]) -> Result<Format, ParseError> {
    let mut d = Detector::new(file);
    d.feed(bytes)?;
    d.finish()
}

/// [`detect`] over a file that arrives in chunks of any size.
#[derive(Debug)]
pub struct Detector<'f> {
    file: &'f str,
    chunks: lines::LineChunks,
    /// The first line and tag of each format's own tags: g2o, TORO, iSAM.
    own: [Option<(usize, String)>; 3],
    shared: bool,
}

impl<'f> Detector<'f> {
    pub fn new(file: &'f str) -> Self {
        Detector { file, chunks: lines::LineChunks::new(), own: [None, None, None], shared: false }
    }

    pub fn feed(&mut self, chunk: &[u8]) -> Result<(), ParseError> {
        let Detector { file, chunks, own, shared } = self;
        chunks.feed(chunk, |bytes, first| scan_tags(file, bytes, first, own, shared))
    }

    /// The format, as soon as a tag of exactly one format has been seen. A
    /// caller streaming a large file may stop feeding here: a tag of another
    /// format further down is still refused, by the reader of this format,
    /// as an unknown tag on its line.
    pub fn decided(&self) -> Option<Format> {
        match self.own {
            [Some(_), None, None] => Some(Format::G2o),
            [None, Some(_), None] => Some(Format::Toro),
            [None, None, Some(_)] => Some(Format::Isam),
            _ => None,
        }
    }

    pub fn finish(mut self) -> Result<Format, ParseError> {
        let Detector { file, chunks, own, shared } = &mut self;
        chunks.finish(|bytes, first| scan_tags(file, bytes, first, own, shared))?;
        let formats = [Format::G2o, Format::Toro, Format::Isam];
        let seen: Vec<(Format, usize, &str)> = self
            .own
            .iter()
            .zip(formats)
            .filter_map(|(o, f)| o.as_ref().map(|(line, tag)| (f, *line, tag.as_str())))
            .collect();
        match seen.as_slice() {
            [] if self.shared => Err(ParseError::new(
                self.file,
                0,
                "EDGE2/EDGE3 lines without vertex lines may be TORO or iSAM (their information matrices differ); \
                 choose with --format toro or --format isam",
            )),
            [] => Err(ParseError::new(self.file, 0, "empty file: no vertex or edge lines")),
            [(f, _, _)] => Ok(*f),
            [(f1, l1, t1), (f2, l2, t2), ..] => Err(ParseError::new(
                self.file,
                *l2,
                format!(
                    "'{t2}' is a {} tag, but line {l1} has the {} tag '{t1}': one file, one format",
                    f2.name(),
                    f1.name()
                ),
            )),
        }
    }
}

fn scan_tags(
    file: &str,
    bytes: &[u8],
    first_line: usize,
    own: &mut [Option<(usize, String)>; 3],
    shared: &mut bool,
) -> Result<(), ParseError> {
    let text = lines::as_text(file, bytes, first_line)?;
    for (i, raw) in text.split('\n').enumerate() {
        let Some(tag) = raw.split_ascii_whitespace().next() else { continue };
        if tag.starts_with('#') {
            continue;
        }
        let slot = match tag {
            "EDGE2" | "EDGE3" => {
                *shared = true;
                continue;
            }
            "VERTEX2" | "VERTEX3" | "EQUIV" => 1,
            "ODOMETRY" | "LANDMARK" | "POINT3" => 2,
            t if records::known_tags(Format::G2o).contains(&t) => 0,
            _ => {
                return Err(ParseError::new(
                    file,
                    first_line + i,
                    format!("unknown tag '{}': not a g2o, TORO or iSAM line", clip(tag)),
                ));
            }
        };
        if own[slot].is_none() {
            own[slot] = Some((first_line + i, tag.to_owned()));
        }
    }
    Ok(())
}

fn clip(s: &str) -> String {
    s.chars().take(40).map(|c| if c.is_control() { '?' } else { c }).collect()
}

/// What a reader keeps of a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Keep {
    /// Everything: a problem.
    All,
    /// Vertex lines only: an estimate (edge lines are not read).
    Vertices,
}

/// Reads a file of a known format that arrives in chunks of any size, so that
/// a large file never has to be in memory whole.
#[derive(Debug)]
pub struct Reader<'f> {
    file: &'f str,
    format: Format,
    keep: Keep,
    chunks: lines::LineChunks,
    builder: build::Builder<'f>,
    repeats: fast::Repeats,
}

impl<'f> Reader<'f> {
    /// A reader for a problem: vertices, edges, FIX, EQUIV, parameters.
    pub fn problem(file: &'f str, format: Format) -> Self {
        Self::new(file, format, Keep::All)
    }

    /// A reader for an estimate: vertex lines only.
    pub fn estimate(file: &'f str, format: Format) -> Self {
        Self::new(file, format, Keep::Vertices)
    }

    /// Refuses an estimate of more than `n` vertices at its first vertex
    /// over (an estimate of a problem of `n` vertices).
    pub fn at_most(mut self, n: usize) -> Self {
        self.builder.at_most(n);
        self
    }

    fn new(file: &'f str, format: Format, keep: Keep) -> Self {
        let mode = if keep == Keep::All { build::Mode::Problem } else { build::Mode::Estimate };
        Reader {
            file,
            format,
            keep,
            chunks: lines::LineChunks::new(),
            builder: build::Builder::new(file, mode),
            repeats: fast::Repeats::default(),
        }
    }

    pub fn feed(&mut self, chunk: &[u8]) -> Result<(), ParseError> {
        let Reader { file, format, keep, chunks, builder, repeats } = self;
        chunks.feed(chunk, |bytes, first| parse_lines(file, *format, *keep, builder, repeats, bytes, first))
    }

    fn flush(&mut self) -> Result<(), ParseError> {
        let Reader { file, format, keep, chunks, builder, repeats } = self;
        chunks.finish(|bytes, first| parse_lines(file, *format, *keep, builder, repeats, bytes, first))
    }

    pub fn finish_problem(mut self) -> Result<PoseGraph, ParseError> {
        self.flush()?;
        self.builder.finish_problem()
    }

    pub fn finish_estimate(mut self) -> Result<Estimate, ParseError> {
        self.flush()?;
        self.builder.finish_estimate()
    }
}

fn parse_lines(
    file: &str,
    format: Format,
    keep: Keep,
    builder: &mut build::Builder<'_>,
    repeats: &mut fast::Repeats,
    bytes: &[u8],
    first_line: usize,
) -> Result<(), ParseError> {
    let vertices_only = keep == Keep::Vertices;
    let mut number = first_line;
    let mut rest = bytes;
    while !rest.is_empty() {
        // The common lines in their plainest spelling go the fast way; every
        // other line (and any line the fast way declines) the general way,
        // which reads it whole and names what is wrong with it.
        let used = match fast::line(format, vertices_only, rest, repeats) {
            Some(fast::Taken::Record(record, used)) => {
                builder.push(record, number)?;
                used
            }
            Some(fast::Taken::Skipped(used)) => used,
            None => {
                let used = memchr::memchr(b'\n', rest).map_or(rest.len(), |k| k + 1);
                parse_general(file, format, keep, builder, &rest[..used], number)?;
                used
            }
        };
        rest = &rest[used..];
        number += 1;
    }
    Ok(())
}

/// One line (with its '\n', if any) by the general path: split into fields,
/// then read as its tag says.
fn parse_general(
    file: &str,
    format: Format,
    keep: Keep,
    builder: &mut build::Builder<'_>,
    line: &[u8],
    number: usize,
) -> Result<(), ParseError> {
    let text = lines::as_text(file, line, number)?;
    lines::for_each_line(file, text, number, |line| {
        if keep == Keep::Vertices && !records::is_vertex_tag(format, line.tag()) {
            if !records::known_tags(format).contains(&line.tag()) {
                return Err(records::unknown(file, format, line));
            }
            return Ok(());
        }
        let record = records::parse_line(file, format, line)?;
        builder.push(record, line.number)
    })
}

/// Reads a problem: vertices with the initial estimate (composed from the
/// edges along a spanning tree when the file has no vertex lines), and edges.
/// Without a format, it is detected from the tags.
pub fn read_problem(file: &str, bytes: &[u8], format: Option<Format>) -> Result<PoseGraph, ParseError> {
    let format = match format {
        Some(f) => f,
        None => detect(file, bytes)?,
    };
    let mut r = Reader::problem(file, format);
    r.feed(bytes)?;
    r.finish_problem()
}

/// Reads an estimate: the vertex lines of a file (its edge lines are not read).
/// Without a format, it is detected from the tags.
pub fn read_estimate(file: &str, bytes: &[u8], format: Option<Format>) -> Result<Estimate, ParseError> {
    read_estimate_of(file, bytes, format, usize::MAX)
}

/// [`read_estimate`] of a problem with `vertices` vertices: more are refused
/// as soon as they are read, so an oversized upload costs little memory.
pub fn read_estimate_of(
    file: &str,
    bytes: &[u8],
    format: Option<Format>,
    vertices: usize,
) -> Result<Estimate, ParseError> {
    let format = match format {
        Some(f) => f,
        None => detect_estimate(file, bytes)?,
    };
    let mut r = Reader::estimate(file, format).at_most(vertices);
    r.feed(bytes)?;
    r.finish_estimate()
}

/// The format of an estimate: only vertex tags matter, and those are never
/// ambiguous, so edge-only ambiguity means the file has no vertices.
fn detect_estimate(file: &str, bytes: &[u8]) -> Result<Format, ParseError> {
    detect(file, bytes).map_err(|e| {
        if e.line == 0 { ParseError::new(file, 0, "no vertex lines: an estimate lists its vertices") } else { e }
    })
}

#[cfg(test)]
mod tests;
