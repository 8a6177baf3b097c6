//! Rigid-body geometry in the plane and in space, with the conventions the
//! metrics and file formats rely on (angle wrapping, quaternion sign, roll-pitch-yaw).
//!
//! Poses are `nalgebra` isometries: `Pose2 = Isometry2<f64>` (x, y, theta) and
//! `Pose3 = Isometry3<f64>` (translation + unit quaternion).

use std::f64::consts::PI;

use nalgebra::{Isometry2, Isometry3, Quaternion, Translation3, UnitComplex, UnitQuaternion, Vector2, Vector3};

pub type Pose2 = Isometry2<f64>;
pub type Pose3 = Isometry3<f64>;
pub type Point2 = Vector2<f64>;
pub type Point3 = Vector3<f64>;

/// Wraps an angle into (-pi, pi], the range g2o's `normalize_theta` uses.
pub fn wrap_angle(theta: f64) -> f64 {
    if theta > -PI && theta <= PI {
        return theta;
    }
    let mut t = theta.rem_euclid(2.0 * PI);
    if t > PI {
        t -= 2.0 * PI;
    }
    t
}

/// A planar pose from (x, y, theta).
pub fn pose2(x: f64, y: f64, theta: f64) -> Pose2 {
    Isometry2::from_parts(Vector2::new(x, y).into(), UnitComplex::new(theta))
}

/// (x, y, theta) of a planar pose, theta in (-pi, pi].
pub fn pose2_to_vector(p: &Pose2) -> [f64; 3] {
    [p.translation.x, p.translation.y, written_angle(&p.rotation)]
}

/// The angle to write for a planar rotation: one whose cosine and sine are
/// exactly the rotation's when there is one within a few ulps of
/// atan2(sin, cos), so that reading it back gives the same rotation bit for
/// bit (atan2 alone misses in about 4% of cases). A rotation that is not the
/// cosine and sine of any number (a product of rotations) gets atan2.
pub fn written_angle(r: &UnitComplex<f64>) -> f64 {
    let a = r.angle();
    let target = (r.re, r.im);
    let fits = |b: f64| {
        let (s, c) = b.sin_cos();
        (c, s) == target
    };
    if fits(a) {
        return a;
    }
    let (mut up, mut down) = (a, a);
    for _ in 0..4 {
        up = up.next_up();
        down = down.next_down();
        for b in [up, down] {
            if b > -PI && b <= PI && fits(b) {
                return b;
            }
        }
    }
    a
}

/// Why a quaternion could not become a rotation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QuaternionError {
    /// Its norm is zero (or so small that normalising it is meaningless).
    Zero,
}

/// A unit quaternion from the file's (qx, qy, qz, qw), normalised.
///
/// We normalise every quaternion on read: a rotation must be orthogonal.
/// (g2o does not; see DESIGN.md section 3 for the resulting ~1e-8 relative difference.)
pub fn unit_quaternion(qx: f64, qy: f64, qz: f64, qw: f64) -> Result<UnitQuaternion<f64>, QuaternionError> {
    let q = Quaternion::new(qw, qx, qy, qz);
    let norm = q.norm();
    if norm.is_nan() || norm <= 1e-12 || norm.is_infinite() {
        return Err(QuaternionError::Zero);
    }
    // A quaternion already of unit norm to the precision of the arithmetic is
    // kept as written: dividing by a norm of 1 +- an ulp would move it by an ulp
    // at every write and read, and a posterior would not read back as written.
    if (norm - 1.0).abs() <= 4.0 * f64::EPSILON {
        return Ok(UnitQuaternion::new_unchecked(q));
    }
    Ok(UnitQuaternion::new_unchecked(q / norm))
}

/// The pose from translation and the file's (qx, qy, qz, qw).
pub fn pose3(t: [f64; 3], q: UnitQuaternion<f64>) -> Pose3 {
    Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), q)
}

/// R = Rz(yaw) Ry(pitch) Rx(roll): the rotation of TORO/HOG-Man and iSAM 3D files.
pub fn rotation_from_rpy(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    // nalgebra's from_euler_angles(roll, pitch, yaw) is exactly Rz(yaw) * Ry(pitch) * Rx(roll).
    UnitQuaternion::from_euler_angles(roll, pitch, yaw)
}

/// The quaternion's (x, y, z) with the sign chosen so that w >= 0: g2o's
/// "compact quaternion", the rotation half of the EDGE_SE3:QUAT residual.
pub fn compact_quaternion(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let v = q.as_ref().coords; // (x, y, z, w)
    if v[3] < 0.0 { Vector3::new(-v[0], -v[1], -v[2]) } else { Vector3::new(v[0], v[1], v[2]) }
}

/// The angle between two planar rotations, wrapped into (-pi, pi].
pub fn angle_between2(a: &UnitComplex<f64>, b: &UnitComplex<f64>) -> f64 {
    a.rotation_to(b).angle()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_range() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5 + 4.0 * PI) - 0.5).abs() < 1e-12);
        assert!((wrap_angle(-0.5 - 6.0 * PI) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn rpy_matches_composed_axes() {
        let (r, p, y) = (0.3, -0.2, 1.1);
        let expect = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), y)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), p)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), r);
        assert!(rotation_from_rpy(r, p, y).angle_to(&expect) < 1e-12);
    }

    #[test]
    fn compact_quaternion_has_nonnegative_w() {
        let q = unit_quaternion(0.1, 0.2, 0.3, -0.9).expect("unit");
        let c = compact_quaternion(&q);
        assert!(c[0] < 0.0 && c[1] < 0.0 && c[2] < 0.0);
    }

    #[test]
    fn zero_quaternion_is_rejected() {
        assert_eq!(unit_quaternion(0.0, 0.0, 0.0, 0.0), Err(QuaternionError::Zero));
    }
}
