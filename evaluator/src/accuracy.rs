//! Map accuracy against a reference (the ground truth or the optimum), after
//! the best rigid alignment over all vertices: MSE_xy over all vertices,
//! MSE_theta over poses, their square roots, and the largest errors.

use serde::Serialize;

use crate::alignment::{align2, align3};
use crate::error::EvalError;
use crate::geometry::angle_between2;
use crate::graph::{Planar, Spatial, Value};

/// How far an aligned estimate is from a reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Accuracy {
    /// Mean over vertices (poses and landmarks) of |R p_i + t - p*_i|^2, m^2.
    pub mse_xy: f64,
    /// Mean over poses of angle(R R_i, R*_i)^2, rad^2.
    pub mse_theta: f64,
    pub rmse_xy: f64,
    pub rmse_theta: f64,
    /// The largest position error |R p_i + t - p*_i|, m, and the id of its vertex.
    pub max_error_xy: f64,
    pub max_error_xy_id: u64,
    /// The largest angle error over poses, rad, and the id of its pose.
    pub max_error_theta: f64,
    pub max_error_theta_id: u64,
    /// The rotation angle of the alignment (about z in 2D; the geodesic angle in 3D), rad.
    pub alignment_angle: f64,
    /// The alignment's translation (z = 0 in 2D), m.
    pub alignment_translation: [f64; 3],
}

struct Sums {
    sq_xy: f64,
    sq_theta: f64,
    max_xy: (f64, u64),
    max_theta: (f64, u64),
    vertices: usize,
    poses: usize,
}

impl Sums {
    fn new() -> Self {
        Sums { sq_xy: 0.0, sq_theta: 0.0, max_xy: (0.0, 0), max_theta: (0.0, 0), vertices: 0, poses: 0 }
    }
    fn position(&mut self, id: u64, d2: f64) {
        self.sq_xy += d2;
        self.vertices += 1;
        let d = d2.sqrt();
        if d > self.max_xy.0 || self.vertices == 1 {
            self.max_xy = (d, id);
        }
    }
    fn angle(&mut self, id: u64, a: f64) {
        self.sq_theta += a * a;
        self.poses += 1;
        if a.abs() > self.max_theta.0 || self.poses == 1 {
            self.max_theta = (a.abs(), id);
        }
    }
    fn finish(self, alignment_angle: f64, alignment_translation: [f64; 3]) -> Accuracy {
        let mse_xy = self.sq_xy / self.vertices.max(1) as f64;
        let mse_theta = if self.poses == 0 { 0.0 } else { self.sq_theta / self.poses as f64 };
        Accuracy {
            mse_xy,
            mse_theta,
            rmse_xy: mse_xy.sqrt(),
            rmse_theta: mse_theta.sqrt(),
            max_error_xy: self.max_xy.0,
            max_error_xy_id: self.max_xy.1,
            max_error_theta: self.max_theta.0,
            max_error_theta_id: self.max_theta.1,
            alignment_angle,
            alignment_translation,
        }
    }
}

/// Accuracy of planar `estimate` against `reference`: the same vertices, in
/// the same order, of the same kinds (the caller matched them to one problem).
pub fn accuracy2(ids: &[u64], estimate: &[Value<Planar>], reference: &[Value<Planar>]) -> Result<Accuracy, EvalError> {
    let a: Vec<_> = estimate.iter().map(Value::position).collect();
    let b: Vec<_> = reference.iter().map(Value::position).collect();
    let al = align2(&a, &b)?;
    let mut sums = Sums::new();
    for (k, (e, r)) in estimate.iter().zip(reference).enumerate() {
        let p = al.rotation * e.position() + al.translation;
        sums.position(ids[k], (p - r.position()).norm_squared());
        if let (Value::Pose(pe), Value::Pose(pr)) = (e, r) {
            sums.angle(ids[k], angle_between2(&pr.rotation, &(al.rotation * pe.rotation)));
        }
    }
    Ok(sums.finish(al.angle(), [al.translation.x, al.translation.y, 0.0]))
}

/// One vertex of an estimate aligned onto a reference: for drawing the map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AlignedVertex {
    pub id: u64,
    pub pose: bool,
    /// R p + t, the estimate's position after the alignment (z = 0 in 2D).
    pub estimate: [f64; 3],
    pub reference: [f64; 3],
    /// |R p + t - p*|: the position error that MSE_xy averages the square of.
    pub error: f64,
}

/// Planar `estimate` aligned onto `reference` by the same alignment as [`accuracy2`].
pub fn aligned2(
    ids: &[u64],
    estimate: &[Value<Planar>],
    reference: &[Value<Planar>],
) -> Result<Vec<AlignedVertex>, EvalError> {
    let a: Vec<_> = estimate.iter().map(Value::position).collect();
    let b: Vec<_> = reference.iter().map(Value::position).collect();
    let al = align2(&a, &b)?;
    Ok(estimate
        .iter()
        .zip(reference)
        .enumerate()
        .map(|(k, (e, r))| {
            let p = al.rotation * e.position() + al.translation;
            let q = r.position();
            AlignedVertex {
                id: ids[k],
                pose: e.is_pose(),
                estimate: [p.x, p.y, 0.0],
                reference: [q.x, q.y, 0.0],
                error: (p - q).norm(),
            }
        })
        .collect())
}

/// Spatial `estimate` aligned onto `reference` by the same alignment as [`accuracy3`].
pub fn aligned3(
    ids: &[u64],
    estimate: &[Value<Spatial>],
    reference: &[Value<Spatial>],
) -> Result<Vec<AlignedVertex>, EvalError> {
    let a: Vec<_> = estimate.iter().map(Value::position).collect();
    let b: Vec<_> = reference.iter().map(Value::position).collect();
    let al = align3(&a, &b)?;
    Ok(estimate
        .iter()
        .zip(reference)
        .enumerate()
        .map(|(k, (e, r))| {
            let p = al.rotation * e.position() + al.translation;
            let q = r.position();
            AlignedVertex {
                id: ids[k],
                pose: e.is_pose(),
                estimate: [p.x, p.y, p.z],
                reference: [q.x, q.y, q.z],
                error: (p - q).norm(),
            }
        })
        .collect())
}

/// Accuracy of spatial `estimate` against `reference` (see [`accuracy2`]).
pub fn accuracy3(
    ids: &[u64],
    estimate: &[Value<Spatial>],
    reference: &[Value<Spatial>],
) -> Result<Accuracy, EvalError> {
    let a: Vec<_> = estimate.iter().map(Value::position).collect();
    let b: Vec<_> = reference.iter().map(Value::position).collect();
    let al = align3(&a, &b)?;
    let mut sums = Sums::new();
    for (k, (e, r)) in estimate.iter().zip(reference).enumerate() {
        let p = al.rotation * e.position() + al.translation;
        sums.position(ids[k], (p - r.position()).norm_squared());
        if let (Value::Pose(pe), Value::Pose(pr)) = (e, r) {
            sums.angle(ids[k], pr.rotation.angle_to(&(al.rotation * pe.rotation)));
        }
    }
    let t = al.translation;
    Ok(sums.finish(al.rotation.angle(), [t.x, t.y, t.z]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aligned_vertices_square_to_the_mse() {
        let g =
            crate::generate::manhattan(&crate::generate::ManhattanConfig { poses: 40, seed: 5, ..Default::default() })
                .unwrap();
        let (crate::PoseGraph::Planar(p), crate::Estimate::Planar(t)) = (&g.problem, &g.truth) else { panic!() };
        let acc = accuracy2(&p.vertices.ids, &p.vertices.values, &t.values).unwrap();
        let map = aligned2(&p.vertices.ids, &p.vertices.values, &t.values).unwrap();
        let mse = map.iter().map(|v| v.error * v.error).sum::<f64>() / map.len() as f64;
        assert!((mse - acc.mse_xy).abs() <= 1e-12 * acc.mse_xy);
        assert_eq!(map.iter().map(|v| v.error).fold(0.0, f64::max), acc.max_error_xy);
    }

    use crate::geometry::{pose2, pose3};
    use nalgebra::{UnitQuaternion, Vector3};

    /// Poses at the corners of a square (so the alignment is the identity
    /// where the positions agree), with the given headings.
    fn square(thetas: [f64; 4]) -> Vec<Value<Planar>> {
        let corners = [(0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0)];
        corners.iter().zip(thetas).map(|(&(x, y), t)| Value::Pose(pose2(x, y, t))).collect()
    }

    #[test]
    fn the_largest_angle_error_and_its_pose_are_tracked() {
        let ids = [10, 11, 12, 13];
        let reference = square([0.0; 4]);
        // The largest error is negative: it counts by its size.
        let acc = accuracy2(&ids, &square([0.1, -0.3, 0.2, 0.0]), &reference).unwrap();
        assert!((acc.max_error_theta - 0.3).abs() < 1e-12, "{acc:?}");
        assert_eq!(acc.max_error_theta_id, 11);
        assert!((acc.mse_theta - (0.01 + 0.09 + 0.04) / 4.0).abs() < 1e-12);
        assert!(acc.alignment_angle.abs() < 1e-12 && acc.mse_xy < 1e-24);
        // A later, larger error replaces the first pose's.
        let acc = accuracy2(&ids, &square([0.0, 0.0, 0.0, 0.25]), &reference).unwrap();
        assert_eq!((acc.max_error_theta_id, (acc.max_error_theta - 0.25).abs() < 1e-12), (13, true));
        // With no error at all the first pose is named, for both maxima.
        let acc = accuracy2(&ids, &reference, &reference).unwrap();
        assert_eq!((acc.max_error_theta, acc.max_error_theta_id), (0.0, 10));
        assert_eq!((acc.max_error_xy, acc.max_error_xy_id), (0.0, 10));
    }

    #[test]
    fn the_largest_position_error_names_its_vertex() {
        let ids = [10, 11, 12, 13];
        let reference = square([0.0; 4]);
        let mut moved = reference.clone();
        moved[2] = Value::Pose(pose2(4.4, 4.0, 0.0));
        let acc = accuracy2(&ids, &moved, &reference).unwrap();
        assert_eq!(acc.max_error_xy_id, 12, "{acc:?}");
        let map = aligned2(&ids, &moved, &reference).unwrap();
        let worst = map.iter().max_by(|a, b| a.error.total_cmp(&b.error)).unwrap();
        assert_eq!((worst.id, worst.error), (12, acc.max_error_xy));
    }

    #[test]
    fn in_space_the_accuracy_and_the_aligned_map_agree_vertex_by_vertex() {
        let ids = [1, 2, 3, 4, 5];
        let q = |r: f64, p: f64, y: f64| UnitQuaternion::from_euler_angles(r, p, y);
        let at = [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 2.0, 0.0], [0.0, 2.0, 1.0], [1.0, 1.0, 5.0]];
        let reference: Vec<Value<Spatial>> = at.iter().map(|&t| Value::Pose(pose3(t, q(0.0, 0.0, 0.0)))).collect();
        // The reference moved rigidly, one pose turned by 0.2 rad and one point nudged by a millimetre.
        let (r, shift) = (q(0.3, -0.2, 1.0), Vector3::new(1.0, -2.0, 0.5));
        let estimate: Vec<Value<Spatial>> = at
            .iter()
            .enumerate()
            .map(|(k, &t)| {
                let p = r * Vector3::from(t)
                    + shift
                    + if k == 4 { Vector3::new(0.0, 0.0, 0.001) } else { Vector3::zeros() };
                let turn = if k == 1 { q(0.2, 0.0, 0.0) } else { q(0.0, 0.0, 0.0) };
                Value::Pose(pose3([p.x, p.y, p.z], r * turn))
            })
            .collect();
        let acc = accuracy3(&ids, &estimate, &reference).unwrap();
        let map = aligned3(&ids, &estimate, &reference).unwrap();
        assert_eq!(map.len(), 5);
        assert_eq!(map.iter().map(|v| v.id).collect::<Vec<_>>(), ids);
        assert!(map.iter().all(|v| v.pose));
        let mse = map.iter().map(|v| v.error * v.error).sum::<f64>() / 5.0;
        assert!((mse - acc.mse_xy).abs() <= 1e-12 * acc.mse_xy.max(1e-30), "{mse} {}", acc.mse_xy);
        assert_eq!(acc.max_error_xy_id, 5);
        assert_eq!(acc.max_error_theta_id, 2);
        assert!((acc.max_error_theta - 0.2).abs() < 1e-3, "{acc:?}");
        // The alignment undoes the motion: the reference's own positions come back.
        for (v, t) in map.iter().zip(at) {
            assert!((Vector3::from(v.reference) - Vector3::from(t)).norm() < 1e-12);
            assert!((Vector3::from(v.estimate) - Vector3::from(t)).norm() < 0.02, "{v:?}");
        }
        assert!((acc.alignment_angle - r.inverse().angle()).abs() < 1e-3);
    }
}
