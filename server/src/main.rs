//! `mapbench`: the one binary. Today: `info` and `score` (the evaluator on the
//! command line); the server, worker and client commands join it later.

mod cli;
mod files;
mod generate_cmd;
mod study_cmd;

use std::process::ExitCode;

fn main() -> ExitCode {
    cli::run()
}
