//! The online protocol's costs in the sandbox (ONLINE.md): each reference
//! module run online on the same problems, every step timed by the server as
//! it times submissions, reported as the amortised (mean) and worst-case
//! (p99, max) step times. `dead-reckoning` does no work: its step time is the
//! protocol's own overhead per step.
//!
//! `cargo bench -p mapbench --bench online` (release). The Manhattan worlds
//! are the default online suite's sizes (1,000 to 5,000 poses), generated;
//! M3500 comes from ../shared/datasets or $MAPBENCH_DATASETS (skipped when
//! absent). incremental-naive runs where the server runs it by default (at
//! most 1,000 vertices: it re-solves everything at every step). Each run
//! twice: in a child process of the binary without epoch checks, as the
//! worker runs it, and in this process with them, as before issue 22 moved
//! online runs to the children.

#![allow(clippy::unwrap_used, clippy::panic)]

mod common;

use common::datasets_dir;

use std::path::PathBuf;
use std::time::Duration;

use mapbench::sandbox::{Limits, OnlineLimits, Sandbox};
use mapbench_evaluator::online::{checkpoints, stream};
use mapbench_evaluator::{Format, PoseGraph, read_problem};

fn module(name: &str) -> Vec<u8> {
    std::fs::read(PathBuf::from(env!("MAPBENCH_WASI_MODULES")).join(format!("{name}.wasm"))).unwrap()
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let mut problems: Vec<(String, PoseGraph)> = Vec::new();
    for poses in [1000, 2000, 3000, 4000, 5000] {
        let config = mapbench_evaluator::generate::ManhattanConfig::sized(poses, 7);
        problems
            .push((format!("manhattan {poses}"), mapbench_evaluator::generate::manhattan(&config).unwrap().problem));
    }
    match datasets_dir() {
        Some(dir) => {
            let bytes = std::fs::read(dir.join("2d/m3500_carlone.g2o")).unwrap();
            problems.push(("m3500_carlone".into(), read_problem("m3500", &bytes, Some(Format::G2o)).unwrap()));
        }
        None => println!("online bench: no datasets dir: M3500 skipped"),
    }
    let sandboxes = [
        ("child", Sandbox::with_children(env!("CARGO_BIN_EXE_mapbench").into()).unwrap()),
        ("in-process", Sandbox::new().unwrap()),
    ];
    let limits = OnlineLimits {
        run: Limits { time: Duration::from_secs(1800), ..Limits::default() },
        step: Duration::from_secs(60),
    };
    println!("| problem | module | where | steps | total s | mean ms | p99 ms | max ms | mean / incremental-batch's |");
    println!("|---|---|---|---:|---:|---:|---:|---:|---:|");
    let naive_max = mapbench::code::OnlineSettings::default().naive_max_vertices;
    for (name, problem) in &problems {
        let s = stream(problem);
        let marks = checkpoints(s.steps.len());
        let mut batch_mean = [None, None];
        let modules = ["incremental-batch", "dead-reckoning", "incremental-smoothing", "incremental-naive"];
        for m in modules.into_iter().filter(|&m| m != "incremental-naive" || s.steps.len() <= naive_max) {
            for (k, (place, sandbox)) in sandboxes.iter().enumerate() {
                let batch_mean = &mut batch_mean[k];
                let compiled = sandbox.compile(&module(m)).unwrap();
                let run = sandbox.run_online(&compiled, &s, &marks, &limits, true).unwrap();
                assert_eq!(run.outcome, Ok(()), "{m} on {name}");
                let mut t = run.step_seconds.clone();
                t.sort_by(f64::total_cmp);
                let total: f64 = t.iter().sum();
                let mean = total / t.len() as f64;
                let ratio = batch_mean.map_or_else(|| "1".to_owned(), |b: f64| format!("{:.3}", mean / b));
                batch_mean.get_or_insert(mean);
                println!(
                    "| {name} | {m} | {place} | {} | {total:.3} | {:.4} | {:.4} | {:.3} | {ratio} |",
                    t.len(),
                    mean * 1e3,
                    quantile(&t, 0.99) * 1e3,
                    t[t.len() - 1] * 1e3
                );
            }
        }
    }
}
