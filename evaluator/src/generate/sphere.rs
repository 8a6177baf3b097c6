//! A 3D robot circling a sphere in rings, like sphere2500 (g2o's
//! create_sphere): the poses climb a spiral from near the south pole to near
//! the north pole, `per_ring` poses a lap; odometry joins consecutive poses
//! and loop closures join each pose to the poses of the ring below.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::{Matrix6, Translation3, UnitQuaternion, Vector3};

use super::rng::{SplitMix64, Stream};
use super::{GenerateError, Generated, assemble, check_edges, check_poses, check_positive, check_probability, invalid};
use crate::geometry::Pose3;
use crate::graph::{PoseGraph, Spatial, Value};
use crate::{Estimate, generate};

/// The sphere generator's knobs.
#[derive(Debug, Clone, PartialEq)]
pub struct SphereConfig {
    pub poses: usize,
    pub seed: u64,
    /// Number of rings (laps); `None`: round(sqrt(poses)). Each ring has
    /// ceil(poses / rings) poses (the last one may be shorter).
    pub rings: Option<usize>,
    /// Radius of the sphere, metres.
    pub radius: f64,
    /// Pose i of a ring is joined to poses i - per_ring + d of the ring below,
    /// for d in -span..=span (span 1 gives sphere2500's three closures a pose).
    pub span: usize,
    /// Each such loop closure is kept with this probability.
    pub loop_closure_prob: f64,
    /// Information matrix of every edge (EDGE_SE3:QUAT order x, y, z, qx, qy, qz).
    pub information: Matrix6<f64>,
    /// Write FIX for the first pose.
    pub fix_first: bool,
}

impl Default for SphereConfig {
    fn default() -> Self {
        SphereConfig {
            poses: 2500,
            seed: 0,
            rings: None,
            radius: 50.0,
            span: 1,
            loop_closure_prob: 1.0,
            information: generate::se3_information(0.1, 0.02),
            fix_first: false,
        }
    }
}

/// The true pose i: on the sphere at azimuth 2 pi k / per_ring (k = i mod
/// per_ring) and an elevation that climbs pi / rings a lap, facing along the
/// ring (x forward, z away from the centre).
fn true_pose(i: usize, per_ring: usize, rings: usize, radius: f64) -> Pose3 {
    let k = i % per_ring;
    let azimuth = TAU * k as f64 / per_ring as f64;
    let elevation = -FRAC_PI_2 + PI * (i as f64 + 0.5 * per_ring as f64) / (per_ring * rings) as f64;
    // Rz(azimuth + pi/2) maps x to the east; Rx(pi/2 - elevation) tilts z from up to the outward normal.
    let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), azimuth + FRAC_PI_2)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2 - elevation);
    let (se, ce) = elevation.sin_cos();
    let (sa, ca) = azimuth.sin_cos();
    let t = Translation3::new(radius * ce * ca, radius * ce * sa, radius * se);
    Pose3::from_parts(t, rotation)
}

/// A sphere problem: odometry along the spiral and loop closures to the ring below.
pub fn sphere(cfg: &SphereConfig) -> Result<Generated, GenerateError> {
    let n = cfg.poses;
    check_poses(n, 2)?;
    check_positive("the radius", cfg.radius)?;
    check_probability("the loop-closure probability", cfg.loop_closure_prob)?;
    let rings = match cfg.rings {
        Some(r) if (1..=n).contains(&r) => r,
        Some(r) => return Err(invalid(format!("rings must be between 1 and the number of poses {n} (got {r})"))),
        None => ((n as f64).sqrt().round() as usize).max(1),
    };
    let per_ring = n.div_ceil(rings);
    let rings = n.div_ceil(per_ring);
    if cfg.span >= per_ring {
        return Err(invalid(format!(
            "the loop-closure span must be below the poses per ring {per_ring} (got {})",
            cfg.span
        )));
    }
    check_edges(n.saturating_mul(2 * cfg.span + 2))?;
    let noise = super::se3_noise(cfg.information, "edge information")?;

    let truth: Vec<Pose3> = (0..n).map(|i| true_pose(i, per_ring, rings, cfg.radius)).collect();
    let mut choose = SplitMix64::stream(cfg.seed, Stream::Edges);
    let mut rng = SplitMix64::stream(cfg.seed, Stream::Noise);
    let mut edges = Vec::with_capacity(n * (2 * cfg.span + 2));
    let mut initial = Vec::with_capacity(n);
    initial.push(truth[0]);
    let mut noise_chi2 = 0.0;
    let span = cfg.span as isize;
    for i in 1..n {
        let (odo, c) = super::se3_edge(&mut rng, &noise, (i as u32 - 1, &truth[i - 1]), (i as u32, &truth[i]))?;
        noise_chi2 += c;
        initial.push(initial[i - 1] * odo.measurement);
        edges.push(odo);
        if i < per_ring {
            continue;
        }
        for d in -span..=span {
            let j = (i - per_ring) as isize + d;
            // Not the odometry edge, not the pose itself.
            if j < 0 || j as usize + 1 >= i {
                continue;
            }
            if cfg.loop_closure_prob < 1.0 && !choose.chance(cfg.loop_closure_prob) {
                continue;
            }
            let j = j as usize;
            let (e, c) = super::se3_edge(&mut rng, &noise, (j as u32, &truth[j]), (i as u32, &truth[i]))?;
            noise_chi2 += c;
            edges.push(e);
        }
    }
    let pose = |p: &Pose3| Value::<Spatial>::Pose(*p);
    let (graph, truth) = assemble(
        initial.iter().map(pose).collect(),
        truth.iter().map(pose).collect(),
        edges,
        noise.information,
        Vec::new(),
        cfg.fix_first,
    );
    Ok(Generated { problem: PoseGraph::Spatial(graph), truth: Estimate::Spatial(truth), noise_chi2 })
}
