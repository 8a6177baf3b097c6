//! The common lines read straight from their bytes: g2o's four pose lines
//! (VERTEX_SE2, EDGE_SE2, VERTEX_SE3:QUAT, EDGE_SE3:QUAT), which are nearly
//! every line of nearly every file.
//!
//! The general path checks that a line is UTF-8, splits it into fields and
//! then parses each field, reading every byte three times. Here each number is
//! parsed where it starts and its end is where the parse stops, so each byte
//! is read once. Only the plainest spelling of a line is taken: the tag at the
//! line's start, fields that parse whole, the right number of them, nothing
//! after them but blanks. Any other line (a comment, an error, a `+5` id, a
//! leading blank) is handed back untouched, and the general path reads it and
//! says what is wrong with it. So this module decides nothing a file means: a
//! line it takes gives the record the general path would give, and an edge
//! line it skips for an estimate is one the general path skips (tests.rs
//! checks both on the same lines); every byte of a line it takes has been seen
//! to be ASCII.
//!
//! Most files give their edges a handful of information matrices, written the
//! same way each time. So the bytes after an edge line's measurement are kept
//! with the matrix they gave ([`Repeats`]), and a next line of the same tag
//! with the same bytes there gets that matrix without parsing them again: the
//! same bytes read the same way, so the record is the one a parse would give.

use nalgebra::{Matrix3, Matrix6};

use super::Format;
use super::lines::{MAX_FIELDS, is_blank};
use super::records::{Record, from_upper};
use crate::geometry::{pose2, pose3, unit_quaternion};

/// What the fast path made of the line at the start of some bytes.
// One at a time on the way into the builder, as a `Record` is.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum Taken {
    /// The line's record, and the bytes it takes (its '\n' included).
    Record(Record, usize),
    /// An edge line that an estimate's reader skips, all ASCII: its bytes.
    Skipped(usize),
}

/// The last information block of each edge tag the fast path took: the bytes
/// from the end of the measurement to the line's end (its blanks and '\r'
/// included, its '\n' not), and the matrix they gave.
#[derive(Debug, Default)]
pub struct Repeats {
    planar: Repeat<Matrix3<f64>>,
    spatial: Repeat<Matrix6<f64>>,
}

#[derive(Debug, Default)]
struct Repeat<T> {
    bytes: Vec<u8>,
    value: Option<T>,
}

impl<T: Copy> Repeat<T> {
    /// The information block that ends the line at `s`: the last block's
    /// matrix if the rest of the line is its bytes (then the scan is at the
    /// line's end), else `parse`'s, kept with its bytes when the line ends
    /// right after it.
    fn read(&mut self, s: &mut Scan<'_>, parse: impl FnOnce(&mut Scan<'_>) -> Option<T>) -> Option<T> {
        let (bytes, start, len) = (s.bytes, s.i, self.bytes.len());
        let rest = &bytes[start..];
        if let Some(value) = self.value
            && rest.get(..len) == Some(&self.bytes[..])
            && rest.get(len).is_none_or(|&b| b == b'\n')
        {
            s.i += len;
            return Some(value);
        }
        let value = parse(s)?;
        let block = &bytes[start..s.line_end()?];
        self.bytes.clear();
        self.bytes.extend_from_slice(block.strip_suffix(b"\n").unwrap_or(block));
        self.value = Some(value);
        Some(value)
    }
}

/// The line at the start of `bytes`, or `None` to hand it to the general path.
/// `vertices_only`: an estimate's reader, which keeps vertex lines only.
/// `repeats`: the information blocks of the lines before, from one reader.
#[inline]
pub fn line(format: Format, vertices_only: bool, bytes: &[u8], repeats: &mut Repeats) -> Option<Taken> {
    if format != Format::G2o {
        return None;
    }
    let mut s = Scan { bytes, i: 0 };
    let record = match bytes.first()? {
        b'V' if s.tag(b"VERTEX_SE2") => {
            let id = s.id()?;
            let [x, y, th] = s.nums()?;
            Record::Pose2 { id, pose: pose2(x, y, th) }
        }
        b'V' if s.tag(b"VERTEX_SE3:QUAT") => {
            let id = s.id()?;
            let [x, y, z, qx, qy, qz, qw] = s.nums()?;
            Record::Pose3 { id, pose: pose3([x, y, z], unit_quaternion(qx, qy, qz, qw).ok()?) }
        }
        // The general path skips an estimate's edge lines by their tag alone
        // once they are text split into at most MAX_FIELDS fields. ASCII is
        // text, and fewer blanks than MAX_FIELDS cannot make more fields; it
        // checks any other line itself.
        b'E' if vertices_only && (s.tag(b"EDGE_SE2") || s.tag(b"EDGE_SE3:QUAT")) => {
            let used = memchr::memchr(b'\n', bytes).map_or(bytes.len(), |k| k + 1);
            let line = &bytes[..used];
            let plain = line.is_ascii() && line.iter().filter(|&&b| is_blank(b)).count() < MAX_FIELDS;
            return plain.then_some(Taken::Skipped(used));
        }
        b'E' if s.tag(b"EDGE_SE2") => {
            let (from, to) = (s.id()?, s.id()?);
            let [x, y, th] = s.nums()?;
            let information = repeats.planar.read(&mut s, |s| Some(from_upper(&s.nums::<6>()?)))?;
            Record::Edge2 { from, to, measurement: pose2(x, y, th), information }
        }
        b'E' if s.tag(b"EDGE_SE3:QUAT") => {
            let (from, to) = (s.id()?, s.id()?);
            let [x, y, z, qx, qy, qz, qw] = s.nums()?;
            let measurement = pose3([x, y, z], unit_quaternion(qx, qy, qz, qw).ok()?);
            let information = repeats.spatial.read(&mut s, |s| Some(from_upper(&s.nums::<21>()?)))?;
            Record::Edge3 { from, to, measurement, information }
        }
        _ => return None,
    };
    Some(Taken::Record(record, s.line_end()?))
}

/// A position in the bytes of one line.
struct Scan<'a> {
    bytes: &'a [u8],
    i: usize,
}

impl Scan<'_> {
    /// Whether the line starts with `tag` followed by a blank (then past the tag).
    fn tag(&mut self, tag: &[u8]) -> bool {
        let ok = self.bytes.starts_with(tag) && self.bytes.get(tag.len()).is_some_and(|&b| is_blank(b));
        if ok {
            self.i = tag.len();
        }
        ok
    }

    /// Past the blanks before the next field; `None` unless there is at least
    /// one (a field ends only at a blank).
    fn separator(&mut self) -> Option<()> {
        let start = self.i;
        self.skip_blanks();
        (self.i > start).then_some(())
    }

    fn skip_blanks(&mut self) {
        while self.bytes.get(self.i).is_some_and(|&b| is_blank(b)) {
            self.i += 1;
        }
    }

    /// The next field as a vertex id: decimal digits only, no overflow.
    fn id(&mut self) -> Option<u64> {
        self.separator()?;
        let start = self.i;
        let mut id: u64 = 0;
        while let Some(&b) = self.bytes.get(self.i).filter(|b| b.is_ascii_digit()) {
            id = id.checked_mul(10)?.checked_add(u64::from(b - b'0'))?;
            self.i += 1;
        }
        (self.i > start).then_some(id)
    }

    /// The next field as a finite number, by the same parser as the general
    /// path's: a parse that stops at a blank or the line's end has read the
    /// whole field, and reads it as the general path does.
    fn num(&mut self) -> Option<f64> {
        self.separator()?;
        let (v, n) = fast_float2::parse_partial::<f64, _>(&self.bytes[self.i..]).ok()?;
        self.i += n;
        v.is_finite().then_some(v)
    }

    fn nums<const N: usize>(&mut self) -> Option<[f64; N]> {
        let mut out = [0.0; N];
        for o in &mut out {
            *o = self.num()?;
        }
        Some(out)
    }

    /// Past trailing blanks and the '\n' (or at the end): the bytes used.
    /// `None` if anything else follows the last field.
    fn line_end(&mut self) -> Option<usize> {
        self.skip_blanks();
        match self.bytes.get(self.i) {
            None => Some(self.i),
            Some(b'\n') => Some(self.i + 1),
            Some(_) => None,
        }
    }
}
