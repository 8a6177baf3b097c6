//! The online protocol (ONLINE.md) against the minimal module, built natively
//! and driven through pipes as the server drives it in the sandbox: every
//! step answered in order, an estimate at each checkpoint, and at the end
//! the problem's initial estimate (dead reckoning moves nothing).

#![allow(clippy::unwrap_used, clippy::panic)]

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};

use mapbench_evaluator::online::{END, ESTIMATE, check_done, checkpoints, stream};
use mapbench_evaluator::{Format, read_estimate, read_problem};

#[test]
fn dead_reckoning_answers_every_step_and_estimates_the_initial_guess() {
    let g = mapbench_evaluator::generate::manhattan(&mapbench_evaluator::generate::ManhattanConfig {
        poses: 300,
        seed: 4,
        ..Default::default()
    })
    .unwrap();
    let problem = g.problem;
    let s = stream(&problem);
    let marks = checkpoints(s.steps.len());
    let mut child = Command::new(env!("CARGO_BIN_EXE_dead-reckoning"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut to = child.stdin.take().unwrap();
    let mut from = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    to.write_all(s.header.as_bytes()).unwrap();
    let mut estimates = Vec::new();
    for (k, step) in s.steps.iter().enumerate() {
        to.write_all(step.as_bytes()).unwrap();
        to.flush().unwrap();
        line.clear();
        from.read_line(&mut line).unwrap();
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
            estimates.push((k, read_estimate("estimate", text.as_bytes(), None).unwrap()));
        }
    }
    drop(to);
    assert!(child.wait().unwrap().success(), "it exits 0 at the end of its input");
    assert_eq!(estimates.len(), marks.len());
    for (k, e) in &estimates {
        assert_eq!(e.len(), k + 1, "the vertices so far at step {k}");
    }
    // The last estimate is the problem's initial estimate, to the last bit.
    let initial = mapbench_evaluator::formats::write_problem(&problem);
    let vertices: String = initial.lines().filter(|l| l.starts_with("VERTEX")).map(|l| format!("{l}\n")).collect();
    let (_, last) = estimates.last().unwrap();
    assert_eq!(mapbench_evaluator::formats::write_estimate(last), vertices);
    let _ = read_problem("p", initial.as_bytes(), Some(Format::G2o)).unwrap();
}
