//! The online protocol (ONLINE.md) against the modules that answer it, built
//! natively and driven through pipes as the server drives them in the
//! sandbox: every step answered in order, an estimate at each checkpoint.
//! Dead reckoning ends at the problem's initial estimate; incremental-batch
//! ends at the batch optimum, its steps spiking where it solves;
//! incremental-smoothing ends there too and stays near each prefix's optimum.

#![allow(clippy::unwrap_used, clippy::panic)]

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use mapbench_evaluator::graph::{Estimate, PoseGraph};
use mapbench_evaluator::online::{END, ESTIMATE, check_done, checkpoints, stream};
use mapbench_evaluator::{Named, evaluate, read_estimate};

/// One run: each step's time (from its last line written to its DONE read)
/// and the estimates at the checkpoints, by step.
struct Run {
    steps: Vec<Duration>,
    estimates: Vec<(usize, Estimate)>,
}

fn drive(bin: &str, problem: &PoseGraph) -> Run {
    let s = stream(problem);
    let marks = checkpoints(s.steps.len());
    let mut child = Command::new(bin).stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().unwrap();
    let mut to = child.stdin.take().unwrap();
    let mut from = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    to.write_all(s.header.as_bytes()).unwrap();
    let mut run = Run { steps: Vec::new(), estimates: Vec::new() };
    for (k, step) in s.steps.iter().enumerate() {
        to.write_all(step.as_bytes()).unwrap();
        to.flush().unwrap();
        let sent = Instant::now();
        line.clear();
        from.read_line(&mut line).unwrap();
        run.steps.push(sent.elapsed());
        check_done(line.trim_end(), k, true).unwrap();
        if marks.contains(&k) {
            writeln!(to, "{ESTIMATE}").unwrap();
            to.flush().unwrap();
            let mut text = String::new();
            loop {
                line.clear();
                assert!(from.read_line(&mut line).unwrap() > 0, "the estimate ended early");
                if line.trim_end() == END {
                    break;
                }
                text.push_str(&line);
            }
            run.estimates.push((k, read_estimate("estimate", text.as_bytes(), None).unwrap()));
        }
    }
    drop(to);
    assert!(child.wait().unwrap().success(), "it exits 0 at the end of its input");
    assert_eq!(run.estimates.len(), marks.len());
    for (k, e) in &run.estimates {
        assert_eq!(e.len(), k + 1, "the vertices so far at step {k}");
    }
    run
}

fn manhattan(poses: usize, seed: u64) -> PoseGraph {
    let config = mapbench_evaluator::generate::ManhattanConfig::sized(poses, seed);
    mapbench_evaluator::generate::manhattan(&config).unwrap().problem
}

fn chi2(problem: &PoseGraph, e: &Estimate) -> f64 {
    evaluate(problem, Named { name: "e", estimate: e }, None, None).unwrap().chi2.total
}

/// The run's last estimate is the batch optimum of the whole problem (the reference solver's).
fn ends_at_the_optimum(problem: &PoseGraph, run: &Run) {
    let (_, last) = run.estimates.last().unwrap();
    let batch = mapbench_evaluator::solve::solve(problem, &mapbench_evaluator::solve::reference_options());
    let (online, optimum) = (chi2(problem, last), batch.report.chi2);
    assert!((online - optimum).abs() <= 1e-6 * optimum, "online {online}, batch {optimum}");
}

#[test]
fn dead_reckoning_answers_every_step_and_estimates_the_initial_guess() {
    let problem = manhattan(300, 4);
    let run = drive(env!("CARGO_BIN_EXE_dead-reckoning"), &problem);
    // The last estimate is the problem's initial estimate, to the last bit.
    let text = mapbench_evaluator::formats::write_problem(&problem);
    let vertices: String = text.lines().filter(|l| l.starts_with("VERTEX")).map(|l| format!("{l}\n")).collect();
    let (_, last) = run.estimates.last().unwrap();
    assert_eq!(mapbench_evaluator::formats::write_estimate(last), vertices);
}

#[test]
fn incremental_batch_ends_at_the_batch_optimum_and_spikes_where_it_solves() {
    let problem = manhattan(450, 9);
    let run = drive(env!("CARGO_BIN_EXE_incremental-batch"), &problem);
    ends_at_the_optimum(&problem, &run);
    // The shape of its step times, not their size: a solve every 100 steps
    // (steps 99, 199, ... and the last) costs far more than the steps between.
    let mut solving: Vec<Duration> = run
        .steps
        .iter()
        .enumerate()
        .filter(|(k, _)| (k + 1).is_multiple_of(100) || k + 1 == run.steps.len())
        .map(|(_, d)| *d)
        .collect();
    let mut others: Vec<Duration> = run
        .steps
        .iter()
        .enumerate()
        .filter(|(k, _)| !(k + 1).is_multiple_of(100) && k + 1 != run.steps.len())
        .map(|(_, d)| *d)
        .collect();
    solving.sort();
    others.sort();
    assert_eq!(solving.len(), 5);
    let (spike, flat) = (solving[solving.len() / 2], others[others.len() / 2]);
    assert!(spike > 5 * flat, "a solve's step ({spike:?}) against a plain one's ({flat:?})");
}

#[test]
fn incremental_naive_is_at_the_optimum_of_every_prefix() {
    let problem = manhattan(120, 3);
    let run = drive(env!("CARGO_BIN_EXE_incremental-naive"), &problem);
    ends_at_the_optimum(&problem, &run);
}

#[test]
fn incremental_smoothing_ends_at_the_batch_optimum_and_stays_near_it_on_the_way() {
    for problem in [manhattan(500, 14), sphere(300, 6)] {
        let run = drive(env!("CARGO_BIN_EXE_incremental-smoothing"), &problem);
        ends_at_the_optimum(&problem, &run);
    }
    // On the way, each checkpoint's estimate is near the optimum of the problem sent so far
    // (a Gauss-Newton step per step, relinearised where vertices moved), unlike dead reckoning.
    let problem = manhattan(400, 2);
    let run = drive(env!("CARGO_BIN_EXE_incremental-smoothing"), &problem);
    let stream = stream(&problem);
    for (k, estimate) in run.estimates.iter().filter(|(k, _)| *k >= 50) {
        let so_far = mapbench_evaluator::online::prefix(&stream, *k).unwrap();
        let optimum = mapbench_evaluator::solve::solve(&so_far, &mapbench_evaluator::solve::reference_options());
        let ours = chi2(&so_far, estimate);
        assert!(ours <= 1.05 * optimum.report.chi2 + 1e-9, "after step {k}: {ours} against {}", optimum.report.chi2);
    }
}

fn sphere(poses: usize, seed: u64) -> PoseGraph {
    let config = mapbench_evaluator::generate::SphereConfig { poses, seed, ..Default::default() };
    mapbench_evaluator::generate::sphere(&config).unwrap().problem
}
