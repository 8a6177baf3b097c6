//! The `incremental-batch` reference online method (ONLINE.md; the paper's
//! "batch" curve): Gauss-Newton on everything received so far, from the
//! current estimate, every `EVERY` steps and at the last step, with the
//! reference solver's options. Between two solves a new vertex is placed by
//! its initial guess carried along by the last solve's correction of the
//! newest solved pose, so that an `ESTIMATE` there is dead reckoning from the
//! corrected map. Its step times are flat between solves and spike at each.

use std::process::ExitCode;

use mapbench_evaluator::formats::write_estimate;
use mapbench_evaluator::graph::{Estimate, Graph, PoseGraph, Space, Value};
use mapbench_evaluator::solve::{reference_options, solve};
use mapbench_evaluator::{Format, read_problem};

/// Steps between two solves.
const EVERY: usize = 100;

/// What the method holds: the problem's lines so far, and the last solve's values.
struct Method {
    text: String,
    steps: usize,
    total: usize,
    solved: Option<PoseGraph>,
}

/// The start of the next solve: the solved values where there are some, the
/// others (vertices newer than the last solve) moved by the newest solved
/// pose's correction.
fn carried<S: Space>(g: &mut Graph<S>, solved: &Graph<S>) {
    let n = solved.vertices.values.len().min(g.vertices.values.len());
    let anchor = (0..n).rev().find(|&i| g.vertices.values[i].is_pose());
    let correction = anchor.map_or_else(S::identity, |i| match (&solved.vertices.values[i], &g.vertices.values[i]) {
        (Value::Pose(now), Value::Pose(given)) => S::compose(now, &S::inverse(given)),
        _ => S::identity(),
    });
    for (i, v) in g.vertices.values.iter_mut().enumerate() {
        *v = match (i < n, *v) {
            (true, _) => solved.vertices.values[i],
            (false, Value::Pose(p)) => Value::Pose(S::compose(&correction, &p)),
            (false, Value::Landmark(l)) => Value::Landmark(S::transform_point(&correction, &l)),
        };
    }
}

impl Method {
    /// The problem so far, started where the method has it.
    fn current(&self) -> Result<PoseGraph, String> {
        let mut p = read_problem("steps", self.text.as_bytes(), Some(Format::G2o)).map_err(|e| e.to_string())?;
        match (&mut p, &self.solved) {
            (PoseGraph::Planar(g), Some(PoseGraph::Planar(s))) => carried(g, s),
            (PoseGraph::Spatial(g), Some(PoseGraph::Spatial(s))) => carried(g, s),
            _ => {}
        }
        Ok(p)
    }

    /// Counts a step, and solves when one is due.
    fn advance(&mut self) -> Result<(), String> {
        self.steps += 1;
        if self.steps.is_multiple_of(EVERY) || self.steps == self.total {
            let mut p = self.current()?;
            let solution = solve(&p, &reference_options());
            match (&mut p, &solution.estimate) {
                (PoseGraph::Planar(g), Estimate::Planar(e)) => g.vertices = e.clone(),
                (PoseGraph::Spatial(g), Estimate::Spatial(e)) => g.vertices = e.clone(),
                _ => return Err("the solution's dimension is not the problem's".into()),
            }
            self.solved = Some(p);
        }
        Ok(())
    }

    fn carried_estimate(&self) -> Result<String, String> {
        Ok(match self.current()? {
            PoseGraph::Planar(g) => write_estimate(&Estimate::Planar(g.vertices)),
            PoseGraph::Spatial(g) => write_estimate(&Estimate::Spatial(g.vertices)),
        })
    }
}

impl mapbench_wasi::online::OnlineMethod for Method {
    fn begin(&mut self, steps: usize) {
        self.total = steps;
    }
    fn line(&mut self, line: &str) {
        self.text.push_str(line);
        self.text.push('\n');
    }
    fn step(&mut self, _k: usize) -> Result<(), String> {
        self.advance()
    }
    fn estimate(&mut self) -> Result<String, String> {
        self.carried_estimate()
    }
}

fn main() -> ExitCode {
    mapbench_wasi::online::main(
        "incremental-batch",
        &mut Method { text: String::new(), steps: 0, total: 0, solved: None },
    )
}
