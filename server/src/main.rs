//! `mapbench`: the one binary (see the library's `cli` module).

use std::process::ExitCode;

fn main() -> ExitCode {
    mapbench::cli::run()
}
