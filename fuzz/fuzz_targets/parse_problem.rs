//! Problems: `read_problem` with each format and none, `detect`, and the
//! chunked `Detector` and `Reader` fed the input in two pieces. What reads is
//! scored against itself and written back as g2o, which must read again
//! unless a number of it is not finite.

#![no_main]

mod common;

use common::{FILE, agree, check, split};
use libfuzzer_sys::fuzz_target;
use mapbench_evaluator::formats::{Detector, Reader, detect, write_problem};
use mapbench_evaluator::{Format, Named, ParseError, PoseGraph, evaluate, problem_stats, read_problem};

fn detect_chunked(a: &[u8], b: &[u8]) -> Result<Format, ParseError> {
    let mut d = Detector::new(FILE);
    d.feed(a)?;
    d.feed(b)?;
    d.finish()
}

fn read_chunked(format: Format, a: &[u8], b: &[u8]) -> Result<PoseGraph, ParseError> {
    let mut r = Reader::problem(FILE, format);
    r.feed(a)?;
    r.feed(b)?;
    r.finish_problem()
}

fn use_problem(g: &PoseGraph) {
    let stats = problem_stats(g);
    assert_eq!(stats.vertices, stats.poses + stats.landmarks);
    let initial = g.initial_estimate();
    let me = Named { name: FILE, estimate: &initial };
    if let Err(e) = evaluate(g, me, Some(me), None) {
        assert!(!e.to_string().is_empty());
    }
    let text = write_problem(g);
    if let Err(e) = read_problem(FILE, text.as_bytes(), Some(Format::G2o)) {
        assert!(e.reason.contains("not finite"), "an accepted problem, written as g2o, does not read: {e}");
    }
}

fuzz_target!(|data: &[u8]| {
    let (a, b) = data.split_at(split(data));
    let detected = detect(FILE, data);
    if let Err(e) = &detected {
        check(e);
    }
    let chunked = detect_chunked(a, b);
    agree(&detected, &chunked);
    if let (Ok(f), Ok(g)) = (&detected, &chunked) {
        assert_eq!(f, g, "detect whole and chunked disagree");
    }
    for format in [None, Some(Format::G2o), Some(Format::Toro), Some(Format::Isam)] {
        let whole = read_problem(FILE, data, format);
        match &whole {
            Ok(g) => use_problem(g),
            Err(e) => check(e),
        }
        if let Some(f) = format {
            agree(&whole, &read_chunked(f, a, b));
        }
    }
});
