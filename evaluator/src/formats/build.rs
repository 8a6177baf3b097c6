//! Turns records into a [`PoseGraph`] or an [`Estimate`]: one dimension per
//! file, unique vertex ids, edges resolved to vertices of the right kind, and
//! an initial estimate composed along a spanning tree when a problem has no
//! vertex lines.

use std::collections::{HashMap, HashSet, VecDeque};

use super::records::Record;
use crate::error::ParseError;
use crate::geometry::Pose3;
use crate::graph::{
    Estimate, Graph, IncidentEdge, LandmarkEdge, Planar, PoseEdge, PoseGraph, PoseInformations, Space, Spatial, Value,
    Vertices,
};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Problem,
    Estimate,
}

/// Edges and vertices of one dimension as read, with file ids and lines.
#[derive(Debug)]
struct Parts<S: Space> {
    vertex_ids: Vec<u64>,
    vertex_values: Vec<Value<S>>,
    vertex_lines: Vec<u32>,
    pose_edges: Vec<PoseEdge<S>>,
    pose_informations: PoseInformations<S>,
    pose_ends: Vec<[u64; 2]>,
    pose_lines: Vec<u32>,
    landmark_edges: Vec<LandmarkEdge<S>>,
    landmark_ends: Vec<[u64; 2]>,
    landmark_lines: Vec<u32>,
    landmark_params: Vec<Option<u64>>,
    /// iSAM landmark edges, whose landmark ids may live in their own id space.
    isam_landmarks: Vec<usize>,
}

impl<S: Space> Default for Parts<S> {
    fn default() -> Self {
        Parts {
            vertex_ids: Vec::new(),
            vertex_values: Vec::new(),
            vertex_lines: Vec::new(),
            pose_edges: Vec::new(),
            pose_informations: PoseInformations::default(),
            pose_ends: Vec::new(),
            pose_lines: Vec::new(),
            landmark_edges: Vec::new(),
            landmark_ends: Vec::new(),
            landmark_lines: Vec::new(),
            landmark_params: Vec::new(),
            isam_landmarks: Vec::new(),
        }
    }
}

#[derive(Debug)]
enum Dimensional {
    Unknown,
    Planar(Parts<Planar>),
    Spatial(Parts<Spatial>),
}

#[derive(Debug)]
pub struct Builder<'f> {
    file: &'f str,
    mode: Mode,
    parts: Dimensional,
    /// The line that decided the dimension, for messages.
    dim_line: usize,
    fixed: Vec<(u64, u32)>,
    equivalences: Vec<(u64, u64, u32)>,
    offsets: HashMap<u64, Pose3>,
    /// An estimate of a known problem lists no more vertices than it has:
    /// refused at the first one over, before the rest takes memory.
    max_vertices: Option<usize>,
    vertices: usize,
}

impl<'f> Builder<'f> {
    pub fn new(file: &'f str, mode: Mode) -> Self {
        Builder {
            file,
            mode,
            parts: Dimensional::Unknown,
            dim_line: 0,
            fixed: Vec::new(),
            equivalences: Vec::new(),
            offsets: HashMap::new(),
            max_vertices: None,
            vertices: 0,
        }
    }

    fn err(&self, line: usize, reason: impl Into<String>) -> ParseError {
        ParseError::new(self.file, line, reason)
    }

    fn planar(&mut self, line: usize) -> Result<&mut Parts<Planar>, ParseError> {
        if let Dimensional::Unknown = self.parts {
            self.parts = Dimensional::Planar(Parts::default());
            self.dim_line = line;
        }
        match &mut self.parts {
            Dimensional::Planar(p) => Ok(p),
            _ => Err(ParseError::new(
                self.file,
                line,
                format!("a 2D line in a 3D file (line {} is 3D): one file, one dimension", self.dim_line),
            )),
        }
    }

    fn spatial(&mut self, line: usize) -> Result<&mut Parts<Spatial>, ParseError> {
        if let Dimensional::Unknown = self.parts {
            self.parts = Dimensional::Spatial(Parts::default());
            self.dim_line = line;
        }
        match &mut self.parts {
            Dimensional::Spatial(p) => Ok(p),
            _ => Err(ParseError::new(
                self.file,
                line,
                format!("a 3D line in a 2D file (line {} is 2D): one file, one dimension", self.dim_line),
            )),
        }
    }

    /// Refuses more than `n` vertex lines.
    pub fn at_most(&mut self, n: usize) {
        self.max_vertices = Some(n);
    }

    pub fn push(&mut self, record: Record, line: usize) -> Result<(), ParseError> {
        let l = line as u32;
        if matches!(
            record,
            Record::Pose2 { .. } | Record::Landmark2 { .. } | Record::Pose3 { .. } | Record::Landmark3 { .. }
        ) {
            self.vertices += 1;
            if let Some(max) = self.max_vertices.filter(|&m| self.vertices > m) {
                return Err(self.err(line, format!("more vertices than the problem has ({max})")));
            }
        }
        match record {
            Record::Pose2 { id, pose } => self.planar(line)?.push_vertex(id, Value::Pose(pose), l),
            Record::Landmark2 { id, position } => self.planar(line)?.push_vertex(id, Value::Landmark(position), l),
            Record::Pose3 { id, pose } => self.spatial(line)?.push_vertex(id, Value::Pose(pose), l),
            Record::Landmark3 { id, position } => self.spatial(line)?.push_vertex(id, Value::Landmark(position), l),
            Record::Edge2 { from, to, measurement, information } => {
                self.planar(line)?.push_pose_edge(from, to, measurement, information, l)
            }
            Record::Edge3 { from, to, measurement, information } => {
                self.spatial(line)?.push_pose_edge(from, to, measurement, information, l)
            }
            Record::Edge2Landmark { pose, landmark, measurement, information } => {
                self.planar(line)?.push_landmark_edge(pose, landmark, measurement, information, None, false, l)
            }
            Record::IsamLandmark2 { pose, landmark, measurement, information } => {
                self.planar(line)?.push_landmark_edge(pose, landmark, measurement, information, None, true, l)
            }
            Record::Edge3Landmark { pose, landmark, measurement, information, offset_param } => {
                self.spatial(line)?.push_landmark_edge(pose, landmark, measurement, information, offset_param, false, l)
            }
            Record::IsamLandmark3 { pose, landmark, measurement, information } => {
                self.spatial(line)?.push_landmark_edge(pose, landmark, measurement, information, None, true, l)
            }
            Record::Fix(ids) => self.fixed.extend(ids.into_iter().map(|id| (id, l))),
            Record::Equiv(a, b) => self.equivalences.push((a, b, l)),
            Record::Offset { id, pose } => {
                if self.offsets.insert(id, pose).is_some() {
                    return Err(self.err(line, format!("PARAMS_SE3OFFSET {id} is defined twice")));
                }
            }
        }
        Ok(())
    }

    pub fn finish_problem(self) -> Result<PoseGraph, ParseError> {
        debug_assert_eq!(self.mode, Mode::Problem);
        match self.parts {
            Dimensional::Unknown => Err(self.err(0, "no vertex or edge lines: nothing to evaluate")),
            Dimensional::Planar(parts) => {
                let offsets = HashMap::new();
                let g =
                    finish_graph(self.file, parts, &self.fixed, &self.equivalences, &offsets, |_| Planar::identity())?;
                Ok(PoseGraph::Planar(g))
            }
            Dimensional::Spatial(parts) => {
                let g = finish_graph(self.file, parts, &self.fixed, &self.equivalences, &self.offsets, |p| *p)?;
                Ok(PoseGraph::Spatial(g))
            }
        }
    }

    pub fn finish_estimate(self) -> Result<Estimate, ParseError> {
        match self.parts {
            Dimensional::Unknown => Err(self.err(0, "no vertex lines: an estimate lists its vertices")),
            Dimensional::Planar(mut parts) => Ok(Estimate::Planar(parts.finish_vertices(self.file)?)),
            Dimensional::Spatial(mut parts) => Ok(Estimate::Spatial(parts.finish_vertices(self.file)?)),
        }
    }
}

impl<S: Space> Parts<S> {
    fn push_vertex(&mut self, id: u64, value: Value<S>, line: u32) {
        self.vertex_ids.push(id);
        self.vertex_values.push(value);
        self.vertex_lines.push(line);
    }

    /// Takes the vertex columns out as [`Vertices`], checking that ids are unique.
    fn finish_vertices(&mut self, file: &str) -> Result<Vertices<S>, ParseError> {
        let vertices = Vertices::from_columns(
            std::mem::take(&mut self.vertex_ids),
            std::mem::take(&mut self.vertex_values),
            std::mem::take(&mut self.vertex_lines),
        );
        check_unique(file, vertices)
    }

    fn push_pose_edge(&mut self, from: u64, to: u64, measurement: S::Pose, information: S::PoseInfo, line: u32) {
        let info = self.pose_informations.index(information);
        self.pose_edges.push(PoseEdge { from: 0, to: 0, measurement, info });
        self.pose_ends.push([from, to]);
        self.pose_lines.push(line);
    }

    #[allow(clippy::too_many_arguments)]
    fn push_landmark_edge(
        &mut self,
        pose: u64,
        landmark: u64,
        measurement: S::Point,
        information: S::PointInfo,
        param: Option<u64>,
        isam: bool,
        line: u32,
    ) {
        if isam {
            self.isam_landmarks.push(self.landmark_edges.len());
        }
        self.landmark_edges.push(LandmarkEdge {
            pose: 0,
            landmark: 0,
            measurement,
            information,
            offset: S::identity(),
        });
        self.landmark_ends.push([pose, landmark]);
        self.landmark_lines.push(line);
        self.landmark_params.push(param);
    }
}

fn check_unique<S: Space>(file: &str, vertices: Vertices<S>) -> Result<Vertices<S>, ParseError> {
    for k in 1..vertices.len() {
        if vertices.ids[k] == vertices.ids[k - 1] {
            let (a, b) = (vertices.lines[k - 1].min(vertices.lines[k]), vertices.lines[k - 1].max(vertices.lines[k]));
            return Err(ParseError::new(
                file,
                b as usize,
                format!("duplicate vertex id {} (first defined on line {a})", vertices.ids[k]),
            ));
        }
    }
    Ok(vertices)
}

fn finish_graph<S: Space>(
    file: &str,
    mut parts: Parts<S>,
    fixed: &[(u64, u32)],
    equivalences: &[(u64, u64, u32)],
    offsets: &HashMap<u64, Pose3>,
    offset_of: impl Fn(&Pose3) -> S::Pose,
) -> Result<Graph<S>, ParseError> {
    resolve_isam_landmark_ids(file, &mut parts)?;
    let estimate_from_edges = parts.vertex_ids.is_empty();
    if estimate_from_edges {
        for (id, value) in vertices_from_edges(file, &parts)? {
            parts.push_vertex(id, value, 0);
        }
    }
    let vertices = parts.finish_vertices(file)?;

    let resolve = |id: u64, line: u32, what: &str| {
        vertices.index_of(id).ok_or_else(|| {
            ParseError::new(file, line as usize, format!("{what} refers to vertex {id}, which no vertex line defines"))
        })
    };
    let kind_error = |id: u64, line: u32, want: &str, is: &str| {
        ParseError::new(file, line as usize, format!("vertex {id} is a {is}, but this edge needs a {want} there"))
    };

    // Without landmarks every vertex is a pose, and the check below would only
    // read the values of both ends of every edge (at random: cache misses).
    let all_poses = vertices.values.iter().all(Value::is_pose);
    for (k, e) in parts.pose_edges.iter_mut().enumerate() {
        let [a, b] = parts.pose_ends[k];
        let line = parts.pose_lines[k];
        e.from = resolve(a, line, "edge")?;
        e.to = resolve(b, line, "edge")?;
        if all_poses {
            continue;
        }
        for (id, ix) in [(a, e.from), (b, e.to)] {
            if !vertices.values[ix as usize].is_pose() {
                return Err(kind_error(id, line, "pose", "landmark"));
            }
        }
    }
    for (k, e) in parts.landmark_edges.iter_mut().enumerate() {
        let [p, l] = parts.landmark_ends[k];
        let line = parts.landmark_lines[k];
        e.pose = resolve(p, line, "landmark edge")?;
        e.landmark = resolve(l, line, "landmark edge")?;
        if !vertices.values[e.pose as usize].is_pose() {
            return Err(kind_error(p, line, "pose", "landmark"));
        }
        if vertices.values[e.landmark as usize].is_pose() {
            return Err(kind_error(l, line, "landmark", "pose"));
        }
        if let Some(param) = parts.landmark_params[k] {
            let offset = offsets.get(&param).ok_or_else(|| {
                ParseError::new(file, line as usize, format!("parameter {param} has no PARAMS_SE3OFFSET line"))
            })?;
            e.offset = offset_of(offset);
        }
    }
    // A vertex named on several FIX lines (or twice on one) is fixed once.
    let mut fixed_seen = HashSet::new();
    let mut fixed_once = Vec::new();
    for &(id, line) in fixed {
        let v = resolve(id, line, "FIX")?;
        if fixed_seen.insert(v) {
            fixed_once.push(v);
        }
    }
    let fixed = fixed_once;
    let equivalences = equivalences
        .iter()
        .map(|&(a, b, line)| Ok((resolve(a, line, "EQUIV")?, resolve(b, line, "EQUIV")?)))
        .collect::<Result<Vec<_>, ParseError>>()?;

    let mut graph = Graph {
        vertices,
        pose_edges: parts.pose_edges,
        pose_informations: parts.pose_informations.into_table(),
        landmark_edges: parts.landmark_edges,
        fixed,
        equivalences,
        estimate_from_edges,
    };
    if estimate_from_edges {
        compose_along_spanning_tree(&mut graph);
    }
    Ok(graph)
}

/// iSAM landmark ids live in the pose id space in some files (Victoria Park)
/// and in their own in others (CityTrees10000, torus2000points). When any
/// landmark id is also a pose id, the landmarks get ids after the largest
/// pose id: landmark j becomes max_pose_id + 1 + j.
fn resolve_isam_landmark_ids<S: Space>(file: &str, parts: &mut Parts<S>) -> Result<(), ParseError> {
    if parts.isam_landmarks.is_empty() {
        return Ok(());
    }
    let pose_ids: HashSet<u64> = parts
        .pose_ends
        .iter()
        .flatten()
        .copied()
        .chain(parts.isam_landmarks.iter().map(|&k| parts.landmark_ends[k][0]))
        .collect();
    let collides = parts.isam_landmarks.iter().any(|&k| pose_ids.contains(&parts.landmark_ends[k][1]));
    if !collides {
        return Ok(());
    }
    let largest = pose_ids.iter().copied().max().unwrap_or(0);
    let overflow = |line: u32, landmark: u64| {
        ParseError::new(
            file,
            line as usize,
            format!(
                "landmark {landmark} shares its id with a pose, and ids past the largest pose id ({largest}) overflow"
            ),
        )
    };
    let first = parts.isam_landmarks[0];
    let shift =
        largest.checked_add(1).ok_or_else(|| overflow(parts.landmark_lines[first], parts.landmark_ends[first][1]))?;
    for &k in &parts.isam_landmarks {
        let landmark = parts.landmark_ends[k][1];
        parts.landmark_ends[k][1] =
            landmark.checked_add(shift).ok_or_else(|| overflow(parts.landmark_lines[k], landmark))?;
    }
    Ok(())
}

/// The vertex set of a problem without vertex lines: every edge endpoint.
fn vertices_from_edges<S: Space>(file: &str, parts: &Parts<S>) -> Result<Vec<(u64, Value<S>)>, ParseError> {
    let mut kinds: HashMap<u64, (bool, u32)> = HashMap::new();
    let mut note = |id: u64, pose: bool, line: u32| -> Result<(), ParseError> {
        match kinds.get(&id) {
            Some(&(was_pose, first)) if was_pose != pose => Err(ParseError::new(
                file,
                line as usize,
                format!(
                    "vertex {id} is used as a {} here but as a {} on line {first}",
                    if pose { "pose" } else { "landmark" },
                    if was_pose { "pose" } else { "landmark" }
                ),
            )),
            Some(_) => Ok(()),
            None => {
                kinds.insert(id, (pose, line));
                Ok(())
            }
        }
    };
    for (k, [a, b]) in parts.pose_ends.iter().enumerate() {
        note(*a, true, parts.pose_lines[k])?;
        note(*b, true, parts.pose_lines[k])?;
    }
    for (k, [p, l]) in parts.landmark_ends.iter().enumerate() {
        note(*p, true, parts.landmark_lines[k])?;
        note(*l, false, parts.landmark_lines[k])?;
    }
    Ok(kinds
        .into_iter()
        .map(|(id, (pose, _))| {
            let v = if pose { Value::Pose(S::identity()) } else { Value::Landmark(S::position(&S::identity())) };
            (id, v)
        })
        .collect())
}

/// Composes the measurements along a breadth-first spanning tree: from the
/// fixed vertices (or else the pose with the smallest id) at the identity,
/// each pose-pose edge places its other end, each landmark edge its landmark.
/// A part of the graph that no pose edge reaches starts again at the identity.
fn compose_along_spanning_tree<S: Space>(g: &mut Graph<S>) {
    let n = g.vertices.len();
    let incidence = g.incidence();
    let mut placed = vec![false; n];
    let mut queue = VecDeque::new();
    let roots: Vec<u32> = g.fixed.iter().copied().chain(0..n as u32).collect();
    for root in roots {
        let r = root as usize;
        if placed[r] || !g.vertices.values[r].is_pose() {
            continue;
        }
        placed[r] = true;
        g.vertices.values[r] = Value::Pose(S::identity());
        queue.push_back(r);
        while let Some(u) = queue.pop_front() {
            let Value::Pose(xu) = g.vertices.values[u] else { continue };
            for &incident in incidence.at(u) {
                match incident {
                    IncidentEdge::Landmark(k) => {
                        let e = &g.landmark_edges[k as usize];
                        let l = e.landmark as usize;
                        if !placed[l] {
                            placed[l] = true;
                            let sensor = S::compose(&xu, &e.offset);
                            g.vertices.values[l] = Value::Landmark(S::transform_point(&sensor, &e.measurement));
                        }
                    }
                    IncidentEdge::Pose(k) => {
                        let e = &g.pose_edges[k as usize];
                        let (other, x) = if e.from as usize == u {
                            (e.to as usize, S::compose(&xu, &e.measurement))
                        } else {
                            (e.from as usize, S::compose(&xu, &S::inverse(&e.measurement)))
                        };
                        if !placed[other] {
                            placed[other] = true;
                            g.vertices.values[other] = Value::Pose(x);
                            queue.push_back(other);
                        }
                    }
                }
            }
        }
    }
}
