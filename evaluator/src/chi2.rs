//! chi2 = sum_i e_i^T Omega_i e_i over a problem's edges (the paper's eq. 2),
//! with g2o's residuals, split by the kind of edge.

use serde::Serialize;

use crate::graph::{Graph, Space, Value};

/// chi2 in total and by kind of edge.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Chi2 {
    pub total: f64,
    /// Pose-pose edges between consecutive poses (adjacent in id order).
    pub odometry: f64,
    /// All other pose-pose edges.
    pub loop_closure: f64,
    /// Pose-landmark edges.
    pub landmark: f64,
}

/// How many edges of each kind a problem has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct EdgeCounts {
    pub odometry: usize,
    pub loop_closure: usize,
    pub landmark: usize,
}

/// The rank of each pose among the poses in id order, so that "consecutive"
/// skips landmark ids that share the pose id space. Without landmarks a pose's
/// rank is its index, and no table is built (nor read at random, edge by edge).
struct PoseRanks(Option<Vec<u32>>);

impl PoseRanks {
    fn of<S: Space>(g: &Graph<S>) -> Self {
        if g.vertices.values.iter().all(Value::is_pose) {
            return PoseRanks(None);
        }
        let mut rank = 0u32;
        let ranks = g
            .vertices
            .values
            .iter()
            .map(|v| {
                if v.is_pose() {
                    rank += 1;
                    rank - 1
                } else {
                    u32::MAX
                }
            })
            .collect();
        PoseRanks(Some(ranks))
    }

    /// Whether an edge from `from` to `to` (vertex indices) joins consecutive poses.
    fn is_odometry(&self, from: u32, to: u32) -> bool {
        match &self.0 {
            None => from.abs_diff(to) == 1,
            Some(ranks) => ranks[from as usize].abs_diff(ranks[to as usize]) == 1,
        }
    }
}

/// Whether each pose-pose edge of `g` (in file order) joins consecutive poses:
/// the odometry that the robust solvers trust, by the rule that splits [`Chi2`].
pub(crate) fn odometry_mask<S: Space>(g: &Graph<S>) -> Vec<bool> {
    let ranks = PoseRanks::of(g);
    g.pose_edges.iter().map(|e| ranks.is_odometry(e.from, e.to)).collect()
}

/// Counts the edges of each kind.
pub fn edge_counts<S: Space>(g: &Graph<S>) -> EdgeCounts {
    let ranks = PoseRanks::of(g);
    let odometry = g.pose_edges.iter().filter(|e| ranks.is_odometry(e.from, e.to)).count();
    EdgeCounts { odometry, loop_closure: g.pose_edges.len() - odometry, landmark: g.landmark_edges.len() }
}

/// The loop closures of `g` (its pose-pose edges between poses that are not
/// consecutive in id order), as the (from, to) vertex indices: what a map draws
/// as thin lines, by the same rule that splits [`Chi2`].
pub fn loop_closures<S: Space>(g: &Graph<S>) -> Vec<(u32, u32)> {
    let ranks = PoseRanks::of(g);
    g.pose_edges.iter().filter(|e| !ranks.is_odometry(e.from, e.to)).map(|e| (e.from, e.to)).collect()
}

/// Which kind of edge, for the split of [`Chi2`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum EdgeKind {
    Odometry,
    LoopClosure,
    Landmark,
}

/// Calls `f(kind, a, b, chi2_e)` for every edge of `g` between vertices (by
/// index) `a` and `b`, with its e^T Omega e at `values`: the one place an
/// edge's chi2 is computed.
fn for_each_edge<S: Space>(g: &Graph<S>, values: &[Value<S>], f: impl FnMut(EdgeKind, u32, u32, f64)) {
    for_each_edge_keeping(g, values, |_| {}, f);
}

/// [`for_each_edge`], handing each pose-pose edge's residual to `keep` first.
fn for_each_edge_keeping<S: Space>(
    g: &Graph<S>,
    values: &[Value<S>],
    mut keep: impl FnMut(&S::PoseResidual),
    mut f: impl FnMut(EdgeKind, u32, u32, f64),
) {
    assert_eq!(values.len(), g.vertices.len(), "one value per vertex");
    let ranks = PoseRanks::of(g);
    let pose = |i: u32| match &values[i as usize] {
        Value::Pose(p) => p,
        Value::Landmark(_) => unreachable!("the graph's edges were checked against vertex kinds"),
    };
    for e in &g.pose_edges {
        let r = S::pose_edge_residual(pose(e.from), pose(e.to), &e.measurement);
        keep(&r);
        let c = S::pose_residual_chi2(&r, g.information(e));
        let kind = if ranks.is_odometry(e.from, e.to) { EdgeKind::Odometry } else { EdgeKind::LoopClosure };
        f(kind, e.from, e.to, c);
    }
    for e in &g.landmark_edges {
        let Value::Landmark(l) = &values[e.landmark as usize] else {
            unreachable!("the graph's edges were checked against vertex kinds")
        };
        let c = S::point_edge_chi2(pose(e.pose), &e.offset, l, &e.measurement, &e.information);
        f(EdgeKind::Landmark, e.pose, e.landmark, c);
    }
}

/// chi2 of `values` (one per vertex of `g`, in `g`'s order, kinds matching) on `g`'s edges.
pub fn chi2<S: Space>(g: &Graph<S>, values: &[Value<S>]) -> Chi2 {
    chi2_and_counts(g, values).0
}

/// [`chi2`] and [`edge_counts`] in one pass over the edges (a problem's stats need both).
pub fn chi2_and_counts<S: Space>(g: &Graph<S>, values: &[Value<S>]) -> (Chi2, EdgeCounts) {
    chi2_counts_keeping(g, values, |_| {})
}

/// [`chi2`], handing each pose-pose edge's residual to `keep` in edge order:
/// Gauss-Seidel keeps them, and its next sweep relaxes each edge's lower end
/// where they still hold.
pub(crate) fn chi2_handing_out<S: Space>(
    g: &Graph<S>,
    values: &[Value<S>],
    keep: impl FnMut(&S::PoseResidual),
) -> Chi2 {
    chi2_counts_keeping(g, values, keep).0
}

fn chi2_counts_keeping<S: Space>(
    g: &Graph<S>,
    values: &[Value<S>],
    keep: impl FnMut(&S::PoseResidual),
) -> (Chi2, EdgeCounts) {
    let mut out = Chi2::default();
    let mut counts = EdgeCounts::default();
    for_each_edge_keeping(g, values, keep, |kind, _, _, c| match kind {
        EdgeKind::Odometry => {
            out.odometry += c;
            counts.odometry += 1;
        }
        EdgeKind::LoopClosure => {
            out.loop_closure += c;
            counts.loop_closure += 1;
        }
        EdgeKind::Landmark => {
            out.landmark += c;
            counts.landmark += 1;
        }
    });
    out.total = out.odometry + out.loop_closure + out.landmark;
    (out, counts)
}

/// Each edge's e^T Omega e, in the evaluator's edge order (pose-pose edges,
/// then landmark edges): what an inlier set selects from.
pub fn edge_chi2<S: Space>(g: &Graph<S>, values: &[Value<S>]) -> Vec<f64> {
    let mut out = Vec::with_capacity(g.edge_count());
    for_each_edge(g, values, |_, _, _, c| out.push(c));
    out
}

/// Each vertex's share of chi2: half of every edge's e^T Omega e goes to each
/// of its two vertices, so the shares add up to the total. Where a map's
/// shares are high, its own measurements disagree with it; computing them
/// needs the problem only, never a ground truth.
pub fn vertex_chi2<S: Space>(g: &Graph<S>, values: &[Value<S>]) -> Vec<f64> {
    let mut out = vec![0.0; g.vertices.len()];
    for_each_edge(g, values, |_, a, b, c| {
        out[a as usize] += 0.5 * c;
        out[b as usize] += 0.5 * c;
    });
    out
}
