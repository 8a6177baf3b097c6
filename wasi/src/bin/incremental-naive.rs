//! The `incremental-naive` reference online method (ONLINE.md; the paper's
//! "naive" curve): at every step, Gauss-Newton on everything received so
//! far, from the problem's own initial guesses, with the reference solver's
//! options. Its step times grow with the problem (the server runs it on
//! small problems only).

use std::process::ExitCode;

use mapbench_evaluator::formats::write_estimate;
use mapbench_evaluator::graph::{Estimate, PoseGraph};
use mapbench_evaluator::solve::{reference_options, solve};
use mapbench_evaluator::{Format, read_problem};

/// The problem's lines so far, and the last step's solution.
struct Method {
    text: String,
    solved: Option<Estimate>,
}

impl mapbench_wasi::online::OnlineMethod for Method {
    fn begin(&mut self, _steps: usize) {}
    fn line(&mut self, line: &str) {
        self.text.push_str(line);
        self.text.push('\n');
    }
    fn step(&mut self, _k: usize) -> Result<(), String> {
        let p = read_problem("steps", self.text.as_bytes(), Some(Format::G2o)).map_err(|e| e.to_string())?;
        self.solved = Some(solve(&p, &reference_options()).estimate);
        Ok(())
    }
    fn estimate(&mut self) -> Result<String, String> {
        match &self.solved {
            Some(e) => Ok(write_estimate(e)),
            // Before the first step nothing was received.
            None => {
                let p = read_problem("steps", self.text.as_bytes(), Some(Format::G2o)).map_err(|e| e.to_string())?;
                Ok(match p {
                    PoseGraph::Planar(g) => write_estimate(&Estimate::Planar(g.vertices)),
                    PoseGraph::Spatial(g) => write_estimate(&Estimate::Spatial(g.vertices)),
                })
            }
        }
    }
}

fn main() -> ExitCode {
    mapbench_wasi::online::main("incremental-naive", &mut Method { text: String::new(), solved: None })
}
