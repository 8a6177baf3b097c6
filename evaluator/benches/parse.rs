//! Speed of the evaluator core on a large generated g2o text held in memory:
//! parsing (problem with the format given and detected, detection alone,
//! estimate), and chi2 and the whole evaluation on the parsed graph.
//!
//! cargo bench -p mapbench-evaluator --bench parse
//!
//! The parse benchmarks report bytes per second of g2o text on one core.
//! POSES (default 150000, about 36 MB of 2D text) sets the size.

#[path = "support/large_g2o.rs"]
mod large_g2o;

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkGroup, Criterion, Throughput, criterion_group, criterion_main, measurement::WallTime};
use large_g2o::Dim;
use mapbench_evaluator::formats::detect;
use mapbench_evaluator::{Format, Named, evaluate, problem_stats, read_estimate, read_problem};

fn poses() -> usize {
    std::env::var("POSES").ok().and_then(|s| s.parse().ok()).unwrap_or(150_000)
}

fn generate(n: usize, dim: Dim) -> (Vec<u8>, Vec<u8>) {
    let (mut problem, mut truth) = (Vec::new(), Vec::new());
    large_g2o::write(n, dim, &mut problem, &mut truth).expect("writing to a Vec does not fail");
    (problem, truth)
}

fn quick(group: &mut BenchmarkGroup<'_, WallTime>) {
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3));
}

fn parse(c: &mut Criterion) {
    let n = poses();
    for (dim, name) in [(Dim::Two, "2d"), (Dim::Three, "3d")] {
        let (problem, truth) = generate(n, dim);
        let mut group = c.benchmark_group(format!("parse_{name}"));
        quick(&mut group);
        group.throughput(Throughput::Bytes(problem.len() as u64));
        group.bench_function("read_problem/format_given", |b| {
            b.iter(|| read_problem("large.g2o", black_box(&problem), Some(Format::G2o)).expect("parses"))
        });
        group.bench_function("read_problem/detected", |b| {
            b.iter(|| read_problem("large.g2o", black_box(&problem), None).expect("parses"))
        });
        // Format detection alone: the pass that "detected" adds.
        group.bench_function("detect", |b| b.iter(|| detect("large.g2o", black_box(&problem)).expect("detects")));
        // The estimate reader on a problem file reads the vertex lines and skips the edge lines.
        group.bench_function("read_estimate/problem_file", |b| {
            b.iter(|| read_estimate("large.g2o", black_box(&problem), Some(Format::G2o)).expect("parses"))
        });
        group.throughput(Throughput::Bytes(truth.len() as u64));
        group.bench_function("read_estimate/truth_file", |b| {
            b.iter(|| read_estimate("large_truth.g2o", black_box(&truth), Some(Format::G2o)).expect("parses"))
        });
        group.finish();
    }
}

fn score(c: &mut Criterion) {
    let n = poses();
    for (dim, name) in [(Dim::Two, "2d"), (Dim::Three, "3d")] {
        let (problem_text, truth_text) = generate(n, dim);
        let problem = read_problem("large.g2o", &problem_text, Some(Format::G2o)).expect("parses");
        let estimate = read_estimate("large.g2o", &problem_text, Some(Format::G2o)).expect("parses");
        let truth = read_estimate("large_truth.g2o", &truth_text, Some(Format::G2o)).expect("parses");
        let edges = problem_stats(&problem).edges as u64;
        let mut group = c.benchmark_group(format!("score_{name}"));
        quick(&mut group);
        group.throughput(Throughput::Elements(edges));
        // problem_stats: edge counts and chi2 of the initial estimate (one pass over the edges).
        group.bench_function("problem_stats", |b| b.iter(|| problem_stats(black_box(&problem))));
        // evaluate: stats + chi2 of the estimate + chi2 of the truth + alignment and errors.
        group.bench_function("evaluate_with_truth", |b| {
            b.iter(|| {
                evaluate(
                    black_box(&problem),
                    Named { name: "large.g2o", estimate: &estimate },
                    Some(Named { name: "large_truth.g2o", estimate: &truth }),
                    None,
                )
                .expect("evaluates")
            })
        });
        group.finish();
    }
}

criterion_group!(benches, parse, score);
criterion_main!(benches);
