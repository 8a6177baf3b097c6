//! Timing of online methods and convergence traces (DESIGN.md sections 3 and
//! 4): the `<dataset>.steps.csv` and `<dataset>.trace.csv` files of a
//! submission, and the per-step statistics the paper asks for (amortised and
//! worst-case step time; p99 beside them).

use serde::Serialize;

use crate::ParseError;

/// Per-step wall time of an online method.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepTiming {
    pub steps: usize,
    pub total_seconds: f64,
    /// Amortised: the mean step.
    pub mean_seconds: f64,
    /// Worst case: the longest step.
    pub max_seconds: f64,
    /// The 99th percentile by nearest rank: the smallest step time that at
    /// least 99% of the steps do not exceed.
    pub p99_seconds: f64,
}

/// The statistics of a list of step times; `None` for no steps.
pub fn step_timing(seconds: &[f64]) -> Option<StepTiming> {
    if seconds.is_empty() {
        return None;
    }
    let mut sorted = seconds.to_vec();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len();
    let total: f64 = sorted.iter().sum();
    // Nearest rank: ceil(0.99 n), 1-based.
    let rank = (99 * n).div_ceil(100).max(1);
    Some(StepTiming {
        steps: n,
        total_seconds: total,
        mean_seconds: total / n as f64,
        max_seconds: sorted[n - 1],
        p99_seconds: sorted[rank - 1],
    })
}

/// The most steps or trace snapshots one file may list.
pub const MAX_ROWS: usize = 10_000_000;

/// CSV rows of two fields, with an optional header line naming them; blank
/// lines and `#` comments are skipped. Yields (line number, first, second).
fn rows<'a>(
    file: &'a str,
    bytes: &'a [u8],
    header: [&'a str; 2],
) -> Result<impl Iterator<Item = Result<(usize, &'a str, &'a str), ParseError>> + 'a, ParseError> {
    let text = std::str::from_utf8(bytes).map_err(|e| ParseError::new(file, 0, format!("not UTF-8 text: {e}")))?;
    let mut first = true;
    Ok(text.lines().enumerate().filter_map(move |(i, line)| {
        let line_no = i + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            return None;
        }
        let mut fields = line.split(',').map(str::trim);
        let (Some(a), Some(b), None) = (fields.next(), fields.next(), fields.next()) else {
            return Some(Err(ParseError::new(
                file,
                line_no,
                format!("expected two fields: {},{}", header[0], header[1]),
            )));
        };
        if std::mem::take(&mut first) && a.eq_ignore_ascii_case(header[0]) && b.eq_ignore_ascii_case(header[1]) {
            return None;
        }
        Some(Ok((line_no, a, b)))
    }))
}

fn seconds(file: &str, line: usize, s: &str) -> Result<f64, ParseError> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(ParseError::new(file, line, format!("seconds: expected a number >= 0, got '{}'", clip(s)))),
    }
}

fn clip(s: &str) -> String {
    s.chars().take(40).collect()
}

/// Reads `step,seconds` rows. Steps are integers in increasing order.
pub fn parse_steps(file: &str, bytes: &[u8]) -> Result<Vec<f64>, ParseError> {
    let mut out = Vec::new();
    let mut last: Option<u64> = None;
    for row in rows(file, bytes, ["step", "seconds"])? {
        let (line, step, secs) = row?;
        let step: u64 = step
            .parse()
            .map_err(|_| ParseError::new(file, line, format!("step: expected an integer, got '{}'", clip(step))))?;
        if last.is_some_and(|l| step <= l) {
            return Err(ParseError::new(file, line, format!("step {step} does not follow step {}", last.unwrap_or(0))));
        }
        last = Some(step);
        out.push(seconds(file, line, secs)?);
        if out.len() > MAX_ROWS {
            return Err(ParseError::new(file, line, format!("more than {MAX_ROWS} steps")));
        }
    }
    if out.is_empty() {
        return Err(ParseError::new(file, 0, "no steps (expected rows of step,seconds)"));
    }
    Ok(out)
}

/// One row of a convergence trace: the estimate the method had after `seconds`.
#[derive(Debug, Clone, PartialEq)]
pub struct TraceEntry {
    pub seconds: f64,
    /// The snapshot's file name within the dataset's trace folder.
    pub file: String,
    pub line: usize,
}

/// Reads `seconds,file` rows. Times do not decrease; each file is a plain
/// name (`0003.g2o`, or `<dataset>.trace/0003.g2o`) inside the dataset's trace
/// folder, named once.
pub fn parse_trace(file: &str, dataset: &str, bytes: &[u8]) -> Result<Vec<TraceEntry>, ParseError> {
    let folder = format!("{dataset}.trace/");
    let mut out: Vec<TraceEntry> = Vec::new();
    for row in rows(file, bytes, ["seconds", "file"])? {
        let (line, secs, name) = row?;
        let seconds = seconds(file, line, secs)?;
        if out.last().is_some_and(|p| seconds < p.seconds) {
            return Err(ParseError::new(file, line, "seconds decrease: a trace is in time order"));
        }
        let name = name.strip_prefix(&folder).unwrap_or(name);
        if name.is_empty() || name.contains(['/', '\\']) || name.starts_with('.') || !name.ends_with(".g2o") {
            return Err(ParseError::new(
                file,
                line,
                format!("file: expected a .g2o name inside {folder}, got '{}'", clip(name)),
            ));
        }
        if out.iter().any(|p| p.file == name) {
            return Err(ParseError::new(file, line, format!("file '{}' is named twice", clip(name))));
        }
        out.push(TraceEntry { seconds, file: name.to_owned(), line });
        if out.len() > MAX_ROWS {
            return Err(ParseError::new(file, line, format!("more than {MAX_ROWS} rows")));
        }
    }
    if out.is_empty() {
        return Err(ParseError::new(file, 0, "no rows (expected seconds,file)"));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_of_steps() {
        let s: Vec<f64> = (1..=200).map(f64::from).collect();
        let t = step_timing(&s).unwrap();
        assert_eq!(t.steps, 200);
        assert_eq!(t.total_seconds, 20100.0);
        assert_eq!(t.mean_seconds, 100.5);
        assert_eq!(t.max_seconds, 200.0);
        assert_eq!(t.p99_seconds, 198.0, "nearest rank ceil(0.99 * 200) = 198");
        let one = step_timing(&[0.5]).unwrap();
        assert_eq!((one.p99_seconds, one.max_seconds, one.mean_seconds), (0.5, 0.5, 0.5));
        assert_eq!(step_timing(&[]), None);
        // p99 of 10 steps is the largest (ceil(9.9) = 10).
        assert_eq!(step_timing(&[1.0; 9].iter().copied().chain([7.0]).collect::<Vec<_>>()).unwrap().p99_seconds, 7.0);
    }

    #[test]
    fn steps_files() {
        let s = parse_steps("a.steps.csv", b"step,seconds\n0,0.5\n1, 0.25\n\n# done\n2,1e-3\r\n").unwrap();
        assert_eq!(s, [0.5, 0.25, 0.001]);
        assert_eq!(parse_steps("a", b"1,0.5\n2,0.5\n").unwrap().len(), 2, "no header");
        for (bad, needle) in [
            (&b"0,0.5\n0,0.5\n"[..], "a:2: step 0 does not follow"),
            (b"0,-1\n", "a:1: seconds"),
            (b"0,nan\n", "a:1: seconds"),
            (b"x,1\n", "a:1: step"),
            (b"0,1,2\n", "a:1: expected two fields"),
            (b"step,seconds\n", "no steps"),
            (b"\xff\xfe", "not UTF-8"),
        ] {
            let e = parse_steps("a", bad).unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        }
    }

    #[test]
    fn trace_files() {
        let t = parse_trace("d.trace.csv", "d", b"seconds,file\n0,0.g2o\n0.5,d.trace/1.g2o\n").unwrap();
        assert_eq!(
            t.iter().map(|e| (e.seconds, e.file.as_str())).collect::<Vec<_>>(),
            [(0.0, "0.g2o"), (0.5, "1.g2o")]
        );
        for (bad, needle) in [
            (&b"1,a.g2o\n0,b.g2o\n"[..], "decrease"),
            (b"0,../x.g2o\n", "expected a .g2o name"),
            (b"0,a.txt\n", "expected a .g2o name"),
            (b"0,a.g2o\n1,a.g2o\n", "named twice"),
        ] {
            let e = parse_trace("d.trace.csv", "d", bad).unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        }
    }
}
