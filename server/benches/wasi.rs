//! The sandbox's overhead: the reference Gauss-Newton run natively and as the
//! WASI module the server runs (the `gn-wasi` baseline), on the same problem,
//! in the same process, measured the same way: reading the g2o bytes,
//! solving, writing the posterior. The module runs as the worker runs it, in
//! a child process without epoch checks, and also in this process with them
//! (as online runs are). Also the module's compilation (once per submission)
//! and the native solver alone (what the "gn" baseline reports).
//!
//! `cargo bench -p mapbench --bench wasi` (release). Datasets come from
//! ../shared/datasets or $MAPBENCH_DATASETS; MAPBENCH_BENCH_RUNS sets the
//! runs per measurement (default 7; the median is reported);
//! MAPBENCH_BENCH_MODULE=FILE runs that module instead of the embedded one
//! (another build of `wasi/src/bin/gauss-newton.rs`, for an A/B of build settings).

#![allow(clippy::unwrap_used, clippy::panic)]

mod common;

use common::datasets_dir;

use std::time::{Duration, Instant};

use mapbench::sandbox::{Limits, Sandbox, reference_module};
use mapbench_evaluator::formats::write_estimate;
use mapbench_evaluator::solve::{reference_options, solve};
use mapbench_evaluator::{Format, Named, evaluate, read_problem};

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

fn main() {
    let Some(dir) = datasets_dir() else {
        println!("wasi bench: no datasets (../shared/datasets or MAPBENCH_DATASETS): skipped");
        return;
    };
    let other = std::env::var_os("MAPBENCH_BENCH_MODULE").map(|f| std::fs::read(&f).unwrap());
    let Some(module_bytes) = other.as_deref().or(reference_module()) else {
        println!("wasi bench: built without the WASI reference module (rustup target add wasm32-wasip1): skipped");
        return;
    };
    let runs: usize = std::env::var("MAPBENCH_BENCH_RUNS").ok().and_then(|s| s.parse().ok()).unwrap_or(7).max(1);
    let sandbox = Sandbox::with_children(env!("CARGO_BIN_EXE_mapbench").into()).unwrap();
    let in_process = Sandbox::new().unwrap();
    let limits = Limits { time: Duration::from_secs(600), ..Limits::default() };
    // With children the sandbox only checks the module (each child compiles
    // it): the compile timed is the in-process one, as a child's is.
    let module = sandbox.compile(module_bytes).unwrap();
    let t = Instant::now();
    let module_here = in_process.compile(module_bytes).unwrap();
    let compile_seconds = t.elapsed().as_secs_f64();
    println!(
        "reference module: {} KiB, compiled in {compile_seconds:.3} s (once per submission, in each child that \
         runs it); {runs} runs each, median",
        module_bytes.len() >> 10
    );
    println!(
        "{:<16} {:>12} {:>12} {:>12} {:>9} {:>14} {:>9} {:>14} {:>14}",
        "dataset",
        "native solve",
        "native run",
        "WASI run",
        "WASI/nat",
        "in-process",
        "/nat",
        "chi2 native",
        "chi2 WASI"
    );
    for name in ["2d/m3500_carlone.g2o", "3d/sphere2500.g2o"] {
        let path = dir.join(name);
        let Ok(bytes) = std::fs::read(&path) else {
            println!("{name}: missing, skipped");
            continue;
        };
        // The same work both ways: parse, solve, write.
        let (mut solve_s, mut native_s, mut wasi_s, mut here_s) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut chi2_native = f64::NAN;
        let mut chi2_wasi = f64::NAN;
        for _ in 0..runs {
            let t = Instant::now();
            let problem = read_problem(name, &bytes, Some(Format::G2o)).unwrap();
            let solution = solve(&problem, &reference_options());
            let out = write_estimate(&solution.estimate);
            native_s.push(t.elapsed().as_secs_f64());
            std::hint::black_box(out);
            solve_s.push(solution.report.seconds);
            chi2_native = solution.report.chi2;

            let run = sandbox.run(&module, bytes.clone(), &limits).unwrap();
            run.outcome.as_ref().unwrap();
            wasi_s.push(run.seconds);
            let here = in_process.run(&module_here, bytes.clone(), &limits).unwrap();
            here.outcome.as_ref().unwrap();
            here_s.push(here.seconds);
            assert_eq!(here.stdout, run.stdout, "the same posterior in this process and in a child");
            let estimate = mapbench_evaluator::read_estimate("wasi", &run.stdout, None).unwrap();
            let named = Named { name: "wasi", estimate: &estimate };
            chi2_wasi = evaluate(&problem, named, None, None).unwrap().chi2.total;
        }
        let (s, n, w, h) = (median(solve_s), median(native_s), median(wasi_s), median(here_s));
        let short = name.rsplit('/').next().unwrap_or(name).trim_end_matches(".g2o");
        println!(
            "{short:<16} {:>10.3} s {:>10.3} s {:>10.3} s {:>8.2}x {:>12.3} s {:>8.2}x {chi2_native:>14.6} {chi2_wasi:>14.6}",
            s,
            n,
            w,
            w / n,
            h,
            h / n
        );
    }
}
