//! The pose/feature graph: vertices (poses and landmarks) with an estimate,
//! and edges (uncertain relative measurements with information matrices).
//!
//! One generic [`Graph`] serves the plane and space through the [`Space`]
//! trait; [`PoseGraph`] is the enum a caller holds when the dimension is only
//! known after reading a file.

use std::collections::HashMap;
use std::fmt::Debug;

use nalgebra::{Matrix2, Matrix3, Matrix6, Vector2, Vector3, Vector6};

use crate::geometry::{Point2, Point3, Pose2, Pose3, compact_quaternion};

/// The two dimensions a problem can live in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Dim {
    Two,
    Three,
}

impl Dim {
    pub fn as_number(self) -> u8 {
        match self {
            Dim::Two => 2,
            Dim::Three => 3,
        }
    }
}

/// The types and residuals of one dimension (g2o's edge types, DESIGN.md section 3).
pub trait Space: Copy + Debug + Send + Sync + 'static {
    const DIM: Dim;
    /// Degrees of freedom of a pose (3 in the plane, 6 in space).
    const POSE_DOF: usize;
    /// Degrees of freedom of a landmark (2 or 3).
    const POINT_DOF: usize;
    type Pose: Copy + Debug + PartialEq + Send + Sync;
    type Point: Copy + Debug + PartialEq + Send + Sync;
    type PoseInfo: Copy + Debug + PartialEq + Send + Sync;
    type PointInfo: Copy + Debug + PartialEq + Send + Sync;

    fn identity() -> Self::Pose;
    /// Whether an information matrix is positive definite (its Cholesky factor exists).
    fn pose_information_is_positive_definite(info: &Self::PoseInfo) -> bool;
    /// A pose information matrix's entries (column by column).
    fn information_entries(info: &Self::PoseInfo) -> &[f64];
    fn point_information_is_positive_definite(info: &Self::PointInfo) -> bool;
    fn compose(a: &Self::Pose, b: &Self::Pose) -> Self::Pose;
    fn inverse(a: &Self::Pose) -> Self::Pose;
    /// `pose * point`.
    fn transform_point(pose: &Self::Pose, point: &Self::Point) -> Self::Point;
    fn position(pose: &Self::Pose) -> Self::Point;

    /// A pose-pose edge's residual as chi2 takes it, and in space the relative
    /// pose it is taken of, which the Jacobians need too (Gauss-Seidel keeps
    /// one sweep's residuals for the next sweep's relaxations).
    type PoseResidual: Copy + Debug + Send + Sync;
    /// A pose-pose edge's error vector e, what chi2 is of.
    type PoseError: Copy + Debug;

    /// The residual of a pose-pose edge with measurement `z` from `xi` to `xj`.
    fn pose_edge_residual(xi: &Self::Pose, xj: &Self::Pose, z: &Self::Pose) -> Self::PoseResidual;
    /// The error vector e of a residual: the one reading of it that chi2
    /// ([`Space::pose_residual_chi2`]) and the solvers' linearisations share.
    fn pose_error(r: &Self::PoseResidual) -> Self::PoseError;
    /// e^T Omega e of a pose-pose edge's residual.
    fn pose_residual_chi2(r: &Self::PoseResidual, info: &Self::PoseInfo) -> f64;
    /// e^T Omega e of a pose-pose edge with measurement `z` from `xi` to `xj`.
    fn pose_edge_chi2(xi: &Self::Pose, xj: &Self::Pose, z: &Self::Pose, info: &Self::PoseInfo) -> f64 {
        Self::pose_residual_chi2(&Self::pose_edge_residual(xi, xj, z), info)
    }
    /// e^T Omega e of a pose-landmark edge: e = (X_i * offset)^-1 * l - z.
    fn point_edge_chi2(
        xi: &Self::Pose,
        offset: &Self::Pose,
        l: &Self::Point,
        z: &Self::Point,
        info: &Self::PointInfo,
    ) -> f64;
}

/// The plane: SE(2) poses, 2D points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Planar;

/// Space: SE(3) poses, 3D points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Spatial;

impl Space for Planar {
    const DIM: Dim = Dim::Two;
    const POSE_DOF: usize = 3;
    const POINT_DOF: usize = 2;
    type Pose = Pose2;
    type Point = Point2;
    type PoseInfo = Matrix3<f64>;
    type PointInfo = Matrix2<f64>;
    type PoseResidual = Vector3<f64>;
    type PoseError = Vector3<f64>;

    fn identity() -> Pose2 {
        Pose2::identity()
    }
    fn pose_information_is_positive_definite(info: &Matrix3<f64>) -> bool {
        info.cholesky().is_some()
    }
    fn information_entries(info: &Matrix3<f64>) -> &[f64] {
        info.as_slice()
    }
    fn point_information_is_positive_definite(info: &Matrix2<f64>) -> bool {
        info.cholesky().is_some()
    }
    fn compose(a: &Pose2, b: &Pose2) -> Pose2 {
        a * b
    }
    fn inverse(a: &Pose2) -> Pose2 {
        a.inverse()
    }
    fn transform_point(pose: &Pose2, point: &Point2) -> Point2 {
        pose.rotation * point + pose.translation.vector
    }
    fn position(pose: &Pose2) -> Point2 {
        pose.translation.vector
    }

    fn pose_edge_residual(xi: &Pose2, xj: &Pose2, z: &Pose2) -> Vector3<f64> {
        se2_residual(xi, xj, z)
    }
    fn pose_error(e: &Vector3<f64>) -> Vector3<f64> {
        *e
    }
    fn pose_residual_chi2(r: &Vector3<f64>, info: &Matrix3<f64>) -> f64 {
        let e = Self::pose_error(r);
        e.dot(&(info * e))
    }

    fn point_edge_chi2(xi: &Pose2, offset: &Pose2, l: &Point2, z: &Point2, info: &Matrix2<f64>) -> f64 {
        let sensor = xi * offset;
        let e: Vector2<f64> = sensor.inverse_transform_vector(&(l - sensor.translation.vector)) - z;
        e.dot(&(info * e))
    }
}

/// g2o's EDGE_SE2 residual: t2v(Z^-1 (X_i^-1 X_j)), angle wrapped to (-pi, pi].
pub fn se2_residual(xi: &Pose2, xj: &Pose2, z: &Pose2) -> Vector3<f64> {
    let delta = z.inv_mul(&xi.inv_mul(xj));
    Vector3::new(delta.translation.x, delta.translation.y, delta.rotation.angle())
}

impl Space for Spatial {
    const DIM: Dim = Dim::Three;
    const POSE_DOF: usize = 6;
    const POINT_DOF: usize = 3;
    type Pose = Pose3;
    type Point = Point3;
    type PoseInfo = Matrix6<f64>;
    type PointInfo = Matrix3<f64>;
    type PoseResidual = Se3Residual;
    type PoseError = Vector6<f64>;

    fn identity() -> Pose3 {
        Pose3::identity()
    }
    fn pose_information_is_positive_definite(info: &Matrix6<f64>) -> bool {
        info.cholesky().is_some()
    }
    fn information_entries(info: &Matrix6<f64>) -> &[f64] {
        info.as_slice()
    }
    fn point_information_is_positive_definite(info: &Matrix3<f64>) -> bool {
        info.cholesky().is_some()
    }
    fn compose(a: &Pose3, b: &Pose3) -> Pose3 {
        a * b
    }
    fn inverse(a: &Pose3) -> Pose3 {
        a.inverse()
    }
    fn transform_point(pose: &Pose3, point: &Point3) -> Point3 {
        pose.rotation * point + pose.translation.vector
    }
    fn position(pose: &Pose3) -> Point3 {
        pose.translation.vector
    }

    fn pose_edge_residual(xi: &Pose3, xj: &Pose3, z: &Pose3) -> Se3Residual {
        se3_residual(xi, xj, z)
    }
    fn pose_error(r: &Se3Residual) -> Vector6<f64> {
        r.residual
    }
    fn pose_residual_chi2(r: &Se3Residual, info: &Matrix6<f64>) -> f64 {
        let e = Self::pose_error(r);
        e.dot(&(info * e))
    }

    fn point_edge_chi2(xi: &Pose3, offset: &Pose3, l: &Point3, z: &Point3, info: &Matrix3<f64>) -> f64 {
        let sensor = xi * offset;
        let e: Vector3<f64> = sensor.inverse_transform_vector(&(l - sensor.translation.vector)) - z;
        e.dot(&(info * e))
    }
}

/// g2o's EDGE_SE3:QUAT residual and the relative pose it is taken of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Se3Residual {
    /// e, read through [`Space::pose_error`] only.
    residual: Vector6<f64>,
    /// D = Z^-1 (X_i^-1 X_j).
    pub delta: Pose3,
}

/// g2o's EDGE_SE3:QUAT residual: D = Z^-1 (X_i^-1 X_j); e = [t(D); q(D).xyz] with w >= 0.
pub fn se3_residual(xi: &Pose3, xj: &Pose3, z: &Pose3) -> Se3Residual {
    let delta = z.inv_mul(&xi.inv_mul(xj));
    let q = compact_quaternion(&delta.rotation);
    let t = delta.translation.vector;
    Se3Residual { residual: Vector6::new(t[0], t[1], t[2], q[0], q[1], q[2]), delta }
}

/// What a vertex is, and its value in an estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value<S: Space> {
    Pose(S::Pose),
    Landmark(S::Point),
}

impl<S: Space> Value<S> {
    pub fn is_pose(&self) -> bool {
        matches!(self, Value::Pose(_))
    }
    pub fn kind(&self) -> VertexKind {
        match self {
            Value::Pose(_) => VertexKind::Pose,
            Value::Landmark(_) => VertexKind::Landmark,
        }
    }
    pub fn position(&self) -> S::Point {
        match self {
            Value::Pose(p) => S::position(p),
            Value::Landmark(l) => *l,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum VertexKind {
    Pose,
    Landmark,
}

impl VertexKind {
    pub fn name(self) -> &'static str {
        match self {
            VertexKind::Pose => "pose",
            VertexKind::Landmark => "landmark",
        }
    }
}

/// Maps file ids to dense vertex indices: a table when ids are dense (the
/// common case: 0..n), a hash map otherwise.
#[derive(Debug, Clone, Default)]
pub struct IdIndex {
    table: Vec<u32>,
    map: HashMap<u64, u32>,
}

impl IdIndex {
    const NONE: u32 = u32::MAX;

    pub fn build(ids: &[u64]) -> Self {
        let max = ids.iter().copied().max().unwrap_or(0);
        let dense_limit = (ids.len() as u64).saturating_mul(4).saturating_add(1024);
        if max < dense_limit {
            let mut table = vec![Self::NONE; max as usize + 1];
            for (i, &id) in ids.iter().enumerate() {
                table[id as usize] = i as u32;
            }
            IdIndex { table, map: HashMap::new() }
        } else {
            let map = ids.iter().enumerate().map(|(i, &id)| (id, i as u32)).collect();
            IdIndex { table: Vec::new(), map }
        }
    }

    pub fn get(&self, id: u64) -> Option<u32> {
        if self.table.is_empty() {
            self.map.get(&id).copied()
        } else {
            match self.table.get(usize::try_from(id).ok()?) {
                Some(&i) if i != Self::NONE => Some(i),
                _ => None,
            }
        }
    }
}

/// Vertices with their file ids, values and the line each came from.
///
/// This is both the vertex set of a problem (with its initial estimate) and a
/// whole posterior (an estimate file is vertices only).
#[derive(Debug, Clone)]
pub struct Vertices<S: Space> {
    pub ids: Vec<u64>,
    pub values: Vec<Value<S>>,
    /// 1-based line of each vertex in its file; 0 when it was not read from a line
    /// (built from the edges of a problem without vertex lines).
    pub lines: Vec<u32>,
    index: IdIndex,
}

impl<S: Space> Vertices<S> {
    /// Vertices from parallel columns, put in id order (a file in id order,
    /// the common case, is taken as it is, without a copy).
    /// Ids must be unique; the parsers check that on the result.
    pub fn from_columns(ids: Vec<u64>, values: Vec<Value<S>>, lines: Vec<u32>) -> Self {
        assert!(ids.len() == values.len() && ids.len() == lines.len(), "columns of one length");
        let (ids, values, lines) = if ids.is_sorted() {
            (ids, values, lines)
        } else {
            let mut order: Vec<u32> = (0..ids.len() as u32).collect();
            order.sort_by_key(|&k| ids[k as usize]);
            (
                order.iter().map(|&k| ids[k as usize]).collect(),
                order.iter().map(|&k| values[k as usize]).collect(),
                order.iter().map(|&k| lines[k as usize]).collect(),
            )
        };
        let index = IdIndex::build(&ids);
        Vertices { ids, values, lines, index }
    }

    pub fn len(&self) -> usize {
        self.ids.len()
    }
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }
    pub fn index_of(&self, id: u64) -> Option<u32> {
        self.index.get(id)
    }
    pub fn poses(&self) -> usize {
        self.values.iter().filter(|v| v.is_pose()).count()
    }
    pub fn landmarks(&self) -> usize {
        self.len() - self.poses()
    }
}

/// A relative pose measurement from vertex `from` to vertex `to` (dense indices).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseEdge<S: Space> {
    pub from: u32,
    pub to: u32,
    pub measurement: S::Pose,
    /// Its information matrix: an index into the graph's `pose_informations`
    /// ([`Graph::information`]).
    pub info: u32,
}

/// How many of the last distinct matrices a new one is compared with: each
/// comparison costs a file with a matrix per edge (16 made `info` on
/// sphere2500 count 10 % more instructions, where 4 leave it as it was).
const RECENT: usize = 4;

/// A graph's table of pose-edge information matrices, built as the edges
/// are read: many files give their edges a handful of matrices (city10000
/// and torus3d one, M3500 six, the generated suites one), and a 6x6 matrix
/// takes 288 bytes, an edge without it 72. A matrix equal bit for bit to one
/// of the last `RECENT` (four) distinct ones gets that one's index, else a new
/// entry: a freshly read table has at most one entry per edge, and a matrix
/// that comes back after more others is stored again (M3500's six take 21
/// entries for its 5,453 edges). Files with a matrix per edge (sphere2500,
/// parking_garage) keep one per edge, as before.
#[derive(Debug, Clone)]
pub struct PoseInformations<S: Space> {
    table: Vec<S::PoseInfo>,
    /// Indices of the last distinct matrices, the latest first.
    recent: [u32; RECENT],
    recent_len: usize,
}

impl<S: Space> Default for PoseInformations<S> {
    fn default() -> Self {
        PoseInformations { table: Vec::new(), recent: [0; RECENT], recent_len: 0 }
    }
}

impl<S: Space> PoseInformations<S> {
    /// The index of `information`: a recent one's if it has the same bits, else a new one.
    pub fn index(&mut self, information: S::PoseInfo) -> u32 {
        for k in 0..self.recent_len {
            let at = self.recent[k];
            if same_bits(S::information_entries(&self.table[at as usize]), S::information_entries(&information)) {
                self.recent.copy_within(0..k, 1);
                self.recent[0] = at;
                return at;
            }
        }
        let at = self.table.len() as u32;
        self.table.push(information);
        let kept = self.recent.len();
        self.recent.copy_within(0..kept - 1, 1);
        self.recent[0] = at;
        self.recent_len = (self.recent_len + 1).min(kept);
        at
    }

    /// The table, index by index.
    pub fn into_table(self) -> Vec<S::PoseInfo> {
        self.table
    }
}

fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// A landmark position measured in the frame of pose `pose` (times `offset`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkEdge<S: Space> {
    pub pose: u32,
    pub landmark: u32,
    pub measurement: S::Point,
    pub information: S::PointInfo,
    /// The sensor offset of g2o's PARAMS_SE3OFFSET (identity unless given).
    pub offset: S::Pose,
}

/// One problem: vertices with the initial estimate, and the edges.
#[derive(Debug, Clone)]
pub struct Graph<S: Space> {
    pub vertices: Vertices<S>,
    pub pose_edges: Vec<PoseEdge<S>>,
    /// The pose edges' information matrices, into which their `info` points
    /// (after `outliers::clean` some entries may serve no edge).
    pub pose_informations: Vec<S::PoseInfo>,
    pub landmark_edges: Vec<LandmarkEdge<S>>,
    /// Vertices held fixed (g2o FIX lines), dense indices.
    pub fixed: Vec<u32>,
    /// TORO EQUIV pairs: the two vertices are the same place. They carry no
    /// information matrix and so take no part in chi2.
    pub equivalences: Vec<(u32, u32)>,
    /// Whether the initial estimate was composed from the edges (no vertex lines).
    pub estimate_from_edges: bool,
}

impl<S: Space> Graph<S> {
    /// A pose edge's information matrix.
    pub fn information(&self, e: &PoseEdge<S>) -> &S::PoseInfo {
        &self.pose_informations[e.info as usize]
    }

    /// How many pose edges have a table entry for which `per_entry` is true
    /// (one flag per entry of `pose_informations`): what is checked once per
    /// matrix is still counted per edge.
    pub fn pose_edges_flagged(&self, per_entry: &[bool]) -> usize {
        self.pose_edges.iter().filter(|e| per_entry[e.info as usize]).count()
    }

    pub fn edge_count(&self) -> usize {
        self.pose_edges.len() + self.landmark_edges.len()
    }

    /// The edges at each vertex, in edge order.
    pub fn incidence(&self) -> Incidence {
        let n = self.vertices.len();
        let mut start = vec![0usize; n + 1];
        for e in &self.pose_edges {
            start[e.from as usize + 1] += 1;
            start[e.to as usize + 1] += 1;
        }
        for e in &self.landmark_edges {
            start[e.pose as usize + 1] += 1;
            start[e.landmark as usize + 1] += 1;
        }
        for v in 0..n {
            start[v + 1] += start[v];
        }
        let mut fill = start.clone();
        let mut entries = vec![IncidentEdge::Pose(0); start[n]];
        let mut put = |v: u32, e: IncidentEdge| {
            entries[fill[v as usize]] = e;
            fill[v as usize] += 1;
        };
        for (k, e) in self.pose_edges.iter().enumerate() {
            put(e.from, IncidentEdge::Pose(k as u32));
            put(e.to, IncidentEdge::Pose(k as u32));
        }
        for (k, e) in self.landmark_edges.iter().enumerate() {
            put(e.pose, IncidentEdge::Landmark(k as u32));
            put(e.landmark, IncidentEdge::Landmark(k as u32));
        }
        Incidence { start, entries }
    }
}

/// How many of a graph's edges have an information matrix that is not positive definite.
pub fn non_positive_definite_edges<S: Space>(g: &Graph<S>) -> usize {
    // Each entry of the table checked once (a million-pose file has one).
    let refused: Vec<bool> = g.pose_informations.iter().map(|m| !S::pose_information_is_positive_definite(m)).collect();
    g.pose_edges_flagged(&refused)
        + g.landmark_edges.iter().filter(|e| !S::point_information_is_positive_definite(&e.information)).count()
}

/// An edge at a vertex: an index into `pose_edges` or `landmark_edges`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IncidentEdge {
    Pose(u32),
    Landmark(u32),
}

/// The edges at each vertex, in compressed form.
#[derive(Debug, Clone)]
pub struct Incidence {
    start: Vec<usize>,
    entries: Vec<IncidentEdge>,
}

impl Incidence {
    pub fn at(&self, vertex: usize) -> &[IncidentEdge] {
        &self.entries[self.start[vertex]..self.start[vertex + 1]]
    }
}

/// A problem of either dimension.
#[derive(Debug, Clone)]
pub enum PoseGraph {
    Planar(Graph<Planar>),
    Spatial(Graph<Spatial>),
}

impl PoseGraph {
    pub fn dim(&self) -> Dim {
        match self {
            PoseGraph::Planar(_) => Dim::Two,
            PoseGraph::Spatial(_) => Dim::Three,
        }
    }
}

/// An estimate (a posterior, a truth, an optimum) of either dimension.
#[derive(Debug, Clone)]
pub enum Estimate {
    Planar(Vertices<Planar>),
    Spatial(Vertices<Spatial>),
}

impl Estimate {
    pub fn dim(&self) -> Dim {
        match self {
            Estimate::Planar(_) => Dim::Two,
            Estimate::Spatial(_) => Dim::Three,
        }
    }
    pub fn len(&self) -> usize {
        match self {
            Estimate::Planar(v) => v.len(),
            Estimate::Spatial(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl PoseGraph {
    /// Its vertices, poses and landmarks.
    pub fn vertex_count(&self) -> usize {
        match self {
            PoseGraph::Planar(g) => g.vertices.len(),
            PoseGraph::Spatial(g) => g.vertices.len(),
        }
    }

    /// The problem's own initial estimate.
    pub fn initial_estimate(&self) -> Estimate {
        match self {
            PoseGraph::Planar(g) => Estimate::Planar(g.vertices.clone()),
            PoseGraph::Spatial(g) => Estimate::Spatial(g.vertices.clone()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Equal matrices share an entry while they are among the last `RECENT`
    /// distinct ones; one bit apart (a zero's sign) they do not.
    #[test]
    fn pose_informations_share_recent_equal_matrices_bit_for_bit() {
        let m = |d: f64| Matrix3::from_diagonal(&Vector3::new(1.0, 2.0, d));
        let mut t = PoseInformations::<Planar>::default();
        let (a, b) = (t.index(m(3.0)), t.index(m(4.0)));
        assert_eq!((a, b), (0, 1));
        assert_eq!([t.index(m(3.0)), t.index(m(4.0)), t.index(m(3.0))], [a, b, a], "alternating matrices share");
        let mut zero = m(3.0);
        zero[(0, 1)] = -0.0;
        assert_eq!(t.index(zero), 2, "-0 is another matrix's bits");
        // RECENT - 2 more distinct ones push m(4.0) (the least recent) out of those kept.
        let more: Vec<f64> = (0..RECENT - 2).map(|k| 5.0 + k as f64).collect();
        for &d in &more {
            t.index(m(d));
        }
        assert_eq!(t.index(m(3.0)), 0, "m(3.0) was used more lately: still shared");
        let again = (RECENT + 1) as u32;
        assert_eq!(t.index(m(4.0)), again, "out of the recent ones: stored again");
        assert_eq!(t.index(m(more[more.len() - 1])), again - 1);
        let table = t.into_table();
        assert_eq!(table.len(), RECENT + 2);
        assert_eq!(table[RECENT + 1], m(4.0));
    }

    /// A matrix stored once but used by two edges counts twice.
    #[test]
    fn edges_not_positive_definite_count_edges_not_matrices() {
        let text = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 2 0 0\n\
                    EDGE_SE2 0 1 1 0 0 1 0 0 -1 0 1\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n\
                    EDGE_SE2 0 2 2 0 0 1 0 0 -1 0 1\n";
        let Ok(PoseGraph::Planar(g)) = crate::read_problem("p.g2o", text.as_bytes(), None) else { panic!("2D") };
        assert_eq!(g.pose_informations.len(), 2);
        assert_eq!(non_positive_definite_edges(&g), 2);
    }
}
