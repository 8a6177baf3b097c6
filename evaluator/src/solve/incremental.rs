//! Incremental smoothing (the iSAM idea, Kaess et al. 2008, with iSAM2's
//! fluid relinearisation): a pose graph that grows a vertex at a time, its
//! Gauss-Newton system kept factorised, each step updating only the part of
//! the factor that the step's new edges reach.
//!
//! The normal equations H dx = -g are linearised at a point theta per vertex
//! and factorised H = L L^T by blocks, column by column (left-looking), in an
//! elimination order: a fill-reducing one (AMD) of the whole graph, computed
//! again every [`REORDER_EVERY`] steps, each newer vertex appended last. A
//! column of L depends only on its own column of H and on the columns below
//! it in the elimination tree, so when a step changes H at some columns (the
//! new vertex, the old ends of its edges, the vertices relinearised), the
//! columns that change are those and their ancestors in the tree: a path to
//! the root each, found as the columns are refactored (a changed column
//! passes the change to every column its entries sit in). The forward
//! substitution is redone on those columns only; the back substitution on
//! all. After each solve every vertex whose update passes [`RELINEARISE`]
//! moves its linearisation point there and its edges are linearised again
//! (at most once per step), which changes their columns for the next solve.
//!
//! Pose edges only (a landmark edge is refused): the residuals and Jacobians
//! are the solvers' ([`Linearize`]), so it minimises the same chi2.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};

use nalgebra::{SMatrix, SVector};

use super::Linearize;
use super::products::{mul, tr_mul};

/// Steps between two fill-reducing reorderings (each a refactorisation of the whole).
pub const REORDER_EVERY: usize = 100;
/// A vertex is relinearised when an entry of its update exceeds this, looked
/// at every [`RELINEARISE_EVERY`] steps (iSAM2's defaults: 0.1 and 10).
pub const RELINEARISE: f64 = 0.1;
pub const RELINEARISE_EVERY: usize = 10;
/// The back substitution stops below a vertex whose update changed by less than this.
pub const WILDFIRE: f64 = 1e-4;

const NONE: usize = usize::MAX;

/// The work one update did: how many of the factor's columns it refactored
/// (of how many), and how many vertices it relinearised.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Work {
    pub refactored: usize,
    pub columns: usize,
    pub relinearised: usize,
}

/// An edge, its ends (vertex indices) and its linearisation at their points.
struct Edge<S: Linearize<P, L>, const P: usize, const L: usize> {
    a: usize,
    b: usize,
    z: S::Pose,
    omega: SMatrix<f64, P, P>,
    /// Ja^T W Ja, Jb^T W Jb, Ja^T W Jb, Ja^T W r, Jb^T W r.
    haa: SMatrix<f64, P, P>,
    hbb: SMatrix<f64, P, P>,
    hab: SMatrix<f64, P, P>,
    ga: SVector<f64, P>,
    gb: SVector<f64, P>,
}

/// One column of the factor: its diagonal block and its blocks below, by row position.
#[derive(Clone)]
struct Column<const P: usize> {
    diagonal: SMatrix<f64, P, P>,
    below: Vec<(usize, SMatrix<f64, P, P>)>,
}

/// A growing pose graph, kept solved.
pub struct Smoother<S: Linearize<P, L>, const P: usize, const L: usize> {
    ids: Vec<u64>,
    index: HashMap<u64, usize>,
    /// Each vertex's linearisation point, and whether it is held fixed.
    theta: Vec<S::Pose>,
    fixed: Vec<bool>,
    /// Whether vertex 0 is fixed only because nothing else was (the solvers' gauge).
    gauge_by_first: bool,
    edges: Vec<Edge<S, P, L>>,
    incident: Vec<Vec<usize>>,
    /// Per vertex its position in the elimination order (NONE: fixed); per position its vertex.
    position: Vec<usize>,
    order: Vec<usize>,
    columns: Vec<Column<P>>,
    /// Per position: the positions left of it whose columns have a block in its row.
    rows: Vec<Vec<usize>>,
    /// The forward substitution's result, and the update, per position.
    y: Vec<SVector<f64, P>>,
    delta: Vec<SVector<f64, P>>,
    /// Vertices whose columns of H changed since the last update.
    touched: Vec<usize>,
    steps: usize,
    reorder: bool,
    /// A column's blocks below as they are summed, by row position, and which rows have one.
    scratch: Vec<SMatrix<f64, P, P>>,
    has: Vec<bool>,
    /// The back substitution's threshold ([`WILDFIRE`]; 0 while converging).
    wildfire: f64,
}

impl<S: Linearize<P, L>, const P: usize, const L: usize> std::fmt::Debug for Smoother<S, P, L> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Smoother")
            .field("vertices", &self.ids.len())
            .field("edges", &self.edges.len())
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

impl<S: Linearize<P, L>, const P: usize, const L: usize> Default for Smoother<S, P, L> {
    fn default() -> Self {
        Self::new()
    }
}

impl<S: Linearize<P, L>, const P: usize, const L: usize> Smoother<S, P, L> {
    pub fn new() -> Self {
        Smoother {
            ids: Vec::new(),
            index: HashMap::new(),
            theta: Vec::new(),
            fixed: Vec::new(),
            gauge_by_first: false,
            edges: Vec::new(),
            incident: Vec::new(),
            position: Vec::new(),
            order: Vec::new(),
            columns: Vec::new(),
            rows: Vec::new(),
            y: Vec::new(),
            delta: Vec::new(),
            touched: Vec::new(),
            steps: 0,
            reorder: false,
            scratch: Vec::new(),
            has: Vec::new(),
            wildfire: WILDFIRE,
        }
    }

    /// A new vertex at `guess`; `fixed`: the problem fixes it (a FIX line).
    /// The gauge is the solvers': the problem's fixed vertices, else its first.
    pub fn add_vertex(&mut self, id: u64, guess: S::Pose, fixed: bool) -> Result<(), String> {
        if self.index.contains_key(&id) {
            return Err(format!("vertex {id} came twice"));
        }
        let v = self.ids.len();
        self.ids.push(id);
        self.index.insert(id, v);
        self.theta.push(guess);
        self.incident.push(Vec::new());
        let first = v == 0;
        self.fixed.push(fixed || first);
        if first {
            self.gauge_by_first = !fixed;
        } else if fixed && self.gauge_by_first {
            // The problem fixes a vertex after all: the first is a variable again (rebuilt at the update).
            self.fixed[0] = false;
            self.gauge_by_first = false;
            self.reorder = true;
        }
        if self.fixed[v] {
            self.position.push(NONE);
        } else {
            self.position.push(self.order.len());
            self.order.push(v);
            self.columns.push(Column { diagonal: SMatrix::zeros(), below: Vec::new() });
            self.rows.push(Vec::new());
            self.y.push(SVector::zeros());
            self.delta.push(SVector::zeros());
            self.touched.push(v);
        }
        Ok(())
    }

    /// A new pose-pose edge between two vertices already added.
    pub fn add_edge(&mut self, from: u64, to: u64, z: S::Pose, information: &S::PoseInfo) -> Result<(), String> {
        let end = |id: u64| self.index.get(&id).copied().ok_or_else(|| format!("an edge to vertex {id}, not yet sent"));
        let (a, b) = (end(from)?, end(to)?);
        let (omega, _) = super::nearest_psd(S::pose_information(information));
        let z0 = SMatrix::zeros();
        let mut e = Edge { a, b, z, omega, haa: z0, hbb: z0, hab: z0, ga: SVector::zeros(), gb: SVector::zeros() };
        linearise(&mut e, &self.theta);
        let k = self.edges.len();
        self.edges.push(e);
        self.incident[a].push(k);
        if b != a {
            self.incident[b].push(k);
        }
        self.touched.extend([a, b]);
        Ok(())
    }

    /// Ends a step: refactors where it changed the system, solves, and
    /// relinearises the vertices that moved past [`RELINEARISE`] (solving again).
    pub fn update(&mut self) -> Result<Work, String> {
        self.steps += 1;
        if self.reorder || self.steps.is_multiple_of(REORDER_EVERY) {
            self.reorder_all();
        }
        let mut work = self.refactor_touched()?;
        if !self.steps.is_multiple_of(RELINEARISE_EVERY) {
            return Ok(work);
        }
        let moved: Vec<usize> = (0..self.order.len())
            .filter(|&p| self.delta[p].iter().any(|d| d.abs() > RELINEARISE))
            .map(|p| self.order[p])
            .collect();
        if !moved.is_empty() {
            work.relinearised = self.relinearise(&moved);
            let again = self.refactor_touched()?;
            work.refactored += again.refactored;
        }
        Ok(work)
    }

    /// Gauss-Newton to convergence from where it is: every vertex
    /// relinearised at each iteration, until no update entry exceeds `tolerance`.
    pub fn converge(&mut self, tolerance: f64, max_iterations: usize) -> Result<(), String> {
        // The whole back substitution: the updates exact, not within the wildfire's threshold.
        self.wildfire = 0.0;
        let all = vec![true; self.order.len()];
        self.back_substitute(&all, 0.0);
        let result = self.iterate(tolerance, max_iterations);
        self.wildfire = WILDFIRE;
        result
    }

    fn iterate(&mut self, tolerance: f64, max_iterations: usize) -> Result<(), String> {
        for _ in 0..max_iterations {
            let moved: Vec<usize> = (0..self.order.len())
                .filter(|&p| self.delta[p].iter().any(|d| d.abs() > tolerance))
                .map(|p| self.order[p])
                .collect();
            if moved.is_empty() {
                break;
            }
            self.relinearise(&moved);
            self.refactor_touched()?;
        }
        Ok(())
    }

    /// Every vertex so far, by id in the order they came: its linearisation point moved by its update.
    pub fn estimate(&self) -> Vec<(u64, S::Pose)> {
        (0..self.ids.len()).map(|v| (self.ids[v], self.value(v))).collect()
    }

    /// One vertex's estimate, by id.
    pub fn pose(&self, id: u64) -> Option<S::Pose> {
        self.index.get(&id).map(|&v| self.value(v))
    }

    fn value(&self, v: usize) -> S::Pose {
        match self.position[v] {
            NONE => self.theta[v],
            p => S::retract_pose(&self.theta[v], self.delta[p].as_slice()),
        }
    }

    /// Moves the points of `vertices` by their updates and linearises their edges there.
    fn relinearise(&mut self, vertices: &[usize]) -> usize {
        for &v in vertices {
            self.theta[v] = self.value(v);
            self.delta[self.position[v]] = SVector::zeros();
        }
        let mut edges: Vec<usize> = vertices.iter().flat_map(|&v| self.incident[v].iter().copied()).collect();
        edges.sort_unstable();
        edges.dedup();
        for k in edges {
            linearise(&mut self.edges[k], &self.theta);
            self.touched.extend([self.edges[k].a, self.edges[k].b]);
        }
        vertices.len()
    }

    /// A new fill-reducing order of every variable; the whole factor is then refactored.
    fn reorder_all(&mut self) {
        self.reorder = false;
        let variables: Vec<usize> = (0..self.ids.len()).filter(|&v| !self.fixed[v]).collect();
        let mut block = vec![NONE; self.ids.len()];
        for (i, &v) in variables.iter().enumerate() {
            block[v] = i;
        }
        let pairs: Vec<(usize, usize)> = self
            .edges
            .iter()
            .filter(|e| block[e.a] != NONE && block[e.b] != NONE && e.a != e.b)
            .map(|e| (block[e.a], block[e.b]))
            .collect();
        let order =
            super::fill_reducing_order(variables.len(), &pairs).unwrap_or_else(|_| (0..variables.len()).collect());
        // Each update keeps its vertex: it moves with it to the new position.
        let old: Vec<SVector<f64, P>> = variables
            .iter()
            .map(|&v| match self.position[v] {
                NONE => SVector::zeros(),
                p => self.delta[p],
            })
            .collect();
        self.position.fill(NONE);
        self.order = order.iter().map(|&i| variables[i]).collect();
        for (p, &v) in self.order.iter().enumerate() {
            self.position[v] = p;
        }
        let n = self.order.len();
        self.columns = vec![Column { diagonal: SMatrix::zeros(), below: Vec::new() }; n];
        self.rows = vec![Vec::new(); n];
        self.y = vec![SVector::zeros(); n];
        self.delta = order.iter().map(|&i| old[i]).collect();
        self.touched.extend(self.order.iter().copied());
    }

    /// Refactors the touched columns and their ancestors, redoes their
    /// forward substitution, and the whole back substitution.
    fn refactor_touched(&mut self) -> Result<Work, String> {
        let mut queued = vec![false; self.order.len()];
        let mut heap = BinaryHeap::new();
        for v in std::mem::take(&mut self.touched) {
            let p = self.position[v];
            if p != NONE && !queued[p] {
                queued[p] = true;
                heap.push(Reverse(p));
            }
        }
        let mut refactored = 0;
        while let Some(Reverse(p)) = heap.pop() {
            let before: Vec<usize> = self.columns[p].below.iter().map(|(q, _)| *q).collect();
            self.factor_column(p)?;
            refactored += 1;
            // Every column that holds a block of this one (before or now) depends on it.
            let after = self.columns[p].below.iter().map(|(q, _)| *q);
            for q in before.into_iter().chain(after) {
                if !queued[q] {
                    queued[q] = true;
                    heap.push(Reverse(q));
                }
            }
        }
        self.back_substitute(&queued, self.wildfire);
        Ok(Work { refactored, columns: self.order.len(), relinearised: 0 })
    }

    /// Column p of L and its forward substitution, from column p of H and the columns left of it.
    fn factor_column(&mut self, p: usize) -> Result<(), String> {
        let v = self.order[p];
        let mut diagonal = SMatrix::<f64, P, P>::zeros();
        let mut rhs = SVector::<f64, P>::zeros();
        let n = self.order.len();
        if self.scratch.len() < n {
            self.scratch.resize(n, SMatrix::zeros());
            self.has.resize(n, false);
        }
        let mut hit: Vec<usize> = Vec::new();
        let (scratch, has) = (&mut self.scratch, &mut self.has);
        let mut add = |q: usize, m: SMatrix<f64, P, P>| {
            if !has[q] {
                has[q] = true;
                scratch[q] = SMatrix::zeros();
                hit.push(q);
            }
            scratch[q] += m;
        };
        for &k in &self.incident[v] {
            let e = &self.edges[k];
            let (other, h_other_v) = if e.a == v {
                diagonal += e.haa;
                rhs -= e.ga;
                if e.b == v {
                    diagonal += e.hbb + e.hab + e.hab.transpose();
                    rhs -= e.gb;
                    continue;
                }
                (e.b, e.hab.transpose())
            } else {
                diagonal += e.hbb;
                rhs -= e.gb;
                (e.a, e.hab)
            };
            let q = self.position[other];
            if q != NONE && q > p {
                add(q, h_other_v);
            }
        }
        // Minus the columns d < p with a block in row p: L[., d] L[p, d]^T.
        let mut y = rhs;
        for &d in &self.rows[p] {
            let col = &self.columns[d];
            let Some(l_pd) = block_at(&col.below, p) else { continue };
            diagonal -= l_pd * l_pd.transpose();
            y -= l_pd * self.y[d];
            let start = col.below.partition_point(|(q, _)| *q <= p);
            let l_dp = -l_pd.transpose();
            for (q, l_qd) in &col.below[start..] {
                add(*q, l_qd * l_dp);
            }
        }
        let chol = diagonal
            .cholesky()
            .or_else(|| (diagonal + SMatrix::identity() * 1e-9 * diagonal.trace().abs().max(1e-9)).cholesky())
            .ok_or_else(|| format!("the system is not positive definite at vertex {}", self.ids[v]))?;
        let l = chol.l();
        let l_inv_t = l.try_inverse().ok_or("a singular diagonal block")?.transpose();
        hit.sort_unstable();
        let blocks: Vec<(usize, SMatrix<f64, P, P>)> = hit
            .into_iter()
            .map(|q| {
                self.has[q] = false;
                (q, self.scratch[q] * l_inv_t)
            })
            .collect();
        // The row patterns follow the column's new pattern.
        for (q, _) in &self.columns[p].below {
            let row = &mut self.rows[*q];
            if let Some(i) = row.iter().position(|&d| d == p) {
                row.swap_remove(i);
            }
        }
        for (q, _) in &blocks {
            self.rows[*q].push(p);
        }
        self.y[p] = l_inv_t.transpose() * y;
        self.columns[p] = Column { diagonal: l, below: blocks };
        Ok(())
    }

    /// delta = L^-T y, from the last position to the first, where it can
    /// change: at the refactored columns (`refactored`), and below a column
    /// whose update changed by more than `threshold` (iSAM2's wildfire; 0:
    /// wherever anything changed).
    fn back_substitute(&mut self, refactored: &[bool], threshold: f64) {
        let mut changed = vec![false; self.order.len()];
        for p in (0..self.order.len()).rev() {
            let col = &self.columns[p];
            if !refactored[p] && !col.below.iter().any(|(q, _)| changed[*q]) {
                continue;
            }
            let mut x = self.y[p];
            for (q, l_qp) in &col.below {
                x -= l_qp.transpose() * self.delta[*q];
            }
            let l_t = col.diagonal.transpose();
            let next = l_t.solve_upper_triangular(&x).unwrap_or(x);
            changed[p] = (next - self.delta[p]).amax() > threshold;
            self.delta[p] = next;
        }
    }
}

/// The block of row `q` in a column's blocks below.
fn block_at<const P: usize>(below: &[(usize, SMatrix<f64, P, P>)], q: usize) -> Option<SMatrix<f64, P, P>> {
    below.binary_search_by_key(&q, |(r, _)| *r).ok().map(|i| below[i].1)
}

/// Linearises an edge at the points `theta`.
fn linearise<S: Linearize<P, L>, const P: usize, const L: usize>(e: &mut Edge<S, P, L>, theta: &[S::Pose]) {
    let (r, ja, jb) = S::pose_edge(&theta[e.a], &theta[e.b], &e.z);
    let (wa, wb) = (tr_mul(&ja, &e.omega), tr_mul(&jb, &e.omega));
    e.haa = mul(&wa, &ja);
    e.hbb = mul(&wb, &jb);
    e.hab = mul(&wa, &jb);
    e.ga = mul(&wa, &r);
    e.gb = mul(&wb, &r);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{ManhattanConfig, manhattan};
    use crate::graph::{Estimate, Planar, PoseGraph};
    use crate::solve::{reference_options, solve};

    /// Feeds a problem to a smoother vertex by vertex (the online protocol's steps).
    fn feed(problem: &PoseGraph) -> (Smoother<Planar, 3, 2>, Vec<Work>) {
        let PoseGraph::Planar(g) = problem else { panic!("2D") };
        let mut s = Smoother::<Planar, 3, 2>::new();
        let mut completes: Vec<Vec<usize>> = vec![Vec::new(); g.vertices.len()];
        for (k, e) in g.pose_edges.iter().enumerate() {
            completes[e.from.max(e.to) as usize].push(k);
        }
        let mut work = Vec::new();
        for (v, edges) in completes.iter().enumerate() {
            let crate::graph::Value::Pose(x) = g.vertices.values[v] else { panic!("poses only") };
            s.add_vertex(g.vertices.ids[v], x, g.fixed.contains(&(v as u32))).unwrap();
            for &k in edges {
                let e = &g.pose_edges[k];
                let id = |i: u32| g.vertices.ids[i as usize];
                s.add_edge(id(e.from), id(e.to), e.measurement, g.information(e)).unwrap();
            }
            work.push(s.update().unwrap());
        }
        (s, work)
    }

    fn chi2_of(problem: &PoseGraph, s: &Smoother<Planar, 3, 2>) -> f64 {
        let PoseGraph::Planar(g) = problem else { panic!("2D") };
        let mut vertices = g.vertices.clone();
        for (v, (_, x)) in s.estimate().into_iter().enumerate() {
            vertices.values[v] = crate::graph::Value::Pose(x);
        }
        crate::chi2::chi2(g, &vertices.values).total
    }

    #[test]
    fn it_ends_at_the_batch_optimum_and_refactors_a_small_part_of_the_factor_per_step() {
        let problem = manhattan(&ManhattanConfig::sized(600, 21)).unwrap().problem;
        let batch = solve(&problem, &reference_options());
        let Estimate::Planar(_) = &batch.estimate else { panic!("2D") };
        let (mut s, work) = feed(&problem);
        s.converge(1e-10, 20).unwrap();
        let (ours, optimum) = (chi2_of(&problem, &s), batch.report.chi2);
        assert!((ours - optimum).abs() <= 1e-6 * optimum, "smoothing {ours} against batch {optimum}");
        // Between reorderings a step refactors a path of the elimination tree, not the factor.
        let plain: Vec<&Work> =
            work.iter().enumerate().filter(|(k, _)| (k + 1) % REORDER_EVERY != 0).map(|(_, w)| w).collect();
        let share: f64 =
            plain.iter().map(|w| w.refactored as f64 / w.columns.max(1) as f64).sum::<f64>() / plain.len() as f64;
        assert!(share < 0.25, "a step refactored {:.0}% of the columns on average", share * 100.0);
        assert!(work.iter().any(|w| w.relinearised > 0), "loop closures move vertices past the threshold");
    }

    #[test]
    fn its_estimate_at_each_step_is_near_the_optimum_of_the_steps_so_far() {
        let problem = manhattan(&ManhattanConfig::sized(250, 5)).unwrap().problem;
        let PoseGraph::Planar(g) = &problem else { panic!("2D") };
        let (s, _) = feed(&problem);
        // After the last step (no final convergence): one Gauss-Newton step per step, relinearised.
        let batch = solve(&problem, &reference_options()).report.chi2;
        let ours = chi2_of(&problem, &s);
        assert!(ours <= 1.01 * batch, "{ours} against the optimum's {batch} ({} poses)", g.vertices.len());
    }

    #[test]
    fn an_edge_to_a_vertex_not_yet_sent_is_refused() {
        let mut s = Smoother::<Planar, 3, 2>::new();
        s.add_vertex(0, crate::geometry::pose2(0.0, 0.0, 0.0), false).unwrap();
        let info = nalgebra::Matrix3::identity();
        let e = s.add_edge(0, 7, crate::geometry::pose2(1.0, 0.0, 0.0), &info).unwrap_err();
        assert_eq!(e, "an edge to vertex 7, not yet sent");
        assert_eq!(s.add_vertex(0, crate::geometry::pose2(0.0, 0.0, 0.0), false).unwrap_err(), "vertex 0 came twice");
    }
}
