//! Reference solvers: Gauss-Newton and Levenberg-Marquardt on sparse Cholesky
//! (faer; AMD fill-reducing ordering, or COLAMD where a heavy factor is lighter
//! by it; symbolic factorisation once), and
//! Gauss-Seidel relaxation, which minimise exactly the chi2 of [`crate::chi2`];
//! and the robust methods (`robust.rs`), which minimise a kernel's cost of
//! each edge's error in the Lie chart (`linearize.rs`).
//!
//! The gauge is fixed by the problem's FIX vertices, or else by its first pose.
//! Stopping rules, iteration and time limits are options; every stop says why,
//! and divergence or a failed factorisation is reported, not hidden.

pub mod incremental;
mod linearize;
mod products;
mod robust;
mod system;

use std::time::{Duration, Instant};

use nalgebra::{SMatrix, SVector};
use serde::Serialize;

use linearize::Chart;
pub use linearize::Linearize;
use products::{mul, tr_mul};
pub use system::LinearError;
use system::{Layout, NONE, System};

/// A fill-reducing ordering (AMD) of `n` nodes joined by `pairs`: position -> node.
pub fn fill_reducing_order(n: usize, pairs: &[(usize, usize)]) -> Result<Vec<usize>, LinearError> {
    system::fill_reducing_order(n, pairs)
}

use crate::chi2::{chi2, chi2_handing_out};
use crate::graph::{Estimate, Graph, IncidentEdge, PoseGraph, Value, Vertices};

/// A reference solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    GaussNewton,
    LevenbergMarquardt,
    GaussSeidel,
    /// Iteratively reweighted Gauss-Newton on the Huber M-estimator.
    Huber,
    /// Iteratively reweighted Gauss-Newton on the Cauchy M-estimator.
    Cauchy,
    /// Dynamic covariance scaling (Agarwal et al. 2013), by the same reweighting.
    Dcs,
    /// Graduated non-convexity with the truncated-least-squares cost (Yang et al. 2020).
    GncTls,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::GaussNewton => "gn",
            Method::LevenbergMarquardt => "lm",
            Method::GaussSeidel => "gauss-seidel",
            Method::Huber => "huber",
            Method::Cauchy => "cauchy",
            Method::Dcs => "dcs",
            Method::GncTls => "gnc-tls",
        }
    }

    /// Whether it down-weights edges (and so reports a weight per edge).
    pub fn is_robust(self) -> bool {
        matches!(self, Method::Huber | Method::Cauchy | Method::Dcs | Method::GncTls)
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "gn" | "gauss-newton" => Ok(Method::GaussNewton),
            "lm" | "levenberg-marquardt" => Ok(Method::LevenbergMarquardt),
            "gauss-seidel" | "gs" => Ok(Method::GaussSeidel),
            "huber" => Ok(Method::Huber),
            "cauchy" => Ok(Method::Cauchy),
            "dcs" => Ok(Method::Dcs),
            "gnc-tls" => Ok(Method::GncTls),
            _ => Err(format!("unknown method '{s}' (expected gn, lm, gauss-seidel, huber, cauchy, dcs or gnc-tls)")),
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
    /// The robust methods' kernel width: the Mahalanobis distance sqrt(e^T Omega e)
    /// at which the kernel starts to down-weight an edge. `None`: the square
    /// root of the chi-square distribution's 0.99 quantile for the edge's dimension.
    pub kernel_width: Option<f64>,
}

impl Options {
    /// Defaults: 100 iterations (1000 sweeps for Gauss-Seidel), no time limit,
    /// converged when chi2 falls by less than 1e-6 of itself in one iteration:
    /// Gauss-Newton converges quadratically, so the chi2 left above the minimum
    /// is then of the order of 1e-12 relative.
    ///
    /// Huber, Cauchy and DCS stop as GTSAM's Levenberg-Marquardt does by
    /// default (the robust cost falling by less than 1e-5 of itself, or by less
    /// than 2e-5: GTSAM's 1e-5 on its error, half the cost), since they take its
    /// loop (`Damping::Tenfold`): from the same file they then end where GTSAM
    /// ends, every edge classified alike (BENCHMARKS.md section 13).
    pub fn new(method: Method) -> Self {
        let max_iterations = if method == Method::GaussSeidel { 1000 } else { 100 };
        let (relative_tolerance, absolute_tolerance) = match method {
            Method::Huber | Method::Cauchy | Method::Dcs => (1e-5, 2e-5),
            _ => (1e-6, 1e-9),
        };
        Options { method, max_iterations, time_limit: None, relative_tolerance, absolute_tolerance, kernel_width: None }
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
    /// Edges whose information matrix is indefinite, so that the solver
    /// weighed them with its nearest positive semi-definite matrix instead.
    pub projected_information: usize,
    pub trace: Vec<TracePoint>,
    /// A robust method's final weight per edge (pose-pose edges in file order,
    /// then pose-landmark edges), in [0, 1]: the factor its information was
    /// scaled by; below 0.5 the edge counts as rejected.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weights: Option<Vec<f64>>,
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
    match (problem, start) {
        (PoseGraph::Planar(g), Estimate::Planar(s)) => {
            let values = crate::evaluation::match_estimate("start", g, s).map_err(crate::EvalError::Mismatch)?;
            let (v, r) = solve_graph::<_, 3, 2>(g, values.into_owned(), options);
            Ok(Solution { estimate: Estimate::Planar(with_values(&g.vertices, v)), report: r })
        }
        (PoseGraph::Spatial(g), Estimate::Spatial(s)) => {
            let values = crate::evaluation::match_estimate("start", g, s).map_err(crate::EvalError::Mismatch)?;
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

/// The information matrices the solvers weigh residuals with: the problem's
/// own, except that an indefinite one (some datasets have them: cubicle's
/// edges, for one) is replaced by its nearest positive semi-definite matrix,
/// its negative eigenvalues set to zero. With an indefinite matrix chi2 is not
/// bounded below and no minimum exists; the reported chi2 is always the
/// problem's own.
struct Weights<const P: usize, const L: usize> {
    /// One per entry of the graph's `pose_informations` (an edge's: [`Self::pose`]).
    pose_table: Vec<SMatrix<f64, P, P>>,
    landmark: Vec<SMatrix<f64, L, L>>,
    /// How many edges' matrices were replaced.
    projected: usize,
}

/// The nearest positive semi-definite matrix (in the Frobenius norm), and whether it differs.
fn nearest_psd<const N: usize>(m: SMatrix<f64, N, N>) -> (SMatrix<f64, N, N>, bool) {
    // Positive definite (the usual case) is cheap to recognise.
    if m.cholesky().is_some() {
        return (m, false);
    }
    let symmetric = nalgebra::DMatrix::from_column_slice(N, N, ((m + m.transpose()) * 0.5).as_slice());
    let eigen = symmetric.symmetric_eigen();
    if eigen.eigenvalues.iter().all(|&v| v >= 0.0) {
        return (m, false);
    }
    let clamped = eigen.eigenvalues.map(|v| v.max(0.0));
    let v = &eigen.eigenvectors;
    let psd = v * nalgebra::DMatrix::from_diagonal(&clamped) * v.transpose();
    (SMatrix::<f64, N, N>::from_column_slice(psd.as_slice()), true)
}

impl<const P: usize, const L: usize> Weights<P, L> {
    fn new<S: Linearize<P, L>>(g: &Graph<S>) -> Self {
        // Each entry of the table projected once; `projected` counts edges.
        let (pose_table, changed): (Vec<_>, Vec<bool>) =
            g.pose_informations.iter().map(|m| nearest_psd(S::pose_information(m))).unzip();
        let mut projected = g.pose_edges_flagged(&changed);
        let mut landmark = Vec::with_capacity(g.landmark_edges.len());
        for e in &g.landmark_edges {
            let (m, changed) = nearest_psd(S::point_information(&e.information));
            projected += usize::from(changed);
            landmark.push(m);
        }
        Weights { pose_table, landmark, projected }
    }

    /// The weight of a pose edge of the graph these weights are of.
    fn pose<S: crate::graph::Space>(&self, e: &crate::graph::PoseEdge<S>) -> &SMatrix<f64, P, P> {
        &self.pose_table[e.info as usize]
    }

    /// Each edge's e^T W e at `values` (pose-pose edges, then pose-landmark
    /// edges), its error e taken in `chart`: in [`Chart::G2o`] what
    /// [`Self::objective`] sums; for the robust methods.
    fn costs<S: Linearize<P, L>>(&self, g: &Graph<S>, chart: Chart, values: &[Value<S>], out: &mut Vec<f64>) {
        out.clear();
        for e in &g.pose_edges {
            let w = self.pose(e);
            out.push(match (&values[e.from as usize], &values[e.to as usize]) {
                (Value::Pose(xi), Value::Pose(xj)) => {
                    let r = chart.pose_residual::<S, P, L>(xi, xj, &e.measurement);
                    r.dot(&(w * r))
                }
                _ => 0.0,
            });
        }
        for (e, w) in g.landmark_edges.iter().zip(&self.landmark) {
            out.push(match (&values[e.pose as usize], &values[e.landmark as usize]) {
                (Value::Pose(xi), Value::Landmark(l)) => {
                    let r = S::landmark_residual(xi, &e.offset, l, &e.measurement);
                    r.dot(&(w * r))
                }
                _ => 0.0,
            });
        }
    }

    /// What the least-squares solvers minimise: chi2 itself unless some
    /// matrices were replaced (in [`Chart::G2o`], as chi2).
    fn objective<S: Linearize<P, L>>(&self, g: &Graph<S>, values: &[Value<S>]) -> f64 {
        self.objective_handing_out(g, values, |_| {})
    }

    /// [`Self::objective`], with each pose-pose edge's residual pushed onto
    /// `kept` (cleared first) in edge order.
    fn objective_keeping<S: Linearize<P, L>>(
        &self,
        g: &Graph<S>,
        values: &[Value<S>],
        kept: &mut Vec<S::PoseResidual>,
    ) -> f64 {
        kept.clear();
        let total = self.objective_handing_out(g, values, |r| kept.push(*r));
        if kept.len() != g.pose_edges.len() {
            // An edge without two poses kept nothing: the next sweep computes every residual.
            kept.clear();
        }
        total
    }

    /// [`Self::objective`], handing each pose-pose edge's residual to `keep` in edge order.
    fn objective_handing_out<S: Linearize<P, L>>(
        &self,
        g: &Graph<S>,
        values: &[Value<S>],
        mut keep: impl FnMut(&S::PoseResidual),
    ) -> f64 {
        if self.projected == 0 {
            return chi2_handing_out(g, values, keep).total;
        }
        let mut total = 0.0;
        for e in &g.pose_edges {
            let w = self.pose(e);
            if let (Value::Pose(xi), Value::Pose(xj)) = (&values[e.from as usize], &values[e.to as usize]) {
                let residual = S::pose_edge_residual(xi, xj, &e.measurement);
                keep(&residual);
                let r = S::pose_error(&residual);
                total += r.dot(&(w * r));
            }
        }
        for (e, w) in g.landmark_edges.iter().zip(&self.landmark) {
            if let (Value::Pose(xi), Value::Landmark(l)) = (&values[e.pose as usize], &values[e.landmark as usize]) {
                let r = S::landmark_residual(xi, &e.offset, l, &e.measurement);
                total += r.dot(&(w * r));
            }
        }
        total
    }
}

/// The block pair and its place in the pattern, per edge.
#[derive(Debug, Clone, Copy)]
struct Slot {
    a: u32,
    b: u32,
    offset: usize,
    /// Whether the pair (a, b) is in H's pattern (see [`Normal::leave_out_weightless`]).
    coupled: bool,
}

struct Normal<'g, S: Linearize<P, L>, const P: usize, const L: usize> {
    g: &'g Graph<S>,
    weights: Weights<P, L>,
    system: System,
    pose_slots: Vec<Slot>,
    landmark_slots: Vec<Slot>,
    /// The robust methods' factor per edge (pose edges, then landmark edges)
    /// on its information matrix; empty: every factor is 1.
    scale: Vec<f64>,
    /// The blocks in vertex order, to build the pattern again.
    base: Layout,
    /// Per edge (pose edges, then landmark edges): left out of H's pattern
    /// (its factor in `scale` is 0); empty: none is.
    left_out: Vec<bool>,
    /// The chart of `fill`, `costs` and the solvers' retraction: g2o's but for the robust methods.
    chart: Chart,
}

impl<'g, S: Linearize<P, L>, const P: usize, const L: usize> Normal<'g, S, P, L> {
    fn new(g: &'g Graph<S>, fixed: &[bool], weights: Weights<P, L>) -> Result<Self, LinearError> {
        let sizes = g.vertices.values.iter().map(|v| if v.is_pose() { P } else { L });
        let base = Layout::new(sizes, fixed);
        let (system, pose_slots, landmark_slots) = Self::pattern(g, &base, &[])?;
        Ok(Normal {
            g,
            weights,
            system,
            pose_slots,
            landmark_slots,
            scale: Vec::new(),
            base,
            left_out: Vec::new(),
            chart: Chart::G2o,
        })
    }

    /// The system of `g`'s edges but the `left_out` ones, and each edge's slot in it.
    fn pattern(g: &Graph<S>, base: &Layout, left_out: &[bool]) -> Result<(System, Vec<Slot>, Vec<Slot>), LinearError> {
        let b = |v: u32| base.block_of[v as usize];
        let coupled = |k: usize| !left_out.get(k).copied().unwrap_or(false);
        let n = g.pose_edges.len();
        let couplings: Vec<(u32, u32)> = g
            .pose_edges
            .iter()
            .map(|e| (b(e.from), b(e.to)))
            .chain(g.landmark_edges.iter().map(|e| (b(e.pose), b(e.landmark))))
            .enumerate()
            .filter(|&(k, _)| coupled(k))
            .map(|(_, p)| p)
            .collect();
        let system = System::new(base.clone(), couplings.iter().copied())?;
        // The system numbers the blocks in its own (elimination) order.
        let b = |v: u32| system.layout.block_of[v as usize];
        let slot = |(a, b): (u32, u32), coupled: bool| {
            let coupled = coupled && a != NONE && b != NONE && a != b;
            let offset = if coupled { system.pair_offset(a, b) } else { 0 };
            Slot { a, b, offset, coupled }
        };
        let pose_slots = g.pose_edges.iter().enumerate().map(|(k, e)| slot((b(e.from), b(e.to)), coupled(k))).collect();
        let landmark_slots = g
            .landmark_edges
            .iter()
            .enumerate()
            .map(|(k, e)| slot((b(e.pose), b(e.landmark)), coupled(n + k)))
            .collect();
        Ok((system, pose_slots, landmark_slots))
    }

    /// Builds H's pattern again without the edges whose factor in `scale` is
    /// 0 (GNC-TLS's rejected edges), when that set changed since the last
    /// build. Such an edge adds nothing to H or b (`fill` skips it), but its
    /// coupling of two far-apart poses stays in the factor as fill: on M3500
    /// with 10 % false closures the factor of every edge has 2.4 times the
    /// entries of the factor without them (BENCHMARKS.md section 13).
    /// Exact: the system is the same, only its zeros are not stored.
    fn leave_out_weightless(&mut self) -> Result<(), LinearError> {
        let left_out: Vec<bool> = self.scale.iter().map(|&f| f == 0.0).collect();
        // An empty set and one of no edge are the same pattern.
        let none = |l: &[bool]| !l.contains(&true);
        if left_out == self.left_out || (none(&left_out) && none(&self.left_out)) {
            return Ok(());
        }
        let (system, pose_slots, landmark_slots) = Self::pattern(self.g, &self.base, &left_out)?;
        self.system = system;
        self.pose_slots = pose_slots;
        self.landmark_slots = landmark_slots;
        self.left_out = left_out;
        Ok(())
    }

    /// The least-squares solvers' objective, in g2o's chart whatever `chart`
    /// is (the robust methods' cost comes from [`Self::costs`]).
    fn objective(&self, values: &[Value<S>]) -> f64 {
        self.weights.objective(self.g, values)
    }

    /// Each edge's cost e^T W e at `values`, in this system's chart (see [`Weights::costs`]).
    fn costs(&self, values: &[Value<S>], out: &mut Vec<f64>) {
        self.weights.costs(self.g, self.chart, values, out);
    }

    /// `values` moved by `step` (one block per variable vertex), in this system's chart.
    fn retract(&self, values: &[Value<S>], step: &[f64]) -> Vec<Value<S>> {
        let layout = &self.system.layout;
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
                    Value::Pose(x) => Value::Pose(self.chart.retract_pose::<S, P, L>(x, &step[s..s + P])),
                    Value::Landmark(l) => Value::Landmark(S::retract_point(l, &step[s..s + L])),
                }
            })
            .collect()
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
        if !slot.coupled {
            return;
        }
        if slot.a < slot.b {
            self.system.add_off_diagonal(slot.a, slot.offset, &tr_mul(ja, wjb));
        } else {
            self.system.add_off_diagonal(slot.b, slot.offset, &tr_mul(jb, wja));
        }
    }

    /// Linearises at `values`: fills H and -b, and returns the objective there.
    fn linearize(&mut self, values: &[Value<S>]) -> f64 {
        self.fill(values);
        self.objective(values)
    }

    /// Fills H and -b at `values`, each edge's information scaled by its factor.
    fn fill(&mut self, values: &[Value<S>]) {
        self.system.clear();
        let g = self.g;
        for (k, e) in g.pose_edges.iter().enumerate() {
            let (Value::Pose(xi), Value::Pose(xj)) = (&values[e.from as usize], &values[e.to as usize]) else {
                continue;
            };
            let w = match self.scale.get(k) {
                // Weightless: nothing to add (and perhaps no place for it, see `leave_out_weightless`).
                Some(&0.0) => continue,
                Some(&f) => self.weights.pose(e) * f,
                None => *self.weights.pose(e),
            };
            let (r, ji, jj) = self.chart.pose_edge::<S, P, L>(xi, xj, &e.measurement);
            let wr = mul(&w, &r);
            let (wji, wjj) = (mul(&w, &ji), mul(&w, &jj));
            let slot = self.pose_slots[k];
            self.accumulate(slot.a, &ji, &wji, &wr);
            self.accumulate(slot.b, &jj, &wjj, &wr);
            // A self-loop edge (from == to) adds its cross terms to the diagonal block.
            if slot.a == slot.b && slot.a != NONE {
                let cross = tr_mul(&ji, &wjj);
                self.system.add_diagonal(slot.a, &(cross + cross.transpose()));
            }
            self.couple(slot, &ji, &wjj, &wji, &jj);
        }
        for (k, e) in g.landmark_edges.iter().enumerate() {
            let (Value::Pose(xi), Value::Landmark(l)) = (&values[e.pose as usize], &values[e.landmark as usize]) else {
                continue;
            };
            let w = match self.scale.get(g.pose_edges.len() + k) {
                Some(&0.0) => continue,
                Some(&f) => self.weights.landmark[k] * f,
                None => self.weights.landmark[k],
            };
            let (r, ji, jl) = self.chart.landmark_edge::<S, P, L>(xi, &e.offset, l, &e.measurement);
            let wr = mul(&w, &r);
            let (wji, wjl) = (mul(&w, &ji), mul(&w, &jl));
            let slot = self.landmark_slots[k];
            self.accumulate(slot.a, &ji, &wji, &wr);
            self.accumulate(slot.b, &jl, &wjl, &wr);
            self.couple(slot, &ji, &wjl, &wji, &jl);
        }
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
        self.system.add_diagonal(block, &tr_mul(j, wj));
        self.system.add_rhs(block, &(-tr_mul(j, wr)));
    }
}

/// Keeps the trace (of chi2, the metric), the clock and the limits of one run.
struct Run<'g, S: crate::graph::Space> {
    g: &'g Graph<S>,
    options: Options,
    started: Instant,
    trace: Vec<TracePoint>,
    projected: usize,
}

impl<'g, S: crate::graph::Space> Run<'g, S> {
    fn new(g: &'g Graph<S>, options: &Options, start: &[Value<S>], started: Instant, projected: usize) -> Self {
        let chi2 = chi2(g, start).total;
        Run { g, options: *options, started, trace: vec![TracePoint { iteration: 0, chi2, seconds: 0.0 }], projected }
    }
    /// Records chi2 after an iteration (the objective itself when no matrix was replaced).
    fn record(&mut self, iteration: usize, values: &[Value<S>], objective: f64) {
        let chi2 = if self.projected == 0 && !self.options.method.is_robust() {
            objective
        } else {
            chi2(self.g, values).total
        };
        self.trace.push(TracePoint { iteration, chi2, seconds: self.started.elapsed().as_secs_f64() });
    }
    fn small_decrease(&self, before: f64, after: f64) -> bool {
        let d = before - after;
        d >= 0.0 && (d <= self.options.absolute_tolerance || d <= self.options.relative_tolerance * before)
    }
    fn out_of_time(&self) -> bool {
        self.options.time_limit.is_some_and(|t| self.started.elapsed() >= t)
    }
    fn report(self, values: &[Value<S>], iterations: usize, stop: Stop) -> Report {
        Report {
            method: self.options.method,
            iterations,
            chi2_initial: self.trace[0].chi2,
            chi2: chi2(self.g, values).total,
            seconds: self.started.elapsed().as_secs_f64(),
            converged: stop == Stop::Converged,
            stop,
            projected_information: self.projected,
            trace: self.trace,
            weights: None,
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
    let weights = Weights::<P, L>::new(g);
    let run = Run::new(g, options, &start, started, weights.projected);
    if options.method == Method::GaussSeidel {
        return gauss_seidel(g, start, &fixed, &weights, run);
    }
    let mut normal = match Normal::new(g, &fixed, weights) {
        Ok(n) => n,
        Err(_) => {
            let report = run.report(&start, 0, Stop::LinearSolveFailed);
            return (start, report);
        }
    };
    match options.method {
        Method::GaussNewton => gauss_newton(&mut normal, start, run),
        Method::LevenbergMarquardt | Method::GaussSeidel => levenberg_marquardt(&mut normal, start, run),
        Method::Huber | Method::Cauchy | Method::Dcs | Method::GncTls => robust::solve(&mut normal, start, run),
    }
}

fn gauss_newton<S: Linearize<P, L>, const P: usize, const L: usize>(
    normal: &mut Normal<'_, S, P, L>,
    start: Vec<Value<S>>,
    mut run: Run<'_, S>,
) -> (Vec<Value<S>>, Report) {
    let mut values = start;
    let mut current = normal.linearize(&values);
    let (mut best, mut best_objective) = (values.clone(), current);
    let mut iterations = 0;
    let mut rising = 0;
    let stop = loop {
        if iterations >= run.options.max_iterations {
            break Stop::MaxIterations;
        }
        if run.out_of_time() {
            break Stop::TimeLimit;
        }
        if normal.system.solve().is_err() {
            break Stop::LinearSolveFailed;
        }
        let next = normal.retract(&values, normal.system.step());
        // The objective first: the normal equations are filled at the new
        // estimate only when another iteration follows (the last one's fill
        // was 4 % of a small problem's solve).
        let next_objective = normal.objective(&next);
        iterations += 1;
        run.record(iterations, &next, next_objective);
        if !next_objective.is_finite() {
            break Stop::Diverged;
        }
        let previous = current;
        values = next;
        current = next_objective;
        if current < best_objective {
            best_objective = current;
            best.clone_from(&values);
        }
        if run.small_decrease(previous, current) {
            break Stop::Converged;
        }
        // Plain Gauss-Newton has no step control: growing three times in a row is divergence.
        rising = if current > previous { rising + 1 } else { 0 };
        if rising >= 3 {
            break Stop::Diverged;
        }
        normal.fill(&values);
    };
    let report = run.report(&best, iterations, stop);
    (best, report)
}

fn levenberg_marquardt<S: Linearize<P, L>, const P: usize, const L: usize>(
    normal: &mut Normal<'_, S, P, L>,
    start: Vec<Value<S>>,
    mut run: Run<'_, S>,
) -> (Vec<Value<S>>, Report) {
    let mut iterations = 0;
    let max = run.options.max_iterations;
    let (values, stop) = damped(normal, start, &mut run, &mut Chi2Objective, Damping::Nielsen, &mut iterations, max);
    let report = run.report(&values, iterations, stop);
    (values, report)
}

/// What [`damped`] minimises, and how it linearises there.
trait Objective<S: Linearize<P, L>, const P: usize, const L: usize> {
    /// Fills the normal equations at `values`.
    fn fill(&mut self, normal: &mut Normal<'_, S, P, L>, values: &[Value<S>]);
    /// The objective at `values`.
    fn value(&mut self, normal: &Normal<'_, S, P, L>, values: &[Value<S>]) -> f64;
}

/// chi2 (with the solvers' information matrices): the plain least-squares problem.
struct Chi2Objective;

impl<S: Linearize<P, L>, const P: usize, const L: usize> Objective<S, P, L> for Chi2Objective {
    fn fill(&mut self, normal: &mut Normal<'_, S, P, L>, values: &[Value<S>]) {
        normal.fill(values);
    }
    fn value(&mut self, normal: &Normal<'_, S, P, L>, values: &[Value<S>]) -> f64 {
        normal.objective(values)
    }
}

/// How Levenberg-Marquardt's damping follows its steps, and what counts against its limit.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Damping {
    /// Nielsen's: an accepted step scales lambda by max(1/3, 1 - (2 gain - 1)^3)
    /// (a third at a perfect model, more at a poor one), rejections grow it 2x, 4x,
    /// 8x, ...; every factorisation counts.
    Nielsen,
    /// GTSAM's default: lambda /10 on an accepted step (one whose cost falls by
    /// more than 1e-3 of the model's prediction) and x10 on a rejected one,
    /// converged when it reaches 1e5 (no damping up to 1e4 found a step that
    /// lowers the cost) or when a rejected step moves the cost by less than the
    /// relative tolerance, and only accepted steps count (GTSAM's iterations;
    /// the report's count, every factorisation, is larger), so that a method run here
    /// takes GTSAM's path to the same point (the robust M-estimators: see
    /// [`robust`]).
    Tenfold,
}

/// Levenberg-Marquardt iterations on `objective` from `start` until `max` of
/// them count (by `damping`): the estimate and why it stopped. Every
/// factorisation is added to `iterations` (the report's count); the trace goes to `run`.
fn damped<S: Linearize<P, L>, const P: usize, const L: usize>(
    normal: &mut Normal<'_, S, P, L>,
    start: Vec<Value<S>>,
    run: &mut Run<'_, S>,
    objective: &mut impl Objective<S, P, L>,
    damping: Damping,
    iterations: &mut usize,
    max: usize,
) -> (Vec<Value<S>>, Stop) {
    let mut values = start;
    let mut current = objective.value(normal, &values);
    objective.fill(normal, &values);
    let mut diagonal = normal.system.diagonal();
    // Marquardt's scaling: damp each variable by its own curvature (bounded away from 0).
    // Levenberg's damping, lambda * I (as GTSAM's default): on the datasets here it
    // reached the better minimum (cubicle) in fewer iterations than Marquardt's
    // lambda * diag(H), which creeps along valleys where curvatures differ widely.
    let scale = vec![1.0; diagonal.len()];
    let mut lambda = 1e-5;
    let mut nu = 2.0;
    // GTSAM's bound on lambda, and the least gain ratio it accepts a step at.
    let (largest, least_gain) = match damping {
        Damping::Nielsen => (1e32, 0.0),
        Damping::Tenfold => (Damping::TENFOLD_LARGEST, 1e-3),
    };
    let mut counted = 0;
    let stop = loop {
        if counted >= max {
            break Stop::MaxIterations;
        }
        if run.out_of_time() {
            break Stop::TimeLimit;
        }
        if lambda >= largest {
            // No step of any length lowers the cost: a minimum to the precision of the arithmetic.
            break Stop::Converged;
        }
        normal.system.set_diagonal(&diagonal, lambda, &scale);
        *iterations += 1;
        if damping == Damping::Nielsen {
            counted += 1;
        }
        let solved = normal.system.solve().is_ok();
        let mut accepted = false;
        if solved {
            let step = normal.system.step().to_vec();
            // Decrease the quadratic model predicts: rhs . step + lambda * |step|^2.
            let predicted: f64 = normal.system.rhs.iter().zip(&step).map(|(r, s)| r * s).sum::<f64>()
                + lambda * scale.iter().zip(&step).map(|(d, s)| d * s * s).sum::<f64>();
            let next = normal.retract(&values, &step);
            let next_objective = objective.value(normal, &next);
            let gain = (current - next_objective) / predicted;
            accepted = next_objective.is_finite() && next_objective < current && gain > least_gain;
            if !accepted
                && damping == Damping::Tenfold
                && (current - next_objective).abs() < run.options.relative_tolerance * current
            {
                // GTSAM's other stop: a rejected step that moves the cost by less than the
                // relative tolerance ends the search (a larger lambda would move it less).
                break Stop::Converged;
            }
            if accepted {
                let previous = current;
                values = next;
                current = next_objective;
                run.record(*iterations, &values, current);
                if damping == Damping::Tenfold {
                    counted += 1;
                }
                // Linearised again only when another iteration follows (see `gauss_newton`).
                if run.small_decrease(previous, current) {
                    break Stop::Converged;
                }
                if counted >= max {
                    break Stop::MaxIterations;
                }
                objective.fill(normal, &values);
                diagonal = normal.system.diagonal();
                (lambda, nu) = damping.after_accepted(lambda, gain);
            }
        }
        if !accepted {
            // The damped diagonal stays: the next trial sets its own, and a fill clears it.
            if solved {
                run.record(*iterations, &values, current);
            }
            (lambda, nu) = damping.after_rejected(lambda, nu);
        }
    };
    (values, stop)
}

impl Damping {
    /// GTSAM's bound on lambda: at it no step of any length lowers the cost.
    const TENFOLD_LARGEST: f64 = 1e5;
    /// Tenfold's floor under lambda. GTSAM's has none; this one changes no bit of
    /// a diagonal above 1e-13, so the damped systems under it are GTSAM's undamped
    /// ones too, and it keeps lambda off 0, where rejected steps would retry one
    /// undamped system for ever (after 319 accepted steps without a floor).
    const TENFOLD_LEAST: f64 = 1e-30;

    /// Lambda and Nielsen's growth factor after an accepted step of gain ratio `gain`.
    fn after_accepted(self, lambda: f64, gain: f64) -> (f64, f64) {
        match self {
            Damping::Nielsen => (lambda * (1.0 - (2.0 * gain - 1.0).powi(3)).max(1.0 / 3.0), 2.0),
            Damping::Tenfold => ((lambda / 10.0).max(Self::TENFOLD_LEAST), 2.0),
        }
    }

    /// Lambda and Nielsen's growth factor after a rejected step.
    fn after_rejected(self, lambda: f64, nu: f64) -> (f64, f64) {
        match self {
            Damping::Nielsen => (lambda * nu, nu * 2.0),
            Damping::Tenfold => (lambda * 10.0, nu),
        }
    }
}

/// Nonlinear block Gauss-Seidel relaxation: each sweep visits the vertices in
/// id order and moves each to the minimum of its own edges' linearised chi2,
/// its neighbours held where they are (the paper's simple reference algorithm).
fn gauss_seidel<S: Linearize<P, L>, const P: usize, const L: usize>(
    g: &Graph<S>,
    start: Vec<Value<S>>,
    fixed: &[bool],
    weights: &Weights<P, L>,
    mut run: Run<'_, S>,
) -> (Vec<Value<S>>, Report) {
    let incidence = g.incidence();
    let mut values = start;
    // Each pose-pose edge's residual at the last objective's values: at its
    // lower end's relaxation in the next sweep neither end has moved yet, so
    // that relaxation takes it from here (a third of a sweep's residuals).
    let mut kept = Vec::with_capacity(g.pose_edges.len());
    let mut current = weights.objective_keeping(g, &values, &mut kept);
    let (mut best, mut best_objective) = (values.clone(), current);
    let mut iterations = 0;
    let stop = loop {
        if iterations >= run.options.max_iterations {
            break Stop::MaxIterations;
        }
        if run.out_of_time() {
            break Stop::TimeLimit;
        }
        for v in 0..values.len() {
            if !fixed[v] {
                values[v] = relax_vertex(g, weights, &values, &kept, v, incidence.at(v));
            }
        }
        iterations += 1;
        let previous = current;
        current = weights.objective_keeping(g, &values, &mut kept);
        run.record(iterations, &values, current);
        if !current.is_finite() {
            break Stop::Diverged;
        }
        if current < best_objective {
            best_objective = current;
            best.clone_from(&values);
        }
        if run.small_decrease(previous, current) {
            break Stop::Converged;
        }
    };
    let report = run.report(&best, iterations, stop);
    (best, report)
}

/// h += J^T W J and b += J^T W r for one edge's term at one vertex. Inlined,
/// so that J reaches it in registers: through memory, its loads waited on the
/// Jacobian's stores just made (a sixth of a sweep's time in the plane).
#[inline(always)]
fn add_term<const N: usize, const E: usize>(
    h: &mut SMatrix<f64, N, N>,
    b: &mut SVector<f64, N>,
    j: &SMatrix<f64, E, N>,
    w: &SMatrix<f64, E, E>,
    r: &SVector<f64, E>,
) {
    *h += mul(&tr_mul(j, w), j);
    *b += tr_mul(j, &mul(w, r));
}

/// The step -h^-1 b, or none when h is not positive definite (the vertex is not determined by its edges).
fn newton_step<const N: usize>(h: SMatrix<f64, N, N>, b: &SVector<f64, N>) -> Option<SVector<f64, N>> {
    h.cholesky().map(|c| -c.solve(b))
}

/// Vertex `v` moved to the minimum of its edges' linearised chi2. `kept`:
/// each pose-pose edge's residual (in edge order; empty or short: each
/// computed here), taken at an edge's lower end only. The caller's duty:
/// those residuals are `values`' wherever both ends of an edge are at or
/// after `v`, as they are when the last objective kept them and the sweep
/// since has moved the vertices before `v` only (in index order, as
/// [`gauss_seidel`]'s).
fn relax_vertex<S: Linearize<P, L>, const P: usize, const L: usize>(
    g: &Graph<S>,
    weights: &Weights<P, L>,
    values: &[Value<S>],
    kept: &[S::PoseResidual],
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
                        let at_from = e.from as usize == v;
                        let lower = e.from.min(e.to) as usize == v;
                        let (r, j) = if e.from == e.to {
                            let (r, ji, jj) = S::pose_edge(xi, xj, &e.measurement);
                            (r, ji + jj)
                        } else if let Some(residual) = kept.get(k as usize).filter(|_| lower) {
                            let j = S::pose_jacobian_at(residual, xi, xj, &e.measurement, at_from);
                            (S::pose_error(residual), j)
                        } else {
                            // Only this end's Jacobian: the other end is held.
                            S::pose_edge_at(xi, xj, &e.measurement, at_from)
                        };
                        add_term(&mut h, &mut b, &j, weights.pose(e), &r);
                    }
                    IncidentEdge::Landmark(k) => {
                        let e = &g.landmark_edges[k as usize];
                        let Value::Landmark(l) = &values[e.landmark as usize] else { continue };
                        let (r, ji, _) = S::landmark_edge(&x, &e.offset, l, &e.measurement);
                        let w = weights.landmark[k as usize];
                        add_term(&mut h, &mut b, &ji, &w, &r);
                    }
                }
            }
            match newton_step(h, &b) {
                Some(d) => Value::Pose(S::retract_pose(&x, d.as_slice())),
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
                    let w = weights.landmark[k as usize];
                    add_term(&mut h, &mut b, &jl, &w, &r);
                }
            }
            match newton_step(h, &b) {
                Some(d) => Value::Landmark(S::retract_point(&l, d.as_slice())),
                None => values[v],
            }
        }
    }
}

#[cfg(test)]
mod tests;
