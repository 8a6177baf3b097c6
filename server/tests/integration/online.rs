//! Issue 21: the online protocol (ONLINE.md) in the server's sandbox, with
//! real modules: each step timed by the server, the estimates at the
//! checkpoints, and the failures a module can have (no DONE within the
//! per-step limit, a spin, a DONE out of order, an estimate that is no
//! posterior) each a clear message.

#![allow(clippy::unwrap_used, clippy::panic)]

use std::time::Duration;

use mapbench::sandbox::{Failure, Limits, OnlineFailure, OnlineLimits, Sandbox};
use mapbench_evaluator::online::{checkpoints, stream};
use mapbench_evaluator::{Named, check_estimate, read_estimate};

use crate::common::wasi_module;

fn manhattan(poses: usize, seed: u64) -> mapbench_evaluator::PoseGraph {
    let config = mapbench_evaluator::generate::ManhattanConfig::sized(poses, seed);
    mapbench_evaluator::generate::manhattan(&config).unwrap().problem
}

fn limits(step: Duration) -> OnlineLimits {
    OnlineLimits { run: Limits { time: Duration::from_secs(60), ..Limits::default() }, step }
}

#[test]
fn the_reference_modules_answer_every_step_and_incremental_batch_ends_at_the_optimum() {
    let sandbox = Sandbox::new().unwrap();
    let problem = manhattan(350, 12);
    let s = stream(&problem);
    let marks = checkpoints(s.steps.len());
    for name in ["dead-reckoning", "incremental-batch"] {
        let module = sandbox.compile(&wasi_module(name)).unwrap();
        let run = sandbox.run_online(&module, &s, &marks, &limits(Duration::from_secs(20)), true);
        assert_eq!(run.outcome, Ok(()), "{name}: {}", String::from_utf8_lossy(&run.stderr));
        assert_eq!(run.step_seconds.len(), 350, "{name}: every step timed");
        assert!(run.step_seconds.iter().all(|t| *t >= 0.0 && t.is_finite()));
        let at: Vec<usize> = run.estimates.iter().map(|(k, _)| *k).collect();
        assert_eq!(at, marks, "{name}: an estimate at each checkpoint");
        let (_, last) = run.estimates.last().unwrap();
        let estimate = read_estimate("last", last, None).unwrap();
        check_estimate(&problem, Named { name: "last", estimate: &estimate }).unwrap();
        if name == "incremental-batch" {
            let chi2 = mapbench_evaluator::evaluate(&problem, Named { name: "e", estimate: &estimate }, None, None)
                .unwrap()
                .chi2
                .total;
            let optimum =
                mapbench_evaluator::solve::solve(&problem, &mapbench_evaluator::solve::reference_options()).report.chi2;
            assert!((chi2 - optimum).abs() <= 1e-6 * optimum, "{chi2} against the batch optimum {optimum}");
            // The shape of the server-measured times: a solve every 100 steps and at the last.
            let solving: Vec<f64> = [99, 199, 299, 349].iter().map(|&k| run.step_seconds[k]).collect();
            let mut others: Vec<f64> = run
                .step_seconds
                .iter()
                .enumerate()
                .filter(|(k, _)| ![99, 199, 299, 349].contains(k))
                .map(|(_, t)| *t)
                .collect();
            others.sort_by(f64::total_cmp);
            let flat = others[others.len() / 2];
            let mut spikes = solving.clone();
            spikes.sort_by(f64::total_cmp);
            assert!(spikes[1] > 5.0 * flat, "solving steps {solving:?} against a plain step's {flat}");
        }
    }
}

#[test]
fn a_module_that_never_answers_stops_at_the_per_step_limit() {
    let sandbox = Sandbox::new().unwrap();
    let s = stream(&manhattan(30, 1));
    let marks = checkpoints(s.steps.len());
    // spin never reads and never answers: stopped at the limit, not left running.
    let module = sandbox.compile(&wasi_module("spin")).unwrap();
    let started = std::time::Instant::now();
    let run = sandbox.run_online(&module, &s, &marks, &limits(Duration::from_millis(300)), true);
    assert_eq!(run.outcome, Err(OnlineFailure::StepLimit { step: 0, limit: Duration::from_millis(300) }));
    assert_eq!(run.outcome.unwrap_err().to_string(), "step 0: no 'DONE 0' within the per-step limit of 0.3 s");
    assert!(started.elapsed() < Duration::from_secs(10), "stopped, not left running");
    // A batch module (identity) echoes the vertex lines: no DONE, a protocol error.
    let module = sandbox.compile(&wasi_module("identity")).unwrap();
    let run = sandbox.run_online(&module, &s, &marks, &limits(Duration::from_millis(300)), true);
    let e = run.outcome.unwrap_err().to_string();
    assert!(e.starts_with("after step 0, expected the line 'DONE 0', read 'VERTEX_SE2 0 "), "{e}");
}

#[test]
fn a_reply_out_of_order_fails_with_the_step_and_quotes_only_where_allowed() {
    let sandbox = Sandbox::new().unwrap();
    let s = stream(&manhattan(30, 2));
    let module = sandbox.compile(&wasi_module("out-of-order")).unwrap();
    let run = sandbox.run_online(&module, &s, &[], &limits(Duration::from_secs(5)), true);
    let e = run.outcome.unwrap_err();
    assert_eq!(e.to_string(), "after step 1, expected the line 'DONE 1', read 'DONE 2'");
    assert_eq!(run.step_seconds.len(), 2, "step 0 answered, step 1 timed before its reply was read");
    let hidden = sandbox.run_online(&module, &s, &[], &limits(Duration::from_secs(5)), false);
    assert_eq!(
        hidden.outcome.unwrap_err().to_string(),
        "after step 1, expected the line 'DONE 1', read a line of 6 bytes"
    );
    // Its estimate after step 0 arrives, and is no posterior.
    let run = sandbox.run_online(&module, &s, &[0], &limits(Duration::from_secs(5)), true);
    let (k, estimate) = &run.estimates[0];
    assert_eq!(*k, 0);
    assert!(read_estimate("estimate", estimate, None).is_err(), "{}", String::from_utf8_lossy(estimate));
}

#[test]
fn a_module_that_exits_early_says_so() {
    let sandbox = Sandbox::new().unwrap();
    let s = stream(&manhattan(30, 3));
    let module = sandbox.compile(&wasi_module("quit")).unwrap();
    let run = sandbox.run_online(&module, &s, &[], &limits(Duration::from_secs(5)), true);
    match run.outcome {
        Err(OnlineFailure::Run(Failure::Exit(code))) => assert_ne!(code, 0),
        other => panic!("an exit status, not {other:?}"),
    }
}
