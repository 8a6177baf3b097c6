//! Reference solvers: Gauss-Newton and Levenberg-Marquardt on sparse Cholesky
//! (faer, AMD fill-reducing ordering, symbolic factorisation once), and
//! Gauss-Seidel relaxation. They minimise exactly the chi2 of [`crate::chi2`].
//!
//! The gauge is fixed by the problem's FIX vertices, or else by its first pose.
//! Stopping rules, iteration and time limits are options; every stop says why,
//! and divergence or a failed factorisation is reported, not hidden.

mod linearize;
mod system;

use std::time::{Duration, Instant};

use nalgebra::{SMatrix, SVector};
use serde::Serialize;

pub use linearize::Linearize;
use system::{Layout, LinearError, NONE, System};

use crate::chi2::chi2;
use crate::graph::{Estimate, Graph, IncidentEdge, PoseGraph, Value, Vertices};

/// A reference solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    GaussNewton,
    LevenbergMarquardt,
    GaussSeidel,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::GaussNewton => "gn",
            Method::LevenbergMarquardt => "lm",
            Method::GaussSeidel => "gauss-seidel",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "gn" | "gauss-newton" => Ok(Method::GaussNewton),
            "lm" | "levenberg-marquardt" => Ok(Method::LevenbergMarquardt),
            "gauss-seidel" | "gs" => Ok(Method::GaussSeidel),
            _ => Err(format!("unknown method '{s}' (expected gn, lm or gauss-seidel)")),
        }
    }
}

/// How long to iterate, and when to call it converged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    pub method: Method,
    pub max_iterations: usize,
    pub time_limit: Option<Duration>,
    /// Converged when an iteration lowers chi2 by less than this fraction of it...
    pub relative_tolerance: f64,
    /// ... or by less than this.
    pub absolute_tolerance: f64,
}

impl Options {
    /// Defaults: 100 iterations (1000 sweeps for Gauss-Seidel), no time limit,
    /// converged when chi2 falls by less than 1e-6 of itself in one iteration:
    /// Gauss-Newton converges quadratically, so the chi2 left above the minimum
    /// is then of the order of 1e-12 relative.
    pub fn new(method: Method) -> Self {
        let max_iterations = if method == Method::GaussSeidel { 1000 } else { 100 };
        Options { method, max_iterations, time_limit: None, relative_tolerance: 1e-6, absolute_tolerance: 1e-9 }
    }
}

/// The one fixed configuration that submitters run on their own machines, so
/// that their reported times can be normalised: Gauss-Newton, at most 100
/// iterations, the default tolerances.
pub fn reference_options() -> Options {
    Options::new(Method::GaussNewton)
}

/// Why a solver stopped.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stop {
    /// chi2 stopped decreasing (by the tolerances).
    Converged,
    MaxIterations,
    TimeLimit,
    /// chi2 grew, or became infinite or NaN; the estimate with the lowest chi2 is returned.
    Diverged,
    /// The normal equations could not be factorised (an under-determined problem).
    LinearSolveFailed,
}

/// chi2 and time after one iteration (iteration 0 is the start).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TracePoint {
    pub iteration: usize,
    pub chi2: f64,
    pub seconds: f64,
}

/// What a solver did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub method: Method,
    pub iterations: usize,
    pub chi2_initial: f64,
    pub chi2: f64,
    /// Solver time: set-up and iterations, no file I/O.
    pub seconds: f64,
    pub converged: bool,
    pub stop: Stop,
    pub trace: Vec<TracePoint>,
}

/// A solver's result: the estimate and the report.
#[derive(Debug, Clone)]
pub struct Solution {
    pub estimate: Estimate,
    pub report: Report,
}

/// Solves `problem` from its own initial estimate.
pub fn solve(problem: &PoseGraph, options: &Options) -> Solution {
    match problem {
        PoseGraph::Planar(g) => {
            let (v, r) = solve_graph::<_, 3, 2>(g, g.vertices.values.clone(), options);
            Solution { estimate: Estimate::Planar(with_values(&g.vertices, v)), report: r }
        }
        PoseGraph::Spatial(g) => {
            let (v, r) = solve_graph::<_, 6, 3>(g, g.vertices.values.clone(), options);
            Solution { estimate: Estimate::Spatial(with_values(&g.vertices, v)), report: r }
        }
    }
}

/// Solves `problem` starting from `start` (for instance from the ground truth, to find the optimum near it).
pub fn solve_from(problem: &PoseGraph, start: &Estimate, options: &Options) -> Result<Solution, crate::EvalError> {
    let named = crate::Named { name: "start", estimate: start };
    match (problem, start) {
        (PoseGraph::Planar(g), Estimate::Planar(s)) => {
            let values = crate::evaluation::match_estimate(named.name, g, s).map_err(crate::EvalError::Mismatch)?;
            let (v, r) = solve_graph::<_, 3, 2>(g, values.into_owned(), options);
            Ok(Solution { estimate: Estimate::Planar(with_values(&g.vertices, v)), report: r })
        }
        (PoseGraph::Spatial(g), Estimate::Spatial(s)) => {
            let values = crate::evaluation::match_estimate(named.name, g, s).map_err(crate::EvalError::Mismatch)?;
            let (v, r) = solve_graph::<_, 6, 3>(g, values.into_owned(), options);
            Ok(Solution { estimate: Estimate::Spatial(with_values(&g.vertices, v)), report: r })
        }
        _ => Err(crate::EvalError::Mismatch(crate::ParseError::new(
            "start",
            0,
            "the start estimate has the other dimension",
        ))),
    }
}

fn with_values<S: crate::graph::Space>(vertices: &Vertices<S>, values: Vec<Value<S>>) -> Vertices<S> {
    let mut v = vertices.clone();
    v.values = values;
    v
}

/// Which vertices hold the gauge: the FIX vertices, or else the first pose.
fn fixed_vertices<S: crate::graph::Space>(g: &Graph<S>) -> Vec<bool> {
    let mut fixed = vec![false; g.vertices.len()];
    if g.fixed.is_empty() {
        if let Some(first) = g.vertices.values.iter().position(Value::is_pose) {
            fixed[first] = true;
        }
    } else {
        for &f in &g.fixed {
            fixed[f as usize] = true;
        }
    }
    fixed
}

/// The block pair and its place in the pattern, per edge.
#[derive(Debug, Clone, Copy)]
struct Slot {
    a: u32,
    b: u32,
    offset: usize,
}

struct Normal<'g, S: crate::graph::Space> {
    g: &'g Graph<S>,
    system: System,
    pose_slots: Vec<Slot>,
    landmark_slots: Vec<Slot>,
}

impl<'g, S: crate::graph::Space> Normal<'g, S> {
    fn new<const P: usize, const L: usize>(g: &'g Graph<S>, fixed: &[bool]) -> Result<Self, LinearError> {
        let sizes = g.vertices.values.iter().map(|v| if v.is_pose() { P } else { L });
        let layout = Layout::new(sizes, fixed);
        let b = |v: u32| layout.block_of[v as usize];
        let couplings: Vec<(u32, u32)> = g
            .pose_edges
            .iter()
            .map(|e| (b(e.from), b(e.to)))
            .chain(g.landmark_edges.iter().map(|e| (b(e.pose), b(e.landmark))))
            .collect();
        let system = System::new(layout, couplings.iter().copied())?;
        let slot = |&(a, b): &(u32, u32)| {
            let offset = if a != NONE && b != NONE && a != b { system.pair_offset(a, b) } else { 0 };
            Slot { a, b, offset }
        };
        let pose_slots = couplings[..g.pose_edges.len()].iter().map(slot).collect();
        let landmark_slots = couplings[g.pose_edges.len()..].iter().map(slot).collect();
        Ok(Normal { g, system, pose_slots, landmark_slots })
    }

    /// Adds J_a^T W J_b to the block (a, b), whichever of a and b comes first.
    fn couple<const RA: usize, const RB: usize, const E: usize>(
        &mut self,
        slot: Slot,
        ja: &SMatrix<f64, E, RA>,
        wjb: &SMatrix<f64, E, RB>,
        wja: &SMatrix<f64, E, RA>,
        jb: &SMatrix<f64, E, RB>,
    ) {
        if slot.a == NONE || slot.b == NONE || slot.a == slot.b {
            return;
        }
        if slot.a < slot.b {
            self.system.add_off_diagonal(slot.b, slot.offset, &(ja.transpose() * wjb));
        } else {
            self.system.add_off_diagonal(slot.a, slot.offset, &(jb.transpose() * wja));
        }
    }

    /// Linearises at `values`: fills H and -b, and returns chi2 there (by
    /// [`crate::chi2`], the metrics' one definition, not by the linearisation's sums).
    fn linearize<const P: usize, const L: usize>(&mut self, values: &[Value<S>]) -> f64
    where
        S: Linearize<P, L>,
    {
        self.system.clear();
        let g = self.g;
        for (k, e) in g.pose_edges.iter().enumerate() {
            let (Value::Pose(xi), Value::Pose(xj)) = (&values[e.from as usize], &values[e.to as usize]) else {
                continue;
            };
            let (r, ji, jj) = S::pose_edge(xi, xj, &e.measurement);
            let w = S::pose_information(&e.information);
            let wr = w * r;
            let (wji, wjj) = (w * ji, w * jj);
            let slot = self.pose_slots[k];
            self.accumulate(slot.a, &ji, &wji, &wr);
            self.accumulate(slot.b, &jj, &wjj, &wr);
            // A self-loop edge (from == to) adds its cross terms to the diagonal block.
            if slot.a == slot.b && slot.a != NONE {
                let cross = ji.transpose() * wjj;
                self.system.add_diagonal(slot.a, &(cross + cross.transpose()));
            }
            self.couple(slot, &ji, &wjj, &wji, &jj);
        }
        for (k, e) in g.landmark_edges.iter().enumerate() {
            let (Value::Pose(xi), Value::Landmark(l)) = (&values[e.pose as usize], &values[e.landmark as usize]) else {
                continue;
            };
            let (r, ji, jl) = S::landmark_edge(xi, &e.offset, l, &e.measurement);
            let w = S::point_information(&e.information);
            let wr = w * r;
            let (wji, wjl) = (w * ji, w * jl);
            let slot = self.landmark_slots[k];
            self.accumulate(slot.a, &ji, &wji, &wr);
            self.accumulate(slot.b, &jl, &wjl, &wr);
            self.couple(slot, &ji, &wjl, &wji, &jl);
        }
        chi2(g, values).total
    }

    fn accumulate<const N: usize, const E: usize>(
        &mut self,
        block: u32,
        j: &SMatrix<f64, E, N>,
        wj: &SMatrix<f64, E, N>,
        wr: &SVector<f64, E>,
    ) {
        if block == NONE {
            return;
        }
        self.system.add_diagonal(block, &(j.transpose() * wj));
        self.system.add_rhs(block, &(-(j.transpose() * wr)));
    }
}

/// `values` moved by `step` (one block per variable vertex).
fn retract<S: Linearize<P, L>, const P: usize, const L: usize>(
    values: &[Value<S>],
    layout: &Layout,
    step: &[f64],
) -> Vec<Value<S>> {
    values
        .iter()
        .enumerate()
        .map(|(v, value)| {
            let b = layout.block_of[v];
            if b == NONE {
                return *value;
            }
            let s = layout.start[b as usize];
            match value {
                Value::Pose(x) => Value::Pose(S::retract_pose(x, &step[s..s + P])),
                Value::Landmark(l) => Value::Landmark(S::retract_point(l, &step[s..s + L])),
            }
        })
        .collect()
}

/// Keeps the trace, the clock and the limits of one run.
struct Run {
    options: Options,
    started: Instant,
    trace: Vec<TracePoint>,
}

impl Run {
    fn new(options: &Options, chi2: f64, started: Instant) -> Self {
        Run { options: *options, started, trace: vec![TracePoint { iteration: 0, chi2, seconds: 0.0 }] }
    }
    fn record(&mut self, iteration: usize, chi2: f64) {
        self.trace.push(TracePoint { iteration, chi2, seconds: self.started.elapsed().as_secs_f64() });
    }
    fn small_decrease(&self, before: f64, after: f64) -> bool {
        let d = before - after;
        d >= 0.0 && (d <= self.options.absolute_tolerance || d <= self.options.relative_tolerance * before)
    }
    fn out_of_time(&self) -> bool {
        self.options.time_limit.is_some_and(|t| self.started.elapsed() >= t)
    }
    fn report(self, chi2_initial: f64, chi2: f64, iterations: usize, stop: Stop) -> Report {
        Report {
            method: self.options.method,
            iterations,
            chi2_initial,
            chi2,
            seconds: self.started.elapsed().as_secs_f64(),
            converged: stop == Stop::Converged,
            stop,
            trace: self.trace,
        }
    }
}

fn solve_graph<S: Linearize<P, L>, const P: usize, const L: usize>(
    g: &Graph<S>,
    start: Vec<Value<S>>,
    options: &Options,
) -> (Vec<Value<S>>, Report) {
    let started = Instant::now();
    let fixed = fixed_vertices(g);
    if options.method == Method::GaussSeidel {
        return gauss_seidel::<S, P, L>(g, start, &fixed, options, started);
    }
    let chi2_initial = chi2(g, &start).total;
    let mut normal = match Normal::new::<P, L>(g, &fixed) {
        Ok(n) => n,
        Err(_) => {
            let run = Run::new(options, chi2_initial, started);
            return (start, run.report(chi2_initial, chi2_initial, 0, Stop::LinearSolveFailed));
        }
    };
    match options.method {
        Method::GaussNewton => gauss_newton::<S, P, L>(&mut normal, start, options, started),
        _ => levenberg_marquardt::<S, P, L>(&mut normal, start, options, started),
    }
}

fn gauss_newton<S: Linearize<P, L>, const P: usize, const L: usize>(
    normal: &mut Normal<'_, S>,
    start: Vec<Value<S>>,
    options: &Options,
    started: Instant,
) -> (Vec<Value<S>>, Report) {
    let mut values = start;
    let mut current = normal.linearize::<P, L>(&values);
    let chi2_initial = current;
    let mut run = Run::new(options, current, started);
    let (mut best, mut best_chi2) = (values.clone(), current);
    let mut iterations = 0;
    let stop = loop {
        if iterations >= options.max_iterations {
            break Stop::MaxIterations;
        }
        if run.out_of_time() {
            break Stop::TimeLimit;
        }
        if normal.system.solve().is_err() {
            break Stop::LinearSolveFailed;
        }
        let next = retract::<S, P, L>(&values, &normal.system.layout, normal.system.step());
        let next_chi2 = normal.linearize::<P, L>(&next);
        iterations += 1;
        run.record(iterations, next_chi2);
        if !next_chi2.is_finite() {
            break Stop::Diverged;
        }
        let previous = current;
        values = next;
        current = next_chi2;
        if current < best_chi2 {
            best_chi2 = current;
            best.clone_from(&values);
        }
        if run.small_decrease(previous, current) {
            break Stop::Converged;
        }
        // Plain Gauss-Newton has no step control: growing for several iterations in a row is divergence.
        let tail = &run.trace[run.trace.len().saturating_sub(4)..];
        if tail.len() == 4 && tail.windows(2).all(|w| w[1].chi2 > w[0].chi2) {
            break Stop::Diverged;
        }
    };
    let report = run.report(chi2_initial, best_chi2, iterations, stop);
    (best, report)
}

fn levenberg_marquardt<S: Linearize<P, L>, const P: usize, const L: usize>(
    normal: &mut Normal<'_, S>,
    start: Vec<Value<S>>,
    options: &Options,
    started: Instant,
) -> (Vec<Value<S>>, Report) {
    let mut values = start;
    let mut current = normal.linearize::<P, L>(&values);
    let chi2_initial = current;
    let mut run = Run::new(options, current, started);
    let mut diagonal = normal.system.diagonal();
    // Marquardt's scaling: damp each variable by its own curvature (bounded away from 0).
    let scale_of = |d: &[f64]| -> Vec<f64> {
        let max = d.iter().copied().fold(0.0f64, f64::max).max(1e-300);
        d.iter().map(|&x| x.max(max * 1e-12)).collect()
    };
    let mut scale = scale_of(&diagonal);
    let mut lambda = 1e-5;
    let mut nu = 2.0;
    let mut iterations = 0;
    let stop = loop {
        if iterations >= options.max_iterations {
            break Stop::MaxIterations;
        }
        if run.out_of_time() {
            break Stop::TimeLimit;
        }
        if lambda > 1e32 {
            // No step of any length lowers chi2: a minimum to the precision of the arithmetic.
            break Stop::Converged;
        }
        normal.system.set_diagonal(&diagonal, lambda, &scale);
        iterations += 1;
        if normal.system.solve().is_err() {
            lambda *= nu;
            nu *= 2.0;
            continue;
        }
        let step = normal.system.step().to_vec();
        // Decrease the quadratic model predicts: rhs . step + lambda * sum scale_i step_i^2.
        let predicted: f64 = normal.system.rhs.iter().zip(&step).map(|(r, s)| r * s).sum::<f64>()
            + lambda * scale.iter().zip(&step).map(|(d, s)| d * s * s).sum::<f64>();
        let next = retract::<S, P, L>(&values, &normal.system.layout, &step);
        let next_chi2 = chi2(normal.g, &next).total;
        let rho = (current - next_chi2) / predicted;
        if next_chi2.is_finite() && next_chi2 < current && rho > 0.0 {
            let previous = current;
            values = next;
            current = normal.linearize::<P, L>(&values);
            diagonal = normal.system.diagonal();
            scale = scale_of(&diagonal);
            run.record(iterations, current);
            lambda *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
            nu = 2.0;
            if run.small_decrease(previous, current) {
                break Stop::Converged;
            }
        } else {
            normal.system.set_diagonal(&diagonal, 0.0, &scale);
            run.record(iterations, current);
            lambda *= nu;
            nu *= 2.0;
        }
    };
    let report = run.report(chi2_initial, current, iterations, stop);
    (values, report)
}

/// Nonlinear block Gauss-Seidel relaxation: each sweep visits the vertices in
/// id order and moves each to the minimum of its own edges' linearised chi2,
/// its neighbours held where they are (the paper's simple reference algorithm).
fn gauss_seidel<S: Linearize<P, L>, const P: usize, const L: usize>(
    g: &Graph<S>,
    start: Vec<Value<S>>,
    fixed: &[bool],
    options: &Options,
    started: Instant,
) -> (Vec<Value<S>>, Report) {
    let incidence = g.incidence();
    let mut values = start;
    let mut current = chi2(g, &values).total;
    let chi2_initial = current;
    let mut run = Run::new(options, current, started);
    let (mut best, mut best_chi2) = (values.clone(), current);
    let mut iterations = 0;
    let stop = loop {
        if iterations >= options.max_iterations {
            break Stop::MaxIterations;
        }
        if run.out_of_time() {
            break Stop::TimeLimit;
        }
        for v in 0..values.len() {
            if fixed[v] {
                continue;
            }
            values[v] = relax_vertex::<S, P, L>(g, &values, v, incidence.at(v));
        }
        iterations += 1;
        let previous = current;
        current = chi2(g, &values).total;
        run.record(iterations, current);
        if !current.is_finite() {
            break Stop::Diverged;
        }
        if current < best_chi2 {
            best_chi2 = current;
            best.clone_from(&values);
        }
        if run.small_decrease(previous, current) {
            break Stop::Converged;
        }
    };
    let report = run.report(chi2_initial, best_chi2, iterations, stop);
    (best, report)
}

fn relax_vertex<S: Linearize<P, L>, const P: usize, const L: usize>(
    g: &Graph<S>,
    values: &[Value<S>],
    v: usize,
    edges: &[IncidentEdge],
) -> Value<S> {
    match values[v] {
        Value::Pose(x) => {
            let mut h = SMatrix::<f64, P, P>::zeros();
            let mut b = SVector::<f64, P>::zeros();
            for &edge in edges {
                match edge {
                    IncidentEdge::Pose(k) => {
                        let e = &g.pose_edges[k as usize];
                        let (Value::Pose(xi), Value::Pose(xj)) = (&values[e.from as usize], &values[e.to as usize])
                        else {
                            continue;
                        };
                        let (r, ji, jj) = S::pose_edge(xi, xj, &e.measurement);
                        let w = S::pose_information(&e.information);
                        let j = if e.from as usize == v { ji } else { jj };
                        let j = if e.from == e.to { ji + jj } else { j };
                        h += j.transpose() * w * j;
                        b += j.transpose() * (w * r);
                    }
                    IncidentEdge::Landmark(k) => {
                        let e = &g.landmark_edges[k as usize];
                        let Value::Landmark(l) = &values[e.landmark as usize] else { continue };
                        let (r, ji, _) = S::landmark_edge(&x, &e.offset, l, &e.measurement);
                        let w = S::point_information(&e.information);
                        h += ji.transpose() * w * ji;
                        b += ji.transpose() * (w * r);
                    }
                }
            }
            match h.cholesky() {
                Some(c) => {
                    let d = -c.solve(&b);
                    Value::Pose(S::retract_pose(&x, d.as_slice()))
                }
                None => values[v],
            }
        }
        Value::Landmark(l) => {
            let mut h = SMatrix::<f64, L, L>::zeros();
            let mut b = SVector::<f64, L>::zeros();
            for &edge in edges {
                if let IncidentEdge::Landmark(k) = edge {
                    let e = &g.landmark_edges[k as usize];
                    let Value::Pose(xi) = &values[e.pose as usize] else { continue };
                    let (r, _, jl) = S::landmark_edge(xi, &e.offset, &l, &e.measurement);
                    let w = S::point_information(&e.information);
                    h += jl.transpose() * w * jl;
                    b += jl.transpose() * (w * r);
                }
            }
            match h.cholesky() {
                Some(c) => Value::Landmark(S::retract_point(&l, (-c.solve(&b)).as_slice())),
                None => values[v],
            }
        }
    }
}

#[cfg(test)]
mod tests;
