//! Estimates: `read_estimate` with each format and none, and the chunked
//! `Reader` fed the input in two pieces. What reads is written back as g2o
//! (which must read again, to the same vertices) and scored against itself
//! on the problem of its own vertices (alignment, MSE).

#![no_main]

mod common;

use common::{FILE, agree, check, split};
use libfuzzer_sys::fuzz_target;
use mapbench_evaluator::formats::{Reader, write_estimate};
use mapbench_evaluator::{Estimate, Format, Named, ParseError, evaluate, read_estimate, read_problem};

fn read_chunked(format: Format, a: &[u8], b: &[u8]) -> Result<Estimate, ParseError> {
    let mut r = Reader::estimate(FILE, format);
    r.feed(a)?;
    r.feed(b)?;
    r.finish_estimate()
}

fn use_estimate(e: &Estimate) {
    let text = write_estimate(e);
    let again = match read_estimate(FILE, text.as_bytes(), Some(Format::G2o)) {
        Ok(again) => again,
        Err(err) => panic!("an accepted estimate, written as g2o, does not read: {err}"),
    };
    assert_eq!(again.len(), e.len());
    assert_eq!(again.dim(), e.dim());
    let problem = match read_problem(FILE, text.as_bytes(), Some(Format::G2o)) {
        Ok(p) => p,
        Err(err) => panic!("an accepted estimate, written as g2o, is not a problem: {err}"),
    };
    let me = Named { name: FILE, estimate: e };
    if let Err(err) = evaluate(&problem, me, Some(me), Some(me)) {
        assert!(!err.to_string().is_empty());
    }
}

fuzz_target!(|data: &[u8]| {
    let (a, b) = data.split_at(split(data));
    for format in [None, Some(Format::G2o), Some(Format::Toro), Some(Format::Isam)] {
        let whole = read_estimate(FILE, data, format);
        match &whole {
            Ok(e) => use_estimate(e),
            Err(e) => check(e),
        }
        if let Some(f) = format {
            agree(&whole, &read_chunked(f, a, b));
        }
    }
});
