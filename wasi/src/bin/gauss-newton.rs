//! The reference solver as a WASI module: the same Gauss-Newton, with the same
//! options, as `mapbench solve --reference` and the server's "gn" baseline.
//! The server runs it under the sandbox that runs code submissions, so the
//! times of the two are measured the same way.

use std::process::ExitCode;

use mapbench_evaluator::formats::write_estimate;
use mapbench_evaluator::solve::{reference_options, solve};
use mapbench_evaluator::{Format, read_problem};

fn main() -> ExitCode {
    let run = || -> Result<(), String> {
        let bytes = mapbench_wasi::read_stdin().map_err(|e| format!("reading stdin: {e}"))?;
        let problem = read_problem("stdin", &bytes, Some(Format::G2o)).map_err(|e| e.to_string())?;
        let solution = solve(&problem, &reference_options());
        let r = &solution.report;
        eprintln!(
            "gauss-newton: {} iterations, chi2 {:.6} -> {:.6}, stopped: {:?}",
            r.iterations, r.chi2_initial, r.chi2, r.stop
        );
        mapbench_wasi::write_stdout(&write_estimate(&solution.estimate)).map_err(|e| format!("writing stdout: {e}"))
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("gauss-newton: {e}");
            ExitCode::FAILURE
        }
    }
}
