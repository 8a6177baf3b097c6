//! Residuals and their Jacobians for the solvers, per dimension, in two charts.
//!
//! [`Chart::G2o`]: the residuals are exactly those of [`crate::graph::Space`]
//! (g2o's), so the least-squares solvers minimise the chi2 that the metrics
//! report. Poses are updated the way g2o updates them: in the plane additively
//! on (x, y, theta); in space by a right perturbation X * (exp(phi), rho).
//! Landmarks are updated additively.
//!
//! [`Chart::Lie`]: the robust solvers' (see `robust.rs`). In the plane an
//! edge's error is the SE(2) logarithm of g2o's relative pose error, and a
//! pose moves by X * Exp(d), as GTSAM's Pose2 factors and updates are. In
//! space it is g2o's chart (its update is already a right perturbation).

use nalgebra::{Matrix2, Matrix3, SMatrix, SVector, Translation3, UnitComplex, UnitQuaternion, Vector2, Vector3};

use crate::geometry::{Point2, Point3, Pose2, Pose3, pose2, wrap_angle};
use crate::graph::{Planar, Se3Residual, Space, Spatial, se2_residual, se3_residual};

/// How a solver measures an edge's error and moves a pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Chart {
    /// g2o's error (what chi2 sums) and g2o's update.
    G2o,
    /// The error's logarithm on the pose's Lie group and the update
    /// X * Exp(d) (GTSAM's, as the peers' GTSAM 4.3.0 is built: its Pose2
    /// `localCoordinates` is its `Logmap`), where [`Linearize`] has them (the plane).
    ///
    /// Why the robust solvers take it: at M3500's corrupted start g2o's
    /// error and the logarithm differ once residuals are large (chi2 16.0e6
    /// against 20.8e6), and the kernels' down-weighting follows the error.
    /// In this chart DCS on M3500 with 10 % false closures reaches the clean
    /// optimum (0.04 m^2, in 7 factorisations by GTSAM's loop and stop), where
    /// g2o's chart took 18 to stop 10.7 m^2 away (BENCHMARKS.md section 13).
    Lie,
}

impl Chart {
    pub(super) fn pose_edge<S: Linearize<P, L>, const P: usize, const L: usize>(
        self,
        xi: &S::Pose,
        xj: &S::Pose,
        z: &S::Pose,
    ) -> (SVector<f64, P>, SMatrix<f64, P, P>, SMatrix<f64, P, P>) {
        match self {
            Chart::G2o => S::pose_edge(xi, xj, z),
            Chart::Lie => S::lie_pose_edge(xi, xj, z),
        }
    }
    pub(super) fn pose_residual<S: Linearize<P, L>, const P: usize, const L: usize>(
        self,
        xi: &S::Pose,
        xj: &S::Pose,
        z: &S::Pose,
    ) -> SVector<f64, P> {
        match self {
            Chart::G2o => S::pose_residual(xi, xj, z),
            Chart::Lie => S::lie_pose_residual(xi, xj, z),
        }
    }
    pub(super) fn landmark_edge<S: Linearize<P, L>, const P: usize, const L: usize>(
        self,
        xi: &S::Pose,
        offset: &S::Pose,
        l: &S::Point,
        z: &S::Point,
    ) -> (SVector<f64, L>, SMatrix<f64, L, P>, SMatrix<f64, L, L>) {
        match self {
            Chart::G2o => S::landmark_edge(xi, offset, l, z),
            Chart::Lie => S::lie_landmark_edge(xi, offset, l, z),
        }
    }
    pub(super) fn retract_pose<S: Linearize<P, L>, const P: usize, const L: usize>(
        self,
        x: &S::Pose,
        d: &[f64],
    ) -> S::Pose {
        match self {
            Chart::G2o => S::retract_pose(x, d),
            Chart::Lie => S::lie_retract_pose(x, d),
        }
    }
}

/// A dimension the solvers can work in: `P` degrees of freedom per pose, `L` per landmark.
/// The plain methods are `Chart::G2o`'s; the `lie_` ones `Chart::Lie`'s,
/// g2o's unless a dimension has its own.
pub trait Linearize<const P: usize, const L: usize>: Space<PoseError = SVector<f64, P>> {
    /// e, de/dx_i, de/dx_j of a pose-pose edge.
    fn pose_edge(
        xi: &Self::Pose,
        xj: &Self::Pose,
        z: &Self::Pose,
    ) -> (SVector<f64, P>, SMatrix<f64, P, P>, SMatrix<f64, P, P>);
    /// e and the Jacobian at one end of a pose-pose edge (de/dx_i when
    /// `at_from`, else de/dx_j), for solvers that move one vertex at a time.
    /// The same numbers as [`Self::pose_edge`]'s.
    fn pose_edge_at(
        xi: &Self::Pose,
        xj: &Self::Pose,
        z: &Self::Pose,
        at_from: bool,
    ) -> (SVector<f64, P>, SMatrix<f64, P, P>) {
        let r = Self::pose_edge_residual(xi, xj, z);
        (Self::pose_error(&r), Self::pose_jacobian_at(&r, xi, xj, z, at_from))
    }
    /// The Jacobian of [`Self::pose_edge_at`], from the edge's residual `r` at
    /// `xi` and `xj` (as [`Space::pose_edge_residual`] gives it).
    fn pose_jacobian_at(
        r: &Self::PoseResidual,
        xi: &Self::Pose,
        xj: &Self::Pose,
        z: &Self::Pose,
        at_from: bool,
    ) -> SMatrix<f64, P, P>;
    /// e, de/dx_i, de/dl of a pose-landmark edge.
    fn landmark_edge(
        xi: &Self::Pose,
        offset: &Self::Pose,
        l: &Self::Point,
        z: &Self::Point,
    ) -> (SVector<f64, L>, SMatrix<f64, L, P>, SMatrix<f64, L, L>);
    /// The residual alone (what [`Self::pose_edge`] returns first).
    fn pose_residual(xi: &Self::Pose, xj: &Self::Pose, z: &Self::Pose) -> SVector<f64, P> {
        Self::pose_error(&Self::pose_edge_residual(xi, xj, z))
    }
    /// The residual alone (what [`Self::landmark_edge`] returns first).
    fn landmark_residual(xi: &Self::Pose, offset: &Self::Pose, l: &Self::Point, z: &Self::Point) -> SVector<f64, L>;
    fn retract_pose(x: &Self::Pose, d: &[f64]) -> Self::Pose;
    fn retract_point(l: &Self::Point, d: &[f64]) -> Self::Point;
    fn pose_information(info: &Self::PoseInfo) -> SMatrix<f64, P, P>;
    fn point_information(info: &Self::PointInfo) -> SMatrix<f64, L, L>;

    /// [`Self::pose_edge`] in `Chart::Lie`.
    fn lie_pose_edge(
        xi: &Self::Pose,
        xj: &Self::Pose,
        z: &Self::Pose,
    ) -> (SVector<f64, P>, SMatrix<f64, P, P>, SMatrix<f64, P, P>) {
        Self::pose_edge(xi, xj, z)
    }
    /// [`Self::pose_residual`] in `Chart::Lie`.
    fn lie_pose_residual(xi: &Self::Pose, xj: &Self::Pose, z: &Self::Pose) -> SVector<f64, P> {
        Self::pose_residual(xi, xj, z)
    }
    /// [`Self::landmark_edge`] in `Chart::Lie` (the same residual; the pose's Jacobian for its update).
    fn lie_landmark_edge(
        xi: &Self::Pose,
        offset: &Self::Pose,
        l: &Self::Point,
        z: &Self::Point,
    ) -> (SVector<f64, L>, SMatrix<f64, L, P>, SMatrix<f64, L, L>) {
        Self::landmark_edge(xi, offset, l, z)
    }
    /// [`Self::retract_pose`] in `Chart::Lie`.
    fn lie_retract_pose(x: &Self::Pose, d: &[f64]) -> Self::Pose {
        Self::retract_pose(x, d)
    }
}

/// d(R(theta)^T v)/dtheta, from the rotation's own cosine and sine (its
/// angle would cost an atan2 and a sin_cos more per edge: half of a
/// Gauss-Seidel sweep's time in the plane).
fn d_rot_t(rotation: &UnitComplex<f64>, v: &Vector2<f64>) -> Vector2<f64> {
    let (c, s) = (rotation.re, rotation.im);
    Vector2::new(-s * v.x + c * v.y, -c * v.x - s * v.y)
}

/// R_z^T and A = R_z^T R_i^T, which an EDGE_SE2 residual's Jacobians are made of.
#[inline]
fn se2_rotations(xi: &Pose2, z: &Pose2) -> (Matrix2<f64>, Matrix2<f64>) {
    let rzt = z.rotation.inverse().to_rotation_matrix().into_inner();
    (rzt, rzt * xi.rotation.inverse().to_rotation_matrix().into_inner())
}

/// de/dx_i of g2o's EDGE_SE2 residual: [[-A, R_z^T dR_i^T/dtheta (t_j - t_i)], [0, -1]].
#[inline]
fn se2_jacobian_i(rzt: &Matrix2<f64>, a: &Matrix2<f64>, xi: &Pose2, xj: &Pose2) -> SMatrix<f64, 3, 3> {
    let dt = xj.translation.vector - xi.translation.vector;
    let dth = rzt * d_rot_t(&xi.rotation, &dt);
    let mut ji = SMatrix::<f64, 3, 3>::zeros();
    ji.fixed_view_mut::<2, 2>(0, 0).copy_from(&(-a));
    ji[(0, 2)] = dth.x;
    ji[(1, 2)] = dth.y;
    ji[(2, 2)] = -1.0;
    ji
}

/// de/dx_j of g2o's EDGE_SE2 residual: [[A, 0], [0, 1]].
#[inline]
fn se2_jacobian_j(a: &Matrix2<f64>) -> SMatrix<f64, 3, 3> {
    let mut jj = SMatrix::<f64, 3, 3>::zeros();
    jj.fixed_view_mut::<2, 2>(0, 0).copy_from(a);
    jj[(2, 2)] = 1.0;
    jj
}

impl Linearize<3, 2> for Planar {
    #[inline]
    fn pose_edge(xi: &Pose2, xj: &Pose2, z: &Pose2) -> (SVector<f64, 3>, SMatrix<f64, 3, 3>, SMatrix<f64, 3, 3>) {
        let e = se2_residual(xi, xj, z);
        let (rzt, a) = se2_rotations(xi, z);
        (e, se2_jacobian_i(&rzt, &a, xi, xj), se2_jacobian_j(&a))
    }

    #[inline]
    fn pose_jacobian_at(_: &Vector3<f64>, xi: &Pose2, xj: &Pose2, z: &Pose2, at_from: bool) -> SMatrix<f64, 3, 3> {
        // The plane's Jacobians need nothing of the residual (its atan2 least of all).
        let (rzt, a) = se2_rotations(xi, z);
        if at_from { se2_jacobian_i(&rzt, &a, xi, xj) } else { se2_jacobian_j(&a) }
    }

    fn landmark_edge(
        xi: &Pose2,
        _offset: &Pose2,
        l: &Point2,
        z: &Point2,
    ) -> (SVector<f64, 2>, SMatrix<f64, 2, 3>, SMatrix<f64, 2, 2>) {
        // 2D files have no sensor offset (it is always the identity).
        let d = l - xi.translation.vector;
        let rit = xi.rotation.inverse().to_rotation_matrix().into_inner();
        let e = rit * d - z;
        let dth = d_rot_t(&xi.rotation, &d);
        let mut ji = SMatrix::<f64, 2, 3>::zeros();
        ji.fixed_view_mut::<2, 2>(0, 0).copy_from(&(-rit));
        ji[(0, 2)] = dth.x;
        ji[(1, 2)] = dth.y;
        (e, ji, rit)
    }

    fn landmark_residual(xi: &Pose2, _offset: &Pose2, l: &Point2, z: &Point2) -> SVector<f64, 2> {
        xi.inverse_transform_vector(&(l - xi.translation.vector)) - z
    }
    fn retract_pose(x: &Pose2, d: &[f64]) -> Pose2 {
        // The angle is wrapped before the rotation is built, so that the rotation
        // is the cosine and sine of a number in (-pi, pi] and writes exactly.
        pose2(x.translation.x + d[0], x.translation.y + d[1], wrap_angle(x.rotation.angle() + d[2]))
    }
    fn retract_point(l: &Point2, d: &[f64]) -> Point2 {
        Vector2::new(l.x + d[0], l.y + d[1])
    }
    fn pose_information(info: &Matrix3<f64>) -> SMatrix<f64, 3, 3> {
        *info
    }
    fn point_information(info: &Matrix2<f64>) -> SMatrix<f64, 2, 2> {
        *info
    }

    fn lie_pose_edge(xi: &Pose2, xj: &Pose2, z: &Pose2) -> (SVector<f64, 3>, SMatrix<f64, 3, 3>, SMatrix<f64, 3, 3>) {
        let (e, ji, jj) = Self::pose_edge(xi, xj, z);
        let (log, d_log) = se2_log_with_jacobian(&e);
        (log, d_log * ji * right_update(xi), d_log * jj * right_update(xj))
    }
    fn lie_pose_residual(xi: &Pose2, xj: &Pose2, z: &Pose2) -> SVector<f64, 3> {
        se2_log(&se2_residual(xi, xj, z))
    }
    fn lie_landmark_edge(
        xi: &Pose2,
        offset: &Pose2,
        l: &Point2,
        z: &Point2,
    ) -> (SVector<f64, 2>, SMatrix<f64, 2, 3>, SMatrix<f64, 2, 2>) {
        let (e, ji, jl) = Self::landmark_edge(xi, offset, l, z);
        (e, ji * right_update(xi), jl)
    }
    fn lie_retract_pose(x: &Pose2, d: &[f64]) -> Pose2 {
        // X * Exp(d): the translation V(w) (d0, d1) in X's frame, the angle d2.
        let w = d[2];
        let (a, b) = if w.abs() < SMALL_ANGLE {
            let w2 = w * w;
            (1.0 - w2 / 6.0 + w2 * w2 / 120.0, w * (0.5 - w2 / 24.0))
        } else {
            // 1 - cos w as 2 sin^2(w/2), without the cancellation.
            let h = (0.5 * w).sin();
            (w.sin() / w, 2.0 * h * h / w)
        };
        let t = x.rotation * Vector2::new(a * d[0] - b * d[1], b * d[0] + a * d[1]);
        pose2(x.translation.x + t.x, x.translation.y + t.y, wrap_angle(x.rotation.angle() + w))
    }
}

/// Below this angle the SE(2) exponential and logarithm take their series
/// (each term left out is below 2e-18 there).
const SMALL_ANGLE: f64 = 1e-3;

/// The SE(2) logarithm's parts at angle `theta`: A = (theta/2) cot(theta/2)
/// and its derivative; log(t, theta) = ([[A, B], [-B, A]] t, theta) with B = theta/2.
fn se2_log_parts(theta: f64) -> (f64, f64) {
    if theta.abs() < SMALL_ANGLE {
        let t2 = theta * theta;
        return (1.0 - t2 / 12.0 - t2 * t2 / 720.0, -theta * (1.0 / 6.0 + t2 / 180.0));
    }
    let h = 0.5 * theta;
    let (s, c) = h.sin_cos();
    let cot = c / s;
    (h * cot, 0.5 * (cot - h / (s * s)))
}

/// The SE(2) logarithm of the pose whose g2o residual is `e` = (t, theta).
fn se2_log(e: &SVector<f64, 3>) -> SVector<f64, 3> {
    log_of(e, se2_log_parts(e[2]).0)
}

/// [`se2_log`] and its derivative d se2_log(e) / d e, from one [`se2_log_parts`].
fn se2_log_with_jacobian(e: &SVector<f64, 3>) -> (SVector<f64, 3>, SMatrix<f64, 3, 3>) {
    let (a, da) = se2_log_parts(e[2]);
    let b = 0.5 * e[2];
    #[rustfmt::skip]
    let m = SMatrix::<f64, 3, 3>::new(
        a, b, da * e[0] + 0.5 * e[1],
        -b, a, -0.5 * e[0] + da * e[1],
        0.0, 0.0, 1.0,
    );
    (log_of(e, a), m)
}

/// ([[A, B], [-B, A]] t, theta) for e = (t, theta) and B = theta / 2.
fn log_of(e: &SVector<f64, 3>, a: f64) -> SVector<f64, 3> {
    let b = 0.5 * e[2];
    SVector::<f64, 3>::new(a * e[0] + b * e[1], -b * e[0] + a * e[1], e[2])
}

/// d (X * Exp(d)) / d d at d = 0, in g2o's coordinates (x, y, theta): the
/// translation turns with X's rotation.
fn right_update(x: &Pose2) -> SMatrix<f64, 3, 3> {
    let (c, s) = (x.rotation.re, x.rotation.im);
    SMatrix::<f64, 3, 3>::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The adjoint of T = (R, t) for increments (rho, phi): [[R, [t]x R], [0, R]].
fn adjoint(t: &Pose3) -> SMatrix<f64, 6, 6> {
    let r = t.rotation.to_rotation_matrix().into_inner();
    let mut a = SMatrix::<f64, 6, 6>::zeros();
    a.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    a.fixed_view_mut::<3, 3>(0, 3).copy_from(&(skew(&t.translation.vector) * r));
    a.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    a
}

/// The compact quaternion's sign and parts of `delta`: (s, w I, v).
fn half_rotation(delta: &Pose3) -> (f64, Matrix3<f64>, Vector3<f64>) {
    let q = delta.rotation.as_ref().coords; // x, y, z, w
    let s = if q[3] < 0.0 { -0.5 } else { 0.5 };
    (s, Matrix3::identity() * q[3], Vector3::new(q[0], q[1], q[2]))
}

/// de/dx_j of g2o's EDGE_SE3:QUAT residual at delta = Z^-1 X_i^-1 X_j:
/// D * Exp(dj) moves the translation by R rho and the rotation by (1, phi/2).
fn se3_jacobian_j(delta: &Pose3) -> SMatrix<f64, 6, 6> {
    let (s, wi, v) = half_rotation(delta);
    let mut right = SMatrix::<f64, 6, 6>::zeros();
    right.fixed_view_mut::<3, 3>(0, 0).copy_from(&delta.rotation.to_rotation_matrix().into_inner());
    right.fixed_view_mut::<3, 3>(3, 3).copy_from(&((wi + skew(&v)) * s));
    right
}

/// de/dx_i of the same residual. Exp(eps) * D moves D's translation by
/// rho - [t_D]x phi and its rotation by (1, phi/2) q; and Z^-1 Exp(-di) =
/// Exp(-Ad(Z^-1) di) Z^-1. Multiplied out by 3x3 blocks, with Z^-1 = (R, t):
/// J_i = -[[R, [t - t_D]x R], [0, s (w I - [v]x) R]].
fn se3_jacobian_i(z: &Pose3, delta: &Pose3) -> SMatrix<f64, 6, 6> {
    let (s, wi, v) = half_rotation(delta);
    let zi = z.inverse();
    let r = zi.rotation.to_rotation_matrix().into_inner();
    let mut ji = SMatrix::<f64, 6, 6>::zeros();
    ji.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-r));
    ji.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-(skew(&(zi.translation.vector - delta.translation.vector)) * r)));
    ji.fixed_view_mut::<3, 3>(3, 3).copy_from(&(-((wi - skew(&v)) * s * r)));
    ji
}

impl Linearize<6, 3> for Spatial {
    fn pose_edge(xi: &Pose3, xj: &Pose3, z: &Pose3) -> (SVector<f64, 6>, SMatrix<f64, 6, 6>, SMatrix<f64, 6, 6>) {
        let r = se3_residual(xi, xj, z);
        (Self::pose_error(&r), se3_jacobian_i(z, &r.delta), se3_jacobian_j(&r.delta))
    }

    fn pose_jacobian_at(r: &Se3Residual, _: &Pose3, _: &Pose3, z: &Pose3, at_from: bool) -> SMatrix<f64, 6, 6> {
        if at_from { se3_jacobian_i(z, &r.delta) } else { se3_jacobian_j(&r.delta) }
    }

    fn landmark_edge(
        xi: &Pose3,
        offset: &Pose3,
        l: &Point3,
        z: &Point3,
    ) -> (SVector<f64, 3>, SMatrix<f64, 3, 6>, SMatrix<f64, 3, 3>) {
        let sensor = xi * offset;
        let rst = sensor.rotation.inverse().to_rotation_matrix().into_inner();
        let p = rst * (l - sensor.translation.vector);
        let e = p - z;
        // X Exp(d) O = S Exp(Ad(O^-1) d); S'^-1 l = p - rho + [p]x phi.
        let mut de = SMatrix::<f64, 3, 6>::zeros();
        de.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-Matrix3::identity()));
        de.fixed_view_mut::<3, 3>(0, 3).copy_from(&skew(&p));
        let ji = de * adjoint(&offset.inverse());
        (e, ji, rst)
    }

    fn landmark_residual(xi: &Pose3, offset: &Pose3, l: &Point3, z: &Point3) -> SVector<f64, 3> {
        let sensor = xi * offset;
        sensor.inverse_transform_vector(&(l - sensor.translation.vector)) - z
    }
    fn retract_pose(x: &Pose3, d: &[f64]) -> Pose3 {
        let step = Pose3::from_parts(
            Translation3::new(d[0], d[1], d[2]),
            UnitQuaternion::from_scaled_axis(Vector3::new(d[3], d[4], d[5])),
        );
        x * step
    }
    fn retract_point(l: &Point3, d: &[f64]) -> Point3 {
        Vector3::new(l.x + d[0], l.y + d[1], l.z + d[2])
    }
    fn pose_information(info: &nalgebra::Matrix6<f64>) -> SMatrix<f64, 6, 6> {
        *info
    }
    fn point_information(info: &Matrix3<f64>) -> SMatrix<f64, 3, 3> {
        *info
    }
}

#[cfg(test)]
mod tests {
    //! The analytic Jacobians against central differences of the residuals.

    use super::*;
    use crate::geometry::{pose3, rotation_from_rpy};

    fn numeric<const N: usize, const M: usize>(f: impl Fn(&[f64]) -> SVector<f64, N>) -> SMatrix<f64, N, M> {
        let h = 1e-6;
        let mut j = SMatrix::<f64, N, M>::zeros();
        for k in 0..M {
            let mut plus = [0.0; M];
            let mut minus = [0.0; M];
            plus[k] = h;
            minus[k] = -h;
            j.set_column(k, &((f(&plus) - f(&minus)) / (2.0 * h)));
        }
        j
    }

    #[test]
    fn planar_jacobians_match_differences() {
        let xi = pose2(1.0, 2.0, 0.7);
        let xj = pose2(2.5, 1.0, -2.9);
        let z = pose2(1.1, -0.8, 2.6);
        let (_, ji, jj) = Planar::pose_edge(&xi, &xj, &z);
        let ni = numeric::<3, 3>(|d| Planar::pose_edge(&Planar::retract_pose(&xi, d), &xj, &z).0);
        let nj = numeric::<3, 3>(|d| Planar::pose_edge(&xi, &Planar::retract_pose(&xj, d), &z).0);
        assert!((ji - ni).norm() < 1e-7, "{ji} {ni}");
        assert!((jj - nj).norm() < 1e-7, "{jj} {nj}");
        let l = Vector2::new(4.0, -1.0);
        let zl = Vector2::new(0.3, 0.2);
        let id = Pose2::identity();
        let (_, ji, jl) = Planar::landmark_edge(&xi, &id, &l, &zl);
        let ni = numeric::<2, 3>(|d| Planar::landmark_edge(&Planar::retract_pose(&xi, d), &id, &l, &zl).0);
        let nl = numeric::<2, 2>(|d| Planar::landmark_edge(&xi, &id, &Planar::retract_point(&l, d), &zl).0);
        assert!((ji - ni).norm() < 1e-7 && (jl - nl).norm() < 1e-7);
    }

    #[test]
    fn planar_lie_jacobians_match_differences() {
        let xi = pose2(1.0, 2.0, 0.7);
        // Relative errors whose angles are 3.10 (near pi), 1e-6 (the series) and 0.98.
        for (xj, z) in [
            (pose2(2.5, 1.0, -2.9), pose2(1.1, -0.8, -0.4168)),
            (pose2(2.0, 2.5, 0.7 + 1e-6), pose2(1.0, 0.5, 0.0)),
            (pose2(-1.0, 3.0, 1.9), pose2(0.4, 0.3, 0.2)),
        ] {
            let (e, ji, jj) = Planar::lie_pose_edge(&xi, &xj, &z);
            assert_eq!(e, Planar::lie_pose_residual(&xi, &xj, &z));
            let ni = numeric::<3, 3>(|d| Planar::lie_pose_residual(&Planar::lie_retract_pose(&xi, d), &xj, &z));
            let nj = numeric::<3, 3>(|d| Planar::lie_pose_residual(&xi, &Planar::lie_retract_pose(&xj, d), &z));
            assert!((ji - ni).norm() < 1e-7, "{e} {ji} {ni}");
            assert!((jj - nj).norm() < 1e-7, "{e} {jj} {nj}");
        }
        let near_pi = Planar::lie_pose_residual(&xi, &pose2(2.5, 1.0, -2.9), &pose2(1.1, -0.8, -0.4168));
        assert!((near_pi[2] - 3.1).abs() < 1e-3, "{near_pi}");
        let (l, zl, id) = (Vector2::new(4.0, -1.0), Vector2::new(0.3, 0.2), Pose2::identity());
        let (_, ji, jl) = Planar::lie_landmark_edge(&xi, &id, &l, &zl);
        let ni = numeric::<2, 3>(|d| Planar::landmark_residual(&Planar::lie_retract_pose(&xi, d), &id, &l, &zl));
        let nl = numeric::<2, 2>(|d| Planar::landmark_residual(&xi, &id, &Planar::retract_point(&l, d), &zl));
        assert!((ji - ni).norm() < 1e-7 && (jl - nl).norm() < 1e-7);
    }

    #[test]
    fn the_planar_lie_error_is_the_se2_logarithm_and_its_update_the_exponential() {
        let id = Pose2::identity();
        // GTSAM's Pose2.Logmap of (1.3, -0.7, 2.5).
        let log = Planar::lie_pose_residual(&id, &pose2(1.3, -0.7, 2.5), &id);
        assert!((log - SVector::<f64, 3>::new(-0.3350557, -1.91573924, 2.5)).norm() < 1e-7, "{log}");
        // Exp(log(D)) = D, the series included, and the update composes on the right.
        for d in [
            pose2(1.3, -0.7, 2.5),
            pose2(0.2, 0.1, 3e-4),
            pose2(0.1, -0.3, 2e-3),
            pose2(-2.0, 0.5, -3.1),
            pose2(0.0, 1.0, 0.0),
        ] {
            let log = Planar::lie_pose_residual(&id, &d, &id);
            let back = Planar::lie_retract_pose(&id, log.as_slice());
            assert!((back.translation.vector - d.translation.vector).norm() < 1e-12, "{back} {d}");
            assert!((back.rotation.angle() - d.rotation.angle()).abs() < 1e-12);
            let x = pose2(3.0, -1.0, 1.2);
            let moved = Planar::lie_retract_pose(&x, log.as_slice());
            assert!((moved.translation.vector - (x * d).translation.vector).norm() < 1e-12);
            assert!((moved.rotation.angle() - (x * d).rotation.angle()).abs() < 1e-12);
        }
        // Just below the switch the series are the closed forms to within their
        // last kept terms' size (theta^4 / 720, theta^3 / 180, w^4 / 120 are 1.4e-15,
        // 5.6e-12 and 8.3e-15 there): a term left out would fail.
        let theta = SMALL_ANGLE * 0.9999;
        let h = 0.5 * theta;
        let cot = h.cos() / h.sin();
        let (a, da) = se2_log_parts(theta);
        assert!((a - h * cot).abs() < 8e-16, "{a} {}", h * cot);
        assert!((da - 0.5 * (cot - h / (h.sin() * h.sin()))).abs() < 1e-12, "{da}");
        let t = Planar::lie_retract_pose(&id, &[1.0, 0.0, theta]).translation.vector;
        let closed = Vector2::new(theta.sin() / theta, 2.0 * h.sin() * h.sin() / theta);
        assert!((t - closed).norm() < 2e-15, "{t} {closed}");
    }

    #[test]
    fn spatial_jacobians_match_differences() {
        let xi = pose3([1.0, 2.0, 3.0], rotation_from_rpy(0.3, -0.5, 2.0));
        let xj = pose3([-1.0, 0.5, 2.0], rotation_from_rpy(-1.0, 0.2, -2.5));
        // A measurement whose delta has w < 0 exercises the sign of the compact quaternion.
        let z = pose3([0.5, 0.1, -0.3], rotation_from_rpy(2.8, 0.1, 0.4));
        for z in [z, xi.inv_mul(&xj) * pose3([0.01, 0.0, 0.02], rotation_from_rpy(0.01, -0.02, 0.03))] {
            let (_, ji, jj) = Spatial::pose_edge(&xi, &xj, &z);
            let ni = numeric::<6, 6>(|d| Spatial::pose_edge(&Spatial::retract_pose(&xi, d), &xj, &z).0);
            let nj = numeric::<6, 6>(|d| Spatial::pose_edge(&xi, &Spatial::retract_pose(&xj, d), &z).0);
            assert!((ji - ni).norm() < 1e-6, "{ji} {ni}");
            assert!((jj - nj).norm() < 1e-6, "{jj} {nj}");
        }
        let offset = pose3([0.1, -0.05, 0.3], rotation_from_rpy(0.5, 1.0, -0.3));
        let l = Vector3::new(4.0, -1.0, 2.0);
        let zl = Vector3::new(0.3, 0.2, 0.1);
        let (_, ji, jl) = Spatial::landmark_edge(&xi, &offset, &l, &zl);
        let ni = numeric::<3, 6>(|d| Spatial::landmark_edge(&Spatial::retract_pose(&xi, d), &offset, &l, &zl).0);
        let nl = numeric::<3, 3>(|d| Spatial::landmark_edge(&xi, &offset, &Spatial::retract_point(&l, d), &zl).0);
        assert!((ji - ni).norm() < 1e-6, "{ji} {ni}");
        assert!((jl - nl).norm() < 1e-6);
    }
}
