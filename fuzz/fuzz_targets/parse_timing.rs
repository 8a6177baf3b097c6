//! A submission's per-step timings (`<dataset>.steps.csv`) and convergence
//! trace list (`<dataset>.trace.csv`): every input reads or is refused with
//! an error that names the file; what reads has the statistics the server
//! stores (finite, ordered as the definitions say).

#![no_main]

#[allow(dead_code)]
mod common;

use common::{FILE, check};
use libfuzzer_sys::fuzz_target;
use mapbench_evaluator::timing::{parse_steps, parse_trace, step_timing};

fuzz_target!(|data: &[u8]| {
    match parse_steps(FILE, data) {
        Ok(steps) => {
            assert!(steps.iter().all(|s| s.is_finite() && *s >= 0.0), "steps are seconds >= 0");
            let t = step_timing(&steps).expect("steps that read are not empty");
            assert_eq!(t.steps, steps.len());
            assert!(t.p99_seconds <= t.max_seconds, "{t:?}");
            // The mean is a rounded sum: at most a few ulps above the largest step, unless the sum overflowed.
            if t.total_seconds.is_finite() {
                assert!(t.mean_seconds <= t.max_seconds * (1.0 + 1e-12), "{t:?}");
            }
        }
        Err(e) => check(&e),
    }
    match parse_trace(FILE, "d", data) {
        Ok(entries) => {
            assert!(entries.windows(2).all(|w| w[0].seconds <= w[1].seconds), "a trace goes forward in time");
            assert!(entries.iter().all(|e| !e.file.contains('/') && !e.file.is_empty()), "names stay in their folder");
        }
        Err(e) => check(&e),
    }
});
