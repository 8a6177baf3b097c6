//! 2D poses with point landmarks, like Victoria Park or CityTrees: the robot
//! wanders through a square world, landmarks stand near its path, and each
//! pose observes (EDGE_SE2_XY) the landmarks within its sensor range.

use std::collections::HashMap;

use nalgebra::{Matrix2, Matrix3, Vector2};

use super::rng::{SplitMix64, Stream};
use super::{
    GenerateError, Generated, Noise, assemble, check_edges, check_poses, check_positive, check_probability, invalid,
    point2_edge, se2_edge,
};
use crate::geometry::{Point2, Pose2, pose2, wrap_angle};
use crate::graph::{Planar, PoseGraph, Value};
use crate::{Estimate, generate};

/// The landmark generator's knobs.
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarksConfig {
    pub poses: usize,
    pub seed: u64,
    /// Number of landmarks (at least 1). Each stands within `range` of a
    /// random pose (its anchor, which always observes it), so every landmark
    /// is observed at least once.
    pub landmarks: usize,
    /// Sensor range, metres: a pose observes the landmarks within it.
    pub range: f64,
    /// Side of the square world, metres; `None`: max(20, 1.6 sqrt(poses)) steps.
    pub world: Option<f64>,
    /// Distance travelled per step, metres.
    pub step: f64,
    /// Standard deviation of the heading change per step, radians.
    pub turn_sigma: f64,
    /// Each landmark within range is observed with this probability (its anchor always observes it).
    pub detection_prob: f64,
    /// Information matrix of the odometry edges (EDGE_SE2 order x, y, theta).
    pub information: Matrix3<f64>,
    /// Information matrix of the landmark observations (x, y).
    pub landmark_information: Matrix2<f64>,
    /// Write FIX for the first pose.
    pub fix_first: bool,
}

impl Default for LandmarksConfig {
    fn default() -> Self {
        LandmarksConfig {
            poses: 1000,
            seed: 0,
            landmarks: 100,
            range: 5.0,
            world: None,
            step: 1.0,
            turn_sigma: 0.2,
            detection_prob: 1.0,
            information: generate::se2_information(0.1, 0.02),
            landmark_information: generate::point2_information(0.1),
            fix_first: false,
        }
    }
}

/// The most landmarks accepted.
const MAX_LANDMARKS: usize = 1_000_000;

/// A random walk with smooth turns that steers back toward the centre at the walls.
fn walk(cfg: &LandmarksConfig, world: f64) -> Vec<Pose2> {
    let mut rng = SplitMix64::stream(cfg.seed, Stream::Walk);
    let half = 0.5 * world;
    let mut p = Vector2::new(0.0, 0.0);
    let mut heading = 0.0f64;
    let mut out = Vec::with_capacity(cfg.poses);
    out.push(pose2(0.0, 0.0, 0.0));
    for _ in 1..cfg.poses {
        heading += cfg.turn_sigma * rng.normal();
        let ahead = p + cfg.step * Vector2::new(heading.cos(), heading.sin());
        if ahead.x.abs() > half || ahead.y.abs() > half {
            let to_centre = (-p.y).atan2(-p.x);
            heading += 0.5 * wrap_angle(to_centre - heading);
        }
        heading = wrap_angle(heading);
        p += cfg.step * Vector2::new(heading.cos(), heading.sin());
        out.push(pose2(p.x, p.y, heading));
    }
    out
}

/// Landmark positions and their anchor poses.
fn place(cfg: &LandmarksConfig, truth: &[Pose2]) -> (Vec<Point2>, Vec<usize>) {
    let mut rng = SplitMix64::stream(cfg.seed, Stream::Landmarks);
    let mut points = Vec::with_capacity(cfg.landmarks);
    let mut anchors = Vec::with_capacity(cfg.landmarks);
    for _ in 0..cfg.landmarks {
        let a = rng.below(truth.len() as u64) as usize;
        // Uniform in the disc of radius 0.95 range about the anchor (safely within range).
        let r = 0.95 * cfg.range * rng.uniform().sqrt();
        let phi = std::f64::consts::TAU * rng.uniform();
        points.push(truth[a].translation.vector + r * Vector2::new(phi.cos(), phi.sin()));
        anchors.push(a);
    }
    (points, anchors)
}

/// A pose/landmark problem: odometry and landmark observations within range.
pub fn landmarks(cfg: &LandmarksConfig) -> Result<Generated, GenerateError> {
    let n = cfg.poses;
    check_poses(n, 2)?;
    if cfg.landmarks == 0 || cfg.landmarks > MAX_LANDMARKS {
        return Err(invalid(format!("landmarks must be between 1 and {MAX_LANDMARKS} (got {})", cfg.landmarks)));
    }
    check_positive("the sensor range", cfg.range)?;
    check_positive("the step length", cfg.step)?;
    if !(cfg.turn_sigma.is_finite() && cfg.turn_sigma >= 0.0) {
        return Err(invalid(format!("the turn sigma must be a number >= 0 (got {})", cfg.turn_sigma)));
    }
    check_probability("the detection probability", cfg.detection_prob)?;
    let world = cfg.world.unwrap_or_else(|| (1.6 * (n as f64).sqrt()).max(20.0) * cfg.step);
    check_positive("the world size", world)?;
    let odometry_noise = super::se2_noise(cfg.information, "odometry information")?;
    let landmark_noise = Noise::new(cfg.landmark_information, "landmark information")?;

    let truth = walk(cfg, world);
    let (points, anchors) = place(cfg, &truth);

    // Landmarks by cell of side `range`: a pose's landmarks in range lie in the 3 x 3 cells about it.
    let cell = |p: &Point2| ((p.x / cfg.range).floor() as i64, (p.y / cfg.range).floor() as i64);
    let mut grid: HashMap<(i64, i64), Vec<u32>> = HashMap::new();
    for (l, p) in points.iter().enumerate() {
        grid.entry(cell(p)).or_default().push(l as u32);
    }

    let mut choose = SplitMix64::stream(cfg.seed, Stream::Edges);
    let mut rng = SplitMix64::stream(cfg.seed, Stream::Noise);
    let mut pose_edges = Vec::with_capacity(n - 1);
    let mut landmark_edges = Vec::new();
    let mut initial: Vec<Pose2> = Vec::with_capacity(n);
    let mut landmark_initial: Vec<Option<Point2>> = vec![None; points.len()];
    let mut noise_chi2 = 0.0;
    let mut seen = Vec::new();
    for (i, x) in truth.iter().enumerate() {
        if i == 0 {
            initial.push(*x);
        } else {
            let (odo, c) = se2_edge(&mut rng, &odometry_noise, (i as u32 - 1, &truth[i - 1]), (i as u32, x))?;
            noise_chi2 += c;
            initial.push(initial[i - 1] * odo.measurement);
            pose_edges.push(odo);
        }
        let p = x.translation.vector;
        let (cx, cy) = cell(&p);
        seen.clear();
        for dx in -1..=1 {
            for dy in -1..=1 {
                if let Some(ls) = grid.get(&(cx + dx, cy + dy)) {
                    seen.extend(ls.iter().copied().filter(|&l| (points[l as usize] - p).norm() <= cfg.range));
                }
            }
        }
        seen.sort_unstable();
        for &l in &seen {
            let li = l as usize;
            let detected = anchors[li] == i || cfg.detection_prob >= 1.0 || choose.chance(cfg.detection_prob);
            if !detected {
                continue;
            }
            let (e, c) = point2_edge(&mut rng, &landmark_noise, (i as u32, x), ((n + li) as u32, &points[li]));
            noise_chi2 += c;
            if landmark_initial[li].is_none() {
                let xi = &initial[i];
                landmark_initial[li] = Some(xi.rotation * e.measurement + xi.translation.vector);
            }
            landmark_edges.push(e);
        }
        check_edges(pose_edges.len() + landmark_edges.len())?;
    }

    let mut initial_values: Vec<Value<Planar>> = initial.iter().map(|p| Value::Pose(*p)).collect();
    for (li, l) in landmark_initial.iter().enumerate() {
        // Every landmark is observed by its anchor; the truth is a fallback that is never used.
        initial_values.push(Value::Landmark(l.unwrap_or(points[li])));
    }
    let mut truth_values: Vec<Value<Planar>> = truth.iter().map(|p| Value::Pose(*p)).collect();
    truth_values.extend(points.iter().map(|l| Value::Landmark(*l)));
    let (graph, truth) =
        assemble(initial_values, truth_values, pose_edges, odometry_noise.information, landmark_edges, cfg.fix_first);
    Ok(Generated { problem: PoseGraph::Planar(graph), truth: Estimate::Planar(truth), noise_chi2 })
}
