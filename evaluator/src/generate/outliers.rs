//! False loop closures added to a problem, as the robust back-ends' papers
//! corrupt M3500, Intel or CSAIL (Vertigo's scripts), deterministically for a
//! seed. The answer, which edges are true, is the [`Corrupted`]'s inlier set,
//! in the evaluator's edge order ([`crate::outliers`]).
//!
//! A false closure must not give itself away: its measurement is drawn within
//! the range of the problem's own loop closures' measurements (each
//! translation component uniformly between their least and largest, the
//! rotation as theirs at most), its information matrix is one of the
//! problem's loop closures', and the false edges are mixed in among the true
//! ones, not appended.
//!
//! - `random`: between two poses drawn uniformly (never consecutive ones).
//! - `local`: between poses at most [`LOCAL_SPAN`] steps apart, as true
//!   closures of a robot turning back often are.
//! - `group`: `group_size` closures between the same two places, the poses
//!   after each of two drawn ones, mutually consistent: they all say the
//!   second place lies at one (false) relative pose from the first, so that
//!   they agree with each other and with the odometry.

use nalgebra::{Translation2, Translation3, UnitComplex, UnitQuaternion, Vector3};

use super::rng::SplitMix64;
use super::{GenerateError, invalid};
use crate::geometry::{Pose2, Pose3};
use crate::graph::{Graph, Planar, PoseEdge, PoseGraph, Space, Spatial};

/// The farthest apart (in poses) a `local` false closure's two ends are.
pub const LOCAL_SPAN: usize = 30;

/// How false closures are placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Random,
    Local,
    Group,
}

impl Kind {
    pub fn parse(s: &str) -> Option<Kind> {
        match s {
            "random" => Some(Kind::Random),
            "local" => Some(Kind::Local),
            "group" => Some(Kind::Group),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Kind::Random => "random",
            Kind::Local => "local",
            Kind::Group => "group",
        }
    }
}

/// A corruption: how many false closures, of which kind, from which seed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corruption {
    /// False closures over the problem's true loop closures (0.1: one false for ten true).
    pub ratio: f64,
    pub kind: Kind,
    /// The closures of one group (`group` only).
    pub group_size: usize,
    pub seed: u64,
}

impl Default for Corruption {
    fn default() -> Self {
        Corruption { ratio: 0.1, kind: Kind::Random, group_size: 10, seed: 1 }
    }
}

/// A corrupted problem and its answer.
#[derive(Debug, Clone)]
pub struct Corrupted {
    pub problem: PoseGraph,
    /// Per edge, in the evaluator's edge order (pose-pose edges, then landmark edges): true or false.
    pub inliers: Vec<bool>,
    /// How many false closures were added.
    pub added: usize,
    /// How many true loop closures the problem had (the ratio's denominator).
    pub true_closures: usize,
}

/// Adds false loop closures to `problem`; a `group`'s closures are placed
/// through the initial estimate's relative poses (the odometry's).
/// `progress` is called with the number of closures made so far.
pub fn corrupt(
    problem: &PoseGraph,
    c: &Corruption,
    progress: &mut dyn FnMut(usize),
) -> Result<Corrupted, GenerateError> {
    if !(c.ratio.is_finite() && c.ratio >= 0.0 && c.ratio <= 100.0) {
        return Err(invalid(format!("the ratio must be a number from 0 to 100, not {}", c.ratio)));
    }
    if c.kind == Kind::Group && c.group_size == 0 {
        return Err(invalid("a group holds at least one closure (--group-size)"));
    }
    match problem {
        PoseGraph::Planar(g) => corrupt_graph(g, c, progress).map(|(g, r)| r.with(PoseGraph::Planar(g))),
        PoseGraph::Spatial(g) => corrupt_graph(g, c, progress).map(|(g, r)| r.with(PoseGraph::Spatial(g))),
    }
}

/// What [`corrupt_graph`] found, before the graph is wrapped.
struct Answer {
    inliers: Vec<bool>,
    added: usize,
    true_closures: usize,
}

impl Answer {
    fn with(self, problem: PoseGraph) -> Corrupted {
        Corrupted { problem, inliers: self.inliers, added: self.added, true_closures: self.true_closures }
    }
}

/// Drawing a plausible false measurement, per space.
trait Measurements: Space {
    /// A relative pose within the range of `closures`' measurements.
    fn draw(closures: &[Self::Pose], rng: &mut SplitMix64) -> Self::Pose;
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)))
}

fn within(rng: &mut SplitMix64, (lo, hi): (f64, f64)) -> f64 {
    if hi > lo { rng.uniform_in(lo, hi) } else { lo }
}

impl Measurements for Planar {
    fn draw(closures: &[Pose2], rng: &mut SplitMix64) -> Pose2 {
        let x = range(closures.iter().map(|p| p.translation.x));
        let y = range(closures.iter().map(|p| p.translation.y));
        let angle = range(closures.iter().map(|p| p.rotation.angle()));
        let (x, y, angle) = (within(rng, x), within(rng, y), within(rng, angle));
        Pose2::from_parts(Translation2::new(x, y), UnitComplex::new(angle))
    }
}

impl Measurements for Spatial {
    fn draw(closures: &[Pose3], rng: &mut SplitMix64) -> Pose3 {
        let t = |k: usize| range(closures.iter().map(|p| p.translation.vector[k]));
        let (x, y, z) = (t(0), t(1), t(2));
        let (x, y, z) = (within(rng, x), within(rng, y), within(rng, z));
        let largest = closures.iter().map(|p| p.rotation.angle()).fold(0.0, f64::max);
        let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal());
        let axis = if axis.norm() > 1e-12 { axis.normalize() } else { Vector3::z() };
        let rotation = UnitQuaternion::from_scaled_axis(axis * rng.uniform_in(0.0, largest.max(1e-12)));
        Pose3::from_parts(Translation3::new(x, y, z), rotation)
    }
}

fn corrupt_graph<S: Measurements>(
    g: &Graph<S>,
    c: &Corruption,
    progress: &mut dyn FnMut(usize),
) -> Result<(Graph<S>, Answer), GenerateError> {
    // Poses in id order: "consecutive" and "steps apart" count poses only.
    let poses: Vec<u32> = (0..g.vertices.len() as u32).filter(|&i| g.vertices.values[i as usize].is_pose()).collect();
    let closures = crate::chi2::loop_closures(g);
    let closure_edges: Vec<&PoseEdge<S>> = {
        let set: std::collections::HashSet<(u32, u32)> = closures.iter().copied().collect();
        g.pose_edges.iter().filter(|e| set.contains(&(e.from, e.to))).collect()
    };
    let wanted = (c.ratio * closures.len() as f64).round() as usize;
    if wanted > 0 && closure_edges.is_empty() {
        return Err(invalid(
            "the problem has no loop closures: false ones take their measurements and information from the true ones",
        ));
    }
    if wanted > 0 && poses.len() < 4 {
        return Err(invalid("the problem has fewer than 4 poses: no two non-consecutive ones to join"));
    }
    if wanted > super::MAX_EDGES {
        return Err(invalid(format!(
            "{wanted} false closures are more than a problem may have ({})",
            super::MAX_EDGES
        )));
    }
    let mut rng = SplitMix64::new(c.seed);
    let measurements: Vec<S::Pose> = closure_edges.iter().map(|e| e.measurement).collect();
    let value = |i: u32| match &g.vertices.values[i as usize] {
        crate::graph::Value::Pose(p) => *p,
        crate::graph::Value::Landmark(_) => unreachable!("poses only"),
    };
    let n = poses.len();
    // Two pose ranks that are not consecutive, by the kind.
    let pair = |rng: &mut SplitMix64| -> (usize, usize) {
        loop {
            let a = rng.below(n as u64) as usize;
            let b = match c.kind {
                Kind::Local => {
                    let step = 2 + rng.below((LOCAL_SPAN - 1) as u64) as usize;
                    if rng.chance(0.5) { a.checked_sub(step) } else { Some(a + step).filter(|&b| b < n) }
                }
                _ => Some(rng.below(n as u64) as usize),
            };
            if let Some(b) = b
                && a.abs_diff(b) > 1
            {
                return (a, b);
            }
        }
    };
    let mut fake: Vec<PoseEdge<S>> = Vec::with_capacity(wanted);
    while fake.len() < wanted {
        let info = closure_edges[rng.below(closure_edges.len() as u64) as usize].info;
        let (a, b) = pair(&mut rng);
        let z = S::draw(&measurements, &mut rng);
        if c.kind != Kind::Group {
            fake.push(PoseEdge { from: poses[a], to: poses[b], measurement: z, info });
        } else {
            // Pose a + j and pose b + j, for j in the group: each measurement is
            // what the one false relative pose z between a and b implies
            // there, through the reference's own relative poses.
            let (xa, xb) = (value(poses[a]), value(poses[b]));
            for j in 0..c.group_size.min(wanted - fake.len()) {
                let (Some(&i), Some(&k)) = (poses.get(a + j), poses.get(b + j)) else { break };
                let ai = S::compose(&S::inverse(&xa), &value(i));
                let bk = S::compose(&S::inverse(&xb), &value(k));
                let measurement = S::compose(&S::compose(&S::inverse(&ai), &z), &bk);
                fake.push(PoseEdge { from: i, to: k, measurement, info });
            }
        }
        progress(fake.len());
    }
    // Mixed in: every false edge takes a place drawn uniformly among the true
    // ones (a stable sort by place keeps each side's own order).
    let true_count = g.pose_edges.len();
    let mut placed: Vec<(u64, bool, PoseEdge<S>)> = Vec::with_capacity(true_count + fake.len());
    placed.extend(g.pose_edges.iter().enumerate().map(|(i, e)| ((i as u64) << 1, true, *e)));
    placed.extend(fake.into_iter().map(|e| ((rng.below(true_count as u64 + 1) << 1) | 1, false, e)));
    placed.sort_by_key(|(at, _, _)| *at);
    let mut out = g.clone();
    out.pose_edges = placed.iter().map(|(_, _, e)| *e).collect();
    let mut inliers: Vec<bool> = placed.iter().map(|(_, inlier, _)| *inlier).collect();
    inliers.extend(std::iter::repeat_n(true, g.landmark_edges.len()));
    let added = placed.len() - true_count;
    Ok((out, Answer { inliers, added, true_closures: closures.len() }))
}
