//! The `incremental-smoothing` reference online method (ONLINE.md; the
//! paper's iSAM curve): `evaluator::solve::incremental`, a Gauss-Newton
//! system kept factorised, each step refactoring only the columns its new
//! edges reach and relinearising the vertices that moved; the whole problem
//! converged after the last step. A new vertex starts at its initial guess
//! carried by the current correction of the vertex before it. Pose graphs
//! only (a landmark line fails the run with that reason).

use std::collections::HashMap;
use std::process::ExitCode;

use mapbench_evaluator::formats::write_estimate;
use mapbench_evaluator::graph::{Estimate, Graph, Planar, PoseGraph, Spatial, Value, Vertices};
use mapbench_evaluator::solve::Linearize;
use mapbench_evaluator::solve::incremental::Smoother;
use mapbench_evaluator::{Format, read_problem};

/// The final convergence: update entries below this, at most this many iterations.
const TOLERANCE: f64 = 1e-9;
const ITERATIONS: usize = 50;

/// One dimension's state: the smoother, and each vertex's line and initial guess.
struct Online<S: Linearize<P, L>, const P: usize, const L: usize> {
    smoother: Smoother<S, P, L>,
    lines: HashMap<u64, String>,
    initial: HashMap<u64, S::Pose>,
    last: Option<u64>,
}

impl<S: Linearize<P, L>, const P: usize, const L: usize> Online<S, P, L> {
    fn new() -> Self {
        Online { smoother: Smoother::new(), lines: HashMap::new(), initial: HashMap::new(), last: None }
    }

    /// One step's lines (its vertex line, FIX, its edges) into the smoother.
    fn step(&mut self, lines: &[String], graph: impl Fn(PoseGraph) -> Option<Graph<S>>) -> Result<(), String> {
        let (mut new, mut fixed, mut text) = (None, false, String::new());
        let mut ends = std::collections::HashSet::new();
        for line in lines {
            let mut fields = line.split_ascii_whitespace();
            let tag = fields.next().unwrap_or_default();
            if tag.starts_with("VERTEX") {
                let id: u64 = fields.next().and_then(|f| f.parse().ok()).ok_or("a vertex line without its id")?;
                new = Some(id);
                self.lines.insert(id, line.clone());
            } else if tag == "FIX" {
                fixed = true;
            } else if tag.starts_with("EDGE") {
                // The old ends' vertex lines, so that the step's lines read as a problem.
                for end in fields.take(2) {
                    let id: u64 = end.parse().map_err(|_| format!("an edge end that is no id: {end}"))?;
                    if Some(id) != new && ends.insert(id) {
                        let old = self.lines.get(&id).ok_or_else(|| format!("an edge to vertex {id}, not yet sent"))?;
                        text.push_str(old);
                        text.push('\n');
                    }
                }
            }
        }
        for line in lines.iter().filter(|l| !l.starts_with("FIX")) {
            text.push_str(line);
            text.push('\n');
        }
        let id = new.ok_or("a step without its vertex")?;
        let problem = read_problem("the step", text.as_bytes(), Some(Format::G2o)).map_err(|e| e.to_string())?;
        let g = graph(problem).ok_or("a step of another dimension than the header's")?;
        if !g.landmark_edges.is_empty() || g.vertices.values.iter().any(|v| !v.is_pose()) {
            return Err("incremental-smoothing takes pose graphs (no landmarks)".into());
        }
        let at = g.vertices.index_of(id).ok_or("the step's vertex did not read")? as usize;
        let Value::Pose(given) = g.vertices.values[at] else { return Err("the step's vertex is no pose".into()) };
        // The guess carried by the previous vertex's correction (dead reckoning from the map so far).
        let guess = match self.last.and_then(|p| Some((self.initial.get(&p)?, self.current(p)?))) {
            Some((was, now)) => S::compose(&S::compose(&now, &S::inverse(was)), &given),
            None => given,
        };
        self.initial.insert(id, given);
        self.smoother.add_vertex(id, guess, fixed)?;
        for e in &g.pose_edges {
            let (a, b) = (g.vertices.ids[e.from as usize], g.vertices.ids[e.to as usize]);
            self.smoother.add_edge(a, b, e.measurement, g.information(e))?;
        }
        self.last = Some(id);
        self.smoother.update().map(drop)
    }

    fn current(&self, id: u64) -> Option<S::Pose> {
        self.smoother.pose(id)
    }

    fn estimate(&self) -> Vertices<S> {
        let (ids, poses): (Vec<u64>, Vec<Value<S>>) =
            self.smoother.estimate().into_iter().map(|(id, x)| (id, Value::Pose(x))).unzip();
        let lines = vec![0; ids.len()];
        Vertices::from_columns(ids, poses, lines)
    }
}

enum Method {
    Waiting,
    Planar(Online<Planar, 3, 2>),
    Spatial(Online<Spatial, 6, 3>),
}

struct Module {
    method: Method,
    lines: Vec<String>,
    steps: usize,
}

impl mapbench_wasi::online::OnlineMethod for Module {
    fn begin(&mut self, steps: usize) {
        self.steps = steps;
    }
    fn line(&mut self, line: &str) {
        if line.starts_with("PARAMS") {
            return;
        }
        if matches!(self.method, Method::Waiting) {
            self.method = match line.split_ascii_whitespace().next() {
                Some("VERTEX_SE2") => Method::Planar(Online::new()),
                _ => Method::Spatial(Online::new()),
            };
        }
        self.lines.push(line.to_owned());
    }
    fn step(&mut self, k: usize) -> Result<(), String> {
        let lines = std::mem::take(&mut self.lines);
        match &mut self.method {
            Method::Waiting => return Err(format!("step {k} without a vertex")),
            Method::Planar(m) => m.step(&lines, |p| match p {
                PoseGraph::Planar(g) => Some(g),
                PoseGraph::Spatial(_) => None,
            })?,
            Method::Spatial(m) => m.step(&lines, |p| match p {
                PoseGraph::Spatial(g) => Some(g),
                PoseGraph::Planar(_) => None,
            })?,
        }
        // The last step: the whole problem converged.
        if k + 1 == self.steps {
            match &mut self.method {
                Method::Planar(m) => m.smoother.converge(TOLERANCE, ITERATIONS)?,
                Method::Spatial(m) => m.smoother.converge(TOLERANCE, ITERATIONS)?,
                Method::Waiting => {}
            }
        }
        Ok(())
    }
    fn estimate(&mut self) -> Result<String, String> {
        Ok(match &self.method {
            Method::Waiting => String::new(),
            Method::Planar(m) => write_estimate(&Estimate::Planar(m.estimate())),
            Method::Spatial(m) => write_estimate(&Estimate::Spatial(m.estimate())),
        })
    }
}

fn main() -> ExitCode {
    mapbench_wasi::online::main(
        "incremental-smoothing",
        &mut Module { method: Method::Waiting, lines: Vec::new(), steps: 0 },
    )
}
